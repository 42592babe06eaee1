"""Line filter: scalar kernels vs the numpy model, input handling, and issue 11's acceptance.

The acceptance data are sim.passive's bags (straight drive, arc, rotation in place, slow creep;
odometry 50 Hz, normals 30 Hz, 12 s, three lines 1.5 to 3 m ahead, seeded), simulated by
sim.world with the same noise model as record_sim, which the filter's model matches (relative
noise per base_link twist component and per odometry sample; Gaussian tangent noise on h).
The full-size acceptance run (50 Monte Carlo runs per bag for the NEES) is
bench/accept_filter.py; here the noisy criteria use seeds 0..9 and the NEES those 40 runs.
"""

import numpy as np
import pytest

from active_sfm_lines.core import dynamics as dyn
from active_sfm_lines.core import line_kernels as lk
from active_sfm_lines.core import line_model as lm
from active_sfm_lines.core.batch import fit_bag
from active_sfm_lines.core.dynamics import paper_twist
from active_sfm_lines.core.geometry import line_error, se3_exp
from active_sfm_lines.core.line_filter import TWIST_SCALE_MIN, LineFilter, nees
from active_sfm_lines.core.simulation import perturb_normals
from active_sfm_lines.sim.passive import MOTIONS, passive_run
from geometry_helpers import line_from_point_direction

BAGS = list(MOTIONS)
DEFAULT = {'noise_h': 5e-4, 'noise_twist': 0.02}
MATCHED_NOISE_FREE = {'noise_h': 1e-5, 'noise_twist': 0.0}


# --------------------------------------------------------------------------------------------
# kernels vs line_model
# --------------------------------------------------------------------------------------------

def _state(Q, c, P):
    return [*Q[:, 0], *Q[:, 1], *Q[:, 2], c[0], c[1], *P.ravel()]


def test_kernels_match_the_numpy_model():
    rng = np.random.default_rng(0)
    for k in range(8):
        d, l, h = line_from_point_direction(rng.uniform([-1, -1, 1], [1, 1, 3]),
                                            rng.normal(size=3))
        Q, c = lm.retract(*lm.from_line(d, l, h), rng.normal(size=4) * 0.3)
        A = rng.normal(size=(4, 4))
        P = A @ A.T * 1e-3 + np.eye(4) * 1e-4
        R, _ = se3_exp(np.zeros(3), rng.normal(size=3) * (0.05 if k < 6 else 1.0))
        t = rng.normal(size=3) * 0.05
        factors = [(v, tuple(rng.normal(size=6))) for v in rng.uniform(1e-8, 1e-6, 3)]
        if k == 7:               # the basis switch of line_model.transform
            Q, c, R, t = (np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
                          np.array([0.0, 0.5]), np.eye(3), np.array([2.0, 0.0, 0.5]))
        QB, cB, J = lm.transform(Q, c, R, t)
        Qe = sum(v * np.outer(m, m) for v, m in factors)
        PB = J[:, :4] @ P @ J[:, :4].T + J[:, 4:] @ Qe @ J[:, 4:].T
        s = _state(Q, c, P)
        assert lk.propagate(s, tuple(R.ravel()), tuple(R.T @ t), factors)
        assert np.allclose(s[:9], QB.T.ravel(), atol=1e-13)
        assert np.allclose(s[9:11], cB, atol=1e-13)
        assert np.allclose(np.reshape(s[lk.P0:], (4, 4)), PB, rtol=1e-10, atol=1e-16)
        # update
        hm = QB[:, 0] + rng.normal(size=3) * 1e-3
        hm = -hm / np.linalg.norm(hm) if k % 2 else hm / np.linalg.norm(hm)
        var = (5e-4) ** 2
        r, Jr = lm.residual(QB, hm)
        H = -Jr
        S = H @ PB @ H.T + var * np.eye(2)
        K = PB @ H.T @ np.linalg.inv(S)
        Qn, cn = lm.retract(QB, cB, K @ r)
        Pn = PB - K @ S @ K.T
        ang, nis = lk.update(s, tuple(hm), var)
        assert np.allclose(s[:9], Qn.T.ravel(), atol=1e-12)
        assert np.allclose(s[9:11], cn, atol=1e-12)
        # P - K S K^T cancels: compare to round-off of the matrix's scale
        assert np.abs(np.reshape(s[lk.P0:], (4, 4)) - Pn).max() < 1e-12 * np.abs(PB).max()
        assert np.isclose(nis, r @ np.linalg.solve(S, r))
        assert np.isclose(ang, np.arccos(min(1.0, abs(hm @ QB[:, 0]))), atol=1e-9)
    s = _state(np.eye(3), np.array([0.0, 1.0]), np.eye(4))    # line through B's centre
    assert not lk.propagate(s, tuple(np.eye(3).ravel()), (0.0, 1.0, 0.5), ())


