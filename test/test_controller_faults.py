"""Fault injection on the controller (issue 12, item 2).

* ``max_duration`` counts the time in motion only: a base that waited (inputs gone) longer
  than ``max_duration`` moves again when the inputs come back; ``done`` is logged, latched
  in the status (zero command) and left by the ``~/restart`` service or a larger
  ``max_duration``;
* a second publisher on lines/normals with ids of its own neither stops nor restarts the
  motion (only ids present in the estimates start or stop a motion).

The closed loops run on simulated time (:class:`stepping.Stepper`): the same on any load.
"""

import numpy as np
import pytest

from active_sfm_lines.core.supervisor import Controller
from active_sfm_lines.sim.world import SimWorld

rclpy = pytest.importorskip('rclpy')
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from active_sfm_lines.core.metrics import convergence_time  # noqa: E402
from active_sfm_lines.ros import msgs  # noqa: E402
from active_sfm_lines.ros.loop import run_loop  # noqa: E402
from active_sfm_lines.ros.nodes.common import OUT_QOS  # noqa: E402

MOVING = ('starting', 'active')


def _inputs(c, w, t):
    i, h = w.normals()
    _, d, l, _ = w.true_lines()
    c.set_normals(t, i, h)
    c.set_estimates(t, t, i, d / l[:, None])
    c.set_odom(t)


@pytest.mark.parametrize('variant', ['bounded', 'passive', 'information'])
def test_core_counts_motion_only_latches_done_and_restarts(variant):
    w = SimWorld(n_lines=1)
    c = Controller(max_duration=2.0, input_timeout=0.1, variant=variant)
    states = {}
    for k in range(500):                       # 10 s at 50 Hz
        t = k * 0.02
        if not 1.0 <= t < 5.0:                 # inputs gone for 4 s, longer than max_duration
            _inputs(c, w, t)
        states[round(t, 2)] = c.step(t)['state']
        if k == 350:
            assert c.restart() == 'done'
    assert states[0.5] in MOVING and states[2.0] == 'waiting'
    assert states[5.2] in MOVING               # moves again after waiting past max_duration
    done = [t for t, s in states.items() if s == 'done']
    # 2 s of motion in all: 1.1 s until the inputs were stale, 0.9 s after they came back
    assert 5.85 < done[0] < 5.95, done[0]
    assert all(states[t] == 'done' for t in states if done[0] <= t < 7.0)   # latched
    assert states[7.1] in MOVING and states[9.9] == 'done'
    # a larger max_duration leaves done; a smaller one does not
    c.set_params(max_duration=1.5)
    assert c.state == 'done'
    c.set_params(max_duration=5.0)
    assert c.state == 'waiting' and c.motion_time == pytest.approx(2.0, abs=0.03)


def test_core_only_ids_with_estimates_start_or_stop_a_motion():
    w = SimWorld(n_lines=3)
    c = Controller()
    foreign_h = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    states = []
    for k in range(300):
        t = k * 0.02
        _inputs(c, w, t)
        if k % 3 == 1:                          # another publisher, other ids, no estimate
            c.set_normals(t + 0.001, [100, 101], foreign_h)
        states.append(c.step(t + 0.002)['state'])
    assert states[-1] == 'active' and states.count('starting') == states.index('active')
    # the foreign ids alone never start a motion
    c = Controller()
    for k in range(50):
        t = k * 0.02
        c.set_normals(t, [100, 101], foreign_h)
        _, d, l, _ = w.true_lines()
        c.set_estimates(t, t, [0, 1, 2], d / l[:, None])
        c.set_odom(t)
        out = c.step(t)
        assert out['state'] == 'waiting' and 'no line' in out['reason']


class Restarter(Node):
    def __init__(self, context):
        super().__init__('restarter', context=context)
        self.client = self.create_client(Trigger, 'controller/restart')
        self.future = None

    def call(self):
        self.future = self.client.call_async(Trigger.Request())


