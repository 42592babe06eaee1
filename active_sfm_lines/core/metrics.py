"""Evaluation metrics shared by simulate, montecarlo, the demo and replay.

* error: the paper's total error ||L - L_est|| of L = [d; l h], sign-invariant
  (:func:`geometry.line_error`).
* convergence time: the first time after which the error stays below ``threshold`` (0.01);
  ``None`` if the error is not below it at the end.
* matching estimates with ground truth (:func:`truth_errors`, :func:`assign_ids`): the one
  rule the demo and the replay share. Ground truth and estimates are both
  ``{stamp: (ids, d, l, h)}``; an estimate is compared with the true line of the same id
  (through ``id_map`` when the ids come from the image tracker) at the same stamp.
"""

import json
import os
import tempfile

import numpy as np

from .geometry import line_error

CONVERGENCE_THRESHOLD = 0.01


def convergence_time(t, err, threshold=CONVERGENCE_THRESHOLD):
    """First time after which err (T, ...) stays below threshold; NaN where never converged."""
    t = np.asarray(t, float)
    err = np.asarray(err, float)
    above = err >= threshold
    # index of the last sample at or above the threshold, -1 if none
    last = np.where(above.any(0), len(t) - 1 - np.argmax(above[::-1], axis=0), -1)
    out = np.full(err.shape[1:], np.nan)
    ok = last < len(t) - 1
    out[ok] = t[last[ok] + 1]
    return out


def truth_errors(truth, stamp, ids, d, l, h, id_map=None):  # noqa: E741
    """Error of each estimated line (rows of ids, d, l, h) against the ground truth.

    ``truth``: ``{stamp: (ids, d, l, h)}``; the estimate of id ``i`` is compared with the true
    line of id ``id_map.get(i, i)`` at the same ``stamp``. Returns an array of len(ids), NaN
    where that stamp or that id has no ground truth.
    """
    err = np.full(len(ids), np.nan)
    tr = truth.get(stamp)
    if tr is None:
        return err
    pos = {int(i): k for k, i in enumerate(np.asarray(tr[0]).tolist())}
    id_map = id_map or {}
    for j, i in enumerate(np.asarray(ids).tolist()):
        k = pos.get(id_map.get(int(i), int(i)))
        if k is not None:
            err[j] = float(line_error(tr[1][k], tr[2][k], tr[3][k], d[j], l[j], h[j]))
    return err


def assign_ids(first_normals, truth, min_cos=0.99):
    """Give each tracker id the ground-truth id whose normal h is the closest at first sight.

    ``first_normals``: ``{tracker id: (stamp, h)}``, the id's first estimate; ``truth`` as in
    :func:`truth_errors`. Ids are assigned in increasing order, each truth id at most once and
    only where ``|h_true . h| > min_cos``. Returns ``{tracker id: truth id}``.
    """
    out, used = {}, set()
    for i, (stamp, h) in sorted(first_normals.items()):
        tids, _, _, th = truth[stamp]
        score = np.abs(np.asarray(th) @ np.asarray(h))
        for k in np.argsort(-score):
            if int(tids[k]) not in used and score[k] > min_cos:
                out[i] = int(tids[k])
                used.add(int(tids[k]))
                break
    return out


def _none_if_nan(x):
    return None if not np.isfinite(x) else float(x)


def lines_summary(ids, final_error, conv_time):
    """Return the ``lines`` list of every subcommand's --json summary."""
    return [{'id': int(i), 'error': float(e), 'convergence_time': _none_if_nan(c)}
            for i, e, c in zip(ids, final_error, conv_time)]


def montecarlo_summary(final_error, conv_time):
    """Summary of N runs: failures (no convergence), convergence time and error statistics."""
    final_error = np.asarray(final_error, float).ravel()
    conv_time = np.asarray(conv_time, float).ravel()
    ok = np.isfinite(conv_time)
    ct = conv_time[ok]
    return {
        'runs': int(final_error.size),
        'failures': int((~ok).sum()),
        'convergence_time': {'median': _none_if_nan(np.median(ct)) if ct.size else None,
                             'p95': _none_if_nan(np.percentile(ct, 95)) if ct.size else None},
        'error': {'median': float(np.median(final_error)),
                  'p95': float(np.percentile(final_error, 95)),
                  'max': float(np.max(final_error))},
    }


def format_table(summary):
    """Markdown table of a Monte Carlo summary."""
    ct, er = summary['convergence_time'], summary['error']

    def f(x, fmt):
        return 'n/a' if x is None else format(x, fmt)
    return '\n'.join([
        '| runs | failures | t_conv median (s) | t_conv p95 (s) | error median | error p95 '
        '| error max |',
        '|---|---|---|---|---|---|---|',
        f"| {summary['runs']} | {summary['failures']} | {f(ct['median'], '.3f')} | "
        f"{f(ct['p95'], '.3f')} | {er['median']:.2e} | {er['p95']:.2e} | {er['max']:.2e} |"])


