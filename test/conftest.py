"""Pytest configuration shared by all tests.

Runs before any test module is imported, hence before anything imports rclpy.
"""

import importlib.util
import os
import signal
import sys

import pytest

# Make the package importable from a source checkout (`pytest test/...` does not put the
# repository root on sys.path; `python -m pytest` and colcon do).
_REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _REPO_ROOT not in sys.path:
    sys.path.insert(0, _REPO_ROOT)

# Keep DDS discovery on this machine: tests must never talk to other hosts' nodes.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# Isolate concurrent test processes (e.g. two pytest runs, or pytest-xdist workers) from
# each other with a per-process domain id in 1..100, unless the caller chose one.
if not os.environ.get('ROS_DOMAIN_ID'):
    os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)

# Make generated message classes type-check field assignments (off by default in Jazzy),
# so a wrongly typed field fails in the test instead of at publish time.
os.environ.setdefault('ROS_PYTHON_CHECK_FIELDS', '1')

# The Ctrl-C tests need SIGINT to raise KeyboardInterrupt, in this process and in the commands
# it starts; a shell starts `pytest ... &` with SIGINT ignored, which both would inherit.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope='session')
def load_bench():
    """Return a loader of a bench/ script as a module, under a name of its own."""
    def load(script):
        name = os.path.splitext(script)[0] + '_under_test'
        spec = importlib.util.spec_from_file_location(
            name, os.path.join(_REPO_ROOT, 'bench', script))
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    return load
