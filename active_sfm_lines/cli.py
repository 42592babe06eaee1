"""Command-line entry point ``active-sfm-lines``: simulate, montecarlo, demo, track, bag tools.

Every subcommand accepts ``--json PATH`` and writes a summary there.
"""

import argparse
import importlib
import os
import signal
import sys

from . import guards
from .guards import UsageError

# numpy, the core, rclpy and matplotlib are imported inside the commands: an interrupt
# while they load is then handled by main() like any other (one line, exit status 130)

#: sim_base's declared ``seed`` range (nodes/sim_base.py); ``demo --seed`` is checked here
#: before the nodes start (test_faults checks the two agree)
DEMO_SEED_RANGE = (0, 2 ** 31 - 1)
#: ``simulate``/``montecarlo --seed``: numpy's SeedSequence takes any non-negative integer
SIM_SEED_RANGE = (0, 2 ** 63 - 1)
#: a run whose |nu| exceeds this is halted as diverged (core.simulation.SimConfig.nu_abort)
NU_ABORT = 10.0


#: modules each command needs, imported before it starts (see main)
PRELOAD = {
    'simulate': ('numpy', 'active_sfm_lines.core.simulation', 'active_sfm_lines.figures'),
    'montecarlo': ('numpy', 'active_sfm_lines.core.simulation'),
    'demo': ('rclpy', 'rclpy.executors', 'rclpy.serialization', 'active_sfm_lines.ros.loop',
             'active_sfm_lines.bags.record', 'active_sfm_lines.figures', 'rosbags.rosbag2',
             'rosbags.typesys'),
    'replay': ('rclpy.serialization', 'active_sfm_lines.bags.replay',
               'active_sfm_lines.figures', 'rosbags.rosbag2', 'rosbags.typesys'),
    'play': ('rclpy', 'rclpy.executors', 'active_sfm_lines.bags.play', 'rosbags.rosbag2'),
    'record': ('rclpy', 'rclpy.executors', 'active_sfm_lines.bags.record', 'rosbags.rosbag2',
               'rosbags.typesys'),
    'track': ('numpy', 'cv2', 'active_sfm_lines.vision.evaluate'),
    'bag repair': ('rclpy.qos', 'active_sfm_lines.bags.repair', 'rosbags.rosbag2',
                   'rosbags.rosbag2.storage_mcap', 'rosbags.typesys'),
}


class _Parser(argparse.ArgumentParser):
    """argparse with its errors raised as one-line UsageErrors (no usage block, no exit)."""

    def error(self, message):
        exc = UsageError(f'{message} (see {self.prog} --help)')
        exc.prog = self.prog
        raise exc


def _sim_args(p):
    from .core.estimator import GAIN_SCHEDULES
    from .core.law import VARIANTS
    from .core.simulation import SimConfig
    d = SimConfig()     # the paper's setup (Sec. IV-A): the defaults of simulate, montecarlo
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
    p.add_argument('--gain-schedule', choices=GAIN_SCHEDULES,
                   default=d.gain_schedule,
                   help="with --alpha-final: 'exponential' (alpha_info; one gain per run) or "
                        "'information' (the estimator node's: 1 / (1 / alpha + I / "
                        f'alpha_kappa), one gain per line; default {d.gain_schedule})')
    p.add_argument('--alpha-kappa', type=float, default=d.alpha_kappa,
                   help=f"'information' schedule: gain ~ alpha_kappa / I ({d.alpha_kappa:g})")
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')


