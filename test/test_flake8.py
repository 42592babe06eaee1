"""flake8 through ament_flake8, as ``ros2 pkg create --build-type ament_python`` sets it up.

With the project's configuration (setup.cfg [flake8]: ament's ignore list, line length 99,
E741 allowed for the paper's ``l``, and ``select`` fixing the checks to pycodestyle,
pyflakes, mccabe and docstrings, so that flake8 plugins installed next to ament_flake8 on a
ROS machine do not change the verdict). Skipped where ament_flake8 is not installed.
"""

import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATHS = ['active_sfm_lines', 'bench', 'launch', 'test', 'setup.py']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    main_with_errors = pytest.importorskip(
        'ament_flake8.main', reason='ament_flake8 is not installed (pip install '
        "'.[test]', or rosdep install --from-paths . on a ROS machine)").main_with_errors
    rc, errors = main_with_errors(argv=['--config', os.path.join(ROOT, 'setup.cfg')]
                                  + [os.path.join(ROOT, p) for p in PATHS])
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
