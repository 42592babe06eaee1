"""Model consistency: analytic line kinematics against an exact rigid-body simulation."""

import numpy as np
import pytest

from active_sfm_lines.core import dynamics as dyn
from active_sfm_lines.core import floats
from active_sfm_lines.core.geometry import binormalized_from_euclidean, se3_exp, transform_line
from geometry_helpers import line_from_point_direction

EPS = 1e-5


def _camera_lines(t, d_w, n_w, v, w, R0, t0):
    """Line in the camera frame at time t for a camera moving with constant body twist."""
    dR, dt = se3_exp(v * t, w * t)
    R = R0 @ dR
    tt = t0 + R0 @ dt
    d, n = transform_line(R, tt, d_w, n_w)
    return binormalized_from_euclidean(d, n)


def _random_case(rng):
    p = rng.uniform([-1.5, -1.5, 0.5], [1.5, 1.5, 3.5])
    u = rng.normal(size=3)
    d_w, l_w, h_w = line_from_point_direction(p, u)
    n_w = l_w * h_w
    v = rng.normal(size=3) * 0.5
    w = rng.normal(size=3) * 0.5
    R0, t0 = se3_exp(rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.3)
    return d_w, n_w, v, w, R0, t0


def _fd(fun, eps=EPS):
    return (fun(eps) - fun(-eps)) / (2 * eps)


def _rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-12)


@pytest.mark.parametrize('seed', range(10))
def test_full_state_kinematics_match_finite_differences(seed):
    rng = np.random.default_rng(seed)
    d_w, n_w, v, w, R0, t0 = _random_case(rng)
    nu, omega = dyn.paper_twist(v, w)     # the one sign conversion under test
    d, l, h = _camera_lines(0.0, d_w, n_w, v, w, R0, t0)
    chi = dyn.chi_from_line(d, l)

    def at(e):
        return _camera_lines(e, d_w, n_w, v, w, R0, t0)
    assert _rel(_fd(lambda e: at(e)[0]), dyn.d_dot(omega, d)) < 1e-6
    assert _rel(_fd(lambda e: at(e)[2]), dyn.h_dot(nu, omega, d, l, h)) < 1e-6
    assert _rel(_fd(lambda e: np.atleast_1d(at(e)[1])),
                np.atleast_1d(dyn.l_dot(nu, d, h))) < 1e-6
    assert _rel(_fd(lambda e: dyn.chi_from_line(*at(e)[:2])),
                dyn.chi_dot(nu, omega, chi, h)) < 1e-6


def test_sign_convention_is_needed():
    """Feeding the true twist straight into the paper's equations is wrong."""
    rng = np.random.default_rng(42)
    d_w, n_w, v, w, R0, t0 = _random_case(rng)
    d, l, h = _camera_lines(0.0, d_w, n_w, v, w, R0, t0)
    fd = _fd(lambda e: _camera_lines(e, d_w, n_w, v, w, R0, t0)[2])
    assert _rel(fd, dyn.h_dot(*dyn.paper_twist(v, w), d, l, h)) < 1e-6
    assert _rel(fd, dyn.h_dot(v, w, d, l, h)) > 0.1
    # the float twin used per odometry message applies the same conversion
    nu, om = floats.paper_twist(v.tolist(), w.tolist())
    assert _rel(fd, dyn.h_dot(np.array(nu), np.array(om), d, l, h)) < 1e-6