def _check_sim(a, runs=1, copies=1):
    """Check simulate/montecarlo arguments and the memory the batch would need."""
    from . import params as schema
    g = guards
    g.integer('--seed', a.seed, *SIM_SEED_RANGE)
    g.number('--duration', a.duration, 0.0, lo_open=True)
    g.number('--dt', a.dt, 0.0, min(1.0, a.duration), lo_open=True)
    g.number('--alpha', a.alpha, *schema.ranges(schema.ESTIMATOR_CORE)['alpha'])
    g.number('--k1', a.k1, 0.0, 1e6, lo_open=True)
    g.number('--k2', a.k2, 0.0, 1e6, lo_open=True)
    for s in a.sigma_des:
        g.number('--sigma-des', s, 0.0, 100.0, lo_open=True)
    if a.sigma_des[0] > a.sigma_des[1]:
        raise UsageError(f'--sigma-des must be ascending (S1 <= S2), got {a.sigma_des}')
    g.number('--nu-max', a.nu_max, 0.0, NU_ABORT, lo_open=True)
    g.number('--nu0', a.nu0, 0.0, NU_ABORT, lo_open=True)
    g.number('--noise-h', a.noise_h, 0.0, 1.0)
    g.number('--noise-twist', a.noise_twist, 0.0, 1.0)
    est = schema.ranges(schema.ESTIMATOR_CORE)
    g.number('--alpha-final', a.alpha_final, *est['alpha_final'])
    g.number('--alpha-info', a.alpha_info, *est['alpha_info'])
    g.number('--alpha-kappa', a.alpha_kappa, *est['alpha_kappa'])
    g.integer('--runs', runs, 1, sys.maxsize)
    steps = int(round(a.duration / a.dt)) + 1
    g.check_memory(copies * sim_memory(steps, runs, a.lines), f'{a.cmd} of {runs} run(s) x '
                   f'{steps} steps x {a.lines} line(s)',
                   'use fewer --runs, a shorter --duration or a larger --dt')
    if a.json:
        g.writable_file(a.json, '--json')


def sim_memory(steps, runs, lines):
    """Estimated peak bytes of core.simulation.simulate for (steps, runs, lines).

    Per step and run it keeps 20 N + 17 doubles (errors, eigenvalues, velocities,
    actuation, position, k, true and estimated d, l, h, chi_ab), copied once when the
    lists become arrays; plus about 2 KiB of array headers per step, the step's working
    arrays and the interpreter (test_faults checks it against the measured peak).
    """
    return (steps * (16 * runs * (20 * lines + 17) + 2048) + 512 * runs * lines
            + 16 * 2 ** 20)


def _config(a):
    from .core.simulation import SimConfig
    return SimConfig(duration=a.duration, dt=a.dt, alpha=a.alpha, k1=a.k1, k2=a.k2,
                     sigma_des=tuple(a.sigma_des), variant=a.variant, nu_max=a.nu_max,
                     nu0=a.nu0, base=a.base, noise_h=a.noise_h, noise_twist=a.noise_twist,
                     estimator=a.estimator, alpha_final=a.alpha_final, alpha_info=a.alpha_info,
                     gain_schedule=a.gain_schedule, alpha_kappa=a.alpha_kappa)


def _run(cfg, a, runs=1):
    from .core.simulation import paper_scenario, planar_scenario
    if a.base == 'planar':
        return planar_scenario(cfg, n_lines=a.lines, seed=a.seed, runs=runs)
    return paper_scenario(cfg, runs=runs, n_lines=a.lines, seed=a.seed)


def _write_json(a, obj):
    from .core.metrics import write_json
    if a.json:
        write_json(a.json, obj)
        a.written.append(a.json)


def check_simulate(a):
    """simulate: arguments, memory, the figure directory and --json."""
    _check_sim(a, copies=2 if a.compare else 1)
    guards.writable_dir(a.output, '--output')


