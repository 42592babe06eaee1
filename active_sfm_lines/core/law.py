"""Active control: regulate the eigenvalues of Omega Omega^T with the camera's linear velocity.

Eigenvalues (derived here, verified numerically in test/test_control.py): with E the
elimination matrix of eq. (chiz), Omega Omega^T = (nu^T h)^2 E^T [h]x^T [h]x E
= (nu^T h)^2 E^T E because E^T h = 0, and E^T E = I + g g^T / h_k^2 with g = (h_a, h_b), so

    sigma_1^2 = (nu^T h)^2,   sigma_2^2 = (nu^T h)^2 / h_k^2.

Their Jacobian w.r.t. nu (eq. dsigma, J_nu,i = v_i^T d(Omega Omega^T)/d nu v_i) is

    J_nu = 2 (nu^T h) [1, 1 / h_k^2]^T h^T,

of rank 1 for one line: only the component of nu along h changes the eigenvalues, and their
ratio sigma_2^2 / sigma_1^2 = 1 / h_k^2 is fixed by the geometry. Both targets are reachable
only when sigma_des,2^2 / sigma_des,1^2 = 1 / h_k^2 (h_k^2 = 0.5 for the paper's [0.1, 0.2]);
otherwise the law converges to the least-squares point of the reachable curve, returned by
:func:`best_reachable`.

Control law, eq. (control_law), with a 3x3 projector (the paper prints I_2):

    nu_dot = k1 J^+ (sigma_des^2 - sigma^2) + s k2 (I - J^+ J) nu

``variant='paper'`` uses s = +1 as printed: the component of nu in the null space of J grows
like exp(k2 t), so |nu| is *not* constant, contrary to the paper's remark. The default
``variant='bounded'`` uses s = -1: that component decays, nu tends to the minimum-norm velocity
that reaches the best reachable eigenvalues, and |nu| is also saturated at ``nu_max``.
J^+ is a rank-revealing pseudo-inverse (relative cutoff ``rcond``): numpy's default cutoff
would invert the round-off singular value of the rank-1 J and explode.

Several lines (Sec. IV-C): sigma^2 and J are the means over the lines.

Angular velocity: chosen to keep h_dot as small as possible given nu, in least squares over
all lines with the estimated chi. For one line in 6 dof this is the paper's
omega = (nu^T h) chi_hat exactly (chi_hat is orthogonal to h).

Actuation: :class:`SixDof` controls nu and omega directly (the paper's simulation).
:class:`Planar` restricts the camera twist to the 3 dof (vx, vy, wz) of an omnidirectional base
through the extrinsic: (vx, vy) follow the eigenvalue law through J_u = J_nu dnu/du, wz is the
least-squares h_dot hold (it cannot cancel h_dot in general, so h drifts and the observer may
switch its eliminated coordinate).
"""

from dataclasses import dataclass

import math

import numpy as np

from . import dynamics as dyn
from . import kernels
from .extrinsic import Extrinsic
from .floats import as_floats
from .geometry import check_finite, check_unit, skew

VARIANTS = ('bounded', 'paper', 'passive', 'information')


def pinv(A, rcond=1e-6, atol=1e-12):
    """Rank-revealing Moore-Penrose pseudo-inverse for stacks of matrices (..., m, n).

    Singular values below max(rcond * sigma_max, atol) are treated as zero, so that the
    round-off singular value of a rank-deficient J (one line: rank 1) is not inverted.
    """
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    cut = np.maximum(rcond * S[..., :1], atol)
    Sinv = np.where(S > cut, 1.0 / np.where(S > cut, S, 1.0), 0.0)
    return np.einsum('...ji,...j,...kj->...ik', Vt, Sinv, U)


def _h_k(h, k):
    return np.take_along_axis(h, np.asarray(k, np.intp)[..., None], -1)[..., 0]


def eigenvalues(nu, h, k, hk=None):
    """Eigenvalues [sigma_1^2, sigma_2^2] (ascending) of Omega Omega^T, closed form.

    ``hk``: h_k, if already at hand (the same for the three functions below).
    """
    hk = _h_k(h, k) if hk is None else hk
    s2 = np.sum(nu * h, -1) ** 2
    return np.stack([s2, s2 / hk ** 2], -1)


