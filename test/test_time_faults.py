"""Fault injection on time (issue 12, item 1): future stamps, time going back, bags played twice.

Every closed loop here runs on simulated time stepped by :class:`stepping.Stepper` (each
step settled), so a run is the same on a loaded machine, and a disturbed run can be compared
message for message with the undisturbed one:

* a stamp 1e6 s ahead of the clock on odom or on lines/normals, once, 5 s into the closed
  loop: dropped (counted), the estimator goes on, and the estimates of the following 5 s are
  those of the undisturbed run, which meet the closed-loop bounds;
* the simulated clock going back (a simulator restarted with use_sim_time): the estimator
  resets once (logged), the controller forgets the inputs received "in the future", and the
  estimates of the following 5 s are those of the undisturbed first run;
* a bag played twice, offline (the stamps start over in one bag) and live (played twice on
  /clock into an estimator with use_sim_time): the second play meets the first one's bounds.
"""

import math

import numpy as np
import pytest

from active_sfm_lines.core.estimator import Estimator
from active_sfm_lines.core.metrics import convergence_time
from active_sfm_lines.core.timegate import BackwardStamp, FutureStamp, TimeGate
from active_sfm_lines.ros import msgs
from active_sfm_lines.ros.estimator_io import handle_normals, handle_odom, STREAMS
from active_sfm_lines.sim.world import SimWorld

rclpy = pytest.importorskip('rclpy')
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from active_sfm_lines.bags.bagio import BagReader, BagWriter  # noqa: E402
from active_sfm_lines.bags.record import record_demo, record_sim  # noqa: E402
from active_sfm_lines.bags.replay import replay_bag  # noqa: E402
from active_sfm_lines.core.geometry import line_error  # noqa: E402
from active_sfm_lines.ros.loop import config_file, run_loop  # noqa: E402
from geometry_helpers import final_errors  # noqa: E402
from active_sfm_lines.ros.nodes.common import OUT_QOS  # noqa: E402
from active_sfm_lines.ros.nodes.controller import ControllerNode  # noqa: E402
from active_sfm_lines.ros.nodes.estimator import EstimatorNode  # noqa: E402
from active_sfm_lines.ros.diagnostics import stamp_ns  # noqa: E402
from active_sfm_lines.ros.nodes.player import BagPlayer  # noqa: E402
from active_sfm_lines.ros.stepping import isolated_context, Stepper  # noqa: E402

CAM, BASE = 'camera_optical_frame', 'base_link'
FUTURE = 1e6          # s ahead of the clock
T_FAULT = 5.0         # s into the run


# --------------------------------------------------------------------------------------------
# The rules, ROS-free
# --------------------------------------------------------------------------------------------

def test_gate_future_backward_and_reorder_rules():
    g = TimeGate(STREAMS, max_future=1.0, max_backward=1.0)
    # with a clock: ahead by more than max_future is dropped and never becomes "previous"
    assert g.check('odometry', 10.0, now=10.0) is False
    g.accepted('odometry', 10.0)
    with pytest.raises(FutureStamp, match='ahead of the clock'):
        g.check('odometry', 10.0 + FUTURE, now=10.02)
    assert g.newest['odometry'] == 10.0 and g.future == 1
    assert g.check('odometry', 10.9, now=10.0) is False      # within max_future
    # offline (no clock): judged against the other stream's newest stamp
    with pytest.raises(FutureStamp, match='other input'):
        g.check('normals', 10.0 + FUTURE)
    assert g.check('normals', 10.5) is False
    g.accepted('normals', 10.5)
    # a small reordering passes (the estimator drops it as before); no reset
    assert g.check('odometry', 9.5) is False
    # one stray old stamp is dropped; a good one after it clears the suspicion
    with pytest.raises(BackwardStamp):
        g.check('normals', 1.0)
    assert g.check('normals', 10.6) is False
    assert g.resets == 0
    # time went back: two messages in a row far behind -> reset, the second taken
    with pytest.raises(BackwardStamp):
        g.check('odometry', 0.0)
    assert g.check('normals', 0.02) is True and g.resets == 1
    assert 'time went back' in g.last_event
    g.reset()
    assert g.newest == {'odometry': None, 'normals': None}
    # a clock jump: reset due only if the newest stamps are ahead of the new time
    g.accepted('odometry', 20.0)
    assert g.clock_jumped(19.5) is False
    assert g.clock_jumped(5.0) is True and g.resets == 2
    with pytest.raises(ValueError):
        TimeGate(max_future=0.0)
    with pytest.raises(ValueError):
        g.set_params(max_backward=math.nan)