def cmd_simulate(a):
    """Run one simulation and write the Fig. 3 panels."""
    import numpy as np
    from . import figures
    from .core import metrics
    from .core.simulation import SimConfig
    cfg = _config(a)
    res = _run(cfg, a)
    ct = res.convergence_time()[0]
    err = res.error[-1, 0]
    lines = metrics.lines_summary(range(len(err)), err, ct)
    res2 = other = None
    if a.compare:
        other = SimConfig(**{**cfg.__dict__,
                             'variant': 'paper' if a.variant == 'bounded' else 'bounded'})
        res2 = _run(other, a)
    os.makedirs(a.output, exist_ok=True)
    paths = [figures.fig3(res, os.path.join(a.output, 'fig3.png'),
                          title=f'{a.base}, {a.lines} line(s), law {a.variant}, seed {a.seed}')]
    a.written.append(paths[-1])
    if a.compare:
        paths.append(figures.velocity_comparison(
            {cfg.variant: res, other.variant: res2},
            os.path.join(a.output, 'law_variants.png')))
        a.written.append(paths[-1])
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
    _write_json(a, {'lines': lines, 'seed': a.seed, 'variant': a.variant,
                    'base': a.base, 'stopped': res.stopped,
                    'sigma2_final': res.sigma2[-1, 0].tolist()})
    return 0


def _variants(a):
    """Return the variants of ``montecarlo --compare`` in table order (passive first)."""
    from .core.law import VARIANTS
    return [v for v in ('passive', 'bounded', 'paper', 'information')
            if v in (VARIANTS if a.variants is None else a.variants.split(','))]


def _compare(a, cfg):
    """Every law variant on the same seeded lines (and noise draws): one table row each."""
    from .core import metrics
    from .core.simulation import SimConfig
    rows = []
    for v in _variants(a):
        res = _run(SimConfig(**{**cfg.__dict__, 'variant': v}), a, runs=a.runs)
        rows.append((v, metrics.compare_summary(res)))
        if res.stopped:
            print(f'{v}: batch stopped at t = {res.stopped[0]:.2f} s: {res.stopped[1]}')
        del res                     # one batch in memory at a time (check_montecarlo)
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
    _write_json(a, {'base': a.base, 'lines_per_run': a.lines, 'runs': a.runs,
                    'seed': a.seed, 'noise_h': a.noise_h, 'noise_twist': a.noise_twist,
                    'estimator': a.estimator, 'alpha': a.alpha,
                    'alpha_final': a.alpha_final, 'gain_schedule': a.gain_schedule,
                    'alpha_kappa': a.alpha_kappa, 'nu_max': a.nu_max, 'nu0': a.nu0,
                    'variants': dict(rows)})
    return 0


def check_montecarlo(a):
    """montecarlo: arguments, memory of the batch, --variants, --json."""
    from .core.law import VARIANTS
    if a.variants is not None:
        if not a.compare:
            raise UsageError('--variants needs --compare')
        names = a.variants.split(',')
        for v in names:
            if v not in VARIANTS:
                raise UsageError(f'unknown variant {v!r} in --variants (variants: '
                                 f'{", ".join(VARIANTS)})')
        if len(set(names)) != len(names):
            raise UsageError(f'--variants lists a variant twice: {a.variants!r}')
    _check_sim(a, runs=a.runs)


def cmd_montecarlo(a):
    """Seeded random lines in one vectorised batch: summary table of convergence and error."""
    import numpy as np
    from .core import metrics
    cfg = _config(a)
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
    _write_json(a, s)
    return 0


def demo_memory(duration, measurements='normals'):
    """Estimated peak bytes of ``demo`` for ``duration`` s (the in-memory Record grows).

    The Record keeps every ground truth and estimate (normals rate), command, status
    (control rate) and odometry message, about 1 KiB each at most, plus the nodes,
    rclpy, Fast DDS and matplotlib (about 512 MiB; image mode a further 256 MiB).
    """
    import yaml
    from . import params as schema
    from .ros.paths import config_file

    def rate(node, key):
        default = float(schema.get(node, key).default)
        try:
            with open(config_file(node)) as f:
                return float(yaml.safe_load(f)[node]['ros__parameters'].get(key, default))
        except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
            return default
    meas = rate('sim_base', 'image_rate' if measurements == 'image' else 'normals_rate')
    per_s = 2 * meas + 3 * rate('controller', 'control_rate') + rate('sim_base', 'odom_rate')
    return int(duration * per_s * 1024) + (768 if measurements == 'image' else 512) * 2 ** 20


