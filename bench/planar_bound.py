"""Why a 2x speed-up over the passive baseline is out of reach on the planar base.

``python bench/planar_bound.py [--runs 100] [--seed 5]`` (docs/information_law.md, section
"The planar base"): the reachable camera twists, the information-rate bound of each board line,
and the relaxed problems that bound the three-line median and p95 from below.

1. Rate table: sigma_1^2 = (nu^T h_i)^2 at |nu| = 1 m/s for the base directions phi (from
   base +x toward +y), at the start pose, and the bound nu_max^2 (1 - h_vert^2).
2. Each line alone (the other two removed), the information law (for one line the maximiser
   of its own rate) from that line's own best start direction: a lower bound on that line's
   convergence time under any law that has to serve the other lines too (same seeded chi
   guesses as the three-line Monte Carlo).
3. The horizontal line alone, from the three-line start direction (the start every law of the
   three-line runs gets): its 85th percentile bounds the pooled p95 of 300 lines from below,
   because its 100 times exceed all those of the other two lines.
4. One line (planar_scenario, the vertical line), passive and information: the information
   each has accumulated, int sigma_1^2 dt of the true twist and normal, against the bound
   nu_max^2 t of any law, at every step up to 1 s and at each run's convergence time.
"""

import argparse

import numpy as np

from active_sfm_lines.core.geometry import binormalized_from_euclidean, transform_line
from active_sfm_lines.core.simulation import (board_lines, planar_scenario, random_chi_guess,
                                              SimConfig, simulate)


def subset(cfg, idx, start_idx, runs, seed, distance=1.5):
    """planar_scenario's lines and chi guesses (3 lines, same seed), then only lines ``idx``.

    The start velocity is nu0 along the informative direction of lines ``start_idx``.
    """
    rng = np.random.default_rng(seed)
    ext = cfg.extrinsic
    d_b, n_b = board_lines(distance, ext.t[2])
    d_w = np.broadcast_to(d_b, (runs,) + d_b.shape)
    n_w = np.broadcast_to(n_b, (runs,) + n_b.shape)
    _, _, h = binormalized_from_euclidean(*transform_line(ext.R, ext.t, d_w, n_w))
    chi0 = random_chi_guess(rng, h)
    pose0 = (np.tile(ext.R, (runs, 1, 1)), np.tile(ext.t, (runs, 1)))
    law = cfg.law()
    u0 = cfg.nu0 * np.array([law.informative_direction(x) for x in h[:, list(start_idx)]])
    idx = list(idx)
    return simulate(cfg, d_w[:, idx], n_w[:, idx], chi0[:, idx], pose0=pose0, u0=u0, rng=rng)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=100)
    ap.add_argument('--seed', type=int, default=5)
    a = ap.parse_args(argv)
    cfg = SimConfig(base='planar', variant='information', nu0=1.0, nu_max=1.0)
    ext = cfg.extrinsic
    d_b, n_b = board_lines(1.5, ext.t[2])
    _, _, h_c = binormalized_from_euclidean(*transform_line(ext.R, ext.t, d_b, n_b))
    h_b = h_c @ ext.R.T                                  # the normals in base_link axes
    names = ('vertical', 'horizontal', 'diagonal')
    print('1. sigma_1^2 = (nu^T h)^2 at 1 m/s along base direction phi (deg), start pose')
    print('| phi | ' + ' | '.join(names) + ' |')
    print('|---|---|---|---|')
    for phi in range(-90, 91, 15):
        v = np.array([np.cos(np.radians(phi)), np.sin(np.radians(phi)), 0.0])
        print(f'| {phi} | ' + ' | '.join(f'{r:.3f}' for r in (h_b @ v) ** 2) + ' |')
    print('| bound 1 - h_z^2 | ' + ' | '.join(f'{1 - z ** 2:.3f}' for z in h_b[:, 2]) + ' |')
    print('\n2. each line alone, from its own best start (lower bound per line)')
    pooled = []
    for i, name in enumerate(names):
        ct = subset(cfg, [i], [i], a.runs, a.seed).convergence_time()[:, 0]
        pooled.append(ct)
        print(f'{name}: median {np.median(ct):.3f} s, p95 {np.percentile(ct, 95):.3f} s, '
              f'failures {int(np.isnan(ct).sum())}')
    pooled = np.concatenate(pooled)
    print(f'pooled over the {pooled.size} lines: median {np.nanmedian(pooled):.3f} s')
    print('\n3. horizontal line alone, from the three-line start direction')
    ct = subset(cfg, [1], [0, 1, 2], a.runs, a.seed).convergence_time()[:, 0]
    print(f'median {np.median(ct):.3f} s, p85 {np.percentile(ct, 85):.3f} s, '
          f'p95 {np.percentile(ct, 95):.3f} s, failures {int(np.isnan(ct).sum())}')
    print('\n4. one line: accumulated information int (nu^T h)^2 dt against nu_max^2 t')
    for v in ('passive', 'information'):
        c = SimConfig(base='planar', variant=v, nu0=1.0, nu_max=1.0, duration=1.0)
        res = planar_scenario(c, n_lines=1, seed=a.seed, runs=a.runs)
        rate = np.einsum('trk,trk->tr', res.nu, res.true['h'][:, :, 0]) ** 2
        dt = np.diff(res.t)[:, None]
        acc = np.concatenate([np.zeros((1, rate.shape[1])), np.cumsum(rate[:-1] * dt, 0)])
        ratio = acc[1:] / (c.nu_max ** 2 * res.t[1:, None])
        ct = res.convergence_time()[:, 0]
        k = np.clip(np.searchsorted(res.t, ct), 1, len(res.t) - 1)
        at_ct = acc[k, np.arange(len(k))] / (c.nu_max ** 2 * res.t[k])
        print(f'{v}: rate / bound min {rate.min() / c.nu_max ** 2:.6f}; accumulated / bound '
              f'min over t <= 1 s and runs {ratio.min():.6f}, at convergence min '
              f'{at_ct.min():.6f}; t_conv median {np.median(ct):.3f} s, '
              f'p95 {np.percentile(ct, 95):.3f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