def test_waiting_past_max_duration_then_moving_done_latched_restart(capfd):
    """Closed loop, max_duration 2 s: moving, 3 s without normals, moving, done, restart."""
    log, seen = [], {}

    def on_spin(t, nodes):
        rec, sim, _, ctl, rst = nodes[:5]
        tm = seen.setdefault('timer', next(x for x in sim.timers
                                           if x.timer_period_ns == 33_333_333))
        if t >= 1.0 and 'cut' not in seen:
            tm.cancel()
            seen['cut'] = t
        if t >= 4.0 and 'back' not in seen:
            tm.reset()
            seen['back'] = t
        if t >= 7.0 and 'restart' not in seen:
            rst.call()
            seen['restart'] = t
        if t >= 9.5 and 'param' not in seen:
            seen['param'] = ctl.set_parameters([Parameter('max_duration', value=3.0)])[0]
        out = ctl.last_out
        if out is not None:
            log.append((t, out['state'], float(np.hypot(*out['u'][:2])),
                        ctl.core.motion_time))
        seen['rst'], seen['rec'] = rst, rec
        seen['offset'] = ctl.get_clock().now().nanoseconds * 1e-9 - t
    run_loop(11.0, sim={'n_lines': 3}, controller={'max_duration': 2.0}, clock='sim',
             on_spin=on_spin, extra_nodes=(Restarter,))
    t = np.array([x[0] for x in log])
    state = np.array([x[1] for x in log])
    speed = np.array([x[2] for x in log])
    motion = np.array([x[3] for x in log])
    moving = np.isin(state, MOVING)

    def first(mask, after):
        return t[mask & (t > after)][0]
    assert moving[(t > 0.5) & (t < 1.0)].all()
    assert (state[(t > 1.4) & (t < 4.0)] == 'waiting').all()   # 2.6 s > max_duration - 1 s
    t_move = first(moving, 4.0)
    assert t_move < 4.1 and speed[(t > 4.4) & (t < 4.6)].min() > 0.1    # moving again
    t_done = first(state == 'done', 4.0)
    # 2 s of motion in all: about 1 s before the cut (plus 0.25 s until stale), 1 s after
    assert motion[t == t_done][0] == pytest.approx(2.0, abs=0.03)
    assert 4.6 < t_done < 5.2, t_done
    latched = (t >= t_done) & (t < seen['restart'])
    assert (state[latched] == 'done').all() and (speed[latched] == 0).all()
    # ~/restart: moving again from rest, done after 2 s of motion more
    assert seen['rst'].future.done() and seen['rst'].future.result().success
    assert 'was done' in seen['rst'].future.result().message
    assert speed[(t > 7.5) & (t < 8.5)].min() > 0.1
    t_done2 = first(state == 'done', seen['restart'])
    assert t_done2 - seen['restart'] == pytest.approx(2.0, abs=0.05)
    # a larger max_duration leaves done, for the time that is left
    assert seen['param'].successful
    assert moving[(t > 9.6) & (t < 10.4)].all()
    t_done3 = first(state == 'done', 9.5)
    assert motion[t == t_done3][0] == pytest.approx(3.0, abs=0.03)
    # the status said done all along (10 Hz, latched), and each done was logged once
    rec = seen['rec'].rec
    st = [(ts, s) for ts, s in rec.states
          if t_done + 0.15 < ts - seen['offset'] < seen['restart']]
    assert len(st) >= 15 and all(s == 'done' for _, s in st), st[:5]
    err = capfd.readouterr().err
    assert err.count('[controller]: done (max_duration') == 3, err
    assert err.count('restarted (was done)') == 1 and err.count('done left') == 1
    print(f'moving again at {t_move:.2f} s after waiting 2.6 s; done at {t_done:.2f} s '
          f'(2 s of motion), latched until the restart at {seen["restart"]:.2f} s; done at '
          f'{t_done2:.2f} s; max_duration 3 s: done at {t_done3:.2f} s')


class ForeignNormals(Node):
    """A second publisher on lines/normals: ids 100 and 101, 12.5 Hz, fixed normals.

    ``lag``: its stamps are this far behind the clock (its own sensor time): the estimator
    drops them as out of order, so its ids never get an estimate.
    """

    def __init__(self, context, lag):
        super().__init__('foreign_normals', context=context)
        self.pub = self.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
        h = np.array([[0.1, 1.0, 0.2], [1.0, 0.05, 0.3]])
        self.h = h / np.linalg.norm(h, axis=1, keepdims=True)
        self.lag, self.count = lag, 0
        self.create_timer(0.08, self._tick)

    def _tick(self):
        t = self.get_clock().now().nanoseconds * 1e-9 - self.lag
        hdr = Header(stamp=msgs.sec_to_stamp(t), frame_id='camera_optical_frame')
        self.pub.publish(msgs.normals_to_cloud(hdr, [100, 101], self.h))
        self.count += 1


@pytest.mark.parametrize('lag', [0.3, 0.0], ids=['never-estimated', 'estimated'])
def test_foreign_normals_publisher_neither_stops_nor_restarts_the_motion(lag):
    """Ids 100, 101 from another publisher: never estimated (late stamps) or estimated too."""
    states, seen = [], {}

    def on_spin(t, nodes):
        ctl, foreign = nodes[3], nodes[4]
        seen['foreign'], seen['est'] = foreign, nodes[2]
        if ctl.last_out is not None and (not states or states[-1][1] is not ctl.last_out):
            states.append((t, ctl.last_out, ctl.last_out['state']))
    rec = run_loop(20.0, sim={'n_lines': 3}, clock='sim', on_spin=on_spin,
                   extra_nodes=(lambda ctx: ForeignNormals(ctx, lag),))
    seq = [s for _, _, s in states]
    t_active = next(t for t, _, s in states if s == 'active')
    stops = sum(a in MOVING and b == 'waiting' for a, b in zip(seq, seq[1:]))
    starts = sum(a == 'waiting' and b == 'starting' for a, b in zip(seq, seq[1:]))
    print(f'foreign normals: {seen["foreign"].count} messages; active from {t_active:.2f} s; '
          f'{stops} stops, {starts} starts in 20 s')
    assert seen['foreign'].count >= 240
    foreign_estimated = {100, 101} <= set(seen['est'].core.observer.ids.tolist())
    assert foreign_estimated == (lag == 0.0)
    assert stops == 0 and starts == 1
    assert all(s == 'active' for t, _, s in states if t > t_active)
    # the tracked lines are estimated as in an undisturbed run
    errs = rec.errors()
    assert sorted(errs) == [0, 1, 2]
    for i, (tt, e) in errs.items():
        keep = tt <= 10.0
        ct = convergence_time(tt[keep], e[keep], 0.02)
        assert e[keep][-1] < 0.02 and np.isfinite(ct) and ct <= 10.0, (i, e[keep][-1], ct)
