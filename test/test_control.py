"""Eigenvalues, Jacobians, gain matrix and the active control law."""

import numpy as np
import pytest

from active_sfm_lines.core import law as ctl
from active_sfm_lines.core import dynamics as dyn
from active_sfm_lines.core.extrinsic import Extrinsic
from active_sfm_lines.core.observer import gain_matrix
from active_sfm_lines.core.simulation import paper_scenario, planar_scenario, SimConfig
from geometry_helpers import planar_map


def _unit(rng, n=None):
    x = rng.normal(size=(3,) if n is None else (n, 3))
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


@pytest.mark.parametrize('seed', range(5))
def test_eigenvalues_closed_form_and_rank(seed):
    rng = np.random.default_rng(seed)
    h = _unit(rng)
    nu = rng.normal(size=3)
    k = dyn.eliminated_index(h)
    Om = dyn.omega_matrix(nu, h, k)
    ev = np.linalg.eigvalsh(Om @ Om.T)
    assert np.allclose(ev, ctl.eigenvalues(nu, h, k), rtol=1e-10)
    assert ev[0] > 1e-6                                  # full rank when nu^T h != 0
    assert np.isclose(ev[1] / ev[0], 1 / h[k] ** 2)      # sigma_2^2 / sigma_1^2 = 1 / h_k^2
    nu_perp = nu - h * (nu @ h)
    Om0 = dyn.omega_matrix(nu_perp, h, k)
    assert np.linalg.matrix_rank(Om0 @ Om0.T, tol=1e-12) == 0   # rank lost iff nu^T h = 0


@pytest.mark.parametrize('seed', range(5))
def test_gain_matrix_positive_definite(seed):
    rng = np.random.default_rng(seed)
    h = _unit(rng)
    k = dyn.eliminated_index(h)
    for nu in (rng.normal(size=3), np.cross(h, rng.normal(size=3))):   # excited and nu^T h = 0
        H = gain_matrix(dyn.omega_matrix(nu, h, k), 2000.0)
        assert np.allclose(H, H.T)
        assert np.linalg.eigvalsh(H).min() > 0.5
    # H = V diag(2 sqrt(alpha) sigma_i, 1) V^T: h is the eigenvector with eigenvalue 1
    nu = rng.normal(size=3)
    H = gain_matrix(dyn.omega_matrix(nu, h, k), 2000.0)
    assert np.allclose(H @ h, h, atol=1e-10)
    s = np.sqrt(ctl.eigenvalues(nu, h, k))
    assert np.allclose(np.sort(np.linalg.eigvalsh(H))[1:],
                       np.sort(np.maximum(2 * np.sqrt(2000.0) * s, 1.0)), rtol=1e-8)


@pytest.mark.parametrize('seed', range(5))
def test_eigen_jacobian_matches_paper_formula_and_fd(seed):
    rng = np.random.default_rng(seed)
    h = _unit(rng)
    nu = rng.normal(size=3)
    k = dyn.eliminated_index(h)
    J = ctl.eigen_jacobian(nu, h, k)
    # paper: J_i = [v_i^T dOO^T/dnu_j v_i]_j with v_i the eigenvectors of Omega Omega^T
    Om = dyn.omega_matrix(nu, h, k)
    _, V = np.linalg.eigh(Om @ Om.T)
    eps = 1e-6
    Jp = np.zeros((2, 3))
    Jfd = np.zeros((2, 3))
    for j in range(3):
        dn = np.zeros(3)
        dn[j] = eps
        Op, Omn = dyn.omega_matrix(nu + dn, h, k), dyn.omega_matrix(nu - dn, h, k)
        dOO = (Op @ Op.T - Omn @ Omn.T) / (2 * eps)
        Jp[:, j] = [V[:, i] @ dOO @ V[:, i] for i in range(2)]
        Jfd[:, j] = (np.linalg.eigvalsh(Op @ Op.T) - np.linalg.eigvalsh(Omn @ Omn.T)) / (2 * eps)
    assert np.allclose(J, Jp, atol=1e-7)
    assert np.allclose(J, Jfd, atol=1e-7)
    assert np.linalg.matrix_rank(J, tol=1e-9) == 1
    # numerically computed J (paper formula) has a round-off second singular value; the
    # rank-revealing pseudo-inverse must agree with the exact rank-1 one
    assert np.allclose(ctl.pinv(Jp), ctl.pinv(J), atol=1e-5)
    assert np.abs(ctl.pinv(Jp)).max() < 1e3


def test_eigen_jacobian_h_matches_fd():
    rng = np.random.default_rng(9)
    h = _unit(rng)
    nu = rng.normal(size=3)
    k = dyn.eliminated_index(h)
    Js = ctl.eigen_jacobian_h(nu, h, k)
    eps = 1e-6
    fd = np.stack([(ctl.eigenvalues(nu, h + e, k) - ctl.eigenvalues(nu, h - e, k)) / (2 * eps)
                   for e in np.eye(3) * eps], -1)
    assert np.allclose(Js, fd, atol=1e-7)


