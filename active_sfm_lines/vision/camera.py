"""The camera model of the tracker, the renderer and the simulated world: pinhole K + plumb_bob D.

Pixels and rays. A point (X, Y, Z) of the camera optical frame (REP-103: z forward, x right,
y down) has normalized coordinates x = (X / Z, Y / Z); plumb_bob (OpenCV's k1 k2 p1 p2 k3)
distorts them to x_d, and the raw pixel is K (x_d, 1). *Undistorted pixels* are K (x, 1): lines
stay straight there, and the pixel line l through them gives the interpretation-plane normal
h = normalize(K^T l).

Skew. ``K[0, 1]`` = s (the skew of a CameraInfo from a calibrator that estimates it, e.g.
Bouguet's / MATLAB's alpha_c fx) is supported: the pixel is u = fx x_d + s y_d + cx,
v = fy y_d + cy. OpenCV's projectPoints and undistortPoints silently drop K[0, 1], so they are
called with the zero-skew matrix K0 and the skew is applied as the pixel shear
u = u0 + s (v - cy) / fy (K = S K0); with s = 0 the shear is skipped and the OpenCV calls are
exactly those of a plain pinhole camera. ``K[1, 0]``, ``K[2, 0]``, ``K[2, 1]`` must be 0 and
``K[2, 2]`` 1.

Only numpy and OpenCV (no rclpy).
"""

import cv2
import numpy as np

#: Smallest accepted image side (px).
MIN_IMAGE_SIDE = 8

_TERM = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-12)
_TERM_FAST = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 10, 1e-6)


def _undistort_points(src, K, D, P, criteria):
    """Undistort ``src`` as cv2.undistortPoints with ``criteria``, on OpenCV 4 and 5 alike.

    OpenCV 4's Python binding takes the criteria only as ``undistortPointsIter`` (as does
    the python3-opencv of an apt ROS machine); OpenCV 5 dropped that name and gave
    ``undistortPoints`` the argument.
    """
    it = getattr(cv2, 'undistortPointsIter', None)
    if it is not None:
        return it(src, K, D, None, P, criteria)
    return cv2.undistortPoints(src, K, D, P=P, criteria=criteria)


def check_camera(K, D=None, size=None):
    """Validate a camera; return (K (3, 3), D (5,), size) as float64 arrays and (w, h) or None.

    K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 and finite entries; D
    holds 4 or 5 finite plumb_bob coefficients (k1 k2 p1 p2 [k3]; None or empty = none, 4 are
    padded with k3 = 0); ``size`` = (width, height), if given, must be at least 8x8 with the
    principal point inside the image (which catches e.g. a K calibrated at a higher
    resolution). Raises ValueError naming the problem.
    """
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f'K must be a 3x3 matrix, got shape {K.shape}')
    if not np.all(np.isfinite(K)):
        raise ValueError('K contains non-finite values')
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0]:
        raise ValueError('K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0')
    D = np.zeros(5) if D is None else np.asarray(D, dtype=float).ravel()
    if D.size == 0:
        D = np.zeros(5)
    if D.size == 4:
        D = np.append(D, 0.0)
    if D.size != 5 or not np.all(np.isfinite(D)):
        raise ValueError(f'D must hold 4 or 5 finite plumb_bob coefficients (k1 k2 p1 p2 [k3]),'
                         f' got {D.size}')
    if size is not None:
        size = _check_size(K, size)
    return K, D, size


def _check_size(K, size):
    """Return ``size`` as (w, h) ints; ValueError unless it is >= 8x8 and contains (cx, cy)."""
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f'image size must be (width, height), got {size!r}') from None
    if w < MIN_IMAGE_SIDE or h < MIN_IMAGE_SIDE:
        raise ValueError(f'image size must be at least {MIN_IMAGE_SIDE}x{MIN_IMAGE_SIDE}, got '
                         f'{w}x{h}')
    cx, cy = K[0, 2], K[1, 2]
    if not (0 <= cx <= w and 0 <= cy <= h):
        raise ValueError(f'K does not match the image: principal point ({cx:g}, {cy:g}) lies '
                         f'outside the {w}x{h} image')
    return w, h


