"""The README's law comparison: every variant on the same seeded lines, six settings.

``python bench/compare_laws.py [--runs 100] [--seed 5] [--out out/compare] [--filter]``
runs ``active-sfm-lines montecarlo --compare`` for 6 dof / one line, planar / one line and
planar / three lines (nu0 = nu_max = 1 m/s), noise-free and with the closed-loop noise
(2e-4 rad on h, 2 % on each twist component) under the paper's observer (alpha = 2000) and
under the estimator node's gain schedule (alpha 300 -> 5); with ``--filter`` also with the
line filter as the estimator (slow: one EKF per run). Writes one JSON per setting and
``compare.md``, the tables of the README (``--render``: only the tables, from the JSONs).
"""

import argparse
import contextlib
import io
import json
import os
import sys
import time

from active_sfm_lines.cli import main
from active_sfm_lines.core.metrics import format_compare, write_atomically

SCENARIOS = (('6 dof, one line', ['--base', '6dof', '--lines', '1']),
             ('planar, one line', ['--base', 'planar', '--lines', '1']),
             ('planar, three lines', ['--base', 'planar', '--lines', '3']))
NOISE = ['--noise-h', '2e-4', '--noise-twist', '0.02']
SETTINGS = (('noise-free', []),
            ('closed-loop noise, paper observer (alpha 2000)', NOISE),
            ('closed-loop noise, node schedule (alpha 300 -> 5)',
             NOISE + ['--alpha', '300', '--alpha-final', '5']),
            ('closed-loop noise, node schedule (information: 3e5, kappa 10, floor 5)',
             NOISE + ['--alpha', '3e5', '--alpha-final', '5', '--gain-schedule', 'information',
                      '--alpha-kappa', '10']))
FILTER = ('closed-loop noise, line filter', NOISE + ['--estimator', 'filter'])


def run(args, path):
    """Run one montecarlo --compare; return (printed table, JSON summary, wall time)."""
    t0 = time.time()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(['montecarlo', '--compare', '--json', path] + args)
    if rc:
        raise SystemExit(f'montecarlo {" ".join(args)} exited with {rc}')
    with open(path) as f:
        return buf.getvalue(), json.load(f), time.time() - t0


ORDER = ('passive', 'bounded', 'paper', 'information')


def table(setting_rows):
    """One markdown table of a setting: [(scenario name, JSON of montecarlo --compare)]."""
    rows, cases = [], []
    for cname, js in setting_rows:
        for v in ORDER:
            if v in js['variants']:
                rows.append((f'**{v}**' if v == 'information' else v, js['variants'][v]))
                cases.append(cname)
    return format_compare(rows, cases)


def main_(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=100)
    ap.add_argument('--seed', type=int, default=5)
    ap.add_argument('--out', default='out/compare')
    ap.add_argument('--filter', action='store_true', help='also the line-filter setting')
    ap.add_argument('--render', action='store_true',
                    help='only write compare.md from the JSON files already in --out')
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    common = ['--runs', str(a.runs), '--seed', str(a.seed), '--nu0', '1', '--nu-max', '1']
    md = []
    settings = SETTINGS + ((FILTER,) if a.filter else ())
    for si, (sname, sargs) in enumerate(settings):
        rows = []
        for ci, (cname, cargs) in enumerate(SCENARIOS):
            path = os.path.join(a.out, f'compare_{si}_{ci}.json')
            if a.render:
                with open(path) as f:
                    js = json.load(f)
            else:
                text, js, wall = run(common + cargs + sargs, path)
                print(f'### {cname}, {sname} ({wall:.0f} s)', flush=True)
                print(text, flush=True)
            rows.append((cname, js))
        md += [f'{sname}:', '', table(rows), '']
    write_atomically(os.path.join(a.out, 'compare.md'), lambda f: f.write('\n'.join(md)))
    print('\n'.join(md))
    return 0


if __name__ == '__main__':
    sys.exit(main_())
