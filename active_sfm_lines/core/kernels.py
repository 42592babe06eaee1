"""Scalar per-line kernels of the observer (eq. obs_z) and the control law (eq. control_law).

The few lines of one camera (the nodes, the replay) are too small for numpy: on 2x3 matrices
the cost of a numpy call is hundreds of times that of its arithmetic. These kernels evaluate
the same equations on Python floats, one line at a time, with the closed forms below. They are
the scalar path of :class:`observer.LineObserver` (chosen once per bank size) and of
:class:`law.ActiveLaw` (chosen at its reset, for one camera) for at most :data:`MAX_LINES`
lines; the numpy code stays the reference and the path of large batches (Monte Carlo). The
one-sample helpers they share with the odometry path are in :mod:`.floats`.
test/test_kernels.py checks that both agree to round-off.

Closed forms (derived in :mod:`law`; E^T h = 0 and |h| = 1):

* Omega Omega^T = (nu^T h)^2 E^T E with E^T E = I + g g^T / h_k^2, g = (h_a, h_b): singular
  values sigma_big = |nu^T h| / |h_k| (left vector g / |g|), sigma_small = |nu^T h|. The right
  vectors: h spans the null space (Omega h = 0); the one of sigma_big is
  Omega^T g ∝ h x (E g) = -(h x e_k) / h_k, so with w = h x e_k / |g| and c_i the gains of
  Sec. II-B, H = V diag(c_big, c_small, 1) V^T = c_small I + (1 - c_small) h h^T
  + (c_big - c_small) w w^T.
* The law's hold of the normals (law.hold_matrices) with B_ang = -[h]x S + (h x chi) q^T,
  q = Q^T h, g = P^T h, m = h x (h x chi): B_ang^T B_ang = S^T S - (S^T h)(S^T h)^T
  + (S^T m) q^T + q (S^T m)^T + |h x chi|^2 q q^T and B_ang^T B_lin = (S^T m + |h x chi|^2 q) g^T;
  the predicted h_dot = (nu^T h)(h x chi) + omega x h.
"""

import math

from .dynamics import OTHERS
from .floats import lerp3

#: The one line limit of the scalar paths: a bank, a law evaluation or a message of at most
#: this many lines runs on Python floats (these kernels; ros/msgs/clouds.py's fast paths), a larger
#: one on numpy. Where numpy starts to win, measured on this 2-core VM (update + estimates of
#: a bank; ActiveLaw.command; parse normals + build estimates): the observer at 56 to 80
#: lines (7 and 1 RK4 sub-steps), the law and the messages beyond 80.
MAX_LINES = 48

_OTHERS = tuple(map(tuple, OTHERS.tolist()))      # dynamics.OTHERS as plain ints
_I3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
_ZERO3 = (0.0, 0.0, 0.0)


_SQRT3 = math.sqrt(3.0)
#: Most RK4 sub-steps one interval may take; more means a twist or gap out of range.
MAX_SUBSTEPS = 10000


def n_substeps(dt, max_substep, alpha, nu, om, chi):
    """Return the number of RK4 sub-steps for an interval dt (the rule of both paths).

    nu, om: largest |component| of the twists, chi: largest |chi| over the lines. The error
    dynamics scale with 2 sqrt(alpha) sigma_2 <= 2 sqrt(3 alpha) |nu| (h_k^2 >= 1/3), the
    quadratic term of eq. (chidyn) with 2 |nu| |chi|^2, rotation with |omega|; RK4 is stable
    for rate * step below about 2.8, so a step of 2 / rate is kept, and at most max_substep.
    """
    nu, om = _SQRT3 * nu, _SQRT3 * om
    rate = 2.0 * nu * (_SQRT3 * math.sqrt(alpha) + chi * chi) + om
    n = max(dt / max_substep - 1e-9, 0.5 * dt * rate)
    if not n <= MAX_SUBSTEPS:
        raise ValueError(f'an interval of {dt:g} s would need {n:.3g} RK4 sub-steps (limit '
                         f'{MAX_SUBSTEPS}): twist (|nu| {nu:.3g}, |omega| {om:.3g}) or time '
                         'step out of range for the gains')
    return max(1, math.ceil(n))


def _gain(h, p, s2a, h_min):
    """H of Sec. II-B in closed form (module docstring), k = z, p = nu^T h, s2a = 2 sqrt(alpha)."""
    hx, hy, hz = h
    ap = abs(p)
    c_small = max(s2a * ap, h_min)
    c_big = max(s2a * ap / abs(hz), h_min)
    # w = h x e_z = (h_y, -h_x, 0), |w|^2 = h_x^2 + h_y^2
    g2 = hx * hx + hy * hy
    dc = (c_big - c_small) / g2 if g2 > 1e-300 else 0.0
    r = 1.0 - c_small
    return (c_small + r * hx * hx + dc * hy * hy, (r - dc) * hx * hy, r * hx * hz,
            c_small + r * hy * hy + dc * hx * hx, r * hy * hz, c_small + r * hz * hz)


def _c_h(H, h, om):
    """c_h = H h - h x omega (f_m + H h of eq. obs_z)."""
    H00, H01, H02, H11, H12, H22 = H
    hx, hy, hz = h
    wx, wy, wz = om
    return (H00 * hx + H01 * hy + H02 * hz - (hy * wz - hz * wy),
            H01 * hx + H11 * hy + H12 * hz - (hz * wx - hx * wz),
            H02 * hx + H12 * hy + H22 * hz - (hx * wy - hy * wx))


