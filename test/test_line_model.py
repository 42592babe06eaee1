"""Line chart, transform and measurement model of the line filter: Jacobians vs differences."""

import numpy as np
import pytest

from active_sfm_lines.core import line_model as lm
from active_sfm_lines.core.geometry import (binormalized_from_euclidean, line_error, se3_exp,
                                            transform_line)
from geometry_helpers import line_from_point_direction

EPS = 1e-6


def _random_case(rng, big=False):
    d, l, h = line_from_point_direction(rng.uniform([-1, -1, 1], [1, 1, 3]), rng.normal(size=3))
    Q, c = lm.from_line(d, l, h)
    Q, c = lm.retract(Q, c, rng.normal(size=4) * 0.3)      # a generic basis, chi off b1
    s = 1.5 if big else 0.2
    R, _ = se3_exp(np.zeros(3), rng.normal(size=3) * s)
    t = rng.normal(size=3) * 0.3 * s
    return Q, c, R, t


def _perturbed_pose(R, t, eps):
    dR, dt = se3_exp(eps[:3], eps[3:])
    return R @ dR, t + R @ dt


def test_transform_matches_geometry():
    rng = np.random.default_rng(0)
    for _ in range(5):
        Q, c, R, t = _random_case(rng, big=True)
        d, l, h, _ = lm.to_line(Q, c)
        dB, nB = transform_line(R, t, d, l * h)
        ref = binormalized_from_euclidean(dB, nB)
        QB, cB = lm.transform(Q, c, R, t, jacobian=False)
        assert line_error(*ref, *lm.to_line(QB, cB)[:3]) < 1e-12
        assert np.allclose(QB.T @ QB, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(QB), 1)


@pytest.mark.parametrize('big', [False, True])
def test_transform_jacobian_vs_finite_differences(big):
    rng = np.random.default_rng(1 + big)
    for _ in range(6):
        Q, c, R, t = _random_case(rng, big)
        QB, cB, J = lm.transform(Q, c, R, t)
        Jn = np.zeros((4, 10))
        for k in range(10):
            e = np.zeros(10)
            e[k] = EPS
            out = []
            for sgn in (1, -1):
                Qp, cp = lm.retract(Q, c, sgn * e[:4])
                Q2, c2 = lm.transform(Qp, cp, *_perturbed_pose(R, t, sgn * e[4:]),
                                      jacobian=False)
                out.append(lm.local(QB, cB, Q2, c2))
            Jn[:, k] = (out[0] - out[1]) / (2 * EPS)
        assert np.abs(J - Jn).max() < 1e-7 * max(1.0, np.abs(J).max())


def side_case(l=2.0, tz=0.5):
    """Return a line (h = z, b1 = x, d = y) and a camera whose plane normal is along b1.

    n_B = h - t x chi = (tz / l, 0, 0) for t = (l, 0, tz): R^T b1 is parallel to h_B, so
    the transform must build B's basis from b2.
    """
    Q = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])     # [z, x, y]
    c = np.array([0.0, 1.0 / l])
    return Q, c, np.eye(3), np.array([l, 0.0, tz])


def test_transform_basis_switch_jacobian():
    Q, c, R, t = side_case()
    QB, cB, J = lm.transform(Q, c, R, t)
    assert abs(abs(QB[:, 0] @ Q[:, 1]) - 1) < 1e-12
    Jn = np.zeros((4, 10))
    for k in range(10):
        e = np.zeros(10)
        e[k] = EPS
        out = []
        for sgn in (1, -1):
            Qp, cp = lm.retract(Q, c, sgn * e[:4])
            Q2, c2 = lm.transform(Qp, cp, *_perturbed_pose(R, t, sgn * e[4:]), jacobian=False)
            out.append(lm.local(QB, cB, Q2, c2))
        Jn[:, k] = (out[0] - out[1]) / (2 * EPS)
    assert np.abs(J - Jn).max() < 1e-7 * max(1.0, np.abs(J).max())


def test_transform_batches_and_rejects_a_line_through_the_centre():
    rng = np.random.default_rng(3)
    cases = [_random_case(rng) for _ in range(4)]
    Q, c, R, t = (np.array(x) for x in zip(*cases))
    QB, cB, J = lm.transform(Q, c, R, t)
    for k in range(4):
        q, cc, j = lm.transform(*cases[k])
        assert np.allclose(q, QB[k]) and np.allclose(cc, cB[k]) and np.allclose(j, J[k])
    # camera B on the line: |n_B| = 0
    d, l, h = np.array([0.0, 1.0, 0.0]), 2.0, np.array([1.0, 0.0, 0.0])
    Q, c = lm.from_line(d, l, h)
    p0 = l * np.cross(d, h)
    with pytest.raises(ValueError, match='camera centre'):
        lm.transform(Q, c, np.eye(3), p0 + 0.7 * d)


