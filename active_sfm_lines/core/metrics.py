"""Evaluation metrics shared by simulate, montecarlo, the demo and replay.

* error: the paper's total error ||L - L_est|| of L = [d; l h], sign-invariant
  (:func:`geometry.line_error`).
* convergence time: the first time after which the error stays below ``threshold`` (0.01);
  ``None`` if the error is not below it at the end.
"""

import json
import os

import numpy as np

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


def write_json(path, obj):
    """Write a --json summary to ``path`` (creating its directory); no-op if path is falsy."""
    if path:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, 'w') as f:
            json.dump(obj, f, indent=2)
