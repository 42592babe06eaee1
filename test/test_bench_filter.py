"""bench/bench_filter.py --against: another checkout's LineFilter timed beside this one's.

The cost goal of issue 11 is judged by the ratio this option prints, so the option must time
the other tree's code, each tree under its own name, and the same messages for both.
"""

import importlib.util
import os
import shutil

import numpy as np
import pytest

from active_sfm_lines.core.line_filter import LineFilter
from active_sfm_lines.sim.passive import passive_run

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope='module')
def bench(load_bench):
    return load_bench('bench_filter.py')


def test_against_imports_each_tree_under_its_own_name(bench, tmp_path):
    other = tmp_path / 'other'
    shutil.copytree(os.path.join(ROOT, 'active_sfm_lines'), other / 'active_sfm_lines')
    src = other / 'active_sfm_lines' / 'core' / 'line_filter.py'
    src.write_text(src.read_text() + '\nMARK = "other tree"\n')
    a = bench.other_line_filter(str(other))
    b = bench.other_line_filter(ROOT)
    assert a is not LineFilter and b is not LineFilter and a is not b
    assert a.__module__ != b.__module__
    assert getattr(importlib.import_module(a.__module__), 'MARK', None) == 'other tree'
    assert not hasattr(importlib.import_module(b.__module__), 'MARK')
    with pytest.raises(SystemExit, match='no active_sfm_lines/core/line_filter.py'):
        bench.other_line_filter(str(tmp_path / 'nothing'))


def test_against_times_the_same_messages_through_both_filters(bench, capsys):
    run = passive_run('straight', duration=1.0, seed=0, odom_noise=0.02, normal_noise=5e-4)
    other = bench.other_line_filter(ROOT)
    tn, to, cpu = bench.timed_round(run, other)
    assert len(tn) == len(run.normals) - 1 and len(to) == len(run.odom_t) and cpu > 0
    ratio = bench.against(run, other, ROOT, 2, 3)
    out = capsys.readouterr().out
    assert 'ratio this / other' in out and '| this tree |' in out
    assert np.isfinite(ratio) and ratio > 0


def test_identical_finds_zero_for_the_same_code_and_a_difference_otherwise(bench, tmp_path):
    """--identical: 0.0 against this very tree; > 0 against a tree with another noise_h."""
    runs = [passive_run(m, duration=1.0, seed=3, odom_noise=0.02, normal_noise=5e-4)
            for m in ('straight', 'rotation')]
    assert bench.largest_difference(bench.other_line_filter(ROOT), runs) == 0.0
    other = tmp_path / 'other'
    shutil.copytree(os.path.join(ROOT, 'active_sfm_lines'), other / 'active_sfm_lines')
    src = other / 'active_sfm_lines' / 'core' / 'line_filter.py'
    src.write_text(src.read_text() + '\n_init = LineFilter.__init__\nLineFilter.__init__ = '
                   'lambda self, *a, **k: _init(self, *a, **dict(k, noise_h=6e-4))\n')
    d = bench.largest_difference(bench.other_line_filter(str(other)), runs)
    assert np.isfinite(d) and d > 1e-9
