"""Recursive estimator beside the paper's observer: an EKF of all lines on the 4-dof line chart.

The paper's observer (eq. obs_z) corrects chi with a constant gain alpha; it does not
accumulate information over time, so with noisy normals it stays far from what the data allow.
This filter keeps, per line, the minimal state of :mod:`line_model` -- the line in the CURRENT
camera frame as h and chi = d / l (Sec. III) in the chart (Q = [h, b1, b2], c) -- and one
joint covariance C (4N x 4N) of all lines, and treats each normals message as a Kalman
measurement of the lines it carries.

Model
-----
* Static line, moving camera. Between the line's previous normals stamp t0 and the new one t1
  the camera moves by T_rel = T(t0)^-1 T(t1), dead-reckoned from the interpolated odometry
  twists (:class:`dead_reckoning.DeadReckoner`, exact SE(3) steps); the line is carried into
  the new camera frame exactly, n_B = R^T (h - t x chi), d_B = R^T chi (eq. depth_moment
  under a rigid motion, the integral of eqs. ddyn-depthdyn), and P by the Jacobian of that map
  (:func:`line_model.transform`): C <- F C F^T + G Q G^T, F = diag(F_i), G = [G_1; ...; G_N]
  stacked over the lines, with Q the covariance of T_rel's error implied by the relative twist
  noise ``noise_twist`` (see :meth:`DeadReckoner.pose_noise`: each base_link twist component
  of each odometry sample has std noise_twist |component|; its covariance is mapped to the
  camera twist by the extrinsic and integrated with the interpolation weights). Twist noise is
  thus process noise of the lines in the camera frame: it is what limits how far back
  measurements stay informative. It is ONE pose error for all lines, so it correlates them
  (the blocks G_i Q G_j^T): a normal of one line then also corrects the others, which is how
  the shared yaw error of a rotation in place is seen by three lines at once. Every tracked
  line is carried to each message's camera, measured or not. With noise_twist = 0 the lines
  stay uncorrelated and the filter is an EKF on each static line expressed in moving
  coordinates: the information of all past normals accumulates.
* Measurement: the measured normal h_meas against the predicted h, residual in h's tangent
  plane (:func:`line_model.residual`, sign-invariant), noise std ``noise_h`` (rad) per
  tangent axis, as :func:`simulation.perturb_normals` applies it.
* Prior of a new line: h from its first normal (std noise_h), chi = b1 / initial_depth (b1 the
  in-plane unit vector nearest the camera x axis, as :func:`estimator.initial_chi`), with std
  ``prior_chi`` (1/m, default :data:`PRIOR_CHI_SCALE` / initial_depth) on each tangent
  component of chi: almost flat, any direction in the plane and depths from about
  initial_depth / 10 to infinity within one sigma. A tighter prior (1 / initial_depth, the
  former default) is information the batch does not have: on the weakly excited lines of the
  passive bags it held the noise-free estimates up to 11x (rotation) and 3x (creep) away from
  the batch's even with exact odometry (noise_twist 0); with the flat prior and noise_twist 0
  the filter reproduces the batch on every line of every bag (ratios 0.96 to 1.00).
* Gate: the correlations that let one line's normal correct the others also let an outlier
  (the tracker jumping to another edge, a wrong id) corrupt them. A measured line whose
  normalised innovation squared (2 dof, from its own predicted innovation covariance)
  exceeds ``gate_nis`` (default 30: probability 3e-7 per message when the model holds) and
  whose innovation angle exceeds ``gate_angle`` (default 0.01 rad, 20 times the default
  noise_h, so that a noise_h set too small does not reject good data) is left out of the
  update (``rejected``); after :data:`GATE_RESTART` rejections in a row the line is
  restarted from its normal (flagged ``reset``): its track follows another line now.
* Near-exact data (``adapt_twist``, default on): told of 2 % twist noise, the filter forgets
  at the rate that noise implies, and data more exact than that cannot tell it otherwise
  through the state alone: on the noise-free passive bags it stayed up to 5.9x from the
  batch's least squares. So two CUSUM tests (Page 1954) run on the updated normals, each
  summing log-likelihood ratios capped at twice :data:`EXACT_EVIDENCE` (20):

  1. the NIS test: "NIS scaled by :data:`EXACT_SCALE`" (normals 10 times closer to the
     predictions than the model's S says) against the model's chi-square (2 dof);
  2. the twist-part test: the residual against s I and against EXACT_SCALE s I, s the part of
     S that this message's twist noise alone makes (its h block H G Q G^T H^T at noise_twist
     itself, mean per tangent axis). When the odometry is as noisy as noise_twist says, the
     innovations are at least that large whatever the normals' noise; the NIS test alone
     cannot tell "normals better than noise_h" from "odometry better than noise_twist".

  While both sums are at least EXACT_EVIDENCE the twist-noise variance is multiplied by
  :data:`TWIST_STEP` per message down to :data:`TWIST_SCALE_MIN` of noise_twist^2 (a step
  of 0.1: with 0.8 the rotation in place ended 2.2 to 4.9x from the batch, as the twist-part
  test starts the lowering later than the NIS test alone did, at 1.07 s instead of 0.3 s);
  while only the NIS test is, it is held; when the NIS test falls below, it is noise_twist^2
  again at once (the safe side: one normal consistent with the model, NIS 1, gives -45). The
  twist-part test is held, not obeyed, once the scale is down: where the motion reverses its
  twist part vanishes while the dead-reckoning's own error does not, and restoring the
  variance there cost the noise-free rotation in place up to 40x the batch. On exact data it
  lowers the scale from the 11th to 33rd message (0.33 to 1.07 s) and is at the floor from
  0.5 to 1.2 s. The noisy bags and the closed loop (normals 2e-4 rad against noise_h 5e-4)
  never trigger it; with exact normals (noise_h far too large) and 2 % odometry the
  twist-part test keeps it at 1 where the NIS test alone made the filter overconfident (mean
  NEES 24 on the passive bags, test_line_filter.py).
* Chart updates: one joint update per message, delta = K r for every line (the measured
  lines' residuals r stacked), (Q, c) <- retract(Q, c, delta), C <- C - K S K^T. The
  reported covariance of a line (``cov``, ``P``) is its diagonal block of C.
* Held poses: a normals message whose stamp is past the newest odometry sample is processed
  at once with the held twist (for its outputs), and re-applied -- from the state before it,
  with any later held messages -- with the interpolated pose when the odometry covering it
  arrives (:meth:`LineFilter.add_odom`): the pose error of holding (1/2 a dt^2, about 1e-5
  rad at 30/50 Hz) would otherwise be read as parallax.

Resets: an interval longer than ``max_gap`` since the previous message, or odometry that does
not cover it (a hole longer than max_gap, or no pose at either end), leaves no line in the
new camera frame; a propagation that fails (the estimated line through the camera centre) does
so for that line. Such a line, or one unseen for longer than max_gap, is re-initialised when
it is next measured: h from the new normal, chi kept (projected orthogonal to h), the prior
covariance, uncorrelated with the others. The state never becomes NaN.

Mismatches with the simulated bags, stated: the filter uses the measured twist components for
the twist noise std (the simulation scales the true ones), ignores the interpolation error of
the true motion between odometry samples, and evaluates the twist-noise covariance in the
camera frame at t1.

Per message cost: one pose query, one pose-noise covariance, then per line the scalar
propagation of :mod:`line_kernels` (the numpy :mod:`line_model` is its reference), one
numpy propagation and update of the joint covariance (one line alone: the scalar kernels
only), and one batched eigvalsh for the outputs (bench/bench_filter.py).
"""