def _passive_stream(duration, seed=1, t0=100.0):
    """[(kind, t, payload)] of a passive motion at 50 Hz odometry, 30 Hz normals."""
    w = SimWorld(n_lines=3, seed=seed)
    w.set_command([0.15, 0.1, 0.05])
    ev = sorted([(k / 50, 0) for k in range(int(duration * 50) + 1)]
                + [(k / 30, 1) for k in range(int(duration * 30) + 1)])
    out = []
    for t, kind in ev:
        w.advance(t)
        if kind == 0:
            out.append(('odom', t0 + t, w.odom_twist()))
        else:
            _, d, l, h_true = w.true_lines()
            out.append(('normals', t0 + t, (*w.normals(), (d, l, h_true))))
    return out


def _odom_msg(t, v, w):
    return msgs.odom_msg(Header(stamp=msgs.sec_to_stamp(t), frame_id='odom'), BASE,
                         np.zeros(3), v, w)


def _normals_msg(t, ids, h):
    return msgs.normals_to_cloud(Header(stamp=msgs.sec_to_stamp(t), frame_id=CAM), ids, h)


def _handle(kind, core, msg, gate):
    if kind == 'odom':
        return handle_odom(core, msg, BASE, gate)
    return handle_normals(core, msg, CAM, gate)


def _feed(stream, core, gate, inject=None):
    """Feed the stream through estimator_io: ({t: errors (3,)}, messages rejected)."""
    out, rejected = {}, 0
    for kind, t, p in stream:
        if inject is not None and inject == (kind, t):
            bad = (_odom_msg(t + FUTURE, *p) if kind == 'odom'
                   else _normals_msg(t + FUTURE, *p[:2]))
            if gate is None:
                _handle(kind, core, bad, None)        # accepted: nothing checks
            else:
                with pytest.raises(FutureStamp):
                    _handle(kind, core, bad, gate)
        msg = _odom_msg(t, *p) if kind == 'odom' else _normals_msg(t, *p[:2])
        try:
            r = _handle(kind, core, msg, gate)
        except ValueError:
            rejected += 1
            continue
        if kind == 'normals':
            d, l, h = p[2]
            out[t] = line_error(d, l, h, r[2]['d'], r[2]['l'], r[2]['h'])
    return out, rejected


@pytest.mark.parametrize('stream', ['odom', 'normals'])
def test_future_stamp_offline_is_dropped_and_changes_nothing(stream):
    """estimator_io without a clock (the replay's path): one future stamp on each input."""
    s = _passive_stream(8.0)
    ref, n_ref = _feed(s, Estimator(), TimeGate(STREAMS))
    t_bad = next(t for k, t, _ in s if k == stream and t >= 100.0 + 3.0)
    gate = TimeGate(STREAMS)
    got, n_got = _feed(s, Estimator(), gate, inject=(stream, t_bad))
    assert gate.future == 1 and gate.resets == 0 and n_got == n_ref == 0
    assert sorted(got) == sorted(ref)
    assert all(np.array_equal(got[t], ref[t]) for t in ref)
    final = np.max([ref[t] for t in ref if t >= t_bad + 4.0], axis=0)
    print(f'future {stream} stamp offline: largest error over the last second {final}')
    # without the gate, the same stamp freezes the estimator (the fault is real)
    _, n_frozen = _feed(s, Estimator(), None, inject=(stream, t_bad))
    assert n_frozen > 100


