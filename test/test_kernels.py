"""The scalar kernels and float twins agree with the numpy reference.

Observer, law, pseudo-inverses, the odometry path's float twins (:mod:`core.floats`), and the
one seam between the two paths (one line limit, the bank's row methods).
"""

import numpy as np
import pytest

from active_sfm_lines.core import dynamics as dyn
from active_sfm_lines.core import floats
from active_sfm_lines.core import kernels
from active_sfm_lines.core.estimator import TwistBuffer
from active_sfm_lines.core.extrinsic import Extrinsic
from active_sfm_lines.core.law import ActiveLaw, eigenvalues, INFO_TARGET, pinv, Planar
from active_sfm_lines.core.observer import LineObserver


def _unit(rng, n):
    h = rng.normal(size=(n, 3))
    return h / np.linalg.norm(h, axis=-1, keepdims=True)


def _pair(alpha=2000.0, max_substep=0.005, chi_max=20.0):
    a = LineObserver(alpha, max_substep, chi_max=chi_max)
    b = LineObserver(alpha, max_substep, chi_max=chi_max)
    b.use_kernels = False
    return a, b


def _same_state(a, b, tol):
    np.testing.assert_allclose(a.h_hat, b.h_hat, rtol=0, atol=tol)
    np.testing.assert_allclose(a.chi_ab, b.chi_ab, rtol=0, atol=tol)
    np.testing.assert_array_equal(a.k, b.k)
    np.testing.assert_array_equal(a.failed, b.failed)
    np.testing.assert_allclose(a.chi(), b.chi(), rtol=0, atol=tol)