def _field(h, nu, om, s2a, h_min, H):
    """Observer vector field of one line for fixed inputs (h, nu, omega), eq. (obs_z).

    In coordinates where the eliminated index is z (see :func:`observer_update`), so that
    E = [(1, 0, ra), (0, 1, rb)], ra = -h_x / h_z, rb = -h_y / h_z (eq. chiz). Returns the
    coefficients used by :func:`_eval`; ``H``: the gain to hold (None: computed here from
    Omega, as observer.gain_matrix does).
    """
    hx, hy, hz = h
    ra = -hx / hz
    rb = -hy / hz
    pa0, pa1, pa2 = hy * ra, hz - hx * ra, -hy            # [h]x E_a
    pb0, pb1, pb2 = hy * rb - hz, -hx * rb, hx            # [h]x E_b
    nx, ny, nz = nu
    wx, wy, wz = om
    p = nx * hx + ny * hy + nz * hz
    if H is None:
        H = _gain(h, p, s2a, h_min)
    # A = rows x, y of [omega]x E; b = -([h]x E)^T nu
    return ((p * pa0, p * pa1, p * pa2, p * pb0, p * pb1, p * pb2), H,
            (wy * ra, wy * rb - wz, wz - wx * ra, -wx * rb),
            (-(pa0 * nx + pa1 * ny + pa2 * nz), -(pb0 * nx + pb1 * ny + pb2 * nz)),
            _c_h(H, h, om))


def _regain(F, h, nu, om, s2a, h_min):
    """F for other gains: only H and c_h depend on alpha and h_min."""
    H = _gain(h, nu[0] * h[0] + nu[1] * h[1] + nu[2] * h[2], s2a, h_min)
    return (F[0], H, F[2], F[3], _c_h(H, h, om))


def _eval(F, alpha, x, y, z, xa, xb):
    """(h_hat_dot, chi_ab_dot) of eq. (obs_z), flat, at state ((x, y, z), [xa, xb])."""
    (oa0, oa1, oa2, ob0, ob1, ob2), (H00, H01, H02, H11, H12, H22), A, bv, c_h = F
    q = bv[0] * xa + bv[1] * xb
    return (c_h[0] + oa0 * xa + ob0 * xb - (H00 * x + H01 * y + H02 * z),
            c_h[1] + oa1 * xa + ob1 * xb - (H01 * x + H11 * y + H12 * z),
            c_h[2] + oa2 * xa + ob2 * xb - (H02 * x + H12 * y + H22 * z),
            A[0] * xa + A[1] * xb - alpha * (oa0 * x + oa1 * y + oa2 * z) - xa * q,
            A[2] * xa + A[3] * xb - alpha * (ob0 * x + ob1 * y + ob2 * z) - xb * q)


def _nlerp(a, b, s):
    r = 1.0 - s
    x = r * a[0] + s * b[0]
    y = r * a[1] + s * b[1]
    z = r * a[2] + s * b[2]
    n = math.sqrt(x * x + y * y + z * z)
    return (x / n, y / n, z / n)


def _perm(v, k):
    """Cyclic permutation taking coordinate k to z (a rotation: cross products keep)."""
    if k == 2:
        return v
    if k == 0:
        return (v[1], v[2], v[0])
    return (v[2], v[0], v[1])


def _unperm(v, k):
    """Inverse of :func:`_perm`."""
    if k == 2:
        return v
    if k == 0:
        return (v[2], v[0], v[1])
    return (v[1], v[2], v[0])


def chi_norm(h, k, xa, xb):
    """|chi| with chi_k = -(h_a chi_a + h_b chi_b) / h_k (eq. chiz), original coordinates.

    Infinite where h_k = 0 (a measured normal that jumped into the plane of the eliminated
    axis: no interval can be integrated there, and :func:`n_substeps` says so with a
    ValueError, as on the numpy path), rather than ZeroDivisionError.
    """
    a, b = _OTHERS[k]
    if h[k] == 0.0:
        return math.inf
    ck = (h[a] * xa + h[b] * xb) / h[k]
    return math.sqrt(xa * xa + xb * xb + ck * ck)


def _clamp_z(h, xa, xb, chi_min, chi_max):
    """Scale [chi_x, chi_y] so that chi_min <= |chi| <= chi_max (observer._clamp), k = z."""
    ck = (h[0] * xa + h[1] * xb) / h[2]
    n = math.sqrt(xa * xa + xb * xb + ck * ck)
    if n < 1e-12:                   # no direction left: restart along the first kept axis
        xa, xb = chi_min, 0.0
        ck = h[0] * xa / h[2]
        n = math.sqrt(xa * xa + ck * ck)
    s = min(max(n, chi_min), chi_max) / n
    return xa * s, xb * s


