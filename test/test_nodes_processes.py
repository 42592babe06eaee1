"""The nodes as separate OS processes through their console scripts and config/*.yaml.

Checks that cmd_vel, odom, normals and estimates flow and the error falls; changes alpha at
run time through the parameter service (what ``ros2 param set`` does) and sees it applied;
an out-of-range value is refused; SIGINT and SIGTERM shut the nodes down cleanly and the
controller's last command is zero.
"""

import os
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from sensor_msgs.msg import PointCloud2

from active_sfm_lines.ros import msgs
from active_sfm_lines.core.geometry import line_error
from active_sfm_lines.ros.nodes.common import OUT_QOS, SENSOR_QOS
from active_sfm_lines.ros.loop import config_file

PACKAGE = 'active_sfm_lines'
NODES = ('sim_base', 'estimator', 'controller')
#: one line; the base starts moving 3 s after the first command, so that the probe has
#: discovered every publisher before the error starts to fall (DDS discovery between
#: processes can take a second or two)
SIM_ARGS = ['-p', 'n_lines:=1', '-p', 'start_delay:=3.0']
#: The probe's queue of estimates and ground truth, whose pairs judge the loop: deep enough for
#: all of the test's messages, so that a probe whose executor falls behind (a loaded machine)
#: pairs them late rather than loses them (reliable, as the nodes' OUT_QOS). The other topics
#: keep the nodes' shallow queues: their newest message is what the test looks at.
PROBE_RECORD = QoSProfile(depth=5000)


def _script_dirs():
    """Where the console scripts may be, in the order they are looked up.

    ``colcon build`` installs them in ``<prefix>/lib/active_sfm_lines`` (setup.cfg), which
    ``colcon test`` does not put on PATH: the prefix comes from the ament index, then this
    Python's prefix; ``pip install`` puts them next to the interpreter; then PATH.
    """
    dirs = []
    try:
        from ament_index_python.packages import get_package_prefix
        dirs.append(os.path.join(get_package_prefix(PACKAGE), 'lib', PACKAGE))
    except (ImportError, KeyError, OSError, ValueError):   # not in an index, or none set
        pass
    dirs += [os.path.join(sys.prefix, 'lib', PACKAGE), os.path.dirname(sys.executable)]
    return dirs + os.environ.get('PATH', '').split(os.pathsep)


def _script(name):
    for d in _script_dirs():
        path = os.path.join(d, name)
        if d and os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    return None


def _skip_without(names):
    missing = [n for n in names if _script(n) is None]
    if missing:
        pytest.skip(f'console scripts {missing} not found in {_script_dirs()[:3]} nor on PATH '
                    '(pip install ., or colcon build and source install/setup.bash)')


def _priority():
    """In the child: nice -10 where allowed (root), as a robot runs its control loop.

    The loop runs on the wall clock in separate processes; on a machine loaded by other
    work (two test suites side by side) its timers starve at equal priority and it gets
    fewer messages per second of stamps. Without the right to raise priority: unchanged.
    Returns whether it was raised.
    """
    try:
        os.nice(-10)
    except OSError:
        return False
    return True


@pytest.fixture
def probe_priority():
    """Run the test's own thread at the nodes' priority (nice -10 where allowed).

    With PROBE_RECORD, what keeps the loop's record whole on a loaded machine: two copies of
    this test at once beside two busy loops and a numpy test gave 26 to 47 pairs of estimate
    and truth in 8 s of stamps (240 made) at equal priority and depth 10, 21 to 94 at this
    priority, 242 to 259 with both (six runs each).
    Threads the DDS middleware starts inherit it; the niceness is restored afterwards.
    """
    raised = _priority()
    yield
    if raised:
        os.nice(10)


@pytest.fixture
def processes(tmp_path):
    _skip_without(NODES)
    print('scripts: ' + ', '.join(_script(n) for n in NODES))
    procs = {}

    def start(n):
        log = tmp_path / f'{n}.log'
        fh = open(log, 'w')
        procs[n] = subprocess.Popen(
            [_script(n), '--ros-args', '--params-file', config_file(n), '-p',
             'use_sim_time:=false'] + (SIM_ARGS if n == 'sim_base' else []),
            env=dict(os.environ), stdout=fh, stderr=subprocess.STDOUT, preexec_fn=_priority)
        procs[n].log, procs[n].fh = log, fh
    procs['start'] = start
    yield procs
    procs.pop('start')
    for p in procs.values():
        if p.poll() is None:
            p.kill()
            p.wait(5)
        p.fh.close()


