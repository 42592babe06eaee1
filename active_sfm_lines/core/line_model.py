"""Minimal 4-dof line chart, rigid transform and measurement model of the line filter and batch.

Notation of Mateus, Tahri, Miraldo (IROS 2018): a line seen from a camera has binormalized
Plücker coordinates (d, l, h) (eq. biline): d the unit direction, h the unit normal of the
interpretation plane (the measurement), l the depth; chi = d / l (Sec. III). The homogeneous
Plücker coordinates (moment, direction) of the line are proportional to (h, chi), since
(n, d) = l (h, chi) (eq. depth_moment), and (h, chi) ~ (-h, -chi) is the same line.

Chart
-----
A line is stored as a rotation ``Q = [h, b1, b2]`` (columns; b1, b2 an orthonormal basis of the
interpretation plane's tangent, b2 = h x b1) and ``c = (c1, c2)`` with chi = c1 b1 + c2 b2. The
4-vector delta = (alpha1, alpha2, gamma1, gamma2) acts by (:func:`retract`)

    Q <- Q Exp([0, alpha1, alpha2]),    c <- c + (gamma1, gamma2)

(the rotation about h itself is the chart's gauge and is left out), so to first order
h <- h + alpha2 b1 - alpha1 b2 and chi <- chi + (alpha1 c2 - alpha2 c1) h + gamma1 b1 + gamma2 b2.
chi is Cartesian in the tangent plane, not polar (the orthonormal representation of Bartoli and
Sturm puts the depth in the angle of W): the image motion of h is linear in chi (eq. hdyn with
chi: h_dot = omega x h - (nu^T h) chi x h), so an estimator linearised in chi stays accurate
from a vague prior, and chi = 0 (a line at infinity) is an ordinary point of the chart.

Transform
---------
For a camera B with pose (R, t) in frame A (x_A = R x_B + t), the homogeneous coordinates
map linearly (:func:`geometry.transform_line`): n_B = R^T (h - t x chi), d_B = R^T chi, and
h_B = n_B / |n_B|, chi_B = d_B / |n_B|. :func:`transform` returns the line in B's chart and
the 4x10 Jacobian of B's chart coordinates w.r.t. (delta_A, eps), with eps = (eps_rho,
eps_omega) the right perturbation of the pose, (R, t) <- (R, t) exp(eps) (:func:`se3_exp`).

Measurement
-----------
h_meas is a unit normal, sign-free. The residual (:func:`residual`) is its projection on the
tangent basis of the predicted h, r = s (b1^T h_meas, b2^T h_meas), s = sign(h^T h_meas): a
2-vector with |r| = sin(angle between the planes), zero when the planes agree, the same for
h_meas and -h_meas. Its Jacobian w.r.t. delta is s mu_1 [[0, -1, 0, 0], [1, 0, 0, 0]],
mu = Q^T h_meas. The normals noise of the simulations (a Gaussian tangent vector of std sigma
per axis added to h, then renormalised, :func:`simulation.perturb_normals`) gives r with
covariance sigma^2 I_2 to first order.

All functions take arrays with any leading (batch) dimensions.
"""

import numpy as np

from .geometry import check_unit

#: Smallest |chi| (1/m) reported as a finite depth: estimates are clamped to l <= 1e6 m.
CHI_MIN = 1e-6
#: A predicted moment |n_B| below this means the line passes through camera B's centre.
N_MIN = 1e-9


