"""Scalar per-line kernels of the line filter: propagation and Kalman update on Python floats.

One normals message carries a few lines; on 4x4 matrices a numpy call costs far more than its
arithmetic (as for :mod:`kernels`). These functions evaluate, for one line, the same formulas
as the numpy reference :mod:`line_model` (:func:`line_model.transform` with its Jacobian,
:func:`line_model.residual`, :func:`line_model.retract`), written out with the structure of
the Jacobians:

* state: a list of 27 floats, [h (3), b1 (3), b2 (3), c1, c2, P (16, row-major)] -- the chart
  (Q = [h, b1, b2], c) of :mod:`line_model` and its covariance;
* F = d(delta_B)/d(delta_A) from b^T dn_j = b^T dh_j - w_j^T (b x tau), tau = R^T t, for
  b in (b1_B, b2_B, h_B) and the columns w_j = R^T dchi_j, dh_j of the chart;
* G = d(delta_B)/d(eps) from n_B = |n_B| h_B: with y_b = b x d_B, the rows are
  (-y_b2 / lam, -b1_B), (y_b1 / lam, -b2_B), (-c1_B y_h / lam, y_b1 / lam),
  (-c2_B y_h / lam, y_b2 / lam) for (eps_rho, eps_omega);
* the pose noise enters as a sum of rank-one terms var_j (G m_j)(G m_j)^T
  (:meth:`dead_reckoning.DeadReckoner.pose_noise_factors`);
* the update uses H = |mu_1| [[0, 1, 0, 0], [-1, 0, 0, 0]] and P <- P - K S K^T.

test/test_line_filter.py checks them against :mod:`line_model` to round-off.
"""

import math

from .line_model import N_MIN

#: Index of P (row-major 4x4) in the state list.
P0 = 11


def new_state(h, b1, c1, c2, p_diag):
    """Return the state of a line: basis [h, b1, h x b1], c = (c1, c2), P = diag(p_diag)."""
    b2 = (h[1] * b1[2] - h[2] * b1[1], h[2] * b1[0] - h[0] * b1[2], h[0] * b1[1] - h[1] * b1[0])
    P = [0.0] * 16
    for i in range(4):
        P[5 * i] = p_diag[i]
    return [*h, *b1, *b2, c1, c2, *P]


def basis_from(h, ref):
    """Return b1: ``ref`` projected orthogonal to h, unit (camera x or y if degenerate)."""
    for r in (ref, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)):
        k = r[0] * h[0] + r[1] * h[1] + r[2] * h[2]
        u = (r[0] - k * h[0], r[1] - k * h[1], r[2] - k * h[2])
        n = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        if n > 0.3:
            return (u[0] / n, u[1] / n, u[2] / n)
    raise ValueError('h has no orthogonal reference')       # pragma: no cover