def _bag_twice(src, dst):
    """Write ``src`` twice into ``dst``: the second copy's stamps start over (log time on)."""
    with BagReader(src) as rd:
        topics = rd.topics()
        items = list(rd.messages(list(topics), raw=True))
    span = items[-1][1] - items[0][1] + 1_000_000_000
    with BagWriter(dst) as w:
        for name, msgtype in topics.items():
            w.add_topic(name, msgtype)
        for k in range(2):
            for topic, log_ns, data in items:
                w.write(topic, log_ns + k * span, bytes(data))
    return items[0][1] + span


def _parts(res, split_ns):
    """Per part (before / after split_ns), per id: (t relative to the part's start, error)."""
    parts = [{}, {}]
    t_first = [None, None]
    for log_ns, _, t, r in res.est:
        k = int(log_ns >= split_ns)
        t_first[k] = t if t_first[k] is None else t_first[k]
        for j, i in enumerate(r['ids'].tolist()):
            truth = res.truth[t]
            ti = truth[0].tolist().index(i)
            e = line_error(truth[1][ti], truth[2][ti], truth[3][ti], r['d'][j], r['l'][j],
                           r['h'][j])
            parts[k].setdefault(i, []).append((t - t_first[k], float(e)))
    return [{i: np.array(v) for i, v in p.items()} for p in parts]


def test_offline_replay_of_a_bag_whose_stamps_start_over(tmp_path):
    """Both parts of the bag are estimated; the second meets the first one's bounds."""
    src, dst = tmp_path / 'sim', tmp_path / 'twice'
    record_sim(src, duration=6.0, seed=3)
    split = _bag_twice(src, dst)
    once = replay_bag(src)
    res = replay_bag(dst)
    assert len(res.time_resets) == 1 and 'time went back' in res.time_resets[0]
    assert res.dropped['odometry'] + res.dropped['normals'] == 1    # held back, fed later
    first, second = _parts(res, split)
    assert sorted(first) == sorted(second) == [0, 1, 2]
    assert len(res.est) >= 2 * len(once.est) - 1
    for i in first:
        (t1, e1), (t2, e2) = first[i].T, second[i].T
        # the first message back in time was held back, then fed first after the reset: the
        # second part is the first one again (without the estimate of a held normals message)
        n = len(t2)
        assert n >= len(t1) - 1
        print(f'line {i}: {n} estimates after the reset, final error {e1[-1]:.4g} / '
              f'{e2[-1]:.4g} (first / second part)')
        assert np.array_equal(e1[len(t1) - n:], e2)
        assert np.allclose(t1[len(t1) - n:] - t1[len(t1) - n], t2 - t2[0])


# --------------------------------------------------------------------------------------------
# Closed loop over DDS on simulated time: a future stamp on each stream
# --------------------------------------------------------------------------------------------

class Injector(Node):
    """Publishes, when told, one message stamped far ahead of its clock."""

    def __init__(self, context, stream):
        super().__init__('future_injector', context=context)
        self.stream = stream
        self.pub = self.create_publisher(Odometry if stream == 'odom' else PointCloud2,
                                         'odom' if stream == 'odom' else 'lines/normals',
                                         OUT_QOS)
        self.fired = None

    def fire(self):
        t = self.get_clock().now().nanoseconds * 1e-9
        if self.stream == 'odom':
            self.pub.publish(_odom_msg(t + FUTURE, [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]))
        else:
            self.pub.publish(_normals_msg(t + FUTURE, [0, 1, 2], np.eye(3)))
        self.fired = t


def _check(rec, horizon=10.0, threshold=0.02):
    errs = rec.errors()
    assert sorted(errs) == [0, 1, 2]
    out = {}
    for i, (t, e) in errs.items():
        assert np.all(np.isfinite(e))
        keep = t <= horizon
        out[i] = (float(e[keep][-1]), float(convergence_time(t[keep], e[keep], threshold)))
    for i, (e, ct) in out.items():
        assert e < threshold and np.isfinite(ct) and ct <= horizon, (i, e, ct)
    return out


@pytest.fixture(scope='module')
def undisturbed():
    return run_loop(10.4, sim={'n_lines': 3}, clock='sim')


