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

VARIANTS = ('bounded', 'paper')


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

    def __init__(self, actuation=None, k1=1.0, k2=1.0, sigma_des=(0.1, 0.2),
                 variant='bounded', nu_max=1.0, nu_dot_max=5.0, rcond=1e-6, feedforward=True):
        """Create the law; see the module docstring for the meaning of each gain."""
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
        self._choose_path()

    def command(self, h, chi_hat, k=None):
        """Evaluate the law at the current velocity state.

        h: measured normals (..., N, 3); chi_hat: estimated chi (..., N, 3); k: eliminated
        indices (default argmax |h|). Returns a dict with ``nu``, ``omega`` (paper convention),
        ``u`` (actuation: u_lin then u_ang), ``u_lin_dot``, ``sigma2`` (mean eigenvalues),
        ``J`` (mean J_nu) and ``h_dot`` (predicted with chi_hat).

        One camera's few lines (h (N, 3), N <= :data:`kernels.MAX_LINES`) go through
        :func:`kernels.law_command`, the same law on Python floats; batches, and any input it
        does not accept, take numpy.
        """
        if self._scalar:
            out = self._command_scalar(h, chi_hat, k)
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
        e = self.k1 * (self.sigma_des - sigma2) - self.feedforward * drift
        N = np.eye(J.shape[-1]) - Jp @ J
        s = 1.0 if self.variant == 'paper' else -1.0
        u_dot = (Jp @ e[..., None] + s * self.k2 * (N @ u))[..., 0]
        if np.isfinite(self.nu_max):
            u_dot = self._respect_speed_limit(u_lin, u_dot, J, e)
        nrm = np.linalg.norm(u_dot, axis=-1, keepdims=True)
        u_dot = u_dot * np.minimum(1.0, self.nu_dot_max / np.maximum(nrm, 1e-300))
        return {'nu': nu, 'omega': omega, 'u': np.concatenate([u_lin, u_ang], -1),
                'u_lin_dot': u_dot, 'sigma2': sigma2, 'J': J, 'h_dot': h_dot}

    def _command_scalar(self, h, chi_hat, k):
        """:meth:`command` through the scalar kernel, or None if the input is not for it."""
        try:
            hl, cl = as_floats(h), as_floats(chi_hat)
        except (TypeError, ValueError):
            return None
        n = len(hl)
        if not 0 < n <= kernels.MAX_LINES or len(cl) != n:
            return None
        try:       # n unit 3-vectors and n finite 3-vectors, else the numpy path raises
            for (x, y, z), (a, b, c) in zip(hl, cl):
                if not (abs(x * x + y * y + z * z - 1.0) <= 1e-6 and math.isfinite(a + b + c)):
                    return None
        except (TypeError, ValueError):
            return None
        ks = None if k is None else np.broadcast_to(np.asarray(k, np.intp), (n,)).tolist()
        u = self.u_lin.tolist()
        n_lin, n_ang = len(u), self._n_ang
        nu, om, u_ang, ud, sigma2, J, h_dot = kernels.law_command(
            hl, cl, ks, u + [0.0] * (3 - n_lin), *self._pad, self.k1, self.k2,
            self._sigma_des, self._sign, self.feedforward, self.nu_max, self.nu_dot_max,
            self.rcond, 1e-12)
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
        """Integrate the velocity state one step (explicit Euler), with |u_lin| <= nu_max."""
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
