"""ROS-free simulated world: a 3-dof omnidirectional base, its camera and static lines.

The base follows the commanded planar twist u = (vx, vy, wz) (base_link) through a
first-order actuator lag of time constant ``lag`` (exact discretisation, so any step length
gives the same response) after an optional ``start_delay`` counted from the first non-zero
command (the paper's robot started late). The pose in ``odom`` (the initial base_link) is
integrated exactly on SE(3) (T <- T exp(xi dt), the twist held over sub-steps of at most
``max_step``). Odometry reports the true twist with independent relative noise of std
``odom_noise`` on each component; the normals are the exact ones in the camera optical
frame rotated by a random tangent angle of std ``normal_noise`` (rad). One numpy Generator
seeded with ``seed`` drives all noise, so runs with the same call sequence repeat.

Image mode (:class:`SimCamera`, :meth:`SimWorld.segments_cam`, :meth:`SimWorld.render`):
the world lines are cut into segments of finite length (``segment_length``, centred near the
camera axis, see :data:`SEGMENT_OFFSETS`) so that a tracker sees their extremities, and are
rendered by :func:`active_sfm_lines.vision.render.render_lines` with the tracker's camera
model (:class:`active_sfm_lines.vision.camera.Camera`: pinhole + plumb_bob), noise and blur
from a separate generator (seeded from ``seed``), so the normals-mode noise sequence is
unchanged.
"""

import numpy as np

from ..core.extrinsic import Extrinsic
from ..core.geometry import binormalized_from_euclidean, check_finite, se3_exp, transform_line
from ..core.simulation import board_lines, perturb_normals
from ..vision.camera import Camera

#: Offsets (m) of the segment centres along each board line (vertical, horizontal,
#: diagonal) from the point nearest to the camera axis at ``distance``: chosen so that the
#: three 0.8 m segments neither cross nor touch in the image of the default camera.
SEGMENT_OFFSETS = (-0.1, 0.0, -0.2)
#: Default camera of the image mode: 640x480, f = 600 px, principal point at the centre.
DEFAULT_K = ((600.0, 0.0, 320.0), (0.0, 600.0, 240.0), (0.0, 0.0, 1.0))