# --------------------------------------------------------------------------------------------
# input handling
# --------------------------------------------------------------------------------------------

def _snapshot(f):
    return (f.ids.copy(), f.Q.copy(), f.c.copy(), f.P.copy(), f.t_normals)


def _same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


def _started():
    run = passive_run('straight', duration=1.0, seed=1, odom_noise=0.02, normal_noise=5e-4)
    f = LineFilter(run.extrinsic)
    run.feed(f)
    return f, run


def test_bad_input_raises_and_leaves_the_state_unchanged():
    f, run = _started()
    t = run.normals[-1][0] + 0.05
    ids, h = run.normals[-1][1], run.normals[-1][2]
    before = _snapshot(f)
    bad = [((t, ids, np.where(np.eye(3, dtype=bool)[0], np.nan, h)), 'non-finite'),
           ((t, ids, h * 1.01), 'unit vectors'),
           ((t, ids, np.zeros_like(h)), 'unit vectors'),
           ((t, [0, 0, 1], h), 'duplicate'),
           ((t, ids[:2], h), 'ids but normals'),
           ((t, [0.5, 1, 2], h), 'integers'),
           ((np.inf, ids, h), 'non-finite'),
           ((run.normals[-1][0], ids, h), 'not after')]
    for args, msg in bad:
        with pytest.raises(ValueError, match=msg):
            f.add_normals(*args)
        assert _same(_snapshot(f), before)
    for kw in ({'noise_h': 0.0}, {'noise_twist': -1.0}, {'initial_depth': np.nan},
               {'max_gap': 0.0}, {'odom_hold': -0.1}, {'prior_chi': np.inf}):
        with pytest.raises(ValueError):
            f.set_params(**kw)
    assert f.noise_h == 5e-4 and f.noise_twist == 0.02
    with pytest.raises(ValueError):
        f.add_odom(run.odom_t[-1], [0, 0, 0], [0, 0, 0])


def test_outputs_without_odometry_and_across_holes_are_finite():
    run = passive_run('arc', duration=6.0, seed=2, odom_noise=0.02, normal_noise=5e-4)
    f = LineFilter(run.extrinsic)
    outs = [f.add_normals(*m) for m in run.normals[:5]]        # no odometry at all
    assert outs[0]['new'].all() and all(o['reset'].all() for o in outs[1:])
    g = LineFilter(run.extrinsic, max_gap=0.2)
    res = []
    for kind, i in run.events:
        if kind == 'odom':
            if not 1.0 < run.odom_t[i] < 1.5:          # a 0.5 s hole in the odometry
                g.add_odom(run.odom_t[i], run.odom_v[i], run.odom_w[i])
        else:
            res.append((run.normals[i][0], g.add_normals(*run.normals[i])))
    for o in outs + [r for _, r in res]:
        for k in ('d', 'l', 'h', 'chi', 'cov', 'std_max', 'info_eig', 'sigma_l', 'innovation',
                  'nis'):
            assert np.all(np.isfinite(o[k])), k
    reset_t = [t for t, r in res if r['reset'].any()]
    assert reset_t and all(0.98 < t < 1.6 for t in reset_t)
    _, _, d, l, h = run.truth[-1]
    assert np.all(line_error(d, l, h, res[-1][1]['d'], res[-1][1]['l'], res[-1][1]['h']) < 0.1)