@pytest.mark.parametrize('seed', range(6))
def test_observer_kernel_matches_numpy_over_a_sequence(seed):
    """Many consecutive intervals (the memo of shared fields in use), every k, switches."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 6))
    h = _unit(rng, n)
    chi = np.cross(h, rng.normal(size=(n, 3)))
    a, b = _pair(alpha=float(rng.choice([5.0, 300.0, 2000.0])), max_substep=0.01)
    a.reset(h, chi)
    b.reset(h, chi)
    ks = set(a.k.tolist())
    switched = 0
    tw = (rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.3)
    for _ in range(60):
        # a fast drift of the normals, so that the eliminated coordinate changes
        h1 = h + 0.08 * rng.normal(size=(n, 3))
        h1 /= np.linalg.norm(h1, axis=-1, keepdims=True)
        tw1 = (tw[0] + 0.05 * rng.normal(size=3), tw[1] + 0.05 * rng.normal(size=3))
        k0 = a.k.copy()
        a.update(h, h1, tw, tw1, 1 / 30)
        b.update(h, h1, tw, tw1, 1 / 30)
        _same_state(a, b, 1e-12)
        switched += int(np.sum(a.k != k0))
        ks |= set(a.k.tolist())
        h, tw = h1, tw1
    assert switched > 0
    if seed == 0:
        assert ks == {0, 1, 2}


def test_observer_per_line_gains_equal_one_update_per_line():
    """update(alpha=[...]): each line at its own gain, kernels and numpy alike.

    The sub-step count follows the largest gain; with max_substep setting it, one update
    with three gains equals three updates of one row each at its gain, to round-off.
    """
    rng = np.random.default_rng(3)
    h = _unit(rng, 3)
    chi = np.cross(h, rng.normal(size=(3, 3)))
    gains = [5.0, 300.0, 2000.0]
    a, b = _pair(max_substep=0.002)
    c, _ = _pair(max_substep=0.002)
    for o in (a, b, c):
        o.reset(h, chi)
    tw = (rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.3)
    for _ in range(20):
        h1 = h + 0.01 * rng.normal(size=(3, 3))
        h1 /= np.linalg.norm(h1, axis=-1, keepdims=True)
        tw1 = (tw[0] + 0.05 * rng.normal(size=3), tw[1] + 0.05 * rng.normal(size=3))
        a.update(h, h1, tw, tw1, 1 / 30, alpha=gains)
        b.update(h, h1, tw, tw1, 1 / 30, alpha=np.array(gains))
        for i, g in enumerate(gains):
            c.update(h[i:i + 1], h1[i:i + 1], tw, tw1, 1 / 30, rows=[i], alpha=g)
        _same_state(a, b, 1e-12)
        _same_state(a, c, 1e-12)
        h, tw = h1, tw1
    assert np.ptp(a.chi_ab) > 0
    with pytest.raises(ValueError):
        a.update(h, h, tw, tw, 1 / 30, alpha=gains[:2])
    with pytest.raises(ValueError):
        a.update(h, h, tw, tw, 1 / 30, alpha=[5.0, -1.0, 2.0])


def test_observer_kernel_per_line_twists_and_clamp():
    rng = np.random.default_rng(7)
    h = _unit(rng, 4)
    chi = np.cross(h, rng.normal(size=(4, 3))) * 50.0      # beyond chi_max: clamped
    a, b = _pair(chi_max=5.0)
    a.reset(h, chi)
    b.reset(h, chi)
    h1 = h + 0.01 * rng.normal(size=(4, 3))
    h1 /= np.linalg.norm(h1, axis=-1, keepdims=True)
    tw0 = (rng.normal(size=(4, 3)), rng.normal(size=(4, 3)))
    tw1 = (rng.normal(size=(4, 3)), rng.normal(size=(4, 3)))
    a.update(h, -h1, tw0, tw1, 0.02)              # -h1: the same planes, sign flipped
    b.update(h, -h1, tw0, tw1, 0.02)
    _same_state(a, b, 1e-12)
    assert np.all(np.linalg.norm(a.chi(), axis=-1) <= 5.0 + 1e-9)


def test_observer_kernel_failure_keeps_state_like_numpy(monkeypatch):
    """A blow-up on one line keeps its state and is reported; on all lines it raises."""
    h = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    chi = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])
    a, b = _pair(alpha=1e12, max_substep=10.0)
    a.reset(h, chi)
    b.reset(h, chi)
    tw = (np.array([[0.0, 0, 1.0], [0.0, 0, 0]]), np.zeros((2, 3)))
    # one sub-step where thousands are due: the moving line blows up, the other does not
    monkeypatch.setattr(kernels, 'n_substeps', lambda *args: 1)
    a.update(h, h, tw, tw, 1.0)
    b.update(h, h, tw, tw, 1.0)
    _same_state(a, b, 1e-12)
    assert a.failed.tolist() == [True, False]
    tw_all = (np.array([[0.0, 0, 1.0], [1.0, 0.0, 0.0]]), np.zeros((2, 3)))
    for obs in (a, b):
        before = obs.chi_ab.copy()
        with pytest.raises(ValueError, match='every line'):
            obs.update(h, h, tw_all, tw_all, 1.0)
        np.testing.assert_array_equal(obs.chi_ab, before)


def test_observer_kernel_memo_is_exact():
    """Reusing the previous interval's end field gives the same floats as rebuilding it."""
    rng = np.random.default_rng(3)
    h0, h1, h2 = (_unit(rng, 3) for _ in range(3))
    chi = np.cross(h0, rng.normal(size=(3, 3)))
    tw = (rng.normal(size=3), rng.normal(size=3))
    a, b = _pair()
    a.reset(h0, chi)
    b.reset(h0, chi)
    b.use_kernels = True
    a.update(h0, h1, tw, tw, 0.01)
    b.update(h0, h1, tw, tw, 0.01)
    b._memo = []                                    # b rebuilds every field
    a.update(h1, h2, tw, tw, 0.01)
    b.update(h1, h2, tw, tw, 0.01)
    np.testing.assert_array_equal(a.h_hat, b.h_hat)
    np.testing.assert_array_equal(a.chi_ab, b.chi_ab)
    # a new gain between intervals: the memo rebuilds H only, still the same floats
    for obs in (a, b):
        obs.set_gains(300.0)
    b._memo = []
    a.update(h2, h0, tw, tw, 0.01)
    b.update(h2, h0, tw, tw, 0.01)
    np.testing.assert_array_equal(a.h_hat, b.h_hat)
    np.testing.assert_array_equal(a.chi_ab, b.chi_ab)