def eigen_jacobian(nu, h, k, hk=None):
    """J_nu (..., 2, 3) of eq. (dsigma): d sigma_i^2 / d nu = 2 (nu^T h) c_i h^T."""
    hk = _h_k(h, k) if hk is None else hk
    s = 2.0 * np.sum(nu * h, -1)[..., None, None]
    return s * np.stack([h, h / hk[..., None] ** 2], -2)


def eigen_jacobian_h(nu, h, k, hk=None):
    """J_s (..., 2, 3): derivative of [sigma_1^2, sigma_2^2] w.r.t. h at fixed nu.

    sigma_1^2 = (nu^T h)^2 and sigma_2^2 = (nu^T h)^2 / h_k^2 give
    d sigma_1^2 / dh = 2 (nu^T h) nu^T and
    d sigma_2^2 / dh = 2 (nu^T h) nu^T / h_k^2 - 2 (nu^T h)^2 / h_k^3 e_k^T.
    """
    hk = (_h_k(h, k) if hk is None else hk)[..., None]
    s = np.sum(nu * h, -1)[..., None]
    ek = np.arange(3) == np.asarray(k)[..., None]
    row1 = 2 * s * nu + 0 * h
    return np.stack([row1, row1 / hk ** 2 - 2 * s ** 2 / hk ** 3 * ek], -2)


def best_reachable(sigma_des, h_k):
    """Least-squares reachable eigenvalues of one line for targets sigma_des^2.

    The reachable set is {(s, s / h_k^2), s >= 0}; the closest point to sigma_des^2 has
    s* = (t1 + t2 / h_k^2) / (1 + 1 / h_k^4).
    """
    t1, t2 = sigma_des
    r = 1.0 / np.asarray(h_k, float) ** 2
    s = (t1 + t2 * r) / (1.0 + r ** 2)
    return np.stack([s, s * r], -1)


def hold_matrices(h, chi_hat, P, Q, S):
    """Return h_dot of every line as linear in the actuation: B_lin u_lin + B_ang u_ang.

    h_dot_i = omega x h_i + (nu^T h_i)(h_i x chi_i) (eq. hdyn with d / l = chi), with
    nu = P u_lin + Q u_ang and omega = S u_ang, so B_lin = (h_i x chi_i) h_i^T P and
    B_ang = -[h_i]x S + (h_i x chi_i) h_i^T Q.
    """
    hx = np.cross(h, chi_hat)[..., :, None]
    return hx * (h @ P)[..., None, :], -skew(h) @ S + hx * (h @ Q)[..., None, :]


#: Exponent p of the soft minimum over the lines (power mean M_-p) of the information law.
INFO_POWER = 8.0
#: Information (m^2/s, the unit of int (nu^T h)^2 dt) added to every line's before weighting,
#: so that lines that have seen nothing yet share the weight equally.
INFO_FLOOR = 0.1
#: Information (m^2/s) of the least-known line (soft minimum) from which on the information law
#: weighs the lines equally and holds their mean rate at sigma_des[0] (least speed), for good.
#: 1.0 rather than the former 0.3: with noise, the earlier hand-over left the estimator's gain
#: schedule short of excitation (docs/information_law.md, "When to hold").
INFO_TARGET = 1.0
#: Time constant (s) of the information law's approach to the maximiser, below the
#: acceleration bound (the approach is at nu_dot_max until within nu_dot_max * INFO_TAU).
INFO_TAU = 0.05


def info_objective(info, power=INFO_POWER, floor=INFO_FLOOR):
    """Soft minimum of the lines' information: the power mean (mean (lam_i + floor)^-p)^(-1/p).

    ``info`` (..., N): the smallest eigenvalue lam_i of each line's information matrix. Tends
    to min_i lam_i + floor as p grows; homogeneous of degree 1 in (lam + floor).
    """
    x = np.asarray(info, float) + floor
    return np.mean(x ** -power, -1) ** (-1.0 / power)