def _line(hh0, xa0, xb0, h0, h1, n0, o0, n1, o1, n_sub, dt, alpha, h_min, chi_min, chi_max,
          F1):
    """RK4 over one measurement interval for one line, in coordinates with k = z.

    Inputs interpolated at every stage (nlerp for h, linear for the twist), H held from each
    sub-step's start over its midpoint, the field at a sub-step's end reused as the next
    one's start. ``F1``: (field, its gains (2 sqrt(alpha), h_min)) at the interval's start
    if known (the previous interval's end), else None. Returns (h_hat, chi_a, chi_b, failed,
    (field at the end, gains)): a sub-step that blows up restarts from the interval's
    initial state, as in observer.update.
    """
    hh, xa, xb = hh0, xa0, xb0
    s2a = 2.0 * math.sqrt(alpha)
    tau = dt / n_sub
    ht, t6 = 0.5 * tau, tau / 6.0
    isfinite = math.isfinite
    failed = False
    if F1 is None:
        F1 = _field(_nlerp(h0, h1, 0.0), n0, o0, s2a, h_min, None)
    elif F1[1] != (s2a, h_min):
        F1 = _regain(F1[0], _nlerp(h0, h1, 0.0), n0, o0, s2a, h_min)
    else:
        F1 = F1[0]
    for i in range(n_sub):
        F0 = F1
        s = (i + 0.5) / n_sub
        Fm = _field(_nlerp(h0, h1, s), lerp3(n0, n1, s), lerp3(o0, o1, s), s2a, h_min, F0[1])
        s = (i + 1.0) / n_sub
        he = _nlerp(h0, h1, s)
        F1 = _field(he, lerp3(n0, n1, s), lerp3(o0, o1, s), s2a, h_min, None)
        x, y, z = hh
        k1x, k1y, k1z, k1a, k1b = _eval(F0, alpha, x, y, z, xa, xb)
        k2x, k2y, k2z, k2a, k2b = _eval(Fm, alpha, x + ht * k1x, y + ht * k1y, z + ht * k1z,
                                        xa + ht * k1a, xb + ht * k1b)
        k3x, k3y, k3z, k3a, k3b = _eval(Fm, alpha, x + ht * k2x, y + ht * k2y, z + ht * k2z,
                                        xa + ht * k2a, xb + ht * k2b)
        k4x, k4y, k4z, k4a, k4b = _eval(F1, alpha, x + tau * k3x, y + tau * k3y,
                                        z + tau * k3z, xa + tau * k3a, xb + tau * k3b)
        nh = (x + t6 * (k1x + 2.0 * (k2x + k3x) + k4x), y + t6 * (k1y + 2.0 * (k2y + k3y) + k4y),
              z + t6 * (k1z + 2.0 * (k2z + k3z) + k4z))
        na = xa + t6 * (k1a + 2.0 * (k2a + k3a) + k4a)
        nb = xb + t6 * (k1b + 2.0 * (k2b + k3b) + k4b)
        # h_hat tracks a unit vector: far from it, the step has blown up
        e0, e1, e2 = nh[0] - he[0], nh[1] - he[1], nh[2] - he[2]
        ok = isfinite(na) and isfinite(nb) and e0 * e0 + e1 * e1 + e2 * e2 < 1.0
        if ok:
            hh = nh
        else:
            hh, na, nb = hh0, xa0, xb0
        xa, xb = _clamp_z(he, na, nb, chi_min, chi_max)
        failed = not ok
    return hh, xa, xb, failed, (F1, (s2a, h_min))


def observer_update(h_hat, chi_ab, ks, h0, h1, tw0, tw1, dt, per_line, alpha, max_substep,
                    hysteresis, h_min, chi_min, chi_max, memo):
    """LineObserver.update for a few lines on Python floats; see :mod:`observer`.

    h_hat, chi_ab, h0, h1: per-line lists; ks: eliminated indices (a list, updated in
    place on a switch); tw0, tw1: (nu, omega) at the interval's ends, one pair for all lines
    or (``per_line``) lists of them. ``memo``: per line, the field at the end of the
    previous interval with the inputs it depends on (k, h, nu, omega) and its gains, so
    that consecutive intervals build the shared one once (only H is rebuilt if alpha or
    h_min changed); a hit is exact (same inputs, same floats). ``alpha``: the gain, or a
    list of one gain per line (the sub-step count follows the largest). Returns the new
    (h_hat, chi_ab, ks, failed) lists and the new memo; ValueError if every line failed.
    """
    n = len(ks)
    if per_line:
        nu = max(abs(v) for t in (tw0, tw1) for r in t[0] for v in r)
        om = max(abs(v) for t in (tw0, tw1) for r in t[1] for v in r)
    else:
        nu = max(map(abs, tw0[0] + tw1[0]))
        om = max(map(abs, tw0[1] + tw1[1]))
        tw = (tw0[0], tw0[1], tw1[0], tw1[1])
        tw_perm = {2: tw}            # the shared twist in the frame of each k
    # h1 with the sign of h0 (h and -h are the same plane); the largest |chi| for the rule
    hs, chi = [], 0.0
    for a, b, k, (xa, xb) in zip(h0, h1, ks, chi_ab):
        if a[0] * b[0] + a[1] * b[1] + a[2] * b[2] < 0:
            b = [-b[0], -b[1], -b[2]]
        hs.append((a, b))                  # lists: memo keys compare as lists
        c = chi_norm(b, k, xa, xb)
        if c > chi:
            chi = c
    alphas = alpha if isinstance(alpha, list) else [alpha] * n      # one gain per line
    n_sub = n_substeps(dt, max_substep, max(alphas), nu, om, chi)
    out_h, out_c, failed, new_memo = [], [], [], []
    for i in range(n):
        k = ks[i]
        a, b = hs[i]
        if per_line:
            tk = (tw0[0][i], tw0[1][i], tw1[0][i], tw1[1][i])
            n0, o0, n1, o1 = tk if k == 2 else [_perm(v, k) for v in tk]
        else:
            tk = tw
            p = tw_perm.get(k)
            if p is None:
                p = tw_perm[k] = tuple([_perm(v, k) for v in tw])
            n0, o0, n1, o1 = p
        xa, xb = chi_ab[i]
        if k == 1:                        # kept (x, z) become (z', x') after the rotation
            xa, xb = xb, xa
        key = (k, a, tk[0], tk[1])
        m = memo[i] if i < len(memo) else None
        start = m[1] if m is not None and m[0] == key else None
        if k == 2:
            hh, xa, xb, f, F = _line(h_hat[i], xa, xb, a, b, n0, o0, n1, o1, n_sub, dt,
                                     alphas[i], h_min, chi_min, chi_max, start)
        else:
            hh, xa, xb, f, F = _line(_perm(h_hat[i], k), xa, xb, _perm(a, k), _perm(b, k),
                                     n0, o0, n1, o1, n_sub, dt, alphas[i], h_min, chi_min,
                                     chi_max, start)
            hh = _unperm(hh, k)
            if k == 1:
                xa, xb = xb, xa
        new_memo.append(((k, b, tk[2], tk[3]), F))
        out_h.append(hh)
        out_c.append((xa, xb))
        failed.append(f)
    if True in failed and all(failed):
        raise ValueError('observer diverged to non-finite values on every line; state '
                         'left unchanged (time step too large for the gains?)')
    # switching with hysteresis (observer._switch): chi is kept, expanded with h1
    hyst = 1.0 + hysteresis
    for i in range(n):
        h = hs[i][1]
        k = ks[i]
        lim = hyst * abs(h[k])
        if abs(h[0]) > lim or abs(h[1]) > lim or abs(h[2]) > lim:
            av = list(map(abs, h))
            best = av.index(max(av))
            c = chi_lines([h], [k], [out_c[i]])[0]
            o = _OTHERS[best]
            out_c[i] = (c[o[0]], c[o[1]])
            ks[i] = best
    return out_h, out_c, ks, failed, new_memo


