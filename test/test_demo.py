"""``active-sfm-lines demo``: the closed loop over DDS, summary and figures."""

import json

import pytest

from active_sfm_lines.cli import main

pytest.importorskip('rclpy')


def test_demo_writes_summary_and_figures(tmp_path, capsys):
    out, js = tmp_path / 'demo', tmp_path / 'demo.json'
    assert main(['demo', '--duration', '3', '--lines', '1', '--output', str(out),
                 '--json', str(js)]) == 0
    s = json.loads(js.read_text())
    assert [ln['id'] for ln in s['lines']] == [0]
    assert set(s['lines'][0]) == {'id', 'error', 'convergence_time'}
    assert s['lines'][0]['error'] < 1.0
    assert s['messages']['estimates'] > 50 and s['messages']['cmd_vel'] > 100
    for f in ('errors', 'velocities', 'eigenvalues', 'lines3d'):
        assert (out / f'{f}.png').stat().st_size > 10000
    assert 'final error' in capsys.readouterr().out


def test_demo_rejects_bad_duration(capsys):
    assert main(['demo', '--duration', '-1']) == 2
    assert 'duration' in capsys.readouterr().err
