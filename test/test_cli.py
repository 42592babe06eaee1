"""The active-sfm-lines command line: simulate and montecarlo."""

import json

import numpy as np

from active_sfm_lines.cli import main
from active_sfm_lines.core.metrics import convergence_time


def test_simulate_writes_figures_and_json(tmp_path, capsys):
    out = tmp_path / 'sim'
    js = tmp_path / 's.json'
    assert main(['simulate', '--duration', '3', '--output', str(out), '--json', str(js),
                 '--seed', '3']) == 0
    assert (out / 'fig3.png').stat().st_size > 10000
    s = json.loads(js.read_text())
    assert len(s['lines']) == 1
    line = s['lines'][0]
    assert line['error'] < 1e-3 and 0 < line['convergence_time'] < 2.0
    assert 'convergence time' in capsys.readouterr().out


def test_montecarlo_json_schema(tmp_path):
    js = tmp_path / 'mc.json'
    assert main(['montecarlo', '--runs', '12', '--duration', '3', '--json', str(js)]) == 0
    s = json.loads(js.read_text())
    assert s['runs'] == 12 and s['failures'] == 0
    assert 0 < s['convergence_time']['median'] <= 1.0
    assert s['convergence_time']['p95'] >= s['convergence_time']['median']
    assert s['error']['max'] >= s['error']['p95'] >= s['error']['median'] >= 0
    assert s['error']['max'] < 1e-3


def test_bad_arguments_exit_2(capsys):
    assert main(['simulate', '--duration', '-1']) == 2
    assert 'duration' in capsys.readouterr().err
    assert main(['montecarlo', '--runs', '0']) == 2


def test_convergence_time_definition():
    t = np.arange(6) * 0.5
    err = np.array([[1.0, 1.0], [0.005, 1.0], [0.02, 1.0], [0.005, 1.0], [0.001, 1.0],
                    [0.001, 0.02]])
    ct = convergence_time(t, err)
    assert ct[0] == 1.5                        # first time after which it stays below 0.01
    assert np.isnan(ct[1])                     # never below: not converged


def test_montecarlo_compare_runs_every_variant_on_the_same_lines(tmp_path, capsys):
    js = tmp_path / 'cmp.json'
    assert main(['montecarlo', '--compare', '--runs', '6', '--duration', '2', '--nu0', '1',
                 '--json', str(js)]) == 0
    out = capsys.readouterr().out
    assert 'passive / information time to 0.01' in out and '| information |' in out
    s = json.loads(js.read_text())
    assert set(s['variants']) == {'passive', 'bounded', 'paper', 'information'}
    for v in s['variants'].values():
        assert v['lines'] == 6 and 0 <= v['failures'] <= 6
        assert set(v) >= {'convergence_time', 'error', 'path_length', 'effort', 'diverged'}
    # passive: constant speed nu0 for the whole run
    assert abs(s['variants']['passive']['path_length']['median'] - 2.0) < 1e-9
    assert abs(s['variants']['passive']['effort']['median'] - 2.0) < 1e-9
    assert main(['montecarlo', '--compare', '--variants', 'passive,fast', '--runs', '2']) == 2
    assert 'fast' in capsys.readouterr().err


def test_quantiles_count_failures_as_never():
    from active_sfm_lines.core.metrics import quantile_with_failures
    ct = np.array([0.1, 0.2, 0.3, np.nan])
    assert quantile_with_failures(ct, 50) == 0.25
    assert quantile_with_failures(ct, 95) is None
    assert quantile_with_failures(ct[:3], 100) == 0.3


def test_track_evaluates_a_folder_of_images(tmp_path, capsys):
    """``track DIR --K``: the table, the JSON summary and overlays, on rendered frames."""
    import cv2

    from active_sfm_lines.vision.render import demo_sequence, render_lines
    K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    seq_dir = tmp_path / 'seq'
    seq_dir.mkdir()
    rng = np.random.default_rng(1)
    for f, s in enumerate(demo_sequence(12, shift=0.05, yaw_deg=-1.0)):
        cv2.imwrite(str(seq_dir / f'image.{f}.png'), render_lines(s, K, rng=rng))
    js = tmp_path / 't.json'
    assert main(['track', str(seq_dir), '--K', '600', '600', '320', '240', '--json', str(js),
                 '--overlays', str(tmp_path / 'ov'), '--set', 'profile=bar']) == 0
    out = capsys.readouterr().out
    assert '| seq | 12 | 3 |' in out
    r = json.loads(js.read_text())['seq']
    assert r['tracks'] == 3 and r['track_frames'] == 36 and r['supported_fraction'] >= 0.95
    assert not r['unexplained_jumps'] and r['frames_with_2'] == 1.0
    assert len(list((tmp_path / 'ov' / 'seq').glob('overlay.*.png'))) == 12
    assert main(['track', str(seq_dir), '--K', '600', '600', '320', '240', '--set',
                 'nonsense=1']) == 2
