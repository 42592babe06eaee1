"""package.xml declares what the code imports, and nothing it does not.

Every module imported (anywhere in the file: top level, functions, try blocks, and
``pytest.importorskip``) by
``active_sfm_lines/`` and ``launch/`` maps to a rosdep key that must be an exec_depend;
the tests' imports must be exec_depends or test_depends. A ROS package is its module's
name (checked against the ament index where one is installed); every other module needs
an entry in PYTHON_KEYS, so a new third-party import fails here until it is declared.
"""

import ast
import os
import pathlib
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = 'active_sfm_lines'
#: Python modules that are not ROS packages -> rosdep key (None: no key, pip only; then
#: package.xml must say ``pip install <name>`` in a comment)
PYTHON_KEYS = {'cv2': 'python3-opencv', 'matplotlib': 'python3-matplotlib',
               'numpy': 'python3-numpy', 'pytest': 'python3-pytest', 'yaml': 'python3-yaml',
               'rosbags': None}
#: ROS packages that may be missing from the ament index of the environment running this
#: (launch* are not on PyPI; the linters are test-only)
KNOWN_ROS = {'launch', 'launch_ros', 'launch_testing', 'launch_testing_ros', 'ament_flake8',
             'ament_pep257'}
#: exec_depends that nothing imports, and why they are there
NOT_IMPORTED = {'ros2launch': '`ros2 launch` of launch/active_sfm_lines.launch.py'}


def imported_modules(paths):
    """Return the top-level names of the absolute imports in the .py files under ``paths``."""
    out = {}
    for base in paths:
        files = [base] if base.is_file() else sorted(base.rglob('*.py'))
        # modules beside the files (test helpers such as test/vision_helpers.py) are local
        local = {f.stem for f in files}
        for f in files:
            for node in ast.walk(ast.parse(f.read_text(), str(f))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    names = [node.module]
                elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                      and node.func.attr == 'importorskip' and node.args
                      and isinstance(node.args[0], ast.Constant)):
                    names = [node.args[0].value]        # pytest.importorskip('module')
                else:
                    continue
                for n in names:
                    top = n.split('.')[0]
                    if (top != PACKAGE and top not in sys.stdlib_module_names
                            and top not in local):
                        out.setdefault(top, set()).add(str(f.relative_to(ROOT)))
    return out


def _ament_packages():
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    found = set()
    for prefix in prefixes + [sys.prefix]:
        d = pathlib.Path(prefix, 'share', 'ament_index', 'resource_index', 'packages')
        if d.is_dir():
            found.update(p.name for p in d.iterdir())
    return found


def rosdep_key(module, ament):
    """Return the rosdep key of a module; AssertionError if it is unknown."""
    if module in PYTHON_KEYS:
        return PYTHON_KEYS[module]
    assert module in ament or module in KNOWN_ROS, (
        f'{module!r} is neither a ROS package (ament index) nor in PYTHON_KEYS: add its '
        'rosdep key there and to package.xml')
    return module


def _package_xml():
    root = ET.parse(ROOT / 'package.xml').getroot()
    deps = {}
    for tag in ('depend', 'exec_depend', 'test_depend', 'build_depend'):
        deps[tag] = {e.text.strip() for e in root.findall(tag)}
    return deps, (ROOT / 'package.xml').read_text()


@pytest.fixture(scope='module')
def ament():
    return _ament_packages()


def test_the_scan_sees_every_import():
    found = imported_modules([ROOT / PACKAGE])
    # a few that must be seen: a function-level and a try-block import among them
    for m in ('rclpy', 'numpy', 'rosbags', 'ament_index_python', 'rosgraph_msgs', 'yaml'):
        assert m in found, m
    assert not {'os', 'sys', PACKAGE} & set(found)
    tests = imported_modules([ROOT / 'test'])
    assert 'ament_flake8' in tests        # through pytest.importorskip


def test_exec_depends_cover_the_code_imports(ament):
    deps, text = _package_xml()
    execs = deps['exec_depend'] | deps['depend']
    used = imported_modules([ROOT / PACKAGE, ROOT / 'launch'])
    missing = []
    for module, files in sorted(used.items()):
        key = rosdep_key(module, ament)
        if key is None:
            assert f'pip install {module}' in text, \
                f'{module} is pip-only: package.xml must say "pip install {module}"'
        elif key not in execs:
            missing.append(f'{key} (imported as {module} in {sorted(files)[0]})')
    assert not missing, 'package.xml lacks exec_depends: ' + ', '.join(missing)


def test_test_depends_cover_the_test_imports(ament):
    deps, text = _package_xml()
    declared = deps['exec_depend'] | deps['depend'] | deps['test_depend']
    used = imported_modules([ROOT / 'test'])
    keys = {rosdep_key(m, ament): m for m in used}
    missing = sorted(k for k in keys if k is not None and k not in declared)
    assert not missing, f'package.xml lacks test_depends: {missing}'


def test_no_unused_depends(ament):
    deps, _ = _package_xml()
    code = {rosdep_key(m, ament) for m in imported_modules([ROOT / PACKAGE, ROOT / 'launch'])}
    tests = {rosdep_key(m, ament) for m in imported_modules([ROOT / 'test'])}
    unused_exec = (deps['exec_depend'] | deps['depend']) - code - set(NOT_IMPORTED)
    assert not unused_exec, f'exec_depends nothing imports: {sorted(unused_exec)}'
    unused_test = deps['test_depend'] - tests
    assert not unused_test, f'test_depends no test imports: {sorted(unused_test)}'
