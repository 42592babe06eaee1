"""The information limit of the closed loop: causal MAP of the lines and every odometry twist.

Run standalone: ``python bench/map_limit.py [--seeds 1 20] [--lines 1] [--times ...]``.

Issue 11, item 4 asks that the closed loop with ``method: filter`` meet the bounds at least as
fast as with the observer. On one line and seeds 1 and 20 the observer is first
(test/test_closed_loop_methods.py). This script asks whether any estimator could have been: at
a stamp t it fits, by Gauss-Newton, everything the loop measured up to t --

* each line's 4 dof in the odometry frame (a chart around the true line: GN converges to the
  stationary point whatever the start; the truth only makes it the one near the truth),
* every odometry sample's planar twist (vx, vy, wz) as an unknown with the prior the
  simulation's noise implies: measured value, std ``odom_noise`` |measured| per component (a
  component measured exactly 0 is exactly 0: the simulation scales the true twist),
* the camera poses integrated from those twists (linear interpolation between samples,
  midpoint steps, the origin at t = 0 exact), the extrinsic known,
* each measured normal against the predicted one, residual in the measured normal's tangent
  plane, std ``normal_noise`` per axis (the simulation's :func:`perturb_normals`),

-- the maximum a posteriori estimate given the data up to t with the simulation's own noise
model (no prior on the lines, as the filter's prior is almost flat). Its line in the camera
frame at t is the best causal estimate at t; its error is printed beside the observer's and
the filter's at the same stamp of the same loop. Where this MAP is still above the threshold
at the stamp from which the observer stays below it, no estimator that uses the data
optimally converges as early: the observer is lucky on that noise draw.

The Jacobian: numerically through the poses (7 inputs per normal: a line's chart and the
pose), and numerically of the poses with respect to the twists (cheap planar integration),
combined by the chain rule.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines import params as schema  # noqa: E402
from active_sfm_lines.core.geometry import binormalized_from_euclidean, line_error  # noqa: E402
from active_sfm_lines.core.metrics import convergence_time  # noqa: E402
from active_sfm_lines.sim import closed_loop as loop  # noqa: E402

THRESHOLD = 0.01


def closed_loop(n_lines, seed, duration, world=None, **est):
    """Run the loop of test/test_closed_loop_methods.py: node defaults, ``est`` overriding."""
    p = dict(schema.defaults('estimator'), **est)
    cd = schema.defaults('controller')
    return loop.closed_loop(n_lines, seed, duration,
                            {q.name: p[q.name] for q in schema.ESTIMATOR_CORE},
                            {q.name: cd[q.name] for q in schema.CONTROLLER_CORE}, world=world)


def _yaw(y):
    c, s = np.cos(y), np.sin(y)
    z, o = np.zeros_like(y), np.ones_like(y)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


class LoopMAP:
    """The MAP of a :class:`LoopRecord`'s lines and planar twists from its data up to ``t_end``."""

    def __init__(self, rec, t_end, normal_noise, odom_noise):
        od_t = np.array([o[0] for o in rec.odom])
        keep = od_t <= t_end + 1e-9
        self.t_odom = od_t[keep]
        self.u_meas = np.array([[o[1][0], o[1][1], o[2][2]] for o in rec.odom])[keep]
        nt = rec.t
        self.n_used = int(np.sum(nt <= t_end + 1e-9))
        self.t_norm = nt[:self.n_used]
        self.h_meas = np.array([h for _, _, h in rec.normals[:self.n_used]])   # (T, N, 3)
        self.free = np.abs(self.u_meas) > 0
        self.u_std = odom_noise * np.abs(self.u_meas[self.free])
        self.normal_noise = float(normal_noise)
        self.grid = np.unique(np.concatenate([self.t_odom, self.t_norm]))
        self.at_norm = np.searchsorted(self.grid, self.t_norm)
        k = np.clip(np.searchsorted(self.t_odom, self.grid, side='right') - 1, 0,
                    len(self.t_odom) - 2)
        self.k, self.a = k, (self.grid - self.t_odom[k]) / (self.t_odom[k + 1] - self.t_odom[k])
        ext = rec.world.extrinsic
        self.eR, self.et = ext.R, ext.t
        self.d0 = rec.world.d_w.copy()                       # (N, 3) true lines: the chart
        self.p0 = np.cross(rec.world.d_w, rec.world.n_w)
        e1 = np.cross(self.d0, [0.3, 0.5, 0.8])
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        self.E = np.stack([e1, np.cross(self.d0, e1)], 1)    # (N, 2, 3)
        g = np.cross(self.h_meas, [0.577, 0.577, 0.577])
        g /= np.linalg.norm(g, axis=-1, keepdims=True)
        self.B = np.stack([g, np.cross(self.h_meas, g)], -2)  # (T, N, 2, 3)
        self.n_lines = self.d0.shape[0]

    def poses(self, U):
        """Integrate twists U (P, K, 3): the planar pose at each normals stamp, (P, T, 3)."""
        ug = U[:, self.k] * (1 - self.a)[None, :, None] + U[:, self.k + 1] * self.a[None, :, None]
        dt = np.diff(self.grid)
        um = 0.5 * (ug[:, 1:] + ug[:, :-1])
        dyaw = um[..., 2] * dt
        yaw = np.concatenate([np.zeros((U.shape[0], 1)), np.cumsum(dyaw, 1)], 1)
        ym = yaw[:, :-1] + 0.5 * dyaw
        c, s = np.cos(ym), np.sin(ym)
        x = np.concatenate([np.zeros((U.shape[0], 1)),
                            np.cumsum((c * um[..., 0] - s * um[..., 1]) * dt, 1)], 1)
        y = np.concatenate([np.zeros((U.shape[0], 1)),
                            np.cumsum((s * um[..., 0] + c * um[..., 1]) * dt, 1)], 1)
        return np.stack([yaw, x, y], -1)[:, self.at_norm]

    def lines_in_camera(self, theta, pose):
        """Return (d_c, m_c), (..., T, N, 3), for charts theta (..., N, 4), poses (..., T, 3)."""
        d = self.d0 + theta[..., 0:1] * self.E[:, 0] + theta[..., 1:2] * self.E[:, 1]
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        p = self.p0 + theta[..., 2:3] * self.E[:, 0] + theta[..., 3:4] * self.E[:, 1]
        m = np.cross(p, d)
        Rb = _yaw(pose[..., 0])
        Rwc = Rb @ self.eR
        twc = Rb @ self.et
        twc[..., :2] += pose[..., 1:]
        dc = np.einsum('...ji,...nj->...ni', Rwc, d[..., None, :, :])
        mc = np.einsum('...ji,...nj->...ni', Rwc,
                       m[..., None, :, :] - np.cross(twc[..., None, :], d[..., None, :, :]))
        return dc, mc

    def normal_residuals(self, theta, pose):
        """Return the tangent residuals / normal_noise, (..., T, N, 2)."""
        _, mc = self.lines_in_camera(theta, pose)
        h = mc / np.linalg.norm(mc, axis=-1, keepdims=True)
        s = np.sign(np.sum(h * self.h_meas, -1))[..., None]
        return np.einsum('tnaj,...tnj->...tna', self.B, s * h) / self.normal_noise

    def solve(self, iterations=6, eps=1e-7):
        """Gauss-Newton from the truth and the measured twists; returns (theta, twists)."""
        N, T = self.n_lines, self.n_used
        theta = np.zeros((N, 4))
        u = self.u_meas[self.free].copy()
        M = len(u)
        for _ in range(iterations):
            U = self.u_meas.copy()
            U[self.free] = u
            pose = self.poses(U[None])[0]                                    # (T, 3)
            r0 = self.normal_residuals(theta, pose)                          # (T, N, 2)
            # d r / d theta: perturb each line's 4 coordinates (lines are independent)
            Jt = np.empty((T, N, 2, 4))
            for j in range(4):
                dth = np.zeros((N, 4))
                dth[:, j] = eps
                Jt[..., j] = (self.normal_residuals(theta + dth, pose)
                              - self.normal_residuals(theta - dth, pose)) / (2 * eps)
            # d r / d pose at its own stamp
            Jp = np.empty((T, N, 2, 3))
            for j in range(3):
                dp = np.zeros(3)
                dp[j] = eps
                Jp[..., j] = (self.normal_residuals(theta, pose + dp)
                              - self.normal_residuals(theta, pose - dp)) / (2 * eps)
            # d pose / d twist: each free component perturbed alone (P = M planar integrations)
            Up = np.broadcast_to(U, (M,) + U.shape).copy()
            idx = np.argwhere(self.free)
            Up[np.arange(M), idx[:, 0], idx[:, 1]] += eps
            Dp = (self.poses(Up) - pose[None]) / eps                         # (M, T, 3)
            Ju = np.einsum('tnaj,mtj->tnam', Jp, Dp)                         # (T, N, 2, M)
            Jt_full = np.zeros((T, N, 2, N, 4))
            for n in range(N):                      # a normal depends on its own line only
                Jt_full[:, n, :, n, :] = Jt[:, n]
            J = np.zeros((T * N * 2 + M, N * 4 + M))
            J[:T * N * 2, :N * 4] = Jt_full.reshape(T * N * 2, N * 4)
            J[:T * N * 2, N * 4:] = Ju.reshape(T * N * 2, M)
            J[T * N * 2:, N * 4:] = np.diag(1.0 / self.u_std)
            r = np.concatenate([r0.ravel(), (u - self.u_meas[self.free]) / self.u_std])
            dx = np.linalg.lstsq(J, -r, rcond=None)[0]
            theta = theta + dx[:N * 4].reshape(N, 4)
            u = u + dx[N * 4:]
            if np.abs(dx[:N * 4]).max() < 1e-10:
                break
        U = self.u_meas.copy()
        U[self.free] = u
        return theta, U

    def estimate(self):
        """Fit; return the MAP lines in the camera frame at the last stamp: (d, l, h)."""
        theta, U = self.solve()
        pose = self.poses(U[None])[0][-1]
        dc, mc = self.lines_in_camera(theta, pose[None])
        return binormalized_from_euclidean(dc[0], mc[0])


