"""Benchmark of the line filter: cost per line per normals message (3 lines, 30 Hz).

Run: python bench/bench_filter.py [--rounds N] [--against TREE [--identical]]
(a Markdown table; about 20 s)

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

``--identical`` (with ``--against``): before the timing, both filters are fed the same 12
passive runs (straight, arc, rotation, creep x exact data, 2 % odometry, 2 % odometry and h
noise 5e-4 rad; seed 3) and every array of every ``add_normals`` result and of the final state
(Q, c, P, C, estimates(), twist_scale) is compared: the largest absolute difference is printed
(0.0: a cost change that keeps the results bit-identical).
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


def _arrays(x):
    """Every numeric array in a (nested) result, in a fixed order, as flat float arrays."""
    if isinstance(x, dict):
        return [a for k in sorted(x) for a in _arrays(x[k])]
    if isinstance(x, (list, tuple)):
        return [a for v in x for a in _arrays(v)]
    a = np.asarray(x)
    return [a.astype(float).ravel()] if a.dtype.kind in 'fiub' else []


def largest_difference(other, runs):
    """Largest absolute difference between this tree's and ``other``'s outputs on ``runs``.

    NaN in both at the same place counts as equal; a different layout raises AssertionError.
    """
    worst = 0.0
    for run in runs:
        out = []
        for cls in (LineFilter, other):
            f = cls(run.extrinsic, noise_h=5e-4, noise_twist=0.02)
            res = run.feed(f)
            out.append(_arrays(res + [f.Q, f.c, f.P, f.C, f.estimates(), f.twist_scale]))
        assert len(out[0]) == len(out[1]), 'the trees return different results'
        for a, b in zip(*out):
            assert a.shape == b.shape, 'the trees return arrays of different shapes'
            diff = np.abs(a - b)[~(np.isnan(a) & np.isnan(b))]
            if diff.size:
                worst = max(worst, float(np.nan_to_num(diff.max(), nan=np.inf)))
    return worst


def identity_runs():
    """Return the 12 passive runs of ``--identical``."""
    return [passive_run(m, duration=12.0, seed=3, odom_noise=on, normal_noise=nn)
            for m in ('straight', 'arc', 'rotation', 'creep')
            for on, nn in ((0.0, 0.0), (0.02, 0.0), (0.02, 5e-4))]


def main(argv=None):
    """Print the benchmark table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rounds', type=int, default=7)
    ap.add_argument('--against', metavar='TREE',
                    help='another checkout to time in alternate rounds (module docstring)')
    ap.add_argument('--identical', action='store_true',
                    help='with --against: first compare both filters\' results on 12 runs')
    a = ap.parse_args(argv)
    if a.identical and not a.against:
        ap.error('--identical needs --against TREE')
    other = other_line_filter(a.against) if a.against else None     # a bad path: before work
    if a.identical:
        d = largest_difference(other, identity_runs())
        print(f'results against {a.against} on 12 passive runs: largest difference {d:.3g}'
              f'{" (bit-identical)" if d == 0 else ""}\n')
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
