"""Nonlinear observer for the structure of 3D lines, eq. (obs_z), with N lines at once.

State per line: the estimate h_hat of the measured normal h and the two kept coordinates
chi_hat_ab of chi = d / l (the coordinate at the largest |h_k| is eliminated, eq. chiz):

    h_hat_dot  = omega x h + Omega^T chi_hat_ab + H (h - h_hat)
    chi_hat_ab_dot = f_u(h, chi_hat_ab, nu, omega) + alpha Omega (h - h_hat)

with Omega from eq. (omega) and H = V diag(2 sqrt(alpha) sigma_1, 2 sqrt(alpha) sigma_2, 1) V^T
from the SVD Omega = U S V^T (Sec. II-B). Lines are independent given the twist, so the stacked
system (m = 3N, p = 2N) is block diagonal and is integrated as a batch.

Integration between two measurements (t0, h0, twist0) and (t1, h1, twist1): RK4 sub-steps no
longer than ``max_substep``, with h interpolated on the sphere (normalised linear
interpolation) and the twist interpolated linearly at each stage time, so that the
continuous-time observer sees inputs that change inside the interval rather than being held.
H is evaluated at the sub-step boundaries, the midpoint stages use the start's (a gain).

Switching: when another coordinate of h becomes larger than the eliminated one by a relative
margin ``hysteresis``, the state is remapped (chi = E(h) chi_ab is kept) so that the estimate
is continuous.

Two implementations of the same scheme: numpy over the stacked lines (the reference, and the
path of large batches such as the Monte Carlo runs) and, for a bank of at most
:data:`kernels.MAX_LINES` lines, the scalar kernels of :mod:`.kernels` on Python floats
(numpy's call overhead dominates at this size). A bank chooses its path when its size changes
(:meth:`LineObserver.reset`, :meth:`~LineObserver.add_lines`, :meth:`~LineObserver.drop`);
test/test_kernels.py checks that both agree.

Users change and read the bank through its methods (add or drop lines, update all or some of
them, read the estimates), never through its arrays.
"""

import math
from typing import NamedTuple

import numpy as np

from . import dynamics as dyn
from . import kernels
from .floats import as_floats
from .geometry import check_finite, check_unit, skew

#: Default floor for the gains c_i, so that H stays positive definite when Omega loses rank.
H_MIN = 1.0
#: Default bound on |chi| = 1 / l (1/m): estimates of lines nearer than 5 cm are clamped, which
#: keeps the quadratic term of eq. (chidyn) from blowing up on inconsistent data.
CHI_MAX = 20.0
#: Lower bound on |chi| (1/m): depth estimates beyond 1 km are clamped, keeping d defined.
CHI_MIN = 1e-3


def gain_matrix(Om, alpha, h_min=H_MIN):
    """H = V diag(max(2 sqrt(alpha) sigma_i, h_min), 1) V^T from the SVD of Omega (..., 2, 3).

    The paper's c_i = 2 sqrt(alpha) sigma_i gives critical damping (Sec. II-B); the floor keeps
    H positive definite when nu^T h = 0 and Omega vanishes.
    """
    _, S, Vt = np.linalg.svd(Om, full_matrices=True)
    a = np.sqrt(alpha)[..., None] if np.ndim(alpha) else math.sqrt(alpha)
    c = np.concatenate([np.maximum(2.0 * a * S, h_min),
                        np.ones(S.shape[:-1] + (1,))], axis=-1)
    return (np.swapaxes(Vt, -1, -2) * c[..., None, :]) @ Vt


def _scalar_inputs(h0, h1, twist0, twist1, dt, n):
    """Return the inputs of :meth:`LineObserver.update` as floats, or None if not valid.

    Checks what update checks (unit normals, finite twists and dt > 0, sizes); anything
    unexpected returns None so that the numpy path raises its error.
    """
    try:
        if not (dt > 0 and math.isfinite(dt)):
            return None
        h0, h1 = as_floats(h0), as_floats(h1)
        if len(h0) != n or len(h1) != n:
            return None
        for x, y, z in h0 + h1:        # also refuses anything but n 3-vectors
            if not abs(x * x + y * y + z * z - 1.0) <= 1e-6:
                return None
        (nu0, om0), (nu1, om1) = twist0, twist1
        f = as_floats
        nu0, om0, nu1, om1 = f(nu0), f(om0), f(nu1), f(om1)
        flat = nu0 + om0 + nu1 + om1
        per_line = flat[0].__class__ is list
        if per_line:
            if not len(nu0) == len(om0) == len(nu1) == len(om1) == n:
                return None
            flat = [v for x, y, z in flat for v in (x, y, z)]
        elif not len(nu0) == len(om0) == len(nu1) == len(om1) == 3:
            return None
        # the sum of magnitudes is finite iff every entry is (barring overflow -> numpy)
        if not math.isfinite(sum(map(abs, flat))):
            return None
    except (TypeError, ValueError, AttributeError):
        return None
    return h0, h1, (nu0, om0), (nu1, om1), float(dt), per_line