def test_hold_gives_paper_omega_for_one_line():
    rng = np.random.default_rng(1)
    h = _unit(rng)
    chi = np.cross(h, rng.normal(size=3))
    law = ctl.ActiveLaw()
    nu = rng.normal(size=3)
    law.reset(nu)
    c = law.command(h[None], chi[None])
    assert np.allclose(c['omega'], (nu @ h) * chi, atol=1e-10)     # omega = (nu^T h) chi_hat
    assert np.abs(c['h_dot']).max() < 1e-10
    # and the true h_dot under that twist vanishes when chi_hat = chi
    d, l = dyn.line_from_chi(chi)
    assert np.abs(dyn.h_dot(c['nu'], c['omega'], d, l, h)).max() < 1e-10


def test_best_reachable_is_least_squares():
    hk = 0.8
    best = ctl.best_reachable((0.1, 0.2), hk)
    s = np.linspace(0, 0.5, 200001)
    cost = (0.1 - s) ** 2 + (0.2 - s / hk ** 2) ** 2
    assert np.isclose(best[0], s[np.argmin(cost)], atol=1e-5)
    assert np.isclose(best[1] / best[0], 1 / hk ** 2)
    assert np.allclose(ctl.best_reachable((0.1, 0.2), np.sqrt(0.5)), (0.1, 0.2))


def test_default_law_bounded_and_reaches_best_eigenvalues():
    cfg = SimConfig(duration=10.0, nu_max=0.5)
    res = paper_scenario(cfg, runs=8, seed=11)
    speed = np.linalg.norm(res.nu, axis=-1)
    assert res.stopped is None
    assert speed.max() <= 0.5 + 1e-9
    assert np.allclose(res.sigma2[-1], res.best_sigma2, rtol=0.01)
    # the bound is not what keeps it small: without saturation it stays bounded too
    cfg = SimConfig(duration=10.0, nu_max=np.inf)
    res = paper_scenario(cfg, runs=8, seed=11)
    speed = np.linalg.norm(res.nu, axis=-1)
    assert speed.max() < 1.0
    assert np.abs(speed[-1] - speed[-200]).max() < 1e-3        # settled
    assert np.allclose(res.sigma2[-1], res.best_sigma2, rtol=0.01)


def test_paper_law_null_space_grows_like_exp_k2():
    for k2 in (1.0, 0.5):
        cfg = SimConfig(duration=5.0, variant='paper', k2=k2)
        res = paper_scenario(cfg, runs=1, seed=2)
        t = res.t
        h = res.true['h'][:, 0, 0]
        nu = res.nu[:, 0]
        perp = np.linalg.norm(nu - h * np.sum(nu * h, -1, keepdims=True), axis=-1)
        t_end = min(t[-1], res.diverged_at[0])     # halted once |nu| > nu_abort
        sel = (t > 1.0) & (t < t_end - 0.2)
        assert sel.sum() > 300
        slope = np.polyfit(t[sel], np.log(perp[sel]), 1)[0]
        assert abs(slope - k2) < 0.1 * k2, slope
        assert np.linalg.norm(nu[sel][-1]) > 3 * np.linalg.norm(nu[0])


def test_planar_commands_lie_in_base_span():
    ext = Extrinsic()
    G = planar_map(ext)
    law = ctl.ActiveLaw(ctl.Planar(ext))
    rng = np.random.default_rng(4)
    law.reset(rng.normal(size=2))
    h = _unit(rng, 3)
    chi = np.cross(h, rng.normal(size=(3, 3)))
    c = law.command(h, chi)
    v, w = dyn.paper_twist(c['nu'], c['omega'])
    tw = np.concatenate([v, w])
    coef, *_ = np.linalg.lstsq(G, tw, rcond=None)
    assert np.linalg.norm(G @ coef - tw) < 1e-12
    assert np.allclose(coef, c['u'])
    # a generic 6-dof twist is not in that span
    other = rng.normal(size=6)
    coef, *_ = np.linalg.lstsq(G, other, rcond=None)
    assert np.linalg.norm(G @ coef - other) > 0.1


def test_planar_three_lines_converge():
    cfg = SimConfig(duration=5.0, base='planar')
    res = planar_scenario(cfg, n_lines=3, seed=0)
    assert res.stopped is None
    assert res.error[-1].max() < 0.01
    assert np.all(res.convergence_time()[0] < 5.0)
    assert np.abs(res.u[:, 0, :2]).max() <= cfg.nu_max + 1e-9


def test_law_rejects_bad_gains_and_inputs():
    law = ctl.ActiveLaw()
    with pytest.raises(ValueError, match='k1'):
        law.set_gains(k1=-1)
    with pytest.raises(ValueError, match='sigma_des'):
        law.set_gains(sigma_des=(0.2, 0.1))
    with pytest.raises(ValueError, match='variant'):
        law.set_gains(variant='fast')
    assert law.k1 == 1.0
    law.reset(np.ones(3))
    with pytest.raises(ValueError, match='unit'):
        law.command(np.array([[0.0, 0.0, 2.0]]), np.zeros((1, 3)))
    with pytest.raises(ValueError, match='non-finite'):
        law.command(np.array([[0.0, 0.0, 1.0]]), np.array([[np.nan, 0, 0]]))
