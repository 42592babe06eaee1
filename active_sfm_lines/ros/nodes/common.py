"""Helpers shared by the nodes: parameter declaration, extrinsic parameters, QoS, main()."""

import signal

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ... import params as schema
from ...core.extrinsic import Extrinsic

#: Subscriptions to measurements: best effort, so they match reliable and best-effort
#: publishers alike (sensor-data QoS).
SENSOR_QOS = qos_profile_sensor_data
#: Line normals: best effort like SENSOR_QOS, with a deeper queue for high input rates.
NORMALS_QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=HistoryPolicy.KEEP_LAST)
#: Publications: reliable, depth 10.
OUT_QOS = QoSProfile(depth=10)

_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}


def declare(node, name, default, description, lo=None, hi=None, read_only=False,
            array=False):
    """Declare a parameter with a description and (for numbers) a range; return its value."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if array:
        d.type = ParameterType.PARAMETER_DOUBLE_ARRAY
    else:
        d.type = _TYPES[type(default)]
    if lo is not None:
        if isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return node.declare_parameter(name, default, d).value


def declare_schema(node, params):
    """Declare every :class:`params.Param` of ``params``; return {name: value}."""
    out = {}
    for p in params:
        if p.array and p.default is None:
            # declared by type, without a default: an empty list default would be a byte array
            d = ParameterDescriptor(description=p.description, read_only=p.read_only,
                                    type=ParameterType.PARAMETER_DOUBLE_ARRAY)
            v = node.declare_parameter(p.name, rclpy.Parameter.Type.DOUBLE_ARRAY, d).value
            out[p.name] = None if v is None else list(v)
        else:
            out[p.name] = declare(node, p.name, p.default, p.description, p.lo, p.hi,
                                  p.read_only, p.array)
    return out


def declare_extrinsic(node):
    """Declare the shared extrinsic parameters camera_xyz, camera_rpy; return an Extrinsic."""
    v = declare_schema(node, schema.EXTRINSIC)
    xyz, rpy = v['camera_xyz'], v['camera_rpy']
    if len(xyz) != 3 or len(rpy) != 3:
        raise ValueError('camera_xyz and camera_rpy must have 3 values each')
    return Extrinsic.from_rpy(list(xyz), list(rpy))


def warn_dropped(node, what, exc):
    """Log a dropped input, throttled to one warning per 2 s for each kind of input.

    rclpy throttles per logger and call site, so each kind gets its own child logger
    (``<node>.<what>``) and a burst of bad normals cannot hide bad odometry.
    """
    loggers = node.__dict__.setdefault('_drop_loggers', {})
    key = what.split()[0]
    if key not in loggers:
        loggers[key] = node.get_logger().get_child(key)
    loggers[key].warn(f'{what} dropped: {exc}', throttle_duration_sec=2.0)


def result(ok, reason=''):
    """Return a SetParametersResult."""
    return SetParametersResult(successful=bool(ok), reason=str(reason))


_STOP = []


def _interrupt(signum, frame):
    # only set a flag: an exception raised here could surface inside an rclpy call
    _STOP.append(signum)


def run(node_class, args=None):
    """Run a node like ros2/demos demo_nodes_py: init, spin, clean shutdown on SIGINT/SIGTERM.

    rclpy's own signal handlers would shut the context down before the node can publish its
    last message (the controller's zero command), so SIGINT and SIGTERM only set a flag that
    ends the spin loop; the node's ``on_shutdown`` runs, then the context is shut down.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    node = None
    try:
        node = node_class()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # wake up regularly: a Python signal handler only runs between bytecodes, and a node
        # without timers would otherwise block in the middleware wait when its inputs stop
        while rclpy.ok() and not _STOP:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if hasattr(node, 'on_shutdown'):
                node.on_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