def check_image(image, shape=None):
    """Raise ValueError unless ``image`` is a 2-D uint8 array of at least 8x8 (and ``shape``)."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f'image must be a numpy array, got {type(image).__name__}')
    if image.ndim != 2:
        raise ValueError(f'image must be single-channel 2-D (H, W), got shape {image.shape}')
    if image.size == 0 or min(image.shape) < MIN_IMAGE_SIDE:
        raise ValueError(f'image is empty or too small: shape {image.shape}')
    if image.dtype != np.uint8:
        raise ValueError(f'image must be uint8, got dtype {image.dtype}')
    if shape is not None and image.shape != tuple(shape):
        raise ValueError(f'image shape {image.shape} differs from the tracker image shape '
                         f'{tuple(shape)}')


class Camera:
    """Pinhole + plumb_bob camera (optionally with its image size): project, distort, undistort.

    Attributes:
        K (3, 3), D (5,): validated intrinsics and distortion; size: (w, h) or None.
        f = (fx, fy), c = (cx, cy), skew = K[0, 1]; distorted: D is not all zero.
    """

    def __init__(self, K, D=None, size=None):
        """Validate (:func:`check_camera`) and store K, D and the optional size (w, h)."""
        self.K, self.D, self.size = check_camera(K, D, size)
        self.distorted = bool(np.any(self.D != 0))
        self.f = np.array([self.K[0, 0], self.K[1, 1]])
        self.c = self.K[:2, 2].copy()
        self.skew = float(self.K[0, 1])
        self._K0 = self.K
        if self.skew:
            self._K0 = self.K.copy()
            self._K0[0, 1] = 0.0

    def check_size(self, size):
        """Return (w, h) as ints; ValueError unless an image of that size fits this camera."""
        return _check_size(self.K, size)

    # -- pixel <-> normalized (no distortion)

    def normalized(self, u):
        """Undistorted pixels (N, 2) -> normalized image coordinates (N, 2): K^-1 (u, 1)."""
        if not self.skew:
            return (u - self.c) / self.f
        xy = (u - self.c) / self.f
        xy[:, 0] -= (self.skew / self.f[0]) * xy[:, 1]
        return xy

    def pixels(self, xy):
        """Map normalized image coordinates (N, 2) to pixel coordinates (N, 2): K (x, y, 1)."""
        u = xy * self.f + self.c
        if self.skew:
            u[:, 0] += self.skew * xy[:, 1]
        return u

    def _shear(self, u0, sign=1.0):
        """Zero-skew pixels (N, 2) -> pixels of K (sign -1: the inverse), a new array."""
        u = np.array(u0, dtype=np.float64)
        u[:, 0] += sign * (self.skew / self.f[1]) * (u[:, 1] - self.c[1])
        return u

    # -- with distortion

    def distort(self, u):
        """Undistorted pixels (N, 2) -> raw (distorted) pixels (N, 2), as cv2.projectPoints."""
        if not self.distorted:
            return u
        k1, k2, p1, p2, k3 = self.D
        xy = self.normalized(u)
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return self.pixels(np.stack([xd, yd], 1))

    def undistort(self, px, normalized=False, accurate=False):
        """Raw pixels (N, 2) -> undistorted pixels (or normalized coordinates) (N, 2).

        cv2.undistortPoints' fixed-point iteration: 10 iterations (eps 1e-6) by default, to
        convergence (40, 1e-12) with ``accurate``.
        """
        px = np.asarray(px, dtype=np.float64)
        if not self.distorted:
            return self.normalized(px) if normalized else px
        if self.skew:
            px = self._shear(px, -1.0)
        P = None if normalized else self._K0
        out = _undistort_points(px.reshape(-1, 1, 2), self._K0, self.D, P,
                                _TERM if accurate else _TERM_FAST).reshape(-1, 2)
        return self._shear(out) if self.skew and not normalized else out

    def project(self, points_cam):
        """Project (..., 3) camera-frame points to (..., 2) raw (distorted) pixel coordinates."""
        p = np.asarray(points_cam, dtype=float)
        shape = p.shape[:-1]
        p = p.reshape(-1, 3)
        if p.shape[0] == 0:
            return np.zeros(shape + (2,))
        uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), self._K0, self.D)
        uv = uv.reshape(-1, 2)
        if self.skew:
            uv = self._shear(uv)
        return uv.reshape(shape + (2,))
