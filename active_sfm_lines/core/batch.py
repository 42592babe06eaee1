"""Batch reference: all of a bag's normals fitted at once, per line, on dead-reckoned poses.

Each line's 4 dof (the chart of :mod:`line_model`, in the camera frame of its first sighting)
minimise

    F = sum_k rho(|r_k|^2 / sigma^2),   r_k = residual(h_k, h predicted at camera pose T_k),

with the same measurement model as :class:`line_filter.LineFilter` (:func:`line_model.
view_residual`, sign-invariant tangent residual of the interpretation plane's normal) and the
camera poses T_k dead-reckoned from the same interpolated odometry
(:class:`dead_reckoning.DeadReckoner`), taken as exact. rho is the identity (least squares),
Huber or Cauchy with scale ``loss_scale`` sigma (iteratively reweighted). Levenberg-Marquardt
from the better of two starts: the linear triangulation of the interpretation planes and the
filter's own prior (first normal, ``initial_depth``).

The covariance is the Gauss-Newton one, sigma^2 (J^T W J)^-1 at the optimum: measurement noise
only. The poses' own drift (twist noise) is not in it, and it is not in the fit either --
every view has the same weight however far its pose has drifted -- so with twist noise the
batch is the least-squares fit on the dead-reckoned poses, not the optimum of the full
problem; it is the reference of issue 11.
"""

from dataclasses import dataclass

import numpy as np

from . import line_model as lm
from .dead_reckoning import ODOM_HOLD, DeadReckoner, as_arrays, relative
from .extrinsic import Extrinsic
from .geometry import check_finite

LOSSES = ('l2', 'huber', 'cauchy')


def _loss(s, loss, k2):
    """rho(s) and its derivative (the IRLS weight) for squared normalised residuals s."""
    if loss == 'l2':
        return s, np.ones_like(s)
    if loss == 'huber':
        r = np.sqrt(s)
        big = s > k2
        k = np.sqrt(k2)
        return (np.where(big, 2.0 * k * r - k2, s),
                np.where(big, k / np.maximum(r, 1e-300), 1.0))
    if loss == 'cauchy':
        return k2 * np.log1p(s / k2), 1.0 / (1.0 + s / k2)
    raise ValueError(f'loss must be one of {LOSSES}, got {loss!r}')


def linear_line(R, t, h):
    """Linear triangulation of a line from its interpretation planes; (Q, c) or None.

    Plane k: normal nu = R_k h_k through the camera centre t_k, offset delta = -nu^T t_k; a
    line (n, d) lies in it iff nu x n - delta d = 0 and nu^T d = 0 (4 rows, rank 2). The
    smallest right singular vector of the stacked rows, made Plücker-consistent (n^T d = 0).
    None if the views do not determine a line (no translation: n vanishes).
    """
    nu = np.einsum('kij,kj->ki', R, h)
    delta = -np.sum(nu * t, -1)
    K = len(nu)
    A = np.zeros((K, 4, 6))
    A[:, :3, :3] = lm._skew(nu)
    A[:, :3, 3:] = -delta[:, None, None] * np.eye(3)
    A[:, 3, 3:] = nu
    A = A.reshape(-1, 6)
    _, s, Vt = np.linalg.svd(A.T @ A)
    x = Vt[-1]
    n, d = x[:3], x[3:]
    if not (np.linalg.norm(n) > 1e-9 and np.linalg.norm(d) > 1e-9) or s[-2] <= 0:
        return None
    for _ in range(5):
        e = n @ d
        n, d = n - 0.5 * e / (d @ d) * d, d - 0.5 * e / (n @ n) * n
    nn = np.linalg.norm(n)
    if not (nn > 1e-9 and np.all(np.isfinite(x))):
        return None
    h0 = n / nn
    chi = d / nn
    if np.linalg.norm(chi) < 1e-9:
        return None
    Q = lm.tangent_basis(h0, chi)
    return Q, np.array([np.linalg.norm(chi), 0.0])


@dataclass
class LineFit:
    """Result of :func:`fit_line`: the line in the fixed frame and its uncertainty."""

    Q: np.ndarray               # (3, 3) chart basis in the fixed frame
    c: np.ndarray               # (2,)
    cov: np.ndarray             # (4, 4) covariance of the chart coordinates
    info_eig: np.ndarray        # (4,) eigenvalues of J^T W J / sigma^2, ascending
    cost: float                 # F at the optimum
    rms: float                  # RMS of |r_k| (rad)
    iterations: int
    converged: bool
    weights: np.ndarray         # (K,) final IRLS weights (1 for least squares)
    start: str                  # which start won: 'linear' or 'prior'