def test_outputs_layout():
    f, run = _started()
    t, ids, h = run.normals[-1]
    o = f.estimates(None, -h)
    assert np.allclose(o['h'], -f.Q[:, :, 0] * np.sign(np.sum(f.Q[:, :, 0] * h, -1))[:, None])
    ev = np.linalg.eigvalsh(o['cov'])
    assert np.allclose(o['info_eig'], 1 / ev[:, ::-1]) and np.all(np.diff(o['info_eig']) >= 0)
    assert np.allclose(o['std_max'], np.sqrt(ev[:, -1]))
    assert np.allclose(o['chi'], o['d'] / o['l'][:, None])
    assert np.allclose(np.sum(o['d'] * o['h'], -1), 0, atol=1e-12)
    assert np.allclose(np.linalg.norm(o['d'], axis=-1), 1)
    assert np.all(o['sigma_l'] > 0)
    # the observer bank's status keys, same quantities
    r = f.add_normals(t + 1 / 30, ids, h)
    assert not r['failed'].any() and np.array_equal(r['converged'],
                                                    r['std_max'] <= f.converged_std)
    v = np.array(f.reckoner.twist_at(t + 1 / 30, f.odom_hold))
    nu, _ = paper_twist(v[:3], v[3:])
    Om = dyn.omega_matrix(nu, r['h'], dyn.eliminated_index(r['h']))
    assert np.allclose(r['sigma2'], np.linalg.eigvalsh(Om @ np.swapaxes(Om, -1, -2)),
                       rtol=1e-9, atol=1e-15)


def test_held_measurements_are_reapplied_with_the_interpolated_pose():
    """Normals past the newest odometry (held twist) end up as if odometry came first."""
    run = passive_run('rotation', duration=2.0, seed=3, odom_noise=0.02, normal_noise=5e-4)
    f = LineFilter(run.extrinsic)
    run.feed(f)
    assert f.redone > 0
    g = LineFilter(run.extrinsic)             # each normals message after the next odometry
    waiting = None
    for kind, i in run.events:
        if kind == 'odom':
            g.add_odom(run.odom_t[i], run.odom_v[i], run.odom_w[i])
            if waiting is not None:
                g.add_normals(*run.normals[waiting])
                waiting = None
        elif run.normals[i][0] <= g.reckoner.last:
            g.add_normals(*run.normals[i])
        else:
            waiting = i
    assert g.redone == 0
    assert np.allclose(f.Q, g.Q, atol=1e-12) and np.allclose(f.c, g.c, atol=1e-12)
    assert np.allclose(f.P, g.P, rtol=1e-9, atol=1e-20)


def test_unseen_lines_are_dropped():
    f, run = _started()
    t, ids, h = run.normals[-1]
    f.set_params(id_timeout=0.2)
    f.add_normals(t + 0.1, ids[:1], h[:1])
    assert f.n_lines == 3
    f.add_normals(t + 0.3, ids[:1], h[:1])
    assert f.ids.tolist() == [int(ids[0])]


# --------------------------------------------------------------------------------------------
# joint covariance of the lines seen by one camera
# --------------------------------------------------------------------------------------------

def _feed_edited(run, f, edit):
    """Feed the run's events, each normals message (t, ids, h) as edit(t, ids, h) -> (ids, h).

    Returns [(message index, add_normals result)].
    """
    out = []
    for kind, i in run.events:
        if kind == 'odom':
            f.add_odom(run.odom_t[i], run.odom_v[i], run.odom_w[i])
        else:
            t, ids, h = run.normals[i]
            out.append((i, f.add_normals(t, *edit(t, ids, h))))
    return out


def _one_line(run, k):
    """Return a feeder of the run's events with only line k in each normals message."""
    def one(t, ids, h):
        return ids[k:k + 1], h[k:k + 1]
    return lambda f: [o for _, o in _feed_edited(run, f, one)]