def _nlerp(a, b, s):
    x = (1.0 - s) * a + s * b
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _field(k, alpha, h_min, h, nu, omega, H=None):
    """Observer vector field f(h_hat, chi_ab) of lines with eliminated indices k (eq. obs_z).

    Everything that depends only on the inputs is computed once. With chi = E chi_ab,
    eq. (chidyn) restricted to the kept rows is f_u = A chi_ab - chi_ab (b^T chi_ab) with
    A = S [omega]x E (S selects the kept rows) and b = E^T [h]x nu = -([h]x E)^T nu,
    since nu^T (chi x h) = chi^T (h x nu): the same function as :func:`dynamics.f_u`.
    Omega h = 0, so alpha Omega (h - h_hat) = -alpha Omega h_hat. ``H``: the gain to use
    (default: computed from this Omega).
    """
    rows = np.arange(len(k))
    sel = dyn.OTHERS[k]
    E = dyn._EYE32[k]                                            # (N, 3, 2), a copy
    E[rows, k, :] = -h[rows[:, None], sel] / h[rows, k][:, None]   # eq. (chiz)
    Sh = skew(h)
    hxE = Sh @ E                                                 # [h]x E
    OmT = np.sum(nu * h, -1)[:, None, None] * hxE                # Omega^T, eq. (omega)
    Om = np.swapaxes(OmT, -1, -2)
    if H is None:
        H = gain_matrix(Om, alpha, h_min)
    A = (skew(omega) @ E)[rows[:, None], sel]                    # (N, 2, 2)
    b = -(np.swapaxes(hxE, -1, -2) @ np.asarray(nu)[..., None])[..., 0]
    c_h = (H @ h[..., None] - Sh @ np.asarray(omega)[..., None])[..., 0]  # f_m + H h
    aOm = (alpha[:, None, None] if np.ndim(alpha) else alpha) * Om

    def f(h_hat, chi_ab):
        x = chi_ab[..., None]
        hh = h_hat[..., None]
        dh = c_h + (OmT @ x - H @ hh)[..., 0]
        dchi = (A @ x - aOm @ hh)[..., 0] - chi_ab * np.sum(b * chi_ab, -1, keepdims=True)
        return dh, dchi
    f.H = H
    return f


def _chi_norm(chi_ab, h, k):
    """|chi| with chi_k = -(h_a chi_a + h_b chi_b) / h_k (eq. chiz), shape (N, 1)."""
    rows = np.arange(len(k))
    h_ab = h[rows[:, None], dyn.OTHERS[k]]
    h_k = h[rows, k]
    zero = h_k == 0.0               # infinite there, as kernels.chi_norm (no 0/0 NaN)
    chi_k = np.sum(h_ab * chi_ab, -1) / np.where(zero, 1.0, h_k)
    return np.where(zero, np.inf, np.sqrt(np.sum(chi_ab ** 2, -1) + chi_k ** 2))[:, None]


def _clamp(chi_ab, h, k, chi_max):
    """Scale chi_ab so that CHI_MIN <= |chi| <= chi_max (depth in [1/chi_max, 1 km])."""
    nrm = _chi_norm(chi_ab, h, k)
    tiny = nrm[..., 0] < 1e-12
    if np.any(tiny):      # no direction left: restart it along the first kept axis
        chi_ab = np.where(tiny[..., None], [CHI_MIN, 0.0], chi_ab)
        nrm = _chi_norm(chi_ab, h, k)
    return chi_ab * np.clip(nrm, CHI_MIN, chi_max) / nrm


