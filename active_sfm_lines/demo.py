"""``active-sfm-lines demo``: the closed loop over DDS with the simulated base, and its figures.

Starts sim_base, estimator and controller (config/*.yaml; with ``--measurements image`` also
line_tracker) in one process over real rclpy and
Fast DDS, runs for ``duration`` seconds of wall time, and evaluates the estimates against
ground_truth/lines with the definitions of :mod:`.metrics`.

Real time is not bit-reproducible: the nodes' timers run on the wall clock, so how many
messages a run has, and in which order the executor takes the ones that arrive together,
depend on the machine's load (two runs with the same seed give slightly different numbers).
``deterministic``: the same nodes on simulated time instead (:class:`ros.stepping.Stepper`,
``duration`` seconds of simulated time, each step settled): the same seed gives the same
numbers, bit for bit, however loaded the machine (usually faster than real time too).
"""

import os
import time

import numpy as np

from .core import metrics


def run_demo(duration=10.0, n_lines=3, seed=0, output='out/demo', measurements='normals',
             record=None, storage='mcap', overwrite=False, written=None,
             deterministic=False, variant=None):
    """Run the loop, write the figures; return (summary dict, figure paths).

    ``variant``: the controller's law variant (None: its parameter file's).

    ``measurements``: 'normals' (sim_base publishes them) or 'image' (sim_base renders
    images, the line_tracker node tracks them). ``record``: also write the run into a
    rosbag2 bag at this path (``storage`` 'mcap' or 'sqlite3'; an existing bag is refused
    before the run unless ``overwrite``), see :func:`.record.record_demo`. ``written``: a
    list the paths are appended to as they are finished (what an interrupt leaves).
    ``deterministic``: simulated time (module docstring).
    """
    written = [] if written is None else written
    clock = 'sim' if deterministic else 'wall'
    sim = {'n_lines': int(n_lines), 'seed': int(seed)}
    controller = None if variant is None else {'variant': str(variant)}
    bag = None
    if record:
        from .bags.record import demo_topics, record_demo
        t_bag = time.time_ns()
        try:
            rec, counts = record_demo(record, duration, storage=storage, overwrite=overwrite,
                                      topics=demo_topics(measurements), sim=sim,
                                      measurements=measurements, clock=clock,
                                      controller=controller)
        except BaseException:
            # interrupted just after the bag was renamed into place: it is written
            if _new(record, t_bag):
                written.append(os.path.abspath(record))
            raise
        bag = {'path': os.path.abspath(record), 'storage': storage, 'messages': counts}
        written.append(bag['path'])
    else:
        from .ros.loop import run_loop
        rec = run_loop(duration, sim=sim, measurements=measurements, clock=clock,
                       controller=controller)
    errs = rec.errors()
    if not errs:
        raise ValueError('no estimate matched the ground truth: did the nodes start?')
    ids = sorted(errs)
    final = [errs[i][1][-1] for i in ids]
    conv = [float(metrics.convergence_time(errs[i][0], errs[i][1])) for i in ids]
    from .figures import demo_figures
    t_fig = time.time_ns()
    try:
        paths = demo_figures(rec, errs, output)
    except BaseException:
        # figures are written one by one, each atomically: name the finished ones
        for f in ('errors', 'velocities', 'eigenvalues', 'lines3d'):
            p = os.path.join(output, f'{f}.png')
            if _new(p, t_fig):
                written.append(p)
        raise
    written.extend(paths)
    cmd = np.array(rec.cmd) if rec.cmd else np.zeros((0, 4))
    summary = {'lines': metrics.lines_summary(ids, final, conv), 'seed': int(seed),
               'n_lines': int(n_lines), 'duration': float(duration),
               'measurements': measurements, 'bag': bag, 'deterministic': bool(deterministic),
               'variant': variant,
               'messages': {'ground_truth': len(rec.truth), 'estimates': len(rec.est),
                            'cmd_vel': len(rec.cmd), 'odom': len(rec.odom)},
               'max_speed': float(np.linalg.norm(cmd[:, 1:3], axis=1).max()) if len(cmd)
               else 0.0,
               'sigma2_final': list(rec.sigma2[-1][1:]) if rec.sigma2 else None,
               'figures': paths}
    return summary, paths


def _new(path, t_ns):
    """Tell whether ``path`` exists and was made at or after ``t_ns`` (10 ms slack)."""
    try:
        return os.stat(path).st_mtime_ns >= t_ns - 10 ** 7
    except OSError:
        return False
