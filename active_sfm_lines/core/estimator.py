"""ROS-free estimator: odometry buffer + per-id observer bank, driven by stamped messages.

Used by the ``estimator`` node and by offline replay; it never imports rclpy.

Interpolation scheme
--------------------
Odometry twists (base_link, e.g. 50 Hz) are converted on arrival to the camera frame with the
extrinsic (:meth:`extrinsic.Extrinsic.camera_twist`) and then to the paper's convention with
:func:`dynamics.paper_twist` (both through their float twins in :mod:`.floats`), and buffered
by stamp. On a normals message at stamp t1 whose line was last measured at t0, the twist is
interpolated linearly in the buffer at t0 and at t1 (held at the last sample if t1 is past it
by at most ``odom_hold``), and :meth:`observer.LineObserver.update` integrates eq. (obs_z)
over [t0, t1] for those lines (its ``rows``) with h nlerp-ed and the twist interpolated
linearly between the two ends, in RK4 sub-steps of at most ``max_substep``. Nothing is held
constant over an interval.

Option ``odom_knots`` (core only, off in the node for latency): every odometry sample inside
[t0, t1] becomes a knot, with h nlerp-ed to it, and the interval is integrated piecewise, so
the twist is piecewise linear through all the samples instead of linear between the ends
(about 3x the cost; with the held intervals redone, below, it is not more accurate: in
test_estimator.py's quickly changing motion 0.00088 against 0.00025 for the ends only).

Held twists: a normals message whose stamp is past the newest odometry sample is integrated
at once with the held twist (its estimate is published without waiting), and the interval
is integrated again from its start when the odometry covering it arrives
(:meth:`Estimator.add_odom`), as :class:`line_filter.LineFilter` does. The held twist's
error (its derivative times the hold, about 3e-3 rad/s at 50 Hz odometry in the rotation in
place of the passive bags) is read by eq. (obs_z) as parallax; where a line is weakly
excited the chi that explains it is large (the rate error over sigma_1). Redone, the
rotation in place's lines end at 1e-4 to 8e-3 instead of 2e-3 to 5e-2.

Intervals are never integrated across a hole: if t1 - t0 exceeds ``max_gap`` or the odometry
does not cover [t0, t1] (a hole in the buffer longer than ``max_gap``), the interval is reset:
the estimate is kept and the next interval starts at t1.

Tracks: a new id starts with h_hat = h and chi_hat = c / initial_depth, c the unit vector
orthogonal to h nearest to the camera's x axis (y if h is along x); an id unseen for more
than ``id_timeout`` (stamp time) is dropped.

Restarts (issue 11, item 3: "restart a line whose innovation says it is wrong"); a
restarted line starts again from its normal like a new id (gain back to alpha, flagged
``reset``), for one of two reasons:

* its innovation |h - h_hat| after the update exceeds ``restart_innovation`` (rad, default
  0.05; 0 = never) on :data:`RESTART_AFTER` messages in a row. Without it, a track that
  followed another edge for 0.1 to 3 s left the observer where it does not recover from:
  on a foreign bag (test/test_foreign_bag.py) the line's depth sat at the 0.05 m clamp for
  4 s, |h - h_hat| up to 0.1 rad, final error 2.5 (with the rule 0.16; clean run 0.099).
  Fault-free runs stay far below the threshold: at most 0.004 rad over the closed loops
  (one and three lines, seeds 0 to 5) and the noisy passive bags (0.0005 rad normal noise);
* its new normal has less than :data:`JUMP_HK` at the state's eliminated index (a jump of
  tens of degrees in one interval): eq. (chiz) divides by h_k, so such an interval cannot be
  integrated, and it used to fail every later interval of all the lines measured with it
  (one line's two-frame glitch froze three lines for good; on the foreign bag a line sat at
  the depth clamp with |h - h_hat| about 0.6 rad for 6 s, flagged converged).
"""

import bisect
import math