def _switch(chi_ab, k, h, hysteresis):
    """Change the eliminated coordinates k with hysteresis, keeping chi continuous (in place)."""
    a = np.abs(h)
    best = np.argmax(a, -1)
    if np.array_equal(best, k):
        return
    cur = np.take_along_axis(a, k[:, None], -1)[:, 0]
    swap = (best != k) & (a[np.arange(len(best)), best] > (1 + hysteresis) * cur)
    if np.any(swap):
        chi = dyn.expand_chi(chi_ab[swap], h[swap], k[swap])
        k[swap] = best[swap]
        chi_ab[swap] = dyn.reduce_chi(chi, best[swap])


def _check_alpha(alpha, n=None):
    """Return the observer gain alpha as a float; ValueError unless finite and > 0.

    ``n``: a sequence of n gains (one per line) is also accepted and returned as an array.
    """
    if n is not None and np.ndim(alpha):
        a = np.asarray(alpha, float).reshape(-1)
        if a.shape != (n,) or not np.all(np.isfinite(a) & (a > 0)):
            raise ValueError(f'alpha must be finite and > 0, a number or {n} of them')
        return a
    alpha = float(alpha)
    if not (math.isfinite(alpha) and alpha > 0):
        raise ValueError(f'alpha must be finite and > 0, got {alpha}')
    return alpha


class Estimates(NamedTuple):
    """Estimates of some lines of a bank, see :meth:`LineObserver.estimates` (arrays)."""

    d: np.ndarray            #: (N, 3) unit directions
    l: np.ndarray            #: (N,) depths, clamped to [1 / chi_max, 1 / CHI_MIN]
    h: np.ndarray            #: (N, 3) h_hat normalised
    chi: np.ndarray          #: (N, 3) full chi
    k: np.ndarray            #: (N,) eliminated coordinates
    failed: np.ndarray       #: (N,) bool: the last update blew up and kept the state
    sigma2: np.ndarray       #: (N, 2) eigenvalues of Omega Omega^T at nu (None without nu)