import math

import numpy as np

from . import line_kernels as lk
from .line_kernels import P0
from . import line_model as lm
from .dead_reckoning import ODOM_HOLD, DeadReckoner, _mtv, relative
from .extrinsic import Extrinsic
from .geometry import check_stamp

_BLOCKS = {}


def _h_trace(factors, gs):
    """Trace of the h block (chart coordinates 0, 1) of sum_j var_j g_j g_j^T."""
    return sum(v * (g[0] * g[0] + g[1] * g[1]) for (v, _), g in zip(factors, gs))


def _exact_llr(m):
    """Log-likelihood ratio of normalised squares m (2 dof): scaled by EXACT_SCALE or not."""
    c = EXACT_SCALE                      # per normal: -log c - m (1 / c - 1) / 2
    return -len(m) * math.log(c) - 0.5 * (1.0 / c - 1.0) * sum(m)


def _block_diagonal(n):
    """Index of the entries of n 4x4 diagonal blocks of a (4n, 4n) array, block-major."""
    if n not in _BLOCKS:
        b, i, j = np.meshgrid(np.arange(n), np.arange(4), np.arange(4), indexing='ij')
        _BLOCKS[n] = ((4 * b + i).reshape(n, 4, 4), (4 * b + j).reshape(n, 4, 4))
    return _BLOCKS[n]


#: Consecutive normals of a line rejected by the gate after which the line is restarted.
GATE_RESTART = 3

#: Default prior std of chi (1/m) times initial_depth: an almost flat prior (see the module
#: docstring).
PRIOR_CHI_SCALE = 10.0

