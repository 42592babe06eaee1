"""Every figure the package writes, as PNG files.

The paper's Fig. 3 panels and velocity comparison (``simulate``), the closed-loop demo's
figures and the replay's.

ROS-free; imported only by the commands that write figures (matplotlib is slow to import).
"""

import os

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .core import metrics  # noqa: E402
from .core.extrinsic import Extrinsic  # noqa: E402
from .core.geometry import yaw_matrix  # noqa: E402


def _save(fig, path, dpi=110):
    """Write ``fig`` to ``path`` atomically (metrics.write_atomically): never half a PNG."""
    try:
        fig.tight_layout()
        fmt = os.path.splitext(path)[1][1:] or 'png'
        metrics.write_atomically(path, lambda f: fig.savefig(f, dpi=dpi, format=fmt),
                                 binary=True)
    finally:
        plt.close(fig)
    return path


def fig3(res, path, run=0, title=''):
    """Four panels of Fig. 3: states, error, velocities, eigenvalues of Omega Omega^T."""
    t = res.t
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    a = ax[0, 0]
    N = res.error.shape[2]
    for j in range(N):
        for c, lab in enumerate('xyz'):
            a.plot(t, res.true['h'][:, run, j, c], f'C{c}', lw=1, label=f'h_{lab}' if j == 0
                   else None)
            a.plot(t, res.est['h'][:, run, j, c], f'C{c}--', lw=1)
        for c in range(2):
            a.plot(t, res.true['chi_ab'][:, run, j, c], f'C{3 + c}', lw=1,
                   label=f'chi_{"ab"[c]}' if j == 0 else None)
            a.plot(t, res.est['chi_ab'][:, run, j, c], f'C{3 + c}--', lw=1)
    a.set_title('(a) real (solid) and estimated (dashed) state')
    a.set_xlabel('t (s)')
    a.legend(fontsize=7, ncol=2)
    a = ax[0, 1]
    for j in range(N):
        a.semilogy(t, np.maximum(res.error[:, run, j], 1e-16), label=f'line {j}')
    a.axhline(0.01, color='k', lw=0.5, ls=':')
    a.set_title('(b) estimation error ||L - L_est||')
    a.set_xlabel('t (s)')
    a.legend(fontsize=7)
    a = ax[1, 0]
    for c, lab in enumerate('xyz'):
        a.plot(t, res.nu[:, run, c], f'C{c}', label=f'nu_{lab}')
        a.plot(t, res.omega[:, run, c], f'C{c}--', label=f'omega_{lab}')
    a.plot(t, np.linalg.norm(res.nu[:, run], axis=-1), 'k', lw=1.5, label='|nu|')
    a.set_title('(c) camera linear (solid) and angular (dashed) velocity, paper convention')
    a.set_xlabel('t (s)')
    a.legend(fontsize=7, ncol=3)
    a = ax[1, 1]
    for c in range(2):
        a.plot(t, res.sigma2[:, run, c], f'C{c}', label=f'sigma_{c + 1}^2')
        if np.all(np.isfinite(res.best_sigma2[run])):
            a.axhline(res.best_sigma2[run, c], color=f'C{c}', ls=':', lw=1,
                      label=f'best reachable sigma_{c + 1}^2')
    a.set_title('(d) eigenvalues of Omega Omega^T (mean over lines)')
    a.set_xlabel('t (s)')
    a.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def velocity_comparison(results, path):
    """|nu| and eigenvalues for several law variants: {label: SimResult}."""
    fig, ax = plt.subplots(1, 2, figsize=(12, 4))
    for i, (lab, r) in enumerate(results.items()):
        ax[0].semilogy(r.t, np.linalg.norm(r.nu[:, 0], axis=-1), f'C{i}', label=lab)
        for c in range(2):
            ax[1].plot(r.t, r.sigma2[:, 0, c], f'C{i}', ls='-' if c == 0 else '--',
                       label=f'{lab} sigma_{c + 1}^2')
        if np.isfinite(r.diverged_at[0]):
            ax[0].axvline(r.diverged_at[0], color=f'C{i}', ls=':', lw=1)
    ax[0].set_title('|nu| (log scale); dotted: |nu| passed nu_abort, run halted')
    ax[0].set_xlabel('t (s)')
    ax[0].legend(fontsize=8)
    ax[1].set_title('eigenvalues of Omega Omega^T')
    ax[1].set_xlabel('t (s)')
    ax[1].legend(fontsize=7)
    return _save(fig, path)