def info_weights(info, power=INFO_POWER, floor=INFO_FLOOR):
    """Return (w, s): d info_objective / d lam_i = s w_i with the w_i summing to one.

    w_i is proportional to (lam_i + floor)^-(p + 1): the least-known line weighs most.
    """
    x = np.asarray(info, float) + floor
    if np.any(~np.isfinite(x)) or np.any(x <= 0):
        raise ValueError('line information must be finite and >= 0')
    m = x.min(-1, keepdims=True)
    r = (m / x) ** (power + 1.0)                     # in (0, 1]: no overflow
    w = r / r.sum(-1, keepdims=True)
    phi = info_objective(info, power, floor)
    # d phi / d lam_i = phi^(p+1) x_i^-(p+1) / N
    s = phi ** (power + 1.0) * np.sum(x ** -(power + 1.0), -1) / x.shape[-1]
    return w, s


def info_rate_matrix(A, h, w):
    """M (..., n, n) with sum_i w_i (nu^T h_i)^2 = u^T M u for nu = A u: M = A^T G A.

    G = sum_i w_i h_i h_i^T. One line: the rate-1 closed form M = (A^T h)(A^T h)^T w.
    """
    g = h @ A                                           # (..., N, n): d(nu^T h_i) / d u
    return np.einsum('...i,...ij,...ik->...jk', w, g, g)


def info_gradient(u, A, h, info, power=INFO_POWER, floor=INFO_FLOOR):
    """Gradient w.r.t. u of the rate of change of :func:`info_objective` under nu = A u.

    The smallest eigenvalue lam_i of a line's information matrix on the plane orthogonal to
    h_i grows at d lam_i / dt = v_i^T (nu^T h_i)^2 (I - h_i h_i^T) v_i = (nu^T h_i)^2 for
    any unit eigenvector v_i orthogonal to h_i (the rank-1 structure: the instantaneous
    information is isotropic on that plane), so d phi / dt = s sum_i w_i (nu^T h_i)^2
    = s u^T M u and its gradient is 2 s M u (docs/information_law.md).
    """
    w, s = info_weights(info, power, floor)
    M = info_rate_matrix(A, h, w)
    return 2.0 * s[..., None] * (M @ np.asarray(u, float)[..., None])[..., 0]


def info_maximiser(M, u, nu_max, g=None):
    """Maximiser of u^T M u on |u| <= nu_max: nu_max times the top eigenvector e of M.

    ``g`` (..., n): for one line, M = g g^T is of rank 1 and e = g / |g| in closed form
    (else numpy's eigh). The sign of e is the one nearer to the current u (both give the
    same rate); a top eigenvalue that is not simple (gap <= 1e-9 max |M|: M = 0, isotropic)
    keeps the direction of u. ``nu_max`` may be an array (...,) of speeds.
    """
    nu_max = np.asarray(nu_max, float)[..., None]
    if g is not None:
        gn = np.linalg.norm(g, axis=-1, keepdims=True)
        e = g / np.maximum(gn, 1e-300)
        gap = gn[..., 0] ** 2
    else:
        ev, V = np.linalg.eigh(M)
        e = V[..., :, -1]
        gap = ev[..., -1] - ev[..., -2]
    un = np.linalg.norm(u, axis=-1, keepdims=True)
    flat = gap <= 1e-9 * np.maximum(np.abs(M).max((-1, -2)), 1e-300)
    keep = (flat & (un[..., 0] > 0))[..., None]
    e = np.where(keep, u / np.maximum(un, 1e-300), e)
    sgn = np.where(np.sum(e * u, -1, keepdims=True) < 0, -1.0, 1.0)
    return nu_max * sgn * e


