"""The passive and information variants of the law (docs/information_law.md)."""

import numpy as np
import pytest

from active_sfm_lines import params as schema
from active_sfm_lines.core import law as ctl
from active_sfm_lines.core.extrinsic import Extrinsic
from active_sfm_lines.core.geometry import skew
from active_sfm_lines.core.observer import LineObserver
from active_sfm_lines.core.simulation import paper_scenario, planar_scenario, SimConfig
from active_sfm_lines.core.supervisor import Controller
from active_sfm_lines.sim.world import SimWorld


def _unit(rng, n=None):
    x = rng.normal(size=(3,) if n is None else (n, 3))
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _psd(rng, n):
    B = rng.normal(size=(n, 3, 3))
    return B @ np.swapaxes(B, -1, -2)


def _hold_map(law, h, chi):
    """Return A = d nu / d u_lin of the law (hold included), as command() builds it."""
    B_lin, B_ang = ctl.hold_matrices(h, chi, law.P, law.Q, law.S)
    Bt = np.swapaxes(B_ang, -1, -2)
    C = -ctl.pinv((Bt @ B_ang).sum(-3), law.rcond) @ (Bt @ B_lin).sum(-3)
    return law.P + law.Q @ C


@pytest.mark.parametrize('planar', [False, True])
@pytest.mark.parametrize('n', [1, 3])
def test_information_gradient_matches_finite_differences(planar, n):
    """d/du of the rate of the soft minimum of lambda_min(Y_i + dt (nu^T h_i)^2 (I - h h^T))."""
    rng = np.random.default_rng(7 + n + 10 * planar)
    # a camera offset from the rotation axis: Q != 0, the hold feeds into nu
    act = ctl.Planar(Extrinsic(t=np.array([0.2, -0.1, 0.3]))) if planar else ctl.SixDof()
    law = ctl.ActiveLaw(act)
    for trial in range(5):
        h = _unit(rng, n)
        chi = np.cross(h, rng.normal(size=(n, 3)))
        A = _hold_map(law, h, chi)
        Y = _psd(rng, n)
        lam = ctl.plane_min_eigenvalue(Y, h)
        u = rng.normal(size=act.n_lin)
        dt, eps = 1e-6, 1e-2          # the rate is quadratic in u: central differences exact

        def phi(u):
            nu = A @ u
            rate = (h @ nu)[:, None, None] ** 2 * (np.eye(3) - h[:, :, None] * h[:, None, :])
            return ctl.info_objective(ctl.plane_min_eigenvalue(Y + dt * rate, h))
        fd = np.array([(phi(u + e) - phi(u - e)) / (2 * eps * dt)
                       for e in np.eye(act.n_lin) * eps])
        g = ctl.info_gradient(u, A, h, lam)
        assert np.allclose(g, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max()), (g, fd)
        # the rank-1 structure: one line's lambda_min grows at (nu^T h)^2, gradient along A^T h
        if n == 1:
            a = h[0] @ A
            w, s = ctl.info_weights(lam)
            assert np.allclose(g, 2 * s * (a @ u) * a)


def test_information_maximiser_is_the_best_direction_and_closed_form_for_one_line():
    rng = np.random.default_rng(3)
    for n in (1, 2, 4):
        h = _unit(rng, n)
        for A in (np.eye(3), rng.normal(size=(3, 2))):
            w = rng.dirichlet(np.ones(n))
            M = ctl.info_rate_matrix(A, h, w)
            u = rng.normal(size=A.shape[1])
            g = (h @ A)[0] if n == 1 else None
            best = ctl.info_maximiser(M, u, 0.7, g)
            assert np.isclose(np.linalg.norm(best), 0.7) and best @ u >= 0
            trial = rng.normal(size=(500, A.shape[1]))
            trial *= 0.7 / np.linalg.norm(trial, axis=-1, keepdims=True)
            assert best @ M @ best >= np.einsum('ki,ij,kj->k', trial, M, trial).max() - 1e-12
            if n == 1:      # the rank-1 closed form agrees with the eigen-decomposition
                a = h[0] @ A
                assert np.allclose(best, 0.7 * np.sign(a @ u) * a / np.linalg.norm(a))
                assert np.allclose(best, ctl.info_maximiser(M, u, 0.7))