def propagate(s, R, tau, factors, marginal=True):
    """Carry state ``s`` (in place) into camera B at pose (R, t) of A; tau = R^T t.

    R: row-major 9-tuple; ``factors``: iterable of (var, (m_rho, m_omega) 6-tuple) rank-one
    terms of the pose-noise covariance. Returns (F, gs): F = d(delta_B)/d(delta_A) as four
    rows, gs the column G m_j of each factor (4-tuples, in the order of ``factors``) -- what
    the cross-covariances of lines seen by the same camera need -- or None (state unchanged)
    if the line passes through camera B's centre. Without ``marginal`` the state's own P is
    left as it was (the caller carries a joint covariance).
    """
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = R
    c1, c2 = s[9], s[10]
    # R^T columns
    x, y, z = s[0], s[1], s[2]
    hh = (r0 * x + r3 * y + r6 * z, r1 * x + r4 * y + r7 * z, r2 * x + r5 * y + r8 * z)
    x, y, z = s[3], s[4], s[5]
    b1h = (r0 * x + r3 * y + r6 * z, r1 * x + r4 * y + r7 * z, r2 * x + r5 * y + r8 * z)
    x, y, z = s[6], s[7], s[8]
    b2h = (r0 * x + r3 * y + r6 * z, r1 * x + r4 * y + r7 * z, r2 * x + r5 * y + r8 * z)
    dB = (c1 * b1h[0] + c2 * b2h[0], c1 * b1h[1] + c2 * b2h[1], c1 * b1h[2] + c2 * b2h[2])
    t0, t1, t2 = tau
    n = (hh[0] - (t1 * dB[2] - t2 * dB[1]), hh[1] - (t2 * dB[0] - t0 * dB[2]),
         hh[2] - (t0 * dB[1] - t1 * dB[0]))
    lam = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    if not lam >= N_MIN:
        return None
    il = 1.0 / lam
    hB = (n[0] * il, n[1] * il, n[2] * il)
    k = hB[0] * b1h[0] + hB[1] * b1h[1] + hB[2] * b1h[2]
    u = (b1h[0] - k * hB[0], b1h[1] - k * hB[1], b1h[2] - k * hB[2])
    n1 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    if n1 < 0.5:
        k = hB[0] * b2h[0] + hB[1] * b2h[1] + hB[2] * b2h[2]
        v = (b2h[0] - k * hB[0], b2h[1] - k * hB[1], b2h[2] - k * hB[2])
        u = (v[1] * hB[2] - v[2] * hB[1], v[2] * hB[0] - v[0] * hB[2],
             v[0] * hB[1] - v[1] * hB[0])
        n1 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    n1 = 1.0 / math.sqrt(n1)
    b1B = (u[0] * n1, u[1] * n1, u[2] * n1)
    b2B = (hB[1] * b1B[2] - hB[2] * b1B[1], hB[2] * b1B[0] - hB[0] * b1B[2],
           hB[0] * b1B[1] - hB[1] * b1B[0])
    cB1 = (b1B[0] * dB[0] + b1B[1] * dB[1] + b1B[2] * dB[2]) * il
    cB2 = (b2B[0] * dB[0] + b2B[1] * dB[1] + b2B[2] * dB[2]) * il
    # b^T dn_j and b^T dd_j for b in (b1B, b2B, hB) (module docstring), written out
    x_h, x_1, x_2, _, p_1, p_2 = _project(hB, tau, hh, b1h, b2h)
    x_h0, x_10, x_20, q_h0, q_10, q_20 = _project(b1B, tau, hh, b1h, b2h)
    x_h1, x_11, x_21, q_h1, q_11, q_21 = _project(b2B, tau, hh, b1h, b2h)
    e0, e1 = -p_2 - c2 * x_h, p_1 + c1 * x_h          # b = hB: dn_0, dn_1
    F = (((q_21 + c2 * x_h1) * il, (-q_11 - c1 * x_h1) * il, x_11 * il, x_21 * il),
         ((-q_20 - c2 * x_h0) * il, (q_10 + c1 * x_h0) * il, -x_10 * il, -x_20 * il),
         ((c2 * q_h0 - cB1 * e0) * il, (-c1 * q_h0 - cB1 * e1) * il,
          (q_10 + cB1 * x_1) * il, (q_20 + cB1 * x_2) * il),
         ((c2 * q_h1 - cB2 * e0) * il, (-c1 * q_h1 - cB2 * e1) * il,
          (q_11 + cB2 * x_1) * il, (q_21 + cB2 * x_2) * il))
    if not marginal:
        gs = _noise_columns(factors, b1B, b2B, hB, dB, cB1, cB2, il)
        s[0:11] = (*hB, *b1B, *b2B, cB1, cB2)
        return F, gs
    # F P F^T on the upper triangle (P symmetric)
    p00, p01, p02, p03, _, p11, p12, p13, _, _, p22, p23, _, _, _, p33 = s[P0:P0 + 16]
    A = []
    for f0, f1, f2, f3 in F:
        A.append((f0 * p00 + f1 * p01 + f2 * p02 + f3 * p03,
                  f0 * p01 + f1 * p11 + f2 * p12 + f3 * p13,
                  f0 * p02 + f1 * p12 + f2 * p22 + f3 * p23,
                  f0 * p03 + f1 * p13 + f2 * p23 + f3 * p33))
    (a0, a1, a2, a3), (b0, b1, b2, b3), (e0, e1, e2, e3), (g0, g1, g2, g3) = A
    (f00, f01, f02, f03), (f10, f11, f12, f13), (f20, f21, f22, f23), (f30, f31, f32, f33) = F
    q00 = a0 * f00 + a1 * f01 + a2 * f02 + a3 * f03
    q01 = a0 * f10 + a1 * f11 + a2 * f12 + a3 * f13
    q02 = a0 * f20 + a1 * f21 + a2 * f22 + a3 * f23
    q03 = a0 * f30 + a1 * f31 + a2 * f32 + a3 * f33
    q11 = b0 * f10 + b1 * f11 + b2 * f12 + b3 * f13
    q12 = b0 * f20 + b1 * f21 + b2 * f22 + b3 * f23
    q13 = b0 * f30 + b1 * f31 + b2 * f32 + b3 * f33
    q22 = e0 * f20 + e1 * f21 + e2 * f22 + e3 * f23
    q23 = e0 * f30 + e1 * f31 + e2 * f32 + e3 * f33
    q33 = g0 * f30 + g1 * f31 + g2 * f32 + g3 * f33
    gs = _noise_columns(factors, b1B, b2B, hB, dB, cB1, cB2, il)
    for (var, _), (g0, g1, g2, g3) in zip(factors, gs):
        v0, v1, v2, v3 = var * g0, var * g1, var * g2, var * g3
        q00 += v0 * g0
        q01 += v0 * g1
        q02 += v0 * g2
        q03 += v0 * g3
        q11 += v1 * g1
        q12 += v1 * g2
        q13 += v1 * g3
        q22 += v2 * g2
        q23 += v2 * g3
        q33 += v3 * g3
    Pn = (q00, q01, q02, q03, q01, q11, q12, q13, q02, q12, q22, q23, q03, q13, q23, q33)
    s[0:11] = (*hB, *b1B, *b2B, cB1, cB2)
    s[P0:P0 + 16] = Pn
    return F, gs


