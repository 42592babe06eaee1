"""Closed loop over real rclpy + Fast DDS: sim_base, estimator, controller in one process.

Default noise (odometry 2 % relative per twist component, normals 2e-4 rad), parameters from
config/*.yaml; the error is measured against ground_truth/lines with the paper's metric.
The nodes run on simulated time stepped by :class:`stepping.Stepper` (``clock='sim'``): the
horizons are seconds of stamps, and a loaded machine gives the same run, only slower.
"""

import numpy as np
import pytest

from active_sfm_lines.core.metrics import convergence_time

rclpy = pytest.importorskip('rclpy')
from active_sfm_lines.ros.loop import run_loop  # noqa: E402


def _check(rec, n_lines, horizon, threshold):
    errs = rec.errors()
    assert sorted(errs) == list(range(n_lines))
    out = {}
    for i, (t, e) in errs.items():
        assert np.all(np.isfinite(e))
        keep = t <= horizon
        ct = convergence_time(t[keep], e[keep], threshold)
        out[i] = (float(e[keep][-1]), float(ct))
    print(f'{n_lines} line(s): (final error, convergence time < {threshold}) per line: {out}')
    for i, (e, ct) in out.items():
        assert e < threshold and np.isfinite(ct) and ct <= horizon, (i, e, ct)
    cmd = np.array(rec.cmd)[:, 1:]
    assert np.all(np.isfinite(cmd)) and np.linalg.norm(cmd, axis=1).max() > 0.1
    return out


def test_one_line_converges_below_0_01_within_8_s():
    rec = run_loop(8.4, sim={'n_lines': 1}, clock='sim')
    _check(rec, 1, 8.0, 0.01)


def test_three_lines_each_below_0_02_within_10_s():
    rec = run_loop(10.4, sim={'n_lines': 3}, clock='sim')
    _check(rec, 3, 10.0, 0.02)


def test_method_filter_one_line_below_0_01_within_8_s():
    """Issue 11: the controller uses whichever estimate the estimator publishes."""
    rec = run_loop(8.4, sim={'n_lines': 1}, estimator={'method': 'filter'}, clock='sim')
    _check(rec, 1, 8.0, 0.01)


def test_method_filter_three_lines_each_below_0_02_within_10_s():
    rec = run_loop(10.4, sim={'n_lines': 3}, estimator={'method': 'filter'}, clock='sim')
    _check(rec, 3, 10.0, 0.02)


def test_information_variant_one_line_converges_below_0_01_within_8_s():
    rec = run_loop(8.4, sim={'n_lines': 1}, controller={'variant': 'information'},
                   clock='sim')
    _check(rec, 1, 8.0, 0.01)


def test_information_variant_three_lines_each_below_0_02_within_10_s():
    rec = run_loop(10.4, sim={'n_lines': 3}, controller={'variant': 'information'},
                   clock='sim')
    _check(rec, 3, 10.0, 0.02)
