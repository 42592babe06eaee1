"""Matching estimates with ground truth (core.metrics), the rule the demo and replay share."""

import numpy as np

from active_sfm_lines.core import metrics
from active_sfm_lines.core.geometry import line_error


def _lines(n, seed):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = np.cross(d, rng.normal(size=(n, 3)))
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    return d, rng.uniform(1, 3, n), h


def test_truth_errors_by_id_and_stamp():
    d, l, h = _lines(3, 0)
    truth = {1.0: (np.array([4, 7, 9]), d, l, h)}
    de, le, he = _lines(2, 1)
    err = metrics.truth_errors(truth, 1.0, np.array([9, 5]), de, le, he)
    assert err[0] == line_error(d[2], l[2], h[2], de[0], le[0], he[0])
    assert np.isnan(err[1])                                   # id 5 has no truth
    assert np.isnan(metrics.truth_errors(truth, 2.0, [9], de, le, he)).all()  # no stamp
    # the sign of d and h is irrelevant, the same line gives 0
    assert metrics.truth_errors(truth, 1.0, [7], -d[1:2], l[1:2], -h[1:2])[0] < 1e-12
    # through an id map (tracker id 0 is truth id 4)
    e = metrics.truth_errors(truth, 1.0, [0], de[:1], le[:1], he[:1], id_map={0: 4})
    assert e[0] == line_error(d[0], l[0], h[0], de[0], le[0], he[0])


def test_assign_ids_closest_normal_once():
    d, l, h = _lines(3, 2)
    truth = {0.5: (np.array([10, 11, 12]), d, l, h)}
    noisy = h + 1e-3 * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    first = {3: (0.5, noisy[2]), 1: (0.5, noisy[0]), 2: (0.5, -noisy[1])}
    assert metrics.assign_ids(first, truth) == {1: 10, 2: 11, 3: 12}
    # a second tracker id on the same line does not steal it; a normal far from all: none
    far = np.cross(h[0], h[1])
    far /= np.linalg.norm(far)
    assert np.abs(h @ far).max() < 0.99 and np.abs(h[1:] @ h[0]).max() < 0.99
    got = metrics.assign_ids({0: (0.5, h[0]), 1: (0.5, h[0]), 2: (0.5, far)}, truth)
    assert got == {0: 10}