class LineInformation:
    """Information about each line's chi accumulated along the motion (the observer's).

    Y (..., N, 3, 3) is the integrated Omega Omega^T of the lines written in chi (the paper's
    coordinates chi_ab stretch one direction by 1 / h_k): with h_dot = omega x h +
    (nu^T h) [h]x chi, unit noise on h_dot gives the information rate (nu^T h)^2 (I - h h^T),
    isotropic on the plane orthogonal to h, whose eigenvalue is sigma_1^2. Between two steps
    Y is carried with the linearised eq. (chidyn) at chi_hat, chi' = Phi chi, Phi = I + dt F,
    F = [omega]x - (chi^T b) I - chi b^T, b = h x nu: Y <- Phi^-T Y Phi^-1. A line's level is
    the smallest eigenvalue of Y on the plane orthogonal to its current h.
    """

    def __init__(self, shape=()):
        """Create zero information for lines of batch shape ``shape`` (..., N)."""
        self.Y = np.zeros(tuple(np.atleast_1d(shape)) + (3, 3))

    def update(self, h, chi, nu, omega, dt):
        """Carry Y over dt with (nu, omega) (..., 3) (paper convention) and add its excitation."""
        h = np.asarray(h, float)
        chi = np.asarray(chi, float)
        nu = np.asarray(nu, float)[..., None, :]
        omega = np.asarray(omega, float)[..., None, :]
        b = np.cross(h, nu)
        F = skew(np.broadcast_to(omega, h.shape)) - np.sum(chi * b, -1)[..., None, None] * \
            np.eye(3) - chi[..., :, None] * b[..., None, :]
        Pinv = np.linalg.inv(np.eye(3) + dt * F)
        p = np.sum(nu * h, -1)[..., None, None]
        self.Y = (np.swapaxes(Pinv, -1, -2) @ self.Y @ Pinv
                  + dt * p ** 2 * (np.eye(3) - h[..., :, None] * h[..., None, :]))
        self.Y = 0.5 * (self.Y + np.swapaxes(self.Y, -1, -2))
        return self

    def smallest(self, h):
        """Smallest eigenvalue of each line's Y on the plane orthogonal to h (..., N)."""
        return plane_min_eigenvalue(self.Y, h)


