"""Camera poses dead-reckoned from odometry, and the pose uncertainty of relative twist noise.

The twists are those of :class:`estimator.TwistBuffer`: odometry of base_link mapped to the
true camera twist (v, w) in the camera frame by the extrinsic
(:meth:`extrinsic.Extrinsic.camera_twist`), linear in time between consecutive samples and
held after the newest one (up to ``hold``). This module integrates the TRUE camera twist (not
the paper's (nu, omega) = -(v, w) of :func:`dynamics.paper_twist`): the camera pose T(t) in
the fixed frame F (the camera frame at the first odometry sample) obeys T_dot = T [xi]^ with
the body twist xi = (v, w).

Exact steps
-----------
Between samples i and i+1 the twist is linear, xi(s) = xi_i + (xi_{i+1} - xi_i) s / h, and the
step is T_{i+1} = T_i exp(Omega) with the Magnus expansion to second order

    Omega = h (xi_i + xi_{i+1}) / 2 + h^2 / 12 [xi_i, xi_{i+1}],
    [xi_a, xi_b] = (w_a x v_b - w_b x v_a, w_a x w_b),

whose error is O(h^5) (about 1e-13 m for odometry at 50 Hz), and exp the exact SE(3)
exponential (:func:`geometry.se3_exp`). A pose between samples starts from the earlier
sample's pose with the partial interval; held poses extend the newest one with its twist.
Poses of samples are never revised, so a pose taken at a stamp in the held part (before the
next sample arrived) can differ from the one computed later: :class:`line_filter.LineFilter`
keeps the pose it used and takes relative poses from it, so such a difference is applied, not
lost.

Twist noise
-----------
The model of :class:`sim.world.SimWorld` (and so of the simulated bags): each odometry sample
reports every base_link twist component x as x (1 + rho N(0, 1)), independently per sample and
component. The camera twist is xi = M (v_b, w_b), M = [[Re^T, -Re^T [te]x], [0, Re^T]] (the
extrinsic), so sample i's twist error has covariance rho^2 M diag(x_i^2) M^T (x_i its measured
components; the true ones are unknown). A sample enters the displacement through its
interpolation weight phi_i(t) (the hat of linear interpolation, 1 in the held part), so the
pose error at t is sum_i C_i(t) M e_i, C_i(t) = int phi_i. Over an interval [t0, t1] the
increment of the pose covariance is assigned as

    Q(t0, t1) = rho^2 M (sum_i (C_i(t1)^2 - C_i(t0)^2) diag(x_i^2)) M^T,

which adds up over consecutive intervals to the exact variance of the accumulated error (a
sample straddling two intervals is fully correlated across them, so summing per-interval
variances C_i(t1) - C_i(t0) squared would understate it). Approximations (documented, not
modelled): the error of a sample is applied in the camera frame at t1 rather than at the
sample (an adjoint of a motion of a few cm and mrad), and the interpolation error of the
true motion between samples is ignored.
"""

import bisect
import math

import numpy as np

from . import floats
from .extrinsic import Extrinsic
from .geometry import check_odometry, skew

_I9 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)

#: Default time (s) the newest odometry twist is held past its stamp, shared by the observer's
#: buffer, the line filter and the batch; a held interval is integrated again once the
#: odometry covering it arrives, so a long hold only affects the estimate published with it
#: (0.05 s skipped intervals on a starved machine: docs/nodes.md).
ODOM_HOLD = 0.25


