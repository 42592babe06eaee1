"""Command-line entry point ``active-sfm-lines``: simulate, montecarlo, demo, track, bag tools.

Every subcommand accepts ``--json PATH`` and writes a summary there.
"""

import argparse
import os
import sys

import numpy as np

from .core import metrics
from .core.metrics import write_json
from .core.simulation import paper_scenario, planar_scenario, SimConfig


#: the paper's simulation setup (Sec. IV-A): the defaults of simulate and montecarlo
PAPER = SimConfig()


def _sim_args(p):
    d = PAPER
    p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    p.add_argument('--duration', type=float, default=d.duration,
                   help=f'simulated time, s ({d.duration:g})')
    p.add_argument('--dt', type=float, default=d.dt,
                   help=f'control/measurement period, s ({d.dt:g})')
    p.add_argument('--alpha', type=float, default=d.alpha,
                   help=f'observer gain alpha ({d.alpha:g})')
    p.add_argument('--k1', type=float, default=d.k1,
                   help=f'eigenvalue regulation gain ({d.k1:g})')
    p.add_argument('--k2', type=float, default=d.k2, help=f'null-space gain ({d.k2:g})')
    p.add_argument('--sigma-des', type=float, nargs=2, default=tuple(d.sigma_des),
                   metavar=('S1', 'S2'),
                   help='target eigenvalues sigma^2 ({:g} {:g})'.format(*d.sigma_des))
    p.add_argument('--variant', choices=('bounded', 'paper'), default=d.variant,
                   help="control law: 'bounded' (default, damped null space, |nu| <= nu-max) "
                        "or 'paper' (eq. control_law as printed: |nu| grows like exp(k2 t))")
    p.add_argument('--nu-max', type=float, default=d.nu_max,
                   help=f'speed bound, bounded law (m/s, {d.nu_max:g})')
    p.add_argument('--nu0', type=float, default=d.nu0,
                   help=f'initial speed (m/s, {d.nu0:g})')
    p.add_argument('--lines', type=int, choices=(1, 3), default=1, help='number of lines')
    p.add_argument('--base', choices=('6dof', 'planar'), default='6dof',
                   help='6-dof camera (paper simulation) or omnidirectional base (3 dof)')
    p.add_argument('--noise-h', type=float, default=0.0, help='angular noise on h (rad)')
    p.add_argument('--noise-twist', type=float, default=0.0,
                   help='relative noise on each measured twist component')
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')


def _config(a):
    for name in ('duration', 'dt', 'alpha', 'k1', 'k2', 'nu_max', 'nu0'):
        if not getattr(a, name) > 0:
            raise ValueError(f'--{name.replace("_", "-")} must be > 0')
    return SimConfig(duration=a.duration, dt=a.dt, alpha=a.alpha, k1=a.k1, k2=a.k2,
                     sigma_des=tuple(a.sigma_des), variant=a.variant, nu_max=a.nu_max,
                     nu0=a.nu0, base=a.base, noise_h=a.noise_h, noise_twist=a.noise_twist)


def _run(cfg, a, runs=1):
    if a.base == 'planar':
        return planar_scenario(cfg, n_lines=a.lines, seed=a.seed, runs=runs)
    return paper_scenario(cfg, runs=runs, n_lines=a.lines, seed=a.seed)


