"""Bad input anywhere in the core: a ValueError naming the problem, never NaN out."""

import numpy as np
import pytest

from active_sfm_lines.core import law as ctl
from active_sfm_lines.core import dynamics as dyn
from active_sfm_lines.core import geometry as g
from active_sfm_lines.core.observer import LineObserver
from geometry_helpers import line_from_point_direction

BAD = [np.nan, np.inf, -np.inf]


def _finite(out):
    arrs = out if isinstance(out, tuple) else (out,)
    return all(np.all(np.isfinite(np.asarray(a, float))) for a in arrs)


@pytest.mark.parametrize('bad', BAD)
@pytest.mark.parametrize('pos', range(3))
def test_non_finite_inputs_are_named(bad, pos):
    p = np.array([0.3, 0.2, 2.0])
    p[pos] = bad
    with pytest.raises(ValueError, match='non-finite'):
        line_from_point_direction(p, [1.0, 0.0, 0.0])
    h = np.array([0.0, 0.6, 0.8])
    h[pos] = bad
    with pytest.raises(ValueError, match='non-finite'):
        g.check_unit('h', h)
    obs = LineObserver()
    with pytest.raises(ValueError, match='non-finite'):
        obs.reset(h[None], np.zeros((1, 3)))
    law = ctl.ActiveLaw()
    with pytest.raises(ValueError, match='non-finite'):
        law.reset(np.array([0.1, 0.2, bad]))


def test_random_valid_inputs_give_finite_outputs():
    rng = np.random.default_rng(0)
    obs = LineObserver()
    h = rng.normal(size=(50, 3))
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    obs.reset(h, rng.normal(size=(50, 3)) * 10)
    for _ in range(20):
        nu, om = rng.normal(size=(50, 3)) * 3, rng.normal(size=(50, 3)) * 3
        h1 = h + 0.01 * rng.normal(size=h.shape)
        h1 /= np.linalg.norm(h1, axis=-1, keepdims=True)
        obs.update(h, h1, (nu, om), (nu, om), 1 / 30)
        h = h1
        assert _finite(obs.estimate())
        d, l, _ = obs.estimate()
        assert np.all(l >= 1 / 20 - 1e-12)        # depth clamp: chi_max = 20 1/m
    law = ctl.ActiveLaw()
    law.reset(np.zeros(3))                        # at rest J = 0: no NaN from the pseudo-inverse
    c = law.command(h[:3], obs.chi()[:3])
    assert all(_finite(v) for v in c.values())
    assert np.allclose(c['u_lin_dot'], 0)
    law.reset(rng.normal(size=3))
    c = law.command(h[:1], np.cross(h[:1], rng.normal(size=(1, 3))))
    assert all(_finite(v) for v in c.values())


def test_line_through_optical_centre_rejected_everywhere():
    with pytest.raises(ValueError, match='optical centre'):
        g.binormalized_from_euclidean([1.0, 0, 0], [0.0, 0, 0])
    with pytest.raises(ValueError, match='optical centre'):
        line_from_point_direction([0.0, 0, 2], [0, 0, 1.0])
    with pytest.raises(ValueError, match='zero norm'):
        dyn.line_from_chi([0.0, 0, 0])