def quantile_with_failures(conv_time, q):
    """q-th percentile of convergence times where a failure (NaN) counts as never (+inf).

    Linear interpolation as numpy's; None when the quantile falls among the failures.
    """
    ct = np.asarray(conv_time, float).ravel()
    if not ct.size:
        return None
    big = np.where(np.isfinite(ct), ct, np.inf)
    x = np.sort(big)
    pos = q / 100.0 * (len(x) - 1)
    lo, hi = int(np.floor(pos)), int(np.ceil(pos))
    if not np.isfinite(x[hi]):
        return None
    return float(x[lo] + (pos - lo) * (x[hi] - x[lo]))


def compare_summary(res):
    """Summary of one law on a Monte Carlo batch (:class:`simulation.SimResult`).

    Per line: failures (not below the threshold at the end), median and p95 of the
    convergence time over all lines with failures as never (None: the quantile is a failure),
    final error (median, p95, max); per run: path length int |nu| dt and effort
    int |nu|^2 dt of the camera (median, p95), and the runs halted for divergence.
    """
    ct = res.convergence_time()
    err = res.error[-1]
    dt = np.diff(res.t)[:, None]
    speed = np.linalg.norm(res.nu[:-1], axis=-1)            # each command held over its step
    path = np.sum(speed * dt, 0)
    effort = np.sum(speed ** 2 * dt, 0)
    return {
        'lines': int(ct.size), 'failures': int((~np.isfinite(ct)).sum()),
        'convergence_time': {'median': quantile_with_failures(ct, 50),
                             'p95': quantile_with_failures(ct, 95)},
        'error': {'median': float(np.median(err)), 'p95': float(np.percentile(err, 95)),
                  'max': float(np.max(err))},
        'path_length': {'median': float(np.median(path)), 'p95': float(np.percentile(path, 95))},
        'effort': {'median': float(np.median(effort)), 'p95': float(np.percentile(effort, 95))},
        'diverged': int(np.isfinite(res.diverged_at).sum()),
        'duration': float(res.t[-1]),
    }


def format_compare(rows, cases=None):
    """Markdown table of :func:`compare_summary` results: [(label, summary)].

    ``cases``: one name per row, put in a first column 'case' (tables of several settings).
    """
    def t(x, s):
        return f"> {s['duration']:g}" if x is None else f'{x:.3f}'
    head = ('| law | lines | failures | t_conv median (s) | t_conv p95 (s) | error median '
            '| error p95 | path median (m) | effort median (m^2/s) |')
    out = [head, '|---' * 9 + '|']
    if cases is not None:
        out = ['| case ' + head, '|---' * 10 + '|']
    for k, (lab, s) in enumerate(rows):
        ct, er = s['convergence_time'], s['error']
        out.append(('' if cases is None else f'| {cases[k]} ')
                   + f"| {lab} | {s['lines']} | {s['failures']} | {t(ct['median'], s)} | "
                   f"{t(ct['p95'], s)} | {er['median']:.2e} | {er['p95']:.2e} | "
                   f"{s['path_length']['median']:.2f} | {s['effort']['median']:.2f} |")
    return '\n'.join(out)


def write_atomically(path, write, binary=False):
    """Create ``path`` (and its directory) through ``write(file)``, atomically.

    Written to a temporary file in the same directory, then renamed over ``path``, so an
    interrupted write leaves the old file (or none), never half of one.
    """
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{os.path.basename(path)}.', suffix='.tmp', dir=d)
    try:
        with os.fdopen(fd, 'wb' if binary else 'w') as f:
            write(f)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def write_json(path, obj):
    """Write a --json summary to ``path`` atomically (:func:`write_atomically`); no-op if falsy."""
    if path:
        text = json.dumps(obj, indent=2)
        write_atomically(path, lambda f: f.write(text))


def disagreement_series(series, reference):
    """Error of ``series`` against ``reference`` at the stamps both have, per id: (t, err)."""
    out = {}
    for i, s in series.items():
        r = reference.get(i)
        if r is None:
            continue
        pos = {t: k for k, t in enumerate(r['stamp'].tolist())}
        ks = [(j, pos[t]) for j, t in enumerate(s['stamp'].tolist()) if t in pos]
        if not ks:
            continue
        a, b = np.array([j for j, _ in ks]), np.array([k for _, k in ks])
        out[i] = (s['t'][a], line_error(s['d'][a], s['l'][a], s['h'][a],
                                        r['d'][b], r['l'][b], r['h'][b]))
    return out
