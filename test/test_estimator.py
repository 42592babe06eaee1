"""ROS-free estimator core: odometry buffer, interpolation, track management, rejection."""

import numpy as np
import pytest

from active_sfm_lines.core.extrinsic import Extrinsic
from active_sfm_lines.core.dynamics import paper_twist
from active_sfm_lines.core.estimator import ConvergenceMonitor, Estimator, initial_chi, TwistBuffer
from active_sfm_lines.core.geometry import line_error
from active_sfm_lines.core.observer import LineObserver
from active_sfm_lines.sim.world import SimWorld

#: the observer settings these tests were written for: a constant gain and 5 ms RK4 sub-steps
#: (the core's defaults are the estimator node's tuned gain schedule, 300 -> 5, 34 ms)
CONSTANT = dict(alpha_final=0.0, alpha_info=0.5, max_substep=0.005)


def test_initial_chi_orthogonal_with_depth():
    h = np.array([[1.0, 0, 0], [0, 0.6, 0.8], [0.6, 0, 0.8]])
    chi = initial_chi(h, 2.0)
    assert np.allclose(np.sum(chi * h, -1), 0)
    assert np.allclose(np.linalg.norm(chi, axis=-1), 0.5)


def test_twist_buffer_converts_and_interpolates():
    ext = Extrinsic()
    b = TwistBuffer(ext)
    b.add(0.0, [0.1, 0.0, 0.0], [0, 0, 0.2])
    b.add(1.0, [0.3, 0.0, 0.0], [0, 0, 0.4])
    nu, om = b.at(0.25)
    ref = paper_twist(*ext.camera_twist([0.15, 0, 0], [0, 0, 0.25]))
    assert np.allclose(nu, ref[0]) and np.allclose(om, ref[1])
    assert np.allclose(b.at(1.04, hold=0.05)[0], paper_twist(
        *ext.camera_twist([0.3, 0, 0], [0, 0, 0.4]))[0])
    with pytest.raises(ValueError):
        b.at(1.2, hold=0.05)
    with pytest.raises(ValueError):
        b.at(-0.1)
    with pytest.raises(ValueError, match='duplicate or out of order'):
        b.add(1.0, [0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError):
        b.add(2.0, [np.nan, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match='implausible'):
        b.add(2.0, [1e10, 0, 0], [0, 0, 0])
    assert b.max_hole(0.0, 1.0) == pytest.approx(1.0)


def _feed(est, world, t_end, odom_dt=0.02, normals_dt=1 / 30, cmd=(0.3, 0.1, 0.2), start=0.0):
    world.set_command(cmd)
    ev = sorted([(start + k * odom_dt, 0) for k in range(int((t_end - start) / odom_dt) + 1)]
                + [(start + k * normals_dt, 1)
                   for k in range(int((t_end - start) / normals_dt) + 1)])
    out = None
    for t, kind in ev:
        world.advance(t)
        if kind == 0:
            est.add_odom(t, *world.odom_twist())
        else:
            out = est.add_normals(t, *world.normals())
    return out


def test_converges_on_passive_motion_without_noise():
    w = SimWorld(n_lines=3, odom_noise=0.0, normal_noise=0.0, lag=0.0)
    e = Estimator(alpha=2000.0, **CONSTANT)
    r = _feed(e, w, 4.0)
    ids, d, l, h = w.true_lines()
    assert np.array_equal(r['ids'], ids)
    err = line_error(d, l, h, r['d'], r['l'], r['h'])
    assert np.all(err < 2e-3), err
    assert not np.any(r['reset']) and e.resets == 0


def test_interpolation_beats_holding():
    """Interpolating twist and h inside each interval vs holding the latest odometry sample."""
    w = SimWorld(n_lines=1, odom_noise=0.0, normal_noise=0.0, lag=0.3)
    ext = w.extrinsic
    e = Estimator(alpha=2000.0, **CONSTANT)
    e_knots = Estimator(alpha=2000.0, odom_knots=True, **CONSTANT)   # every odometry sample a knot
    held = LineObserver(2000.0)
    ev = sorted([(k / 50, 0) for k in range(201)] + [(k / 30, 1) for k in range(121)])
    last_odom = prev = None
    for t, kind in ev:
        if kind == 0 and round(t * 50) % 25 == 0:     # a velocity that keeps changing
            w.set_command([0.1 * np.sin(3 * t), 0.3 * np.cos(2 * t), 0.3 * np.sin(t)])
        w.advance(t)
        if kind == 0:
            v, om = w.odom_twist()
            e.add_odom(t, v, om)
            e_knots.add_odom(t, v, om)
            last_odom = paper_twist(*ext.camera_twist(v, om))
        else:
            ids, h = w.normals()
            out = e.add_normals(t, ids, h)
            out_k = e_knots.add_normals(t, ids, h)
            if prev is None:
                held.reset(h, out['chi'])
            else:
                held.update(prev[1], h, prev[2], prev[2], t - prev[0])
            prev = (t, h, last_odom)
    _, d, l, h = w.true_lines()
    err_interp = line_error(d, l, h, out['d'], out['l'], out['h'])[0]
    err_held = line_error(d, l, h, *held.estimate())[0]
    err_knots = line_error(d, l, h, out_k['d'], out_k['l'], out_k['h'])[0]
    print(f'interpolated {err_interp:.2g}, with odometry knots {err_knots:.2g}, '
          f'held {err_held:.2g}')
    # measured: interpolated 0.00025, knots 0.00088, held 0.075. Before the intervals
    # integrated with a held twist were redone (issue 11) the first two were 0.0094 and
    # 0.0041: the held twist, not the interpolation between samples, was the larger error.
    assert err_interp < err_held / 50, (err_interp, err_held)
    assert err_knots < err_held / 50, (err_knots, err_held)
    assert err_interp < 1e-3 and err_knots < 2e-3, (err_interp, err_knots)


def test_new_id_drop_timeout_and_gap_reset():
    w = SimWorld(n_lines=2, odom_noise=0.0, normal_noise=0.0)
    e = Estimator(alpha=100.0, id_timeout=0.5, max_gap=0.2, initial_depth=2.0, **CONSTANT)
    for k in range(11):
        e.add_odom(k * 0.02, [0, 0.2, 0], [0, 0, 0])
    ids, h = w.normals()
    r = e.add_normals(0.0, ids, h)
    assert r['new'].all() and np.allclose(r['l'], 2.0)
    assert np.allclose(r['h'], h)
    # only id 0 at 0.1: id 1 is kept but not updated
    r = e.add_normals(0.1, ids[:1], h[:1])
    assert list(r['ids']) == [0] and not r['new'].any() and not r['reset'].any()
    assert list(e.ids) == [0, 1]
    # id 1 comes back at 0.2 (its interval [0, 0.2] is integrated on its own)
    r = e.add_normals(0.2, ids, h)
    assert not r['new'].any() and not r['reset'].any()
    # 0.4 s later: gap > max_gap, the interval restarts, estimates kept
    before = r['l'].copy()
    for k in range(11, 31):
        e.add_odom(k * 0.02, [0, 0.2, 0], [0, 0, 0])
    r = e.add_normals(0.6, ids, h)
    assert r['reset'].all() and np.allclose(r['l'], before)
    # id 1 unseen for > id_timeout: dropped, and a new id 7 starts
    for t in (0.8, 1.0, 1.2):
        r = e.add_normals(t, ids[:1], h[:1])
    r = e.add_normals(1.3, [0, 7], h)
    assert list(e.ids) == [0, 7] and list(r['new']) == [False, True]


def test_rejects_bad_input_without_changing_state():
    e = Estimator(alpha=2000.0, **CONSTANT)
    e.add_odom(0.0, [0, 0, 0], [0, 0, 0])
    h = np.array([[0.0, 0.6, 0.8]])
    e.add_normals(0.0, [1], h)
    state = (e.obs.h_hat.copy(), e.obs.chi_ab.copy(), e.t_normals)
    bad = [(0.0, [1], h), (-1.0, [1], h), (0.1, [1], [[np.nan, 0, 1]]),
           (0.1, [1], [[0.0, 0.0, 0.0]]), (0.1, [1, 1], np.vstack([h, h])),
           (0.1, [1], [[0.0, 0.0, 2.0]]), (np.inf, [1], h), (0.1, [1.5], h)]
    for args in bad:
        with pytest.raises(ValueError):
            e.add_normals(*args)
    assert np.array_equal(state[0], e.obs.h_hat) and np.array_equal(state[1], e.obs.chi_ab)
    assert state[2] == e.t_normals
    with pytest.raises(ValueError):
        e.add_odom(0.0, [0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError):
        e.set_params(alpha=-1.0)
    with pytest.raises(ValueError):
        e.set_params(initial_depth=0.0)
    e.set_params(alpha=10.0)
    assert e.alpha == 10.0


def test_gain_schedule_follows_excitation():
    e = Estimator(alpha=100.0, alpha_final=5.0, alpha_info=0.5, max_substep=0.005,
                  gain_schedule='exponential', gain_bucket=np.inf)
    assert e.gain(0.0) == pytest.approx(100.0)
    assert e.gain(0.5) == pytest.approx(5 + 95 / np.e)
    assert Estimator(alpha=100.0, alpha_final=0.0).gain(50.0) == 100.0
    w = SimWorld(n_lines=3, odom_noise=0.0, normal_noise=0.0)
    r = _feed(e, w, 2.0)
    # each line received int (nu^T h)^2 dt of excitation: the gains differ and decrease
    assert np.all(e.info > 0) and len(set(e.info.tolist())) == 3
    assert np.all(r['gain'] < 100.0) and np.all(r['gain'] > 5.0)
    with pytest.raises(ValueError):
        e.set_params(alpha_info=0.0)


def test_information_schedule_is_the_least_squares_gain():
    """alpha(I) = max(alpha_final, 1 / (1 / alpha + I / alpha_kappa)); per-line gains."""
    e = Estimator(alpha=1e5, alpha_final=5.0, alpha_kappa=10.0, max_substep=0.005)
    assert e.gain_schedule == 'information'
    assert e.gain(0.0) == pytest.approx(1e5)
    assert e.gain(1e-4) == pytest.approx(1.0 / (1e-5 + 1e-5))      # halved at kappa / alpha
    assert e.gain(1.0) == pytest.approx(10.0 / (1.0 + 1e-4))       # ~ kappa / I once informed
    assert e.gain(100.0) == 5.0                                    # the floor
    assert Estimator(alpha=1e5, alpha_final=0.0).gain(1.0) == 1e5  # constant
    w = SimWorld(n_lines=3, odom_noise=0.0, normal_noise=0.0)
    r = _feed(e, w, 2.0)
    assert np.all(e.info > 0)
    # each line is integrated at (about) its own gain: within the bucket factor 1.5
    own = np.array([e.gain(i) for i in e.info[[e.ids.tolist().index(i) for i in r['ids']]]])
    assert np.all(r['gain'] >= own * (1 - 1e-12)) and np.all(r['gain'] <= 1.5 * own)
    for bad in ({'gain_schedule': 'linear'}, {'alpha_kappa': 0.0}, {'alpha_kappa': np.inf}):
        with pytest.raises(ValueError):
            e.set_params(**bad)
    assert e.gain_schedule == 'information' and e.alpha_kappa == 10.0
    e.set_params(gain_schedule='exponential')
    assert e.gain(0.3) == pytest.approx(5 + (1e5 - 5) / np.e)


def test_convergence_monitor():
    m = ConvergenceMonitor(rate=0.05, tau=0.2, min_time=0.5)
    chi = np.array([[0.5, 0.0, 0.0]])
    out = [m.update(k * 0.05, [3], chi * (1 + 0.5 * np.exp(-k / 3)))[0] for k in range(60)]
    assert not out[0] and out[-1]
    assert not m.update(3.0, [4], chi)[0] and 3 in m.tracks      # kept for a while
    assert not m.update(10.0, [5], chi)[0] and 3 not in m.tracks


def test_message_order_differs_from_bank_order():
    """Ids listed in another order than the bank stores them give the same estimates."""
    results = []
    for flip in (False, True):
        w = SimWorld(n_lines=2, odom_noise=0.0, normal_noise=0.0, lag=0.0)
        w.set_command([0.1, 0.2, 0.05])
        e = Estimator(alpha=2000.0, **CONSTANT)
        out = None
        for i in range(1, 151):
            t = i * 0.02
            w.advance(t)
            e.add_odom(t, *w.odom_twist())
            if i % 2:
                continue
            ids, h = w.normals()
            if i == 2:                      # the bank starts with id 1 only: order [1, 0]
                ids, h = ids[1:], h[1:]
            elif flip:
                ids, h = ids[::-1], h[::-1]
            out = e.add_normals(t, ids, h)
        order = np.argsort(out['ids'])
        results.append(out['l'][order])
    assert np.all(np.isfinite(results[0]))
    assert np.allclose(results[0], results[1], rtol=1e-12)


def test_lines_measured_apart_are_integrated_in_place(monkeypatch):
    """A bank of two lines measured at different stamps equals two banks of one, to the bit.

    Lines are independent given the twist: the estimator integrates each group of rows of its
    one bank in place (no temporary observer), and nothing of the other rows leaks in. At a
    constant gain: with the gain schedule, the lines of one message share the gain of the
    least excited one (gain_bucket), by design.
    """
    w = SimWorld(n_lines=2, odom_noise=0.0, normal_noise=0.0, lag=0.0)
    w.set_command([0.2, 0.1, 0.3])
    both = Estimator(id_timeout=5.0, **CONSTANT)
    alone = [Estimator(id_timeout=5.0, **CONSTANT) for _ in range(2)]
    made = []
    init = LineObserver.__init__
    monkeypatch.setattr(LineObserver, '__init__',
                        lambda self, *a, **kw: made.append(1) or init(self, *a, **kw))
    apart = 0
    for i in range(1, 200):
        t = i * 0.02
        w.advance(t)
        for e in (both, *alone):
            e.add_odom(t, *w.odom_twist())
        if i % 2:
            continue
        ids, h = w.normals()
        sel = np.flatnonzero([i % 6 != 0, i % 10 != 0])    # each line skips some messages
        if not len(sel):
            continue
        apart += int(len(sel) == 1)
        r = both.add_normals(t, ids[sel], h[sel])
        for j, s in enumerate(sel.tolist()):
            ra = alone[s].add_normals(t, ids[s:s + 1], h[s:s + 1])
            for key in ('d', 'l', 'h', 'chi', 'innovation', 'sigma2', 'new', 'reset', 'failed',
                        'gain'):
                assert np.array_equal(r[key][j], ra[key][0]), (i, key)
    assert made == [] and apart > 20 and both.resets == 0


def _held_first_and_covered_first(est_a, est_b, run):
    """Feed est_a in log order and est_b with each normals message after its odometry.

    est_a sees normals past the newest odometry (held twist); est_b gets each normals
    message after the odometry sample that covers it.
    """
    pending = []
    for kind, i in run.events:
        if kind == 'odom':
            args = (run.odom_t[i], run.odom_v[i], run.odom_w[i])
            est_a.add_odom(*args)
            est_b.add_odom(*args)
            while pending and pending[0][0] <= run.odom_t[i]:
                est_b.add_normals(*pending.pop(0))
        else:
            est_a.add_normals(*run.normals[i])
            if run.normals[i][0] <= est_b.twists.t[-1]:
                est_b.add_normals(*run.normals[i])
            else:
                pending.append(run.normals[i])
    assert not pending


def test_intervals_integrated_with_a_held_twist_are_redone_when_covered(monkeypatch):
    """An interval integrated with a held twist is redone once the odometry covers it.

    A normals message past the newest odometry is integrated with the held twist for its
    estimate, then again from its start once the odometry covering it arrives: the state is
    that of an estimator that got the covering odometry first (to round-off).
    """
    from active_sfm_lines.sim.passive import passive_run
    run = passive_run('rotation', duration=3.0, seed=0)     # 30 Hz normals, 50 Hz odometry
    a, b = Estimator(run.extrinsic), Estimator(run.extrinsic)
    _held_first_and_covered_first(a, b, run)
    assert a.redone > 100 and b.redone == 0
    assert np.array_equal(a.ids, b.ids)
    assert np.allclose(a.obs.chi(), b.obs.chi(), rtol=1e-9, atol=1e-12)
    assert np.allclose(a.obs.h_hat, b.obs.h_hat, rtol=0, atol=1e-12)
    # without the redo the held twist's error stays in the state: it matters
    monkeypatch.setattr(Estimator, '_redo', lambda self, t: None)
    c, d = Estimator(run.extrinsic), Estimator(run.extrinsic)
    _held_first_and_covered_first(c, d, run)
    assert np.max(np.abs(c.obs.chi() - d.obs.chi())) > 1e3 * np.max(
        np.abs(a.obs.chi() - b.obs.chi()))


def test_one_gain_formula_for_node_and_simulation():
    """estimator.gain_schedule on arrays (the simulation) equals the node's Estimator.gain."""
    from active_sfm_lines.core.estimator import gain_schedule
    from active_sfm_lines.core.simulation import _ObserverRuns, SimConfig
    info = np.array([[0.0, 1e-5, 3e-4], [0.02, 1.0, 50.0]])
    for sched in ('information', 'exponential'):
        e = Estimator(alpha=3e5, alpha_final=5.0, alpha_info=0.3, alpha_kappa=10.0,
                      gain_schedule=sched)
        want = np.vectorize(e.gain)(info)
        got = gain_schedule(info, 3e5, 5.0, sched, 0.3, 10.0)
        assert np.allclose(got, want, rtol=1e-12), (sched, got, want)
        runs = _ObserverRuns(SimConfig(alpha=3e5, alpha_final=5.0, gain_schedule=sched), 2, 3)
        runs.excitation = info.copy()
        a = runs._alpha()
        # per line for the node's schedule; per run (its least excited line) for the old one
        expect = want.reshape(-1) if sched == 'information' else np.repeat(want.max(-1), 3)
        assert np.allclose(a, expect, rtol=1e-12)
    with pytest.raises(ValueError, match='gain_schedule'):
        _ObserverRuns(SimConfig(alpha_final=5.0, gain_schedule='linear'), 1, 1)


def _glitch_run(restart_innovation, frames, fake, t_jump=2.0, t_end=5.0):
    """Three lines, 30 Hz; from t_jump line 0's track carries ``fake(h)`` for ``frames``.

    Returns the estimator and every (stamp, add_normals result, true lines).
    """
    w = SimWorld(n_lines=3, odom_noise=0.0, normal_noise=0.0, lag=0.0)
    e = Estimator(restart_innovation=restart_innovation)
    w.set_command((0.3, 0.1, 0.2))
    ev = sorted([(k * 0.02, 0) for k in range(int(t_end / 0.02) + 1)]
                + [(k / 30, 1) for k in range(int(t_end * 30) + 1)])
    out, n = [], 0
    for t, kind in ev:
        w.advance(t)
        if kind == 0:
            e.add_odom(t, *w.odom_twist())
            continue
        ids, h = w.normals()
        if t >= t_jump and n < frames:
            h = h.copy()
            h[0] = fake(h)
            n += 1
        out.append((t, e.add_normals(t, ids, h), w.true_lines()))
    return e, out


def _final_error(out):
    _, r, (_, d, l, h) = out[-1]
    return line_error(d, l, h, r['d'], r['l'], r['h'])


def _restarted(out):
    return [(round(t, 4), r['reset'].tolist()) for t, r, _ in out if r['reset'].any()]


def test_a_normal_that_jumped_to_another_line_restarts_only_that_line():
    """A two-frame jump onto line 2's plane: every line of the message still converges.

    Line 0's true normal has no y component, and its state eliminated chi_y after two
    frames on line 2: eq. (chiz) cannot be integrated back, and that used to fail every
    later interval of all three lines (they were measured together), ZeroDivisionError in
    the scalar kernels included.
    """
    def other(h):
        return h[2]
    for restart_innovation in (0.05, 0.0):          # the jump rule does not need the other
        e, out = _glitch_run(restart_innovation, 2, other)
        assert e.resets == 0 and e.restarts == 1, (e.resets, e.restarts)
        assert _restarted(out) == [(round(2.0 + 2 / 30, 4), [True, False, False])]
        assert np.all(_final_error(out) < 0.01), _final_error(out)


def test_restart_innovation_is_checked():
    with pytest.raises(ValueError, match='restart_innovation'):
        Estimator(restart_innovation=-1.0)
    with pytest.raises(ValueError, match='restart_innovation'):
        Estimator().set_params(restart_innovation=float('nan'))