def test_without_twist_noise_the_joint_update_is_the_per_line_kernel():
    """Without twist noise the joint numpy update equals three one-line filters.

    noise_twist 0 leaves the lines uncorrelated; a filter of one line runs the scalar kernels.
    """
    run = passive_run('arc', duration=3.0, seed=4, odom_noise=0.02, normal_noise=5e-4)
    f = LineFilter(run.extrinsic, noise_twist=0.0)
    last = run.feed(f)[-1]
    C = f.C
    assert np.abs(C - np.kron(np.eye(3), np.ones((4, 4))) * C).max() == 0.0
    for k in range(3):
        g = LineFilter(run.extrinsic, noise_twist=0.0)
        o = _one_line(run, k)(g)[-1]
        for key in ('d', 'h', 'cov'):
            assert np.allclose(o[key][0], last[key][k], rtol=1e-7, atol=1e-13), (k, key)


def test_twist_noise_correlates_the_lines_and_the_joint_filter_uses_it():
    """One pose error moves every line: the joint filter beats one filter per line.

    Rotation in place, 2 % twist noise: the normals of all three lines see the same yaw
    error. Over seeds 0..5 the RMS final error of the joint filter is below that of three
    separate one-line filters (the former design) on every line.
    """
    E, S = [], []
    for seed in range(6):
        run = passive_run('rotation', seed=seed, odom_noise=0.02, normal_noise=5e-4)
        f = LineFilter(run.extrinsic)
        o = run.feed(f)[-1]
        _, _, d, l, h = run.truth[-1]
        E.append(line_error(d, l, h, o['d'], o['l'], o['h']))
        sep = []
        for k in range(3):
            ok = _one_line(run, k)(LineFilter(run.extrinsic))[-1]
            sep.append(line_error(d[k:k + 1], l[k:k + 1], h[k:k + 1], ok['d'], ok['l'],
                                  ok['h'])[0])
        S.append(sep)
        corr = f.C / np.sqrt(np.outer(np.diag(f.C), np.diag(f.C)))
        assert np.abs(corr[:4, 4:]).max() > 0.1          # the lines are correlated
    rms = lambda x: np.sqrt(np.mean(np.square(x), 0))   # noqa: E731
    assert np.all(rms(E) < rms(S)), (rms(E), rms(S))


@pytest.mark.parametrize('noise', [(0.02, 5e-4), (0.0, 0.0)])
def test_late_odometry_holds_several_messages_and_ends_as_if_in_order(noise):
    """Odometry 0.1 s late: the held messages are re-applied in order when covered.

    From 0.2 s on, up to four normals messages wait on held poses at a time; the end state is
    that of in-order messages. Exact data: the twist-noise adaptation is redone too.
    """
    run = passive_run('arc', duration=2.0, seed=6, odom_noise=noise[0], normal_noise=noise[1])
    delay = lambda t: t + 0.1 if t > 0.2 else t - 1.0     # noqa: E731 (a pose from the start)
    ev = [(delay(run.odom_t[i]) if k == 'odom' else run.normals[i][0], k == 'odom', k, i)
          for k, i in run.events]
    late = LineFilter(run.extrinsic, odom_hold=0.2)
    waiting = 0
    for _, _, kind, i in sorted(ev):
        if kind == 'odom':
            late.add_odom(run.odom_t[i], run.odom_v[i], run.odom_w[i])
        else:
            late.add_normals(*run.normals[i])
        waiting = max(waiting, len(late._held[1]) if late._held else 0)
    ref = LineFilter(run.extrinsic, odom_hold=0.2)
    pending = []
    for kind, i in run.events:
        if kind == 'odom':
            ref.add_odom(run.odom_t[i], run.odom_v[i], run.odom_w[i])
        else:
            pending.append(run.normals[i])
        while pending and pending[0][0] <= ref.reckoner.last:
            ref.add_normals(*pending.pop(0))
    assert waiting >= 3 and ref.redone == 0 and late.resets == 0
    assert late.redone >= 3 * (len(run.normals) - 8)      # all but the first 0.2 s
    assert np.allclose(late.Q, ref.Q, atol=1e-12) and np.allclose(late.c, ref.c, atol=1e-12)
    assert np.allclose(late.C, ref.C, rtol=1e-9, atol=1e-20)
    assert late.twist_scale == ref.twist_scale == (1.0 if noise[0] else TWIST_SCALE_MIN)


