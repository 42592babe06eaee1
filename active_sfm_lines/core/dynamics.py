"""Kinematics of a 3D line seen by a moving camera, and the reduced state of Sec. III.

Velocity convention
-------------------
The paper writes d_dot = omega x d (eq. ddyn). For a static line seen from a camera moving with
the *true* camera twist (v, w) -- linear and angular velocity of the camera w.r.t. the world,
expressed in the camera frame, which is what odometry gives -- a static direction evolves as
d_dot = -w x d. The paper's (nu, omega) is therefore the negated camera twist:

    nu = -v,   omega = -w.

:func:`paper_twist` (and its float twin :func:`floats.paper_twist`, for one twist at a time,
both applying :data:`PAPER_SIGN`) is the only place where that conversion happens. Every other
function of this package's core takes the paper's (nu, omega).

With that convention (verified against finite differences of an exact rigid-body simulation in
``test/test_dynamics.py``):

    d_dot = omega x d                                          eq. (ddyn)
    h_dot = omega x h - (nu^T h / l) (d x h)                   eq. (hdyn)
    l_dot = nu^T (d x h)                                       eq. (depthdyn)
    chi_dot = omega x chi - chi nu^T (chi x h),  chi = d / l   eq. (chidyn)

Reduced state
-------------
chi is orthogonal to h, so one coordinate is redundant. The coordinate k with the largest |h_k|
is eliminated (the paper writes out k = z, eq. chiz):

    chi_k = -(chi_a h_a + chi_b h_b) / h_k,   (a, b) = the other two indices in increasing order.

Then chi = E(h) [chi_a, chi_b] with E = [e_a - e_k h_a / h_k, e_b - e_k h_b / h_k] (3x2) and

    h_dot = omega x h + Omega^T [chi_a, chi_b],   Omega^T = (nu^T h) [h]x E        eq. (omega)
    [chi_a, chi_b]_dot = rows a, b of eq. (chidyn) evaluated at chi = E [chi_a, chi_b].

The paper's expanded chi_y_dot has a wrong nu_z term (printed +nu_z (h_y chi_x^2 - h_y chi_y
chi_x), exact -nu_z (h_y chi_x chi_y - h_x chi_y^2)); this module evaluates the reduced
dynamics from eq. (chidyn) instead, which is exact for any eliminated coordinate.
"""

import numpy as np

from .geometry import skew

#: OTHERS[k] are the two kept coordinates when coordinate k of chi is eliminated.
OTHERS = np.array([[1, 2], [0, 2], [0, 1]])
#: _EYE32[k] = [e_a, e_b] (3x2), the kept-coordinate selection for eliminated index k.
_EYE32 = np.stack([np.eye(3)[:, o] for o in OTHERS])


#: (nu, omega) = PAPER_SIGN * (v, w): the paper's twist is the negated camera twist.
PAPER_SIGN = -1.0


def paper_twist(v_cam, w_cam):
    """Convert the true camera twist (v, w) to the paper's (nu, omega) = (-v, -w).

    ``v_cam`` and ``w_cam`` are the camera's linear and angular velocity w.r.t. the world,
    expressed in the camera frame (as obtained from odometry, see :mod:`.extrinsic`). This is
    the single place where the sign convention of the paper is applied (with its float twin
    :func:`floats.paper_twist`, which uses the same :data:`PAPER_SIGN`).
    """
    return PAPER_SIGN * np.asarray(v_cam, float), PAPER_SIGN * np.asarray(w_cam, float)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def d_dot(omega, d):
    """eq. (ddyn): d_dot = omega x d."""
    return np.cross(omega, d)


def h_dot(nu, omega, d, l, h):
    """eq. (hdyn): h_dot = omega x h - (nu^T h / l) (d x h)."""
    return np.cross(omega, h) - (_dot(nu, h) / l)[..., None] * np.cross(d, h)


def l_dot(nu, d, h):
    """eq. (depthdyn): l_dot = nu^T (d x h)."""
    return _dot(nu, np.cross(d, h))


def chi_dot(nu, omega, chi, h):
    """eq. (chidyn): chi_dot = omega x chi - chi nu^T (chi x h)."""
    return np.cross(omega, chi) - chi * _dot(nu, np.cross(chi, h))[..., None]