@pytest.mark.parametrize('stream', ['odom', 'normals'])
def test_future_stamp_in_the_closed_loop(stream, undisturbed):
    seen = {}

    def on_spin(t, nodes):
        if t >= T_FAULT and 'fired' not in seen:
            nodes[-1].fire()
            seen['fired'] = t
        seen['est'], seen['ctl'] = nodes[2], nodes[3]
    rec = run_loop(10.4, sim={'n_lines': 3}, clock='sim', on_spin=on_spin,
                   extra_nodes=(lambda ctx: Injector(ctx, stream),))
    est, ctl = seen['est'], seen['ctl']
    assert est.gate.future == 1 and est.dropped == 1 and est.gate.resets == 0
    assert ctl.gate.future == 1
    ref, got = undisturbed.errors(), rec.errors()
    n_after = 0
    for i in ref:
        t_r, e_r = ref[i]
        t_g, e_g = got[i]
        after = t_r >= seen['fired'] - min(undisturbed.truth)
        assert np.array_equal(t_g, t_r)
        assert np.array_equal(e_g[after], e_r[after]), i     # the same estimates after it
        n_after += int(after.sum())
    assert n_after >= 3 * 30 * 5
    out = _check(rec)
    print(f'future {stream} stamp at {seen["fired"]:.2f}: {n_after} estimates after it '
          f'identical to the undisturbed run; (final error, convergence time) {out}')


# --------------------------------------------------------------------------------------------
# The simulated clock goes back (use_sim_time)
# --------------------------------------------------------------------------------------------