def test_a_line_missing_for_a_while_is_carried_with_the_others():
    """A line absent for less than max_gap is carried with the others and not reset.

    Line 2 absent from 1.0 to 1.3 s: when it returns its prediction agrees with its normal
    (NIS below the 99.9 % chi-square bound).
    """
    run = passive_run('straight', duration=4.0, seed=7, odom_noise=0.02, normal_noise=5e-4)
    n = lambda t: 2 if 1.0 <= t <= 1.3 else 3      # noqa: E731
    outs = [o for _, o in _feed_edited(run, LineFilter(run.extrinsic),
                                       lambda t, ids, h: (ids[:n(t)], h[:n(t)]))]
    assert not any(o['reset'].any() for o in outs)
    back = next(o for o, m in zip(outs, run.normals) if m[0] > 1.3)
    assert back['nis'][2] < 13.8 and back['innovation'][2] < 5e-3, back['nis']
    _, _, d, l, h = run.truth[-1]
    assert np.all(line_error(d, l, h, outs[-1]['d'], outs[-1]['l'], outs[-1]['h']) < 0.02)


# --------------------------------------------------------------------------------------------
# acceptance (issue 11, the part that concerns the core)
# --------------------------------------------------------------------------------------------

def _filter(run, params):
    """Run the filter; return final errors, NEES per line, joint NEES, smallest twist scale."""
    f = LineFilter(run.extrinsic, **params)
    scales = []
    keep = lambda t, ids, h: (scales.append(f.twist_scale), (ids, h))[1]   # noqa: E731
    out = _feed_edited(run, f, keep)[-1][1]
    _, ids, d, l, h = run.truth[-1]
    assert out['ids'].tolist() == ids.tolist()
    rows = [f._ids.index(int(i)) for i in ids]
    Qt, ct = lm.from_line(d, l, h)
    e = lm.local(f.Q[rows], f.c[rows], Qt, ct).ravel()         # all lines' chart errors
    idx = (4 * np.array(rows)[:, None] + np.arange(4)).ravel()
    return (line_error(d, l, h, out['d'], out['l'], out['h']),
            nees(f.Q[rows], f.c[rows], f.P[rows], d, l, h),
            e @ np.linalg.solve(f.C[np.ix_(idx, idx)], e), min(scales[1:] + [f.twist_scale]))


def _batch(run):
    fits = fit_bag((run.odom_t, run.odom_v, run.odom_w), run.normals, run.extrinsic)
    _, ids, d, l, h = run.truth[-1]
    est = [np.array([getattr(fits[int(i)], k)[-1] for i in ids]) for k in ('d', 'l', 'h')]
    return line_error(d, l, h, *est)


@pytest.fixture(scope='module')
def noise_free():
    out = {}
    for bag in BAGS:
        run = passive_run(bag, seed=0)
        out[bag] = {'batch': _batch(run), 'matched': _filter(run, MATCHED_NOISE_FREE)[0],
                    'default': _filter(run, DEFAULT)[0],
                    'not_adapted': _filter(run, dict(DEFAULT, adapt_twist=False))[0],
                    'exact_odometry': _filter(run, dict(DEFAULT, noise_twist=0.0))[0]}
    return out


def test_noise_free_filter_told_the_noise_within_3x_of_batch_and_5e_4(noise_free):
    for bag, r in noise_free.items():
        assert np.all(r['matched'] <= 3 * r['batch']), (bag, r)
        assert np.all(r['matched'] <= 5e-4), (bag, r)
        assert np.all(r['batch'] <= 5e-4), (bag, r)