def eliminated_index(h):
    """Index k of the largest |h_k| (the chi coordinate to eliminate), shape h.shape[:-1]."""
    return np.argmax(np.abs(np.asarray(h, float)), axis=-1)


def _kept(h, k):
    k = np.asarray(k, dtype=np.intp)
    if np.any((k < 0) | (k > 2)):
        raise ValueError(f'eliminated index must be 0, 1 or 2, got {k}')
    k = np.broadcast_to(k, np.shape(h)[:-1])
    sel = OTHERS[k]                                               # (..., 2)
    h_k = np.take_along_axis(h, k[..., None], -1)[..., 0]          # (...,)
    if np.any(np.abs(h_k) < 1e-9):
        raise ValueError('eliminated coordinate h_k is zero: choose k = argmax |h|')
    h_ab = np.take_along_axis(h, sel, -1)                          # (..., 2)
    return k, sel, h_k, h_ab


def elimination_matrix(h, k):
    """E(h) (..., 3, 2) with chi = E [chi_a, chi_b] on the plane chi^T h = 0 (eq. chiz)."""
    h = np.asarray(h, float)
    k, sel, h_k, h_ab = _kept(h, k)
    # column j: e_{sel_j} - e_k h_{sel_j} / h_k
    E = _EYE32[k].copy()
    np.put_along_axis(E, k[..., None, None], -(h_ab / h_k[..., None])[..., None, :], -2)
    return E


def expand_chi(chi_ab, h, k):
    """Full chi (..., 3) from the kept coordinates, eq. (chiz) generalised to any k."""
    return np.einsum('...ij,...j->...i', elimination_matrix(h, k), chi_ab)


def reduce_chi(chi, k):
    """Kept coordinates [chi_a, chi_b] of a full chi (drop coordinate k)."""
    k = np.broadcast_to(np.asarray(k, dtype=np.intp), np.shape(chi)[:-1])
    return np.take_along_axis(np.asarray(chi, float), OTHERS[k], -1)


def omega_matrix(nu, h, k):
    """Omega (..., 2, 3) of eq. (omega), generalised to eliminated index k.

    Omega^T = (nu^T h) [h]x E(h); for k = z this is exactly the paper's matrix.
    """
    h = np.asarray(h, float)
    E = elimination_matrix(h, k)
    OmT = _dot(nu, h)[..., None, None] * (skew(h) @ E)
    return np.swapaxes(OmT, -1, -2)


def f_m(omega, h):
    """Return the measured-state drift omega x h, f_m of eq. (obs_z)."""
    return np.cross(omega, h)


def f_u(nu, omega, h, chi_ab, k):
    """Unknown-state dynamics [chi_a, chi_b]_dot = rows a, b of eq. (chidyn).

    Replaces the paper's expanded f_ux, f_uy (f_uy has a typo) by the exact expression.
    """
    chi = expand_chi(chi_ab, h, k)
    return reduce_chi(chi_dot(nu, omega, chi, h), k)


def reduced_h_dot(nu, omega, h, chi_ab, k):
    """h_dot = f_m + Omega^T [chi_a, chi_b] (the reduced form of eq. hdyn)."""
    Om = omega_matrix(nu, h, k)
    return f_m(omega, h) + np.einsum('...ji,...j->...i', Om, chi_ab)


def chi_from_line(d, l):
    """Change of variables chi = d / l (Sec. III)."""
    return np.asarray(d, float) / np.asarray(l, float)[..., None]


def line_from_chi(chi):
    """Inverse change of variables: d = chi / |chi|, l = 1 / |chi|.

    Raises ValueError if |chi| is zero (a line at infinity) or not finite.
    """
    chi = np.asarray(chi, float)
    if not np.all(np.isfinite(chi)):
        raise ValueError('chi contains non-finite values')
    nrm = np.linalg.norm(chi, axis=-1)
    if np.any(nrm < 1e-12):
        raise ValueError('chi has zero norm (line at infinity): depth undefined')
    return chi / nrm[..., None], 1.0 / nrm
