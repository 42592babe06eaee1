"""bench/map_limit.py: the causal MAP of the closed loop's data, and why item 4 fails on seed 1.

Issue 11, item 4 (test/test_closed_loop_methods.py) is a strict xfail: with one line on seed 1
the observer stays below 0.01 from 3.27 s, the filter from 3.47 s. The MAP of everything the
loop measured up to a stamp -- the line and every odometry twist, with the simulation's own
noise model -- is the best any estimator can do with those data. These tests check that the
MAP is exact on exact data, that the filter follows it on that run, and that the MAP itself is
still above 0.01 at the stamp the observer converged: the observer is lucky there.
"""


import numpy as np
import pytest

from active_sfm_lines.core.geometry import line_error
from active_sfm_lines.core.metrics import convergence_time


@pytest.fixture(scope='module')
def bench(load_bench):
    return load_bench('map_limit.py')


# Three lines: the controller turns the base, and the linear interpolation of the odometry
# (the filter's too) misses the simulated base's lag dynamics by about 1e-4 rad of yaw in 2 s;
# on the weakest line that is 2.6e-4 at 3 s for the MAP and 2.9e-4 for the filter.
@pytest.mark.parametrize('n_lines, horizon, bound', [(1, 2.0, 1e-4), (3, 3.0, 5e-4)])
def test_map_is_exact_on_exact_data(bench, n_lines, horizon, bound):
    rec = bench.closed_loop(n_lines, 1, horizon, world=dict(odom_noise=0.0, normal_noise=0.0),
                            method='filter')
    d, l, h = bench.LoopMAP(rec, rec.t[-1], normal_noise=1e-4, odom_noise=1e-3).estimate()
    _, dt, lt, ht = rec.truth[-1]
    err = line_error(dt, lt, ht, d, l, h)
    assert err.shape == (n_lines,)
    assert np.all(err < bound), err


@pytest.fixture(scope='module')
def seed1(bench):
    return bench.closed_loop(1, 1, 8.0, method='filter')


def test_map_is_above_the_threshold_where_the_observer_converged_on_seed_1(bench, seed1):
    rec = seed1
    t_obs = float(convergence_time(rec.t, rec.errors['observer'], 0.01)[0])
    t_fil = float(convergence_time(rec.t, rec.errors['filter'], 0.01)[0])
    assert t_obs < t_fil <= 8.0                   # the xfail's case: the observer first
    i = int(np.argmin(np.abs(rec.t - t_obs)))
    w = rec.world
    e_map = bench.map_errors(rec, [i], w.normal_noise, w.odom_noise)[0, 0]
    assert e_map > 0.01, e_map                    # the optimum is not converged yet
    assert rec.errors['observer'][i, 0] < e_map   # the observer is below the optimum: luck


def test_filter_follows_the_map_on_seed_1(bench, seed1):
    rec = seed1
    w = rec.world
    stamps = [int(np.argmin(np.abs(rec.t - t))) for t in (1.0, 2.0, 3.0, 4.0)]
    e_map = bench.map_errors(rec, stamps, w.normal_noise, w.odom_noise)[:, 0]
    ratio = rec.errors['filter'][stamps, 0] / e_map
    print('filter / MAP at 1, 2, 3, 4 s:', ratio)
    assert np.all(ratio < 1.1), ratio