def _pose_at(odom, t):
    """Planar pose (x, y, yaw) of the odometry sample nearest to stamp t."""
    i = int(np.argmin(np.abs(odom[:, 0] - t)))
    return odom[i, 1:4]


def _camera_in_odom(pose, ext):
    Rb = yaw_matrix(pose[2])
    return Rb @ ext.R, Rb @ ext.t + np.array([pose[0], pose[1], 0.0])


def demo_figures(rec, errs, out_dir, ext=None):
    """Write the demo's errors.png, velocities.png, eigenvalues.png, lines3d.png; return paths.

    ``rec``: the closed loop's :class:`~active_sfm_lines.ros.loop.Record`; ``errs``: its
    per-id error series.
    """
    ext = ext or Extrinsic()
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    t_ref = min(rec.truth) if rec.truth else 0.0

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (t, e) in sorted(errs.items()):
        ax.semilogy(t, np.maximum(e, 1e-6), label=f'line {i}')
    ax.axhline(metrics.CONVERGENCE_THRESHOLD, color='k', lw=0.5, ls=':')
    ax.set_xlabel('t (s)')
    ax.set_title('estimation error ||L - L_est|| (vs ground_truth/lines)')
    ax.legend()
    paths.append(_save(fig, os.path.join(out_dir, 'errors.png')))

    fig, ax = plt.subplots(figsize=(7, 4))
    if rec.odom:
        od = np.array(rec.odom)
        for j, lab in enumerate(('vx', 'vy', 'wz')):
            ax.plot(od[:, 0] - t_ref, od[:, 4 + j], f'C{j}', lw=0.8, alpha=0.5,
                    label=f'{lab} odom')
    if rec.cmd:
        c = np.array(rec.cmd)             # receive times, same clock as the stamps
        for j, lab in enumerate(('vx', 'vy', 'wz')):
            ax.plot(c[:, 0] - t_ref, c[:, 1 + j], f'C{j}', lw=1.5, label=f'{lab} cmd_vel')
    ax.set_xlabel('t (s)')
    ax.set_ylabel('m/s, rad/s')
    ax.set_title('base velocity: command (thick) and odometry (thin)')
    ax.legend(fontsize=7, ncol=2)
    paths.append(_save(fig, os.path.join(out_dir, 'velocities.png')))

    fig, ax = plt.subplots(figsize=(7, 4))
    if rec.sigma2:
        s = np.array(rec.sigma2)
        ax.plot(s[:, 0] - t_ref, s[:, 1], label='sigma_1^2')
        ax.plot(s[:, 0] - t_ref, s[:, 2], label='sigma_2^2')
    ax.set_xlabel('t (s)')
    ax.set_title('eigenvalues of Omega Omega^T (mean over lines, controller)')
    ax.legend()
    paths.append(_save(fig, os.path.join(out_dir, 'eigenvalues.png')))

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection='3d')
    if rec.odom and rec.truth:
        od = np.array(rec.odom)
        cam = np.array([_camera_in_odom(p, ext)[1] for p in od[:, 1:4]])
        ax.plot(cam[:, 0], cam[:, 1], cam[:, 2], 'k', lw=1.5, label='camera path')
        s = max(set(rec.truth) & set(rec.est)) if set(rec.truth) & set(rec.est) else None
        if s is not None:
            Rwc, twc = _camera_in_odom(_pose_at(od, s), ext)
            drawn = ((rec.truth[s], 'g-', 'true'), (rec.est[s], 'b--', 'estimated'))
            for (ids, d, l, h), style, name in drawn:
                for j in range(len(ids)):
                    p0 = Rwc @ (l[j] * np.cross(d[j], h[j])) + twc
                    dw = Rwc @ d[j]
                    seg = np.array([p0 - 0.8 * dw, p0 + 0.8 * dw])
                    ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], style, lw=2,
                            label=name if j == 0 else None)
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_zlabel('z (m)')
    ax.set_title('true and estimated lines, camera path (odom frame)')
    ax.legend()
    paths.append(_save(fig, os.path.join(out_dir, 'lines3d.png')))
    return paths