def map_errors(rec, stamps, normal_noise, odom_noise):
    """Error of the MAP at each normals stamp in ``stamps`` (indices into rec.t): (S, N)."""
    out = []
    for i in stamps:
        d, l, h = LoopMAP(rec, rec.t[i], normal_noise, odom_noise).estimate()
        _, dt, lt, ht = rec.truth[i]
        out.append(line_error(dt, lt, ht, d, l, h))
    return np.array(out)


def _rms(e, t, t_from=1.0):
    return float(np.sqrt(np.mean(np.asarray(e)[t >= t_from] ** 2)))


def main():
    """Run the loops, fit the MAP at the chosen stamps, print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, nargs='+', default=[1, 20])
    ap.add_argument('--lines', type=int, default=1, choices=(1, 2, 3))
    ap.add_argument('--duration', type=float, default=8.0, help='loop length (s)')
    ap.add_argument('--method', default='filter', choices=('observer', 'filter'),
                    help='the estimate the controller uses')
    ap.add_argument('--times', type=float, nargs='*', default=[0.5, 1.0, 2.0, 3.0, 4.0, 6.0],
                    help='stamps (s) to fit at, besides both cores\' convergence times')
    ap.add_argument('--every', action='store_true',
                    help='also fit at every normals stamp and print the MAP\'s own '
                    'convergence time (about 250 fits for 8 s: minutes)')
    args = ap.parse_args()
    at_times = {t: [] for t in args.times}           # t -> [(MAP, filter, observer)] per seed
    lucky = []                                       # seeds: MAP above where the observer is not
    for seed in args.seeds:
        rec = closed_loop(args.lines, seed, args.duration, method=args.method)
        w = rec.world
        ct = {m: float(np.max(convergence_time(rec.t, rec.errors[m], THRESHOLD)))
              for m in ('observer', 'filter')}
        print(f'seed {seed}, {args.lines} line(s), controller on the {args.method}: below '
              f'{THRESHOLD} from observer {ct["observer"]:.3f} s, filter {ct["filter"]:.3f} s '
              f'(noise: odometry {w.odom_noise:g}, normals {w.normal_noise:g} rad)')
        marks = {}
        for t in args.times:
            marks.setdefault(int(np.argmin(np.abs(rec.t - t))), '')
        for m in ('observer', 'filter'):
            if np.isfinite(ct[m]):
                i = int(np.argmin(np.abs(rec.t - ct[m])))
                marks[i] = marks.get(i, '') + f' <- {m} converged'
        stamps = sorted(marks)
        t0 = time.perf_counter()
        em = map_errors(rec, stamps, w.normal_noise, w.odom_noise)
        print(f'  {"t (s)":>6} {"MAP":>9} {"filter":>9} {"observer":>9}   (slowest line; '
              f'{time.perf_counter() - t0:.1f} s of fits)')
        for i, e in zip(stamps, em):
            print(f'  {rec.t[i]:6.3f} {e.max():9.5f} {rec.errors["filter"][i].max():9.5f} '
                  f'{rec.errors["observer"][i].max():9.5f}{marks[i]}')
        for t in args.times:
            i = int(np.argmin(np.abs(rec.t - t)))
            at_times[t].append((em[stamps.index(i)].max(), rec.errors['filter'][i].max(),
                                rec.errors['observer'][i].max()))
        if np.isfinite(ct['observer']):
            i = int(np.argmin(np.abs(rec.t - ct['observer'])))
            if em[stamps.index(i)].max() >= THRESHOLD:
                lucky.append(seed)
        if args.every:
            t0 = time.perf_counter()
            every = np.arange(1, len(rec.t))
            em = map_errors(rec, every, w.normal_noise, w.odom_noise)
            tm = float(np.max(convergence_time(rec.t[every], em, THRESHOLD)))
            above = every[np.max(em, 1) >= THRESHOLD]
            last = f'{rec.t[above[-1]]:.3f} s' if len(above) else 'never'
            print(f'  MAP at every stamp ({len(every)} fits, {time.perf_counter() - t0:.0f} s): '
                  f'below {THRESHOLD} from {tm:.3f} s (last above: {last}); RMS over the '
                  f'stamps from 1 s: MAP {_rms(em, rec.t[every]):.5f}, filter '
                  f'{_rms(rec.errors["filter"][every], rec.t[every]):.5f}, observer '
                  f'{_rms(rec.errors["observer"][every], rec.t[every]):.5f}')
    if len(args.seeds) > 1:
        print(f'over the {len(args.seeds)} seeds, RMS of the slowest line\'s error:')
        print(f'  {"t (s)":>6} {"MAP":>9} {"filter":>9} {"observer":>9}')
        for t, rows in at_times.items():
            r = np.sqrt(np.mean(np.square(rows), 0))
            print(f'  {t:6.3f} {r[0]:9.5f} {r[1]:9.5f} {r[2]:9.5f}')
        print(f'seeds where the MAP is still at or above {THRESHOLD} at the stamp the observer '
              f'converged: {lucky or "none"}')


if __name__ == '__main__':
    main()
