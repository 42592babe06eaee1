"""The ROS-free layers: core/ and vision/ import no ROS and nothing from the other folders.

Every module under core/ and vision/ imports with rclpy and every ``*_msgs`` /
``*_interfaces`` package blocked, and none imports from the package's other folders (ros/,
bags/, sim/, the top-level modules).
"""

import ast
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, 'active_sfm_lines')
ROS_FREE = ('core', 'vision')


def _modules(layer):
    out = []
    for dirpath, _, files in os.walk(os.path.join(PKG, layer)):
        for f in sorted(files):
            if f.endswith('.py'):
                rel = os.path.relpath(os.path.join(dirpath, f), ROOT)[:-3]
                out.append(rel.replace(os.sep, '.').removesuffix('.__init__'))
    return out


# Runs in a fresh interpreter: a meta-path finder refuses rclpy, rcl*, *_msgs, *_interfaces,
# rosidl*, ament_index_python, launch*, rosbags; then every module is imported.
_BLOCKER = r'''
import importlib, importlib.abc, sys
BLOCKED = ('rclpy', 'rcl_', 'rosidl', 'rpyutils', 'ament_index_python', 'launch', 'rosbags',
           'rosgraph_msgs', 'builtin_interfaces')
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if (top.startswith(BLOCKED) or top.endswith('_msgs') or top.endswith('_interfaces')
                or top.endswith('_srvs')):
            raise ImportError('blocked ROS import: ' + name)
        return None
sys.meta_path.insert(0, Block())
sys.path.insert(0, sys.argv[1])
for m in sys.argv[2:]:
    importlib.import_module(m)
loaded = sorted(k for k in sys.modules if k.split('.')[0] in ('rclpy', 'rosbags'))
assert not loaded, loaded
print('imported', len(sys.argv) - 2)
'''


def test_core_and_vision_import_with_ros_blocked():
    mods = [m for layer in ROS_FREE for m in _modules(layer)]
    assert len(mods) >= 10, mods
    r = subprocess.run([sys.executable, '-c', _BLOCKER, ROOT] + mods,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == f'imported {len(mods)}'


def test_blocker_does_block():
    """The check can fail: a ROS-facing module does not import with ROS blocked."""
    r = subprocess.run([sys.executable, '-c', _BLOCKER, ROOT, 'active_sfm_lines.ros.msgs'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and 'blocked ROS import' in r.stderr


def _package_imports(path, module):
    """Absolute names of the active_sfm_lines modules that ``path`` imports."""
    tree = ast.parse(open(path).read())
    pkg_parts = module.split('.')[:-1]
    if path.endswith('__init__.py'):
        pkg_parts = module.split('.')
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = pkg_parts[:len(pkg_parts) - node.level + 1] if node.level else []
            target = '.'.join(base + ([node.module] if node.module else []))
            if node.module:
                out.add(target)
            else:
                out.update(target + '.' + a.name for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {n for n in out if n.split('.')[0] == 'active_sfm_lines'}


@pytest.mark.parametrize('layer', ROS_FREE)
def test_no_import_from_other_folders(layer):
    allowed = {'core': ('active_sfm_lines.core',),
               'vision': ('active_sfm_lines.core', 'active_sfm_lines.vision')}[layer]
    bad = []
    for m in _modules(layer):
        path = os.path.join(ROOT, *m.split('.'))
        path = path + '.py' if os.path.isfile(path + '.py') else os.path.join(path, '__init__.py')
        for name in _package_imports(path, m):
            if name != 'active_sfm_lines' and not name.startswith(allowed):
                bad.append((m, name))
    assert not bad, bad


def test_import_parser_sees_relative_imports():
    """The folder check can fail: it resolves a node's relative imports to absolute names."""
    m = 'active_sfm_lines.ros.nodes.estimator'
    names = _package_imports(os.path.join(ROOT, *m.split('.')) + '.py', m)
    assert 'active_sfm_lines.core.methods' in names       # from ...core.methods import
    assert 'active_sfm_lines.params' in names


def test_params_imports_with_ros_blocked():
    """The parameter schema is ROS-free too: the nodes, the replay and the docs share it."""
    mods = _modules('params')
    assert 'active_sfm_lines.params' in mods and len(mods) >= 4, mods
    r = subprocess.run([sys.executable, '-c', _BLOCKER, ROOT] + mods,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