def test_line_information_accumulates_sigma1_and_follows_rotation():
    rng = np.random.default_rng(5)
    h = _unit(rng, 2)
    chi = np.cross(h, rng.normal(size=(2, 3)))
    acc = ctl.LineInformation((2,))
    nu = rng.normal(size=3)
    # a pure rotation carries Y without changing its eigenvalues (to first order in dt)
    for _ in range(100):
        acc.update(h, chi, nu, np.zeros(3), 0.01)
    lam = acc.smallest(h)
    assert np.all(lam > 0)
    ev = np.linalg.eigvalsh(acc.Y)
    acc2 = ctl.LineInformation((2,))
    acc2.Y = acc.Y.copy()
    w = 0.5 * h[0]
    acc2.update(h, chi, np.zeros(3), w, 0.01)             # nu = 0: transport only
    Phi = np.eye(3) + 0.01 * skew(w)
    expect = np.linalg.inv(Phi).T @ acc.Y @ np.linalg.inv(Phi)
    assert np.allclose(acc2.Y, expect)
    assert np.allclose(np.linalg.eigvalsh(acc2.Y)[0], ev[0], rtol=1e-3)
    # nu along h (the orbit: depth constant, b = h x nu = 0, no transport): the level grows
    # by exactly (nu^T h)^2 dt
    h1 = np.array([[0.0, 0.0, 1.0]])
    acc3 = ctl.LineInformation((1,))
    for _ in range(50):
        acc3.update(h1, np.array([[0.5, 0.0, 0.0]]), np.array([0.0, 0.0, 0.8]), np.zeros(3),
                    0.02)
    assert np.isclose(acc3.smallest(h1)[0], 0.64 * 1.0)


def test_information_weights_favour_the_least_known_line():
    w, s = ctl.info_weights(np.array([0.0, 0.5, 2.0]))
    assert np.isclose(w.sum(), 1.0) and w[0] > 0.99 and s > 0
    assert np.allclose(ctl.info_weights(np.zeros(3))[0], 1 / 3)
    phi = ctl.info_objective(np.array([0.2, 0.3, 0.4]))
    low = 0.2 + ctl.INFO_FLOOR                     # min <= M_-p <= N^(1/p) min
    assert low <= phi <= low * 3 ** (1 / ctl.INFO_POWER)
    with pytest.raises(ValueError, match='information'):
        ctl.info_weights(np.array([np.nan, 0.0]))


def test_information_law_checks_its_inputs():
    with pytest.raises(ValueError, match='finite nu_max'):
        ctl.ActiveLaw(variant='information', nu_max=np.inf)
    law = ctl.ActiveLaw(variant='information')
    law.reset(np.array([0.1, 0.0, 0.0]))
    h = np.array([[0.0, 0.0, 1.0]])
    chi = np.array([[0.5, 0.0, 0.0]])
    for use in (True, False):
        law.use_kernels = use
        with pytest.raises(ValueError, match='info'):
            law.command(h, chi, info=np.array([-1.0]))
        with pytest.raises(ValueError, match='info'):
            law.command(h, chi, info=np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match='info_power'):
        ctl.ActiveLaw(info_power=0.0)


def test_information_law_holds_sigma_des_once_the_least_known_line_is_known():
    """6 dof, one line: full speed along h, then (latched) sigma_1^2 held at sigma_des[0]."""
    h = np.array([[0.0, 0.6, 0.8]])
    chi = np.array([[0.5, 0.0, 0.0]])
    for use in (True, False):
        law = ctl.ActiveLaw(variant='information', nu_max=1.0, nu_dot_max=5.0)
        law.use_kernels = use
        law.reset(np.array([0.3, 0.0, 0.1]))
        for _ in range(200):
            c = law.command(h, chi, info=np.zeros(1))
            law.advance(c['u_lin_dot'], 0.005)
        assert np.allclose(law.u_lin, h[0], atol=1e-6)          # the orbit's velocity
        assert not law._known
        c = law.command(h, chi, info=np.array([ctl.INFO_TARGET]))
        law.advance(c['u_lin_dot'], 0.005)
        assert law._known
        for _ in range(200):                                    # latched: info back to 0
            c = law.command(h, chi, info=np.zeros(1))
            law.advance(c['u_lin_dot'], 0.005)
        assert np.allclose(law.u_lin, np.sqrt(0.1) * h[0], atol=1e-6)
        assert np.isclose(c['sigma2'][0], 0.1, atol=1e-6)
        law.reset(np.array([0.3, 0.0, 0.1]))
        assert not law._known


