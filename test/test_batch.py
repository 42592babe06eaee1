"""Batch reference fit: exactness, robust losses, honest covariance, bag interface."""

import numpy as np
import pytest

from active_sfm_lines.core import line_model as lm
from active_sfm_lines.core.batch import fit_bag, fit_line, linear_line
from active_sfm_lines.core.extrinsic import Extrinsic
from active_sfm_lines.core.geometry import (binormalized_from_euclidean, line_error, se3_exp,
                                            transform_line)
from active_sfm_lines.core.simulation import perturb_normals
from active_sfm_lines.sim.passive import passive_run
from geometry_helpers import line_from_point_direction


def _views(K=60, rng=None, line=None):
    """Return a line in frame 0, K camera poses sweeping 0.4 m sideways, exact normals."""
    rng = np.random.default_rng(0) if rng is None else rng
    d, l, h = line if line is not None else line_from_point_direction(
        [0.3, -0.2, 2.0], [0.2, 1.0, 0.3])
    s = np.linspace(0, 1, K)
    R = np.array([se3_exp(np.zeros(3), [0.0, 0.2 * x, 0.05 * x])[0] for x in s])
    t = np.stack([0.4 * s, 0.05 * np.sin(3 * s), 0.2 * s], -1)
    dk, nk = transform_line(R, t, d, l * h)
    _, _, hk = binormalized_from_euclidean(dk, nk)
    return (d, l, h), R, t, hk


def test_exact_views_are_fitted_exactly():
    (d, l, h), R, t, hk = _views()
    Q, c = linear_line(R, t, hk)
    assert line_error(d, l, h, *lm.to_line(Q, c)[:3]) < 1e-9
    fit = fit_line(R, t, hk)
    assert fit.converged and fit.rms < 1e-12
    assert line_error(d, l, h, *lm.to_line(fit.Q, fit.c)[:3]) < 1e-9
    # from the prior alone (no linear start) too
    fit2 = fit_line(R, t, hk, start=lm.from_h(hk[0], 1.0))
    assert line_error(d, l, h, *lm.to_line(fit2.Q, fit2.c)[:3]) < 1e-9
    assert np.all(np.diff(fit.info_eig) >= 0) and fit.info_eig[0] > 0


def test_covariance_is_honest_for_measurement_noise():
    (d, l, h), R, t, hk = _views(K=40)
    rng = np.random.default_rng(1)
    sigma = 1e-3
    Qt, ct = lm.from_line(d, l, h)
    nees = []
    for _ in range(150):
        fit = fit_line(R, t, perturb_normals(rng, hk, sigma), noise_h=sigma)
        e = lm.local(fit.Q, fit.c, Qt, ct)
        nees.append(e @ np.linalg.solve(fit.cov, e))
    assert 3.4 < np.mean(nees) < 4.6, np.mean(nees)


def test_robust_losses_reject_outliers():
    (d, l, h), R, t, hk = _views(K=80)
    rng = np.random.default_rng(2)
    hm = perturb_normals(rng, hk, 5e-4)
    bad = rng.choice(len(hm), 8, replace=False)
    hm[bad] = perturb_normals(rng, hm[bad], 0.05)          # 10 % outliers of ~3 degrees
    err = {loss: line_error(d, l, h, *lm.to_line(*(lambda f: (f.Q, f.c))(
        fit_line(R, t, hm, loss=loss)))[:3]) for loss in ('l2', 'huber', 'cauchy')}
    assert err['huber'] < 0.3 * err['l2'] and err['cauchy'] < 0.3 * err['l2'], err
    w = fit_line(R, t, hm, loss='cauchy').weights
    assert w[bad].max() < 0.05 and np.median(np.delete(w, bad)) > 0.8     # 1 / (1 + chi2_2 / 9)


def test_bad_input():
    _, R, t, hk = _views(K=5)
    with pytest.raises(ValueError, match='as many poses'):
        fit_line(R, t[:3], hk)
    with pytest.raises(ValueError, match='unit'):
        fit_line(R, t, hk * 2)
    with pytest.raises(ValueError, match='non-finite'):
        fit_line(R, t, np.where(np.eye(5, 3, dtype=bool), np.nan, hk))
    with pytest.raises(ValueError, match='loss'):
        fit_line(R, t, hk, loss='tukey')
    with pytest.raises(ValueError, match='noise_h'):
        fit_line(R, t, hk, noise_h=0.0)


def test_no_translation_gives_a_finite_fit_with_a_huge_covariance():
    """Rotation about the camera centre: depth and direction are not observable."""
    line = line_from_point_direction([0.3, -0.2, 2.0], [0.2, 1.0, 0.3])
    d, l, h = line
    R = np.array([se3_exp(np.zeros(3), [0.0, 0.3 * x, 0.0])[0] for x in np.linspace(0, 1, 30)])
    t = np.zeros((30, 3))
    dk, nk = transform_line(R, t, d, l * h)
    hk = binormalized_from_euclidean(dk, nk)[2]
    fit = fit_line(R, t, hk)
    assert np.all(np.isfinite(fit.cov)) and np.isfinite(fit.cost)
    assert np.sqrt(np.linalg.eigvalsh(fit.cov)[-1]) > 1e3


def test_fit_bag_on_a_simulated_run():
    run = passive_run('straight', duration=4.0, seed=4, odom_noise=0.0, normal_noise=0.0)
    odom = list(zip(run.odom_t, run.odom_v, run.odom_w))
    normals = [(t - 0.001, ids, h) for t, ids, h in run.normals[:1]] + run.normals
    fits = fit_bag(odom, normals, run.extrinsic, min_views=5)
    assert sorted(fits) == [0, 1, 2]
    for i, b in fits.items():
        assert len(b.t) == len(run.normals)          # the one before the odometry dropped
        assert b.d.shape == (len(b.t), 3) and b.cov.shape == (len(b.t), 4, 4)
        for k in (0, len(b.t) // 2, -1):
            _, ids, d, l, h = run.truth[k]
            assert line_error(d[i], l[i], h[i], b.d[k], b.l[k], b.h[k]) < 1e-4
        assert np.all(np.sum(b.h * np.array([m[2][i] for m in run.normals]), -1) > 0)
        f = b.final()
        assert f['t'] == run.normals[-1][0] and np.isfinite(f['std_max'])
    assert not fit_bag(odom, normals[:4], Extrinsic(), min_views=10)
    rows = [(t, *v, *w) for t, v, w in odom]                # the replay's odometry rows
    again = fit_bag(rows, normals, run.extrinsic, min_views=5)
    assert all(np.allclose(again[i].d, fits[i].d) for i in fits)
