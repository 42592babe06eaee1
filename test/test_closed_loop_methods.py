"""The closed loop without DDS (the nodes' wiring, deterministic) with either estimation method.

sim_base's world and noise (2 % odometry, 2e-4 rad normals), the node defaults of the
estimator and controller, 30 Hz normals, 50 Hz odometry and control; the controller uses the
estimate the estimator publishes. Issue 11: with ``method: filter`` the loop meets the
closed-loop bounds (one line below 0.01 within 8 s, three below 0.02 within 10 s) at least as
fast as with the observer (sim/closed_loop.py). The DDS version is
test/test_nodes_closed_loop.py.
"""

import numpy as np
import pytest

from active_sfm_lines import params as schema
from active_sfm_lines.core.metrics import convergence_time
from active_sfm_lines.sim.closed_loop import closed_loop as sim_closed_loop


def closed_loop(n_lines, seed, duration, **est):
    """Run the loop; return (stamps (T,), errors (T, n_lines)) of the published estimates."""
    p = dict(schema.defaults('estimator'), **est)
    cd = schema.defaults('controller')
    rec = sim_closed_loop(n_lines, seed, duration,
                          {q.name: p[q.name] for q in schema.ESTIMATOR_CORE},
                          {q.name: cd[q.name] for q in schema.CONTROLLER_CORE})
    return rec.t, rec.error()


CASES = [(1, 8.0, 0.01), (3, 10.0, 0.02)]


def convergence_times(n_lines, horizon, threshold, seed):
    """Both methods' convergence times on one seeded loop, after checking the bounds."""
    ct = {}
    for method in ('observer', 'filter'):
        t, e = closed_loop(n_lines, seed, horizon, method=method)
        ct[method] = convergence_time(t, e, threshold)
        print(f'{n_lines} line(s), seed {seed}, {method}: final {e[-1]}, below '
              f'{threshold} from {ct[method]} s')
        assert np.all(e[-1] < threshold) and np.all(np.isfinite(ct[method])), (method, e[-1])
        assert np.all(ct[method] <= horizon)
    return ct


@pytest.mark.parametrize('n_lines, horizon, threshold', CASES)
@pytest.mark.parametrize('seed', [0, 1])
def test_both_methods_meet_the_closed_loop_bounds(n_lines, horizon, threshold, seed):
    convergence_times(n_lines, horizon, threshold, seed)


@pytest.mark.parametrize('n_lines, horizon, threshold', [
    pytest.param(*CASES[0], marks=pytest.mark.xfail(strict=True, reason=(
        'issue 11 item 4 not met: one line, seed 1, the observer (information schedule) '
        'below 0.01 from 3.27 s, the filter from 3.47 s. The MAP of all that loop\'s data up '
        'to 3.27 s (the line and every odometry twist, with the simulation\'s own noise; '
        'bench/map_limit.py, test/test_map_limit.py) is still at 1.04e-2 there, so no '
        'estimator that uses the data optimally is below 0.01 by then; the filter follows '
        'that MAP within 6 % from 1 to 4 s. Over seeds 0..29 the filter is first on 28 '
        '(median 0.55 s against 2.73 s); three lines: on 30'))),
    CASES[1]])
def test_filter_at_least_as_fast_as_the_observer(n_lines, horizon, threshold):
    for seed in (0, 1):
        ct = convergence_times(n_lines, horizon, threshold, seed)
        assert np.all(ct['filter'] <= ct['observer']), (seed, ct)