def replay_figures(res, series, out_dir):
    """Write the replay's states, errors (with ground truth), eigenvalues, velocities PNGs.

    ``res``: a :class:`~active_sfm_lines.bags.replay.ReplayResult`, ``series`` its per-id
    series. Returns the file names written into ``out_dir``.
    """
    def save(fig, name):
        _save(fig, os.path.join(out_dir, name), dpi=100)
        return name

    names = []
    t0 = res.t_ref()
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i, s in sorted(series.items()):
        axes[0].plot(s['t'], s['l'], label=f'line {i} estimate')
        for c in range(3):
            axes[1].plot(s['t'], s['chi'][:, c], f'C{c}', lw=0.8,
                         ls=('-', '--', ':', '-.')[i % 4])
    if res.truth:
        st = np.array(sorted(res.truth))
        for i in sorted(series):
            ti = res.id_map.get(i, i) if res.input == 'images' else i
            lt = [res.truth[t][2][res.truth[t][0] == ti] for t in st]
            ok = np.array([len(x) > 0 for x in lt])
            if ok.any():
                axes[0].plot(st[ok] - t0, [x[0] for x, o in zip(lt, ok) if o], 'k:', lw=0.8)
    axes[0].set_ylabel('depth l (m)')
    axes[0].set_title('estimated states (dotted black: ground truth)')
    axes[0].legend(fontsize=7)
    axes[1].set_ylabel('chi = d / l (x y z)')
    axes[1].set_xlabel('t (s)')
    names.append(save(fig, 'states.png'))

    if any(s['error'] is not None for s in series.values()):
        fig, ax = plt.subplots(figsize=(7, 4))
        for i, s in sorted(series.items()):
            if s['error'] is not None:
                ax.semilogy(s['t'], np.maximum(s['error'], 1e-6), label=f'line {i}')
        ax.axhline(metrics.CONVERGENCE_THRESHOLD, color='k', lw=0.5, ls=':')
        ax.set_xlabel('t (s)')
        ax.set_title('estimation error ||L - L_est|| (vs ground_truth/lines)')
        ax.legend()
        names.append(save(fig, 'errors.png'))

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, s in sorted(series.items()):
        ax.plot(s['t'], s['sigma2'][:, 0], f'C{i % 10}', label=f'line {i} sigma_1^2')
        ax.plot(s['t'], s['sigma2'][:, 1], f'C{i % 10}', ls='--', label=f'line {i} sigma_2^2')
    ax.set_xlabel('t (s)')
    ax.set_title('eigenvalues of Omega Omega^T')
    ax.legend(fontsize=7, ncol=2)
    names.append(save(fig, 'eigenvalues.png'))

    fig, ax = plt.subplots(figsize=(7, 4))
    if res.odom:
        od = np.array(res.odom)
        for j, (c, lab) in enumerate(((1, 'vx'), (2, 'vy'), (6, 'wz'))):
            ax.plot(od[:, 0] - t0, od[:, c], f'C{j}', lw=0.8, label=f'{lab} (odom)')
    ax.set_xlabel('t (s)')
    ax.set_ylabel('m/s, rad/s')
    ax.set_title('base velocity from odometry (base_link)')
    ax.legend(fontsize=7)
    names.append(save(fig, 'velocities.png'))
    return names


def compare_figure(series_by_method, path, ground_truth=True):
    """Error over time of every method (``replay --compare``), one panel per line.

    ``series_by_method``: {method: {id: series}} as :meth:`ReplayResult.series` gives them.
    With ground truth the error against it; without, each method's disagreement with the
    batch fit at the same stamp (the paper's error between the two estimates).
    """
    ids = sorted(set().union(*[set(s) for s in series_by_method.values()]))
    fig, axes = plt.subplots(len(ids), 1, figsize=(7, 2.4 * max(len(ids), 1) + 0.6),
                             sharex=True, squeeze=False)
    style = {'observer': ('C0', '-'), 'filter': ('C1', '-'), 'batch': ('k', '--')}
    ref = series_by_method.get('batch', {})
    for ax, i in zip(axes[:, 0], ids):
        for m, series in series_by_method.items():
            c, ls = style.get(m, (None, '-'))
            if ground_truth:
                s = series.get(i)
                if s is None or s['error'] is None:
                    continue
                t, e = s['t'], s['error']
            else:
                if m == 'batch':
                    continue
                one = {i: series[i]} if i in series else {}
                got = metrics.disagreement_series(one, ref).get(i)
                if got is None:
                    continue
                t, e = got
            ax.semilogy(t, np.maximum(e, 1e-7), color=c, ls=ls, lw=1.0, label=m)
        ax.axhline(metrics.CONVERGENCE_THRESHOLD, color='k', lw=0.5, ls=':')
        ax.set_ylabel(f'line {i}')
        ax.legend(fontsize=7, loc='upper right')
    axes[-1, 0].set_xlabel('t (s)')
    axes[0, 0].set_title('error ||L - L_est|| vs ground_truth/lines' if ground_truth else
                         'disagreement with the batch fit ||L_method - L_batch||')
    return _save(fig, path, dpi=100)
