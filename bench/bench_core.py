"""Benchmark of the core: observer + control-law step cost, and simulation speed.

Run: python bench/bench_core.py   (prints a Markdown table; takes about a minute)

A "line-step" is one observer update over one measurement interval (one RK4 sub-step,
dt = 5 ms) plus one evaluation of the control law, for the lines of one camera.
"""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines import dynamics as dyn  # noqa: E402
from active_sfm_lines.control import ActiveLaw, Planar  # noqa: E402
from active_sfm_lines.observer import LineObserver  # noqa: E402
from active_sfm_lines.simulation import (paper_scenario, planar_scenario,  # noqa: E402
                                         SimConfig)


def step_cost(n_lines, dt=0.005, planar=False, reps=400, runs=None):
    """Median and p95 seconds of one observer update + one law command.

    ``runs=None``: n_lines lines of one camera. ``runs=R``: R independent cameras with one
    line each (the Monte Carlo batch), n_lines ignored.
    """
    rng = np.random.default_rng(0)
    m = n_lines if runs is None else runs
    h = rng.normal(size=(m, 3))
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    chi = np.cross(h, rng.normal(size=(m, 3)))
    obs = LineObserver(max_substep=0.005)
    obs.reset(h, chi)
    law = ActiveLaw(Planar() if planar else None)
    n_lin = 2 if planar else 3
    law.reset(np.full(n_lin if runs is None else (runs, n_lin), 0.2))
    tw = dyn.paper_twist(np.array([0.1, 0.0, 0.2]), np.array([0.0, 0.1, 0.0]))
    # a consistent next measurement: h moved by its model derivative over dt
    d, l = dyn.line_from_chi(chi)
    h1 = h + dt * dyn.h_dot(*tw, d, l, h)
    h1 /= np.linalg.norm(h1, axis=-1, keepdims=True)
    shape = (m, 3) if runs is None else (runs, 1, 3)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        obs.update(h, h1, tw, tw, dt)
        c = law.command(h.reshape(shape), obs.chi().reshape(shape))
        law.advance(c['u_lin_dot'], dt)
        times.append(time.perf_counter() - t0)
    times = np.array(times[20:])
    return np.median(times), np.percentile(times, 95)


def main():
    """Print the benchmark table."""
    print('| case | median per step (us) | p95 (us) | per line (us) | goal |')
    print('|---|---|---|---|---|')
    for n, goal in ((1, '<= 50 us per line-step'), (3, '<= 150 us')):
        m, p = step_cost(n)
        print(f'| 6 dof, {n} line(s) | {m * 1e6:.0f} | {p * 1e6:.0f} | {m * 1e6 / n:.0f} | '
              f'{goal} |')
    m, p = step_cost(3, planar=True)
    print(f'| planar, 3 lines | {m * 1e6:.0f} | {p * 1e6:.0f} | {m * 1e6 / 3:.0f} | |')
    m, p = step_cost(1, runs=200, reps=100)
    print(f'| batch of 200 cameras x 1 line (Monte Carlo) | {m * 1e6:.0f} | {p * 1e6:.0f} | '
          f'{m * 1e6 / 200:.1f} | <= 50 us per line-step |')
    m, p = step_cost(3, dt=1 / 30)
    print(f'| 6 dof, 3 lines, 30 Hz interval (7 sub-steps) | {m * 1e6:.0f} | {p * 1e6:.0f} | '
          f'{m * 1e6 / 3:.0f} | |')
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