import numpy as np

from . import floats
from .dead_reckoning import ODOM_HOLD
from .extrinsic import Extrinsic
from .geometry import check_finite, check_odometry, check_stamp
from .observer import LineObserver

#: Messages in a row with an innovation above ``restart_innovation`` that restart a line.
RESTART_AFTER = 3
#: A new normal whose component at the line's eliminated index is below this is a jump:
#: the line is restarted from it instead of integrated (module docstring, Restarts).
JUMP_HK = 0.25


def initial_chi(h, initial_depth):
    """chi_hat guess: unit vector orthogonal to h (nearest to camera x) over initial_depth."""
    h = np.asarray(h, float).reshape(-1, 3)
    ref = np.where(np.abs(h[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    c = ref - h * np.sum(ref * h, -1, keepdims=True)
    return c / np.linalg.norm(c, axis=-1, keepdims=True) / float(initial_depth)


#: The gain schedules of :meth:`Estimator.set_params`.
GAIN_SCHEDULES = ('information', 'exponential')


def gain_schedule(info, alpha, alpha_final, schedule, alpha_info, alpha_kappa):
    """Return the observer gain for excitation ``info`` = int sigma_1^2 dt (float or array).

    The one formula of the node's schedule (:meth:`Estimator.set_params` explains it),
    also used by the simulation: ``alpha_final`` 0 means the constant ``alpha``;
    'information': max(alpha_final, 1 / (1 / alpha + I / alpha_kappa)); 'exponential':
    alpha_final + (alpha - alpha_final) exp(-I / alpha_info).
    """
    if isinstance(info, np.ndarray):
        info = np.maximum(info, 0.0)
        if not alpha_final:
            return np.full(info.shape, float(alpha))
        if schedule == 'information':
            return np.maximum(alpha_final, 1.0 / (1.0 / alpha + info / alpha_kappa))
        return alpha_final + (alpha - alpha_final) * np.exp(-info / alpha_info)
    if not alpha_final:          # floats: the per-message path, no numpy scalars
        return alpha
    info = max(info, 0.0)
    if schedule == 'information':
        return max(alpha_final, 1.0 / (1.0 / alpha + info / alpha_kappa))
    return float(alpha_final + (alpha - alpha_final) * math.exp(-info / alpha_info))


#: Odometry beyond these bounds (m/s, rad/s per component) is rejected as implausible: an
#: absurd but finite twist would make the observer's integration arbitrarily stiff.
MAX_SPEED = 100.0
MAX_RATE = 100.0


class TwistBuffer:
    """Camera twists in the paper's convention, by stamp, with linear interpolation.

    Kept as Python lists (one sample per odometry message, bisect to look up): per message,
    numpy's call overhead would cost more than the arithmetic.
    """

    def __init__(self, extrinsic=None, duration=5.0, smoothing=0.0):
        """Keep ``duration`` s of odometry; ``smoothing``: low-pass time constant (s, 0 = off).

        With smoothing > 0 each new twist is blended with the previous filtered one,
        x <- x + (1 - exp(-dt / smoothing)) (x_new - x): odometry noise is averaged at the
        cost of a lag of about ``smoothing`` when the velocity changes.
        """
        self.extrinsic = extrinsic if extrinsic is not None else Extrinsic()
        self._to_camera = floats.camera_twist_map(self.extrinsic.R, self.extrinsic.t)
        self.duration = float(duration)
        self.smoothing = float(smoothing)
        self._t, self._nu, self._om = [], [], []

    @property
    def t(self):
        """Stamps of the buffered samples (array)."""
        return np.array(self._t)

    def add(self, t, v_base, w_base):
        """Add an odometry twist (base_link) at stamp t; ValueError if not newer or non-finite."""
        t, v, w = check_odometry(t, v_base, w_base)
        if max(map(abs, v)) > MAX_SPEED or max(map(abs, w)) > MAX_RATE:
            raise ValueError(f'implausible odometry twist (|v| > {MAX_SPEED:g} m/s or '
                             f'|w| > {MAX_RATE:g} rad/s)')
        ts = self._t
        if ts and t <= ts[-1]:
            raise ValueError(f'odometry stamp {t:.6f} not after the previous one '
                             f'{ts[-1]:.6f} (duplicate or out of order): dropped')
        nu, om = floats.paper_twist(*self._to_camera(v, w))
        if self.smoothing > 0 and ts and t - ts[-1] < 10 * self.smoothing:
            a = 1.0 - math.exp(-(t - ts[-1]) / self.smoothing)
            p, q = self._nu[-1], self._om[-1]
            nu = tuple(x + a * (y - x) for x, y in zip(p, nu))
            om = tuple(x + a * (y - x) for x, y in zip(q, om))
        i = bisect.bisect_left(ts, t - self.duration)
        if i:
            del ts[:i], self._nu[:i], self._om[:i]
        ts.append(t)
        self._nu.append(nu)
        self._om.append(om)

    def at(self, t, hold=0.0):
        """(nu, omega) at stamp t, linearly interpolated; held up to ``hold`` past the end.

        Raises ValueError if t is outside the buffer (before its first sample, or later than
        the newest one by more than ``hold``).
        """
        nu, om = self.at_floats(t, hold)
        return np.array(nu), np.array(om)

    def at_floats(self, t, hold=0.0):
        """:meth:`at` as two tuples of floats."""
        ts = self._t
        if not ts or t < ts[0] or t > ts[-1] + hold:
            raise ValueError(f'no odometry around stamp {t:.6f}')
        if t >= ts[-1]:
            return self._nu[-1], self._om[-1]
        i = bisect.bisect_right(ts, t)
        if i == 0:
            return self._nu[0], self._om[0]
        t0, t1 = ts[i - 1], ts[i]
        s = (t - t0) / (t1 - t0)
        return (floats.lerp3(self._nu[i - 1], self._nu[i], s),
                floats.lerp3(self._om[i - 1], self._om[i], s))

    def max_hole(self, t0, t1):
        """Longest time between consecutive samples that bracket [t0, t1] (inf if uncovered).

        The end past the newest sample counts as a hole up to t1 (the held part).
        """
        ts = self._t
        i0 = bisect.bisect_right(ts, t0) - 1            # last sample <= t0
        if i0 < 0:
            return math.inf
        i1 = bisect.bisect_left(ts, t1)                # first sample >= t1
        seg = ts[i0:i1 + 1] if i1 < len(ts) else ts[i0:] + [t1]
        return max([b - a for a, b in zip(seg, seg[1:])], default=0.0)


class ConvergenceMonitor:
    """Per-id convergence test on a stream of chi estimates (no ground truth needed).

    Filters the relative rate of change |chi(t) - chi(t')| / (|chi| (t - t')) with a first-order
    low-pass of time constant ``tau``; a line is converged when that rate stays below ``rate``
    (1/s) and it has been tracked for at least ``min_time``.
    """

    def __init__(self, rate=0.05, tau=0.5, min_time=1.0, forget=1.0):
        """Thresholds as described in the class docstring; ids unseen ``forget`` s dropped."""
        self.rate, self.tau, self.min_time = float(rate), float(tau), float(min_time)
        self.forget = float(forget)
        self.tracks = {}

    def update(self, t, ids, chi):
        """Feed chi estimates (N, 3) of ``ids`` at stamp t; return the converged mask (N,)."""
        ids = np.asarray(ids).tolist()
        out = [False] * len(ids)
        seen = set(ids)
        for j, (i, c) in enumerate(zip(ids, np.asarray(chi, float).tolist())):
            tr = self.tracks.get(i)
            if tr is None or t <= tr['t']:
                self.tracks[i] = {'t0': t, 't': t, 'chi': c, 'r': math.inf}
                continue
            dt = t - tr['t']
            p = tr['chi']
            r = (math.dist(c, p) / max(math.hypot(*c), 1e-12) / dt)
            a = min(1.0, dt / self.tau)
            tr['r'] = r if not math.isfinite(tr['r']) else (1 - a) * tr['r'] + a * r
            tr['t'], tr['chi'] = t, c
            out[j] = tr['r'] < self.rate and t - tr['t0'] >= self.min_time
        for i in list(self.tracks):      # forget ids unseen for a while
            if i not in seen and t - self.tracks[i]['t'] > self.forget:
                del self.tracks[i]
        return np.array(out, bool)


class Estimator:
    """Observer bank for tracked lines, fed with stamped odometry and normals."""

    def __init__(self, extrinsic=None, alpha=3e5, max_substep=0.034, hysteresis=0.1,
                 initial_depth=1.0, id_timeout=1.0, max_gap=0.5, odom_hold=ODOM_HOLD,
                 buffer_duration=5.0, convergence_rate=0.05, odom_smoothing=0.0,
                 alpha_final=5.0, alpha_info=0.3, gain_schedule='information',
                 alpha_kappa=10.0, gain_bucket=1.5, odom_knots=False,
                 restart_innovation=0.05):
        """Create an empty estimator; see the module docstring for the parameters.

        The defaults are the estimator node's tuned ones: :mod:`active_sfm_lines.params`
        reads them from this signature (the paper's simulation gains are in SimConfig).
        """
        self.extrinsic = extrinsic if extrinsic is not None else Extrinsic()
        self.obs = LineObserver(alpha, max_substep, hysteresis)
        self.alpha0 = self.obs.alpha
        if not gain_bucket > 1:
            raise ValueError(f'gain_bucket must be > 1, got {gain_bucket}')
        self.gain_bucket = float(gain_bucket)
        self.odom_knots = bool(odom_knots)
        self.alpha_final = self.alpha_info = self.alpha_kappa = self.gain_schedule = None
        self.twists = TwistBuffer(self.extrinsic, buffer_duration, odom_smoothing)
        self.monitor = ConvergenceMonitor(convergence_rate)
        self.restart_innovation = None
        self.set_params(initial_depth=initial_depth, id_timeout=id_timeout, max_gap=max_gap,
                        odom_hold=odom_hold, alpha_final=alpha_final, alpha_info=alpha_info,
                        gain_schedule=gain_schedule, alpha_kappa=alpha_kappa,
                        restart_innovation=restart_innovation)
        self.ids = np.zeros(0, np.int64)       # id of each observer row
        self.h_last = np.zeros((0, 3))         # last measured h per row
        self.t_last = np.zeros(0)              # stamp of h_last per row
        self.info = np.zeros(0)                # excitation received per row, int sigma_1^2 dt
        self.wrong = np.zeros(0, np.int64)     # messages in a row above restart_innovation
        self.restarts = 0                      # lines restarted (innovation or jump)
        self.t_normals = None                  # stamp of the newest normals message
        self.resets = 0                        # intervals reset (gaps, missing odometry)
        # per id: an interval integrated with a held twist, to redo when odometry covers it:
        # (t0, t1, h0, h1, alpha, observer state before, info before)
        self._pend = {}
        self.redone = 0                        # intervals re-integrated that way

    def set_params(self, alpha=None, initial_depth=None, id_timeout=None, max_gap=None,
                   odom_hold=None, alpha_final=None, alpha_info=None, gain_schedule=None,
                   alpha_kappa=None, restart_innovation=None):
        """Change parameters at run time; ValueError (and no change) if one is out of range.

        Gain schedule of a line, from I = int sigma_1^2 dt, the excitation it has received
        (sigma_1^2 = (nu^T h)^2, the smaller eigenvalue of Omega Omega^T, eq. omega; the
        larger one is sigma_1^2 / h_k^2, so I measures the line's accumulated information
        int Omega Omega^T dt up to that fixed shape):

        * ``gain_schedule`` 'information' (default): alpha(I) = max(alpha_final,
          1 / (1 / alpha + I / alpha_kappa)). The recursive-least-squares gain: the
          linearised error of eq. (obs_z) decays at the rate alpha sigma_1^2, so while a
          line is poorly informed (I < alpha_kappa / alpha) its gain stays near ``alpha``,
          and once informed it falls like alpha_kappa / I. Its error then decays like
          (I_0 / I)^alpha_kappa (not exponentially, but never stalled: a gain that decays
          with time or by a fixed amount of excitation can reach its floor before a weakly
          excited line has converged), and the noise is averaged over all the information
          received, as least squares does (alpha_kappa = 1 is least squares itself; a
          larger value trades some noise for the nonlinear transient of eq. chidyn).
        * 'exponential': alpha(I) = alpha_final + (alpha - alpha_final) exp(-I / alpha_info).

        ``alpha_final`` = 0: constant alpha (either schedule).

        ``restart_innovation`` (rad, 0 = never): see the module docstring (Restarts).
        """
        if restart_innovation is not None and not (np.isfinite(restart_innovation)
                                                   and restart_innovation >= 0):
            raise ValueError(f'restart_innovation must be finite and >= 0, got '
                             f'{restart_innovation}')
        if alpha_final is not None and not (np.isfinite(alpha_final) and alpha_final >= 0):
            raise ValueError(f'alpha_final must be finite and >= 0, got {alpha_final}')
        if alpha_info is not None and not (np.isfinite(alpha_info) and alpha_info > 0):
            raise ValueError(f'alpha_info must be finite and > 0, got {alpha_info}')
        if alpha_kappa is not None and not (np.isfinite(alpha_kappa) and alpha_kappa > 0):
            raise ValueError(f'alpha_kappa must be finite and > 0, got {alpha_kappa}')
        if gain_schedule is not None and gain_schedule not in GAIN_SCHEDULES:
            raise ValueError(f"gain_schedule must be one of {', '.join(GAIN_SCHEDULES)}, "
                             f'got {gain_schedule!r}')
        if gain_schedule is not None:
            self.gain_schedule = str(gain_schedule)
        checks = {'initial_depth': initial_depth, 'id_timeout': id_timeout, 'max_gap': max_gap}
        for name, v in checks.items():
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')
        if odom_hold is not None and not (np.isfinite(odom_hold) and odom_hold >= 0):
            raise ValueError(f'odom_hold must be finite and >= 0, got {odom_hold}')
        if alpha is not None:
            self.obs.set_gains(alpha)
            self.alpha0 = self.obs.alpha
        for name, v in dict(checks, odom_hold=odom_hold, alpha_final=alpha_final,
                            alpha_info=alpha_info, alpha_kappa=alpha_kappa,
                            restart_innovation=restart_innovation).items():
            if v is not None:
                setattr(self, name, float(v))

    @property
    def alpha(self):
        """Return the observer gain; with a schedule, its initial value."""
        return self.alpha0

    def gain(self, info):
        """Observer gain for a line that received excitation ``info`` (see set_params)."""
        return gain_schedule(info, self.alpha0, self.alpha_final, self.gain_schedule,
                             self.alpha_info, self.alpha_kappa)

    def add_odom(self, t, v_base, w_base):
        """Buffer an odometry twist given in base_link; ValueError if rejected.

        Intervals last integrated with a held twist (their normals stamp lay past the
        newest odometry) and now covered are integrated again from their start with the
        interpolated twist (:meth:`_redo`).
        """
        self.twists.add(t, v_base, w_base)
        if self._pend:
            self._redo(float(t))

    def _redo(self, t_odom):
        """Re-integrate the pending held intervals ending at or before t_odom.

        A twist held past the newest sample is off by its derivative times the hold (at
        50 Hz odometry and 0.3 rad/s^2, about 3e-3 rad/s, a hundred times the
        interpolation error); the observer reads that error as parallax, and where the
        excitation sigma_1 is small the chi it implies, the rate error over sigma_1, is
        large. The estimate published with the message keeps the held twist (no added
        latency); the state the next interval starts from is the interpolated one, as in
        :class:`line_filter.LineFilter`.
        """
        row_of = {int(i): r for r, i in enumerate(self.ids.tolist())}
        groups = {}
        for i, p in list(self._pend.items()):
            if p[1] > t_odom:
                continue
            del self._pend[i]
            r = row_of.get(i)
            if r is None or self.t_last[r] != p[1]:
                continue                       # dropped, or measured again since
            groups.setdefault((p[0], p[1]), []).append((r, p))
        for (t0, t1), items in groups.items():
            rows = np.array([r for r, _ in items], np.int64)
            alpha = np.array([p[4] for _, p in items])
            for r, p in items:
                self.obs.restore([r], p[5])
            h0_keep = self.h_last[rows].copy()
            self.h_last[rows] = np.array([p[2] for _, p in items])
            try:
                ok = self._update_rows(rows, np.array([p[3] for _, p in items]), t0, t1,
                                       alpha)
            except ValueError:
                ok = False
            self.h_last[rows] = h0_keep
            if not ok:                         # cannot happen once covered; keep the held
                continue                       # pragma: no cover
            # the excitation of the interval, with the interpolated twist at t1
            try:
                nu, _ = self.twists.at_floats(t1, self.odom_hold)
            except ValueError:                 # pragma: no cover - covered above
                continue
            s2 = self.obs.estimates(rows, nu).sigma2[:, 0]
            self.info[rows] = np.array([p[6] for _, p in items]) + s2 * (t1 - t0)
            self.redone += len(rows)

    def _update_rows(self, rows, h1, t0, t1, alpha):
        """Integrate the rows (index array) of the bank from t0 to t1; False if reset."""
        if np.any(rows[1:] < rows[:-1]):    # bank order: all rows are then the whole bank
            order = np.argsort(rows)
            rows, h1 = rows[order], h1[order]
            if np.ndim(alpha):
                alpha = np.asarray(alpha)[order]
        if t1 - t0 > self.max_gap or self.twists.max_hole(t0, t1) > self.max_gap:
            return False
        try:
            tw0 = self.twists.at_floats(t0, self.odom_hold)
            tw1 = self.twists.at_floats(t1, self.odom_hold)
        except ValueError:
            return False
        h0 = self.h_last[rows]          # h1 has its sign (add_normals aligns every normal)
        # knots: the interval's ends and, with odom_knots, every odometry sample inside it
        knots = [(t0, h0, tw0)]
        if self.odom_knots:
            tb = self.twists.t
            for tk in tb[(tb > t0) & (tb < t1)].tolist():
                s = (tk - t0) / (t1 - t0)
                hk = (1 - s) * h0 + s * h1
                hk = hk / np.linalg.norm(hk, axis=-1, keepdims=True)
                knots.append((tk, hk, self.twists.at_floats(tk)))
        knots.append((t1, h1, tw1))
        sub = None if len(rows) == self.obs.n_lines else rows
        for (ta, ha, twa), (tb_, hb, twb) in zip(knots[:-1], knots[1:]):
            self.obs.update(ha, hb, twa, twb, tb_ - ta, rows=sub, alpha=alpha)
        return True

    def add_normals(self, t, ids, h):
        """Process a normals message (stamp t, ids (N,), unit h (N, 3) in the camera frame).

        Returns a dict with the estimates of the lines of this message, in its order:
        ``ids``, ``d``, ``l``, ``h``, ``chi`` (N, 3), ``innovation`` |h - h_hat| (N,),
        ``sigma2`` (N, 2) eigenvalues of Omega Omega^T at the interpolated twist, ``new``
        (N,) bool (state started here), ``reset`` (N,) bool (interval not integrated),
        ``converged`` (N,) bool, ``failed`` (N,) bool (observer kept its previous state),
        ``gain`` (N,) the line's current alpha. Raises ValueError (state unchanged) for a
        stamp that is not newer than the previous message, and for non-finite, non-unit or
        duplicate input.
        """
        t = check_stamp('normals stamp', t)
        ids = np.asarray(ids).reshape(-1)
        if ids.dtype.kind not in 'iu':
            raise ValueError('ids must be integers')
        ids = ids.astype(np.int64)
        h = check_finite('normals', h).reshape(-1, 3)
        if len(h) != len(ids):
            raise ValueError(f'{len(ids)} ids but {len(h)} normals')
        if len(set(ids.tolist())) != len(ids):
            raise ValueError('duplicate ids in one normals message')
        nrm = np.linalg.norm(h, axis=-1)
        if np.any(np.abs(nrm - 1) > 1e-3):
            raise ValueError('normals must be unit vectors (|h| = 1 within 1e-3)')
        h = h / nrm[:, None]
        if self.t_normals is not None and t <= self.t_normals:
            raise ValueError(f'normals stamp {t:.6f} not after the previous one '
                             f'{self.t_normals:.6f} (duplicate or out of order): dropped')
        self.t_normals = t
        # drop tracks unseen for too long
        keep = t - self.t_last <= self.id_timeout
        if not np.all(keep):
            self._keep(keep)
        row_of = {int(i): r for r, i in enumerate(self.ids.tolist())}
        rows = np.array([row_of.get(int(i), -1) for i in ids], np.int64)
        known = rows >= 0
        reset = np.zeros(len(ids), bool)
        gains_used = np.full(len(ids), self.alpha0)     # a new line starts at alpha
        jumped = np.zeros(len(ids), bool)
        if np.any(known):
            r = rows[known]
            # h and -h are the same plane: take each normal with the sign of the line's
            # previous one, for the state, the innovation and the restart rules (a tracker
            # whose segment end points swap flips it; every later interval then started
            # from the other sign)
            hk = h[known]
            h = h.copy()
            h[known] = np.where(np.sum(hk * self.h_last[r], -1, keepdims=True) < 0, -hk, hk)
            # a jump (see Restarts): started again from the new normal, not integrated
            jumped[known] = np.abs(h[known][np.arange(len(r)), self.obs.k[r]]) < JUMP_HK
            if np.any(jumped):
                self._restart_rows(ids[jumped], rows[jumped], h[jumped])
                reset |= jumped
        to_integrate = known & ~jumped
        # integrate the known lines, grouped by the stamp of their previous measurement and
        # their start (same gain)
        r0 = np.maximum(rows, 0)
        # the lines of one previous stamp share one observer update, each at the largest
        # gain of the lines within a factor gain_bucket of its own (inf: all at the gain of
        # the least excited one; the default 1.5 keeps each line near its own gain, which
        # the information schedule needs: a well-informed line given the gain of a poorly
        # informed one is not averaged)
        gains = np.array([self.gain(i) for i in self.info.tolist()])
        bucket = (np.zeros(len(gains)) if not np.isfinite(self.gain_bucket)
                  else np.floor(np.log(gains) / np.log(self.gain_bucket)))
        held = self.twists._t and t > self.twists._t[-1]
        for i in ids.tolist():
            self._pend.pop(int(i), None)
        for t0 in {self.t_last[r] for r in rows[to_integrate].tolist()}:
            sel = np.flatnonzero(to_integrate & (self.t_last[r0] == t0))
            # one update for the group, each line at the largest gain of its bucket
            bs = bucket[rows[sel]]
            g = np.array([gains[rows[sel]][bs == b].max() for b in bs.tolist()])
            snaps = [self.obs.snapshot([r]) for r in rows[sel].tolist()] if held else ()
            try:
                ok = self._update_rows(rows[sel], h[sel], t0, t, g)
            except ValueError:
                ok = False
            if held and ok:             # integrated with a held twist: redo when covered
                for j, r, sn, gj in zip(sel.tolist(), rows[sel].tolist(), snaps, g.tolist()):
                    self._pend[int(ids[j])] = (t0, t, self.h_last[r].copy(), h[j].copy(),
                                               gj, sn, float(self.info[r]))
            reset[sel] = not ok
            gains_used[sel] = g
            self.resets += int(not ok)
        dt_known = t - self.t_last[rows[known]]
        if np.any(known):
            self.h_last[rows[known]] = h[known]
            self.t_last[rows[known]] = t
        new = ~known
        if np.any(new):
            self.obs.add_lines(h[new], initial_chi(h[new], self.initial_depth))
            self.ids = np.concatenate([self.ids, ids[new]])
            self.h_last = np.vstack([self.h_last, h[new]])
            self.t_last = np.concatenate([self.t_last, np.full(int(new.sum()), t)])
            self.info = np.concatenate([self.info, np.zeros(int(new.sum()))])
            self.wrong = np.concatenate([self.wrong, np.zeros(int(new.sum()), np.int64)])
            rows[new] = np.arange(len(self.ids) - int(new.sum()), len(self.ids))
        try:
            nu, _ = self.twists.at_floats(t, self.odom_hold)
        except ValueError:
            nu = (0.0, 0.0, 0.0)
        est = self.obs.estimates(rows, nu)
        sig = est.sigma2
        integrated = known & ~reset
        self.info[rows[integrated]] += sig[integrated, 0] * dt_known[integrated[known]]
        innovation = np.linalg.norm(h - est.h, axis=-1)
        if self.restart_innovation > 0:
            wrong = known & (innovation > self.restart_innovation)
            self.wrong[rows] = np.where(wrong, self.wrong[rows] + 1, 0)
            again = self.wrong[rows] >= RESTART_AFTER
            if np.any(again):
                self._restart_rows(ids[again], rows[again], h[again])
                reset |= again
                gains_used[again] = self.alpha0
                est = self.obs.estimates(rows, nu)
                sig = est.sigma2
                innovation = np.linalg.norm(h - est.h, axis=-1)
        conv = self.monitor.update(t, ids, est.chi)
        return {'ids': ids.astype(np.uint32), 'd': est.d, 'l': est.l, 'h': est.h,
                'chi': est.chi, 'innovation': innovation,
                'sigma2': sig, 'new': new, 'reset': reset, 'converged': conv,
                'failed': est.failed, 'gain': gains_used}

    def reset(self):
        """Forget every track and the odometry buffer; parameters and counters are kept.

        For time that went back (a bag played again, a simulated clock reset): the stamps
        of the old time line mean nothing in the new one (see :mod:`.timegate`).
        """
        self._keep(np.zeros(len(self.ids), bool))
        self.twists = TwistBuffer(self.extrinsic, self.twists.duration, self.twists.smoothing)
        self.monitor.tracks.clear()
        self.t_normals = None
        self._pend.clear()

    def _restart_rows(self, ids, rows, h):
        """Start the lines at ``rows`` (ids ``ids``) again from their normals h, as new ids."""
        self.obs.restart(rows, h, initial_chi(h, self.initial_depth))
        self.info[rows] = 0.0
        self.wrong[rows] = 0
        self.restarts += len(rows)
        for i in ids.tolist():
            self._pend.pop(int(i), None)      # a redo would bring the old state back
            self.monitor.tracks.pop(int(i), None)

    def _keep(self, keep):
        self.obs.drop(np.flatnonzero(~keep))
        self.ids, self.h_last, self.t_last = self.ids[keep], self.h_last[keep], self.t_last[keep]
        self.info = self.info[keep]
        self.wrong = self.wrong[keep]