class Probe(Node):

    def __init__(self, context):
        super().__init__('probe', context=context)
        self.n = {'cmd_vel': 0, 'odom': 0, 'normals': 0, 'estimates': 0}
        self.cmd = []
        self.truth, self.est = {}, {}
        self.status = []
        self.create_subscription(Twist, 'cmd_vel', self._cmd, OUT_QOS)   # reliable, as a base
        self.create_subscription(Odometry, 'odom', lambda m: self._count('odom'), SENSOR_QOS)
        self.create_subscription(PointCloud2, 'lines/normals', lambda m: self._count('normals'),
                                 SENSOR_QOS)
        self.create_subscription(PointCloud2, 'lines/estimates', self._est, PROBE_RECORD)
        self.create_subscription(PointCloud2, 'ground_truth/lines', self._truth, PROBE_RECORD)
        self.create_subscription(DiagnosticArray, 'active_sfm/status', self._status, OUT_QOS)

    def _count(self, k):
        self.n[k] += 1

    def _cmd(self, m):
        self._count('cmd_vel')
        self.cmd.append((m.linear.x, m.linear.y, m.angular.z))

    def _est(self, m):
        self._count('estimates')
        self.est[msgs.stamp_to_sec(m.header.stamp)] = msgs.cloud_to_estimates(m)

    def _truth(self, m):
        self.truth[msgs.stamp_to_sec(m.header.stamp)] = msgs.cloud_to_estimates(m)

    def _status(self, m):
        if m.status and m.status[0].name == 'estimator':
            self.status.append({kv.key: kv.value for kv in m.status[0].values})

    def errors(self):
        out = []
        for s in sorted(set(self.truth) & set(self.est)):
            _, d, h, l = self.truth[s]
            _, de, he, le = self.est[s]
            out.append((s, float(line_error(d[0], l[0], h[0], de[0], le[0], he[0]))))
        return np.array(out)


def _spin(ex, seconds, until=None):
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        ex.spin_once(timeout_sec=0.02)
        if until is not None and until():
            return True
    return False


def _set(ex, client, name, value):
    p = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=float(value)))
    fut = client.set_parameters([p])
    _spin(ex, 10.0, fut.done)
    assert fut.done(), f'no answer from set_parameters({name})'
    return fut.result().results[0]