@pytest.mark.parametrize('k', [0, 1, 2])
@pytest.mark.parametrize('seed', range(6))
def test_reduced_state_matches_finite_differences_for_every_k(k, seed):
    rng = np.random.default_rng(100 + seed)
    while True:
        d_w, n_w, v, w, R0, t0 = _random_case(rng)
        d, l, h = _camera_lines(0.0, d_w, n_w, v, w, R0, t0)
        if abs(h[k]) > 0.2:        # any coordinate far enough from 0 may be eliminated
            break
    nu, omega = dyn.paper_twist(v, w)
    chi_ab = dyn.reduce_chi(dyn.chi_from_line(d, l), k)
    # the kept coordinates reproduce the full chi through eq. (chiz)
    assert np.allclose(dyn.expand_chi(chi_ab, h, k), dyn.chi_from_line(d, l), atol=1e-12)

    def chi_ab_at(e):
        dd, ll, _ = _camera_lines(e, d_w, n_w, v, w, R0, t0)
        return dyn.reduce_chi(dyn.chi_from_line(dd, ll), k)
    assert _rel(_fd(chi_ab_at), dyn.f_u(nu, omega, h, chi_ab, k)) < 1e-6
    fd_h = _fd(lambda e: _camera_lines(e, d_w, n_w, v, w, R0, t0)[2])
    assert _rel(fd_h, dyn.reduced_h_dot(nu, omega, h, chi_ab, k)) < 1e-6


def test_omega_matches_paper_matrix_for_z():
    rng = np.random.default_rng(3)
    h = rng.normal(size=3)
    h /= np.linalg.norm(h)
    nu = rng.normal(size=3)
    hx, hy, hz = h
    paper = (nu @ h) * np.array([[-hx * hy / hz, hz + hx ** 2 / hz, -hy],
                                 [-hz - hy ** 2 / hz, hx * hy / hz, hx]])   # eq. (omega)
    assert np.allclose(dyn.omega_matrix(nu, h, 2), paper, atol=1e-12)


def test_paper_expanded_chi_dot_equations():
    """Printed chi_x_dot agrees with eq. (chidyn); printed chi_y_dot has a wrong nu_z term.

    Exact nu_z term of chi_y_dot: -nu_z (h_y chi_x chi_y - h_x chi_y^2); printed:
    +nu_z (h_y chi_x^2 - h_y chi_y chi_x).
    """
    rng = np.random.default_rng(5)
    h = rng.normal(size=3)
    h /= np.linalg.norm(h)
    cx, cy = rng.normal(size=2)
    hx, hy, hz = h
    s = hx * cx + hy * cy

    def printed(nu, om):
        x = (-om[2] * cy - om[1] * s / hz
             - nu[0] * (hz * cx * cy + hy * cx * s / hz)
             + nu[1] * (hz * cx ** 2 + hx * cx * s / hz)
             - nu[2] * (hy * cx ** 2 - hx * cy * cx))
        y = (om[2] * cx + om[0] * s / hz
             - nu[0] * (hz * cy ** 2 + hy * cy * s / hz)
             + nu[1] * (hz * cx * cy + hx * cy * s / hz)
             + nu[2] * (hy * cx ** 2 - hy * cy * cx))
        return np.array([x, y])
    for _ in range(3):
        nu, om = rng.normal(size=3), rng.normal(size=3)
        exact = dyn.f_u(nu, om, h, np.array([cx, cy]), 2)
        p = printed(nu, om)
        assert np.isclose(p[0], exact[0], rtol=1e-12)
        nu_xy = nu * [1, 1, 0]          # without nu_z the printed chi_y_dot is right too
        assert np.isclose(printed(nu_xy, om)[1], dyn.f_u(nu_xy, om, h, [cx, cy], 2)[1])
        typo = p[1] - exact[1]
        assert np.isclose(typo, nu[2] * (hy * cx ** 2 - hy * cy * cx
                                         + hy * cx * cy - hx * cy ** 2))
        assert abs(typo) > 1e-3


def test_bad_input_raises():
    h = np.array([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match='h_k is zero'):
        dyn.elimination_matrix(h, 0)
    with pytest.raises(ValueError, match='0, 1 or 2'):
        dyn.elimination_matrix(h, 3)
    with pytest.raises(ValueError, match='zero norm'):
        dyn.line_from_chi(np.zeros(3))
    with pytest.raises(ValueError, match='non-finite'):
        dyn.line_from_chi(np.array([np.nan, 0, 1]))
