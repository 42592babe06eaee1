"""Node interfaces: every parameter documented and ranged, runtime changes, tracker topics."""

from rcl_interfaces.msg import ParameterType
import pytest
from rclpy.parameter import Parameter

from active_sfm_lines.ros.nodes.controller import ControllerNode
from active_sfm_lines.ros.nodes.estimator import EstimatorNode
from active_sfm_lines.ros.nodes.line_tracker import LineTrackerNode
from active_sfm_lines.ros.nodes.sim_base import SimBaseNode

rclpy = pytest.importorskip('rclpy')

NUMERIC = (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER)


@pytest.fixture
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.try_shutdown(context=c)


@pytest.mark.parametrize('cls', [EstimatorNode, ControllerNode, SimBaseNode, LineTrackerNode])
def test_every_parameter_has_description_and_range(ctx, cls):
    node = cls(context=ctx)
    try:
        names = [n for n in node._parameters if n != 'use_sim_time']
        assert names
        for d in node.describe_parameters(names):
            assert d.description, d.name
            if d.type in NUMERIC:
                assert d.floating_point_range or d.integer_range, d.name
    finally:
        node.destroy_node()


def test_runtime_changes_applied_or_refused_with_reason(ctx):
    est, ctl = EstimatorNode(context=ctx), ControllerNode(context=ctx)
    try:
        r = est.set_parameters([Parameter('alpha', value=123.0)])[0]
        assert r.successful and est.core.alpha == 123.0
        for bad in (Parameter('alpha', value=-1.0), Parameter('alpha', value=1e9),
                    Parameter('max_substep', value=0.01)):          # read-only
            r = est.set_parameters([bad])[0]
            assert not r.successful and r.reason
        assert est.core.alpha == 123.0
        r = ctl.set_parameters([Parameter('k1', value=3.0), Parameter('speed_max', value=0.7),
                                Parameter('sigma_des', value=[0.2, 0.5])])
        assert all(x.successful for x in r)
        assert ctl.core.law.k1 == 3.0 and ctl.core.speed_max == 0.7
        assert list(ctl.core.law.sigma_des) == [0.2, 0.5]
        for bad in (Parameter('sigma_des', value=[0.5, 0.2]), Parameter('k2', value=0.0),
                    Parameter('start_speed', value=1.0), Parameter('variant', value='x')):
            r = ctl.set_parameters([bad])[0]
            assert not r.successful and r.reason, bad.name
        assert list(ctl.core.law.sigma_des) == [0.2, 0.5] and ctl.core.law.variant == 'bounded'
    finally:
        est.destroy_node()
        ctl.destroy_node()


def test_line_tracker_topics(ctx):
    node = LineTrackerNode(context=ctx)
    try:
        subs = {s.topic_name for s in node.subscriptions}
        assert {'/camera/image_raw', '/camera/camera_info'} <= subs
        assert '/lines/normals' in {p.topic_name for p in node.publishers}
    finally:
        node.destroy_node()


def test_launch_file_and_configs_are_consistent():
    """The launch file compiles; every config file names its node and only declared params."""
    import os

    import yaml

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = open(os.path.join(root, 'launch', 'active_sfm_lines.launch.py')).read()
    compile(src, 'active_sfm_lines.launch.py', 'exec')
    c = rclpy.Context()
    rclpy.init(context=c)
    try:
        for name, cls in (('estimator', EstimatorNode), ('controller', ControllerNode),
                          ('sim_base', SimBaseNode), ('line_tracker', LineTrackerNode)):
            with open(os.path.join(root, 'config', name + '.yaml')) as f:
                doc = yaml.safe_load(f)
            params = doc[name]['ros__parameters']
            node = cls(context=c)
            try:
                unknown = set(params) - set(node._parameters)
                assert not unknown, (name, unknown)
            finally:
                node.destroy_node()
    finally:
        rclpy.try_shutdown(context=c)