def cmd_simulate(a):
    """Run one simulation and write the Fig. 3 panels."""
    from . import figures
    cfg = _config(a)
    res = _run(cfg, a)
    ct = res.convergence_time()[0]
    err = res.error[-1, 0]
    lines = metrics.lines_summary(range(len(err)), err, ct)
    os.makedirs(a.output, exist_ok=True)
    paths = [figures.fig3(res, os.path.join(a.output, 'fig3.png'),
                          title=f'{a.base}, {a.lines} line(s), law {a.variant}, seed {a.seed}')]
    if a.compare:
        other = SimConfig(**{**cfg.__dict__,
                             'variant': 'paper' if a.variant == 'bounded' else 'bounded'})
        res2 = _run(other, a)
        paths.append(figures.velocity_comparison(
            {cfg.variant: res, other.variant: res2},
            os.path.join(a.output, 'law_variants.png')))
    for ln in lines:
        c = ln['convergence_time']
        print(f"line {ln['id']}: final error {ln['error']:.3g}, convergence time "
              f"{'not converged' if c is None else f'{c:.3f} s'}")
    print(f'final eigenvalues {np.round(res.sigma2[-1, 0], 4).tolist()}, '
          f'|nu| {np.linalg.norm(res.nu[-1, 0]):.3f} m/s')
    if res.stopped:
        print(f'run stopped at t = {res.stopped[0]:.2f} s: {res.stopped[1]}')
    if np.isfinite(res.diverged_at[0]):
        print(f'velocity diverged (|nu| > {cfg.nu_abort} m/s) at t = {res.diverged_at[0]:.2f} s;'
              ' the robot was halted there')
    print('figures: ' + ', '.join(paths))
    write_json(a.json, {'lines': lines, 'seed': a.seed, 'variant': a.variant,
                        'base': a.base, 'stopped': res.stopped,
                        'sigma2_final': res.sigma2[-1, 0].tolist()})
    return 0


def cmd_montecarlo(a):
    """Seeded random lines in one vectorised batch: summary table of convergence and error."""
    cfg = _config(a)
    if a.runs < 1:
        raise ValueError('--runs must be >= 1')
    res = _run(cfg, a, runs=a.runs)
    ct = res.convergence_time()
    s = metrics.montecarlo_summary(res.error[-1], ct)
    s['diverged'] = int(np.isfinite(res.diverged_at).sum())
    print(metrics.format_table(s))
    if s['diverged']:
        print(f"{s['diverged']} run(s) diverged (|nu| > {cfg.nu_abort} m/s) and were halted")
    if res.stopped:
        print(f'batch stopped at t = {res.stopped[0]:.2f} s: {res.stopped[1]}')
    s['lines'] = [{'id': i, 'error': float(e), 'convergence_time': metrics._none_if_nan(c)}
                  for i, (e, c) in enumerate(zip(res.error[-1].ravel(), ct.ravel()))]
    write_json(a.json, s)
    return 0


def cmd_demo(a):
    """Run the closed loop over DDS (sim_base, estimator, controller); errors and figures."""
    from .demo import run_demo
    if not a.duration > 0:
        raise ValueError('--duration must be > 0')
    s, paths = run_demo(a.duration, a.lines, a.seed, a.output, a.measurements,
                        record=a.record, storage=a.storage, overwrite=a.overwrite)
    for ln in s['lines']:
        c = ln['convergence_time']
        print(f"line {ln['id']}: final error {ln['error']:.3g}, convergence time "
              f"{'not converged' if c is None else f'{c:.3f} s'}")
    print('figures: ' + ', '.join(paths))
    write_json(a.json, s)
    return 0


def _overrides(default, items):
    """NAME=VALUE strings -> dict typed like the fields of the dataclass ``default``."""
    out = {}
    for kv in items:
        name, sep, value = kv.partition('=')
        if not sep or not hasattr(default, name):
            raise ValueError(f'--set {kv!r}: expected NAME=VALUE with a TrackerParams field')
        cur = getattr(default, name)
        if isinstance(cur, bool):
            out[name] = value.lower() in ('1', 'true', 'yes', 'on')
        else:
            out[name] = type(cur)(value)
    return out


