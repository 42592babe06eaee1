"""Straight-line fits to image points: weighted TLS, Tukey IRLS, and the normal h of a line.

:func:`irls_line` is the robust fit of the tracker (IRLS with Tukey's biweight on the MAD
scale); :func:`normal_from_points` gives the interpretation-plane unit normal h of a line
through raw pixel points, h = normalize(K^T l) for the undistorted pixel line l.
"""

import math

import numpy as np

from .camera import Camera


def _med(a):
    """Median of a 1-D array (upper median for even sizes): np.median is ~10x slower here."""
    k = a.size // 2
    return float(np.partition(a, k)[k])


def tls_line(X, w=None):
    """Weighted total-least-squares line through (N, 2) points: centroid, direction, normal."""
    if w is None:
        w = np.ones(len(X))
    sw = w.sum()
    m = (w @ X) / sw
    Y = X - m
    wy0 = w * Y[:, 0]
    sxx, sxy, syy = wy0 @ Y[:, 0], wy0 @ Y[:, 1], (w * Y[:, 1]) @ Y[:, 1]
    # major axis of the 2x2 scatter matrix in closed form (cheaper than eigh)
    th = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    c, s = math.cos(th), math.sin(th)
    return m, np.array([c, s]), np.array([-s, c])


def _tukey_weights(r, tukey_c, min_scale):
    """Tukey biweights of residuals ``r`` on the MAD scale (floored at ``min_scale``)."""
    scale = max(1.4826 * _med(np.abs(r)), min_scale)
    w = np.maximum(1.0 - (r * (1.0 / (tukey_c * scale))) ** 2, 0.0)
    w *= w
    return w


def irls_line(X, r, iterations, tukey_c, min_scale):
    """Robust line through (N, 2) points by IRLS with Tukey's biweight.

    ``r`` (N,) are the residuals to a predicted line; their median is removed first, so the
    prediction may be off by a shift. Each of the ``iterations`` (>= 1) weights the points
    (Tukey constant ``tukey_c`` in units of the MAD scale, floored at ``min_scale``) and refits
    a weighted TLS line. Returns (centroid, direction, normal, weights of the final residuals),
    or None if every weight vanished.
    """
    r = r - _med(r)
    for _ in range(iterations):
        w = _tukey_weights(r, tukey_c, min_scale)
        if w.sum() <= 1e-9:
            return None
        m, dn, nn = tls_line(X, w)
        r = (X - m) @ nn
    return m, dn, nn, _tukey_weights(r, tukey_c, min_scale)


def plane_normal(xn, w=None):
    """Return unit h of the TLS line through normalized points, h.(x_first x x_last) > 0."""
    m, d, n = tls_line(xn, w)
    h = np.array([n[0], n[1], -(n @ m)])
    h /= math.sqrt(h @ h)
    (ax, ay), (bx, by) = xn[0], xn[-1]
    # sign from h . (a x b) with a = (ax, ay, 1), b = (bx, by, 1)
    if h[0] * (ay - by) + h[1] * (bx - ax) + h[2] * (ax * by - ay * bx) < 0:
        h = -h
    return h


def normal_from_points(points_px, K, D=None, weights=None):
    """Interpretation-plane unit normal h of a line through raw (distorted) pixel points.

    The points are undistorted to normalized image coordinates (cv2.undistortPoints, iterated
    to convergence), a (weighted) total-least-squares line n^T (x, y, 1) = 0 is fitted and
    h = n / |n|, i.e. normalize(K^T l) for the undistorted pixel line l. The sign is chosen so
    that h . (x_first x x_last) > 0, matching normalize(P1 x P2) for points ordered P1 -> P2.

    Args:
        points_px: (N, 2) raw pixel coordinates, N >= 2, not all equal.
        K: 3x3 intrinsics (skew allowed). D: plumb_bob coefficients or None.
        weights: optional (N,) non-negative weights.

    Returns:
        (3,) unit normal in the camera optical frame.
    """
    cam = Camera(K, D)
    pts = np.asarray(points_px, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise ValueError(f'points_px must have shape (N, 2) with N >= 2, got {pts.shape}')
    if not np.all(np.isfinite(pts)):
        raise ValueError('points_px contains non-finite values')
    if weights is not None:
        weights = np.asarray(weights, dtype=float).ravel()
        if weights.shape != (pts.shape[0],) or np.any(weights < 0) or weights.sum() <= 0:
            raise ValueError('weights must be (N,) non-negative with a positive sum')
    xn = cam.undistort(pts, normalized=True, accurate=True)
    if np.ptp(xn, axis=0).max() < 1e-12:
        raise ValueError('points_px are all equal: the line is undefined')
    return plane_normal(xn, weights)
