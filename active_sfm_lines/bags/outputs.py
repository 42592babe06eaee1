"""What ``replay`` writes: the output directory (atomically), CSVs, summary, progress bar.

The output is written into a hidden temporary sibling directory and renamed at the end: an
interrupted or failed replay leaves nothing behind, and an existing output replaced with
``--overwrite`` survives an interrupted replacement.
"""

import csv
import json
import os
from pathlib import Path
import shutil
import sys
import tempfile
import time

import numpy as np

from ..core import metrics
from ..guards import DeferredSignals
from .bagio import BagExistsError, BagWriter

#: The estimates topic of the output bag and its type.
ESTIMATES = ('lines/estimates', 'sensor_msgs/msg/PointCloud2')
#: image mode: the tracker's outputs, written into the same bag
LINES = (('lines/normals', 'sensor_msgs/msg/PointCloud2'),
         ('lines/segments', 'sensor_msgs/msg/PointCloud2'))


class Progress:
    """A one-line progress bar on stderr (only when enabled; redrawn at most 10 times/s)."""

    def __init__(self, total, enabled, stream=None):
        self.total = max(int(total), 1)
        self.enabled = bool(enabled)
        self.stream = stream or sys.stderr
        self.t_last = 0.0
        self.t0 = time.perf_counter()
        self.shown = False

    def update(self, n, force=False):
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.t_last < 0.1:
            return
        self.t_last = now
        frac = min(n / self.total, 1.0)
        width = 30
        bar = '#' * int(frac * width) + '.' * (width - int(frac * width))
        rate = n / max(now - self.t0, 1e-9)
        self.stream.write(f'\rreplay [{bar}] {100 * frac:5.1f}% {n}/{self.total} msgs '
                          f'{rate:8.0f} msg/s')
        self.stream.flush()
        self.shown = True

    def close(self, n):
        if self.enabled:
            self.update(n, force=True)
            self.stream.write('\n')
            self.stream.flush()


_CSV_HEAD = ['stamp', 't', 'dx', 'dy', 'dz', 'hx', 'hy', 'hz', 'l', 'chi_x', 'chi_y', 'chi_z',
             'sigma2_1', 'sigma2_2', 'innovation', 'gain', 'converged', 'reset', 'failed',
             'error']


def _write_csv(path, s):
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(_CSV_HEAD)
        err = s['error']
        for k in range(len(s['t'])):
            e = '' if err is None or not np.isfinite(err[k]) else repr(float(err[k]))
            w.writerow([f"{s['stamp'][k]:.9f}", f"{s['t'][k]:.9f}"]
                       + [repr(float(x)) for x in s['d'][k]]
                       + [repr(float(x)) for x in s['h'][k]] + [repr(float(s['l'][k]))]
                       + [repr(float(x)) for x in s['chi'][k]]
                       + [repr(float(x)) for x in s['sigma2'][k]]
                       + [repr(float(s['innovation'][k])), repr(float(s['gain'][k])),
                          int(s['converged'][k]), int(s['reset'][k]), int(s['failed'][k]), e])


def summarize(res, series):
    """Return the summary dict (``--json``: ``lines`` as in the Core issue, plus more)."""
    lines = []
    for i, s in sorted(series.items()):
        e = s['error']
        ok = e is not None and np.isfinite(e[-1]) if e is not None else False
        if e is not None:
            fin = np.isfinite(e)
            conv = float(metrics.convergence_time(s['t'][fin], e[fin]))
        entry = {'id': int(i),
                 'error': float(e[np.isfinite(e)][-1]) if e is not None else None,
                 'convergence_time': (None if e is None or not np.isfinite(conv)
                                      else conv),
                 'depth': float(s['l'][-1]), 'messages': int(len(s['t'])),
                 'converged_flag': bool(s['converged'][-1]),
                 'final_stamp': float(s['stamp'][-1])}
        if not ok and e is not None:
            entry['note'] = 'last estimate had no ground truth at its stamp'
        if res.input == 'images' and res.truth:
            entry['truth_id'] = res.id_map.get(i)
        lines.append(entry)
    speed = res.bag_duration / res.wall if res.wall > 0 else None
    out = {'lines': lines, 'method': res.method, 'input': res.input, 'messages': res.counts,
           'estimates': len(res.est), 'dropped': res.dropped, 'drop_reasons': res.reasons,
           'bag_duration': res.bag_duration, 'replay_wall_time': res.wall,
           'speed': speed, 'ground_truth': bool(res.truth),
           'time_resets': list(getattr(res, 'time_resets', []))}
    if res.tracker:
        out['tracker'] = res.tracker
    return out