def check_demo(a):
    """demo: duration, memory, seed (the node's range), output paths."""
    g = guards
    g.number('--duration', a.duration, 0.0, lo_open=True)
    g.integer('--seed', a.seed, *DEMO_SEED_RANGE)
    g.check_memory(demo_memory(a.duration, a.measurements), f'demo of {a.duration:g} s',
                   'use a shorter --duration')
    g.writable_dir(a.output, '--output')
    if a.json:
        g.writable_file(a.json, '--json')
    if a.record:
        from .bags.cli import check_bag_output
        check_bag_output(a.record, a.overwrite, '--record')


def cmd_demo(a):
    """Run the closed loop over DDS (sim_base, estimator, controller); errors and figures."""
    from .demo import run_demo
    s, paths = run_demo(a.duration, a.lines, a.seed, a.output, a.measurements,
                        record=a.record, storage=a.storage, overwrite=a.overwrite,
                        written=a.written, deterministic=a.deterministic,
                        variant=a.variant)
    for ln in s['lines']:
        c = ln['convergence_time']
        print(f"line {ln['id']}: final error {ln['error']:.3g}, convergence time "
              f"{'not converged' if c is None else f'{c:.3f} s'}")
    print('figures: ' + ', '.join(paths))
    _write_json(a, s)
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


def check_track(a):
    """track: the folders hold images, K is a camera, the overrides are TrackerParams fields."""
    from .vision.camera import check_camera
    from .vision.evaluate import image_files
    from .vision.tracker import TrackerParams
    for d in a.dirs:
        if not os.path.isdir(d) or not image_files(d):
            raise UsageError(f'track: no images in {d}')
    fx, fy, cx, cy = a.K
    try:
        check_camera([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], a.D)
        a.params = TrackerParams(**_overrides(TrackerParams(), a.set))
    except (TypeError, ValueError) as exc:
        raise UsageError(f'track: {exc}') from None
    guards.integer('--lines', a.lines, 1, 50)
    guards.integer('--max-frames', a.max_frames, 0, 10 ** 9)
    if a.overlays:
        guards.writable_dir(a.overlays, '--overlays')
    if a.json:
        guards.writable_file(a.json, '--json')


def cmd_track(a):
    """Track lines in folders of images; print the per-sequence evaluation table (no ROS)."""
    import numpy as np
    from .vision import evaluate as ev
    from .vision.tracker import LineTracker, TrackerParams
    fx, fy, cx, cy = a.K
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    params = a.params if getattr(a, 'params', None) else TrackerParams(
        **_overrides(TrackerParams(), a.set))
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
    _write_json(a, summary)
    return 0


def _interrupted(a, exc=None):
    """Print the one line of an interrupted command; return 128 + the signal (130: SIGINT)."""
    written = getattr(a, 'written', None) or []
    what = ('wrote ' + ', '.join(map(str, written)) + ', nothing else') if written else \
        'nothing written'
    prog = ' '.join(x for x in ('active-sfm-lines', getattr(a, 'cmd', None)) if x)
    print(f'{prog}: interrupted; {what}', file=sys.stderr)
    return 128 + guards.signal_of(exc)