def _cross(a, b):
    """Cross product on the last axis (faster than np.cross on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def _dot(a, b):
    return np.sum(a * b, -1)


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def tangent_basis(h, ref=None):
    """Return Q = [h, b1, b2] with b1 the unit projection of ``ref`` orthogonal to h.

    ``ref`` defaults to the camera's x axis (its y axis where h is within 26 degrees of x),
    the rule of :func:`estimator.initial_chi`.
    """
    h = np.asarray(h, float)
    if ref is None:
        ref = np.where(np.abs(h[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    b1 = _unit(ref - h * _dot(ref, h)[..., None])
    return np.stack([h, b1, _cross(h, b1)], -1)


def from_h(h, initial_depth):
    """Chart of a new line from its first normal: chi = b1 / initial_depth (as the observer).

    Raises ValueError for a non-unit or non-finite h.
    """
    h = check_unit('h', h, tol=1e-6)
    Q = tangent_basis(h)
    c = np.zeros(h.shape[:-1] + (2,))
    c[..., 0] = 1.0 / float(initial_depth)
    return Q, c


def from_line(d, l, h):
    """Chart (Q, c) of binormalized coordinates: b1 = d, b2 = h x d, c = (1 / l, 0)."""
    d = np.asarray(d, float)
    h = np.asarray(h, float)
    Q = np.stack([h, d, _cross(h, d)], -1)
    c = np.zeros(h.shape[:-1] + (2,))
    c[..., 0] = 1.0 / np.asarray(l, float)
    return Q, c


def chi_of(Q, c):
    """Return chi = c1 b1 + c2 b2 (..., 3) of a chart."""
    return Q[..., :, 1] * c[..., None, 0] + Q[..., :, 2] * c[..., None, 1]


def to_line(Q, c, h_ref=None):
    """Binormalized (d, l, h) and chi of a chart; never NaN.

    A line estimated at infinity (|chi| < CHI_MIN) is reported at depth 1 / CHI_MIN along b1.
    With ``h_ref`` (e.g. the measured normal), the sign of (h, chi) -- the same line either
    way -- is chosen so that h^T h_ref >= 0.
    """
    h = Q[..., :, 0]
    chi = chi_of(Q, c)
    b1 = Q[..., :, 1]
    if h_ref is not None:
        s = np.where(_dot(h, h_ref) < 0, -1.0, 1.0)[..., None]
        h, chi, b1 = s * h, s * chi, s * b1
    nc = np.linalg.norm(chi, axis=-1)
    far = nc < CHI_MIN
    if np.any(far):
        chi = np.where(far[..., None], CHI_MIN * b1, chi)
        nc = np.maximum(nc, CHI_MIN)
    return chi / nc[..., None], 1.0 / nc, h, chi


def _exp_tangent(a1, a2):
    """Exp([0, a1, a2]) (..., 3, 3) by Rodrigues' formula."""
    th2 = a1 * a1 + a2 * a2
    th = np.sqrt(th2)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    A = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    B = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / ths ** 2)
    # K = [w]x with w = (0, a1, a2); K^2 = w w^T - th2 I
    z = np.zeros_like(a1)
    K = np.stack([np.stack([z, -a2, a1], -1), np.stack([a2, z, z], -1),
                  np.stack([-a1, z, z], -1)], -2)
    w = np.stack([z, a1, a2], -1)
    K2 = w[..., :, None] * w[..., None, :] - th2[..., None, None] * np.eye(3)
    return np.eye(3) + A[..., None, None] * K + B[..., None, None] * K2


def retract(Q, c, delta):
    """Apply a chart increment delta (..., 4): Q Exp([0, d0, d1]), c + (d2, d3)."""
    delta = np.asarray(delta, float)
    return Q @ _exp_tangent(delta[..., 0], delta[..., 1]), c + delta[..., 2:4]


def local(Q, c, Q2, c2):
    """Chart coordinates of the line (Q2, c2) around (Q, c): the inverse of :func:`retract`.

    The sign of (h2, chi2) is chosen to be nearest to h (the same line either way).
    """
    h2 = Q2[..., :, 0]
    chi2 = chi_of(Q2, c2)
    s = np.where(_dot(h2, Q[..., :, 0]) < 0, -1.0, 1.0)[..., None]
    h2, chi2 = s * h2, s * chi2
    u = np.einsum('...ji,...j->...i', Q, h2)
    sn = np.hypot(u[..., 1], u[..., 2])
    th = np.arctan2(sn, u[..., 0])
    k = np.where(sn < 1e-12, 1.0, th / np.where(sn < 1e-12, 1.0, sn))
    a1, a2 = -u[..., 2] * k, u[..., 1] * k
    Qn = Q @ _exp_tangent(a1, a2)
    cn = np.einsum('...ji,...j->...i', Qn, chi2)[..., 1:3]
    return np.concatenate([np.stack([a1, a2], -1), cn - c], -1)