def plane_basis(h):
    """Two unit vectors (..., 3, 2) spanning the plane orthogonal to unit h."""
    h = np.asarray(h, float)
    a = np.where((np.abs(h[..., 0]) < 0.9)[..., None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    b1 = a - h * np.sum(a * h, -1, keepdims=True)
    b1 /= np.linalg.norm(b1, axis=-1, keepdims=True)
    return np.stack([b1, np.cross(h, b1)], -1)


def plane_min_eigenvalue(Y, h):
    """Smallest eigenvalue of B^T Y B (B: :func:`plane_basis` of h), closed form for 2x2."""
    B = plane_basis(h)
    Z = np.swapaxes(B, -1, -2) @ Y @ B
    a, b, c = Z[..., 0, 0], Z[..., 0, 1], Z[..., 1, 1]
    return 0.5 * (a + c) - np.hypot(0.5 * (a - c), b)


@dataclass
class SixDof:
    """Full 6-dof camera (the paper's simulation): u_lin = nu, u_ang = omega."""

    n_lin = 3

    def maps(self):
        """Return (P, Q, S): nu = P u_lin + Q u_ang, omega = S u_ang."""
        return np.eye(3), np.zeros((3, 3)), np.eye(3)


@dataclass
class Planar:
    """Omnidirectional base: u_lin = (vx, vy), u_ang = wz, camera twist via the extrinsic."""

    extrinsic: Extrinsic = None
    n_lin = 2

    def __post_init__(self):
        if self.extrinsic is None:
            self.extrinsic = Extrinsic()

    def maps(self):
        """Return (P, Q, S) in the paper's convention: nu = P u_lin + Q wz, omega = S wz."""
        v, w = self.extrinsic.planar_camera_twist(np.eye(3))   # rows: camera twist per u_j
        nu, om = dyn.paper_twist(v, w)
        return nu[:2].T, nu[2:].T, om[2:].T


class ActiveLaw:
    """Eigenvalue regulation, eq. (control_law), for one or several lines.

    The law integrates its own velocity state ``u_lin`` (nu in 6 dof, (vx, vy) on the base).
    """

    #: variant -> the scalar kernel's mode
    _MODES = {'bounded': 0, 'paper': 0, 'passive': 1, 'information': 2}

    def __init__(self, actuation=None, k1=1.0, k2=1.0, sigma_des=(0.1, 0.2),
                 variant='bounded', nu_max=1.0, nu_dot_max=5.0, rcond=1e-6, feedforward=True,
                 info_power=INFO_POWER, info_floor=INFO_FLOOR, info_target=INFO_TARGET,
                 info_tau=INFO_TAU):
        """Create the law; see the module docstring for the meaning of each gain."""
        for name, v in (('info_power', info_power), ('info_floor', info_floor),
                        ('info_tau', info_tau)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')
        if not info_target > 0:
            raise ValueError(f'info_target must be > 0 (inf allowed), got {info_target}')
        self.info_power, self.info_floor = float(info_power), float(info_floor)
        self.info_tau, self.info_target = float(info_tau), float(info_target)
        self.actuation = actuation if actuation is not None else SixDof()
        self.P, self.Q, self.S = self.actuation.maps()
        # the scalar kernel's copies: P, Q, S padded to 3x3 with zero columns
        self._pad = tuple(tuple(np.pad(M, ((0, 0), (0, 3 - M.shape[1]))).ravel().tolist())
                          for M in (self.P, self.Q, self.S))
        self._n_ang = self.S.shape[1]
        self._use_kernels = True
        self._scalar = False
        self.set_gains(k1=k1, k2=k2, sigma_des=sigma_des, variant=variant, nu_max=nu_max,
                       nu_dot_max=nu_dot_max, rcond=rcond)
        self.feedforward = float(bool(feedforward))

    def set_gains(self, **kw):
        """Change gains at run time; ValueError (and no change) if any value is out of range."""
        names = ('k1', 'k2', 'sigma_des', 'variant', 'nu_max', 'nu_dot_max', 'rcond')
        new = {k: getattr(self, k) for k in names if hasattr(self, k)}
        new.update(kw)
        for g in ('k1', 'k2'):
            if not (np.isfinite(new[g]) and new[g] > 0):
                raise ValueError(f'{g} must be finite and > 0, got {new[g]}')
        sd = np.asarray(new['sigma_des'], float)
        if sd.shape != (2,) or not np.all(np.isfinite(sd)) or np.any(sd <= 0) or sd[0] > sd[1]:
            raise ValueError(f'sigma_des must be two positive values, ascending, got {sd}')
        if new['variant'] not in VARIANTS:
            raise ValueError(f'variant must be one of {VARIANTS}, got {new["variant"]!r}')
        for g in ('nu_max', 'nu_dot_max'):
            if not new[g] > 0:
                raise ValueError(f'{g} must be > 0 (inf allowed), got {new[g]}')
        if new['variant'] == 'information' and not np.isfinite(new['nu_max']):
            raise ValueError("the 'information' variant needs a finite nu_max (its target speed)")
        if not 0 < new['rcond'] < 1:
            raise ValueError(f'rcond must be in (0, 1), got {new["rcond"]}')
        new['sigma_des'] = sd
        for k, v in new.items():
            setattr(self, k, v)
        # plain-float copies for the scalar kernel
        self._sigma_des = sd.tolist()
        self._sign = 1.0 if self.variant == 'paper' else -1.0
        for g in ('k1', 'k2', 'nu_max', 'nu_dot_max', 'rcond'):
            setattr(self, g, float(getattr(self, g)))

    @property
    def use_kernels(self):
        """Use the scalar kernel for one camera (False: always numpy, the reference)."""
        return self._use_kernels

    @use_kernels.setter
    def use_kernels(self, on):
        self._use_kernels = bool(on)
        self._choose_path()

    def _choose_path(self):
        """Choose numpy or scalar: the one place where it is decided (at :meth:`reset`).

        Scalar for one camera (a velocity state u_lin (n_lin,), not a batch) whose actuation
        maps fit the kernel's 3x3 padding; the lines come with each :meth:`command`, so only
        their number (at most :data:`kernels.MAX_LINES`) is checked there.
        """
        u = getattr(self, 'u_lin', None)
        self._scalar = (self._use_kernels and u is not None and u.ndim == 1
                        and max(self.P.shape[1], self.S.shape[1]) <= 3)

    def reset(self, u_lin):
        """Set the velocity state (nu (3,) in 6 dof, (vx, vy) on the base); batch allowed."""
        u = check_finite('initial velocity', u_lin)
        if u.shape[-1] != self.actuation.n_lin:
            raise ValueError(f'initial velocity must have {self.actuation.n_lin} components')
        self.u_lin = u.copy()
        # information variant: latched once the least-known line had info_target (advance)
        self._known = self._known_next = (np.zeros(u.shape[:-1], bool) if u.ndim > 1
                                          else False)
        self._choose_path()

    def command(self, h, chi_hat, k=None, info=None):
        """Evaluate the law at the current velocity state.

        h: measured normals (..., N, 3); chi_hat: estimated chi (..., N, 3); k: eliminated
        indices (default argmax |h|). Returns a dict with ``nu``, ``omega`` (paper convention),
        ``u`` (actuation: u_lin then u_ang), ``u_lin_dot``, ``sigma2`` (mean eigenvalues),
        ``J`` (mean J_nu) and ``h_dot`` (predicted with chi_hat). ``info`` (..., N): the
        smallest eigenvalue of each line's information matrix, used by the ``information``
        variant only (None: zeros, every line weighs the same).

        One camera's few lines (h (N, 3), N <= :data:`kernels.MAX_LINES`) go through
        :func:`kernels.law_command`, the same law on Python floats; batches, and any input it
        does not accept, take numpy.
        """
        if self._scalar:
            out = self._command_scalar(h, chi_hat, k, info)
            if out is not None:
                return out
        h = check_unit('h', h, tol=1e-6)
        chi_hat = check_finite('chi_hat', chi_hat)
        if h.ndim < 2 or chi_hat.shape != h.shape:
            raise ValueError('h and chi_hat must both be (..., N, 3)')
        k = dyn.eliminated_index(h) if k is None else np.asarray(k, np.intp)
        u_lin = self.u_lin
        u = u_lin[..., None]
        P, Q, S = self.P, self.Q, self.S
        # u_ang = C u_lin minimises sum |h_dot_i|^2 (least squares hold of the normals)
        B_lin, B_ang = hold_matrices(h, chi_hat, P, Q, S)
        Bt = np.swapaxes(B_ang, -1, -2)
        C = -pinv((Bt @ B_ang).sum(-3), self.rcond) @ (Bt @ B_lin).sum(-3)  # (.., n_ang, n_lin)
        A = P + Q @ C                                          # nu = A u_lin
        nu = (A @ u)[..., 0]
        u_ang = (C @ u)[..., 0]
        omega = u_ang @ S.T
        nu_n = nu[..., None, :]
        hk = _h_k(h, k)
        sigma2 = eigenvalues(nu_n, h, k, hk).mean(-2)
        J = eigen_jacobian(nu_n, h, k, hk).mean(-3) @ A      # eigenvalues vs u_lin
        Jp = pinv(J, self.rcond)
        # drift of the eigenvalues through h_dot (J_s s_dot of eq. dsigma), compensated when
        # the actuation cannot hold h (planar base); zero in 6 dof with an exact hold
        h_dot = (B_lin @ u[..., None, :, :] + B_ang @ u_ang[..., None, :, None])[..., 0]
        drift = (eigen_jacobian_h(nu_n, h, k, hk) @ h_dot[..., None])[..., 0].mean(-2)
        if self.variant == 'passive':
            u_dot = np.zeros_like(u_lin)
        elif self.variant == 'information':
            info = np.zeros(h.shape[:-1]) if info is None else check_finite('info', info)
            if info.shape != h.shape[:-1] or np.any(info < 0):
                raise ValueError(f'info must be >= 0 of shape {h.shape[:-1]}, got {info!r}')
            # once the least-known line knows enough, the speed is held down (latched)
            known = self._known | (info_objective(info, self.info_power, self.info_floor)
                                   >= self.info_target)
            self._known_next = known
            u_dot = self._information_step(u_lin, A, h, info, known)
        else:
            u_dot = self._eigen_step(u_lin, u, J, Jp, sigma2, drift,
                                     1.0 if self.variant == 'paper' else -1.0)
        nrm = np.linalg.norm(u_dot, axis=-1, keepdims=True)
        u_dot = u_dot * np.minimum(1.0, self.nu_dot_max / np.maximum(nrm, 1e-300))
        return {'nu': nu, 'omega': omega, 'u': np.concatenate([u_lin, u_ang], -1),
                'u_lin_dot': u_dot, 'sigma2': sigma2, 'J': J, 'h_dot': h_dot}

    def _command_scalar(self, h, chi_hat, k, info=None):
        """:meth:`command` through the scalar kernel, or None if the input is not for it."""
        try:
            hl, cl = as_floats(h), as_floats(chi_hat)
        except (TypeError, ValueError):
            return None
        n = len(hl)
        if not 0 < n <= kernels.MAX_LINES or len(cl) != n:
            return None
        mode = self._MODES[self.variant]
        if mode == 2:
            try:
                il = [0.0] * n if info is None else as_floats(info)
                if (len(il) != n or not all(type(v) is float and math.isfinite(v) and v >= 0
                                            for v in il)):
                    return None
            except (TypeError, ValueError):
                return None
        else:
            il = None
        try:       # n unit 3-vectors and n finite 3-vectors, else the numpy path raises
            for (x, y, z), (a, b, c) in zip(hl, cl):
                if not (abs(x * x + y * y + z * z - 1.0) <= 1e-6 and math.isfinite(a + b + c)):
                    return None
        except (TypeError, ValueError):
            return None
        ks = None if k is None else np.broadcast_to(np.asarray(k, np.intp), (n,)).tolist()
        u = self.u_lin.tolist()
        n_lin, n_ang = len(u), self._n_ang
        nu, om, u_ang, ud, sigma2, J, h_dot, known = kernels.law_command(
            hl, cl, ks, u + [0.0] * (3 - n_lin), *self._pad, self.k1, self.k2,
            self._sigma_des, self._sign, self.feedforward, self.nu_max, self.nu_dot_max,
            self.rcond, 1e-12, mode, il,
            (n_lin, self.info_power, self.info_floor, self.info_target, self.info_tau,
             bool(self._known)))
        if mode == 2:
            self._known_next = known
        # one array, cut into the outputs (views that do not overlap)
        flat = [*nu, *om, *u, *u_ang[:n_ang], *ud[:n_lin], *sigma2, *J[0][:n_lin],
                *J[1][:n_lin]]
        for hd in h_dot:
            flat += hd
        a = np.array(flat)
        i = 6 + n_lin + n_ang
        j = i + n_lin + 2
        return {'nu': a[0:3], 'omega': a[3:6], 'u': a[6:i], 'u_lin_dot': a[i:i + n_lin],
                'sigma2': a[i + n_lin:j], 'J': a[j:j + 2 * n_lin].reshape(2, n_lin),
                'h_dot': a[j + 2 * n_lin:].reshape(n, 3)}

    def _eigen_step(self, u_lin, u, J, Jp, sigma2, drift, s):
        """u_dot of eq. (control_law), null-space sign s (+1 as printed, -1 bounded)."""
        e = self.k1 * (self.sigma_des - sigma2) - self.feedforward * drift
        N = np.eye(J.shape[-1]) - Jp @ J
        u_dot = (Jp @ e[..., None] + s * self.k2 * (N @ u))[..., 0]
        if np.isfinite(self.nu_max):
            u_dot = self._respect_speed_limit(u_lin, u_dot, J, e)
        return u_dot

    def _information_step(self, u, A, h, info, known):
        """u_dot of the information law (numpy): toward the maximiser of the weighted rate.

        Weights from ``info`` (checked by the caller), M = A^T G A, direction e = e_top(M)
        (:func:`info_maximiser`; one line: e = A^T h / |A^T h|) with the sign nearer to u,
        target u* = speed e: speed nu_max; where ``known``, equal weights (the lines' mean
        rate) and the least speed that keeps the mean rate e^T M e speed^2 at sigma_des[0]
        (at most nu_max). u_dot = (u* - u) /
        info_tau, projected on the tangent plane of the sphere |u| = nu_max when at the speed
        bound and aiming at it (the direction then turns at constant speed), and limited to
        nu_dot_max by the caller.
        """
        w, _ = info_weights(info, self.info_power, self.info_floor)
        if np.any(known):
            # every line knows enough: no line is favoured any more
            w = np.where(np.asarray(known)[..., None], 1.0 / w.shape[-1], w)
        M = info_rate_matrix(A, h, w)
        g = (h @ A)[..., 0, :] if h.shape[-2] == 1 else None     # one line: rank 1
        e = info_maximiser(M, u, 1.0, g)
        speed = np.full(u.shape[:-1], self.nu_max)
        if np.any(known):
            r = np.einsum('...i,...ij,...j->...', e, M, e)
            hold = np.sqrt(self.sigma_des[0] / np.maximum(r, 1e-300))
            speed = np.where(known, np.minimum(self.nu_max, hold), speed)
        d = speed[..., None] * e - u
        nrm = np.linalg.norm(u, axis=-1, keepdims=True)
        at_limit = (nrm >= (1 - 1e-6) * self.nu_max) & (speed[..., None] >= self.nu_max)
        ut = u / np.maximum(nrm, 1e-300)
        d = np.where(at_limit, d - ut * np.sum(ut * d, -1, keepdims=True), d)
        return d / self.info_tau

    def informative_direction(self, h):
        """Return the unit u_lin maximising the mean sigma_1^2 = mean (nu^T h_i)^2 per speed.

        The top eigenvector of mean_i A^T h_i h_i^T A (A = d nu / d u_lin, with wz held at 0);
        the law is singular at rest (J = 0 when nu = 0), so a start needs a direction.
        Sign: the first non-zero component positive, for repeatability.
        """
        h = check_unit('h', h, tol=1e-6).reshape(-1, 3)
        g = h @ self.P                                   # (N, n_lin): d (nu^T h_i) / d u
        _, V = np.linalg.eigh(g.T @ g / len(h))
        v = V[:, -1]
        return v * np.sign(v[np.argmax(np.abs(v) > 1e-9)])

    def _respect_speed_limit(self, u, u_dot, J, e):
        """At |u| = nu_max, solve the regulation on the sphere's tangent plane instead.

        Saturating the Gauss-Newton step afterwards would keep only its tangential part,
        which need not reduce |sigma_des^2 - sigma^2| and can drive the eigenvalues away;
        restricting the least-squares problem to the tangent directions T keeps it a descent
        step within the speed limit.
        """
        nrm = np.linalg.norm(u, axis=-1, keepdims=True)
        at_limit = (nrm[..., 0] >= (1 - 1e-6) * self.nu_max) & (np.sum(u * u_dot, -1) > 0)
        if not np.any(at_limit):
            return u_dot
        w = u / np.maximum(nrm, 1e-300)
        T = np.eye(u.shape[-1]) - w[..., :, None] * w[..., None, :]
        JT = J @ T
        tang = np.einsum('...ij,...jk,...k->...i', T, pinv(JT, self.rcond), e)
        return np.where(at_limit[..., None], tang, u_dot)

    def advance(self, u_lin_dot, dt):
        """Integrate the velocity state one step (explicit Euler), with |u_lin| <= nu_max.

        Also commits the information variant's hand-over decided by the last command.
        """
        self._known = self._known_next
        if self._scalar:                                               # one camera: floats
            d = as_floats(u_lin_dot)
            u = self.u_lin.tolist()
            if len(d) != len(u) or d and type(d[0]) is not float:
                raise ValueError(f'u_lin_dot must have {len(u)} components')
            u = [a + dt * b for a, b in zip(u, d)]
            nrm = math.hypot(*u)
            if nrm > self.nu_max:
                s = self.nu_max / nrm
                u = [v * s for v in u]
            self.u_lin = np.array(u)
            return self.u_lin
        u = self.u_lin + dt * u_lin_dot
        nrm = np.linalg.norm(u, axis=-1, keepdims=True)
        self.u_lin = u * np.minimum(1.0, self.nu_max / np.maximum(nrm, 1e-300))
        return self.u_lin