def build_parser():
    """Build the ``active-sfm-lines`` argument parser (errors raise one-line UsageErrors)."""
    from .core.law import VARIANTS
    ap = _Parser(prog='active-sfm-lines', description=__doc__)
    sub = ap.add_subparsers(dest='cmd', required=True, metavar='COMMAND')
    p = sub.add_parser('simulate', help="the paper's simulation (Sec. IV-A, Fig. 3)")
    _sim_args(p)
    p.add_argument('--output', default='out/simulate', help='figure directory')
    p.add_argument('--compare', action='store_true',
                   help='also run the other law variant and plot |nu| of both')
    p.set_defaults(func=cmd_simulate, check=check_simulate)
    p = sub.add_parser('montecarlo', help='N seeded random lines, statistics table')
    _sim_args(p)
    p.add_argument('--runs', type=int, default=200, help='number of random lines (200)')
    p.add_argument('--compare', action='store_true',
                   help='run every law variant (or --variants) on the same seeded lines: '
                        'failures, time to 0.01, final error, path length, effort')
    p.add_argument('--variants', metavar='V1,V2',
                   help=f'variants of --compare (default all: {",".join(VARIANTS)})')
    p.set_defaults(func=cmd_montecarlo, check=check_montecarlo)
    p = sub.add_parser('demo', help='closed loop over ROS 2 / DDS with the simulated base')
    p.add_argument('--lines', type=int, choices=(1, 2, 3), default=3, help='number of lines')
    p.add_argument('--duration', type=float, default=10.0, help='run time, s (10)')
    p.add_argument('--seed', type=int, default=0,
                   help=f'sim_base random seed, {DEMO_SEED_RANGE[0]}..{DEMO_SEED_RANGE[1]} (0)')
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
    p.add_argument('--deterministic', action='store_true',
                   help='simulated time stepped by the loop: --duration s of simulated time, '
                        'the same numbers for the same seed (the real-time default is not '
                        'bit-reproducible)')
    p.add_argument('--json', metavar='PATH', help='write a JSON summary here')
    p.set_defaults(func=cmd_demo, check=check_demo)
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
    p.set_defaults(func=cmd_track, check=check_track)
    from .bags import cli as bag_cli
    bag_cli.register(sub)
    return ap


def _one_line(exc):
    return ' '.join(str(exc).split()) or type(exc).__name__


def main(argv=None):
    """Parse, check (before any work), run a subcommand; return the exit status.

    Bad arguments, unusable paths and input errors: one line on stderr, status 2. Ctrl-C:
    one line saying what was (not) written, status 130 (``record``/``play`` stop on it
    normally and say what they wrote).
    """
    a = argparse.Namespace(cmd=None, written=[])
    try:
        # A Ctrl-C while a C extension initialises can come out as an ImportError (numpy:
        # "PyCapsule_Import could not import module 'datetime'"): the imports a command
        # needs are done here with signals deferred, and the interrupt raised after them
        with guards.DeferredSignals() as sig:
            a = build_parser().parse_args(argv)
            for module in PRELOAD.get(a.cmd, ()):
                importlib.import_module(module)
        sig.check()
        a.written = []
        a.check(a)
        return a.func(a)
    except KeyboardInterrupt as exc:
        return _interrupted(a, exc)
    except Exception as exc:
        if guards.interrupt_in(exc) is not None:     # Ctrl-C wrapped by C++ (pybind11)
            return _interrupted(a, exc)
        if not isinstance(exc, (ValueError, OSError)):
            raise
        prog = getattr(exc, 'prog', None) or ' '.join(
            x for x in ('active-sfm-lines', a.cmd) if x)
        print(f'{prog}: error: {_one_line(exc)}', file=sys.stderr)
        return 2


def console_main():
    """Entry point of the ``active-sfm-lines`` script: :func:`main` as a process.

    SIGINT raises KeyboardInterrupt (handled by main), a second one soon after is ignored
    (:func:`guards.console_sigint`), and none can interrupt the interpreter's shutdown.
    The handler is installed first thing: a Ctrl-C while the interpreter itself starts
    (before this runs) is Python's. After a Ctrl-C, the AttributeError of a ``__del__`` of an
    object whose ``__init__`` it cut short is not printed
    (:func:`guards.unraisable_after_interrupt`).
    """
    signal.signal(signal.SIGINT, guards.console_sigint)
    previous = sys.unraisablehook
    sys.unraisablehook = lambda u: guards.unraisable_after_interrupt(u, previous)
    try:
        rc = main()
    except KeyboardInterrupt:
        print('active-sfm-lines: interrupted', file=sys.stderr)
        rc = 130
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return rc


if __name__ == '__main__':
    sys.exit(console_main())