class Feeder(Node):
    """A passive motion on its own timers: odom 50 Hz, normals and truth 30 Hz."""

    def __init__(self, context):
        super().__init__('feeder', context=context,
                         parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.pub_o = self.create_publisher(Odometry, 'odom', OUT_QOS)
        self.pub_n = self.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
        self.truth = {}
        self.world, self.timers_ = None, []

    def start(self):
        """Start the motion from rest, the timers from now (the same phase at every start)."""
        for tm in self.timers_:
            self.destroy_timer(tm)
        self.world = None
        self.timers_ = [self.create_timer(0.02, self._odom),
                        self.create_timer(1 / 30, self._normals)]

    def _advance(self):
        t = self.get_clock().now().nanoseconds * 1e-9
        if self.world is None:
            self.world = SimWorld(n_lines=3, seed=2)
            self.world.set_command([0.15, 0.1, 0.05])
            self.t0 = t
        self.world.advance(t - self.t0)
        return t

    def _odom(self):
        t = self._advance()
        self.pub_o.publish(_odom_msg(t, *self.world.odom_twist()))

    def _normals(self):
        t = self._advance()
        _, d, l, h = self.world.true_lines()
        m = _normals_msg(t, *self.world.normals())
        self.truth[stamp_ns(m.header.stamp)] = (d, l, h)
        self.pub_n.publish(m)


class Collector(Node):
    def __init__(self, context):
        super().__init__('collector', context=context)
        self.parts = [{}]
        self.create_subscription(PointCloud2, 'lines/estimates', self._est, OUT_QOS)

    def _est(self, m):
        self.parts[-1][stamp_ns(m.header.stamp)] = msgs.cloud_to_estimates(m)


def test_clock_going_back_resets_once_and_estimates_like_the_first_run(capfd):
    ctx = isolated_context(['--ros-args', '--params-file', config_file('estimator'),
                            '--params-file', config_file('controller')])
    nodes, stepper = [], None
    try:
        feeder, col = Feeder(ctx), Collector(ctx)
        est, ctl = EstimatorNode(context=ctx), ControllerNode(context=ctx)
        nodes = [feeder, est, ctl, col]
        stepper = Stepper(ctx, nodes, t0=100.0)
        feeder.start()
        stepper.run(6.0)
        state_1 = ctl.last_out['state']
        assert est.gate.resets == 0
        # the simulator restarts: the clock goes back to the start, the motion starts over
        col.parts.append({})
        stepper.set_time(stepper.t0_ns)
        feeder.start()
        assert est.gate.resets == 1 and est.core.observer.obs.n_lines == 0   # reset at the jump
        assert ctl.core.stale(stepper.now_ns * 1e-9) == ['normals', 'estimates', 'odom']
        stepper.run(6.0)
        state_2 = ctl.last_out['state']
    finally:
        if stepper is not None:
            stepper.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    err = capfd.readouterr().err
    # logged once by each node
    assert err.count('[estimator]: the clock went back') == 1, err
    assert err.count('[controller]: the clock went back') == 1, err
    assert est.gate.resets == 1 and est.dropped == 0
    first, second = col.parts
    assert len(first) > 150 and sorted(second) == sorted(first)
    for t in second:                       # the same estimates, stamp for stamp
        for a, b in zip(first[t], second[t]):
            assert np.array_equal(a, b), t
    # the 5 s after the jump are the undisturbed run's first 5 s: the estimates converge
    # (a passive motion: line 1 is the least excited)
    t0 = min(second)
    errs = []
    for t in sorted(second):
        if t - t0 <= 5 * 10 ** 9:
            ids, d, h, l = second[t]
            dt, lt, ht = feeder.truth[t]
            errs.append(line_error(dt, lt, ht, d, l, h))
    errs = np.array(errs)
    print(f'after the jump: errors {errs[0]} -> {errs[-1]} in 5 s, controller {state_1} / '
          f'{state_2}')
    assert np.all(np.isfinite(errs)) and np.all(errs[-1] < 0.25 * errs[0])
    assert errs[-1][0] < 0.01 and errs[-1][2] < 0.01
    assert state_1 == state_2 == 'active'


# --------------------------------------------------------------------------------------------
# A bag played twice into an estimator with use_sim_time
# --------------------------------------------------------------------------------------------

def test_bag_played_twice_live_with_use_sim_time(tmp_path, capfd):
    bag = tmp_path / 'demo'
    record_demo(bag, duration=5.0, sim={'n_lines': 3, 'seed': 0}, clock='sim')
    with BagReader(bag) as rd:
        live = {stamp_ns(m.header.stamp): msgs.cloud_to_estimates(m)
                for _, _, m in rd.messages(['lines/estimates'])}
        truth = {stamp_ns(m.header.stamp): msgs.cloud_to_estimates(m)
                 for _, _, m in rd.messages(['ground_truth/lines'])}
    ctx = isolated_context(['--ros-args', '--params-file', config_file('estimator')])
    nodes, stepper, readers = [], None, []
    try:
        est, col = EstimatorNode(context=ctx), Collector(ctx)
        players = []
        for k in range(2):
            readers.append(BagReader(bag))
            players.append(BagPlayer(readers[-1], topics=['odom', 'lines/normals'],
                                     clock=False, context=ctx, node_name=f'player_{k}'))
        nodes = [est, col] + players
        stepper = Stepper(ctx, nodes, t0=1.0)
        played = [players[0].run_stepped(stepper)]
        col.parts.append({})
        played.append(players[1].run_stepped(stepper))
    finally:
        if stepper is not None:
            stepper.shutdown()
        for n in nodes:
            n.destroy_node()
        for r in readers:
            r.close()
        rclpy.try_shutdown(context=ctx)
    err = capfd.readouterr().err
    assert err.count('[estimator]: the clock went back') == 1, err
    assert est.gate.resets == 1 and est.dropped == 0
    assert played[0] == played[1] and played[0]['lines/normals'] == 150
    first, second = col.parts
    assert sorted(first) == sorted(second) and len(first) == 150
    for t in second:
        for a, b in zip(first[t], second[t]):
            assert np.array_equal(a, b), t
    e_live = final_errors(live, truth)
    e_play = [final_errors(p, truth) for p in (first, second)]
    print(f'bag played twice live: final errors {e_play} (live run {e_live})')
    assert sorted(e_live) == [0, 1, 2]
    for e in e_play:
        for i in e_live:
            assert e[i] == pytest.approx(e_live[i], rel=0.10)