def cmd_track(a):
    """Track lines in folders of images; print the per-sequence evaluation table (no ROS)."""
    from .vision import evaluate as ev
    from .vision.tracker import LineTracker, TrackerParams
    fx, fy, cx, cy = a.K
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    params = TrackerParams(**_overrides(TrackerParams(), a.set))
    rows, summary = [], {}
    for folder in a.dirs:
        files = ev.image_files(folder)
        if not files:
            raise ValueError(f'no images in {folder}')
        frames = [ev.load_gray(f) for f in files[:a.max_frames or None]]
        tr, outs, secs = ev.track_sequence(frames, K, a.D, params, a.lines)
        r = ev.evaluate(frames, outs, secs)
        name = os.path.basename(os.path.normpath(folder))
        rows.append((name, r))
        summary[name] = {k: v for k, v in r.items() if k != 'unsupported'}
        summary[name]['tracker'] = dict(tr.stats)
        if a.overlays:
            import cv2
            d = os.path.join(a.overlays, name)
            os.makedirs(d, exist_ok=True)
            # a second run (deterministic) so that each overlay shows that frame's sites
            tr2 = LineTracker(K, a.D, params)
            for f, img in enumerate(frames):
                if f == 0:
                    tr2.initialize(img, a.lines)
                out = tr2.update(img)
                cv2.imwrite(os.path.join(d, f'overlay.{f:04d}.png'), ev.overlay(img, out, tr2))
    print(ev.format_table(rows))
    for name, r in rows:
        if r['unexplained_jumps']:
            print(f"{name}: unexplained jumps (frame, id, px): {r['unexplained_jumps']}")
    write_json(a.json, summary)
    return 0


def main(argv=None):
    """Parse arguments and dispatch to a subcommand; exit status 2 on bad input."""
    ap = argparse.ArgumentParser(prog='active-sfm-lines', description=__doc__)
    sub = ap.add_subparsers(dest='cmd', required=True)
    p = sub.add_parser('simulate', help="the paper's simulation (Sec. IV-A, Fig. 3)")
    _sim_args(p)
    p.add_argument('--output', default='out/simulate', help='figure directory')
    p.add_argument('--compare', action='store_true',
                   help='also run the other law variant and plot |nu| of both')
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser('montecarlo', help='N seeded random lines, statistics table')
    _sim_args(p)
    p.add_argument('--runs', type=int, default=200, help='number of random lines (200)')
    p.set_defaults(func=cmd_montecarlo)
    p = sub.add_parser('demo', help='closed loop over ROS 2 / DDS with the simulated base')
    p.add_argument('--lines', type=int, choices=(1, 2, 3), default=3, help='number of lines')
    p.add_argument('--duration', type=float, default=10.0, help='run time, s (10)')
    p.add_argument('--seed', type=int, default=0, help='sim_base random seed (0)')
    p.add_argument('--output', default='out/demo', help='figure directory')
    p.add_argument('--measurements', choices=('normals', 'image'), default='normals',
                   help="'normals' (default): sim_base publishes the normals; 'image': "
                        'sim_base renders camera images and the line_tracker node tracks them')
    p.add_argument('--record', metavar='PATH',
                   help='record the run into a rosbag2 bag (odom, normals, estimates, truth, '
                        'cmd_vel, status; images with --measurements image)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='bag storage for --record (mcap)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing --record bag')
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser('track', help='track lines in folders of images and evaluate them '
                                     'against LSD (no ground truth needed)')
    p.add_argument('dirs', nargs='+', metavar='DIR', help='folder(s) of images, one sequence '
                   'each (natural file-name order)')
    p.add_argument('--K', type=float, nargs=4, required=True, metavar=('FX', 'FY', 'CX', 'CY'),
                   help='pinhole intrinsics in pixels')
    p.add_argument('--D', type=float, nargs='*', default=None,
                   help='plumb_bob distortion k1 k2 p1 p2 [k3] (none by default)')
    p.add_argument('--lines', type=int, default=3, help='n_lines (3)')
    p.add_argument('--max-frames', type=int, default=0, help='first N frames only (0: all)')
    p.add_argument('--set', nargs='*', default=[], metavar='NAME=VALUE',
                   help='TrackerParams overrides, e.g. --set profile=edge search_range=12')
    p.add_argument('--overlays', metavar='DIR', help='write overlay PNGs per sequence here')
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')
    p.set_defaults(func=cmd_track)
    from .bags import cli as bag_cli
    bag_cli.register(sub)
    a = ap.parse_args(argv)
    try:
        return a.func(a)
    except ValueError as exc:
        print(f'active-sfm-lines {a.cmd}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