def _mm(a, b):
    """Product of two 3x3 matrices stored row-major as 9-tuples."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8)


def _mv(a, v):
    x, y, z = v
    return (a[0] * x + a[1] * y + a[2] * z, a[3] * x + a[4] * y + a[5] * z,
            a[6] * x + a[7] * y + a[8] * z)


def _mtv(a, v):
    """a^T v."""
    x, y, z = v
    return (a[0] * x + a[3] * y + a[6] * z, a[1] * x + a[4] * y + a[7] * z,
            a[2] * x + a[5] * y + a[8] * z)


def _tr(a):
    return (a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8])


def se3_exp_floats(v, w):
    """:func:`geometry.se3_exp` on floats: (R as a row-major 9-tuple, t as a 3-tuple)."""
    wx, wy, wz = w
    th2 = wx * wx + wy * wy + wz * wz
    if th2 < 1e-12:
        A, B, C = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0
    else:
        th = math.sqrt(th2)
        s, co = math.sin(th), math.cos(th)
        A, B, C = s / th, (1.0 - co) / th2, (th - s) / (th2 * th)
    # W^2 = w w^T - th2 I
    q00, q01, q02 = wx * wx - th2, wx * wy, wx * wz
    q11, q12, q22 = wy * wy - th2, wy * wz, wz * wz - th2
    R = (1.0 + B * q00, -A * wz + B * q01, A * wy + B * q02,
         A * wz + B * q01, 1.0 + B * q11, -A * wx + B * q12,
         -A * wy + B * q02, A * wx + B * q12, 1.0 + B * q22)
    V = (1.0 + C * q00, -B * wz + C * q01, B * wy + C * q02,
         B * wz + C * q01, 1.0 + C * q11, -B * wx + C * q12,
         -B * wy + C * q02, B * wx + C * q12, 1.0 + C * q22)
    return R, _mv(V, v)


def magnus_step(xa, xb, h):
    """Omega of a twist linear from xa to xb (6-tuples (v, w)) over h: second-order Magnus."""
    va, wa, vb, wb = xa[:3], xa[3:], xb[:3], xb[3:]
    k = h * h / 12.0
    # [xa, xb] = (wa x vb - wb x va, wa x wb)
    return (0.5 * h * (va[0] + vb[0])
            + k * (wa[1] * vb[2] - wa[2] * vb[1] - wb[1] * va[2] + wb[2] * va[1]),
            0.5 * h * (va[1] + vb[1])
            + k * (wa[2] * vb[0] - wa[0] * vb[2] - wb[2] * va[0] + wb[0] * va[2]),
            0.5 * h * (va[2] + vb[2])
            + k * (wa[0] * vb[1] - wa[1] * vb[0] - wb[0] * va[1] + wb[1] * va[0]),
            0.5 * h * (wa[0] + wb[0]) + k * (wa[1] * wb[2] - wa[2] * wb[1]),
            0.5 * h * (wa[1] + wb[1]) + k * (wa[2] * wb[0] - wa[0] * wb[2]),
            0.5 * h * (wa[2] + wb[2]) + k * (wa[0] * wb[1] - wa[1] * wb[0]))


def compose(T, D):
    """T D for poses (R9, p3): (R_T R_D, p_T + R_T p_D)."""
    (Ra, pa), (Rb, pb) = T, D
    q = _mv(Ra, pb)
    return _mm(Ra, Rb), (pa[0] + q[0], pa[1] + q[1], pa[2] + q[2])


def relative(Ta, Tb):
    """Ta^-1 Tb: the pose of b in a's frame (x_a = R x_b + t)."""
    (Ra, pa), (Rb, pb) = Ta, Tb
    d = (pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2])
    return _mm(_tr(Ra), Rb), _mtv(Ra, d)


def as_arrays(T):
    """(R (3, 3), t (3,)) numpy arrays of a float pose."""
    return np.array(T[0]).reshape(3, 3), np.array(T[1])