class SimCamera(Camera):
    """The image mode's camera: a :class:`Camera` (K, D, size) and the defects of its images."""

    def __init__(self, K=DEFAULT_K, D=None, size=(640, 480), noise_sigma=5.0, blur_px=1.0,
                 texture_seed=0):
        """Validate K (3x3), D (k1 k2 p1 p2 [k3]) and (w, h) as Camera does; noise and blur >= 0.

        ``noise_sigma``: std of the image noise (grey levels); ``blur_px``: Gaussian blur
        sigma (px); ``texture_seed``: seed of the background texture.
        """
        super().__init__(K, D, size)
        for name, v in (('noise_sigma', noise_sigma), ('blur_px', blur_px)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {v}')
        self.noise_sigma, self.blur_px = float(noise_sigma), float(blur_px)
        self.texture_seed = int(texture_seed)


#: Largest accepted command component (m/s, rad/s): the simulated base's actuator limit.
MAX_COMMAND = 10.0


class Occluder:
    """A rectangle (x0, y0, x1, y1) in pixels drawn over the image during [t_start, t_end)."""

    def __init__(self, rect, window=(0.0, np.inf)):
        """Validate; ``window`` = (t_start, t_end) in world seconds."""
        rect = np.asarray(rect, float).ravel()
        window = np.asarray(window, float).ravel()
        if rect.shape != (4,) or not np.all(np.isfinite(rect)):
            raise ValueError(f'occluder rectangle must be 4 finite numbers, got {rect}')
        if rect[2] <= rect[0] or rect[3] <= rect[1]:
            raise ValueError(f'occluder rectangle needs x1 > x0 and y1 > y0, got {rect}')
        if window.shape != (2,) or np.isnan(window).any() or window[1] <= window[0]:
            raise ValueError(f'occluder window must be (t_start, t_end), t_end > t_start, '
                             f'got {window}')
        self.rect, self.window = tuple(rect.tolist()), (float(window[0]), float(window[1]))

    def at(self, t):
        """Return the rectangle if the occluder is shown at world time t, else None."""
        return self.rect if self.window[0] <= t < self.window[1] else None


class SimWorld:
    """Simulated base, camera and world lines (world frame = odom = initial base_link)."""

    def __init__(self, extrinsic=None, n_lines=3, distance=1.5, lag=0.1, start_delay=0.0,
                 odom_noise=0.02, normal_noise=2e-4, seed=0, max_step=0.005,
                 segment_length=0.8):
        """Create the world; ``n_lines`` of the board lines (1..3) ``distance`` m ahead.

        ``segment_length`` (m) is the length of the segments drawn in image mode.
        """
        self.extrinsic = extrinsic if extrinsic is not None else Extrinsic()
        if n_lines not in (1, 2, 3):
            raise ValueError(f'n_lines must be 1, 2 or 3, got {n_lines}')
        for name, v in (('distance', distance), ('max_step', max_step),
                        ('segment_length', segment_length)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')
        for name, v in (('lag', lag), ('start_delay', start_delay), ('odom_noise', odom_noise),
                        ('normal_noise', normal_noise)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {v}')
        d, n = board_lines(distance, self.extrinsic.t[2])
        self.d_w, self.n_w = d[:n_lines], n[:n_lines]
        self.ids = np.arange(n_lines, dtype=np.uint32)
        self.lag, self.start_delay = float(lag), float(start_delay)
        self.odom_noise, self.normal_noise = float(odom_noise), float(normal_noise)
        self.max_step = float(max_step)
        self.rng = np.random.default_rng(seed)
        # image noise has its own stream, so the normals-mode sequence does not change
        self.image_rng = np.random.default_rng([int(seed), 1])
        p_ref = np.array([distance, 0.0, self.extrinsic.t[2]])
        p0 = np.cross(self.d_w, self.n_w)           # |d| = 1: point nearest to the origin
        t = (p_ref - p0) @ self.d_w.T
        c = p0 + (np.diag(t) + np.array(SEGMENT_OFFSETS[:n_lines]))[:, None] * self.d_w
        half = 0.5 * float(segment_length) * self.d_w
        self.segments_w = np.stack([c - half, c + half], 1)      # (N, 2, 3) in odom
        self.t = 0.0
        self.R = np.eye(3)                 # base_link in odom
        self.p = np.zeros(3)
        self.u = np.zeros(3)               # actual planar twist (vx, vy, wz)
        self.cmd = np.zeros(3)
        self.t_first_cmd = None

    def set_command(self, u):
        """Set the commanded planar twist (vx, vy, wz); ValueError if not 3 finite numbers."""
        u = check_finite('command', u).reshape(-1)
        if u.shape != (3,):
            raise ValueError(f'command must be (vx, vy, wz), got shape {u.shape}')
        if np.abs(u).max() > MAX_COMMAND:
            raise ValueError(f'command {u.tolist()} beyond the simulated base\'s '
                             f'{MAX_COMMAND:g} m/s, rad/s')
        if self.t_first_cmd is None and np.any(u != 0):
            self.t_first_cmd = self.t
        self.cmd = u.copy()

    def advance(self, t):
        """Integrate the base up to time t (no-op if t is not after the current time)."""
        t = float(t)
        if not np.isfinite(t):
            raise ValueError('time must be finite')
        while t > self.t + 1e-12:
            dt = min(self.max_step, t - self.t)
            started = (self.t_first_cmd is not None
                       and self.t >= self.t_first_cmd + self.start_delay)
            target = self.cmd if started else np.zeros(3)
            a = 1.0 if self.lag == 0 else 1.0 - np.exp(-dt / self.lag)
            u_new = self.u + a * (target - self.u)
            u_mid = u_new if self.lag == 0 else 0.5 * (self.u + u_new)
            dR, dp = se3_exp(np.array([u_mid[0], u_mid[1], 0.0]) * dt,
                             np.array([0.0, 0.0, u_mid[2]]) * dt)
            self.p = self.p + self.R @ dp
            self.R = self.R @ dR
            self.u = u_new
            self.t += dt

    def pose(self):
        """Return the planar pose of base_link in odom: x, y, yaw."""
        return self.p[0], self.p[1], float(np.arctan2(self.R[1, 0], self.R[0, 0]))

    def true_twist(self):
        """Return the true base twist (v (3,), w (3,)) in base_link."""
        return (np.array([self.u[0], self.u[1], 0.0]), np.array([0.0, 0.0, self.u[2]]))

    def odom_twist(self):
        """Measured base twist in base_link: each component times (1 + odom_noise N(0, 1))."""
        v, w = self.true_twist()
        if self.odom_noise > 0:
            v = v * (1 + self.odom_noise * self.rng.normal(size=3))
            w = w * (1 + self.odom_noise * self.rng.normal(size=3))
        return v, w

    def camera_pose(self):
        """Camera optical frame in odom: (R_wc, t_wc), x_w = R_wc x_c + t_wc."""
        e = self.extrinsic
        return self.R @ e.R, self.R @ e.t + self.p

    def true_lines(self):
        """Exact lines in the camera optical frame: ids, d (N, 3), l (N,), h (N, 3)."""
        Rwc, twc = self.camera_pose()
        d, n = transform_line(Rwc, twc, self.d_w, self.n_w)
        d, l, h = binormalized_from_euclidean(d, n)
        return self.ids, d, l, h

    def normals(self):
        """Return the measured normals: ids and h (N, 3), with angular noise ``normal_noise``."""
        ids, _, _, h = self.true_lines()
        return ids, perturb_normals(self.rng, h, self.normal_noise)

    def segments_cam(self):
        """Image-mode segments in the camera optical frame: (N, 2, 3) endpoints (m)."""
        Rwc, twc = self.camera_pose()
        return (self.segments_w - twc) @ Rwc

    def image_endpoints(self, camera):
        """Raw-pixel endpoints (N, 2, 2) of the segments seen by ``camera`` (a Camera).

        Useful to initialise a tracker on the segments (ids in the order of ``ids``).
        """
        return camera.project(self.segments_cam())

    def render(self, camera, occluder=None):
        """Render the segments as a uint8 (h, w) image with ``camera``'s (SimCamera) defects."""
        from ..vision.render import render_lines
        return render_lines(self.segments_cam(), camera.K, camera.D, camera.size,
                            rng=self.image_rng, noise_sigma=camera.noise_sigma,
                            blur_px=camera.blur_px, occluder=occluder,
                            texture_seed=camera.texture_seed)

    def world_lines(self):
        """World lines (d, n) in odom."""
        return self.d_w.copy(), self.n_w.copy()