def test_observer_kernel_bad_input_raises_as_numpy():
    h = np.array([[0.0, 0.0, 1.0]])
    obs = LineObserver()
    obs.reset(h, [[0.5, 0.0, 0.0]])
    tw = (np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match='h1'):
        obs.update(h, [[0.0, 0.0, 2.0]], tw, tw, 0.01)
    with pytest.raises(ValueError, match='twist0'):
        obs.update(h, h, (np.array([np.nan, 0, 0]), np.zeros(3)), tw, 0.01)
    with pytest.raises(ValueError, match='time step'):
        obs.update(h, h, tw, tw, 0.0)
    with pytest.raises(ValueError, match='expected 1 normals'):
        obs.update(np.vstack([h, h]), np.vstack([h, h]), tw, tw, 0.01)
    # finite but absurd: refused instead of integrating for ever
    for use in (True, False):
        obs.use_kernels = use
        with pytest.raises(ValueError, match='sub-steps'):
            obs.update(h, h, (np.array([1e200, 0, 0]), np.zeros(3)), tw, 0.01)


@pytest.mark.parametrize('planar', [False, True])
@pytest.mark.parametrize('variant', ['bounded', 'paper'])
def test_law_kernel_matches_numpy(planar, variant):
    rng = np.random.default_rng(11 + planar)
    worst = 0.0
    limited = 0
    for trial in range(150):
        n = int(rng.integers(1, 5))
        h = _unit(rng, n)
        chi = np.cross(h, rng.normal(size=(n, 3)))
        nu_max = float(rng.choice([0.3, np.inf]))
        sigma_des = (0.1, float(rng.uniform(0.1, 0.5)))
        laws = [ActiveLaw(Planar() if planar else None, variant=variant, nu_max=nu_max,
                          sigma_des=sigma_des) for _ in range(2)]
        laws[1].use_kernels = False
        u0 = rng.normal(size=2 if planar else 3)
        u0 *= (0.3 if trial % 3 == 0 else rng.uniform(0.05, 0.5)) / np.linalg.norm(u0)
        for law in laws:
            law.reset(u0)
        k = None if trial % 2 else np.argmax(np.abs(h), -1)
        ca, cb = (law.command(h, chi, k) for law in laws)
        assert ca.keys() == cb.keys()
        for key in cb:
            assert ca[key].shape == cb[key].shape, key
            scale = 1.0 + np.max(np.abs(cb[key]))
            worst = max(worst, float(np.max(np.abs(ca[key] - cb[key]))) / scale)
        limited += int(nu_max < 1 and abs(np.linalg.norm(u0) - 0.3) < 1e-12)
    assert worst < 1e-9
    assert limited > 10              # the tangent-plane branch was exercised


@pytest.mark.parametrize('planar', [False, True])
@pytest.mark.parametrize('variant', ['passive', 'information'])
def test_law_kernel_matches_numpy_for_passive_and_information(planar, variant):
    """Both paths agree over sequences of command + advance (passive, information).

    The information levels cross info_target (the speed then held down, latched at advance)
    and the speed bound is reached.
    """
    rng = np.random.default_rng(21 + planar)
    level_scale = INFO_TARGET / 0.3            # the levels were drawn for a target of 0.3
    worst, handed, limited = 0.0, 0, 0
    for trial in range(60):
        n = int(rng.integers(1, 5))
        h = _unit(rng, n)
        chi = np.cross(h, rng.normal(size=(n, 3)))
        a_max = float(rng.choice([0.5, 5.0]))
        laws = [ActiveLaw(Planar() if planar else None, variant=variant, nu_max=0.4,
                          nu_dot_max=a_max) for _ in range(2)]
        laws[1].use_kernels = False
        u0 = rng.normal(size=2 if planar else 3)
        u0 *= (0.4 if trial % 3 == 0 else rng.uniform(0.0, 0.6)) / np.linalg.norm(u0)
        for law in laws:
            law.reset(u0)
        info = rng.uniform(0, 0.2, n) * (trial % 2) * level_scale
        for step in range(6):
            ca, cb = (law.command(h, chi, None, info) for law in laws)
            assert ca.keys() == cb.keys()
            for key in cb:
                assert ca[key].shape == cb[key].shape, key
                scale = 1.0 + np.max(np.abs(cb[key]))
                worst = max(worst, float(np.max(np.abs(ca[key] - cb[key]))) / scale)
            limited += int(np.linalg.norm(laws[1].u_lin) >= 0.4 - 1e-9)
            for law, c in zip(laws, (ca, cb)):
                law.advance(c['u_lin_dot'], 0.05)
            assert laws[0]._known == bool(laws[1]._known)
            info = info + rng.uniform(0, 0.1, n) * level_scale
        handed += bool(laws[1]._known)
    assert worst < 1e-9
    if variant == 'information':
        assert 10 < handed < 60 and limited > 20


