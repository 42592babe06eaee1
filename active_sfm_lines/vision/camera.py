"""Camera model of the tracker: pinhole K + plumb_bob D, undistortion, image and size checks.

Only numpy and OpenCV (no rclpy).
"""

import cv2
import numpy as np

_TERM = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-12)
_TERM_FAST = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 10, 1e-6)


def check_image(image, shape=None):
    """Raise ValueError unless ``image`` is a non-empty 2-D uint8 array (of ``shape``)."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f'image must be a numpy array, got {type(image).__name__}')
    if image.ndim != 2:
        raise ValueError(f'image must be single-channel 2-D (H, W), got shape {image.shape}')
    if image.size == 0 or min(image.shape) < 8:
        raise ValueError(f'image is empty or too small: shape {image.shape}')
    if image.dtype != np.uint8:
        raise ValueError(f'image must be uint8, got dtype {image.dtype}')
    if shape is not None and image.shape != tuple(shape):
        raise ValueError(f'image shape {image.shape} differs from the tracker image shape '
                         f'{tuple(shape)}')


def check_camera(K, D=None):
    """Return (K, D) as float64 arrays; ValueError unless K is pinhole and D plumb_bob."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f'K must be a 3x3 matrix, got shape {K.shape}')
    if not np.all(np.isfinite(K)):
        raise ValueError('K contains non-finite values')
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0]:
        raise ValueError('K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0')
    if K[0, 1]:
        # OpenCV's distortion functions ignore the skew term, so it would be inconsistent
        raise ValueError('K must have zero skew (K[0, 1] = 0), as OpenCV distortion assumes')
    D = np.zeros(5) if D is None else np.asarray(D, dtype=float).ravel()
    if D.size == 0:
        D = np.zeros(5)
    if D.size == 4:
        D = np.append(D, 0.0)
    if D.size != 5 or not np.all(np.isfinite(D)):
        raise ValueError(f'D must hold 4 or 5 finite plumb_bob coefficients (k1 k2 p1 p2 [k3]),'
                         f' got {D.size}')
    return K, D


def check_camera_image(K, shape):
    """Raise ValueError if the principal point of K lies outside an image of ``shape``."""
    h, w = shape
    cx, cy = K[0, 2], K[1, 2]
    if not (0 <= cx <= w and 0 <= cy <= h):
        raise ValueError(f'K does not match the image: principal point ({cx:g}, {cy:g}) lies '
                         f'outside the {w}x{h} image')


class Camera:
    """Pinhole + plumb_bob camera: distortion to and from undistorted pixel coordinates."""

    def __init__(self, K, D=None):
        """Validate and store K (3x3) and D (plumb_bob, None = no distortion)."""
        self.K, self.D = check_camera(K, D)
        self.distorted = bool(np.any(self.D != 0))
        self.f = np.array([self.K[0, 0], self.K[1, 1]])
        self.c = self.K[:2, 2].copy()

    def normalized(self, u):
        """Undistorted pixels (N, 2) -> normalized image coordinates (N, 2)."""
        return (u - self.c) / self.f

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
        return np.stack([xd, yd], 1) * self.f + self.c

    def undistort(self, px, normalized=False, accurate=False):
        """Raw pixels (N, 2) -> undistorted pixels (or normalized coordinates) (N, 2)."""
        px = np.asarray(px, dtype=np.float64)
        if not self.distorted:
            return self.normalized(px) if normalized else px
        P = None if normalized else self.K
        out = cv2.undistortPoints(px.reshape(-1, 1, 2), self.K, self.D, P=P,
                                  criteria=_TERM if accurate else _TERM_FAST)
        return out.reshape(-1, 2)
