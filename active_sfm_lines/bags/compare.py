"""The batch reference and the comparison of the three methods on one bag (replay options).

* ``replay BAG --method batch``: :func:`batch_estimates` fits every line of the bag at once
  (:func:`core.batch.fit_bag`: the same line model and dead-reckoned poses as the filter,
  residual = angle between measured and predicted h, optional robust loss) and reports the
  fitted line in the camera frame at every stamp it was seen, in the layout of the
  estimator's results, so the replay writes the same outputs for it.
* ``replay BAG --compare``: the observer and the filter (both run on every message by the
  node's core, :class:`core.methods.MethodEstimator`) and the batch on the same bag;
  :func:`compare` makes one table per line -- the final error and the convergence time
  against ``ground_truth/lines`` where the bag has it, otherwise the disagreement of the
  methods' final estimates (the paper's error between two estimates) -- and
  :func:`figures.compare_figure` one figure of the error (or the disagreement with the batch)
  over time of all three.
"""

import numpy as np

from ..core import metrics
from ..core.batch import fit_bag
from ..core.extrinsic import Extrinsic
from ..core.geometry import line_error
from ..ros import msgs

METHODS = ('observer', 'filter', 'batch')


def batch_estimates(res, params, loss='l2', loss_scale=3.0, min_views=10):
    """Fit the replayed bag's data at once; entries (log_ns, cloud, t, result) like res.est.

    ``res``: a ReplayResult made with ``keep`` (its accepted normals and odometry);
    ``params``: the estimator parameters (extrinsic, noise_h, initial_depth, odom_hold,
    converged_std). One entry per normals message that has a fitted line (lines seen fewer
    than ``min_views`` times are not fitted); the cloud carries the normals' header. The
    result has the estimator's keys: ``innovation`` is the angle between the measured and
    the fitted normal, ``sigma2`` the observer's of the same message, ``gain`` NaN,
    ``converged`` std_max <= converged_std, ``reset`` and ``failed`` False.
    """
    ext = Extrinsic.from_rpy(list(params['camera_xyz']), list(params['camera_rpy']))
    fits = fit_bag(res.odom, res.normals, ext, noise_h=params['noise_h'], loss=loss,
                   loss_scale=loss_scale, initial_depth=params['initial_depth'],
                   odom_hold=params['odom_hold'], min_views=min_views)
    index = {i: {t: k for k, t in enumerate(b.t.tolist())} for i, b in fits.items()}
    out = []
    for (log_ns, cloud, t, r), (tn, ids, h) in zip(res.est, res.normals):
        rows = []
        for j, i in enumerate(np.asarray(ids).tolist()):
            k = index.get(int(i), {}).get(float(tn))
            if k is not None:
                rows.append((j, int(i), k))
        if not rows:
            continue
        b = [fits[i] for _, i, _ in rows]
        d = np.array([f.d[k] for f, (_, _, k) in zip(b, rows)])
        ll = np.array([f.l[k] for f, (_, _, k) in zip(b, rows)])
        hh = np.array([f.h[k] for f, (_, _, k) in zip(b, rows)])
        hm = np.asarray(h, float).reshape(-1, 3)[[j for j, _, _ in rows]]
        cosang = np.clip(np.abs(np.sum(hh * hm, -1)), 0.0, 1.0)
        std = np.array([f.std_max[k] for f, (_, _, k) in zip(b, rows)])
        n = len(rows)
        sig = np.asarray(r['sigma2'])
        pos = {int(i): j for j, i in enumerate(np.asarray(r['ids']).tolist())}
        rr = {'ids': np.array([i for _, i, _ in rows], np.uint32), 'd': d, 'l': ll, 'h': hh,
              'chi': d / ll[:, None], 'innovation': np.arccos(cosang),
              'sigma2': np.array([sig[pos[i]] if i in pos else (np.nan, np.nan)
                                  for _, i, _ in rows]).reshape(n, 2),
              'gain': np.full(n, np.nan), 'converged': std <= params['converged_std'],
              'reset': np.zeros(n, bool), 'failed': np.zeros(n, bool), 'std_max': std,
              'new': np.zeros(n, bool), 'method': 'batch'}
        est = msgs.estimates_to_cloud(cloud.header, rr['ids'], d, hh, ll)
        out.append((log_ns, est, t, rr))
    return out


def compare(series_by_method, ground_truth):
    """Per-line comparison of the methods' series ({method: {id: series}}).

    Returns {'ground_truth': bool, 'lines': [{'id', 'methods': {method: {...}}}]}: with
    ground truth, per method the final error and the convergence time (s, None if not
    converged; None for the batch, whose estimate at every stamp uses all of the bag);
    without, per method its disagreement (the error between the final estimates, each at
    its own last stamp) with every other method.
    """
    ids = sorted(set().union(*[set(s) for s in series_by_method.values()]))
    lines = []
    for i in ids:
        entry = {'id': int(i), 'methods': {}}
        for m, series in series_by_method.items():
            s = series.get(i)
            if s is None:
                entry['methods'][m] = None
                continue
            e = {'final_stamp': float(s['stamp'][-1]), 'depth': float(s['l'][-1]),
                 'messages': int(len(s['t']))}
            if ground_truth:
                err = s['error']
                fin = np.isfinite(err) if err is not None else None
                if err is None or not fin.any():
                    e.update(error=None, convergence_time=None)
                else:
                    ct = float(metrics.convergence_time(s['t'][fin], err[fin]))
                    if m == 'batch':        # every stamp's estimate uses all of the bag
                        ct = float('nan')
                    e.update(error=float(err[fin][-1]),
                             convergence_time=None if not np.isfinite(ct) else ct)
            else:
                dis = {}
                for m2, series2 in series_by_method.items():
                    s2 = series2.get(i)
                    if m2 != m and s2 is not None:
                        dis[m2] = float(line_error(s['d'][-1], s['l'][-1], s['h'][-1],
                                                   s2['d'][-1], s2['l'][-1], s2['h'][-1]))
                e['disagreement'] = dis
            entry['methods'][m] = e
        lines.append(entry)
    return {'ground_truth': bool(ground_truth), 'lines': lines}


def format_compare(cmp):
    """Markdown: one table per line."""
    def f(x, fmt):
        return 'n/a' if x is None else format(x, fmt)
    methods = [m for m in METHODS if any(m in ln['methods'] for ln in cmp['lines'])]
    out = []
    for ln in cmp['lines']:
        out.append(f"line {ln['id']}:\n")
        if cmp['ground_truth']:
            out += ['| method | final error | convergence time (s) | final depth (m) |',
                    '|---|---|---|---|']
            for m in methods:
                e = ln['methods'].get(m)
                if e is None:
                    out.append(f'| {m} | n/a | n/a | n/a |')
                else:
                    ct = ('n/a (all data)' if m == 'batch'
                          else f(e['convergence_time'], '.3f'))
                    out.append(f"| {m} | {f(e['error'], '.3g')} | {ct} | {e['depth']:.4f} |")
        else:
            out += ['| method | final depth (m) | ' + ' | '.join(f'vs {m}' for m in methods)
                    + ' |', '|---|---|' + '---|' * len(methods)]
            for m in methods:
                e = ln['methods'].get(m)
                if e is None:
                    out.append(f'| {m} | n/a |' + ' n/a |' * len(methods))
                    continue
                cells = ['-' if m2 == m else f(e['disagreement'].get(m2), '.3g')
                         for m2 in methods]
                out.append(f"| {m} | {e['depth']:.4f} | " + ' | '.join(cells) + ' |')
        out.append('')
    return '\n'.join(out).rstrip() + '\n'
