"""Issue 11's acceptance on bags the package did not write (test/foreign_bag.py).

The motion, lines, camera mount, noise models, bag writer and error are written without the
package (numpy, rosbags): an analytic planar path, a camera 0.1 rad pitched down and off-centre,
normals from noisy projected end points (0.3 px), odometry with 1 % relative and 0.002 additive
noise and jittered stamps, normals at 25 Hz. The package only replays the bag
(``bags.replay.replay``, what ``active-sfm-lines replay`` runs) with the extrinsic as
parameters; its output bag is read back with rosbags and scored against the generator's truth.

The bounds are the issue's: noise-free, the filter within 3x of the batch and at most 5e-4, the
observer's defaults at most 0.01, on every line; noisy, the filter's median over 10 seeds within
1.5x of the batch's, and the observer's default no worse than a constant alpha 2000.
"""

import numpy as np
import pytest

import foreign_bag as fb
from active_sfm_lines.bags.replay import replay

R_BC, _ = fb.camera_in_base()
EXTRINSIC = [f'camera_xyz:={list(fb.CAMERA_XYZ)}', f'camera_rpy:={list(fb.rpy_of(R_BC))}']
CONST_2000 = ['alpha:=2000.0', 'alpha_final:=0.0']


def final_errors(bag, truth, tmp, method, extra=()):
    """Replay ``bag``; the error of each line's last estimate against the generator's truth."""
    ts, lines = truth
    out = tmp / f'out-{method}-{len(extra)}'
    replay(str(bag), str(out), overrides=EXTRINSIC + list(extra), method=method,
           figures=False)
    est = fb.read_estimates(str(out / 'estimates'))
    t = max(est)
    j = int(np.argmin(np.abs(ts - t)))
    assert abs(ts[j] - t) < 1e-6                    # estimates carry the normals' stamps
    d, l, h = lines[j]
    rows = est[t]
    assert sorted(rows) == sorted(fb.IDS)
    return fb.line_error(d, l, h, np.array([rows[i][0] for i in fb.IDS]),
                         np.array([rows[i][1] for i in fb.IDS]),
                         np.array([rows[i][2] for i in fb.IDS]))


def test_the_generator_is_consistent():
    """The foreign truth agrees with its own normals and the rpy with its rotation."""
    r, p, y = fb.rpy_of(R_BC)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    assert np.allclose(Rz @ Ry @ Rx, R_BC, atol=1e-12)
    h, visible = fb.normals_at(3.0, np.random.default_rng(0), 0.0)
    assert visible
    _, _, ht = fb.truth_at(3.0)
    assert np.allclose(np.abs(np.sum(h * ht, 1)), 1.0, atol=1e-12)
    # the twist is the pose's derivative in the body frame
    t, e = 4.0, 1e-6
    x0, y0, yaw0 = fb.base_pose(t - e)
    x1, y1, yaw1 = fb.base_pose(t + e)
    vx, vy, wz = fb.base_twist(t)
    c, s = np.cos(fb.base_pose(t)[2]), np.sin(fb.base_pose(t)[2])
    vw = np.array([(x1 - x0), (y1 - y0)]) / (2 * e)
    assert np.allclose([c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1], (yaw1 - yaw0) / (2 * e)],
                       [vx, vy, wz], atol=1e-8)


def test_noise_free_foreign_bag_meets_the_acceptance(tmp_path):
    bag = tmp_path / 'bag'
    truth = fb.write_foreign_bag(str(bag), pixel_noise=0.0, odom_rel=0.0, odom_abs=0.0)
    e = {m: final_errors(bag, truth, tmp_path, m) for m in ('observer', 'filter', 'batch')}
    print({m: v.tolist() for m, v in e.items()})
    assert np.all(e['filter'] <= 5e-4) and np.all(e['filter'] <= 3 * e['batch']), e
    assert np.all(e['observer'] <= 0.01), e


def test_noisy_foreign_bags_meet_the_acceptance(tmp_path):
    E = {'observer': [], 'filter': [], 'batch': [], 'const2000': []}
    for seed in range(10):
        bag = tmp_path / f'bag{seed}'
        truth = fb.write_foreign_bag(str(bag), seed=seed)
        for m in ('observer', 'filter', 'batch'):
            E[m].append(final_errors(bag, truth, tmp_path / f's{seed}', m))
        E['const2000'].append(final_errors(bag, truth, tmp_path / f's{seed}', 'observer',
                                           CONST_2000))
    M = {k: np.median(np.array(v), 0) for k, v in E.items()}
    print({k: v.tolist() for k, v in M.items()})
    assert np.all(M['filter'] <= 1.5 * M['batch']), M
    assert np.all(M['observer'] <= M['const2000']), M


def _reset_stamps(out, line_id):
    """Relative stamps (s) at which the replay's CSV of ``line_id`` flags a reset."""
    import csv
    with open(out / f'line_{line_id}.csv') as f:
        return [float(r['t']) for r in csv.DictReader(f) if r['reset'] == '1']


@pytest.fixture(scope='module')
def clean_seed0(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('clean')
    truth = fb.write_foreign_bag(str(tmp / 'bag'), seed=0)
    return {m: final_errors(tmp / 'bag', truth, tmp, m) for m in ('observer', 'filter')}


def test_a_track_on_another_edge_does_not_leave_the_observer_stuck(tmp_path, clean_seed0):
    """Id 9's track follows another edge for 0.4 s (seed 0, from 6 s), then comes back.

    Without the innovation rule (``restart_innovation`` 0) the observer never recovers the
    line: its depth sits at the 0.05 m clamp with |h - h_hat| about 0.6 rad to the end. With
    the default the line is restarted and re-converges; the other lines do not notice.
    """
    bag = tmp_path / 'bag'
    truth = fb.write_foreign_bag(str(bag), seed=0, jump=(6.0, 6.4, 1))
    stuck = final_errors(bag, truth, tmp_path / 'off', 'observer', ['restart_innovation:=0.0'])
    assert stuck[1] > 1.0, stuck
    e = final_errors(bag, truth, tmp_path / 'on', 'observer')
    print('observer', e, 'clean', clean_seed0['observer'])
    assert e[1] < 0.3, e
    assert np.allclose(e[[0, 2]], clean_seed0['observer'][[0, 2]], rtol=0.02), e
    resets = _reset_stamps(tmp_path / 'on' / 'out-observer-0', 9)
    assert resets and all(5.9 < t < 6.7 for t in resets), resets
    f = final_errors(bag, truth, tmp_path / 'on', 'filter')
    print('filter', f, 'clean', clean_seed0['filter'])
    assert f[1] < 0.1 and np.all(f[[0, 2]] < 2 * clean_seed0['filter'][[0, 2]]), f


def test_a_normal_jumping_to_another_plane_restarts_that_line_only(tmp_path, clean_seed0):
    """Id 4's track on another edge for 0.4 s: the observer restarts it when it comes back."""
    bag = tmp_path / 'bag'
    truth = fb.write_foreign_bag(str(bag), seed=0, jump=(6.0, 6.4, 0))
    e = final_errors(bag, truth, tmp_path, 'observer')
    print('observer', e, 'clean', clean_seed0['observer'])
    assert e[0] < 0.05, e
    assert np.allclose(e[1:], clean_seed0['observer'][1:], rtol=0.02), e