def test_law_kernel_bad_input_raises_as_numpy():
    law = ActiveLaw()
    law.reset(np.full(3, 0.2))
    with pytest.raises(ValueError, match='h'):
        law.command(np.array([[0.0, 0.0, 2.0]]), np.array([[0.1, 0.0, 0.0]]))
    with pytest.raises(ValueError, match='chi_hat'):
        law.command(np.array([[0.0, 0.0, 1.0]]), np.array([[np.inf, 0.0, 0.0]]))


def test_pinv_rows2_matches_numpy_including_rank_one():
    rng = np.random.default_rng(5)
    cases = [rng.normal(size=(2, 3)) for _ in range(200)]
    cases += [np.outer(rng.normal(size=2), rng.normal(size=3)) for _ in range(50)]   # rank 1
    cases += [np.array([[0.0, 0, 0], [1.0, 2, 3]]), np.zeros((2, 3)),
              np.array([[1.0, 0, 0], [1.0, 1e-9, 0]])]
    for J in cases:
        c0, c1 = kernels.pinv_rows2(J[0].tolist(), J[1].tolist(), 1e-6, 1e-12)
        ref = pinv(J)
        np.testing.assert_allclose(np.column_stack([c0, c1]), ref, rtol=1e-9,
                                   atol=1e-9 * (1 + np.abs(ref).max()))


def test_pinv_sym3_matches_numpy_including_rank_deficient():
    rng = np.random.default_rng(6)
    cases = []
    for rank in (3, 2, 1, 0):
        for _ in range(60):
            V = np.linalg.qr(rng.normal(size=(3, 3)))[0]
            lam = np.sort(rng.uniform(0.1, 3.0, 3))[::-1] * (np.arange(3) < rank)
            cases.append((V * lam) @ V.T)
    cases += [np.eye(3), 2.0 * np.eye(3), np.diag([1.0, 1.0, 0.0])]
    for G in cases:
        out = kernels.pinv_sym3(*G[np.triu_indices(3)].tolist(), 1e-6, 1e-12)
        P = np.zeros((3, 3))
        P[np.triu_indices(3)] = out
        P = P + np.triu(P, 1).T
        np.testing.assert_allclose(P, pinv(G), rtol=0, atol=1e-9)


def test_scalar_eigenvalues_estimate_and_chi_match_numpy():
    rng = np.random.default_rng(9)
    h = _unit(rng, 5)
    chi = np.cross(h, rng.normal(size=(5, 3)))
    nu = rng.normal(size=3)
    k = np.argmax(np.abs(h), -1)
    np.testing.assert_allclose(kernels.eigenvalues(nu.tolist(), h.tolist(), k.tolist()),
                               eigenvalues(nu[None, :], h, k), rtol=1e-12)
    a, b = _pair()
    for obs in (a, b):
        obs.reset(h, chi)
        obs.h_hat = obs.h_hat * 1.01             # estimates drift off the unit sphere
    for x, y in zip(a.estimate(), b.estimate()):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.chi(), b.chi(), rtol=1e-12, atol=1e-14)


# --- the float twins of the odometry path ------------------------------------------------