def transform(Q, c, R, t, jacobian=True):
    """Line (Q, c) of frame A seen from camera B at pose (R, t) in A: its chart in B.

    Returns (Q_B, c_B) and, with ``jacobian``, J (..., 4, 10): d(delta_B) / d(delta_A, eps),
    eps = (eps_rho, eps_omega) the right perturbation of the pose. n_B = R^T (h - t x chi),
    d_B = R^T chi, h_B = n_B / |n_B|, chi_B = d_B / |n_B|; B's basis b1 is the projection of
    R^T b1 orthogonal to h_B (of R^T b2, turned, if |that|^2 < 1/2). Raises ValueError
    if the line passes through camera B's centre (|n_B| ~ 0).
    """
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    RT = np.swapaxes(R, -1, -2)
    Qh = RT @ Q                                   # [h^, b1^, b2^] in B's axes
    tau = np.einsum('...ij,...j->...i', RT, t)     # R^T t
    hh, b1h, b2h = Qh[..., :, 0], Qh[..., :, 1], Qh[..., :, 2]
    c1, c2 = c[..., 0], c[..., 1]
    chih = b1h * c1[..., None] + b2h * c2[..., None]
    n_B = hh - _cross(tau, chih)
    lam = np.linalg.norm(n_B, axis=-1)
    if np.any(lam < N_MIN):
        raise ValueError('the line passes through the camera centre: its normal h is undefined')
    h_B = n_B / lam[..., None]
    chi_B = chih / lam[..., None]
    u1 = b1h - h_B * _dot(h_B, b1h)[..., None]
    u2 = _cross(b2h - h_B * _dot(h_B, b2h)[..., None], h_B)
    n1, n2 = np.linalg.norm(u1, axis=-1), np.linalg.norm(u2, axis=-1)
    first = n1 * n1 >= 0.5          # |u1|^2 + |u2|^2 >= 1: one of them is long enough
    b1B = np.where(first[..., None], u1 / np.where(first, n1, 1.0)[..., None],
                   u2 / np.where(first, 1.0, n2)[..., None])
    b2B = _cross(h_B, b1B)
    Q_B = np.stack([h_B, b1B, b2B], -1)
    c_B = np.stack([_dot(b1B, chi_B), _dot(b2B, chi_B)], -1)
    if not jacobian:
        return Q_B, c_B
    # columns of d n_B and d d_B (first order) for delta_A = (a1, a2, g1, g2), eps_rho, eps_om:
    #   R^T dh = a2 b1^ - a1 b2^,  w = R^T dchi = (a1 c2 - a2 c1) h^ + g1 b1^ + g2 b2^
    #   dn_B = R^T dh - tau x w + d_B x eps_rho + n_B x eps_om,  dd_B = w + d_B x eps_om
    d_B = chih
    w_cols = [c2[..., None] * hh, -c1[..., None] * hh, b1h, b2h]
    dh_cols = [-b2h, b1h, np.zeros_like(hh), np.zeros_like(hh)]
    dn_line = [dh - _cross(tau, w) for dh, w in zip(dh_cols, w_cols)]
    Dn = np.concatenate([np.stack(dn_line, -1), _skew(d_B), _skew(n_B)], -1)    # (..., 3, 10)
    Dd = np.concatenate([np.stack(w_cols, -1), np.zeros(d_B.shape + (3,)), _skew(d_B)], -1)
    inv = (1.0 / lam)[..., None]
    hn = np.einsum('...i,...ij->...j', h_B, Dn)
    J = np.stack([-np.einsum('...i,...ij->...j', b2B, Dn) * inv,
                  np.einsum('...i,...ij->...j', b1B, Dn) * inv,
                  (np.einsum('...i,...ij->...j', b1B, Dd) - c_B[..., 0, None] * hn) * inv,
                  (np.einsum('...i,...ij->...j', b2B, Dd) - c_B[..., 1, None] * hn) * inv],
                 -2)
    return Q_B, c_B, J


def _skew(v):
    z = np.zeros_like(v[..., 0])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1),
                     np.stack([-y, x, z], -1)], -2)


def residual(Q, h_meas):
    """Tangent residual r (..., 2) of a measured normal and its Jacobian (..., 2, 4).

    r = s (b1^T h_meas, b2^T h_meas), s = sign(h^T h_meas) (sign-invariant), and
    dr/d(delta) = s mu_1 [[0, -1, 0, 0], [1, 0, 0, 0]] with mu = Q^T h_meas.
    """
    mu = np.einsum('...ji,...j->...i', Q, h_meas)
    s = np.where(mu[..., 0] < 0, -1.0, 1.0)
    r = s[..., None] * mu[..., 1:3]
    a = s * mu[..., 0]
    J = np.zeros(mu.shape[:-1] + (2, 4))
    J[..., 0, 1] = -a
    J[..., 1, 0] = a
    return r, J


def view_residual(Q, c, R, t, h_meas):
    """Residual of a line of frame A measured by camera B at pose (R, t) in A.

    Returns r (..., 2) and its Jacobians w.r.t. the line's chart in A (..., 2, 4) and w.r.t.
    the pose's right perturbation (..., 2, 6): residual(transform(...)) by the chain rule.
    """
    Q_B, _, J = transform(Q, c, R, t)
    r, Jr = residual(Q_B, h_meas)
    Jt = Jr @ J
    return r, Jt[..., :4], Jt[..., 4:]