def test_noise_free_filter_with_exact_odometry_reproduces_the_batch(noise_free):
    """With exact odometry (noise_twist 0) the filter is the batch's least squares.

    noise_h 5e-4, noise_twist 0: the same least squares as the batch but for the prior,
    almost flat (PRIOR_CHI_SCALE): measured ratios 0.96 to 1.00 on every line of every bag
    (with the former prior std 1 / initial_depth: up to 4.1x on the rotation in place).
    """
    for bag, r in noise_free.items():
        ratio = r['exact_odometry'] / r['batch']
        assert np.all(ratio <= 1.15) and np.all(ratio >= 0.85), (bag, ratio)


def test_noise_free_filter_with_default_parameters_within_3x_of_batch_and_5e_4(noise_free):
    """The defaults (noise_h 5e-4, noise_twist 0.02, adapt_twist on) on exact data.

    Measured 0.75 to 1.33 of the batch on every line (largest 4.5e-4, the rotation's id 2).
    The two CUSUM tests lower the twist noise within 0.5 to 1.2 s (see the tests below).
    """
    for bag, r in noise_free.items():
        assert np.all(r['default'] <= 3 * r['batch']), (bag, r)
        assert np.all(r['default'] <= 5e-4), (bag, r)


def test_without_adaptation_exact_data_leave_the_filter_forgetting(noise_free):
    """adapt_twist off: the rate 2 % twist noise implies holds the rotation in place away.

    Measured 5.9x the batch on its line 1 (2.3e-4): what adapt_twist is for.
    """
    r = noise_free['rotation']
    assert np.max(r['not_adapted'] / r['batch']) > 3.0
    assert np.all(r['default'] < r['not_adapted'])


def test_exact_normals_do_not_make_noisy_odometry_look_exact():
    """Normals far better than noise_h (exact), odometry as noisy as noise_twist (2 %).

    The innovations are small against noise_h, as on exact data; they are not small against
    the twist noise's own part of them, so the twist-part test keeps the twist noise. Seed 1 of
    the four bags, node defaults: measured mean NEES 1.35 and RMS error 0.0118 (adapt_twist
    off: 1.09 and 0.0100). With the NIS test alone (before the twist-part test) the filter
    lowered the twist noise on every bag but the creep's first seconds and ended at NEES 24.4
    and RMS error 0.026.
    """
    E, N = {True: [], False: []}, {True: [], False: []}
    for bag in BAGS:
        run = passive_run(bag, seed=1, odom_noise=0.02, normal_noise=0.0)
        for adapt in (True, False):
            e, ne, _, _ = _filter(run, {'adapt_twist': adapt})
            E[adapt].append(e)
            N[adapt].append(ne)
    rms = {a: np.sqrt(np.mean(np.square(E[a]))) for a in E}
    assert np.mean(N[True]) <= 2 * 4, N                   # item 5's upper bound
    assert rms[True] <= 1.5 * rms[False], rms


def test_normals_ten_times_better_than_noise_h_keep_the_twist_noise():
    """Normals of 5e-5 rad (noise_h 5e-4) and 2 % odometry: the twist scale stays 1 throughout.

    Their noise is above the twist noise's part of the innovations, so the twist-part test
    never agrees. With the NIS test alone the four bags (seed 3) ended at twist scales 1e-4 to
    4e-3 and 6.4 times the RMS error of adapt_twist off (bench/adapt_twist_grid.py).
    """
    for bag in BAGS:
        run = passive_run(bag, seed=3, odom_noise=0.02, normal_noise=5e-5)
        assert _filter(run, {})[3] == 1.0, bag      # the smallest scale after any message


@pytest.fixture(scope='module')
def noisy():
    out = {}
    for bag in BAGS:
        E, B, N, J, S = [], [], [], [], []
        for seed in range(10):
            run = passive_run(bag, seed=seed, odom_noise=0.02, normal_noise=5e-4)
            e, ne, nj, sc = _filter(run, DEFAULT)
            E.append(e)
            N.append(ne)
            J.append(nj)
            S.append(sc)
            B.append(_batch(run))
        out[bag] = (np.array(E), np.array(B), np.array(N), np.array(J), np.array(S))
    return out