# --- pseudo-inverses (law.pinv semantics: singular values below
#     max(rcond * sigma_max, atol) are zero) ---------------------------------------------

def pinv_rows2(j0, j1, rcond, atol):
    """Pseudo-inverse of the 2x3 matrix with rows j0, j1; returns its two columns.

    Gram-Schmidt on the rows (a QR of J^T, the longer row first), so the rank decision and
    the inverse cost cond(J) eps, not cond(J)^2 eps as through J J^T.
    """
    n0 = math.sqrt(j0[0] * j0[0] + j0[1] * j0[1] + j0[2] * j0[2])
    n1 = math.sqrt(j1[0] * j1[0] + j1[1] * j1[1] + j1[2] * j1[2])
    swap = n1 > n0
    if swap:
        j0, j1, n0, n1 = j1, j0, n1, n0
    if n0 <= atol:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    q0, q1, q2 = j0[0] / n0, j0[1] / n0, j0[2] / n0
    r01 = q0 * j1[0] + q1 * j1[1] + q2 * j1[2]
    w0, w1, w2 = j1[0] - r01 * q0, j1[1] - r01 * q1, j1[2] - r01 * q2
    r11 = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    # singular values of R = [[n0, r01], [0, r11]] (J = R^T Q^T)
    f = n0 * n0 + r01 * r01 + r11 * r11
    det = n0 * r11
    s_max = math.sqrt(0.5 * (f + math.sqrt(max(f * f - 4.0 * det * det, 0.0))))
    s_min = det / s_max
    if s_min > max(rcond * s_max, atol):
        # J^+ = Q R^-T
        a = r01 / (n0 * r11 * r11)
        c0 = (q0 / n0 - a * w0, q1 / n0 - a * w1, q2 / n0 - a * w2)
        b = 1.0 / (r11 * r11)
        c1 = (b * w0, b * w1, b * w2)
    else:
        # rank 1: J^+ = v u^T / s, u the top eigenvector of J J^T = R^T R, v = J^T u / s
        t = s_max * s_max
        m00, m01, m11 = n0 * n0, n0 * r01, r01 * r01 + r11 * r11
        ua, ub = (m01, t - m00) if abs(t - m00) > abs(t - m11) else (t - m11, m01)
        un = math.hypot(ua, ub)
        ua, ub = (ua / un, ub / un) if un > 0.0 else (1.0, 0.0)
        va = (n0 * ua + r01 * ub) / t
        vb = ub / t
        v0, v1, v2 = va * q0 + vb * w0, va * q1 + vb * w1, va * q2 + vb * w2
        c0 = (v0 * ua, v1 * ua, v2 * ua)
        c1 = (v0 * ub, v1 * ub, v2 * ub)
    return (c1, c0) if swap else (c0, c1)


def _pinv_rank1(j, c, atol):
    """Pseudo-inverse of the rank-1 2x3 matrix [j^T; c j^T]; returns its two columns.

    J = u s v^T with s = |j| sqrt(1 + c^2): J^+ = j [1, c] / (|j|^2 (1 + c^2)), zero if
    s <= atol (law.pinv's cutoff).
    """
    n2 = (j[0] * j[0] + j[1] * j[1] + j[2] * j[2]) * (1.0 + c * c)
    if not n2 > atol * atol:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    a = 1.0 / n2
    c0 = (j[0] * a, j[1] * a, j[2] * a)
    return c0, (c * c0[0], c * c0[1], c * c0[2])


def _inv3(m00, m01, m02, m11, m12, m22):
    """Inverse of a symmetric 3x3 matrix by the adjugate (6 unique entries in and out)."""
    A = m11 * m22 - m12 * m12
    B = m12 * m02 - m01 * m22
    C = m01 * m12 - m11 * m02
    det = m00 * A + m01 * B + m02 * C
    return (A / det, B / det, C / det, (m00 * m22 - m02 * m02) / det,
            (m02 * m01 - m00 * m12) / det, (m00 * m11 - m01 * m01) / det)


