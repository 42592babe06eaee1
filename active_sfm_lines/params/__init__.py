"""The parameters of the four nodes, ROS-free: schema, layering of files, generated files.

* :mod:`.schema`: every node's parameters (:class:`Param`: default, description, range,
  read-only), the extrinsic they share, and the value checks (:func:`check_value`);
* :mod:`.layers`: ROS 2 parameter files and ``NAME:=VALUE`` overrides layered on the
  defaults as rcl does, unknown names refused with the closest known one (:func:`resolve`);
* :mod:`.generate`: config/<node>.yaml and the tables of docs/nodes.md
  (``python -m active_sfm_lines.params --write-config config/ --write-docs docs/nodes.md``).

The nodes declare exactly this schema (``ros.nodes.common.declare_node``); the offline replay
resolves its parameters with :func:`resolve`.
"""

from .layers import (closest, load_file, parse_override, resolve, split_overrides,
                     unknown_message)
from .schema import (BUILTIN, check, check_value, CONTROLLER, CONTROLLER_CORE, defaults,
                     ESTIMATOR, ESTIMATOR_CORE, EXTRINSIC, get, LINE_TRACKER, NODES, Param,
                     ranges, schema_of, SIM_BASE, SIM_WORLD, TRACKER, TRACKER_TUNING)

__all__ = ['BUILTIN', 'check', 'check_value', 'closest', 'CONTROLLER', 'CONTROLLER_CORE',
           'defaults', 'ESTIMATOR', 'ESTIMATOR_CORE', 'EXTRINSIC', 'get', 'LINE_TRACKER',
           'load_file', 'NODES', 'Param', 'parse_override', 'ranges', 'resolve', 'schema_of',
           'SIM_BASE', 'SIM_WORLD', 'split_overrides', 'TRACKER', 'TRACKER_TUNING',
           'unknown_message']
