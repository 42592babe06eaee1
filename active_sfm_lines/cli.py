"""Command-line entry point ``active-sfm-lines`` with subcommands (simulate, montecarlo, demo).

Every subcommand accepts ``--json PATH`` and writes a summary there.
"""

import argparse
import os
import sys

import numpy as np

from .core import metrics
from .core.metrics import write_json
from .core.law import VARIANTS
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
    p.add_argument('--variant', choices=VARIANTS, default=d.variant,
                   help="control law: 'bounded' (default, damped null space, |nu| <= nu-max), "
                        "'paper' (eq. control_law as printed: |nu| grows like exp(k2 t)), "
                        "'passive' (constant velocity in the start direction, same hold) or "
                        "'information' (the least-known line's information grows fastest, "
                        'docs/information_law.md)')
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
    p.add_argument('--estimator', choices=('observer', 'filter'), default=d.estimator,
                   help="'observer' (eq. obs_z, default) or 'filter' (the line EKF, one per "
                        'run: slow)')
    p.add_argument('--alpha-final', type=float, default=d.alpha_final,
                   help='observer gain schedule as the estimator node: alpha decays to this '
                        f'value with the excitation (0 = constant alpha, {d.alpha_final:g})')
    p.add_argument('--alpha-info', type=float, default=d.alpha_info,
                   help=f'excitation over which alpha decays by 1/e ({d.alpha_info:g})')
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')


def _config(a):
    for name in ('duration', 'dt', 'alpha', 'k1', 'k2', 'nu_max', 'nu0'):
        if not getattr(a, name) > 0:
            raise ValueError(f'--{name.replace("_", "-")} must be > 0')
    return SimConfig(duration=a.duration, dt=a.dt, alpha=a.alpha, k1=a.k1, k2=a.k2,
                     sigma_des=tuple(a.sigma_des), variant=a.variant, nu_max=a.nu_max,
                     nu0=a.nu0, base=a.base, noise_h=a.noise_h, noise_twist=a.noise_twist,
                     estimator=a.estimator, alpha_final=a.alpha_final, alpha_info=a.alpha_info)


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


def _compare(a, cfg):
    """Every law variant on the same seeded lines (and noise draws): one table row each."""
    variants = VARIANTS if a.variants is None else tuple(a.variants.split(','))
    for v in variants:
        if v not in VARIANTS:
            raise ValueError(f'unknown variant {v!r} in --variants (variants: '
                             f'{", ".join(VARIANTS)})')
    order = [v for v in ('passive', 'bounded', 'paper', 'information') if v in variants]
    rows = []
    for v in order:
        res = _run(SimConfig(**{**cfg.__dict__, 'variant': v}), a, runs=a.runs)
        rows.append((v, metrics.compare_summary(res)))
        if res.stopped:
            print(f'{v}: batch stopped at t = {res.stopped[0]:.2f} s: {res.stopped[1]}')
    print(metrics.format_compare(rows))
    base = dict(rows).get('passive')
    for v, s in rows:
        if base is None or v == 'passive':
            continue
        ratio = []
        for q in ('median', 'p95'):
            b, x = base['convergence_time'][q], s['convergence_time'][q]
            ratio.append('n/a' if x is None else ('inf' if b is None else f'{b / x:.2f}x'))
        print(f'{v}: passive / {v} time to 0.01, median {ratio[0]}, p95 {ratio[1]}')
    write_json(a.json, {'base': a.base, 'lines_per_run': a.lines, 'runs': a.runs,
                        'seed': a.seed, 'noise_h': a.noise_h, 'noise_twist': a.noise_twist,
                        'estimator': a.estimator, 'alpha': a.alpha,
                        'alpha_final': a.alpha_final, 'nu_max': a.nu_max, 'nu0': a.nu0,
                        'variants': dict(rows)})
    return 0


def cmd_montecarlo(a):
    """Seeded random lines in one vectorised batch: summary table of convergence and error."""
    cfg = _config(a)
    if a.runs < 1:
        raise ValueError('--runs must be >= 1')
    if a.compare:
        return _compare(a, cfg)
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
                        record=a.record, storage=a.storage, overwrite=a.overwrite,
                        variant=a.variant)
    for ln in s['lines']:
        c = ln['convergence_time']
        print(f"line {ln['id']}: final error {ln['error']:.3g}, convergence time "
              f"{'not converged' if c is None else f'{c:.3f} s'}")
    print('figures: ' + ', '.join(paths))
    write_json(a.json, s)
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
    p.add_argument('--compare', action='store_true',
                   help='run every law variant (or --variants) on the same seeded lines: '
                        'failures, time to 0.01, final error, path length, effort')
    p.add_argument('--variants', metavar='V1,V2',
                   help=f'variants of --compare (default all: {",".join(VARIANTS)})')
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
    p.add_argument('--variant', choices=VARIANTS, default=None,
                   help="the controller's law variant (default: config/controller.yaml's)")
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')
    p.set_defaults(func=cmd_demo)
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
