"""Docstrings through ament_pep257, as ``ros2 pkg create --build-type ament_python`` sets it up.

With the project's convention, the one flake8 checks (flake8-docstrings' pep257 convention
less setup.cfg's ignore list, which is ament's D100-D107, D404), not ament_pep257's own
default ('ament': every check but that list, so also D213 and the numpy-section checks
D406/D407/D413). D401 is left to flake8: ament_pep257 drops pydocstyle's exemption of
properties, whose docstrings name what they are. Skipped where ament_pep257 is not installed.
"""

import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATHS = ['active_sfm_lines', 'bench', 'launch', 'test', 'setup.py']
IGNORE = ['D100', 'D101', 'D102', 'D103', 'D104', 'D105', 'D106', 'D107', 'D401', 'D404']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    main = pytest.importorskip(
        'ament_pep257.main', reason='ament_pep257 is not installed (pip install '
        "'.[test]', or rosdep install --from-paths . on a ROS machine)").main
    rc = main(argv=['--convention', 'pep257', '--add-ignore'] + IGNORE
              + [os.path.join(ROOT, p) for p in PATHS])
    assert rc == 0, 'Found code style errors / warnings'