def _eigvec(m00, m01, m02, m11, m12, m22, lam):
    """Return the unit eigenvector of a symmetric 3x3 matrix for a simple eigenvalue lam."""
    a0, a1, a2 = m00 - lam, m11 - lam, m22 - lam
    best, bn = (1.0, 0.0, 0.0), 0.0
    for c in ((m01 * m12 - m02 * a1, m02 * m01 - a0 * m12, a0 * a1 - m01 * m01),
              (m01 * a2 - m02 * m12, m02 * m02 - a0 * a2, a0 * m12 - m01 * m02),
              (a1 * a2 - m12 * m12, m12 * m02 - m01 * a2, m01 * m12 - a1 * m02)):
        n = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        if n > bn:
            best, bn = c, n
    n = math.sqrt(bn) if bn > 0.0 else 1.0
    return best[0] / n, best[1] / n, best[2] / n


def pinv_sym3(m00, m01, m02, m11, m12, m22, rcond, atol):
    """Pseudo-inverse of a symmetric positive semi-definite 3x3 matrix (6 unique entries).

    Eigenvalues in closed form (trigonometric); directions of eigenvalues under the cutoff
    are removed before inverting the rest.
    """
    e1, e2, e3, scalar = _eigvals_sym3(m00, m01, m02, m11, m12, m22)
    if scalar:                                    # a multiple of I
        return (1.0 / e1, 0.0, 0.0, 1.0 / e1, 0.0, 1.0 / e1) if e1 > atol else (0.0,) * 6
    cut = max(rcond * abs(e1), atol)
    if e3 > cut:
        return _inv3(m00, m01, m02, m11, m12, m22)
    if e1 <= cut:
        return (0.0,) * 6
    if e2 <= cut:                                 # rank 1: v v^T / e1
        v0, v1, v2 = _eigvec(m00, m01, m02, m11, m12, m22, e1)
        s = 1.0 / e1
        return (s * v0 * v0, s * v0 * v1, s * v0 * v2, s * v1 * v1, s * v1 * v2, s * v2 * v2)
    # rank 2: give the null direction n eigenvalue 1, invert, take n n^T off again
    n0, n1, n2 = _eigvec(m00, m01, m02, m11, m12, m22, e3)
    lo = e3 - 1.0
    i00, i01, i02, i11, i12, i22 = _inv3(m00 - lo * n0 * n0, m01 - lo * n0 * n1,
                                         m02 - lo * n0 * n2, m11 - lo * n1 * n1,
                                         m12 - lo * n1 * n2, m22 - lo * n2 * n2)
    return (i00 - n0 * n0, i01 - n0 * n1, i02 - n0 * n2, i11 - n1 * n1, i12 - n1 * n2,
            i22 - n2 * n2)


def _top_eig2(m00, m01, m11):
    """Top eigenvalue, gap to the other and unit eigenvector of [[m00, m01], [m01, m11]]."""
    r = math.hypot(0.5 * (m00 - m11), m01)
    lam = 0.5 * (m00 + m11) + r
    a, b = (m01, lam - m00), (lam - m11, m01)
    v = a if a[0] * a[0] + a[1] * a[1] >= b[0] * b[0] + b[1] * b[1] else b
    n = math.hypot(v[0], v[1])
    return lam, 2.0 * r, ((v[0] / n, v[1] / n, 0.0) if n > 0.0 else (1.0, 0.0, 0.0))


def _top_eig3(m00, m01, m02, m11, m12, m22):
    """Top eigenvalue, gap to the next and unit eigenvector of a symmetric 3x3 matrix.

    Eigenvalues by :func:`_eigvals_sym3`; the eigenvector by :func:`_eigvec`.
    """
    e1, e2, _, scalar = _eigvals_sym3(m00, m01, m02, m11, m12, m22)
    if scalar:
        return e1, 0.0, (1.0, 0.0, 0.0)
    return e1, e1 - e2, _eigvec(m00, m01, m02, m11, m12, m22, e1)


def _eigvals_sym3(m00, m01, m02, m11, m12, m22):
    """Eigenvalues e1 >= e2 >= e3 of a symmetric 3x3 matrix, and whether it is a multiple of I.

    The trigonometric (Smith) method: no iteration, no allocation. For a multiple of I
    (spread p at round-off of the mean q) the three are q and the flag is True.
    """
    p1 = m01 * m01 + m02 * m02 + m12 * m12
    q = (m00 + m11 + m22) / 3.0
    a0, a1, a2 = m00 - q, m11 - q, m22 - q
    p = math.sqrt((a0 * a0 + a1 * a1 + a2 * a2 + 2.0 * p1) / 6.0)
    if p <= 1e-15 * abs(q) or p == 0.0:
        return q, q, q, True
    det = (a0 * (a1 * a2 - m12 * m12) - m01 * (m01 * a2 - m12 * m02)
           + m02 * (m01 * m12 - a1 * m02)) / (p * p * p)
    phi = math.acos(min(1.0, max(-1.0, 0.5 * det))) / 3.0
    e1 = q + 2.0 * p * math.cos(phi)
    e3 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return e1, 3.0 * q - e1 - e3, e3, False


def info_objective(info, power, floor):
    """law.info_objective on floats: (mean (lam_i + floor)^-p)^(-1/p)."""
    return (sum((v + floor) ** -power for v in info) / len(info)) ** (-1.0 / power)