def format_table(summary):
    """Markdown table of the per-line summary."""
    def f(x, fmt):
        return 'n/a' if x is None else format(x, fmt)
    rows = ['| line | estimates | final depth (m) | final error | convergence time (s) |',
            '|---|---|---|---|---|']
    for ln in summary['lines']:
        rows.append(f"| {ln['id']} | {ln['messages']} | {ln['depth']:.4f} | "
                    f"{f(ln['error'], '.3g')} | {f(ln['convergence_time'], '.3f')} |")
    return '\n'.join(rows)


def check_output(out, overwrite):
    """Refuse an existing ``out`` (BagExistsError) unless ``overwrite`` and a replay output."""
    if not (out.exists() or out.is_symlink()):
        return
    if not overwrite:
        raise BagExistsError(f'output {out} already exists (use --overwrite to replace it)')
    if out.is_symlink() or not out.is_dir():
        raise BagExistsError(f'output {out} exists and is not a directory; not replacing it')
    if any(out.iterdir()) and not (out / 'summary.json').is_file():
        raise BagExistsError(f'output {out} is a non-empty directory that is not a replay '
                             'output (no summary.json); not replacing it')


def write(out, overwrite, res, series, summary, storage='mcap', figures=True, extra=None):
    """Write the estimates bag, one CSV per line, figures and the summary into ``out``.

    Returns the summary table (markdown). ``summary['files']`` lists what was written.
    ``extra``: optional ``f(directory) -> [file names]`` writing more files (``--compare``).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        # the temporary directory and its name in ``tmp`` together: a Ctrl-C right after
        # mkdtemp (held, then raised here, inside the try) cannot leave it behind
        with DeferredSignals(redeliver=True):
            tmp = Path(tempfile.mkdtemp(prefix=f'.{out.name}.', suffix='.partial',
                                        dir=out.parent))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        with BagWriter(tmp / 'estimates', storage=storage) as w:
            w.add_topic(*ESTIMATES)
            for log_ns, cloud, _, _ in res.est:
                w.write(ESTIMATES[0], log_ns, cloud)
            lines = getattr(res, 'lines', None) or []
            if lines:
                for name, typ in LINES:
                    w.add_topic(name, typ)
                for log_ns, normals, segments in lines:
                    w.write(LINES[0][0], log_ns, normals)
                    if segments is not None:
                        w.write(LINES[1][0], log_ns, segments)
        files = ['estimates/']
        for i, s in sorted(series.items()):
            _write_csv(tmp / f'line_{i}.csv', s)
            files.append(f'line_{i}.csv')
        if figures:
            from ..figures import replay_figures
            files += replay_figures(res, series, str(tmp))
        if extra is not None:
            files += extra(tmp)
        summary['files'] = files + ['summary.md', 'summary.json']
        table = format_table(summary)
        (tmp / 'summary.md').write_text(table + '\n')
        (tmp / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
        # the install holds SIGINT/SIGTERM until done: no half-replaced output, no leftover
        with DeferredSignals(redeliver=True):
            old = None
            if out.exists():
                check_output(out, overwrite)
                old = Path(tempfile.mkdtemp(prefix=f'.{out.name}.', suffix='.old',
                                            dir=out.parent))
                os.rename(out, old / 'replaced')
            try:
                os.rename(tmp, out)
            except BaseException:
                if old is not None:
                    os.rename(old / 'replaced', out)
                raise
            finally:
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        if tmp is not None:
            with DeferredSignals(redeliver=True):
                shutil.rmtree(tmp, ignore_errors=True)
        raise
    return table
