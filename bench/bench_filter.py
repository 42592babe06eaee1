"""Benchmark of the line filter: cost per line per normals message (3 lines, 30 Hz).

Run: python bench/bench_filter.py [--rounds N] [--against TREE]   (a Markdown table; about 20 s)

A passive 12 s run (sim.passive, straight drive, odometry 50 Hz, h noise 5e-4 rad, twist
noise 2 %) is simulated once; then, for each round, a fresh :class:`LineFilter` is fed the
run's messages in log order and every ``add_normals`` call (3 lines: one pose query, one
pose-noise covariance, three propagations and updates, the outputs with one batched
eigvalsh) and every ``add_odom`` call is timed with perf_counter. Cost per line = cost of the
message / 3. The machine is a shared VM: the table gives the median and p95 of the fastest
round and of all rounds, and the process CPU time per message.

``--against TREE`` (another checkout of this repository, e.g. a ``git worktree`` of an older
commit): that tree's LineFilter is imported beside this one (under a package name of its own,
its own modules with it) and the two are timed in alternate rounds in this process, so that both
see the same machine. The shared VM's speed changes several times over within minutes, so a
ratio measured this way is far steadier than two runs' absolute figures; it is what converts a
figure measured on one day into another day's.
"""

import argparse
import atexit
import importlib
import os
import shutil
import sys
import tempfile
import time
import uuid

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines.core.line_filter import LineFilter  # noqa: E402
from active_sfm_lines.sim.passive import passive_run  # noqa: E402


def timed_round(run, cls=LineFilter):
    """Per-call wall times (s) of add_normals and add_odom, and CPU time per normals message."""
    f = cls(run.extrinsic, noise_h=5e-4, noise_twist=0.02)
    tn, to = [], []
    c0 = time.process_time()
    for kind, i in run.events:
        if kind == 'odom':
            t0 = time.perf_counter()
            f.add_odom(run.odom_t[i], run.odom_v[i], run.odom_w[i])
            to.append(time.perf_counter() - t0)
        else:
            t0 = time.perf_counter()
            f.add_normals(*run.normals[i])
            tn.append(time.perf_counter() - t0)
    cpu = (time.process_time() - c0) / len(tn)
    return np.array(tn[1:]), np.array(to), cpu      # the first message only starts lines


def other_line_filter(tree):
    """Import the LineFilter of checkout ``tree`` under a package name of its own (a symlink).

    Each call gets a new name, so that two trees never share a cached module.
    """
    pkg = os.path.join(os.path.abspath(tree), 'active_sfm_lines')
    if not os.path.isfile(os.path.join(pkg, 'core', 'line_filter.py')):
        raise SystemExit(f'--against: no active_sfm_lines/core/line_filter.py under {tree}')
    d = tempfile.mkdtemp(prefix='bench_filter_')
    atexit.register(shutil.rmtree, d, True)       # the symlink only; the modules stay loaded
    name = 'bench_ref_' + uuid.uuid4().hex[:12]
    os.symlink(pkg, os.path.join(d, name))
    sys.path.insert(0, d)
    return importlib.import_module(f'{name}.core.line_filter').LineFilter


def against(run, other, tree, rounds, n_lines):
    """Time this tree's filter and ``other`` (tree's) in alternate rounds; print the ratio."""
    med = {'this': [], 'other': []}
    for _ in range(rounds):
        med['this'].append(np.median(timed_round(run)[0]) * 1e6 / n_lines)
        med['other'].append(np.median(timed_round(run, other)[0]) * 1e6 / n_lines)
    this, oth = np.array(med['this']), np.array(med['other'])
    ratio = this / oth
    print(f'\nalternate rounds against {tree} (median per line per normals message, us):\n')
    print('| filter | fastest round | median round |')
    print('| --- | --- | --- |')
    print(f'| this tree | {this.min():.1f} | {np.median(this):.1f} |')
    print(f'| {tree} | {oth.min():.1f} | {np.median(oth):.1f} |')
    print(f'\nratio this / other: {np.median(ratio):.2f} median over rounds '
          f'({ratio.min():.2f} to {ratio.max():.2f}); fastest rounds {this.min() / oth.min():.2f}')
    return np.median(ratio)


def main(argv=None):
    """Print the benchmark table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rounds', type=int, default=7)
    ap.add_argument('--against', metavar='TREE',
                    help='another checkout to time in alternate rounds (module docstring)')
    a = ap.parse_args(argv)
    other = other_line_filter(a.against) if a.against else None     # a bad path: before work
    run = passive_run('straight', duration=12.0, seed=0, odom_noise=0.02, normal_noise=5e-4)
    n_lines = len(run.normals[0][1])
    rounds = [timed_round(run) for _ in range(a.rounds)]
    best = min(rounds, key=lambda r: np.median(r[0]))
    alln = np.concatenate([r[0] for r in rounds])
    allo = np.concatenate([r[1] for r in rounds])
    us = 1e6
    print(f'line filter, {n_lines} lines per normals message, {len(best[0])} messages x '
          f'{a.rounds} rounds\n')
    print('| quantity | median (us) | p95 (us) |')
    print('| --- | --- | --- |')
    print(f'| per line per normals message, fastest round | '
          f'{np.median(best[0]) * us / n_lines:.1f} | '
          f'{np.percentile(best[0], 95) * us / n_lines:.1f} |')
    print(f'| per line per normals message, all rounds | {np.median(alln) * us / n_lines:.1f} | '
          f'{np.percentile(alln, 95) * us / n_lines:.1f} |')
    print(f'| per normals message ({n_lines} lines), all rounds | {np.median(alln) * us:.1f} | '
          f'{np.percentile(alln, 95) * us:.1f} |')
    print(f'| per odometry message, all rounds | {np.median(allo) * us:.1f} | '
          f'{np.percentile(allo, 95) * us:.1f} |')
    cpu = np.median([r[2] for r in rounds])
    print(f'| CPU time per normals message incl. its share of odometry, median round | '
          f'{cpu * us:.1f} | |')
    if a.against:
        against(run, other, a.against, a.rounds, n_lines)
    return np.median(alln) / n_lines


if __name__ == '__main__':
    main()