def test_noisy_filter_median_within_1p5x_of_batch_median(noisy):
    """Seeds 0..9: at most 1.15x (rotation in place id 2).

    One filter per line gave 1.60 (arc id 2) and 1.86 (rotation id 0): the joint covariance
    is what meets it.
    """
    for bag, (E, B, *_) in noisy.items():
        assert np.all(np.median(E, 0) <= 1.5 * np.median(B, 0)), bag


def test_noisy_filter_within_1p5x_of_batch_per_seed_median_and_rms(noisy):
    for bag, (E, B, *_) in noisy.items():
        assert np.all(np.median(E / B, 0) <= 1.5), (bag, np.median(E / B, 0))
        assert np.all(np.sqrt(np.mean(E ** 2, 0)) <= 1.5 * np.sqrt(np.mean(B ** 2, 0))), bag


def test_noisy_nees_is_honest(noisy):
    """NEES at the final stamp over 4 bags x 10 runs x 3 lines: mean within [0.5, 2] x 4.

    And the joint covariance as a whole: the NEES of all three lines' 12 chart errors with C
    (cross-covariances included) averages within [0.5, 2] x 12 per bag (measured 11.4 on the
    rotation in place and 13.1 on the arc, where the lines' own blocks alone give 9.3 and 13.0).
    """
    N = np.concatenate([v[2].ravel() for v in noisy.values()])
    assert 2.0 <= N.mean() <= 8.0, N.mean()
    for bag, (_, _, n, j, _) in noisy.items():
        assert 2.0 <= n.mean() <= 8.0, (bag, n.mean())
        assert 6.0 <= j.mean() <= 24.0, (bag, j.mean())


def test_noisy_data_never_lower_the_twist_noise(noisy):
    """The model's noise (40 runs, 12 s each): the twist scale stays 1 after every message."""
    for bag, (*_, S) in noisy.items():
        assert np.all(S == 1.0), (bag, S)


def test_near_exact_data_lower_the_twist_noise_and_noisy_normals_restore_it():
    """Exact odometry and normals for 2 s, then normals with the model's noise (5e-4 rad).

    The twist scale reaches its floor within 1.5 s and is 1 again from the second noisy message
    on; adapt_twist off keeps it at 1 throughout, and turning it off at run time restores it.
    """
    run = passive_run('straight', duration=4.0, seed=3)
    rng = np.random.default_rng(3)
    noisy_h = {t: perturb_normals(rng, h, 5e-4) for t, _, h in run.normals}
    for adapt in (True, False):
        f = LineFilter(run.extrinsic, adapt_twist=adapt)
        scales = []

        def edit(t, ids, h):
            scales.append((t, f.twist_scale))
            return ids, (h if t < 2.0 else noisy_h[t])
        _feed_edited(run, f, edit)
        t, sc = np.array(scales[1:]).T          # the scale after each message
        if not adapt:
            assert np.all(sc == 1.0)
            continue
        assert np.all(sc[(t >= 1.5) & (t < 2.0)] == TWIST_SCALE_MIN), sc
        assert np.all(sc[t >= 2.0 + 1.5 / 30] == 1.0), sc
    run = passive_run('straight', duration=2.0, seed=3)
    g = LineFilter(run.extrinsic)
    run.feed(g)
    assert g.twist_scale == TWIST_SCALE_MIN
    g.set_params(adapt_twist=False)
    assert g.twist_scale == 1.0 and not g.adapt_twist
    with pytest.raises(ValueError, match='adapt_twist'):
        g.set_params(adapt_twist='yes')