@pytest.mark.parametrize('base', ['6dof', 'planar'])
def test_passive_keeps_speed_and_direction(base):
    cfg = SimConfig(duration=3.0, variant='passive', base=base, nu0=0.8)
    res = (paper_scenario(cfg, runs=6, seed=1) if base == '6dof'
           else planar_scenario(cfg, n_lines=3, seed=1, runs=2))
    n_lin = 3 if base == '6dof' else 2
    u = res.u[..., :n_lin]
    assert np.allclose(np.linalg.norm(u, axis=-1), 0.8, rtol=0, atol=1e-12)
    assert np.allclose(u, u[:1], rtol=0, atol=1e-12)                # direction constant
    speed = np.linalg.norm(res.nu, axis=-1)
    assert np.allclose(speed, 0.8, rtol=0, atol=1e-12)             # |nu| constant
    assert np.allclose(res.nu, res.nu[:1], rtol=0, atol=1e-12)      # nu in the camera frame
    assert np.abs(res.omega).max() > 0.05                          # the hold still rotates


@pytest.mark.parametrize('base', ['6dof', 'planar'])
@pytest.mark.parametrize('variant', ['bounded', 'passive', 'information'])
def test_simulated_variants_respect_speed_and_acceleration_limits(base, variant):
    cfg = SimConfig(duration=2.0, variant=variant, base=base, nu0=0.5, nu_max=0.6,
                    nu_dot_max=2.0)
    res = (paper_scenario(cfg, runs=8, seed=4) if base == '6dof'
           else planar_scenario(cfg, n_lines=3, seed=4, runs=2))
    u = res.u[..., :3 if base == '6dof' else 2]
    assert np.linalg.norm(u, axis=-1).max() <= 0.6 + 1e-12
    acc = np.linalg.norm(np.diff(u, axis=0), axis=-1) / cfg.dt
    assert acc.max() <= 2.0 + 1e-9
    if variant != 'passive':
        assert acc.max() > 0.5                   # the law did move the velocity


@pytest.mark.parametrize('variant', ctl.VARIANTS)
def test_controller_respects_its_limits_with_every_variant(variant):
    w = SimWorld(n_lines=3, odom_noise=0, normal_noise=0)
    c = Controller(variant=variant, speed_max=0.4, accel_max=1.0, wz_max=0.3,
                   wz_accel_max=1.0, start_speed=0.2)
    us = []
    for k in range(300):
        t = k * 0.02
        w.advance(t)
        ids, h = w.normals()
        _, d, l, _ = w.true_lines()
        c.set_normals(t, ids, h)
        c.set_estimates(t, t, ids, d / l[:, None])
        c.set_odom(t)
        out = c.step(t)
        w.set_command(out['u'])
        us.append(out['u'])
    us = np.array(us)
    assert out['state'] == 'active'
    speed = np.linalg.norm(us[:, :2], axis=1)
    assert speed.max() <= 0.4 + 1e-9 and np.all(np.abs(us[:, 2]) <= 0.3 + 1e-9)
    assert np.all(np.linalg.norm(np.diff(us[:, :2], axis=0), axis=1) / 0.02 <= 1.0 + 1e-6)
    assert np.all(np.abs(np.diff(us[:, 2])) / 0.02 <= 1.0 + 1e-6)
    if variant == 'passive':          # the start velocity, kept
        active = speed > 0.2 - 1e-9
        assert np.allclose(us[active][:, :2], us[active][0, :2], atol=1e-12)
        assert np.allclose(speed[-100:], 0.2)
    if variant == 'information':      # full speed, and the core kept each id's information
        assert speed[-1] > 0.4 - 1e-6
        assert sorted(c.info) == [0, 1, 2]
        assert all(np.linalg.eigvalsh(Y)[-1] > 0 for Y, _ in c.info.values())


def test_controller_forgets_the_information_of_lines_unseen_for_a_second():
    c = Controller(variant='information')
    h = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    chi = np.array([[0.0, 0.5, 0.0], [0.4, 0.0, 0.0]])
    c.u = np.array([0.3, 0.1, 0.0])
    c._information(0.0, [4, 5], h, chi, 0.0)
    lv = c._information(0.5, [4, 5], h, chi, 0.5)
    assert sorted(c.info) == [4, 5] and np.all(lv >= 0)
    c._information(1.2, [5], h[1:], chi[1:], 0.7)
    assert sorted(c.info) == [4, 5]
    c._information(1.6, [5], h[1:], chi[1:], 0.4)
    assert sorted(c.info) == [5]
    c.set_params(variant='bounded')
    assert c._information(2.0, [5], h[1:], chi[1:], 0.4) is None and c.info == {}


