"""Omnidirectional base and its camera: extrinsic and the map from base twist to camera twist.

Frames follow REP-103: base_link has x forward, y left, z up; the camera optical frame has z
forward, x right, y down. ``R`` and ``t`` give the camera optical frame in base_link:
x_base = R x_cam + t. The default mounts the camera 0.3 m above base_link looking along +x, so
R's columns (camera x, y, z axes in base_link) are [0,-1,0], [0,0,-1], [1,0,0].
"""

from dataclasses import dataclass, field

import numpy as np

from .geometry import check_finite


def default_rotation():
    """R_base_cam of the default mount (camera optical frame looking along base +x)."""
    return np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass
class Extrinsic:
    """Pose of the camera optical frame in base_link (x_base = R x_cam + t)."""

    R: np.ndarray = field(default_factory=default_rotation)
    t: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.3]))

    def __post_init__(self):
        self.R = check_finite('extrinsic rotation', self.R).reshape(3, 3)
        self.t = check_finite('extrinsic translation', self.t).reshape(3)
        if (np.abs(self.R.T @ self.R - np.eye(3)).max() > 1e-6
                or abs(np.linalg.det(self.R) - 1) > 1e-6):
            raise ValueError('extrinsic rotation is not a proper rotation matrix')

    @classmethod
    def from_rpy(cls, xyz, rpy):
        """Build from a translation and roll-pitch-yaw (rad, fixed axes x-y-z, as in URDF)."""
        r, p, y = check_finite('extrinsic rpy', rpy)
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        R = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                      [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                      [-sp, cp * sr, cp * cr]])
        return cls(R, np.asarray(xyz, float))

    def camera_twist(self, v_base, w_base):
        """Return the true camera twist in the camera frame for a base twist in base_link.

        omega_c = R^T omega_b,  v_c = R^T (v_b + omega_b x t): the velocity of the camera
        origin, a point rigidly attached at t, expressed in the camera axes. Its float twin,
        for one twist at a time, is :func:`floats.camera_twist_map`.
        """
        v_base = np.asarray(v_base, float)
        w_base = np.asarray(w_base, float)
        RT = self.R.T
        v_c = (v_base + np.cross(w_base, self.t)) @ RT.T
        w_c = w_base @ RT.T
        return v_c, w_c

    def planar_camera_twist(self, u):
        """Camera twist (v_c, w_c) for planar base commands u = (vx, vy, wz), batch (..., 3)."""
        u = np.asarray(u, float)
        z = np.zeros(u.shape[:-1])
        v_b = np.stack([u[..., 0], u[..., 1], z], -1)
        w_b = np.stack([z, z, u[..., 2]], -1)
        return self.camera_twist(v_b, w_b)
