"""Benchmark of the core: observer + control-law step cost, and simulation speed.

Run: python bench/bench_core.py   (prints a Markdown table; takes about a minute)

A "line-step" is one observer update over one measurement interval (one RK4 sub-step,
dt = 5 ms) plus one evaluation of the control law (with the chi estimate it needs and the
integration of the law's velocity state), for the lines of one camera, fed a consistent
measurement sequence (each interval starts where the previous one ended, as in the
estimator). The machine is a shared VM whose speed drifts by tens of per cent over minutes:
the table gives the median step of the fastest of several rounds and the median over all.
"""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines.core import dynamics as dyn  # noqa: E402
from active_sfm_lines.core.law import ActiveLaw, Planar  # noqa: E402
from active_sfm_lines.core.observer import LineObserver  # noqa: E402
from active_sfm_lines.core.simulation import (paper_scenario, planar_scenario,  # noqa: E402
                                              SimConfig)


def step_cost(n_lines, dt=0.005, planar=False, reps=300, rounds=5, runs=None):
    """(Median step of the fastest round, median over all rounds, p95 over all) in seconds.

    ``runs=None``: n_lines lines of one camera. ``runs=R``: R independent cameras with one
    line each (the Monte Carlo batch), n_lines ignored.
    """
    rng = np.random.default_rng(0)
    m = n_lines if runs is None else runs
    h = rng.normal(size=(m, 3))
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    chi = np.cross(h, rng.normal(size=(m, 3)))
    d, l = dyn.line_from_chi(chi)
    obs = LineObserver(max_substep=0.005)
    obs.reset(h, chi * 1.3)
    law = ActiveLaw(Planar() if planar else None)
    n_lin = 2 if planar else 3
    law.reset(np.full(n_lin if runs is None else (runs, n_lin), 0.2))
    tw = dyn.paper_twist(np.array([0.1, 0.0, 0.2]), np.array([0.0, 0.1, 0.0]))
    # the measurements: the true line moved by the model (Euler, fine for a benchmark)
    hs = [h]
    for _ in range(reps * rounds):
        h, d, l = (h + dt * dyn.h_dot(*tw, d, l, h), d + dt * dyn.d_dot(tw[1], d),
                   l + dt * dyn.l_dot(tw[0], d, h))
        h /= np.linalg.norm(h, axis=-1, keepdims=True)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        hs.append(h)
    shape = (m, 3) if runs is None else (runs, 1, 3)
    rounds_t = []
    for r in range(rounds):
        times = []
        for i in range(r * reps, (r + 1) * reps):
            t0 = time.perf_counter()
            obs.update(hs[i], hs[i + 1], tw, tw, dt)
            if runs is None:
                c = law.command(hs[i + 1], obs.chi())
            else:
                c = law.command(hs[i + 1].reshape(shape), obs.chi().reshape(shape))
            law.advance(c['u_lin_dot'], dt)
            times.append(time.perf_counter() - t0)
        rounds_t.append(times[10:])
    best = min(np.median(t) for t in rounds_t)
    every = np.concatenate(rounds_t)
    return best, np.median(every), np.percentile(every, 95)


def main():
    """Print the benchmark table."""
    print('| case | median, fastest round (us) | median, all (us) | p95, all (us) | '
          'per line (us) | goal |')
    print('|---|---|---|---|---|---|')

    def row(label, res, n, goal=''):
        b, m, p = (x * 1e6 for x in res)
        print(f'| {label} | {b:.0f} | {m:.0f} | {p:.0f} | {b / n:.1f} | {goal} |')

    row('6 dof, 1 line', step_cost(1), 1, '<= 50 us per line-step')
    row('6 dof, 3 lines', step_cost(3), 3, '<= 150 us')
    row('planar, 3 lines', step_cost(3, planar=True), 3)
    row('6 dof, 3 lines, 30 Hz interval (7 sub-steps)', step_cost(3, dt=1 / 30), 3)
    row('batch of 200 cameras x 1 line (Monte Carlo, numpy)',
        step_cost(1, runs=200, reps=60, rounds=3), 200)
    print()
    print('| simulation | simulated s | wall s | x real time |')
    print('|---|---|---|---|')
    for label, fn in (
            ('paper, 1 line, dt 5 ms', lambda: paper_scenario(SimConfig(), runs=1)),
            ('planar, 3 lines, dt 5 ms',
             lambda: planar_scenario(SimConfig(base='planar'), n_lines=3)),
            ('montecarlo batch of 200 lines, dt 5 ms',
             lambda: paper_scenario(SimConfig(), runs=200))):
        t0 = time.perf_counter()
        res = fn()
        wall = time.perf_counter() - t0
        sim = res.t[-1] * res.error.shape[1]
        print(f'| {label} | {sim:.0f} | {wall:.2f} | {sim / wall:.1f} |')


if __name__ == '__main__':
    main()