def _information_step(ah, info, u, n_lin, nu_max, power, floor, tau, known, sigma0):
    """u_dot of the information law on floats (ActiveLaw._information_step); u padded to 3.

    ah: A^T h_i per line (padded 3-tuples), info: the lines' information levels (>= 0);
    ``known``: equal weights, and the mean rate held at sigma0 instead of driving at nu_max.
    """
    if known:
        r = [1.0] * len(info)
    else:
        x = [v + floor for v in info]
        m = min(x)
        r = [(m / v) ** (power + 1.0) for v in x]
    sr = sum(r)
    M00 = M01 = M02 = M11 = M12 = M22 = 0.0
    for (a0, a1, a2), ri in zip(ah, r):
        w = ri / sr
        M00 += w * a0 * a0
        M01 += w * a0 * a1
        M02 += w * a0 * a2
        M11 += w * a1 * a1
        M12 += w * a1 * a2
        M22 += w * a2 * a2
    mx = max(abs(M00), abs(M01), abs(M02), abs(M11), abs(M12), abs(M22))
    if len(ah) == 1:                          # rank 1: e = A^T h / |A^T h|
        a = ah[0]
        gap = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
        n = math.sqrt(gap)
        e = (a[0] / n, a[1] / n, a[2] / n) if n > 0.0 else (1.0, 0.0, 0.0)
    elif n_lin == 2:
        _, gap, e = _top_eig2(M00, M01, M11)
    else:
        _, gap, e = _top_eig3(M00, M01, M02, M11, M12, M22)
    u0, u1, u2 = u
    un = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if gap <= 1e-9 * max(mx, 1e-300) and un > 0.0:
        e = (u0 / un, u1 / un, u2 / un)
    if e[0] * u0 + e[1] * u1 + e[2] * u2 < 0.0:
        e = (-e[0], -e[1], -e[2])
    speed = nu_max
    if known:
        Me = (M00 * e[0] + M01 * e[1] + M02 * e[2], M01 * e[0] + M11 * e[1] + M12 * e[2],
              M02 * e[0] + M12 * e[1] + M22 * e[2])
        rate = e[0] * Me[0] + e[1] * Me[1] + e[2] * Me[2]
        speed = min(nu_max, math.sqrt(sigma0 / max(rate, 1e-300)))
    d = [speed * e[0] - u0, speed * e[1] - u1, speed * e[2] - u2]
    if un >= (1 - 1e-6) * nu_max and speed >= nu_max:
        t0, t1, t2 = u0 / un, u1 / un, u2 / un
        c = t0 * d[0] + t1 * d[1] + t2 * d[2]
        d = [d[0] - c * t0, d[1] - c * t1, d[2] - c * t2]
    return [v / tau for v in d]


