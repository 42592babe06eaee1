"""Image-based closed loop over real rclpy + Fast DDS, one process.

sim_base renders 640x480 images (noise sigma 5, 1 px blur, 30 Hz) -> line_tracker ->
estimator -> controller -> sim_base, parameters from config/*.yaml, default odometry noise;
the error is measured against ground_truth/lines with the paper's metric. On simulated time
(:class:`stepping.Stepper`, ``clock='sim'``; ``demo --deterministic``): every image is
tracked before the next step, whatever the load.
"""

import numpy as np
import pytest

from active_sfm_lines.core.metrics import convergence_time

rclpy = pytest.importorskip('rclpy')
from active_sfm_lines.ros.loop import run_loop  # noqa: E402


def test_three_lines_from_images_each_below_0_02_within_10_s():
    rec = run_loop(10.4, sim={'n_lines': 3}, measurements='image', clock='sim')
    errs = rec.errors()
    assert sorted(errs) == [0, 1, 2]
    out = {}
    for i, (t, e) in errs.items():
        assert np.all(np.isfinite(e))
        keep = t <= 10.0
        ct = convergence_time(t[keep], e[keep], 0.02)
        out[i] = (float(e[keep][-1]), float(ct), int(keep.sum()), float(t[keep][-1]))
    print(f'image loop, 3 lines: (final error, convergence time < 0.02, estimates, last '
          f'stamp) per line: {out}; ground truth messages {len(rec.truth)}')
    for i, (e, ct, _, _) in out.items():
        assert e < 0.02 and np.isfinite(ct) and ct <= 10.0, (i, e, ct)
    # the loop really ran on images and moved the base
    assert len(rec.truth) > 100
    cmd = np.array(rec.cmd)[:, 1:]
    assert np.all(np.isfinite(cmd)) and np.linalg.norm(cmd, axis=1).max() > 0.1


def test_demo_cli_runs_on_images(tmp_path, capsys):
    import json

    from active_sfm_lines.cli import main
    js = tmp_path / 'demo.json'
    assert main(['demo', '--duration', '2', '--lines', '1', '--measurements', 'image',
                 '--deterministic', '--output', str(tmp_path / 'demo'), '--json', str(js)]) == 0
    s = json.loads(js.read_text())
    assert s['measurements'] == 'image' and [ln['id'] for ln in s['lines']] == [0]
    assert s['messages']['estimates'] > 20 and np.isfinite(s['lines'][0]['error'])
    assert 'line 0: final error' in capsys.readouterr().out
    assert main(['demo', '--measurements', 'pixels']) == 2      # one line, exit status 2
    assert "invalid choice: 'pixels'" in capsys.readouterr().err
