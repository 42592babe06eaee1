"""core.methods.MethodEstimator: observer and line filter side by side, ``method`` selects."""

import math

import numpy as np
import pytest

from active_sfm_lines import params as schema
from active_sfm_lines.core.estimator import Estimator
from active_sfm_lines.core.line_filter import LineFilter
from active_sfm_lines.core.methods import MethodEstimator
from active_sfm_lines.sim.passive import passive_run

KEYS = ('ids', 'd', 'l', 'h', 'chi', 'innovation', 'sigma2', 'new', 'reset', 'converged',
        'failed', 'gain', 'std_max', 'info_eig', 'sigma_l', 'nis', 'rejected')


@pytest.fixture(scope='module')
def run():
    return passive_run('arc', duration=4.0, seed=2, odom_noise=0.02, normal_noise=5e-4)


def _same(a, b):
    for k in ('d', 'l', 'h', 'chi'):
        assert np.array_equal(a[k], b[k]), k


def test_each_method_returns_its_core_with_the_common_layout(run):
    obs, flt = Estimator(run.extrinsic), LineFilter(run.extrinsic)
    ro, rf = run.feed(obs), run.feed(flt)
    for method, ref in (('observer', ro), ('filter', rf)):
        m = MethodEstimator(run.extrinsic, method=method)
        out = run.feed(m)
        assert len(out) == len(ref)
        for a, b in zip(out, ref):
            _same(a, b)
            assert all(k in a for k in KEYS) and a['method'] == method
            assert a['info_eig'].shape == (len(a['ids']), 4)
            assert np.all(np.isfinite(a['std_max'])) and np.all(a['info_eig'] > 0)
        if method == 'filter':
            assert np.all(np.isnan(out[-1]['gain']))
        else:
            assert np.array_equal(out[-1]['gain'], ref[-1]['gain'])
            # the observer's result carries the filter's uncertainty of the same message
            assert np.array_equal(out[-1]['std_max'], rf[-1]['std_max'])


def test_switching_at_run_time_hands_over_to_a_warm_core(run):
    ref = run.feed(LineFilter(run.extrinsic))
    m = MethodEstimator(run.extrinsic)
    out = []
    for k, (kind, i) in enumerate(run.events):
        if k == len(run.events) // 2:
            m.set_params(method='filter')
        if kind == 'odom':
            m.add_odom(run.odom_t[i], run.odom_v[i], run.odom_w[i])
        else:
            out.append(m.add_normals(*run.normals[i]))
    methods = [o['method'] for o in out]
    first = methods.index('filter')
    assert 0 < first and set(methods[first:]) == {'filter'}
    for a, b in zip(out[first:], ref[first:]):    # identical to a filter that ran throughout
        _same(a, b)
    m.set_params(method='observer')
    assert m.method == 'observer'


def test_set_params_checks_everything_before_changing_anything():
    m = MethodEstimator()
    a0 = m.alpha
    for bad in ({'method': 'kalman'}, {'noise_h': 0.0}, {'noise_twist': -1.0},
                {'alpha': 500.0, 'noise_h': -1.0}, {'noise_h': 1e-3, 'alpha': -5.0},
                {'bogus': 1.0}, {'adapt_twist': 'no', 'noise_h': 1e-3}):
        with pytest.raises(ValueError):
            m.set_params(**bad)
        assert m.method == 'observer' and m.alpha == a0, bad
        assert m.filter.noise_h == 5e-4 and m.filter.noise_twist == 0.02, bad
        assert m.filter.adapt_twist is True, bad
    m.set_params(initial_depth=2.0, noise_h=1e-3, alpha=400.0, adapt_twist=False)
    assert m.observer.initial_depth == m.filter.initial_depth == 2.0
    assert m.filter.noise_h == 1e-3 and m.alpha == 400.0 and m.filter.adapt_twist is False


def test_a_message_the_observer_refuses_reaches_neither_core(run):
    m = MethodEstimator(run.extrinsic)
    m.add_odom(0.0, [0.1, 0, 0], [0, 0, 0.1])
    with pytest.raises(ValueError):
        m.add_odom(1.0, [1e3, 0, 0], [0, 0, 0])          # implausible speed: observer refuses
    assert len(m.filter.reckoner) == 1
    m.add_normals(0.01, [0], [[0.0, 0.6, 0.8]])
    with pytest.raises(ValueError):
        m.add_normals(0.01, [0], [[0.0, 0.6, 0.8]])      # same stamp
    assert m.filter.t_normals == 0.01 and m.filter_errors == 0


def test_schema_defaults_are_the_cores():
    d = schema.defaults('estimator')
    m = MethodEstimator()
    assert d['method'] == m.method == 'observer'
    assert schema.get('estimator', 'method').choices == ('observer', 'filter')
    for k in ('noise_h', 'noise_twist', 'converged_std'):
        assert getattr(m.filter, k) == d[k], k
    assert not math.isnan(d['noise_h'])


@pytest.mark.parametrize('method', ['observer', 'filter'])
def test_one_core_only_gives_the_same_estimates(run, method):
    ref = run.feed(MethodEstimator(run.extrinsic, method=method))
    m = MethodEstimator(run.extrinsic, method=method, both=False)
    out = run.feed(m)
    for a, b in zip(out, ref):
        _same(a, b)
    other = 'filter' if method == 'observer' else 'observer'
    assert m.last[other] is None and m.last[method] is not None
