"""ROS-free controller core and simulated world."""

import numpy as np
import pytest

from active_sfm_lines.core.supervisor import Controller
from active_sfm_lines.core.estimator import Estimator
from active_sfm_lines.core.geometry import line_error
from active_sfm_lines.sim.world import SimWorld


def _inputs(c, w, t):
    ids, h = w.normals()
    _, d, l, _ = w.true_lines()
    c.set_normals(t, ids, h)
    c.set_estimates(t, t, ids, d / l[:, None])
    c.set_odom(t)


def test_starts_from_rest_then_law_within_limits():
    w = SimWorld(n_lines=3, odom_noise=0, normal_noise=0)
    c = Controller(speed_max=0.4, accel_max=1.0, wz_max=0.3, wz_accel_max=1.0,
                   start_speed=0.2)
    assert c.step(0.0)['state'] == 'waiting'
    us, states = [], []
    for k in range(250):
        t = k * 0.02
        w.advance(t)
        _inputs(c, w, t)
        out = c.step(t)
        w.set_command(out['u'])
        us.append(out['u'])
        states.append(out['state'])
    us = np.array(us)
    assert states[0] == 'starting' and states[-1] == 'active'
    # first command: one acceleration step along the informative direction
    assert np.linalg.norm(us[0, :2]) == pytest.approx(0.0)
    assert np.linalg.norm(us[1, :2]) == pytest.approx(0.02)
    d0 = c.law.informative_direction(w.normals()[1])
    assert np.linalg.norm(d0) == pytest.approx(1.0)
    assert np.all(np.linalg.norm(us[:, :2], axis=1) <= 0.4 + 1e-9)
    assert np.all(np.abs(us[:, 2]) <= 0.3 + 1e-9)
    acc = np.linalg.norm(np.diff(us[:, :2], axis=0), axis=1) / 0.02
    assert np.all(acc <= 1.0 + 1e-6)
    assert np.all(np.abs(np.diff(us[:, 2])) / 0.02 <= 1.0 + 1e-6)
    assert np.linalg.norm(us[-1, :2]) > 0.1


def test_stale_inputs_give_zero_then_restart_from_rest():
    w = SimWorld(n_lines=1)
    c = Controller(input_timeout=0.1)
    for k in range(50):
        _inputs(c, w, k * 0.02)
        c.step(k * 0.02)
    assert np.linalg.norm(c.u) > 0
    c.set_normals(1.0, *w.normals())
    out = c.step(1.2)            # estimates and odometry 0.22 s old
    assert out['state'] == 'waiting' and np.all(out['u'] == 0)
    assert 'estimates' in out['reason'] and 'odom' in out['reason']
    _inputs(c, w, 1.3)
    out = c.step(1.3)
    # ramps up again from the zero command: one acceleration step over the elapsed 0.1 s
    assert out['state'] == 'starting'
    assert np.linalg.norm(out['u'][:2]) == pytest.approx(c.accel_max * 0.1)


def test_max_duration_and_convergence_stop():
    w = SimWorld(n_lines=1)
    c = Controller(max_duration=0.5)
    for k in range(40):
        _inputs(c, w, k * 0.02)
        out = c.step(k * 0.02)
    assert out['state'] == 'done' and np.all(out['u'] == 0)
    c = Controller(stop_on_convergence=True)
    for k in range(200):           # exact estimates: steady from the start
        _inputs(c, w, k * 0.02)
        out = c.step(k * 0.02)
    assert out['state'] == 'converged' and np.all(out['u'] == 0)


def test_set_params_validates_atomically():
    c = Controller()
    c.set_params(k1=2.0, speed_max=0.8, wz_max=0.2)
    assert c.law.k1 == 2.0 and c.speed_max == 0.8 and c.wz_max == 0.2
    for bad in ({'k1': -1.0}, {'sigma_des': [0.3, 0.1]}, {'wz_max': 0.0},
                {'start_speed': 5.0}, {'speed_max': float('nan')}, {'variant': 'x'},
                {'bogus': 1.0}):
        with pytest.raises(ValueError):
            c.set_params(**bad)
    assert c.law.k1 == 2.0 and c.speed_max == 0.8 and c.wz_max == 0.2


def test_sim_world_lag_delay_noise_and_seed():
    w = SimWorld(lag=0.1, start_delay=0.5, odom_noise=0.0, normal_noise=0.0)
    w.set_command([0.2, 0.0, 0.0])
    w.advance(0.5)
    assert np.allclose(w.u, 0) and np.allclose(w.pose(), 0)
    w.advance(0.6)
    assert w.u[0] == pytest.approx(0.2 * (1 - np.exp(-1.0)), rel=1e-6)
    w.advance(3.0)
    assert w.u[0] == pytest.approx(0.2, rel=1e-6)
    # circular motion: exact pose
    w = SimWorld(lag=0.0, odom_noise=0.0)
    w.set_command([0.2, 0.0, 0.5])
    w.advance(np.pi / 0.5)       # half a turn of radius 0.4
    x, y, yaw = w.pose()
    assert x == pytest.approx(0.0, abs=1e-9) and y == pytest.approx(0.8, abs=1e-9)
    assert abs(yaw) == pytest.approx(np.pi, abs=1e-9)
    # noise: 2 % relative per component, seeded
    a, b = SimWorld(seed=3), SimWorld(seed=3)
    for s in (a, b):
        s.u = np.array([1.0, 0.5, 0.2])
    va = np.array([a.odom_twist()[0][:2] for _ in range(2000)])
    vb = np.array([b.odom_twist()[0][:2] for _ in range(2000)])
    assert np.array_equal(va, vb)
    assert np.std(va[:, 0]) == pytest.approx(0.02, rel=0.1)
    assert np.std(va[:, 1]) == pytest.approx(0.01, rel=0.1)
    ids, h = a.normals()
    _, _, _, h_true = a.true_lines()
    ang = np.arccos(np.clip(np.sum(h * h_true, -1), -1, 1))
    assert len(ids) == 3 and np.all(ang < 5 * 2e-4 * np.sqrt(2))
    assert len(SimWorld(n_lines=1).ids) == 1
    with pytest.raises(ValueError):
        SimWorld(n_lines=4)
    with pytest.raises(ValueError):
        a.set_command([np.nan, 0, 0])
    with pytest.raises(ValueError):
        a.set_command([1e6, 0, 0])


def test_core_closed_loop_one_line():
    """Same wiring as the nodes (30 Hz normals, 50 Hz odometry and control), no ROS."""
    w = SimWorld(n_lines=1, seed=0)
    e = Estimator(alpha=300.0, alpha_final=5.0, alpha_info=0.3, max_substep=0.02)
    c = Controller(sigma_des=(0.3, 0.6))
    ev = sorted([(k / 50, 0) for k in range(401)] + [(k / 30, 1) for k in range(241)]
                + [(k / 50 + 1e-4, 2) for k in range(401)])
    for t, kind in ev:
        w.advance(t)
        if kind == 0:
            e.add_odom(t, *w.odom_twist())
            c.set_odom(t)
        elif kind == 1:
            ids, h = w.normals()
            r = e.add_normals(t, ids, h)
            c.set_normals(t, ids, h)
            c.set_estimates(t, t, r['ids'], r['chi'])
        else:
            w.set_command(c.step(t)['u'])
    _, d, l, h = w.true_lines()
    assert line_error(d, l, h, r['d'], r['l'], r['h'])[0] < 0.01