def test_float_twins_match_numpy():
    rng = np.random.default_rng(12)
    for _ in range(50):
        ext = Extrinsic.from_rpy(rng.normal(size=3), rng.normal(size=3))
        f = floats.camera_twist_map(ext.R, ext.t)
        v, w = rng.normal(size=3), rng.normal(size=3)
        vc, wc = f(v.tolist(), w.tolist())
        ref = ext.camera_twist(v, w)
        np.testing.assert_allclose(vc, ref[0], rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(wc, ref[1], rtol=1e-14, atol=1e-15)
        assert all(type(x) is float for x in vc + wc)
        # the sign: the same constant, exactly the same floats
        nu, om = floats.paper_twist(vc, wc)
        ref = dyn.paper_twist(vc, wc)
        assert np.array_equal(nu, ref[0]) and np.array_equal(om, ref[1])
        s = float(rng.uniform())
        a, b = rng.normal(size=3), rng.normal(size=3)
        assert np.array_equal(floats.lerp3(a.tolist(), b.tolist(), s), (1 - s) * a + s * b)
    assert floats.as_floats(np.eye(2)) == [[1.0, 0.0], [0.0, 1.0]]
    assert floats.as_floats((1, 2)) == [1.0, 2.0]


def test_twist_buffer_is_numpy_conversion_and_interpolation():
    """The odometry buffer (float twins) against the numpy chain, with np.interp."""
    rng = np.random.default_rng(13)
    ext = Extrinsic.from_rpy([0.1, -0.2, 0.3], [0.2, 0.4, -0.1])
    b = TwistBuffer(ext)
    ts = np.cumsum(rng.uniform(0.01, 0.03, 30))
    vs, ws = rng.normal(size=(30, 3)), rng.normal(size=(30, 3))
    for t, v, w in zip(ts, vs, ws):
        b.add(t, v, w)
    nu, om = dyn.paper_twist(*ext.camera_twist(vs, ws))
    for t in rng.uniform(ts[0], ts[-1], 40):
        got = b.at(t)
        for j, ref in enumerate((nu, om)):
            exp = [np.interp(t, ts, ref[:, c]) for c in range(3)]
            np.testing.assert_allclose(got[j], exp, rtol=0, atol=1e-14)


# --- one seam: the path is chosen once per object, with one line limit ------------------

def test_one_line_limit_for_observer_law_and_messages(monkeypatch):
    n = kernels.MAX_LINES
    rng = np.random.default_rng(14)
    h = _unit(rng, n + 1)
    chi = np.cross(h, rng.normal(size=(n + 1, 3)))
    obs = LineObserver()
    assert not obs._scalar                          # empty: numpy
    obs.reset(h[:n], chi[:n])
    assert obs._scalar
    obs.add_lines(h[n:], chi[n:])
    assert not obs._scalar and obs.n_lines == n + 1
    obs.drop([0])
    assert obs._scalar and obs.n_lines == n
    obs.use_kernels = False
    assert not obs._scalar
    calls = []
    real = kernels.law_command
    monkeypatch.setattr(kernels, 'law_command', lambda *a: calls.append(len(a[0])) or real(*a))
    law = ActiveLaw()
    law.reset(np.full(3, 0.2))
    law.command(h[:n], chi[:n])
    law.command(h, chi)
    assert calls == [n]
    batch = ActiveLaw()
    batch.reset(np.full((2, 3), 0.2))               # a batch of cameras: numpy, chosen once
    batch.command(h[None, :2].repeat(2, 0), chi[None, :2].repeat(2, 0))
    assert calls == [n] and not batch._scalar
    pytest.importorskip('std_msgs.msg')
    from std_msgs.msg import Header
    from active_sfm_lines.ros import msgs
    for m, fast in ((n, True), (n + 1, False)):
        cloud = msgs.normals_to_cloud(Header(), np.arange(m), h[:m])
        assert (msgs.clouds._parse_normals(cloud, 1e-6) is not None) == fast


def _bank(use, rng, n=6):
    h = _unit(rng, n)
    obs = LineObserver(300.0, 0.01)
    obs.use_kernels = use
    obs.reset(h, np.cross(h, rng.normal(size=(n, 3))))
    return obs, h


@pytest.mark.parametrize('use', [True, False])
def test_update_rows_is_a_bank_of_those_rows(use):
    """Rows updated in place, at their own gain, equal a bank holding only those rows."""
    rng = np.random.default_rng(15)
    obs, h = _bank(use, rng)
    rows = np.array([4, 1, 3])
    for step in range(20):
        h1 = h + 0.05 * rng.normal(size=h.shape)
        h1 /= np.linalg.norm(h1, axis=-1, keepdims=True)
        tw0 = (rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.3)
        tw1 = (rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.3)
        alpha = float(rng.choice([50.0, 300.0]))
        sep = LineObserver(alpha, 0.01)
        sep.use_kernels = use
        sep.reset(h[rows], np.zeros((3, 3)) + [1.0, 0.0, 0.0])
        sep.h_hat, sep.chi_ab = obs.h_hat[rows].copy(), obs.chi_ab[rows].copy()
        sep.k, sep.failed = obs.k[rows].copy(), obs.failed[rows].copy()
        others = np.setdiff1d(np.arange(len(h)), rows)
        before = (obs.h_hat[others].copy(), obs.chi_ab[others].copy())
        obs.update(h[rows], h1[rows], tw0, tw1, 1 / 30, rows=rows, alpha=alpha)
        sep.update(h[rows], h1[rows], tw0, tw1, 1 / 30)
        assert np.array_equal(obs.h_hat[rows], sep.h_hat)
        assert np.array_equal(obs.chi_ab[rows], sep.chi_ab)
        assert np.array_equal(obs.k[rows], sep.k)
        assert np.array_equal(obs.failed[rows], sep.failed)
        assert np.array_equal(obs.h_hat[others], before[0])
        assert np.array_equal(obs.chi_ab[others], before[1])
        assert obs.alpha == 300.0                   # the bank's own gain is unchanged
        for x, y in zip(obs.estimates(rows), sep.estimates()):
            assert (x is None and y is None) or np.array_equal(x, y)
        h[rows] = h1[rows]


@pytest.mark.parametrize('use', [True, False])
def test_add_lines_and_drop_keep_the_other_rows(use):
    rng = np.random.default_rng(16)
    obs, h = _bank(use, rng)
    tw = (rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.3)
    obs.update(h, h, tw, tw, 1 / 30)
    est = obs.estimates()
    obs.drop([0, 3])
    keep = [1, 2, 4, 5]
    for x, y in zip(obs.estimates(), est):
        assert (x is None and y is None) or np.array_equal(x, y[keep])
    h2 = _unit(rng, 2)
    chi2 = np.cross(h2, rng.normal(size=(2, 3)))
    obs.add_lines(h2, chi2)
    new = LineObserver(300.0, 0.01)
    new.reset(h2, chi2)
    assert np.array_equal(obs.h_hat[4:], new.h_hat) and np.array_equal(obs.chi_ab[4:], new.chi_ab)
    assert np.array_equal(obs.estimates([0, 1, 2, 3]).d, est.d[keep])
    assert not obs.estimates().failed.any()


def test_estimates_of_both_paths_agree_and_match_the_readers():
    rng = np.random.default_rng(17)
    a, b = _pair()
    h = _unit(rng, 5)
    chi = np.cross(h, rng.normal(size=(5, 3)))
    nu = rng.normal(size=3)
    for obs in (a, b):
        obs.reset(h, chi)
        obs.h_hat = obs.h_hat * 1.01
    rows = [3, 0, 4]
    ea, eb = a.estimates(rows, nu.tolist()), b.estimates(rows, nu.tolist())
    for x, y in zip(ea, eb):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14)
    for obs, e in ((a, ea), (b, eb)):
        d, l, hh = obs.estimate()
        assert np.array_equal(e.d, d[rows]) and np.array_equal(e.l, l[rows])
        assert np.array_equal(e.h, hh[rows]) and np.array_equal(e.chi, obs.chi()[rows])
        assert np.array_equal(e.chi, obs.chi(rows)) and np.array_equal(e.k, obs.k[rows])
        np.testing.assert_allclose(e.sigma2, eigenvalues(nu[None], e.h, e.k), rtol=1e-12)
    assert ea.sigma2.shape == (3, 2) and a.estimates().sigma2 is None
    empty = a.estimates(np.zeros(0, np.intp), nu.tolist())
    assert empty.d.shape == (0, 3) and empty.chi.shape == (0, 3) and empty.sigma2.shape == (0, 2)