def _project(b, tau, hh, b1h, b2h):
    """(b x tau)^T (hh, b1h, b2h) and b^T (hh, b1h, b2h): the terms of F for one b."""
    b0, b1, b2 = b
    t0, t1, t2 = tau
    x0, x1, x2 = b1 * t2 - b2 * t1, b2 * t0 - b0 * t2, b0 * t1 - b1 * t0
    return (x0 * hh[0] + x1 * hh[1] + x2 * hh[2], x0 * b1h[0] + x1 * b1h[1] + x2 * b1h[2],
            x0 * b2h[0] + x1 * b2h[1] + x2 * b2h[2], b0 * hh[0] + b1 * hh[1] + b2 * hh[2],
            b0 * b1h[0] + b1 * b1h[1] + b2 * b1h[2], b0 * b2h[0] + b1 * b2h[1] + b2 * b2h[2])


def _noise_columns(factors, b1B, b2B, hB, dB, cB1, cB2, il):
    """G m_j of each pose-noise factor (var_j, m_j): the rows given in the module docstring."""
    if not factors:
        return []
    y1 = (b1B[1] * dB[2] - b1B[2] * dB[1], b1B[2] * dB[0] - b1B[0] * dB[2],
          b1B[0] * dB[1] - b1B[1] * dB[0])
    y2 = (b2B[1] * dB[2] - b2B[2] * dB[1], b2B[2] * dB[0] - b2B[0] * dB[2],
          b2B[0] * dB[1] - b2B[1] * dB[0])
    yh = (hB[1] * dB[2] - hB[2] * dB[1], hB[2] * dB[0] - hB[0] * dB[2],
          hB[0] * dB[1] - hB[1] * dB[0])
    gs = []
    for _, (mr0, mr1, mr2, mw0, mw1, mw2) in factors:
        e1 = y1[0] * mr0 + y1[1] * mr1 + y1[2] * mr2
        e2 = y2[0] * mr0 + y2[1] * mr1 + y2[2] * mr2
        eh = yh[0] * mr0 + yh[1] * mr1 + yh[2] * mr2
        w1 = y1[0] * mw0 + y1[1] * mw1 + y1[2] * mw2
        w2 = y2[0] * mw0 + y2[1] * mw1 + y2[2] * mw2
        gs.append((-e2 * il - (b1B[0] * mw0 + b1B[1] * mw1 + b1B[2] * mw2),
                   e1 * il - (b2B[0] * mw0 + b2B[1] * mw1 + b2B[2] * mw2),
                   (w1 - cB1 * eh) * il, (w2 - cB2 * eh) * il))
    return gs