def test_adapt_twist_off_stays_off_across_the_redo_of_held_messages():
    """Turned off while a message waits on a held pose: the redo does not bring back the scale.

    The redo restores the state from before the held message, lowered twist scale included;
    with adapt_twist off the scale in use is 1 whatever that state says.
    """
    run = passive_run('straight', duration=2.0, seed=3)
    f = LineFilter(run.extrinsic)
    for kind, i in run.events:
        if kind == 'odom':
            f.add_odom(run.odom_t[i], run.odom_v[i], run.odom_w[i])
        else:
            f.add_normals(*run.normals[i])
        if f._held is not None and f.t_normals > 1.8:
            break
    assert f._held is not None and f.twist_scale == TWIST_SCALE_MIN
    f.set_params(adapt_twist=False)
    k = next(j for kind, j in run.events if kind == 'odom' and run.odom_t[j] >= f.t_normals)
    f.add_odom(run.odom_t[k], run.odom_v[k], run.odom_w[k])
    assert f._held is None and f.redone > 0
    assert f.twist_scale == 1.0


def test_rotation_about_the_camera_centre_keeps_the_prior_uncertainty():
    """Rotation in place with the camera on the axis: no parallax, nothing to learn but h."""
    from active_sfm_lines.core.extrinsic import Extrinsic
    run = passive_run('rotation', duration=4.0, seed=5, odom_noise=0.02, normal_noise=5e-4,
                      extrinsic=Extrinsic())
    f = LineFilter(run.extrinsic)
    outs = run.feed(f)
    o = outs[-1]
    assert not any(x['reset'].any() for x in outs[1:])
    assert np.all(np.isfinite(o['cov'])) and np.all(o['std_max'] > 0.5 * f.prior_chi)
    _, _, d, l, h = run.truth[-1]
    assert np.all(np.arccos(np.minimum(1, np.abs(np.sum(o['h'] * h, -1)))) < 3e-3)


def _with_jump(run, f, t0=6.0, t1=7.0):
    """Feed a run in which line 0's tracker follows line 1's edge from t0 to t1."""
    def edit(t, ids, h):
        if t0 <= t <= t1:
            h = h.copy()
            h[0] = h[1]
        return ids, h
    return _feed_edited(run, f, edit)


def test_the_gate_keeps_an_outlier_from_pulling_the_correlated_lines():
    """Line 0's normals are line 1's for 1 s: the gate rejects them and restarts line 0.

    Rotation in place (lines correlated by the yaw error), seeds 0..2: without the gate
    (gate_nis 0) the other two lines reach errors of 0.18 to 0.39 during the jump; with it
    they stay where one filter per line has them (below 0.1), and line 0, restarted once the
    jump is over, ends below 0.03.
    """
    worst = {}
    for gate in (30.0, 0.0):
        worst[gate] = 0.0
        for seed in range(3):
            run = passive_run('rotation', seed=seed, odom_noise=0.02, normal_noise=5e-4)
            outs = _with_jump(run, LineFilter(run.extrinsic, gate_nis=gate))
            for i, o in outs:
                t, _, d, l, h = run.truth[i]
                e = line_error(d, l, h, o['d'], o['l'], o['h'])
                if 6.0 <= t <= 7.2:
                    worst[gate] = max(worst[gate], e[1:].max())
            if gate:
                assert any(o['rejected'][0] for _, o in outs)
                assert any(o['reset'][0] for i, o in outs if run.truth[i][0] > 7.0)
                assert not any(o['rejected'][1:].any() or o['reset'][1:].any() for _, o in outs)
                assert e[0] < 0.03 and np.all(e < 0.05), (seed, e)
    assert worst[30.0] < 0.1 < worst[0.0], worst


def test_the_gate_leaves_noisy_data_alone():
    """Seeds 0..4 of the four bags with the model's noise: no normal rejected."""
    for bag in BAGS:
        for seed in range(5):
            run = passive_run(bag, duration=6.0, seed=seed, odom_noise=0.02,
                              normal_noise=5e-4)
            outs = run.feed(LineFilter(run.extrinsic))
            assert not any(o['rejected'].any() for o in outs), (bag, seed)
