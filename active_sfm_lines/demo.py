"""``active-sfm-lines demo``: the closed loop over DDS with the simulated base, and its figures.

Starts sim_base, estimator and controller (config/*.yaml; with ``--measurements image`` also
line_tracker) in one process over real rclpy and
Fast DDS, runs for ``duration`` seconds of wall time, and evaluates the estimates against
ground_truth/lines with the definitions of :mod:`.metrics`.
"""

import os

import numpy as np

from .core import metrics
from .core.extrinsic import Extrinsic
from .core.geometry import yaw_matrix


def _pose_at(odom, t):
    """Planar pose (x, y, yaw) of the odometry sample nearest to stamp t."""
    i = int(np.argmin(np.abs(odom[:, 0] - t)))
    return odom[i, 1:4]


def _camera_in_odom(pose, ext):
    Rb = yaw_matrix(pose[2])
    return Rb @ ext.R, Rb @ ext.t + np.array([pose[0], pose[1], 0.0])


def figures(rec, errs, out_dir, ext=None):
    """Write errors.png, velocities.png, eigenvalues.png and lines3d.png; return the paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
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


def _save(fig, path):
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_demo(duration=10.0, n_lines=3, seed=0, output='out/demo', measurements='normals',
             record=None, storage='mcap', overwrite=False):
    """Run the loop, write the figures; return (summary dict, figure paths).

    ``measurements``: 'normals' (sim_base publishes them) or 'image' (sim_base renders
    images, the line_tracker node tracks them). ``record``: also write the run into a
    rosbag2 bag at this path (``storage`` 'mcap' or 'sqlite3'; an existing bag is refused
    before the run unless ``overwrite``), see :func:`.record.record_demo`.
    """
    sim = {'n_lines': int(n_lines), 'seed': int(seed)}
    bag = None
    if record:
        from .bags.record import demo_topics, record_demo
        rec, counts = record_demo(record, duration, storage=storage, overwrite=overwrite,
                                  topics=demo_topics(measurements), sim=sim,
                                  measurements=measurements)
        bag = {'path': os.path.abspath(record), 'storage': storage, 'messages': counts}
    else:
        from .ros.loop import run_loop
        rec = run_loop(duration, sim=sim, measurements=measurements)
    errs = rec.errors()
    if not errs:
        raise ValueError('no estimate matched the ground truth: did the nodes start?')
    ids = sorted(errs)
    final = [errs[i][1][-1] for i in ids]
    conv = [float(metrics.convergence_time(errs[i][0], errs[i][1])) for i in ids]
    paths = figures(rec, errs, output)
    cmd = np.array(rec.cmd) if rec.cmd else np.zeros((0, 4))
    summary = {'lines': metrics.lines_summary(ids, final, conv), 'seed': int(seed),
               'n_lines': int(n_lines), 'duration': float(duration),
               'measurements': measurements, 'bag': bag,
               'messages': {'ground_truth': len(rec.truth), 'estimates': len(rec.est),
                            'cmd_vel': len(rec.cmd), 'odom': len(rec.odom)},
               'max_speed': float(np.linalg.norm(cmd[:, 1:3], axis=1).max()) if len(cmd)
               else 0.0,
               'sigma2_final': list(rec.sigma2[-1][1:]) if rec.sigma2 else None,
               'figures': paths}
    return summary, paths
