"""Line geometry: Plücker, Euclidean Plücker and binormalized Plücker coordinates.

Notation follows Mateus, Tahri, Miraldo (IROS 2018), Sec. II-A:

* Plücker coordinates (u, m): direction u and moment m, u^T m = 0, defined up to scale.
* Euclidean Plücker (d, n): d = u / |u| (unit), n = m / |u| = p x d for any point p on the line
  (eq. depth_moment).
* binormalized Plücker (d, l, h): l = |n| is the distance of the line to the optical centre and
  h = n / l is the unit normal of the interpretation plane, the image measurement (eq. biline).

All functions accept arrays with arbitrary leading (batch) dimensions; the last axis holds the
3-vector. Invalid input raises ``ValueError`` naming the problem; nothing returns NaN.
"""

import math

import numpy as np

#: Lines closer than this to the optical centre (metres) are rejected: h is undefined there.
MIN_DEPTH = 1e-6
#: Tolerance on unit norms and orthogonality checks of user input.
UNIT_TOL = 1e-6


def check_finite(name, x):
    """Return ``x`` as a float array, raising ValueError if any entry is NaN or infinite."""
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} contains non-finite values (NaN or Inf)')
    return a


def check_stamp(name, t):
    """Return stamp ``t`` as a float, raising ValueError if it is NaN, infinite or not a number.

    A plain float test first (the per-message path); :func:`check_finite` names the problem.
    """
    try:
        f = float(t)
    except (TypeError, ValueError):
        f = math.nan
    if math.isfinite(f):
        return f
    a = check_finite(name, t)
    if a.ndim:
        raise ValueError(f'{name} must be one number, got shape {a.shape}')
    return float(a)


def check_vec3(name, x):
    """Return ``x`` as a finite float array whose last axis has length 3."""
    a = check_finite(name, x)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f'{name} must have a last axis of length 3, got shape {a.shape}')
    return a


def check_odometry(t, v_base, w_base):
    """Return an odometry sample as floats ``(t, [vx, vy, vz], [wx, wy, wz])``; ValueError if bad.

    Plain floats first (the per-message fast path); only bad input takes the numpy checks,
    whose messages name the problem.
    """
    try:
        t = float(t)
        v = [float(x) for x in v_base]
        w = [float(x) for x in w_base]
        ok = len(v) == len(w) == 3 and math.isfinite(t + sum(map(abs, v + w)))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        t = float(check_finite('odometry stamp', t))
        v = check_vec3('odometry linear velocity', v_base).reshape(3).tolist()
        w = check_vec3('odometry angular velocity', w_base).reshape(3).tolist()
    return t, v, w


def check_unit(name, x, tol=UNIT_TOL):
    """Return ``x`` if every 3-vector in it has unit norm within ``tol``; else ValueError."""
    a = np.asarray(x, dtype=float)
    if a.ndim and a.shape[-1] == 3:
        n2 = np.sum(a * a, -1)
        if np.all(np.abs(n2 - 1.0) <= tol):     # fast path; NaN and Inf fail this test
            return a
    a = check_vec3(name, x)
    nrm = np.linalg.norm(a, axis=-1)
    if np.any(nrm < 1e-12):
        raise ValueError(f'{name} has zero norm')
    if np.any(np.abs(nrm - 1.0) > tol):
        raise ValueError(f'{name} is not a unit vector (norm {np.max(np.abs(nrm - 1.0)):.3g} '
                         f'away from 1, tolerance {tol:g})')
    return a


def normalize(x, name='vector'):
    """Return ``x / |x|`` along the last axis; ValueError on zero norm or non-finite input."""
    a = check_finite(name, x)
    nrm = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(nrm < 1e-12):
        raise ValueError(f'{name} has zero norm and cannot be normalized')
    return a / nrm


def skew(v):
    """Skew-symmetric matrix [v]x with [v]x w = v x w, for (..., 3) input -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    S[..., 2, 1], S[..., 0, 2], S[..., 1, 0] = x, y, z
    S[..., 1, 2], S[..., 2, 0], S[..., 0, 1] = -x, -y, -z
    return S


def binormalized_from_euclidean(d, n):
    """Binormalized (d, l, h) from Euclidean (d, n): l = |n|, h = n / l (eq. biline).

    Raises ValueError for a line through the optical centre (l < MIN_DEPTH), where the
    interpretation plane, and so h, is undefined.
    """
    d = check_unit('d', d, tol=1e-6)
    n = check_vec3('n', n)
    l = np.linalg.norm(n, axis=-1)
    if np.any(l < MIN_DEPTH):
        raise ValueError(f'line passes through the optical centre (depth l = {np.min(l):.3g} m '
                         f'< {MIN_DEPTH:g} m): h is undefined')
    return d, l, n / l[..., None]


def stacked(d, l, h):
    """Binormalized 6-vector L = [d; l h] of eq. (biline)."""
    return np.concatenate([d, np.asarray(l, float)[..., None] * h], axis=-1)


def line_error(d, l, h, d_est, l_est, h_est):
    """Sign-invariant total error min(|L - L_est|, |L + L_est|), L = [d; l h] (Sec. IV-A).

    (d, n) and (-d, -n) are the same line, so the sign of L carries no information.
    """
    a = stacked(d, l, h)
    b = stacked(d_est, l_est, h_est)
    return np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))


def transform_line(R, t, d, n):
    """Express a line (d, n), given in frame A, in frame B where x_A = R x_B + t.

    A point p_A maps to p_B = R^T (p_A - t), so d_B = R^T d_A and
    n_B = p_B x d_B = R^T ((p_A - t) x d_A) = R^T (n_A - t x d_A).
    """
    R = np.asarray(R, float)
    d = np.asarray(d, float)
    n = np.asarray(n, float)
    t = np.asarray(t, float)
    RT = np.swapaxes(R, -1, -2)
    return (np.einsum('...ij,...j->...i', RT, d),
            np.einsum('...ij,...j->...i', RT, n - np.cross(t, d)))


def so3_exp(w):
    """Rotation matrix exp([w]x) by Rodrigues' formula, for (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = skew(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th ** 2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th ** 2 / 24.0, (1.0 - np.cos(ths)) / ths ** 2)
    return np.eye(3) + a * W + b * (W @ W)


def se3_exp(v, w):
    """Pose increment exp(xi) for the body twist xi = (v, w): returns (R, t).

    A frame moving with constant body-frame linear velocity v and angular velocity w for unit
    time undergoes T <- T exp(xi); here R = exp([w]x), t = V v with the SE(3) left Jacobian V.
    """
    v = np.asarray(v, float)
    w = np.asarray(w, float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = skew(w)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    b = np.where(small, 0.5 - th ** 2 / 24.0, (1.0 - np.cos(ths)) / ths ** 2)
    c = np.where(small, 1.0 / 6.0 - th ** 2 / 120.0, (ths - np.sin(ths)) / ths ** 3)
    V = np.eye(3) + b * W + c * (W @ W)
    return so3_exp(w), np.einsum('...ij,...j->...i', V, v)


def yaw_matrix(psi):
    """Rotation about +z by ``psi`` (batch over psi)."""
    c, s = np.cos(psi), np.sin(psi)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)
