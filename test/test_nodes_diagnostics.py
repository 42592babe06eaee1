"""/diagnostics and the rate of the detail topic, with the four nodes in one process.

sim_base (image mode) -> line_tracker -> estimator -> controller -> sim_base, every node on
simulated time (``use_sim_time``) driven by :class:`stepping.Stepper`'s /clock in steps of at
most 10 ms (from timer to timer), each step settled (every node has seen it, no timer is
due, every message handled), in a context that discovers no other process: rates are
judged by the message stamps (simulated time), never by wall time.

Checks: one DiagnosticStatus per message and per node on /diagnostics, named
``'<node name>: <task>'`` with the node's fully qualified name as hardware_id, about 1 Hz
(every interval 1 s to within one clock step, stamps = the node clock); each node's last
summary says the loop works; ``active_sfm/status`` from the estimator and from the
controller is never more frequent than 10 Hz by its stamps, and is published (about 10 Hz).
"""

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from active_sfm_lines.ros.diagnostics import stamp_ns, StampThrottle  # noqa: E402
from active_sfm_lines.ros.nodes.common import OUT_QOS  # noqa: E402
from active_sfm_lines.ros.nodes.controller import ControllerNode  # noqa: E402
from active_sfm_lines.ros.nodes.estimator import EstimatorNode  # noqa: E402
from active_sfm_lines.ros.nodes.line_tracker import LineTrackerNode  # noqa: E402
from active_sfm_lines.ros.nodes.sim_base import SimBaseNode  # noqa: E402
from active_sfm_lines.ros.paths import config_file  # noqa: E402
from active_sfm_lines.ros.stepping import isolated_context, Stepper  # noqa: E402

T0 = 100.0          # simulated start time (s); the clock jumps there from 0
STEP = 0.01         # simulated seconds per clock message
DURATION = 7.0      # simulated seconds (the diagonal line leaves the image at about 8 s)
NS = 1_000_000_000
NAMES = {'sim_base': 'sim_base: simulated base', 'line_tracker': 'line_tracker: line tracking',
         'estimator': 'estimator: line estimation', 'controller': 'controller: control'}


class Listener(Node):
    """Records /diagnostics and active_sfm/status."""

    def __init__(self, context):
        super().__init__('diagnostics_listener', context=context)
        self.diag, self.detail = [], []
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diag.append(m), OUT_QOS)
        self.create_subscription(DiagnosticArray, 'active_sfm/status',
                                 lambda m: self.detail.append(m), OUT_QOS)


def _stamp(t):
    return int(round(t * NS))


def _intervals(stamps):
    return [b - a for a, b in zip(stamps, stamps[1:])]


def test_stamp_throttle_is_exact_in_nanoseconds():
    thr = StampThrottle(0.1)
    ns = [0, 99_999_999, 100_000_000, 150_000_000, 199_999_999, 200_000_000, 50_000_000]
    got = [thr.due(Time(sec=s // NS, nanosec=s % NS)) for s in ns]
    # the last one is earlier than the last let through: the clock went back, start over
    assert got == [True, False, True, False, False, True, True]
    assert not thr.due(Time(sec=0, nanosec=100_000_000), period=0.2)
    assert thr.due(Time(sec=0, nanosec=250_000_000), period=0.2)


def test_diagnostics_one_status_per_node_at_1_hz_and_detail_at_most_10_hz():
    args = ['--ros-args']
    for n in NAMES:
        args += ['--params-file', config_file(n)]
    ctx = isolated_context(args)
    nodes, stepper = [], None
    sim_time = [Parameter('use_sim_time', value=True)]
    try:
        lis = Listener(ctx)
        sim = SimBaseNode(context=ctx, parameter_overrides=sim_time + [
            Parameter('measurements', value='image')])
        ends = sim.world.image_endpoints(sim.camera)
        trk = LineTrackerNode(context=ctx, parameter_overrides=sim_time + [
            Parameter('endpoints', value=[float(v) for v in ends.ravel()]),
            Parameter('n_lines', value=len(ends))])
        est = EstimatorNode(context=ctx, parameter_overrides=sim_time)
        ctl = ControllerNode(context=ctx, parameter_overrides=sim_time)
        nodes = [lis, sim, trk, est, ctl]
        # the clock jumps from 0 to T0, then runs DURATION on; every step settled
        stepper = Stepper(ctx, nodes, t0=T0, max_step=STEP)
        stepper.run(DURATION)
        n_expected = int(DURATION) + 1           # T0, T0 + 1, ..., T0 + DURATION
        # ---- /diagnostics: one status per message, one name per node, ~1 Hz ---------------
        by_name = {}
        for m in lis.diag:
            assert len(m.status) == 1, [s.name for s in m.status]
            by_name.setdefault(m.status[0].name, []).append(m)
        assert set(by_name) == set(NAMES.values()), sorted(by_name)
        for node, name in NAMES.items():
            got = by_name[name]
            assert name.startswith(node + ': ')
            assert {m.status[0].hardware_id for m in got} == {'/' + node}
            # stamps: the node clock (simulated time), from the clock's jump to T0 on, once
            # a period, to within one clock step
            stamps = [stamp_ns(m.header.stamp) for m in got]
            assert len(stamps) == n_expected, (name, [s / NS for s in stamps])
            assert abs(stamps[0] - _stamp(T0)) <= _stamp(STEP), (name, stamps[0])
            dts = _intervals(stamps)
            assert all(abs(d - NS) <= _stamp(STEP) for d in dts), (name, dts)
            print(f'{name}: {len(stamps)} summaries in {DURATION:g} s, intervals '
                  f'{min(dts) / NS:.3f} to {max(dts) / NS:.3f} s, last '
                  f'{got[-1].status[0].message!r}')
        last = {node: by_name[name][-1].status[0] for node, name in NAMES.items()}
        ok = DiagnosticStatus.OK
        assert last['sim_base'].level == ok, last['sim_base']
        assert last['line_tracker'].level == ok and \
            last['line_tracker'].message == 'tracking 3 line(s)', last['line_tracker']
        assert last['estimator'].level == ok and \
            last['estimator'].message.startswith('estimating 3 line(s)'), last['estimator']
        assert last['controller'].level == ok and \
            last['controller'].message.startswith('active'), last['controller']
        # ---- active_sfm/status: never above 10 Hz by its stamps, and published ------------
        for who in ('estimator', 'controller'):
            stamps = [stamp_ns(m.header.stamp) for m in lis.detail
                      if m.status and m.status[0].name == who]
            dts = _intervals(stamps)
            print(f'active_sfm/status from {who}: {len(stamps)} in {DURATION:g} s, '
                  f'shortest interval {min(dts) / NS:.3f} s')
            assert min(dts) >= NS // 10, (who, min(dts))
            assert len(stamps) >= 0.75 * 10 * DURATION, (who, len(stamps))
    finally:
        if stepper is not None:
            stepper.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
