"""The content of launch/active_sfm_lines.launch.py, without launch or launch_ros.

launch and launch_ros are not on PyPI, so the file is evaluated against stand-ins of the
few classes it uses (recording their arguments): each launched node names a console script
of setup.py whose entry point exists, runs under its own node name, gets the parameter file
config/<name>.yaml (installed by setup.py; its top-level key is that node name), and the
``sim`` argument switches sim_base (default) for line_tracker. test_launch.py runs the
file for real with launch_testing where that is installed.
"""

import ast
import importlib
import importlib.util
import os
import sys
import types

import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAUNCH_FILE = os.path.join(ROOT, 'launch', 'active_sfm_lines.launch.py')
SHARE = os.path.join(os.sep, 'share-of', 'active_sfm_lines')   # what the index would say


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchDescription(_Recorded):
    pass


class DeclareLaunchArgument(_Recorded):
    pass


class IfCondition(_Recorded):
    pass


class UnlessCondition(_Recorded):
    pass


class LaunchConfiguration(_Recorded):
    pass


class Node(_Recorded):
    pass


def _share_directory(name):
    assert name == 'active_sfm_lines', name
    return SHARE


def _stub_modules():
    mods = {}
    for name, attrs in {
            'launch': {'LaunchDescription': LaunchDescription},
            'launch.actions': {'DeclareLaunchArgument': DeclareLaunchArgument},
            'launch.conditions': {'IfCondition': IfCondition,
                                  'UnlessCondition': UnlessCondition},
            'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration},
            'launch_ros': {},
            'launch_ros.actions': {'Node': Node},
            'ament_index_python': {},
            'ament_index_python.packages': {'get_package_share_directory': _share_directory},
    }.items():
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        mods[name] = m
    return mods


@pytest.fixture
def description(monkeypatch):
    for name, mod in _stub_modules().items():
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location('active_sfm_lines_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ld = module.generate_launch_description()
    assert isinstance(ld, LaunchDescription)
    return ld.args[0]


def _setup_py():
    """Return (console_scripts {name: 'module:function'}, data_files globs) of setup.py."""
    tree = ast.parse(open(os.path.join(ROOT, 'setup.py')).read())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', '') == 'setup')
    kw = {k.arg: k.value for k in call.keywords}
    eps = ast.literal_eval(kw['entry_points'])['console_scripts']
    scripts = dict(tuple(s.strip() for s in e.split('=')) for e in eps)
    return scripts, ast.unparse(kw['data_files'])


def test_nodes_name_existing_executables_and_config_files(description):
    scripts, data_files = _setup_py()
    assert "glob('config/*.yaml')" in data_files and "glob('launch/*.py')" in data_files
    nodes = [e for e in description if isinstance(e, Node)]
    assert [n.kwargs['executable'] for n in nodes] == \
        ['sim_base', 'line_tracker', 'estimator', 'controller']
    for n in nodes:
        kw = n.kwargs
        exe, name = kw['executable'], kw['name']
        assert kw['package'] == 'active_sfm_lines'
        assert exe in scripts, f'{exe} is not a console script of setup.py'
        # the node's own name, so the params file's top-level key applies
        assert name == exe
        (params,) = kw['parameters']
        assert params == os.path.join(SHARE, 'config', name + '.yaml')
        source = os.path.join(ROOT, 'config', name + '.yaml')
        assert os.path.isfile(source), f'{source} (installed to {params}) is missing'
        with open(source) as f:
            assert list(yaml.safe_load(f)) == [name], source


def test_console_scripts_resolve():
    # outside the stand-ins: the node modules are imported for real
    scripts, _ = _setup_py()
    for exe, target in scripts.items():
        module, func = target.split(':')
        assert callable(getattr(importlib.import_module(module), func)), target


def test_sim_argument_switches_sim_base_for_line_tracker(description):
    (arg,) = [e for e in description if isinstance(e, DeclareLaunchArgument)]
    assert arg.args[0] == 'sim' and arg.kwargs['default_value'] == 'true'
    cond = {n.kwargs['name']: n.kwargs.get('condition') for n in description
            if isinstance(n, Node)}
    assert isinstance(cond['sim_base'], IfCondition)
    assert isinstance(cond['line_tracker'], UnlessCondition)
    for c in (cond['sim_base'], cond['line_tracker']):
        (sub,) = c.args
        assert isinstance(sub, LaunchConfiguration) and sub.args == ('sim',)
    assert cond['estimator'] is None and cond['controller'] is None
