"""Line geometry, frames and the base-to-camera twist."""

import numpy as np
import pytest

from active_sfm_lines.core import geometry as g
from active_sfm_lines.core.extrinsic import Extrinsic
from geometry_helpers import check_line, closest_point, line_from_point_direction, line_from_points


def test_conversions_round_trip():
    rng = np.random.default_rng(0)
    p1, p2 = rng.normal(size=(2, 5, 3)) + [0, 0, 3]
    d, l, h = line_from_points(p1, p2)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1)
    assert np.allclose(np.linalg.norm(h, axis=-1), 1)
    assert np.allclose(np.sum(d * h, -1), 0, atol=1e-12)
    # l is the distance of the line to the origin, p0 its closest point
    p0 = closest_point(d, l, h)
    assert np.allclose(np.linalg.norm(p0, axis=-1), l)
    assert np.allclose(np.sum(p0 * d, -1), 0, atol=1e-12)
    assert np.allclose(np.cross(p1 - p0, d), 0, atol=1e-12)    # p1 is on the line
    # same line from point and direction
    d2, l2, h2 = line_from_point_direction(p2, p2 - p1)
    assert np.allclose(l2, l) and np.allclose(h2, h) and np.allclose(d2, d)


def test_line_error_sign_invariant():
    d, l, h = line_from_points([1.0, 0, 2], [1.0, 1, 2])
    assert g.line_error(d, l, h, -d, l, -h) < 1e-15
    assert np.isclose(g.line_error(d, l, h, d, l + 0.1, h), 0.1)


def test_transform_line_matches_points():
    rng = np.random.default_rng(1)
    R, t = g.se3_exp(rng.normal(size=3), rng.normal(size=3))
    p1, p2 = rng.normal(size=(2, 3)) + [0, 0, 4]
    d, l, h = line_from_points(p1, p2)
    dB, nB = g.transform_line(R, t, d, l * h)
    q1, q2 = (R.T @ (p - t) for p in (p1, p2))
    d2, l2, h2 = line_from_points(q1, q2)
    assert np.allclose(dB, d2) and np.allclose(nB, l2 * h2)


def test_se3_exp_matches_integration():
    v, w = np.array([0.3, -0.2, 0.5]), np.array([0.4, 0.1, -0.7])
    R, t = g.se3_exp(v, w)
    Ri, ti = np.eye(3), np.zeros(3)
    n = 20000
    for _ in range(n):                     # fine forward integration of T_dot = T xi^
        ti = ti + Ri @ v / n
        Ri = Ri @ g.so3_exp(w / n)
    assert np.allclose(R, Ri, atol=1e-9) and np.allclose(t, ti, atol=1e-4)


def test_bad_lines_raise():
    with pytest.raises(ValueError, match='optical centre'):
        line_from_points([0, 0, 1.0], [0, 0, 2.0])
    with pytest.raises(ValueError, match='coincide'):
        line_from_points([0, 0, 1.0], [0, 0, 1.0])
    with pytest.raises(ValueError, match='non-finite'):
        line_from_point_direction([0, np.nan, 1.0], [1, 0, 0])
    with pytest.raises(ValueError, match='zero norm'):
        g.normalize([0, 0, 0])
    with pytest.raises(ValueError, match='not a unit'):
        check_line([1, 0, 0], 1.0, [0, 0, 2])
    with pytest.raises(ValueError, match='depth'):
        check_line([1, 0, 0], 0.0, [0, 0, 1])


def test_default_extrinsic_and_camera_twist():
    ext = Extrinsic()
    # camera z (optical axis) = base +x, camera x (right) = base -y, camera y (down) = base -z
    assert np.allclose(ext.R @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(ext.R @ [1, 0, 0], [0, -1, 0])
    assert np.allclose(ext.R @ [0, 1, 0], [0, 0, -1])
    # forward base motion is forward camera motion
    v, w = ext.planar_camera_twist(np.array([1.0, 0, 0]))
    assert np.allclose(v, [0, 0, 1]) and np.allclose(w, 0)
    # camera mounted off the rotation axis: twist from finite differences of the camera pose
    ext = Extrinsic.from_rpy([0.2, 0.1, 0.3], [-np.pi / 2, 0.0, -np.pi / 2])
    assert np.allclose(ext.R, Extrinsic().R, atol=1e-12)
    u = np.array([0.3, -0.2, 0.5])
    v, w = ext.planar_camera_twist(u)

    def cam_pose(s):
        psi = u[2] * s
        Rb = g.yaw_matrix(psi)
        # base moving with constant body twist: position by exact planar integration
        tb = np.array([(u[0] * np.sin(psi) - u[1] * (1 - np.cos(psi))) / u[2],
                       (u[0] * (1 - np.cos(psi)) + u[1] * np.sin(psi)) / u[2], 0.0])
        return Rb @ ext.R, tb + Rb @ ext.t
    e = 1e-6
    (Rp, tp), (Rm, tm) = cam_pose(e), cam_pose(-e)
    R0, _ = cam_pose(0.0)
    v_fd = R0.T @ (tp - tm) / (2 * e)
    W = R0.T @ (Rp - Rm) / (2 * e)
    assert np.allclose(v, v_fd, atol=1e-8)
    assert np.allclose(w, [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)


def test_check_stamp_returns_a_float_or_raises_value_error():
    """Stamps of add_normals: any real number as float; NaN, Inf, text, arrays: ValueError."""
    assert g.check_stamp('t', np.float32(1.5)) == 1.5 and type(g.check_stamp('t', 2)) is float
    assert g.check_stamp('t', np.array(3.25)) == 3.25
    for bad in (float('nan'), float('inf'), None, 'abc', [1.0], np.array([1.0, 2.0])):
        with pytest.raises(ValueError):
            g.check_stamp('normals stamp', bad)