def _evaluate(Q, c, R, t, h, sigma, loss, k2):
    Qb = np.broadcast_to(Q, R.shape)
    cb = np.broadcast_to(c, t.shape[:-1] + (2,))
    r, J, _ = lm.view_residual(Qb, cb, R, t, h)
    s = np.sum(r * r, -1) / sigma ** 2
    rho, w = _loss(s, loss, k2)
    return r, J, float(np.sum(rho)), w


def _lm(Q, c, R, t, h, sigma, loss, k2, max_iter, tol):
    try:
        r, J, cost, w = _evaluate(Q, c, R, t, h, sigma, loss, k2)
    except ValueError:
        return None
    lam = 1e-3
    it = 0
    converged = False
    while it < max_iter:
        it += 1
        A = np.einsum('k,kia,kib->ab', w, J, J) / sigma ** 2
        g = np.einsum('k,kia,ki->a', w, J, r) / sigma ** 2
        improved = False
        for _ in range(30):
            D = np.diag(np.maximum(np.diag(A), 1e-12))
            try:
                step = -np.linalg.solve(A + lam * D, g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            Qn, cn = lm.retract(Q, c, step)
            try:
                rn, Jn, cost_n, wn = _evaluate(Qn, cn, R, t, h, sigma, loss, k2)
            except ValueError:
                lam *= 10.0
                continue
            if np.isfinite(cost_n) and cost_n <= cost:
                done = (cost - cost_n <= tol * max(cost, 1e-300)
                        or np.linalg.norm(step) < 1e-12)
                Q, c, r, J, w = Qn, cn, rn, Jn, wn
                cost = cost_n
                lam = max(lam / 10.0, 1e-12)
                improved = True
                break
            lam *= 10.0
        if not improved or done:
            converged = improved or np.linalg.norm(g) < 1e-9 * max(cost, 1.0)
            break
    A = np.einsum('k,kia,kib->ab', w, J, J) / sigma ** 2
    return Q, c, cost, it, converged, w, A, r


def fit_line(R, t, h, noise_h=5e-4, loss='l2', loss_scale=3.0, initial_depth=1.0,
             max_iter=100, tol=1e-12, start=None):
    """Fit one line to K views: camera k at pose (R[k], t[k]) in the fixed frame saw h[k].

    R (K, 3, 3), t (K, 3) with x_fixed = R_k x_k + t_k; h (K, 3) unit normals in each camera
    frame. ``loss``: 'l2', 'huber' or 'cauchy' (scale ``loss_scale`` noise_h). ``start``:
    optional extra start (Q, c). Returns a :class:`LineFit`; ValueError for bad input.
    """
    R = check_finite('poses R', R).reshape(-1, 3, 3)
    t = check_finite('poses t', t).reshape(-1, 3)
    h = check_finite('normals', h).reshape(-1, 3)
    if not (len(R) == len(t) == len(h)) or len(h) < 2:
        raise ValueError(f'need as many poses as normals, at least 2 (got {len(R)}, {len(t)}, '
                         f'{len(h)})')
    nrm = np.linalg.norm(h, axis=-1)
    if np.any(np.abs(nrm - 1) > 1e-3):
        raise ValueError('normals must be unit vectors (|h| = 1 within 1e-3)')
    h = h / nrm[:, None]
    if not (np.isfinite(noise_h) and noise_h > 0):
        raise ValueError(f'noise_h must be finite and > 0, got {noise_h}')
    _loss(np.ones(1), loss, 1.0)
    k2 = float(loss_scale) ** 2
    starts = {}
    lin = linear_line(R, t, h)
    if lin is not None:
        starts['linear'] = lin
    # the filter's prior: the first normal at initial_depth, carried into the fixed frame
    Q0, c0 = lm.from_h(h[0], initial_depth)
    R0T = R[0].T
    starts['prior'] = lm.transform(Q0, c0, R0T, -R0T @ t[0], jacobian=False)
    if start is not None:
        starts['given'] = start
    best = None
    for name, (Q, c) in starts.items():
        out = _lm(Q, c, R, t, h, noise_h, loss, k2, max_iter, tol)
        if out is not None and (best is None or out[2] < best[1][2]):
            best = (name, out)
    if best is None:
        raise ValueError('no start of the batch fit is valid (line through a camera centre)')
    name, (Q, c, cost, it, conv, w, A, r) = best
    ev, V = np.linalg.eigh(A)
    evc = np.maximum(ev, max(ev[-1], 1.0) * 1e-15)
    cov = (V / evc) @ V.T
    return LineFit(Q=Q, c=c, cov=cov, info_eig=ev, cost=cost,
                   rms=float(np.sqrt(np.mean(np.sum(r * r, -1)))), iterations=it,
                   converged=bool(conv), weights=w, start=name)


@dataclass
class BatchLine:
    """One line of :func:`fit_bag`: the fit and its estimates at every stamp it was seen."""

    id: int
    t: np.ndarray               # (K,) stamps
    d: np.ndarray               # (K, 3) estimates in the camera frame at each stamp
    l: np.ndarray               # (K,)
    h: np.ndarray               # (K, 3), signed like the measured normal
    chi: np.ndarray             # (K, 3)
    cov: np.ndarray             # (K, 4, 4) chart covariance in each camera frame
    std_max: np.ndarray         # (K,)
    fit: LineFit                # in the camera frame of the first sighting

    def final(self):
        """Estimate at the last stamp: dict d, l, h, chi, cov, std_max."""
        return {'t': self.t[-1], 'd': self.d[-1], 'l': self.l[-1], 'h': self.h[-1],
                'chi': self.chi[-1], 'cov': self.cov[-1], 'std_max': self.std_max[-1]}


def fit_bag(odom, normals, extrinsic=None, noise_h=5e-4, loss='l2', loss_scale=3.0,
            initial_depth=1.0, odom_hold=ODOM_HOLD, min_views=10, max_iter=100):
    """Fit every line of a bag's streams at once; returns ``{id: BatchLine}``.

    ``odom``: (t (M,), v_base (M, 3), w_base (M, 3)) of base_link, an iterable of
    (t, v, w), or rows (t, vx, vy, vz, wx, wy, wz) (the replay's ``ReplayResult.odom``);
    ``normals``: iterable of (t, ids (N,), h (N, 3)) messages. Odometry is
    integrated by :class:`DeadReckoner` (the estimator's interpolation, held ``odom_hold`` s
    past the newest sample); normals without a pose (before the first odometry or past the
    hold) are left out, as are odometry samples the reckoner rejects (not newer). Lines seen
    fewer than ``min_views`` times are not fitted.
    """
    rk = DeadReckoner(extrinsic if extrinsic is not None else Extrinsic(), duration=1e12)
    if isinstance(odom, tuple) and len(odom) == 3 and np.ndim(odom[0]) == 1:
        odom = zip(*odom)
    elif isinstance(odom, np.ndarray) or (isinstance(odom, list) and odom
                                          and len(odom[0]) == 7):
        a = np.asarray(odom, float).reshape(-1, 7)      # rows (t, vx, vy, vz, wx, wy, wz)
        odom = zip(a[:, 0], a[:, 1:4], a[:, 4:7])
    for t, v, w in odom:
        try:
            rk.add(t, v, w)
        except ValueError:
            pass
    views = {}
    for t, ids, h in normals:
        try:
            T = rk.pose(float(t), odom_hold)
        except ValueError:
            continue
        h = np.asarray(h, float).reshape(-1, 3)
        for i, hi in zip(np.asarray(ids).reshape(-1).tolist(), h):
            views.setdefault(int(i), []).append((float(t), T, hi))
    out = {}
    for i, vs in views.items():
        if len(vs) < max(min_views, 2):
            continue
        T0 = vs[0][1]
        rel = [as_arrays(relative(T0, T)) for _, T, _ in vs]
        R = np.array([a for a, _ in rel])
        tt = np.array([b for _, b in rel])
        h = np.array([x for _, _, x in vs])
        fit = fit_line(R, tt, h, noise_h, loss, loss_scale, initial_depth, max_iter)
        Qk, ck, J = lm.transform(np.broadcast_to(fit.Q, R.shape), np.broadcast_to(
            fit.c, (len(R), 2)), R, tt)
        F = J[:, :, :4]
        cov = F @ fit.cov @ np.swapaxes(F, -1, -2)
        d, l, hh, chi = lm.to_line(Qk, ck, h)
        out[i] = BatchLine(id=i, t=np.array([s for s, _, _ in vs]), d=d, l=l, h=hh, chi=chi,
                           cov=cov, std_max=np.sqrt(np.linalg.eigvalsh(cov)[:, -1]), fit=fit)
    return out
