"""Issue 11 acceptance through the replay: observer, filter and batch on passive bags.

Run: python bench/accept_methods.py [--seeds 10] [--json out.json]   (about 5 minutes of CPU)

Bags (bags.record.record_passive, written with bags.bagio like record_sim): straight drive,
arc, rotation in place, slow creep; odometry 50 Hz, normals 30 Hz, 12 s, three lines 1.5 to
3 m ahead. Every figure comes from ``replay``'s path (bags.replay.replay_bag: the node's
message handling and core, MethodEstimator, which runs observer and filter on every
message) and its batch (bags.compare.batch_estimates); errors are the paper's line error at
the final stamp against ground_truth/lines.

1. Noise-free (seed 0): the filter with the default parameters (noise_h 5e-4 rad,
   noise_twist 0.02) and told the odometry is exact (noise_twist 0): within 3x of the batch
   and <= 5e-4, every line; the default observer <= 0.01, every line.
2. h noise 5e-4 rad, twist 2 % (seeds 0..seeds-1): the filter's median within 1.5x of the
   batch's median, every line; the default observer's median no worse than the observer
   with constant alpha 2000.
"""

import argparse
import json
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines.bags.compare import batch_estimates  # noqa: E402
from active_sfm_lines.bags.record import passive_params, record_passive  # noqa: E402
from active_sfm_lines.bags.replay import estimator_params, replay_bag  # noqa: E402
from active_sfm_lines.core.metrics import write_atomically  # noqa: E402
from active_sfm_lines.sim.passive import MOTIONS  # noqa: E402

CONST_2000 = {'alpha': 2000.0, 'alpha_final': 0.0}


def final_errors(res, est):
    """Error of each line's last estimate of ``est`` entries, in id order (N,)."""
    series = res.series(est)
    return np.array([series[i]['error'][-1] for i in sorted(series)])


def run_bag(path, motion, overrides=None, batch=False):
    """Replay a bag; return {'observer', 'filter'[, 'batch']: final errors (3,)}."""
    params = estimator_params('', dict(passive_params(motion), **(overrides or {})))
    res = replay_bag(path, params, keep=True)
    out = {m: final_errors(res, res.alt[m]) for m in ('observer', 'filter')}
    if batch:
        out['batch'] = final_errors(res, batch_estimates(res, params))
    return out


def fmt(x):
    """Compact float list."""
    return '[' + ', '.join(f'{v:.2e}' for v in np.atleast_1d(x)) + ']'


def main(argv=None):
    """Record the bags, replay them, print the Markdown tables; return the results."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, default=10)
    ap.add_argument('--bags', default=','.join(MOTIONS))
    ap.add_argument('--json', default=None)
    a = ap.parse_args(argv)
    bags = a.bags.split(',')
    res = {'noise_free': {}, 'noisy': {}}
    with tempfile.TemporaryDirectory() as tmp:
        print('## 1. Noise-free (seed 0), final error per line\n')
        print('| bag | batch | filter (default) | ratio | filter (noise_twist 0) | ratio '
              '| observer (default) | filter default pass | filter nt=0 pass | observer pass |')
        print('|---|---|---|---|---|---|---|---|---|---|')
        for motion in bags:
            path = os.path.join(tmp, f'{motion}_nf')
            record_passive(path, motion, seed=0)
            r = run_bag(path, motion, batch=True)
            r0 = run_bag(path, motion, {'noise_twist': 0.0})
            eb, ef, ef0, eo = r['batch'], r['filter'], r0['filter'], r['observer']
            pf = bool(np.all(ef <= 3 * eb) and np.all(ef <= 5e-4))
            pf0 = bool(np.all(ef0 <= 3 * eb) and np.all(ef0 <= 5e-4))
            po = bool(np.all(eo <= 0.01))
            res['noise_free'][motion] = {'batch': eb.tolist(), 'filter': ef.tolist(),
                                         'filter_noise_twist_0': ef0.tolist(),
                                         'observer': eo.tolist(), 'pass_filter': pf,
                                         'pass_filter_noise_twist_0': pf0, 'pass_observer': po}
            print(f'| {motion} | {fmt(eb)} | {fmt(ef)} | {fmt(ef / eb)} | {fmt(ef0)} '
                  f'| {fmt(ef0 / eb)} | {fmt(eo)} | {pf} | {pf0} | {po} |', flush=True)
        print(f'\n## 2. h noise 5e-4 rad, twist 2 %, seeds 0..{a.seeds - 1}: medians per line\n')
        print('| bag | batch | filter | ratio | pass (<= 1.5) | observer (default) '
              '| observer alpha 2000 | pass (default <= 2000) |')
        print('|---|---|---|---|---|---|---|---|')
        for motion in bags:
            E = {'batch': [], 'filter': [], 'observer': [], 'const2000': []}
            for seed in range(a.seeds):
                path = os.path.join(tmp, f'{motion}_{seed}')
                record_passive(path, motion, seed=seed, odom_noise=0.02, normal_noise=5e-4)
                r = run_bag(path, motion, batch=True)
                for k in ('batch', 'filter', 'observer'):
                    E[k].append(r[k])
                E['const2000'].append(run_bag(path, motion, CONST_2000)['observer'])
            M = {k: np.median(np.array(v), 0) for k, v in E.items()}
            pf = bool(np.all(M['filter'] <= 1.5 * M['batch']))
            po = bool(np.all(M['observer'] <= M['const2000']))
            res['noisy'][motion] = {k: np.array(v).tolist() for k, v in E.items()}
            res['noisy'][motion].update(pass_filter=pf, pass_observer=po)
            print(f"| {motion} | {fmt(M['batch'])} | {fmt(M['filter'])} "
                  f"| {fmt(M['filter'] / M['batch'])} | {pf} | {fmt(M['observer'])} "
                  f"| {fmt(M['const2000'])} | {po} |", flush=True)
    if a.json:
        write_atomically(a.json, lambda fh: json.dump(res, fh, indent=1))
    return res


if __name__ == '__main__':
    main()
