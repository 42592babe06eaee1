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

import csv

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
    errors = []
    for n, i in enumerate(fb.IDS):                  # each line's last estimate
        t = max(s for s, rows in est.items() if i in rows)
        j = int(np.argmin(np.abs(ts - t)))
        assert abs(ts[j] - t) < 1e-6                # estimates carry the normals' stamps
        assert t > ts[-1] - 0.5                     # and the line is still estimated
        d, l, h = lines[j]
        dn, ln, hn = est[t][i]
        errors.append(fb.line_error(d[n:n + 1], l[n:n + 1], h[n:n + 1], dn[None],
                                    np.array([ln]), hn[None])[0])
    return np.array(errors)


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


@pytest.fixture(scope='module')
def noisy(tmp_path_factory):
    """Return the final errors on the noisy foreign bags of seeds 0 to 9: {variant: (10, 3)}."""
    tmp = tmp_path_factory.mktemp('noisy')
    E = {'observer': [], 'filter': [], 'batch': [], 'const2000': []}
    for seed in range(10):
        bag = tmp / f'bag{seed}'
        truth = fb.write_foreign_bag(str(bag), seed=seed)
        for m in ('observer', 'filter', 'batch'):
            E[m].append(final_errors(bag, truth, tmp / f's{seed}', m))
        E['const2000'].append(final_errors(bag, truth, tmp / f's{seed}', 'observer',
                                           CONST_2000))
    return {k: np.array(v) for k, v in E.items()}


def test_noisy_foreign_bags_meet_the_acceptance(noisy):
    M = {k: np.median(v, 0) for k, v in noisy.items()}
    print({k: v.tolist() for k, v in M.items()})
    assert np.all(M['filter'] <= 1.5 * M['batch']), M
    assert np.all(M['observer'] <= M['const2000']), M


def _reset_stamps(out, line_id):
    """Relative stamps (s) at which the replay's CSV of ``line_id`` flags a reset."""
    with open(out / f'line_{line_id}.csv') as f:
        return [float(r['t']) for r in csv.DictReader(f) if r['reset'] == '1']


@pytest.fixture(scope='module')
def clean_seed0(noisy):
    return {m: noisy[m][0] for m in ('observer', 'filter')}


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


@pytest.fixture(scope='module')
def faulted(tmp_path_factory, noisy):
    """Return the final errors of seeds 0 to 4, clean and with faults (the same noise)."""
    tmp = tmp_path_factory.mktemp('faults')
    cases = {'signs': ('signs',), 'clutter': ('clutter',), 'all': fb.FAULTS}
    out = {c: {'observer': [], 'filter': []} for c in cases}
    for seed in range(5):
        for c, faults in cases.items():
            d = tmp / f'{c}-{seed}'
            truth = fb.write_foreign_bag(str(d / 'bag'), seed=seed, faults=faults)
            for m in ('observer', 'filter'):
                out[c][m].append(final_errors(d / 'bag', truth, d, m))
    out = {c: {m: np.array(v) for m, v in x.items()} for c, x in out.items()}
    out['clean'] = {m: noisy[m][:5] for m in ('observer', 'filter')}
    return out


# the observer keeps the sign of a line's first normal, so a line born with the other sign
# runs the same equations on -h, -chi: the same line, other rounding (up to 4.5 % apart)
@pytest.mark.parametrize('method, tol', [('observer', 0.1), ('filter', 0.02)])
def test_random_signs_of_h_change_nothing(faulted, method, tol):
    """Flip h at random: h and -h are the same plane (swapped segment end points).

    Before the observer took each normal with its line's previous sign, random signs lost
    every line (final errors 0.30 to 2.5 on seed 0).
    """
    ratio = faulted['signs'][method] / faulted['clean'][method]
    assert np.all(np.abs(ratio - 1) < tol), ratio


def test_clutter_leaves_the_observers_lines_alone(faulted):
    """Phantom tracks with new ids: the observer's lines are independent of each other."""
    ratio = faulted['clutter']['observer'] / faulted['clean']['observer']
    assert np.all(np.abs(ratio - 1) < 0.05), ratio


def test_clutter_moves_the_filters_lines_through_their_correlations(faulted):
    """The filter's lines share the pose error, so phantom normals move the real lines.

    The phantoms are short (0.4 m): their normals are about 10 times noisier than noise_h
    (5e-4 rad), and the filter weighs them as if they were not. Per seed the real lines move
    by up to 1.9x (with noise_h 5e-3 on clean and cluttered bags alike: at most 3 %); in median
    over the seeds by less. Bound: medians within 1.5x of the clean ones.
    """
    ratio = faulted['clutter']['filter'] / faulted['clean']['filter']
    med = np.median(faulted['clutter']['filter'], 0) / np.median(faulted['clean']['filter'], 0)
    print('filter with clutter: ratio per seed', ratio.round(3).tolist(), 'of medians', med)
    assert np.all(med < 1.5), med


@pytest.mark.parametrize('method', ['observer', 'filter'])
def test_every_fault_at_once_costs_little(faulted, method):
    """Signs, clutter, 5 % of both streams lost and a line missing from 10 % of the messages.

    What is lost is information, so the bound is on the medians over the seeds: at most 2.5
    times the clean ones.
    """
    med = np.median(faulted['all'][method], 0)
    clean = np.median(faulted['clean'][method], 0)
    print(method, 'median with faults', med, 'clean', clean)
    assert np.all(med <= 2.5 * clean), (med, clean)
