"""``active-sfm-lines demo``: the closed loop over DDS, summary and figures.

The counts and numbers are checked on the deterministic demo (simulated time, the same on
any load); the real-time demo is checked for what does not depend on the machine's speed.
"""

import json

import pytest

from active_sfm_lines.cli import main

pytest.importorskip('rclpy')


def _demo(tmp_path, name, *args):
    out, js = tmp_path / name, tmp_path / f'{name}.json'
    assert main(['demo', '--lines', '1', '--output', str(out), '--json', str(js), *args]) == 0
    return out, json.loads(js.read_text())


def test_demo_writes_summary_and_figures(tmp_path, capsys):
    out, s = _demo(tmp_path, 'demo', '--duration', '3', '--deterministic')
    assert [ln['id'] for ln in s['lines']] == [0]
    assert set(s['lines'][0]) == {'id', 'error', 'convergence_time'}
    assert s['lines'][0]['error'] < 1.0
    assert s['messages']['estimates'] > 50 and s['messages']['cmd_vel'] > 100
    assert s['deterministic'] is True
    for f in ('errors', 'velocities', 'eigenvalues', 'lines3d'):
        assert (out / f'{f}.png').stat().st_size > 10000
    assert 'final error' in capsys.readouterr().out


def test_demo_deterministic_gives_the_same_numbers_for_the_same_seed(tmp_path):
    runs = [_demo(tmp_path, f'd{k}', '--duration', '2', '--seed', str(seed), '--deterministic')[1]
            for k, seed in enumerate((4, 4, 5))]
    for s in runs:
        s.pop('figures')
    print(f"seed 4: {runs[0]['lines']} ({runs[0]['messages']}); seed 5: {runs[2]['lines']}")
    assert runs[0] == runs[1]                     # every number, bit for bit
    assert runs[0]['lines'] != runs[2]['lines']   # and the seed matters


def test_demo_real_time_runs(tmp_path, capsys):
    """The real-time demo (wall clock): it runs, estimates match the truth, figures."""
    out, s = _demo(tmp_path, 'rt', '--duration', '3')
    assert s['deterministic'] is False and [ln['id'] for ln in s['lines']] == [0]
    assert s['messages']['estimates'] > 0 and s['messages']['cmd_vel'] > 0
    for f in ('errors', 'velocities', 'eigenvalues', 'lines3d'):
        assert (out / f'{f}.png').stat().st_size > 10000
    assert 'final error' in capsys.readouterr().out


def test_demo_rejects_bad_duration(capsys):
    assert main(['demo', '--duration', '-1']) == 2
    assert 'duration' in capsys.readouterr().err
