"""Data files are found in a checkout and in a plain (non-editable) pip install."""

import os
import subprocess
import sys

import pytest

from active_sfm_lines.ros.paths import config_file


def test_config_found_and_missing_named():
    for node in ('estimator', 'controller', 'sim_base', 'line_tracker'):
        assert os.path.isfile(config_file(node))
    with pytest.raises(ValueError, match='nope.yaml not found'):
        config_file('nope')


def test_installed_share_directory_is_searched(tmp_path):
    """A copy of the module outside the checkout finds config under sys.prefix/share."""
    share = tmp_path / 'share' / 'active_sfm_lines' / 'config'
    share.mkdir(parents=True)
    (share / 'estimator.yaml').write_text('estimator:\n  ros__parameters: {}\n')
    pkg = tmp_path / 'site' / 'active_sfm_lines'
    pkg.mkdir(parents=True)
    src = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       'active_sfm_lines', 'ros', 'paths.py')
    (pkg / 'paths.py').write_text(open(src).read())
    code = ('import sys; sys.prefix = sys.argv[1]; sys.path.insert(0, sys.argv[2]); '
            'import paths; print(paths.config_file("estimator"))')
    out = subprocess.run([sys.executable, '-c', code, str(tmp_path), str(pkg)],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(share / 'estimator.yaml')
