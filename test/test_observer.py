"""Observer of eq. (obs_z): convergence, consistency, switching and bad input."""

import numpy as np
import pytest

from active_sfm_lines.core import dynamics as dyn
from active_sfm_lines.core.geometry import (binormalized_from_euclidean, line_error, se3_exp,
                                            transform_line)
from active_sfm_lines.core.observer import LineObserver
from active_sfm_lines.core.simulation import paper_scenario, SimConfig


def test_twenty_random_lines_converge_by_two_seconds():
    cfg = SimConfig(duration=2.0)
    res = paper_scenario(cfg, runs=20, seed=7)
    assert res.stopped is None
    assert res.error[0].min() > 0.05          # they did start far off
    assert res.error[-1].max() < 1e-3


def _passive_sequence(rate, duration, rng):
    """Sample at ``rate`` a camera moving past a line with a smoothly varying twist."""
    p = np.array([0.3, -0.2, 2.0])
    u = np.array([0.2, 1.0, 0.3])
    d_w = u / np.linalg.norm(u)
    n_w = np.cross(p, d_w)
    t = np.arange(0, duration + 1e-9, 1e-3)

    def twist(tt):
        return (np.stack([0.3 * np.sin(2 * tt), 0.2 * np.cos(3 * tt), 0.1 + 0 * tt], -1),
                np.stack([0.2 * np.cos(tt), 0.1 * np.sin(2 * tt), 0.1 + 0 * tt], -1))
    R, tc = np.eye(3), np.zeros(3)
    poses = []
    for i, tt in enumerate(t):
        poses.append((R.copy(), tc.copy()))
        v, w = twist(tt + 5e-4)                 # midpoint twist: accurate to O(dt^2)
        dR, dtr = se3_exp(v * 1e-3, w * 1e-3)
        tc = tc + R @ dtr
        R = R @ dR
    step = int(round(1 / rate / 1e-3))
    idx = np.arange(0, len(t), step)
    lines = [binormalized_from_euclidean(*transform_line(*poses[i], d_w, n_w)) for i in idx]
    return t[idx], lines, twist


def _replay(t, lines, twist, hold):
    obs = LineObserver(alpha=2000.0)
    d, l, h = lines[0]
    obs.reset(h[None], dyn.chi_from_line(d, l)[None])
    errs = []
    for i in range(1, len(t)):
        tw0 = dyn.paper_twist(*twist(t[i - 1]))
        tw1 = tw0 if hold else dyn.paper_twist(*twist(t[i]))
        h1 = lines[i - 1 if hold else i][2]
        obs.update(lines[i - 1][2][None], h1[None], tw0, tw1, t[i] - t[i - 1])
        de, le, he = obs.estimate()
        errs.append(line_error(*lines[i], de[0], le[0], he[0]))
    return np.array(errs)


def test_true_initial_state_stays_on_truth_with_interpolated_inputs():
    """30 Hz samples of a passive motion: interpolating h and the twist beats holding them."""
    t, lines, twist = _passive_sequence(30.0, 2.0, np.random.default_rng(0))
    interp = _replay(t, lines, twist, hold=False)
    held = _replay(t, lines, twist, hold=True)
    assert interp.max() < 3e-3 and np.median(interp) < 3e-4
    assert held.max() > 10 * interp.max()


def test_switching_keeps_estimate_continuous():
    obs = LineObserver(hysteresis=0.1)
    h0 = np.array([0.6, 0.0, 0.8])
    chi = np.cross(h0, [0.3, 1.0, 0.1])
    obs.reset(h0[None], chi[None])
    assert obs.k[0] == 2
    before = obs.chi()[0].copy()
    # the normal rotates until |h_x| exceeds |h_z| by more than the hysteresis
    h1 = np.array([0.8, 0.0, 0.6])
    twist = (np.zeros(3), np.zeros(3))
    obs.update(h0[None], h0[None], twist, twist, 1e-3)
    assert obs.k[0] == 2
    obs.h_hat = h1[None].copy()
    # a direct remap: chi kept, coordinate switched
    chi_before = dyn.expand_chi(obs.chi_ab, h1[None], obs.k)
    obs._switch(h1[None])
    assert obs.k[0] == 0
    assert np.allclose(dyn.expand_chi(obs.chi_ab, h1[None], obs.k), chi_before, atol=1e-12)
    assert np.isfinite(before).all()


def test_switching_during_a_run_is_continuous_and_converges():
    """The camera rolls 90 deg about its optical axis: h_x and h_y trade places, k switches."""
    p = np.array([0.2, 0.1, 2.0])
    d_w = np.array([0.1, 1.0, 0.05])
    d_w /= np.linalg.norm(d_w)
    n_w = np.cross(p, d_w)
    v, w = np.array([0.3, -0.2, 0.1]), np.array([0.0, 0.0, np.pi / 6])
    dt, T = 1 / 30, 4.0
    ts = np.arange(0, T + 1e-9, dt)
    lines = []
    for t in ts:
        R, tt = se3_exp(v * t, w * t)
        lines.append(binormalized_from_euclidean(*transform_line(R, tt, d_w, n_w)))
    obs = LineObserver(alpha=2000.0, hysteresis=0.1)
    h0 = lines[0][2]
    obs.reset(h0[None], (np.cross(h0, [1.0, 0.0, 0.0]) / 1.5)[None])
    tw = dyn.paper_twist(v, w)
    ks, chis, errs = [obs.k[0]], [obs.chi()[0]], []
    for i in range(1, len(ts)):
        obs.update(lines[i - 1][2][None], lines[i][2][None], tw, tw, dt)
        ks.append(obs.k[0])
        chis.append(obs.chi()[0])
        errs.append(line_error(*lines[i], *(x[0] for x in obs.estimate())))
    ks, chis = np.array(ks), np.array(chis)
    switch = np.flatnonzero(np.diff(ks) != 0)
    assert len(switch) >= 1 and ks[0] != ks[-1]
    steps = np.linalg.norm(np.diff(chis, axis=0), axis=-1)
    late = np.arange(len(steps)) > len(steps) // 3      # after the initial transient
    # a switch does not make the estimate jump more than an ordinary step
    assert steps[switch].max() <= 2 * steps[late & ~np.isin(np.arange(len(steps)), switch)].max()
    assert errs[-1] < 1e-3