def law_command(h, chi, ks, u, P, Q, S, k1, k2, sigma_des, sign, ff, nu_max, nu_dot_max,
                rcond, atol, mode=0, info=None, ip=None):
    """ActiveLaw.command for the N lines of one camera; see :mod:`law`.

    h, chi: lists of unit and of finite 3-vectors (checked by the caller); ks: eliminated
    indices (None: argmax |h|); u: u_lin padded
    to 3 entries; P, Q, S: the actuation maps padded to 3x3 (zero columns), row-major
    9-tuples. Zero padding is exact: padded columns give zero rows and columns in G and J,
    which the pseudo-inverses leave at zero. ``mode``: 0 the eigenvalue law (bounded or
    paper by ``sign``), 1 passive (u_dot = 0), 2 information (``info``: the lines' levels,
    ``ip``: (n_lin, power, floor, target, tau, known already); known once the soft minimum
    of ``info`` reached target: the weighted rate is then held at sigma_des[0]).
    Returns (nu, omega, u_ang, u_dot, sigma2, (J0, J1), h_dot per line, known), u_ang and
    u_dot padded to 3.
    """
    if ks is None:
        ks = [a.index(max(a)) for a in (list(map(abs, v)) for v in h)]
    P00, P01, P02, P10, P11, P12, P20, P21, P22 = P
    Q00, Q01, Q02, Q10, Q11, Q12, Q20, Q21, Q22 = Q
    S00, S01, S02, S10, S11, S12, S20, S21, S22 = S
    N = len(h)
    eye = P == _I3 and S == _I3 and not any(Q)          # 6 dof: g = h, q = 0, S^T v = v
    # G = sum_i B_ang^T B_ang, M = sum_i B_ang^T B_lin (module docstring), symmetric G
    if eye:
        G00 = G11 = G22 = float(N)
        G01 = G02 = G12 = 0.0
    else:
        G00 = N * (S00 * S00 + S10 * S10 + S20 * S20)
        G01 = N * (S00 * S01 + S10 * S11 + S20 * S21)
        G02 = N * (S00 * S02 + S10 * S12 + S20 * S22)
        G11 = N * (S01 * S01 + S11 * S11 + S21 * S21)
        G12 = N * (S01 * S02 + S11 * S12 + S21 * S22)
        G22 = N * (S02 * S02 + S12 * S12 + S22 * S22)
    M0 = M1 = M2 = M3 = M4 = M5 = M6 = M7 = M8 = 0.0
    terms = []
    for (hx, hy, hz), (cx, cy, cz) in zip(h, chi):
        x0, x1, x2 = hy * cz - hz * cy, hz * cx - hx * cz, hx * cy - hy * cx     # h x chi
        m0, m1, m2 = hy * x2 - hz * x1, hz * x0 - hx * x2, hx * x1 - hy * x0   # h x (h x chi)
        if eye:
            g0, g1, g2 = hx, hy, hz
            q = _ZERO3
            G00 -= hx * hx
            G01 -= hx * hy
            G02 -= hx * hz
            G11 -= hy * hy
            G12 -= hy * hz
            G22 -= hz * hz
            r0, r1, r2 = m0, m1, m2
        else:
            n2 = x0 * x0 + x1 * x1 + x2 * x2
            g0, g1, g2 = (P00 * hx + P10 * hy + P20 * hz, P01 * hx + P11 * hy + P21 * hz,
                          P02 * hx + P12 * hy + P22 * hz)
            q = (Q00 * hx + Q10 * hy + Q20 * hz, Q01 * hx + Q11 * hy + Q21 * hz,
                 Q02 * hx + Q12 * hy + Q22 * hz)
            sh0, sh1, sh2 = (S00 * hx + S10 * hy + S20 * hz, S01 * hx + S11 * hy + S21 * hz,
                             S02 * hx + S12 * hy + S22 * hz)
            sm0, sm1, sm2 = (S00 * m0 + S10 * m1 + S20 * m2, S01 * m0 + S11 * m1 + S21 * m2,
                             S02 * m0 + S12 * m1 + S22 * m2)
            q0, q1, q2 = q
            G00 += -sh0 * sh0 + 2.0 * sm0 * q0 + n2 * q0 * q0
            G01 += -sh0 * sh1 + sm0 * q1 + q0 * sm1 + n2 * q0 * q1
            G02 += -sh0 * sh2 + sm0 * q2 + q0 * sm2 + n2 * q0 * q2
            G11 += -sh1 * sh1 + 2.0 * sm1 * q1 + n2 * q1 * q1
            G12 += -sh1 * sh2 + sm1 * q2 + q1 * sm2 + n2 * q1 * q2
            G22 += -sh2 * sh2 + 2.0 * sm2 * q2 + n2 * q2 * q2
            r0, r1, r2 = sm0 + n2 * q0, sm1 + n2 * q1, sm2 + n2 * q2
        M0 += r0 * g0
        M1 += r0 * g1
        M2 += r0 * g2
        M3 += r1 * g0
        M4 += r1 * g1
        M5 += r1 * g2
        M6 += r2 * g0
        M7 += r2 * g1
        M8 += r2 * g2
        terms.append(((g0, g1, g2), q, x0, x1, x2))
    # least-squares hold of the normals: u_ang = C u_lin, C = -G^+ M
    if N == 1 and eye:
        # one line in 6 dof: G = I - h h^T is its own pseudo-inverse and M = m h^T with
        # m = h x (h x chi) orthogonal to h, so C = -G^+ M = -M (omega = (nu^T h) chi_perp)
        C = (-M0, -M1, -M2, -M3, -M4, -M5, -M6, -M7, -M8)
    else:
        a00, a01, a02, a11, a12, a22 = pinv_sym3(G00, G01, G02, G11, G12, G22, rcond, atol)
        C = (-(a00 * M0 + a01 * M3 + a02 * M6), -(a00 * M1 + a01 * M4 + a02 * M7),
             -(a00 * M2 + a01 * M5 + a02 * M8),
             -(a01 * M0 + a11 * M3 + a12 * M6), -(a01 * M1 + a11 * M4 + a12 * M7),
             -(a01 * M2 + a11 * M5 + a12 * M8),
             -(a02 * M0 + a12 * M3 + a22 * M6), -(a02 * M1 + a12 * M4 + a22 * M7),
             -(a02 * M2 + a12 * M5 + a22 * M8))
    u0, u1, u2 = u
    w0 = C[0] * u0 + C[1] * u1 + C[2] * u2
    w1 = C[3] * u0 + C[4] * u1 + C[5] * u2
    w2 = C[6] * u0 + C[7] * u1 + C[8] * u2
    if eye:
        nu0, nu1, nu2, om0, om1, om2 = u0, u1, u2, w0, w1, w2
    else:
        nu0 = P00 * u0 + P01 * u1 + P02 * u2 + Q00 * w0 + Q01 * w1 + Q02 * w2
        nu1 = P10 * u0 + P11 * u1 + P12 * u2 + Q10 * w0 + Q11 * w1 + Q12 * w2
        nu2 = P20 * u0 + P21 * u1 + P22 * u2 + Q20 * w0 + Q21 * w1 + Q22 * w2
        om0 = S00 * w0 + S01 * w1 + S02 * w2
        om1 = S10 * w0 + S11 * w1 + S12 * w2
        om2 = S20 * w0 + S21 * w1 + S22 * w2
    # mean eigenvalues, mean Jacobian w.r.t. u_lin (J_nu A, h^T A = g + C^T q), drift
    s1 = s2 = dr0 = dr1 = 0.0
    J00 = J01 = J02 = J10 = J11 = J12 = 0.0
    h_dot = []
    ah = []                                   # A^T h_i = d (nu^T h_i) / d u_lin
    for (hx, hy, hz), k, (g, q, x0, x1, x2) in zip(h, ks, terms):
        p = nu0 * hx + nu1 * hy + nu2 * hz
        hk = hx if k == 0 else (hy if k == 1 else hz)
        ihk2 = 1.0 / (hk * hk)
        pp = p * p
        s1 += pp
        s2 += pp * ihk2
        tp = 2.0 * p
        if eye:
            a = (hx, hy, hz)
        else:
            q0, q1, q2 = q
            a = (g[0] + C[0] * q0 + C[3] * q1 + C[6] * q2,
                 g[1] + C[1] * q0 + C[4] * q1 + C[7] * q2,
                 g[2] + C[2] * q0 + C[5] * q1 + C[8] * q2)
        ah.append(a)
        t0, t1, t2 = tp * a[0], tp * a[1], tp * a[2]
        J00 += t0
        J01 += t1
        J02 += t2
        J10 += t0 * ihk2
        J11 += t1 * ihk2
        J12 += t2 * ihk2
        hd = (p * x0 + om1 * hz - om2 * hy, p * x1 + om2 * hx - om0 * hz,
              p * x2 + om0 * hy - om1 * hx)
        h_dot.append(hd)
        d1 = tp * (nu0 * hd[0] + nu1 * hd[1] + nu2 * hd[2])
        dr0 += d1
        dr1 += d1 * ihk2 - tp * p * ihk2 / hk * hd[k]
    inv_n = 1.0 / N
    sigma2 = (s1 * inv_n, s2 * inv_n)
    J0 = (J00 * inv_n, J01 * inv_n, J02 * inv_n)
    J1 = (J10 * inv_n, J11 * inv_n, J12 * inv_n)
    known = False
    if mode:
        if mode == 1:
            ud = [0.0, 0.0, 0.0]
        else:
            n_lin, power, floor, target, tau, known = ip
            known = known or info_objective(info, power, floor) >= target
            ud = _information_step(ah, info, u, n_lin, nu_max, power, floor, tau, known,
                                   sigma_des[0])
        nrm = math.sqrt(ud[0] * ud[0] + ud[1] * ud[1] + ud[2] * ud[2])
        sc = min(1.0, nu_dot_max / max(nrm, 1e-300))
        return ((nu0, nu1, nu2), (om0, om1, om2), (w0, w1, w2),
                (ud[0] * sc, ud[1] * sc, ud[2] * sc), sigma2, (J0, J1), h_dot, known)
    e0 = k1 * (sigma_des[0] - sigma2[0]) - ff * dr0 * inv_n
    e1 = k1 * (sigma_des[1] - sigma2[1]) - ff * dr1 * inv_n
    # one line: J = [1; 1/h_k^2] j^T has rank 1 by construction (module docstring of law)
    pinv2 = (lambda a, b, r, t: _pinv_rank1(a, ihk2, t)) if N == 1 else pinv_rows2
    c0, c1 = pinv2(J0, J1, rcond, atol)
    # u_dot = J^+ e + s k2 (I - J^+ J) u
    ju0 = J0[0] * u0 + J0[1] * u1 + J0[2] * u2
    ju1 = J1[0] * u0 + J1[1] * u1 + J1[2] * u2
    sk = sign * k2
    ud = [c0[j] * e0 + c1[j] * e1 + sk * (u[j] - c0[j] * ju0 - c1[j] * ju1) for j in range(3)]
    if math.isfinite(nu_max):
        nrm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if nrm >= (1 - 1e-6) * nu_max and u0 * ud[0] + u1 * ud[1] + u2 * ud[2] > 0:
            # on the speed limit: the regulation restricted to the tangent plane
            n = max(nrm, 1e-300)
            v0, v1, v2 = u0 / n, u1 / n, u2 / n
            jw0 = J0[0] * v0 + J0[1] * v1 + J0[2] * v2
            jw1 = J1[0] * v0 + J1[1] * v1 + J1[2] * v2
            t0, t1 = pinv2((J0[0] - jw0 * v0, J0[1] - jw0 * v1, J0[2] - jw0 * v2),
                           (J1[0] - jw1 * v0, J1[1] - jw1 * v1, J1[2] - jw1 * v2),
                           rcond, atol)
            y = [t0[j] * e0 + t1[j] * e1 for j in range(3)]
            vy = v0 * y[0] + v1 * y[1] + v2 * y[2]
            ud = [y[0] - vy * v0, y[1] - vy * v1, y[2] - vy * v2]
    nrm = math.sqrt(ud[0] * ud[0] + ud[1] * ud[1] + ud[2] * ud[2])
    sc = min(1.0, nu_dot_max / max(nrm, 1e-300))
    return ((nu0, nu1, nu2), (om0, om1, om2), (w0, w1, w2),
            (ud[0] * sc, ud[1] * sc, ud[2] * sc), sigma2, (J0, J1), h_dot, known)


