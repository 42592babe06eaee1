"""Safety of the controller node in the closed loop (real rclpy, one process).

When odometry or normals stop, cmd_vel is zero within two control periods after the input
timeout; speed and acceleration limits hold over the whole run. On simulated time
(:class:`stepping.Stepper`): every time is a stamp, the same on a loaded machine.
"""

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
from active_sfm_lines.ros.loop import run_loop  # noqa: E402

LIMITS = {'speed_max': 0.3, 'accel_max': 0.8, 'wz_max': 0.2, 'wz_accel_max': 1.5,
          'input_timeout': 0.25}
PERIOD = 0.02     # config/controller.yaml control_rate 50 Hz


def _run(stop, t_stop=3.0, duration=4.2):
    """Run the loop, stop sim_base's ``stop`` timer at t_stop; controller-side command log."""
    log, state = [], {}

    def on_spin(t, nodes):
        rec, sim, _, ctl = nodes[:4]
        if 'wrapped' not in state:
            orig = ctl.publish

            def publish(u, _orig=orig, _ctl=ctl):
                log.append((_ctl.core.t_prev, *np.asarray(u, float)))   # the step time
                _orig(u)
            ctl.publish = publish
            wrap_timer(sim, state)
            state['wrapped'] = True
        if t >= t_stop and 'stopped' not in state:
            state[stop + '_timer'].cancel()
            state['stopped'] = True

    def wrap_timer(sim, st):
        for tm in sim.timers:
            if tm is sim.diagnostics.timer:
                continue
            name = 'odom' if tm.timer_period_ns == 20_000_000 else 'normals'
            orig = tm.callback

            def cb(_orig=orig, _name=name, _sim=sim):
                st['last_' + _name] = _sim.get_clock().now().nanoseconds * 1e-9
                _orig()
            tm.callback = cb
            st[name + '_timer'] = tm
    run_loop(duration, sim={'n_lines': 3}, controller=LIMITS, on_spin=on_spin, clock='sim')
    return np.array(log), state


def _check_limits(log):
    t, u = log[:, 0], log[:, 1:]
    speed = np.linalg.norm(u[:, :2], axis=1)
    assert np.all(np.isfinite(u))
    assert speed.max() <= LIMITS['speed_max'] + 1e-9
    assert np.abs(u[:, 2]).max() <= LIMITS['wz_max'] + 1e-9
    dt = np.diff(t)
    dv = np.linalg.norm(np.diff(u[:, :2], axis=0), axis=1)
    dw = np.abs(np.diff(u[:, 2]))
    # every change towards a non-zero command respects the acceleration limits (a stop is an
    # immediate zero by design)
    moving = np.linalg.norm(u[1:], axis=1) > 0
    assert np.all(dv[moving] <= LIMITS['accel_max'] * dt[moving] + 1e-9)
    assert np.all(dw[moving] <= LIMITS['wz_accel_max'] * dt[moving] + 1e-9)
    return speed.max()


@pytest.mark.parametrize('stop', ['odom', 'normals'])
def test_zero_command_after_input_stops_and_limits_hold(stop):
    log, st = _run(stop)
    vmax = _check_limits(log)
    assert vmax > 0.25, 'the base never moved'
    t_last = st['last_' + stop]
    deadline = t_last + LIMITS['input_timeout'] + 2 * PERIOD
    after = log[log[:, 0] > deadline]
    assert len(after) > 10
    assert np.all(after[:, 1:] == 0.0), after[:3]
    before = log[(log[:, 0] > t_last - 0.5) & (log[:, 0] < t_last)]
    assert np.all(np.linalg.norm(before[:, 1:3], axis=1) > 0.1)
    first_zero = log[(log[:, 0] > t_last) & np.all(log[:, 1:] == 0, axis=1), 0][0]
    print(f'{stop} stopped at {t_last:.3f}: first zero command after '
          f'{first_zero - t_last:.3f} s (timeout {LIMITS["input_timeout"]} s + 2 periods)')