def update(s, hm, var_h):
    """Kalman update of state ``s`` (in place) with a measured unit normal hm.

    Returns (innovation angle (rad), normalised innovation squared). The measurement noise is
    var_h I_2 on the tangent residual.
    """
    a, ra, rb = measure(s, hm)
    P = s[P0:P0 + 16]
    # W = P H^T = a [P[:, 1], -P[:, 0]]
    W = [(a * P[4 * i + 1], -a * P[4 * i]) for i in range(4)]
    S00 = a * W[1][0] + var_h
    S01 = a * W[1][1]
    S10 = -a * W[0][0]
    S11 = -a * W[0][1] + var_h
    det = S00 * S11 - S01 * S10
    i00, i01, i10, i11 = S11 / det, -S01 / det, -S10 / det, S00 / det
    K = [(w0 * i00 + w1 * i10, w0 * i01 + w1 * i11) for w0, w1 in W]
    dl = [k0 * ra + k1 * rb for k0, k1 in K]
    for i in range(4):
        k0, k1 = K[i]
        w0, w1 = W[i]
        for j in range(i, 4):
            v = P[4 * i + j] - 0.5 * (k0 * W[j][0] + k1 * W[j][1] + K[j][0] * w0 + K[j][1] * w1)
            P[4 * i + j] = P[4 * j + i] = v
    s[P0:P0 + 16] = P
    retract(s, dl)
    nis = ra * (i00 * ra + i01 * rb) + rb * (i10 * ra + i11 * rb)
    return math.atan2(math.hypot(ra, rb), a), nis


def measure(s, hm):
    """Residual of a measured unit normal hm against state ``s``: (a, ra, rb).

    (ra, rb) = sign * (b1^T hm, b2^T hm) and a = |h^T hm|: the measurement Jacobian of the
    chart is H = a [[0, 1, 0, 0], [-1, 0, 0, 0]] and the Kalman step delta = K (ra, rb), as
    in :func:`update`.
    """
    m0, m1, m2 = hm
    mu1 = s[0] * m0 + s[1] * m1 + s[2] * m2
    mu2 = s[3] * m0 + s[4] * m1 + s[5] * m2
    mu3 = s[6] * m0 + s[7] * m1 + s[8] * m2
    if mu1 < 0:
        return -mu1, -mu2, -mu3
    return mu1, mu2, mu3


def retract(s, dl):
    """Apply a chart increment dl (4 floats) to state ``s`` in place (its P untouched).

    Q <- Q Exp([0, dl0, dl1]), c <- c + dl[2:] (:func:`line_model.retract`).
    """
    d0, d1 = dl[0], dl[1]
    th2 = d0 * d0 + d1 * d1
    if th2 < 1e-16:
        A, B = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        A, B = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    E00, E10, E20 = 1.0 - B * th2, A * d1, -A * d0
    E01, E11, E21 = -A * d1, 1.0 - B * d1 * d1, B * d0 * d1
    E02, E12, E22 = A * d0, B * d0 * d1, 1.0 - B * d0 * d0
    h0, h1, h2, p0, p1, p2, q0, q1, q2, c1, c2 = s[0:11]      # h, b1, b2, c
    s[0:11] = (E00 * h0 + E10 * p0 + E20 * q0, E00 * h1 + E10 * p1 + E20 * q1,
               E00 * h2 + E10 * p2 + E20 * q2,
               E01 * h0 + E11 * p0 + E21 * q0, E01 * h1 + E11 * p1 + E21 * q1,
               E01 * h2 + E11 * p2 + E21 * q2,
               E02 * h0 + E12 * p0 + E22 * q0, E02 * h1 + E12 * p1 + E22 * q1,
               E02 * h2 + E12 * p2 + E22 * q2, c1 + dl[2], c2 + dl[3])


def finite(s):
    """Return True if every entry of the state is finite."""
    return math.isfinite(sum(s))
