"""Acceptance run of the line filter against the batch reference (issue 11), at full size.

Run: python bench/accept_filter.py [--seeds 10] [--mc 50] [--json out.json]
(prints Markdown tables; about 3 minutes of CPU)

Bags: sim.passive's straight drive, arc, rotation in place and slow creep; odometry 50 Hz,
normals 30 Hz, 12 s, three lines 1.5 to 3 m ahead. Errors are line_error at the final stamp
in the final camera frame (ground truth), per line.

1. Noise-free (seed 0): the filter within 3x of the batch and at most 5e-4, for every line of
   every bag. Two filter configurations: ``matched`` (the filter told the data's noise:
   noise_h = 1e-5 rad -- the dead-reckoning model error -- and noise_twist = 0) and
   ``default`` (noise_h = 5e-4, noise_twist = 0.02, the noisy bags' values; adapt_twist on).
2. Noisy (h noise 5e-4 rad, twist noise 2 %, seeds 0..seeds-1), filter with the default
   (= matched) configuration: median over the seeds of the filter's error within 1.5x of
   the batch's median, every line of every bag. Also printed: the median of the per-seed
   ratios and the RMS errors.
3. NEES of the filter at the final stamp (chart coordinates, 4 dof) averaged over ``mc``
   noisy runs (seeds 0..mc-1) and the three lines: within [0.5, 2] x 4, per bag.
"""

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines.core.batch import fit_bag  # noqa: E402
from active_sfm_lines.core.geometry import line_error  # noqa: E402
from active_sfm_lines.core.line_filter import LineFilter, nees  # noqa: E402
from active_sfm_lines.core.metrics import write_atomically  # noqa: E402
from active_sfm_lines.sim.passive import MOTIONS, passive_run  # noqa: E402

DEFAULT = {'noise_h': 5e-4, 'noise_twist': 0.02}
MATCHED_NOISE_FREE = {'noise_h': 1e-5, 'noise_twist': 0.0}


def final_errors(run, est):
    """line_error of estimates (dict d, l, h in the message's order) at the final stamp."""
    _, _, d, l, h = run.truth[-1]
    return line_error(d, l, h, est['d'], est['l'], est['h'])


def filter_run(run, params):
    """Feed a run to a fresh filter; return (final errors (N,), final NEES (N,))."""
    f = LineFilter(run.extrinsic, **params)
    out = run.feed(f)[-1]
    _, _, d, l, h = run.truth[-1]
    rows = [f._ids.index(int(i)) for i in out['ids']]
    return final_errors(run, out), nees(f.Q[rows], f.c[rows], f.P[rows], d, l, h)


def batch_run(run, noise_h=5e-4):
    """Batch fit of a run; final errors (N,) in the order of the last message's ids."""
    fits = fit_bag((run.odom_t, run.odom_v, run.odom_w), run.normals, run.extrinsic,
                   noise_h=noise_h)
    ids = run.truth[-1][1]
    est = {k: np.array([getattr(fits[int(i)], k)[-1] for i in ids]) for k in ('d', 'l', 'h')}
    return final_errors(run, est)


def fmt(x):
    """Compact float list."""
    return '[' + ', '.join(f'{v:.2e}' for v in np.atleast_1d(x)) + ']'


def main(argv=None):
    """Run the acceptance and print the tables; returns the results dict."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, default=10)
    ap.add_argument('--mc', type=int, default=50)
    ap.add_argument('--bags', default=','.join(MOTIONS))
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    bags = a.bags.split(',')
    res = {'noise_free': {}, 'noisy': {}, 'nees': {}}
    ok_all = True
    print('## 1. Noise-free (seed 0), final line_error per line\n')
    print('| bag | batch | filter matched | ratio | filter default | ratio | pass (matched) '
          '| pass (default) |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    for bag in bags:
        run = passive_run(bag, seed=0)
        eb = batch_run(run)
        em, _ = filter_run(run, MATCHED_NOISE_FREE)
        ed, _ = filter_run(run, DEFAULT)
        pm = bool(np.all(em <= np.maximum(3 * eb, 0)) and np.all(em <= 5e-4))
        pd = bool(np.all(ed <= 3 * eb) and np.all(ed <= 5e-4))
        ok_all &= pm and pd
        res['noise_free'][bag] = {'batch': eb.tolist(), 'matched': em.tolist(),
                                  'default': ed.tolist(), 'pass_matched': pm,
                                  'pass_default': pd}
        print(f'| {bag} | {fmt(eb)} | {fmt(em)} | {fmt(em / eb)} | {fmt(ed)} | {fmt(ed / eb)} '
              f'| {pm} | {pd} |')
    print(f'\n## 2. Noisy (h 5e-4 rad, twist 2 %), seeds 0..{a.seeds - 1}; filter {DEFAULT}\n')
    print('| bag | batch median | filter median | ratio of medians | median of ratios '
          '| batch RMS | filter RMS | pass |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    nees_runs = {bag: [] for bag in bags}
    for bag in bags:
        E, B = [], []
        for seed in range(max(a.seeds, a.mc)):
            run = passive_run(bag, seed=seed, odom_noise=0.02, normal_noise=5e-4)
            e, ne = filter_run(run, DEFAULT)
            nees_runs[bag].append(ne)
            if seed < a.seeds:
                E.append(e)
                B.append(batch_run(run))
        E, B = np.array(E), np.array(B)
        mf, mb = np.median(E, 0), np.median(B, 0)
        p = bool(np.all(mf <= 1.5 * mb))
        ok_all &= p
        res['noisy'][bag] = {'filter': E.tolist(), 'batch': B.tolist(),
                             'ratio_of_medians': (mf / mb).tolist(),
                             'median_of_ratios': np.median(E / B, 0).tolist(), 'pass': p}
        print(f'| {bag} | {fmt(mb)} | {fmt(mf)} | {fmt(mf / mb)} | {fmt(np.median(E / B, 0))} '
              f'| {fmt(np.sqrt(np.mean(B ** 2, 0)))} | {fmt(np.sqrt(np.mean(E ** 2, 0)))} '
              f'| {p} |')
    print(f'\n## 3. NEES at the final stamp, {a.mc} noisy runs x 3 lines (target [2, 8])\n')
    print('| bag | mean NEES | per line | median | pass |')
    print('| --- | --- | --- | --- | --- |')
    for bag in bags:
        N = np.array(nees_runs[bag][:a.mc])
        m = float(N.mean())
        p = 2.0 <= m <= 8.0
        ok_all &= p
        res['nees'][bag] = {'mean': m, 'per_line': N.mean(0).tolist(),
                            'median': float(np.median(N)), 'pass': p}
        print(f'| {bag} | {m:.2f} | {fmt(N.mean(0))} | {np.median(N):.2f} | {p} |')
    res['pass'] = bool(ok_all)
    verdict = 'PASS' if ok_all else 'FAIL'
    print(f'\nall criteria (noise-free matched and default, noisy, NEES): {verdict}')
    if a.json:
        write_atomically(a.json, lambda fh: json.dump(res, fh, indent=1))
    return res


if __name__ == '__main__':
    main()