def chi_lines(h_hat, ks, chi_ab):
    """Full chi per line (eq. chiz) from the kept coordinates, expanded with h_hat / |h_hat|."""
    out = []
    for (x, y, z), k, (xa, xb) in zip(h_hat, ks, chi_ab):
        # chi_k = -(h_a chi_a + h_b chi_b) / h_k is scale-free in h: no normalising needed
        if k == 2:
            out.append((xa, xb, -(x * xa + y * xb) / z))
        elif k == 1:
            out.append((xa, -(x * xa + z * xb) / y, xb))
        else:
            out.append((-(y * xa + z * xb) / x, xa, xb))
    return out


def estimate_lines(h_hat, ks, chi_ab):
    """Binormalized estimate per line: d = chi / |chi|, l = 1 / |chi|, h = h_hat / |h_hat|.

    Lists (d, l, h, chi), chi as :func:`chi_lines`; ValueError if a |chi| is zero or not
    finite (as dynamics.line_from_chi).
    """
    ds, ls, hs = [], [], []
    chi = chi_lines(h_hat, ks, chi_ab)
    for (x, y, z), c in zip(h_hat, chi):
        n = math.sqrt(x * x + y * y + z * z)
        hs.append((x / n, y / n, z / n))
        m = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        if not (m >= 1e-12 and math.isfinite(m)):
            raise ValueError('chi has zero norm (line at infinity) or is not finite')
        ds.append((c[0] / m, c[1] / m, c[2] / m))
        ls.append(1.0 / m)
    return ds, ls, hs, chi


def eigenvalues(nu, h, ks):
    """[sigma_1^2, sigma_2^2] of Omega Omega^T per line, law.eigenvalues on floats.

    nu: one twist for all lines; h, ks: per-line normals and eliminated indices.
    """
    out = []
    for hv, k in zip(h, ks):
        p = nu[0] * hv[0] + nu[1] * hv[1] + nu[2] * hv[2]
        p2 = p * p
        out.append((p2, p2 / (hv[k] * hv[k])))
    return out
