"""Where the package's data files are: config/<node>.yaml in a checkout or an install."""

import os
import sys

PACKAGE = 'active_sfm_lines'


def config_file(node):
    """Return the path of config/<node>.yaml; ValueError if it is nowhere to be found.

    Looked up, in order: the source checkout (editable installs, tests), the ament index
    (colcon workspaces on a ROS machine: an overlay wins over a pip install in the same
    Python), and the share directory of this Python environment (``pip install .`` puts
    data_files under sys.prefix/share).
    """
    name = node + '.yaml'
    # this file is active_sfm_lines/ros/paths.py; the checkout's root is three levels up
    here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    candidates = [os.path.join(here, 'config', name)]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory(PACKAGE), 'config', name))
    except Exception:  # noqa: B902 - not on a ROS install, or not in its index
        pass
    candidates.append(os.path.join(sys.prefix, 'share', PACKAGE, 'config', name))
    for path in candidates:
        if os.path.isfile(path):
            return path
    raise ValueError(f'parameter file {name} not found; looked in: ' + ', '.join(candidates))