def test_information_law_beats_passive_on_a_small_batch():
    """Regression guard of the README acceptance (100 runs there): 6 dof, one line, 10 s.

    The duration matters: a passive camera that passes through its line late (straight at
    1 m/s) loses its estimate, and that counts only if the run lasts long enough.
    """
    out = {}
    for v in ('passive', 'information'):
        cfg = SimConfig(duration=10.0, variant=v, nu0=1.0, nu_max=1.0)
        ct = paper_scenario(cfg, runs=30, seed=5).convergence_time()[:, 0]
        out[v] = np.where(np.isfinite(ct), ct, np.inf)
    assert np.all(np.isfinite(out['information']))
    for q in (50, 95):
        assert (np.percentile(out['passive'], q, method='higher')
                >= 2 * np.percentile(out['information'], q, method='higher'))


def test_information_law_no_worse_than_bounded_with_noise_on_the_planar_base():
    """Issue 13, with noise: final errors no worse than the eigenvalue (bounded) law's.

    The case that missed it with INFO_TARGET 0.3 (planar base, one line, the estimator node's
    information gain schedule, 2e-4 rad / 2 %; docs/information_law.md, "When to hold"), on 30
    seeded runs: measured median 8.51e-4 against 1.01e-3, p95 2.63e-3 against 2.65e-3 (with
    0.3 this test fails: median 1.016e-3 against 1.012e-3 here, 1.22e-3 against 1.17e-3 over
    100 runs).
    """
    node = schema.defaults('estimator')          # the node's gain schedule, one source
    schedule = {k: node[k] for k in ('alpha', 'alpha_final', 'gain_schedule', 'alpha_kappa')}
    out = {}
    for v in ('bounded', 'information'):
        cfg = SimConfig(variant=v, base='planar', nu0=1.0, nu_max=1.0, noise_h=2e-4,
                        noise_twist=0.02, **schedule)
        out[v] = planar_scenario(cfg, n_lines=1, seed=5, runs=30).error[-1].ravel()
    for q in (50, 95):
        assert np.percentile(out['information'], q) <= np.percentile(out['bounded'], q), q


def test_observer_accepts_one_gain_per_line():
    rng = np.random.default_rng(8)
    h = _unit(rng, 3)
    chi = np.cross(h, rng.normal(size=(3, 3)))
    tw = (np.array([0.2, -0.1, 0.3]), np.array([0.0, 0.1, 0.0]))
    alpha = np.array([50.0, 300.0, 2000.0])
    whole = LineObserver()
    whole.use_kernels = False
    whole.reset(h, chi)
    whole.update(h, h, tw, tw, 0.01, alpha=alpha)
    for i in range(3):
        one = LineObserver()
        one.use_kernels = False
        one.reset(h[i:i + 1], chi[i:i + 1])
        one.update(h[i:i + 1], h[i:i + 1], tw, tw, 0.01, alpha=alpha[i])
        # sub-steps follow the largest gain: compare with the same number of sub-steps
        one2 = LineObserver(max_substep=0.01 / whole_substeps(alpha, tw, chi, h))
        one2.use_kernels = False
        one2.reset(h[i:i + 1], chi[i:i + 1])
        one2.update(h[i:i + 1], h[i:i + 1], tw, tw, 0.01, alpha=alpha[i])
        assert np.allclose(one2.chi_ab, whole.chi_ab[i:i + 1], atol=1e-12)
        assert np.allclose(one.chi_ab, whole.chi_ab[i:i + 1], atol=1e-4)
    with pytest.raises(ValueError, match='alpha'):
        whole.update(h, h, tw, tw, 0.01, alpha=np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match='alpha'):
        whole.update(h, h, tw, tw, 0.01, alpha=np.array([1.0, 1.0]))


def whole_substeps(alpha, tw, chi, h):
    from active_sfm_lines.core import kernels
    return kernels.n_substeps(0.01, 0.005, float(alpha.max()), np.abs(tw[0]).max(),
                              np.abs(tw[1]).max(), float(np.linalg.norm(chi, axis=-1).max()))