class DeadReckoner:
    """Camera poses in the fixed frame F from buffered odometry (see the module docstring)."""

    def __init__(self, extrinsic=None, duration=5.0):
        """Keep ``duration`` s of samples (poses of older stamps are no longer available)."""
        self.extrinsic = extrinsic if extrinsic is not None else Extrinsic()
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f'duration must be finite and > 0, got {duration}')
        self.duration = float(duration)
        self._to_camera = floats.camera_twist_map(self.extrinsic.R, self.extrinsic.t)
        RT = self.extrinsic.R.T
        self.M = np.block([[RT, -RT @ skew(self.extrinsic.t)], [np.zeros((3, 3)), RT]])
        self._M_cols = [tuple(col) for col in self.M.T.tolist()]
        self._t, self._xi, self._T, self._var = [], [], [], []

    def __len__(self):
        return len(self._t)

    @property
    def last(self):
        """Stamp of the newest sample (None if empty)."""
        return self._t[-1] if self._t else None

    def add(self, t, v_base, w_base):
        """Add an odometry twist of base_link at stamp t; ValueError if not newer or non-finite.

        The estimator validates odometry the same way (:func:`geometry.check_odometry`).
        """
        t, v, w = check_odometry(t, v_base, w_base)
        ts = self._t
        if ts and t <= ts[-1]:
            raise ValueError(f'odometry stamp {t:.6f} not after the previous one '
                             f'{ts[-1]:.6f} (duplicate or out of order): dropped')
        vc, wc = self._to_camera(v, w)
        xi = tuple(vc) + tuple(wc)
        if ts:
            dR, dp = se3_exp_floats(*_split(magnus_step(self._xi[-1], xi, t - ts[-1])))
            T = compose(self._T[-1], (dR, dp))
        else:
            T = (_I9, (0.0, 0.0, 0.0))
        i = min(bisect.bisect_left(ts, t - self.duration), len(ts) - 1)   # keep the newest
        if i > 0:
            del ts[:i], self._xi[:i], self._T[:i], self._var[:i]
        ts.append(t)
        self._xi.append(xi)
        self._T.append(T)
        self._var.append(tuple(x * x for x in v + w))

    def pose(self, t, hold=0.0):
        """Camera pose at stamp t in F as (R9, p3).

        Raises ValueError outside [first sample, newest sample + hold].
        """
        ts = self._t
        if not ts or t < ts[0] or t > ts[-1] + hold:
            raise ValueError(f'no odometry around stamp {t:.6f}')
        i = bisect.bisect_right(ts, t) - 1
        h = t - ts[i]
        if i == len(ts) - 1:
            if h == 0.0:
                return self._T[i]
            x = self._xi[i]
            om = tuple(h * a for a in x)
        else:
            s = h / (ts[i + 1] - ts[i])
            a, b = self._xi[i], self._xi[i + 1]
            om = magnus_step(a, tuple(p + s * (q - p) for p, q in zip(a, b)), h)
        return compose(self._T[i], se3_exp_floats(om[:3], om[3:]))

    def twist_at(self, t, hold=0.0):
        """Interpolated true camera twist (v, w) at t as 6 floats; ValueError if uncovered."""
        ts = self._t
        if not ts or t < ts[0] or t > ts[-1] + hold:
            raise ValueError(f'no odometry around stamp {t:.6f}')
        i = bisect.bisect_right(ts, t) - 1
        if i == len(ts) - 1:
            return self._xi[i]
        s = (t - ts[i]) / (ts[i + 1] - ts[i])
        return tuple(p + s * (q - p) for p, q in zip(self._xi[i], self._xi[i + 1]))

    def max_hole(self, t0, t1):
        """Longest time between consecutive samples that bracket [t0, t1] (inf if uncovered).

        The part past the newest sample counts as a hole up to t1 (as TwistBuffer.max_hole).
        """
        ts = self._t
        i0 = bisect.bisect_right(ts, t0) - 1
        if i0 < 0:
            return math.inf
        i1 = bisect.bisect_left(ts, t1)
        seg = ts[i0:i1 + 1] if i1 < len(ts) else ts[i0:] + [t1]
        return max([b - a for a, b in zip(seg, seg[1:])], default=0.0)

    def _weight(self, i, t):
        """C_i(t): integral of sample i's interpolation weight up to t (held: weight 1)."""
        ts = self._t
        ti = ts[i]
        a = 0.0
        if i > 0:
            tp = ts[i - 1]
            if t <= tp:
                return 0.0
            x = min(t, ti) - tp
            a = x * x / (2.0 * (ti - tp))
        if t <= ti:
            return a
        if i == len(ts) - 1:
            return a + (t - ti)
        dt = ts[i + 1] - ti
        x = min(t, ts[i + 1]) - ti
        return a + x - x * x / (2.0 * dt)

    def pose_noise_factors(self, t0, t1, rho):
        """Rank-one terms [(var_j, m_j)] with Q(t0, t1) = sum_j var_j m_j m_j^T.

        m_j (6-tuple) is column j of M (base_link twist component j -> camera twist); var_j
        = rho^2 sum_i (C_i(t1)^2 - C_i(t0)^2) x_ij^2. Components that are zero in every
        sample of the interval (e.g. vz, wx, wy of a planar base) give no term.
        """
        if rho <= 0 or t1 <= t0 or not self._t:
            return []
        ts = self._t
        i0 = max(bisect.bisect_right(ts, t0) - 1, 0)
        i1 = min(bisect.bisect_left(ts, t1), len(ts) - 1)
        a0 = a1 = a2 = a3 = a4 = a5 = 0.0
        weight = self._weight
        for i in range(i0, i1 + 1):
            k = weight(i, t1) ** 2 - weight(i, t0) ** 2
            if k > 0:
                v0, v1, v2, v3, v4, v5 = self._var[i]
                a0, a1, a2 = a0 + k * v0, a1 + k * v1, a2 + k * v2
                a3, a4, a5 = a3 + k * v3, a4 + k * v4, a5 + k * v5
        r2 = rho * rho
        return [(r2 * a, m) for a, m in zip((a0, a1, a2, a3, a4, a5), self._M_cols) if a > 0]

    def pose_noise(self, t0, t1, rho):
        """Covariance (6, 6) of the relative pose's right perturbation (eps_rho, eps_omega).

        ``rho``: relative twist noise (std as a fraction of each base_link twist component).
        """
        Q = np.zeros((6, 6))
        for var, m in self.pose_noise_factors(t0, t1, rho):
            m = np.array(m)
            Q += var * np.outer(m, m)
        return Q


def _split(x):
    return x[:3], x[3:]
