"""Test helpers: lines from points, checks and maps that only the tests need.

Moved out of ``active_sfm_lines.core`` (geometry, extrinsic), which does not use them: the
tests build lines from points or a point and a direction, and check what they built.
"""

import numpy as np

from active_sfm_lines.core.geometry import (binormalized_from_euclidean, check_finite,
                                            check_unit, check_vec3, MIN_DEPTH, normalize)


def plucker_from_points(p1, p2):
    """Plücker (u, m) of the line through points p1 and p2: u = p2 - p1, m = p1 x u."""
    p1 = check_vec3('p1', p1)
    p2 = check_vec3('p2', p2)
    u = p2 - p1
    if np.any(np.linalg.norm(u, axis=-1) < 1e-12):
        raise ValueError('the two points defining a line coincide')
    return u, np.cross(p1, u)


def euclidean_from_plucker(u, m):
    """Euclidean Plücker (d, n) from Plücker (u, m): d = u/|u|, n = m/|u| (Sec. II-A)."""
    u = check_vec3('u', u)
    m = check_vec3('m', m)
    nu = np.linalg.norm(u, axis=-1, keepdims=True)
    if np.any(nu < 1e-12):
        raise ValueError('Plücker direction u has zero norm')
    d, n = u / nu, m / nu
    if np.any(np.abs(np.sum(d * n, axis=-1)) > 1e-6 * np.maximum(1.0, np.linalg.norm(n, axis=-1))):
        raise ValueError('Plücker constraint u^T m = 0 violated')
    return d, n


def line_from_point_direction(p, direction):
    """Binormalized (d, l, h) of the line through ``p`` with direction ``direction``."""
    d = normalize(direction, 'line direction')
    p = check_vec3('point', p)
    return binormalized_from_euclidean(d, np.cross(p, d))  # eq. (depth_moment)


def line_from_points(p1, p2):
    """Binormalized (d, l, h) of the line through two points."""
    return binormalized_from_euclidean(*euclidean_from_plucker(*plucker_from_points(p1, p2)))


def check_line(d, l, h):
    """Validate binormalized coordinates; return them as float arrays."""
    d = check_unit('d', d, tol=1e-6)
    h = check_unit('h', h, tol=1e-6)
    l = check_finite('l', l)
    if np.any(l < MIN_DEPTH):
        raise ValueError(f'line depth l = {np.min(l):.3g} m is below {MIN_DEPTH:g} m '
                         '(line through the optical centre)')
    if np.any(np.abs(np.sum(d * h, axis=-1)) > 1e-6):
        raise ValueError('d and h are not orthogonal')
    return d, l, h


def closest_point(d, l, h):
    """Point of the line closest to the origin: p0 = d x n = l (d x h)."""
    return np.asarray(l, float)[..., None] * np.cross(d, h)


def planar_map(ext):
    """6x3 matrix G with [v_c; w_c] = G (vx, vy, wz): the 3-dof span of an extrinsic's twists."""
    v, w = ext.planar_camera_twist(np.eye(3))
    return np.concatenate([v, w], axis=1).T


def final_errors(est, truth):
    """{id: error at the last stamp with both} for {stamp: (ids, d, h, l)} dicts (cloud order).

    Through :func:`metrics.truth_errors`, the package's one truth matching.
    """
    from active_sfm_lines.core.metrics import truth_errors
    tr = {t: (v[0], v[1], v[3], v[2]) for t, v in truth.items()}    # to (ids, d, l, h)
    out = {}
    for t in sorted(set(est) & set(truth)):
        ids, d, h, l = est[t]  # noqa: E741
        for i, e in zip(np.asarray(ids).tolist(), truth_errors(tr, t, ids, d, l, h)):
            if np.isfinite(e):
                out[int(i)] = float(e)
    return out