def test_separate_processes_flow_param_change_and_shutdown(probe_priority, processes):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    probe = Probe(ctx)
    ex.add_node(probe)
    try:
        # estimator and controller first; sim_base once the probe sees them, so that the
        # probe records the estimates from the very first normals on
        processes['start']('estimator')
        processes['start']('controller')
        client = AsyncParameterClient(probe, 'estimator')
        assert _spin(ex, 30.0, lambda: client.services_are_ready()), 'estimator not up'
        assert _spin(ex, 30.0, lambda: probe.count_publishers('lines/estimates') > 0
                     and probe.count_publishers('cmd_vel') > 0)
        _spin(ex, 0.5)
        processes['start']('sim_base')
        assert _spin(ex, 30.0, lambda: all(v > 20 for v in probe.n.values())
                     and len(probe.truth) > 20), probe.n
        # 8 s more of the robot's time, by the stamps of the estimates (wall time only
        # bounds the wait: a loaded machine takes longer, it does not give fewer estimates)
        t_est = max(probe.est)
        assert _spin(ex, 60.0, lambda: max(probe.est) - t_est >= 8.0), max(probe.est) - t_est
        err = probe.errors()
        assert len(err) > 100, (probe.n, len(probe.truth), len(probe.est))
        first, last = err[:15, 1].mean(), err[-15:, 1].mean()
        print(f'processes: counts {probe.n}, error first 0.5 s {first:.3g}, '
              f'last 0.5 s {last:.3g}')
        assert last < 0.1 * first and last < 0.05
        # runtime change of alpha: applied ...
        r = _set(ex, client, 'alpha', 500.0)
        assert r.successful, r.reason
        # (the probe may be behind: wait for the status that shows it, bounded)
        assert _spin(ex, 20.0, lambda: probe.status
                     and float(probe.status[-1]['alpha']) == pytest.approx(500.0))
        got = client.get_parameters(['alpha'])
        _spin(ex, 5.0, got.done)
        assert got.result().values[0].double_value == 500.0
        # ... and an out-of-range value refused with a reason, nothing changed
        r = _set(ex, client, 'alpha', -3.0)
        assert not r.successful and r.reason
        n0 = len(probe.status)
        _spin(ex, 5.0, lambda: len(probe.status) > n0 + 3)
        assert float(probe.status[-1]['alpha']) == pytest.approx(500.0)
        ctl = AsyncParameterClient(probe, 'controller')
        assert _spin(ex, 10.0, lambda: ctl.services_are_ready())
        r = _set(ex, ctl, 'speed_max', 100.0)
        assert not r.successful and r.reason
        r = _set(ex, ctl, 'k1', 2.0)
        assert r.successful
        # clean shutdown: SIGINT for the controller (last command zero), SIGTERM for the rest
        n_cmd = len(probe.cmd)
        processes['controller'].send_signal(signal.SIGINT)
        assert processes['controller'].wait(10) == 0
        _spin(ex, 10.0, lambda: len(probe.cmd) > n_cmd and probe.cmd[-1] == (0.0, 0.0, 0.0))
        assert len(probe.cmd) > n_cmd and probe.cmd[-1] == (0.0, 0.0, 0.0)
        for n in ('sim_base', 'estimator'):
            processes[n].send_signal(signal.SIGTERM)
            assert processes[n].wait(10) == 0
        for n, p in processes.items():
            if n == 'start':
                continue
            out = p.log.read_text()
            assert 'Traceback' not in out, f'{n}:\n{out}'
    finally:
        ex.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_console_scripts_report_bad_parameters_in_one_line(tmp_path):
    """A wrong type exits 2 with one line; an integer is a double; an unknown name a warning."""
    _skip_without(['estimator'])
    bad = tmp_path / 'bad.yaml'
    bad.write_text('estimator:\n  ros__parameters:\n    alpha: abc\n')
    r = subprocess.run([_script('estimator'), '--ros-args', '--params-file', str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.strip() == ("estimator: cannot start: estimator parameter alpha must be a "
                                "number, got 'abc'"), r.stderr
    assert 'Traceback' not in r.stdout + r.stderr
    mine = tmp_path / 'mine.yaml'
    mine.write_text('estimator:\n  ros__parameters:\n    alpha: 300\n    alpah: 500\n')
    p = subprocess.Popen([_script('estimator'), '--ros-args', '--params-file', str(mine)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        t_end = time.monotonic() + 30.0
        while time.monotonic() < t_end:
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
            if 'estimator ready' in line:
                break
        out = ''.join(lines)
        assert "unknown estimator parameter 'alpah'" in out and "did you mean 'alpha'" in out
        assert 'estimator ready (method observer, alpha 300)' in out, out
        p.send_signal(signal.SIGINT)
        rest = p.communicate(timeout=60)[0]      # a hang guard: shutdown is slow under load
        assert p.returncode == 0, out + rest
        assert 'Traceback' not in out + rest
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
        p.stdout.close()


def test_node_stops_on_sigint_right_after_ready_even_if_started_ignoring_it(tmp_path):
    """A SIGINT sent on the 'ready' line stops a node that inherited SIGINT ignored.

    ``estimator &`` in a script starts it so; the node's handler must be in place before
    that line (exit 0, no hang).
    """
    _skip_without(['estimator'])
    for _ in range(3):
        p = subprocess.Popen([_script('estimator')], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
        try:
            lines = []
            for line in p.stdout:
                lines.append(line)
                if 'estimator ready' in line:
                    break
            p.send_signal(signal.SIGINT)
            rest = p.communicate(timeout=60)[0]       # a hang guard
            assert p.returncode == 0, ''.join(lines) + rest
        finally:
            if p.poll() is None:
                p.kill()
                p.wait(5)