def test_thirty_hz_measurements_converge():
    cfg = SimConfig(duration=2.0, dt=1 / 30)
    res = paper_scenario(cfg, runs=20, seed=8)
    assert res.error[-1].max() < 1e-3


def test_montecarlo_two_hundred_lines():
    """Acceptance: 200 seeded random lines, no failure, median convergence time <= 1 s."""
    from active_sfm_lines.core.metrics import montecarlo_summary
    res = paper_scenario(SimConfig(), runs=200, seed=0)
    s = montecarlo_summary(res.error[-1], res.convergence_time())
    assert s['failures'] == 0
    assert s['convergence_time']['median'] <= 1.0


@pytest.mark.parametrize('bad,match', [
    (np.array([[np.nan, 0.0, 1.0]]), 'non-finite'),
    (np.array([[0.0, 0.0, 0.0]]), 'zero norm'),
    (np.array([[0.0, 0.0, 1.1]]), 'not a unit'),
])
def test_bad_normals_raise(bad, match):
    obs = LineObserver()
    h = np.array([[0.0, 0.0, 1.0]])
    obs.reset(h, np.array([[0.5, 0.0, 0.0]]))
    tw = (np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=match):
        obs.update(h, bad, tw, tw, 0.01)
    with pytest.raises(ValueError, match=match):
        obs.reset(bad, np.array([[0.5, 0.0, 0.0]]))
    assert np.all(np.isfinite(obs.chi_ab))


def test_bad_step_and_twist_raise():
    obs = LineObserver()
    h = np.array([[0.0, 0.0, 1.0]])
    obs.reset(h, np.array([[0.5, 0.0, 0.0]]))
    tw = (np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match='time step'):
        obs.update(h, h, tw, tw, 0.0)
    with pytest.raises(ValueError, match='non-finite'):
        obs.update(h, h, (np.array([np.inf, 0, 0]), np.zeros(3)), tw, 0.01)
    with pytest.raises(ValueError, match='expected 1 normals'):
        obs.update(np.vstack([h, h]), np.vstack([h, h]), tw, tw, 0.01)
    with pytest.raises(ValueError, match='alpha'):
        obs.set_gains(-1.0)


@pytest.mark.parametrize('seed', range(4))
def test_observer_field_is_eq_obs_z(seed):
    """The fused vector field equals eq. (obs_z) written with the dynamics module."""
    from active_sfm_lines.core.observer import gain_matrix
    rng = np.random.default_rng(seed)
    h = rng.normal(size=(3, 3))
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    obs = LineObserver(alpha=1500.0)
    obs.reset(h, np.cross(h, rng.normal(size=(3, 3))))
    nu, omega = rng.normal(size=3), rng.normal(size=(3, 3))
    h_hat = h + 0.05 * rng.normal(size=(3, 3))
    chi_ab = rng.normal(size=(3, 2))
    dh, dchi = obs.rhs(h, nu, omega)(h_hat, chi_ab)
    Om = dyn.omega_matrix(nu, h, obs.k)
    H = gain_matrix(Om, 1500.0)
    h_til = h - h_hat
    assert np.allclose(dh, dyn.reduced_h_dot(nu, omega, h, chi_ab, obs.k)
                       + np.einsum('nij,nj->ni', H, h_til), atol=1e-10)
    assert np.allclose(dchi, dyn.f_u(nu, omega, h, chi_ab, obs.k)
                       + 1500.0 * np.einsum('nij,nj->ni', Om, h_til), atol=1e-9)


@pytest.mark.parametrize('kernels', [True, False])
def test_a_normal_with_no_component_at_the_eliminated_index_raises_value_error(kernels):
    """eq. (chiz) divides by h_k: such an interval cannot be integrated (ValueError, both paths).

    The scalar kernels raised ZeroDivisionError where h_k was exactly 0.
    """
    obs = LineObserver(alpha=2000.0)
    obs.use_kernels = kernels
    h0 = np.array([[0.0, 0.6, 0.8]])                      # k = z
    obs.reset(h0, np.array([[1.0, 0.0, 0.0]]))
    before = obs.snapshot([0])
    h1 = np.array([[0.6, 0.8, 0.0]])                      # h_z = 0
    tw = (np.array([0.1, 0.0, 0.0]), np.zeros(3))
    with pytest.raises(ValueError):
        obs.update(h0, h1, tw, tw, 0.033)
    after = obs.snapshot([0])
    assert all(np.array_equal(a, b) for a, b in zip(before[:4], after[:4]))
