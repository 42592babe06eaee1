"""adapt_twist on and off over a grid of true noises, the filter told noise_h 5e-4 and 2 %.

Run: python bench/adapt_twist_grid.py [--seed 3] [--normals 0,1e-5,5e-5] [--odom 0.005,0.02]
(prints a Markdown table; about 10 s of CPU per grid cell)

Each cell: the four passive bags (sim.passive: straight drive, arc, rotation in place, slow
creep; 12 s, three lines) with the given true normals' noise (rad) and relative odometry noise,
fed to the filter with its defaults (noise_h 5e-4, noise_twist 0.02) with ``adapt_twist`` on
and off. Printed: the RMS final line_error over the 12 lines, the mean NEES at the final stamp
(4 expected when the model holds; below 4 when noise_h or noise_twist is larger than the
truth), their ratio on / off, and the twist scale at the end of each bag. The near-exact tests
should only lower the twist noise where the odometry is much better than noise_twist says.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines.core.geometry import line_error  # noqa: E402
from active_sfm_lines.core.line_filter import LineFilter, nees  # noqa: E402
from active_sfm_lines.sim.passive import MOTIONS, passive_run  # noqa: E402


def cell(seed, normal_noise, odom_noise):
    """{adapt: (RMS error, mean NEES)} and the final twist scales with adapt_twist on."""
    E, N, scales = {True: [], False: []}, {True: [], False: []}, []
    for bag in MOTIONS:
        run = passive_run(bag, seed=seed, odom_noise=odom_noise, normal_noise=normal_noise)
        _, _, d, l, h = run.truth[-1]
        for adapt in (True, False):
            f = LineFilter(run.extrinsic, adapt_twist=adapt)
            o = run.feed(f)[-1]
            rows = [f.ids.tolist().index(int(i)) for i in o['ids']]
            E[adapt].append(line_error(d, l, h, o['d'], o['l'], o['h']))
            N[adapt].append(nees(f.Q[rows], f.c[rows], f.P[rows], d, l, h))
            if adapt:
                scales.append(f.twist_scale)
    out = {a: (float(np.sqrt(np.mean(np.square(E[a])))), float(np.mean(N[a]))) for a in E}
    return out, scales


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seed', type=int, default=3)
    ap.add_argument('--normals', default='0,1e-5,5e-5', help='true normals noise (rad), list')
    ap.add_argument('--odom', default='0.005,0.02', help='true relative odometry noise, list')
    a = ap.parse_args(argv)
    print(f'seed {a.seed}; filter defaults (noise_h 5e-4, noise_twist 0.02)\n')
    print('| normals (rad) | odometry | on: RMS, NEES | off: RMS, NEES | RMS on / off | '
          'final twist scales (on) |')
    print('|---|---|---|---|---|---|')
    for nn in (float(x) for x in a.normals.split(',')):
        for on in (float(x) for x in a.odom.split(',')):
            r, sc = cell(a.seed, nn, on)
            print(f'| {nn:g} | {on:g} | {r[True][0]:.2e}, {r[True][1]:.2f} | '
                  f'{r[False][0]:.2e}, {r[False][1]:.2f} | {r[True][0] / r[False][0]:.2f} | '
                  f'{", ".join(f"{s:.2g}" for s in sc)} |', flush=True)


if __name__ == '__main__':
    main()