class LineObserver:
    """Observer bank for N lines; arrays are (N, ...)."""

    def __init__(self, alpha=2000.0, max_substep=0.005, hysteresis=0.1, h_min=H_MIN,
                 chi_max=CHI_MAX):
        """Create an empty bank; gains as in eq. (obs_z)."""
        self.set_gains(alpha, max_substep, hysteresis, h_min)
        if not chi_max > 0:
            raise ValueError(f'chi_max must be > 0, got {chi_max}')
        self.chi_max = float(chi_max)
        self._use_kernels = True
        self.h_hat = np.zeros((0, 3))
        self.chi_ab = np.zeros((0, 2))
        self.k = np.zeros(0, dtype=np.intp)
        #: lines whose last update went non-finite and kept their previous state
        self.failed = np.zeros(0, dtype=bool)
        self._memo = []           # per line, the kernels' field at the end of its last interval
        self._resized()

    @property
    def use_kernels(self):
        """Use the scalar kernels while the bank is small (False: always numpy, the reference)."""
        return self._use_kernels

    @use_kernels.setter
    def use_kernels(self, on):
        self._use_kernels = bool(on)
        self._resized()

    def _resized(self):
        """Choose the path for the bank's size: the one place where numpy or scalar is decided."""
        self._scalar = self._use_kernels and 0 < len(self.k) <= kernels.MAX_LINES

    def set_gains(self, alpha, max_substep=None, hysteresis=None, h_min=None):
        """Change the observer gains; ValueError if out of range."""
        self.alpha = _check_alpha(alpha)
        if max_substep is not None:
            if not np.isfinite(max_substep) or max_substep <= 0:
                raise ValueError(f'max_substep must be > 0, got {max_substep}')
            self.max_substep = float(max_substep)
        if hysteresis is not None:
            if not 0 <= hysteresis < 1:
                raise ValueError(f'hysteresis must be in [0, 1), got {hysteresis}')
            self.hysteresis = float(hysteresis)
        if h_min is not None:
            if not h_min > 0:
                raise ValueError(f'h_min must be > 0, got {h_min}')
            self.h_min = float(h_min)

    @property
    def n_lines(self):
        """Number of lines in the bank."""
        return len(self.k)

    def _initial(self, h, chi):
        """(h, k, chi_ab) of new lines: see :meth:`reset`."""
        h = check_unit('h', h, tol=1e-6).reshape(-1, 3)
        chi = check_finite('initial chi', chi).reshape(-1, 3)
        if len(chi) != len(h):
            raise ValueError('h and chi must have the same number of lines')
        chi = chi - h * np.sum(chi * h, -1, keepdims=True)
        k = dyn.eliminated_index(h)
        return h, k, _clamp(dyn.reduce_chi(chi, k), h, k, self.chi_max)

    def reset(self, h, chi):
        """Start the estimates from measured normals h (N, 3) and initial guesses chi (N, 3).

        h_hat(0) = h (it is measured); chi is projected onto the plane chi^T h = 0 before the
        coordinate at the largest |h_k| is dropped. The bank holds these N lines only.
        """
        h, self.k, self.chi_ab = self._initial(h, chi)
        self.h_hat = h.copy()
        self.failed = np.zeros(len(h), dtype=bool)
        self._memo = [None] * len(h)
        self._resized()

    def add_lines(self, h, chi):
        """Append lines (h (M, 3), initial chi (M, 3)) to the bank, started as by :meth:`reset`."""
        h, k, chi_ab = self._initial(h, chi)
        self.h_hat = np.concatenate([self.h_hat, h])
        self.chi_ab = np.concatenate([self.chi_ab, chi_ab])
        self.k = np.concatenate([self.k, k])
        self.failed = np.concatenate([self.failed, np.zeros(len(h), dtype=bool)])
        self._memo += [None] * len(h)
        self._resized()

    def restart(self, rows, h, chi):
        """Start the lines at ``rows`` again from normals h (M, 3) and guesses chi (M, 3).

        As :meth:`reset` does for the whole bank; the other lines are untouched.
        """
        rows = np.asarray(rows, np.intp).reshape(-1)
        h, k, chi_ab = self._initial(h, chi)
        if len(h) != len(rows):
            raise ValueError(f'{len(rows)} rows but {len(h)} normals')
        self.h_hat[rows], self.chi_ab[rows], self.k[rows] = h, chi_ab, k
        self.failed[rows] = False
        for r in rows.tolist():
            self._memo[r] = None

    def drop(self, indices):
        """Remove the lines at ``indices`` (row numbers) from the bank; the others keep order."""
        keep = np.ones(self.n_lines, bool)
        keep[np.asarray(indices, np.intp)] = False
        self.h_hat, self.chi_ab, self.k = self.h_hat[keep], self.chi_ab[keep], self.k[keep]
        self.failed = self.failed[keep]
        self._memo = [m for m, kept in zip(self._memo, keep.tolist()) if kept]
        self._resized()

    def snapshot(self, rows):
        """Copy of the state of the rows (index list), for :meth:`restore`."""
        rows = list(rows)
        return (self.h_hat[rows].copy(), self.chi_ab[rows].copy(), self.k[rows].copy(),
                self.failed[rows].copy(), [self._memo[r] for r in rows])

    def restore(self, rows, snap):
        """Put back the state of the rows saved by :meth:`snapshot` (the same rows)."""
        rows = list(rows)
        h, c, k, f, memo = snap
        self.h_hat[rows], self.chi_ab[rows], self.k[rows], self.failed[rows] = h, c, k, f
        for r, m in zip(rows, memo):
            self._memo[r] = m

    def rhs(self, h, nu, omega, H=None):
        """Return the observer vector field f(h_hat, chi_ab) of the bank for fixed inputs.

        See :func:`_field` (eq. obs_z); ``H``: the gain to use (default: from this Omega).
        """
        return _field(self.k, self.alpha, self.h_min, h, nu, omega, H)

    def update(self, h0, h1, twist0, twist1, dt, rows=None, alpha=None):
        """Propagate the estimates over a measurement interval of length dt > 0.

        h0, h1: measured normals (N, 3) at the interval's ends (the previous and the new
        measurement); twist0, twist1: (nu, omega) pairs in the paper's convention (see
        :func:`dynamics.paper_twist`) at the ends, each (3,) or (N, 3). ``rows``: the distinct
        row numbers of the N lines to propagate, in the order of h0 and h1 (default: the
        whole bank, N = :attr:`n_lines`); the others are left as they are. ``alpha``: the gain
        of this interval (default: the bank's), or one gain per line (N,).

        A bank that uses the scalar kernels (:mod:`.kernels`, the same scheme on Python
        floats) sends anything they do not accept, bad input included, to this numpy path,
        which also raises the errors. ValueError if every line diverged; the state is then
        left unchanged.
        """
        if rows is not None:
            rows = np.asarray(rows, np.intp).reshape(-1)
        n = self.n_lines if rows is None else len(rows)
        alpha = self.alpha if alpha is None else _check_alpha(alpha, n)
        if np.ndim(alpha) and len(alpha) and np.all(alpha == alpha[0]):
            alpha = float(alpha[0])
        if self._scalar:
            args = _scalar_inputs(h0, h1, twist0, twist1, dt, n)
            if args is not None:
                return self._update_scalar(
                    rows, alpha.tolist() if np.ndim(alpha) else alpha, *args)
        h0 = check_unit('h0', h0, tol=1e-6).reshape(-1, 3)
        h1 = check_unit('h1', h1, tol=1e-6).reshape(-1, 3)
        if len(h0) != n or len(h1) != n:
            raise ValueError(f'expected {n} normals, got {len(h0)} and {len(h1)}')
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f'time step must be finite and > 0, got {dt}')
        nu0, om0 = (check_finite('twist0', x) for x in twist0)
        nu1, om1 = (check_finite('twist1', x) for x in twist1)
        if rows is None:
            hh, cc, k = self.h_hat, self.chi_ab, self.k
        else:
            hh, cc, k = self.h_hat[rows], self.chi_ab[rows], self.k[rows]
        hh, cc, failed, h1 = self._integrate(hh, cc, k, h0, h1, nu0, om0, nu1, om1, dt, alpha)
        _switch(cc, k, h1, self.hysteresis)           # k: the bank's own array or a copy
        if rows is None:
            self.h_hat, self.chi_ab, self.failed = hh, cc, failed
        else:
            self.h_hat[rows], self.chi_ab[rows], self.k[rows] = hh, cc, k
            self.failed[rows] = failed

    def _integrate(self, hh0, cc0, k, h0, h1, nu0, om0, nu1, om1, dt, alpha):
        """RK4 over one interval on numpy for lines in state (hh0, cc0, k); see :meth:`update`.

        Returns (h_hat, chi_ab, failed, h1 with the sign of h0), new arrays.
        """
        # keep the sign of h continuous across the interval (h and -h are the same plane)
        h1 = np.where(np.sum(h0 * h1, -1, keepdims=True) < 0, -h1, h1)
        n_sub = kernels.n_substeps(
            dt, self.max_substep, float(np.max(alpha)),
            max(np.abs(nu0).max(), np.abs(nu1).max()),
            max(np.abs(om0).max(), np.abs(om1).max()),
            float(np.max(_chi_norm(cc0, h1, k), initial=0.0)))
        tau = dt / n_sub
        h_min, chi_max = self.h_min, self.chi_max

        def inputs(s):
            return _nlerp(h0, h1, s), (1 - s) * nu0 + s * nu1, (1 - s) * om0 + s * om1

        hh, cc = hh0, cc0
        with np.errstate(over='ignore', invalid='ignore'):
            f1 = _field(k, alpha, h_min, *inputs(0.0))
            for i in range(n_sub):
                s0, s1 = i / n_sub, (i + 1) / n_sub
                sm = 0.5 * (s0 + s1)
                # the field at the end of a sub-step is the next one's start: built once, with
                # its own H; H is a gain, held from the start over the sub-step's midpoint
                f0 = f1
                fm = _field(k, alpha, h_min, *inputs(sm), H=f0.H)
                f1 = _field(k, alpha, h_min, *inputs(s1))
                k1h, k1c = f0(hh, cc)
                k2h, k2c = fm(hh + 0.5 * tau * k1h, cc + 0.5 * tau * k1c)
                k3h, k3c = fm(hh + 0.5 * tau * k2h, cc + 0.5 * tau * k2c)
                k4h, k4c = f1(hh + tau * k3h, cc + tau * k3c)
                hh = hh + tau / 6.0 * (k1h + 2 * k2h + 2 * k3h + k4h)
                cc = cc + tau / 6.0 * (k1c + 2 * k2c + 2 * k3c + k4c)
                # h_hat tracks a unit vector: far from it, the step has blown up
                ok = (np.all(np.isfinite(cc), -1)
                      & (np.sum((hh - inputs(s1)[0]) ** 2, -1) < 1.0))
                # a line whose integration blew up keeps its previous state (and is reported)
                hh = np.where(ok[:, None], hh, hh0)
                cc = _clamp(np.where(ok[:, None], cc, cc0), inputs(s1)[0], k, chi_max)
                failed = ~ok
        if len(k) and np.all(failed):
            raise ValueError('observer diverged to non-finite values on every line; state '
                             'left unchanged (time step too large for the gains?)')
        return hh, cc, failed, h1

    def _update_scalar(self, rows, alpha, h0, h1, tw0, tw1, dt, per_line):
        """Run the body of :meth:`update` through :func:`kernels.observer_update`."""
        if rows is None:
            hh, cc, k0, memo = self.h_hat, self.chi_ab, self.k, self._memo
        else:
            rl = rows.tolist()
            hh, cc, k0 = self.h_hat[rows], self.chi_ab[rows], self.k[rows]
            memo = [self._memo[r] for r in rl]
        hh, cc, k0 = hh.tolist(), cc.tolist(), k0.tolist()
        h_hat, chi_ab, k, failed, memo = kernels.observer_update(
            hh, cc, list(k0), h0, h1, tw0, tw1, dt, per_line, alpha, self.max_substep,
            self.hysteresis, self.h_min, CHI_MIN, self.chi_max, memo)
        if rows is None:
            self.h_hat = np.array(h_hat)
            self.chi_ab = np.array(chi_ab)
            if k != k0:
                self.k = np.array(k, dtype=np.intp)
            self.failed = np.array(failed)
            self._memo = memo
        else:
            self.h_hat[rows] = h_hat
            self.chi_ab[rows] = chi_ab
            if k != k0:
                self.k[rows] = k
            self.failed[rows] = failed
            for r, m in zip(rl, memo):
                self._memo[r] = m

    def _switch(self, h):
        """Change the bank's eliminated coordinates with hysteresis, keeping chi continuous."""
        _switch(self.chi_ab, self.k, h, self.hysteresis)

    def _state(self, rows):
        """(h_hat, chi_ab, k, failed) of the rows (None: all lines); k and failed copied."""
        if rows is None:
            return self.h_hat, self.chi_ab, self.k.copy(), self.failed.copy()
        return self.h_hat[rows], self.chi_ab[rows], self.k[rows], self.failed[rows]

    def chi(self, rows=None):
        """Full chi estimate (N, 3) of the rows (default: all), expanded with h_hat."""
        if rows is None:
            hh, cc, k = self.h_hat, self.chi_ab, self.k
        else:
            hh, cc, k = self.h_hat[rows], self.chi_ab[rows], self.k[rows]
        if self._scalar:
            return np.array(kernels.chi_lines(hh.tolist(), k.tolist(), cc.tolist()))
        h = hh / np.linalg.norm(hh, axis=-1, keepdims=True)
        return dyn.expand_chi(cc, h, k)

    def estimate(self, rows=None):
        """Return the binormalized estimate per line: d = chi / |chi|, l = 1 / |chi|, h."""
        return self.estimates(rows)[:3]

    def estimates(self, rows=None, nu=None):
        """Return the :class:`Estimates` of the rows (default: all lines), in that order.

        d = chi / |chi|, l = 1 / |chi| (clamped like the state), h = h_hat / |h_hat|, chi
        expanded with h_hat. ``nu``: a twist (paper convention, 3 floats) at which to give
        sigma2, the eigenvalues [(nu^T h)^2, (nu^T h)^2 / h_k^2] of Omega Omega^T per line
        (eq. omega; closed form in :mod:`.law`) with the estimated h.
        """
        hh, cc, k, failed = self._state(rows)
        lo, hi = 1.0 / self.chi_max, 1.0 / CHI_MIN
        sigma2 = None
        if self._scalar:
            kl = k.tolist()
            d, l, h, chi = kernels.estimate_lines(hh.tolist(), kl, cc.tolist())
            if nu is not None:
                sigma2 = np.array(kernels.eigenvalues(nu, h, kl)).reshape(-1, 2)
            return Estimates(np.array(d).reshape(-1, 3),
                             np.minimum(np.maximum(np.array(l), lo), hi),
                             np.array(h).reshape(-1, 3), np.array(chi).reshape(-1, 3), k,
                             failed, sigma2)
        h = hh / np.linalg.norm(hh, axis=-1, keepdims=True)
        chi = dyn.expand_chi(cc, h, k)
        d, l = dyn.line_from_chi(chi)
        if nu is not None:
            s2 = np.sum(np.asarray(nu, float) * h, -1) ** 2
            hk = np.take_along_axis(h, k[:, None], -1)[:, 0]
            sigma2 = np.stack([s2, s2 / hk ** 2], -1)
        # the clamp acts with the measured h; expanded with h_hat the depth may differ slightly
        return Estimates(d, np.clip(l, lo, hi), h, chi, k, failed, sigma2)
