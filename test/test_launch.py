"""launch_testing test of launch/active_sfm_lines.launch.py (the simulated loop, sim:=true).

Launches the installed launch file (the package must be in the ament index: a colcon
workspace, sourced) and, while it runs, checks that sim_base, estimator and controller
report on /diagnostics, that estimates and commands flow and that no line_tracker runs;
after shutdown (SIGINT from launch), that every process exited with 0.

Skipped where launch_testing, launch or launch_ros is missing (they are not on PyPI: a
``pip install`` without ROS cannot run this; ``colcon test`` on a ROS 2 Jazzy machine does).
test_launch_file.py checks the file's content without them.
"""

import os
import time
import unittest

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import PointCloud2

# No module-level skip: where launch_testing is installed its pytest plugin imports every
# test module while collecting, and a skip raised there would skip the whole directory.
try:
    import launch
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    import launch_ros  # noqa: F401 - the launch file's Node actions
    import launch_testing
    import launch_testing.actions
    import launch_testing.asserts
    SKIP = None
except ImportError as exc:
    SKIP = (f"{exc.name.split('.')[0]} is not installed: ROS 2 Jazzy from apt or source "
            'has it (ros-jazzy-launch-testing, ros-jazzy-launch-ros); it is not on PyPI')
SHARE = None
if SKIP is None:
    from ament_index_python.packages import get_package_share_directory
    try:
        SHARE = get_package_share_directory('active_sfm_lines')
    except (KeyError, OSError, ValueError):       # not found; AMENT_PREFIX_PATH unset
        SKIP = ('active_sfm_lines is not in the ament index (colcon build, then source '
                'install/setup.bash)')

NODES = ('sim_base', 'estimator', 'controller')

if SKIP is not None:
    def test_launch_file_under_launch_testing():
        pytest.skip(SKIP)
else:
    @pytest.mark.launch_test
    def generate_test_description():
        path = os.path.join(SHARE, 'launch', 'active_sfm_lines.launch.py')
        return launch.LaunchDescription([
            IncludeLaunchDescription(PythonLaunchDescriptionSource(path),
                                     launch_arguments={'sim': 'true'}.items()),
            launch_testing.actions.ReadyToTest(),
        ])

    class TestLaunchedLoop(unittest.TestCase):

        def test_nodes_report_and_the_loop_runs(self):
            ctx = rclpy.Context()
            rclpy.init(context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            node = rclpy.create_node('launch_test_probe', context=ctx)
            ex.add_node(node)
            names, counts = set(), {'estimates': 0, 'cmd_vel': 0}

            def count(key):
                def cb(_msg):
                    counts[key] += 1
                return cb
            node.create_subscription(DiagnosticArray, '/diagnostics',
                                     lambda m: names.update(s.name for s in m.status), 10)
            node.create_subscription(PointCloud2, 'lines/estimates', count('estimates'), 10)
            node.create_subscription(Twist, 'cmd_vel', count('cmd_vel'), 10)

            def reporting():
                return {n.split(':')[0] for n in names}
            try:
                t_end = time.monotonic() + 60.0
                while time.monotonic() < t_end and not (
                        set(NODES) <= reporting() and min(counts.values()) > 20):
                    ex.spin_once(timeout_sec=0.1)
                self.assertTrue(set(NODES) <= reporting(), f'on /diagnostics: {sorted(names)}')
                self.assertNotIn('line_tracker', reporting())
                self.assertGreater(counts['estimates'], 20, counts)
                self.assertGreater(counts['cmd_vel'], 20, counts)
            finally:
                ex.shutdown()
                node.destroy_node()
                rclpy.try_shutdown(context=ctx)

    @launch_testing.post_shutdown_test()
    class TestShutdown(unittest.TestCase):

        def test_exit_codes(self, proc_info):
            launch_testing.asserts.assertExitCodes(proc_info)