def test_residual_jacobian_sign_invariance_and_angle():
    rng = np.random.default_rng(4)
    for _ in range(5):
        Q, c, _, _ = _random_case(rng)
        g = rng.normal(size=3) * 0.05
        hm = Q[:, 0] + g - Q[:, 0] * (g @ Q[:, 0])
        hm /= np.linalg.norm(hm)
        r, J = lm.residual(Q, hm)
        r2, J2 = lm.residual(Q, -hm)
        assert np.allclose(r, r2) and np.allclose(J, J2)
        ang = np.arccos(min(1.0, abs(hm @ Q[:, 0])))
        assert np.isclose(np.linalg.norm(r), np.sin(ang))
        Jn = np.zeros((2, 4))
        for k in range(4):
            e = np.zeros(4)
            e[k] = EPS
            Jn[:, k] = (lm.residual(lm.retract(Q, c, e)[0], hm)[0]
                        - lm.residual(lm.retract(Q, c, -e)[0], hm)[0]) / (2 * EPS)
        assert np.abs(J - Jn).max() < 1e-8
    assert np.allclose(lm.residual(Q, Q[:, 0])[0], 0)


def test_view_residual_chain_rule_and_cost_gradient():
    """view_residual's Jacobians: exact in B's chart; the gradient of |r|^2 in any basis."""
    rng = np.random.default_rng(5)
    for _ in range(5):
        Q, c, R, t = _random_case(rng, big=True)
        QB, cB = lm.transform(Q, c, R, t, jacobian=False)
        hm = QB[:, 0] + rng.normal(size=3) * 0.03
        hm /= np.linalg.norm(hm)
        r, Jl, Jp = lm.view_residual(Q, c, R, t, hm)
        J = np.concatenate([Jl, Jp], -1)
        Jn = np.zeros((2, 10))
        gn = np.zeros(10)
        for k in range(10):
            e = np.zeros(10)
            e[k] = EPS
            outs, costs = [], []
            for sgn in (1, -1):
                Qp, cp = lm.retract(Q, c, sgn * e[:4])
                Rp, tp = _perturbed_pose(R, t, sgn * e[4:])
                Q2, c2 = lm.transform(Qp, cp, Rp, tp, jacobian=False)
                # the residual in B's chart: retract B's nominal chart to the perturbed line
                QBp, _ = lm.retract(QB, cB, lm.local(QB, cB, Q2, c2))
                outs.append(lm.residual(QBp, hm)[0])
                costs.append(np.sum(lm.view_residual(Qp, cp, Rp, tp, hm)[0] ** 2))
            Jn[:, k] = (outs[0] - outs[1]) / (2 * EPS)
            gn[k] = (costs[0] - costs[1]) / (2 * EPS)
        assert np.abs(J - Jn).max() < 1e-7
        assert np.abs(2 * r @ J - gn).max() < 1e-7


def test_retract_local_roundtrip_and_sign():
    rng = np.random.default_rng(6)
    Q, c, _, _ = _random_case(rng)
    for _ in range(5):
        delta = rng.normal(size=4) * 0.5
        Q2, c2 = lm.retract(Q, c, delta)
        assert np.allclose(lm.local(Q, c, Q2, c2), delta, atol=1e-10)
        # (-h, -chi) is the same line: same local coordinates
        Qm = Q2 * np.array([-1.0, 1.0, -1.0])        # [-h, b1, -b2], chi -> -chi
        assert np.allclose(lm.local(Q, c, Qm, c2 * [-1, 1]), delta, atol=1e-10)


def test_to_line_is_never_nan_and_signs_h():
    h = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    Q, c = lm.from_h(h, 2.0)
    d, l, hh, chi = lm.to_line(Q, c)
    assert np.allclose(l, 2.0) and np.allclose(np.sum(d * hh, -1), 0)
    d, l, hh, chi = lm.to_line(Q, np.zeros((2, 2)), h_ref=-h)
    assert np.all(np.isfinite(d)) and np.allclose(l, 1 / lm.CHI_MIN) and np.allclose(hh, -h)
    with pytest.raises(ValueError, match='unit'):
        lm.from_h([0.0, 0.0, 2.0], 1.0)
    with pytest.raises(ValueError, match='non-finite'):
        lm.from_h([np.nan, 0.0, 1.0], 1.0)