#: Near-exact data (see the module docstring): the variance scale of the tests' alternative
#: hypothesis (innovations 10 times smaller), the log-likelihood ratio at which it is taken,
#: the factor on the twist-noise variance per message while both tests take it, and its floor.
EXACT_SCALE = 0.01
EXACT_EVIDENCE = 20.0
TWIST_STEP = 0.1
TWIST_SCALE_MIN = 1e-4


class LineFilter:
    """EKF of the tracked lines fed with odometry and normals (see the module docstring)."""

    def __init__(self, extrinsic=None, noise_h=5e-4, noise_twist=0.02, initial_depth=1.0,
                 prior_chi=None, id_timeout=1.0, max_gap=0.5, odom_hold=ODOM_HOLD,
                 buffer_duration=5.0, converged_std=0.01, gate_nis=30.0, gate_angle=0.01,
                 adapt_twist=True):
        """Create an empty filter; parameters as in the module docstring and :meth:`set_params`."""
        self.extrinsic = extrinsic if extrinsic is not None else Extrinsic()
        self.reckoner = DeadReckoner(self.extrinsic, buffer_duration)
        self.set_params(noise_h=noise_h, noise_twist=noise_twist, initial_depth=initial_depth,
                        prior_chi=prior_chi, id_timeout=id_timeout, max_gap=max_gap,
                        odom_hold=odom_hold, converged_std=converged_std, gate_nis=gate_nis,
                        gate_angle=gate_angle, adapt_twist=adapt_twist)
        self._ids = []          # id of each row
        self._s = []            # per row: line_kernels state (chart; P: its prior, then C rules)
        self._t = []            # stamp at which each row was last measured
        self._valid = []        # per row: its chart is in the camera frame at self._tj
        self._rej = []          # per row: consecutive normals rejected by the gate
        self._C = np.zeros((0, 0))   # joint covariance of every row's chart (4N, 4N)
        self._tj = None         # stamp of the rows' common camera frame
        self._Tj = None         # dead-reckoned camera pose at _tj (R9, p3), or None
        self._held = None       # (state before, [messages]) processed with a held pose
        self._ptw = {}          # per row carried to the latest message: h trace of G Q G^T
        self._adapt_reset()
        self.t_normals = None
        self.redone = 0         # lines of messages re-applied once the odometry covered them
        self.resets = 0

    def reset(self):
        """Forget every track and the odometry; parameters and counters are kept.

        For time that went back (see :mod:`.timegate`), as :meth:`Estimator.reset`.
        """
        self.reckoner = DeadReckoner(self.extrinsic, self.reckoner.duration)
        self._ids, self._s, self._t, self._valid, self._rej = [], [], [], [], []
        self._C = np.zeros((0, 0))
        self._tj = self._Tj = self._held = None
        self._adapt_reset()
        self.t_normals = None

    def _adapt_reset(self):
        self._cusum = 0.0       # log-likelihood ratio for near-exact data (CUSUM, >= 0)
        self._cusum_tw = 0.0    # the same for the twist-part test (see _adapt)
        self._twist_scale = 1.0  # factor on noise_twist^2 (see 'Near-exact data')

    def set_params(self, noise_h=None, noise_twist=None, initial_depth=None, prior_chi=None,
                   id_timeout=None, max_gap=None, odom_hold=None, converged_std=None,
                   gate_nis=None, gate_angle=None, adapt_twist=None):
        """Change parameters at run time; ValueError (and no change) if one is out of range.

        ``noise_h`` (rad, > 0): std of the normals per tangent axis; ``noise_twist`` (>= 0):
        relative std of each odometry twist component; ``initial_depth`` (m, > 0);
        ``prior_chi`` (1/m, > 0; default PRIOR_CHI_SCALE / initial_depth, following it until
        set);
        ``id_timeout``, ``max_gap`` (s, > 0); ``odom_hold`` (s, >= 0); ``converged_std``
        (> 0): a line is reported converged when std_max is at most this; ``gate_nis``
        (>= 0, 0 = no gate) and ``gate_angle`` (rad, >= 0): a normal whose NIS exceeds
        gate_nis and whose innovation angle exceeds gate_angle is rejected (see the module
        docstring); ``adapt_twist`` (bool): lower the twist noise on near-exact data (module
        docstring; False restores noise_twist at once). New values apply from the next message
        on (priors: to lines started or reset after the change).
        """
        pos = {'noise_h': noise_h, 'initial_depth': initial_depth, 'prior_chi': prior_chi,
               'id_timeout': id_timeout, 'max_gap': max_gap, 'converged_std': converged_std}
        nonneg = {'noise_twist': noise_twist, 'odom_hold': odom_hold, 'gate_nis': gate_nis,
                  'gate_angle': gate_angle}
        for name, v in pos.items():
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')
        for name, v in nonneg.items():
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {v}')
        if adapt_twist is not None and not isinstance(adapt_twist, (bool, np.bool_)):
            raise ValueError(f'adapt_twist must be a bool, got {adapt_twist!r}')
        for name, v in dict(pos, **nonneg).items():
            if v is not None:
                setattr(self, name, float(v))
        if adapt_twist is not None:
            self.adapt_twist = bool(adapt_twist)
            if not self.adapt_twist:
                self._adapt_reset()
        if prior_chi is not None:
            self._prior_chi_given = True
        elif not getattr(self, '_prior_chi_given', False):
            self.prior_chi = PRIOR_CHI_SCALE / self.initial_depth

    @property
    def n_lines(self):
        """Number of tracked lines."""
        return len(self._ids)

    @property
    def ids(self):
        """Ids of the tracked lines (array)."""
        return np.array(self._ids, np.int64)

    @property
    def Q(self):
        """Chart bases [h, b1, b2] of the tracked lines (N, 3, 3), columns."""
        return np.array([s[:9] for s in self._s]).reshape(-1, 3, 3).transpose(0, 2, 1)

    @property
    def c(self):
        """Chart coordinates of chi (N, 2)."""
        return np.array([s[9:11] for s in self._s]).reshape(-1, 2)

    @property
    def P(self):
        """Covariances of the chart coordinates (N, 4, 4): the diagonal blocks of C."""
        return self._C[_block_diagonal(self.n_lines)].reshape(-1, 4, 4)

    @property
    def t_last(self):
        """Stamp at which each line was last measured (N,)."""
        return np.array(self._t)

    @property
    def twist_scale(self):
        """Factor on noise_twist^2 in use: 1, or less on near-exact data (adapt_twist)."""
        return self._twist_scale if self.adapt_twist else 1.0

    @property
    def C(self):
        """Joint covariance of all lines' chart coordinates (4N, 4N), in row order."""
        return self._C.copy()

    def add_odom(self, t, v_base, w_base):
        """Buffer an odometry twist given in base_link; ValueError if rejected.

        Normals messages processed with a held pose (stamp past the newest odometry) that
        this sample covers are re-applied, from the state before the first of them, with the
        interpolated pose.
        """
        self.reckoner.add(t, v_base, w_base)
        if self._held is not None and self._held[1][0][0] <= self.reckoner.last:
            self._redo()

    def _snapshot(self):
        return ([list(x) for x in self._s], list(self._ids), list(self._t), list(self._valid),
                list(self._rej), self._C.copy(), self._tj, self._Tj, self._cusum,
                self._cusum_tw, self._twist_scale)

    def _redo(self):
        """Restore the state before the first held message and process the held ones again."""
        (S, ids, ts, valid, rej, C, self._tj, self._Tj, self._cusum, self._cusum_tw,
         self._twist_scale), msgs = self._held
        self._s, self._ids, self._t, self._valid, self._rej, self._C = S, ids, ts, valid, rej, C
        self._held = None
        n_resets = self.resets                   # counted when the messages came
        for t, idl, hl in msgs:
            T1 = self._pose_at(t)
            self._hold(t, idl, hl, T1)
            if self._held is None:
                self.redone += len(idl)
            self._process(t, idl, hl, T1)
        self.resets = n_resets

    def _pose_at(self, t):
        try:
            return self.reckoner.pose(t, self.odom_hold)
        except ValueError:
            return None

    def _hold(self, t, idl, hl, T1):
        """Keep a message processed with a held pose, to be re-applied (see add_odom)."""
        if self._held is None and T1 is not None and t > self.reckoner.last:
            self._held = (self._snapshot(), [])
        if self._held is not None:
            self._held[1].append((t, idl, hl))

    # ----------------------------------------------------------------------------------------
    def _prior_diag(self):
        v = self.noise_h ** 2
        w = self.prior_chi ** 2
        return (v, v, w, w)

    def _start(self, h):
        b1 = lk.basis_from(h, (1.0, 0.0, 0.0) if abs(h[0]) < 0.9 else (0.0, 1.0, 0.0))
        return lk.new_state(h, b1, 1.0 / self.initial_depth, 0.0, self._prior_diag())

    def _restart(self, s, h):
        """State restarted from normal h: chi kept (projected orthogonal to h), prior P."""
        if s[0] * h[0] + s[1] * h[1] + s[2] * h[2] < 0:
            h = (-h[0], -h[1], -h[2])
        c1, c2 = s[9], s[10]
        chi = [c1 * s[3 + i] + c2 * s[6 + i] for i in range(3)]
        k = chi[0] * h[0] + chi[1] * h[1] + chi[2] * h[2]
        chi = [chi[i] - k * h[i] for i in range(3)]
        try:
            b1 = lk.basis_from(h, tuple(s[3:6]))
        except ValueError:                       # pragma: no cover - basis_from always finds one
            return self._start(h)
        b2 = (h[1] * b1[2] - h[2] * b1[1], h[2] * b1[0] - h[0] * b1[2],
              h[0] * b1[1] - h[1] * b1[0])
        n = lk.new_state(h, b1, sum(a * b for a, b in zip(b1, chi)),
                         sum(a * b for a, b in zip(b2, chi)), self._prior_diag())
        return n if lk.finite(n) else self._start(h)

    def add_normals(self, t, ids, h):
        """Process a normals message (stamp t, ids (N,), unit h (N, 3) in the camera frame).

        Returns a dict with the estimates of this message's lines, in its order, in the
        camera frame at t: ``ids``, ``d``, ``l``, ``h``, ``chi`` (N, 3) (``h`` signed like
        the measured normal), ``cov`` (N, 4, 4) the covariance of the chart coordinates
        (alpha1, alpha2 in rad; gamma1, gamma2 in 1/m), ``std_max`` (N,) its largest
        standard deviation, ``info_eig`` (N, 4) the eigenvalues of the information matrix
        cov^-1 (ascending), ``sigma_l`` (N,) the std of the depth l (m, first order),
        ``innovation`` (N,) the angle (rad) between the measured and the predicted normal,
        ``nis`` (N,) the normalised innovation squared (chi-square with 2 dof when the model
        holds), ``new``, ``reset`` and ``rejected`` (by the gate) (N,) bool, and for the
        estimator's status the keys the observer bank also returns: ``sigma2`` (N, 2) the
        eigenvalues of Omega Omega^T at t, ``converged`` (std_max <= converged_std) and
        ``failed`` (always False: a failing line is restarted and flagged in ``reset``).
        Raises ValueError (state unchanged) for a stamp that is not newer than the previous
        message and for non-finite, non-unit or duplicate input.
        """
        t = check_stamp('normals stamp', t)
        ids = np.asarray(ids).reshape(-1)
        if ids.dtype.kind not in 'iu':
            raise ValueError('ids must be integers')
        h = np.asarray(h, float)
        if h.size != 3 * len(ids):
            raise ValueError(f'{len(ids)} ids but normals of shape {h.shape}')
        hl = h.reshape(-1, 3).tolist()
        idl = ids.tolist()
        if len(set(idl)) != len(idl):
            raise ValueError('duplicate ids in one normals message')
        for k, (x, y, z) in enumerate(hl):
            q = x * x + y * y + z * z          # NaN and Inf fail both tests
            if not abs(q - 1.0) <= 2e-3:
                if not math.isfinite(q):
                    raise ValueError('normals contains non-finite values (NaN or Inf)')
                if abs(math.sqrt(q) - 1.0) > 1e-3:
                    raise ValueError('normals must be unit vectors (|h| = 1 within 1e-3), got '
                                     f'norm {math.sqrt(q):.6g} for id {idl[k]}')
            q = 1.0 / math.sqrt(q)
            hl[k] = [x * q, y * q, z * q]
        if self.t_normals is not None and t <= self.t_normals:
            raise ValueError(f'normals stamp {t:.6f} not after the previous one '
                             f'{self.t_normals:.6f} (duplicate or out of order): dropped')
        self.t_normals = t
        T1 = self._pose_at(t)
        self._hold(t, idl, hl, T1)
        rows, new, reset, innovation, nis, rejected = self._process(t, idl, hl, T1)
        out = self.estimates(rows, hl)
        out.update(ids=ids.astype(np.uint32), innovation=np.array(innovation),
                   nis=np.array(nis), new=np.array(new, bool), reset=np.array(reset, bool),
                   rejected=np.array(rejected, bool),
                   converged=out['std_max'] <= self.converged_std,
                   failed=np.zeros(len(idl), bool), sigma2=self._sigma2(t, out['h']))
        return out

    def _sigma2(self, t, h):
        """Eigenvalues of Omega Omega^T (eq. omega) at stamp t, as the observer reports them.

        Closed form (kernels): (nu^T h)^2 and (nu^T h)^2 / h_k^2, h_k the largest |h_i|;
        zeros without odometry.
        """
        try:
            x = self.reckoner.twist_at(t, self.odom_hold)
        except ValueError:
            return np.zeros((len(h), 2))
        out = []
        for a, b, c in h.tolist():
            s = (x[0] * a + x[1] * b + x[2] * c) ** 2          # nu = -v: the square is the same
            out.append((s, s / max(a * a, b * b, c * c)))
        return np.array(out).reshape(-1, 2)

    def _process(self, t, idl, hl, T1):
        """Carry every line to the camera at t (pose T1 or None) and update the measured ones.

        Returns (rows, new, reset, innovation, nis, rejected), per measured line.
        """
        if self._t and t - min(self._t) > self.id_timeout:
            self._drop_unseen(t)
        self._propagate(t, T1)
        row_of = {i: r for r, i in enumerate(self._ids)}
        rows = [row_of.get(i, -1) for i in idl]
        new = [r < 0 for r in rows]
        reset = [False] * len(idl)
        for j, r in enumerate(rows):
            if new[j]:
                rows[j] = self._append(idl[j], self._start(hl[j]), t)
            elif not self._valid[r] or t - self._t[r] > self.max_gap:
                reset[j] = self._restart_row(r, hl[j])
            self._t[rows[j]] = t
        innovation, nis = [0.0] * len(idl), [0.0] * len(idl)
        rejected = [False] * len(idl)
        upd = []
        var_h = self.noise_h ** 2
        nis_used, nis_tw = [], []        # per updated normal: the near-exact tests (_adapt)
        for j, r in enumerate(rows):
            if new[j]:                   # a new line's prior is its normal
                continue
            res = lk.measure(self._s[r], hl[j])
            a, ra, rb = res
            k = 4 * r                    # S = H C_rr H^T + var_h I, H = a [e_1, -e_0]^T
            c00, c01, c11 = self._C[k, k], self._C[k, k + 1], self._C[k + 1, k + 1]
            s00, s01, s11 = a * a * c11 + var_h, -a * a * c01, a * a * c00 + var_h
            innovation[j] = math.atan2(math.hypot(ra, rb), a)
            det = s00 * s11 - s01 * s01
            nis[j] = (s11 * ra * ra - 2.0 * s01 * ra * rb + s00 * rb * rb) / det
            if (not reset[j] and self.gate_nis > 0 and nis[j] > self.gate_nis
                    and innovation[j] > self.gate_angle):
                rejected[j] = True       # an outlier: it would pull every correlated line
                self._rej[r] += 1
                if self._rej[r] >= GATE_RESTART:     # the track now follows another line
                    reset[j] = self._restart_row(r, hl[j])
                continue
            self._rej[r] = 0
            upd.append((r, res, hl[j]))
            nis_used.append(nis[j])
            if self.adapt_twist and not reset[j] and r in self._ptw:   # restarted: residual 0
                nis_tw.append(self._twist_nis(r, a, ra, rb))
        failed = bool(upd) and self._update(upd)
        if upd and not failed and self.adapt_twist:
            self._adapt(nis_used, nis_tw)
        if failed:                       # never NaN downstream: restart what was measured
            self._C[:] = 0.0
            self._valid = [False] * len(self._ids)
            for j, r in enumerate(rows):
                self._set_row(r, self._start(hl[j]))
                reset[j] = True
        return rows, new, reset, innovation, nis, rejected

    def _twist_nis(self, r, a, ra, rb):
        """Normalised square of one normal's residual (ra, rb) for the twist-part test.

        The residual against s I, s the mean variance per tangent axis of the h block of this
        message's twist noise H G Q G^T H^T at noise_twist itself. When the model's twist
        noise is right, the innovation covariance is at least that part of it, whatever the
        normals' noise: only residuals much smaller than the twist noise alone would make them
        say that it is too large.
        """
        v = 0.5 * a * a * self._ptw[r] / self._twist_scale    # H = a [e_1, -e_0]^T
        return (ra * ra + rb * rb) / v

    def _adapt(self, nis, nis_tw):
        """Lower the twist noise while the innovations say the odometry is near exact.

        Two CUSUM tests (Page 1954) of near-exact data, each on normalised squares (chi-square,
        2 dof, when the model holds) against the same scaled by EXACT_SCALE: ``nis``, the NIS
        of this update's normals against the model's S (the data are closer to the predictions
        than the model says), and ``nis_tw``, those of the twist-part test
        (:meth:`_twist_nis`: closer than the twist noise alone would allow, so it is the
        odometry that is better than stated, not the normals). The scale is lowered while both
        hold, held while only the first does, and 1 again at once when the first fails (the
        safe side). See the module docstring, 'Near-exact data'.
        """
        cap = 2.0 * EXACT_EVIDENCE
        self._cusum = min(max(self._cusum + _exact_llr(nis), 0.0), cap)
        self._cusum_tw = min(max(self._cusum_tw + _exact_llr(nis_tw), 0.0), cap)
        if self._cusum < EXACT_EVIDENCE:     # the model's noise: at once, the safe side
            self._twist_scale = 1.0
        elif self._cusum_tw >= EXACT_EVIDENCE:
            self._twist_scale = max(self._twist_scale * TWIST_STEP, TWIST_SCALE_MIN)

    def _append(self, i, state, t):
        r = len(self._ids)
        self._ids.append(i)
        self._s.append(state)
        self._t.append(t)
        self._valid.append(True)
        self._rej.append(0)
        C = np.zeros((4 * r + 4, 4 * r + 4))
        C[:4 * r, :4 * r] = self._C
        self._C = C
        self._set_row(r, state)
        return r

    def _restart_row(self, r, h):
        """Restart row r from normal h (counted in ``resets``); returns True (its reset flag)."""
        self._set_row(r, self._restart(self._s[r], h))
        self.resets += 1
        return True

    def _set_row(self, r, state):
        """Row r becomes ``state`` (chart and P), uncorrelated with the other rows."""
        self._s[r] = state
        self._valid[r] = True
        self._rej[r] = 0
        k = 4 * r
        self._C[k:k + 4, :] = 0.0
        self._C[:, k:k + 4] = 0.0
        self._C[k:k + 4, k:k + 4] = np.array(state[P0:]).reshape((4, 4))

    def _propagate(self, t, T1):
        """Carry the valid rows from the camera at _tj to the camera at t (joint covariance).

        One relative pose for all rows: its error (twist noise) is shared, so the rows'
        cross-covariances get G_i Q G_j^T. Rows that cannot be carried become invalid (they
        restart when measured again).
        """
        t0, T0 = self._tj, self._Tj
        self._tj, self._Tj = t, T1
        self._ptw = {}                   # per carried row: the h trace of its G Q G^T
        rows = [r for r, v in enumerate(self._valid) if v]
        if not rows:
            return
        if t0 is None or not self._interval_ok(t0, t, T1, T0):
            self._valid = [False] * len(self._ids)
            self._C[:] = 0.0
            return
        R, tt = relative(T0, T1)
        tau = _mtv(R, tt)
        rho = self.noise_twist * math.sqrt(self.twist_scale)       # scale: of the variance
        factors = self.reckoner.pose_noise_factors(t0, t, rho) if rho > 0 else []
        if self.n_lines == 1:            # one line: the kernel's marginal P is the joint one
            st = self._s[0]
            st[P0:] = self._C.ravel().tolist()
            j = lk.propagate(st, R, tau, factors)
            if j is None:
                self._valid[0] = False
                self._C[:] = 0.0
            else:
                self._C = np.array(st[P0:]).reshape((4, 4))
                if self.adapt_twist:
                    self._keep_ptw(0, factors, j[1])
            return
        N = self.n_lines
        nf = len(factors)
        Fl = [0.0] * (16 * N)            # F_r of each row, flat: one conversion to numpy
        Gl = [0.0] * (4 * nf * N)        # G_r m_j of each row and factor, flat
        # a row not carried keeps zeros: F_r = 0 (and G_r = 0) clears it
        for r in rows:
            j = lk.propagate(self._s[r], R, tau, factors, marginal=False)
            if j is None:
                self._valid[r] = False
                continue
            (f0, f1, f2, f3), gs = j
            if self.adapt_twist:         # only the near-exact test reads it
                self._keep_ptw(r, factors, gs)
            Fl[16 * r:16 * r + 16] = (*f0, *f1, *f2, *f3)
            Gl[4 * nf * r:4 * nf * (r + 1)] = [x for g in gs for x in g]
        F = np.zeros((4 * N, 4 * N))
        F[_block_diagonal(N)] = np.array(Fl).reshape((N, 4, 4))
        C = F @ self._C @ F.T
        if factors:
            G = np.array(Gl).reshape((N, nf, 4)).transpose(0, 2, 1).reshape(4 * N, nf)
            C += (G * [v for v, _ in factors]) @ G.T
        self._C = C

    def _keep_ptw(self, r, factors, gs):
        """Keep the h trace of row r's twist noise in this message, if any (see _twist_nis)."""
        p = _h_trace(factors, gs)
        if p > 0.0:
            self._ptw[r] = p

    def _update(self, upd):
        """Joint Kalman update of all rows with the measured normals upd [(row, measure, h)].

        Returns True if the update is not finite (then nothing is applied).
        """
        m = len(upd)
        var_h = self.noise_h ** 2
        if self.n_lines == 1:            # the scalar kernel (the same formulas)
            s = self._s[0][:P0] + self._C.ravel().tolist()
            lk.update(s, upd[0][2], var_h)
            if not lk.finite(s):
                return True
            self._s[0] = s
            self._C[:] = np.array(s[P0:]).reshape((4, 4))
            return False
        sel, coef, res = [], [], []      # H = coef e_sel^T: rows a e_{4r+1}, -a e_{4r}
        for row, (a, ra, rb), _ in upd:
            sel += (4 * row + 1, 4 * row)
            coef += (a, -a)
            res += (ra, rb)
        sel, coef, r = np.array(sel), np.array(coef), np.array(res)
        W = self._C[:, sel] * coef                      # C H^T
        S = W[sel] * coef[:, None]
        S.flat[::2 * m + 1] += var_h
        try:
            K = np.linalg.solve(S, W.T).T
        except np.linalg.LinAlgError:
            return True
        delta = K @ r
        C = self._C - K @ W.T
        if not math.isfinite(delta.sum() + C.sum()):
            return True
        self._C = 0.5 * (C + C.T)
        dl = delta.reshape(-1, 4).tolist()
        for k, v in enumerate(self._valid):
            if v:
                lk.retract(self._s[k], dl[k])
        return False

    def _interval_ok(self, t0, t1, T1, T0):
        return (T0 is not None and T1 is not None and t1 - t0 <= self.max_gap
                and self.reckoner.max_hole(t0, t1) <= self.max_gap)

    def estimates(self, rows=None, h_ref=None):
        """Estimates of rows (default all) in their camera frame at their last stamp.

        Keys as :meth:`add_normals` (without the per-message ones); ``h_ref`` (N, 3) signs h
        (and chi with it: the same line). Scalar code but for one batched eigvalsh.
        """
        rows = list(range(self.n_lines)) if rows is None else list(rows)
        href = None if h_ref is None else np.asarray(h_ref, float).reshape(-1, 3).tolist()
        P = self.P[rows]                                        # the marginal covariances
        pc = P[:, 2:, 2:].reshape(-1, 4).tolist()               # their c block, per row
        flat = []
        chi_min = lm.CHI_MIN
        for k, r in enumerate(rows):
            s = self._s[r]
            c1, c2 = s[9], s[10]
            h0, h1, h2 = s[0], s[1], s[2]
            x = c1 * s[3] + c2 * s[6]
            y = c1 * s[4] + c2 * s[7]
            z = c1 * s[5] + c2 * s[8]
            if href is not None:
                a = href[k]
                if h0 * a[0] + h1 * a[1] + h2 * a[2] < 0:
                    h0, h1, h2, x, y, z = -h0, -h1, -h2, -x, -y, -z
            nc = math.sqrt(x * x + y * y + z * z)
            if nc < chi_min:             # a line at infinity: reported at 1 / CHI_MIN
                sg = chi_min if h0 * s[0] + h1 * s[1] + h2 * s[2] >= 0 else -chi_min
                x, y, z, nc = sg * s[3], sg * s[4], sg * s[5], chi_min
            p22, p23, _, p33 = pc[k]
            cn = max(math.hypot(c1, c2), chi_min)
            u1, u2 = c1 / cn, c2 / cn
            var = u1 * u1 * p22 + 2.0 * u1 * u2 * p23 + u2 * u2 * p33
            l = 1.0 / nc
            flat.append((x * l, y * l, z * l, l, h0, h1, h2, x, y, z,
                         l * l * math.sqrt(var if var > 0 else 0.0)))
        A = np.array(flat).reshape(-1, 11)
        ev = np.linalg.eigvalsh(P)
        np.maximum(ev, 1e-300, out=ev)
        return {'d': A[:, 0:3], 'l': A[:, 3], 'h': A[:, 4:7], 'chi': A[:, 7:10], 'cov': P,
                'std_max': np.sqrt(ev[:, -1]), 'info_eig': 1.0 / ev[:, ::-1],
                'sigma_l': A[:, 10]}

    def _drop_unseen(self, t):
        keep = [t - tl <= self.id_timeout for tl in self._t]
        for name in ('_ids', '_s', '_t', '_valid', '_rej'):
            setattr(self, name, [x for x, k in zip(getattr(self, name), keep) if k])
        idx = np.flatnonzero(np.repeat(keep, 4))
        self._C = self._C[np.ix_(idx, idx)]


def nees(Q, c, P, d_true, l_true, h_true):
    """Normalised estimation error squared of chart estimates against the true lines.

    (Q, c, P) as kept by :class:`LineFilter` (..., batch); the truth in the same camera frame
    as binormalized coordinates. Returns e^T P^-1 e with e = local(estimate, truth), (...,).
    """
    Qt, ct = lm.from_line(d_true, l_true, h_true)
    e = lm.local(Q, c, Qt, ct)
    return np.einsum('...i,...i->...', e, np.linalg.solve(P, e[..., None])[..., 0])
