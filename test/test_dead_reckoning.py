"""Dead-reckoned camera poses and the pose covariance of relative twist noise."""

import numpy as np
import pytest

from active_sfm_lines.core.dead_reckoning import (as_arrays, DeadReckoner, relative,
                                                  se3_exp_floats)
from active_sfm_lines.core.estimator import TwistBuffer
from active_sfm_lines.core.extrinsic import Extrinsic
from active_sfm_lines.core.geometry import se3_exp


def _odom(t):
    """Return a smooth, quickly turning base twist (v, w) in base_link."""
    return (np.array([0.4 * np.cos(3 * t), 0.3 * np.sin(2 * t), 0.0]),
            np.array([0.0, 0.0, 1.5 * np.cos(4 * t)]))


def test_se3_exp_floats_matches_geometry():
    rng = np.random.default_rng(0)
    for s in (1e-9, 1e-4, 0.3, 2.0):
        v, w = rng.normal(size=3), rng.normal(size=3) * s
        R, t = se3_exp(v, w)
        R2, t2 = se3_exp_floats(v.tolist(), w.tolist())
        assert np.allclose(np.array(R2).reshape(3, 3), R, atol=1e-14)
        assert np.allclose(t2, t, atol=1e-14)


def test_poses_integrate_the_interpolated_twist_exactly():
    """Against a fine integration of TwistBuffer's interpolation (true twist = -paper)."""
    ext = Extrinsic.from_rpy([0.2, -0.1, 0.3], [0.05, -0.02, 0.1])
    dr, buf = DeadReckoner(ext), TwistBuffer(ext)
    ts = np.arange(0.0, 1.0 + 1e-9, 0.02)
    for t in ts:
        dr.add(t, *_odom(t))
        buf.add(t, *_odom(t))
    R, p = np.eye(3), np.zeros(3)
    n = 8000
    h = 0.77 / n
    for k in range(n):
        nu, om = buf.at((k + 0.5) * h)
        dR, dp = se3_exp(-nu * h, -om * h)
        p, R = p + R @ dp, R @ dR
    R2, p2 = as_arrays(dr.pose(0.77))
    assert np.abs(R2 - R).max() < 1e-8 and np.abs(p2 - p).max() < 1e-8
    # a stamp on a sample, and the held part past the newest one
    Rs, ps = as_arrays(dr.pose(0.5))
    assert np.allclose(Rs.T @ Rs, np.eye(3), atol=1e-12)
    v_c, w_c = ext.camera_twist(*_odom(1.0))
    Rh, ph = as_arrays(dr.pose(1.03, hold=0.05))
    R1, p1 = as_arrays(dr.pose(1.0))
    dR, dp = se3_exp(v_c * 0.03, w_c * 0.03)
    assert np.allclose(Rh, R1 @ dR) and np.allclose(ph, p1 + R1 @ dp)
    with pytest.raises(ValueError, match='no odometry'):
        dr.pose(1.1, hold=0.05)
    with pytest.raises(ValueError, match='no odometry'):
        dr.pose(-0.01)
    for t in (0.33, 1.0, 1.03):
        nu, om = buf.at(t, hold=0.05)
        assert np.allclose(dr.twist_at(t, hold=0.05), np.r_[-nu, -om])
    assert dr.max_hole(0.1, 0.5) == pytest.approx(0.02)
    assert dr.max_hole(0.9, 1.04) == pytest.approx(0.04)


def test_relative_pose():
    rng = np.random.default_rng(1)
    Ta = se3_exp_floats(*rng.normal(size=(2, 3)).tolist())
    Tb = se3_exp_floats(*rng.normal(size=(2, 3)).tolist())
    Ra, pa = as_arrays(Ta)
    Rb, pb = as_arrays(Tb)
    R, t = as_arrays(relative(Ta, Tb))
    assert np.allclose(Ra @ R, Rb) and np.allclose(Ra @ t + pa, pb)


def test_rejects_bad_odometry():
    dr = DeadReckoner()
    dr.add(0.0, [0.1, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match='duplicate or out of order'):
        dr.add(0.0, [0.1, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match='non-finite'):
        dr.add(1.0, [np.nan, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match='length 3'):
        dr.add(1.0, [0.0, 0], [0, 0, 0])
    assert len(dr) == 1


def test_pose_noise_adds_up_and_matches_monte_carlo():
    """The per-interval covariances add up to the Monte Carlo covariance of the drift.

    Odometry at 50 Hz, each base twist component times (1 + rho N(0, 1)) as sim_base; the
    intervals are the normals stamps at 30 Hz, which split the samples' interpolation hats.
    """
    rho = 0.05
    ext = Extrinsic(t=np.array([0.25, 0.05, 0.3]))
    ts = np.arange(0.0, 2.0 + 1e-9, 0.02)
    stamps = np.arange(0.0, 1.99, 1 / 30)
    rng = np.random.default_rng(2)
    ref = DeadReckoner(ext)
    for t in ts:
        ref.add(t, *_odom(t))
    T_end = ref.pose(stamps[-1])
    errs = []
    for _ in range(400):
        dr = DeadReckoner(ext)
        for t in ts:
            v, w = _odom(t)
            dr.add(t, v * (1 + rho * rng.normal(size=3)), w * (1 + rho * rng.normal(size=3)))
        R, p = as_arrays(relative(T_end, dr.pose(stamps[-1])))    # right perturbation
        errs.append(np.r_[p, 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0],
                                             R[1, 0] - R[0, 1]])])
    C_mc = np.cov(np.array(errs).T)
    # predicted: sum over the intervals, each mapped to the end frame (adjoint of the rest)
    C = np.zeros((6, 6))
    for a, b in zip(stamps[:-1], stamps[1:]):
        Rr, tr = as_arrays(relative(ref.pose(b), T_end))
        Ad = np.block([[Rr.T, -Rr.T @ _skew(tr)], [np.zeros((3, 3)), Rr.T]])
        C += Ad @ ref.pose_noise(a, b, rho) @ Ad.T
    sd_mc, sd = np.sqrt(np.diag(C_mc)), np.sqrt(np.diag(C))
    big = sd > 1e-3 * sd.max()
    assert np.all(np.abs(sd_mc[big] / sd[big] - 1) < 0.12), (sd_mc, sd)
    # increments telescope: any partition adds up to the same total variance
    one = ref.pose_noise(0.5, 1.5, rho)
    cuts = np.linspace(0.5, 1.5, 8)
    parts = sum(ref.pose_noise(a, b, rho) for a, b in zip(cuts[:-1], cuts[1:]))
    assert np.allclose(one, parts, rtol=1e-10, atol=1e-16)
    assert np.all(ref.pose_noise(0.5, 0.5, rho) == 0) and not ref.pose_noise_factors(0, 1, 0.0)


def _skew(v):
    x, y, z = v
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def test_a_short_buffer_keeps_the_pose_chain():
    long_, short = DeadReckoner(duration=100.0), DeadReckoner(duration=0.1)
    for t in list(np.arange(0.0, 1.0, 0.02)) + [3.0, 3.02]:     # and a gap longer than 0.1 s
        long_.add(t, *_odom(t))
        short.add(t, *_odom(t))
    assert len(short) <= 7
    for t in (2.99, 3.01):
        if t < 3.0:
            with pytest.raises(ValueError):
                short.pose(t)
        else:
            assert np.allclose(as_arrays(short.pose(t))[0], as_arrays(long_.pose(t))[0])
            assert np.allclose(as_arrays(short.pose(t))[1], as_arrays(long_.pose(t))[1])
