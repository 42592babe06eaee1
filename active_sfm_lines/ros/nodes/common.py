"""Helpers shared by the nodes: parameter declaration, extrinsic parameters, QoS, main()."""

import signal
import sys

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
import rclpy
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ... import params as schema
from ...core.extrinsic import Extrinsic
from ...params.generate import constraint

#: Subscriptions to measurements: best effort, so they match reliable and best-effort
#: publishers alike (sensor-data QoS).
SENSOR_QOS = qos_profile_sensor_data
#: Line normals: best effort like SENSOR_QOS, with a deeper queue for high input rates.
NORMALS_QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=HistoryPolicy.KEEP_LAST)
#: Publications: reliable, depth 10.
OUT_QOS = QoSProfile(depth=10)

_TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'integer': ParameterType.PARAMETER_INTEGER,
          'double': ParameterType.PARAMETER_DOUBLE, 'string': ParameterType.PARAMETER_STRING,
          'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY}


def descriptor(p):
    """Build the ParameterDescriptor of a :class:`params.Param` (type, description, range...).

    Choices and array lengths, which a descriptor cannot enforce, are stated in
    ``additional_constraints`` (``ros2 param describe`` shows them) and checked by
    :func:`params.check_value`; an integer with choices (``redetect_tiles``) also gets its
    range (ROS integer parameters have ranges, not choices), which contains the choices.
    """
    d = ParameterDescriptor(description=p.description, read_only=p.read_only,
                            type=_TYPES[p.kind])
    if p.lo is not None:
        if p.kind == 'integer':
            d.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(p.lo),
                                                         to_value=float(p.hi), step=0.0)]
    if (p.lo is None or p.choices) and constraint(p):
        d.additional_constraints = constraint(p)
    return d


def parameter_overrides(node):
    """{name: rclpy Parameter} the node was started with: params files, -p, constructor.

    rclpy merges them in ``Node.__init__`` (files in order, then ``-p``, then the
    ``parameter_overrides`` argument) and keeps them, declared or not, in the node's
    ``_parameter_overrides``; Jazzy has no public accessor for them.
    """
    return dict(getattr(node, '_parameter_overrides', None) or {})


def _declare(node, p, value):
    d = descriptor(p)
    if p.kind == 'double_array' and not value:
        # rclpy infers a byte array from [] (and declaring by type leaves it unset, which
        # empties every GetParameters answer that names it): declare by type, writable, set
        # a typed empty double array, then apply the final (read-only) descriptor
        d.read_only = False
        node.declare_parameter(p.name, Parameter.Type.DOUBLE_ARRAY, d, ignore_override=True)
        r = node.set_parameters([Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [])])[0]
        if not r.successful:
            raise ValueError(f'parameter {p.name}: {r.reason}')
        if p.read_only:
            node.set_descriptor(p.name, descriptor(p))
        return []
    v = node.declare_parameter(p.name, value, d, ignore_override=True).value
    return [float(x) for x in v] if p.kind == 'double_array' else v


def _ints_as_doubles(node, params):
    """Pre-set callback: an integer for a double parameter (``ros2 param set ... 500``)."""
    out = []
    for prm in params:
        if node.has_parameter(prm.name):
            t = node.describe_parameter(prm.name).type
            if (t == ParameterType.PARAMETER_DOUBLE
                    and prm.type_ == Parameter.Type.INTEGER):
                prm = Parameter(prm.name, Parameter.Type.DOUBLE, float(prm.value))
            elif (t == ParameterType.PARAMETER_DOUBLE_ARRAY
                  and prm.type_ == Parameter.Type.INTEGER_ARRAY):
                prm = Parameter(prm.name, Parameter.Type.DOUBLE_ARRAY,
                                [float(x) for x in prm.value])
        out.append(prm)
    return out


def unknown_parameters(node):
    """Names the node was given (files, -p, constructor) that it does not declare."""
    return sorted(n for n in parameter_overrides(node)
                  if not node.has_parameter(n) and not n.startswith('qos_overrides.'))


def declare_node(node, name):
    """Declare the whole schema of node ``name`` (:data:`params.NODES`); return {name: value}.

    Each value is the schema default, or the override the node was started with, checked by
    :func:`params.check_value` first: an integer for a double is taken as that double,
    anything else of the wrong type or out of range raises a one-line ValueError (no rclpy
    traceback). Every parameter has a value (an empty double array for ``endpoints``), so
    GetParameters over all names answers. Names given but not declared are logged as a
    warning with the closest declared name, and kept in ``node.unknown_parameters``.
    """
    given = parameter_overrides(node)
    out = {}
    for p in schema.schema_of(name):
        v = p.default
        if p.name in given:
            v = schema.check_value(p, given[p.name].value, name)
        out[p.name] = _declare(node, p, v)
    node.add_pre_set_parameters_callback(lambda params: _ints_as_doubles(node, params))
    node.unknown_parameters = unknown_parameters(node)
    for n in node.unknown_parameters:
        node.get_logger().warn(schema.unknown_message(name, n, ' (not declared, ignored)'))
    return out


def extrinsic(values):
    """Return the Extrinsic of declared ``camera_xyz``, ``camera_rpy`` values."""
    return Extrinsic.from_rpy(list(values['camera_xyz']), list(values['camera_rpy']))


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


def clock_seconds(node):
    """Return the node clock in seconds, or None while a simulated clock has not started.

    The reference of the future-stamp rule (:mod:`...core.timegate`): under
    ``use_sim_time`` before the first /clock message the ROS time is 0, which says nothing.
    """
    ns = node.get_clock().now().nanoseconds
    return ns * 1e-9 if ns > 0 else None


class TimeJumps:
    """Calls ``on_back(now)`` when the node clock jumps back (use_sim_time: /clock restarted).

    rclpy's jump callback on the node clock, for any backward jump of more than 1 ms; the
    handler decides with the gate's ``max_backward`` whether a reset is due (so that the
    parameter can change at run time). :meth:`log_reset` writes the one line of a reset.
    """

    def __init__(self, node, gate, on_back):
        """Register the callback on ``node``'s clock; ``gate``: its TimeGate."""
        self.node, self.gate, self.on_back = node, gate, on_back
        threshold = JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-10 ** 6),
                                  on_clock_change=False)
        self.handle = node.get_clock().create_jump_callback(threshold,
                                                            post_callback=self._jumped)

    def _jumped(self, jump):
        now = self.node.get_clock().now().nanoseconds * 1e-9
        self.on_back(now)

    def log_reset(self, what):
        """Log the gate's last reset, once: why, then ``what`` was done about it."""
        self.node.get_logger().warn(f'{self.gate.last_event}: {what} '
                                    f'(time reset {self.gate.resets})')


def result(ok, reason=''):
    """Return a SetParametersResult."""
    return SetParametersResult(successful=bool(ok), reason=str(reason))


_STOP = []


def _interrupt(signum, frame):
    # only set a flag: an exception raised here could surface inside an rclpy call
    _STOP.append(signum)


def _one_line(exc):
    return ' '.join(str(exc).split()) or type(exc).__name__


def run(node_class, args=None):
    """Run a node like ros2/demos demo_nodes_py: init, spin, clean shutdown on SIGINT/SIGTERM.

    rclpy's own signal handlers would shut the context down before the node can publish its
    last message (the controller's zero command), so SIGINT and SIGTERM only set a flag that
    ends the spin loop; the node's ``on_shutdown`` runs, then the context is shut down.

    A node that cannot start (a parameter of the wrong type or out of range, an unreadable
    params file) prints one line naming the problem and returns exit status 2, no traceback.
    """
    name = getattr(node_class, 'NODE_NAME', node_class.__name__)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:          # rcl's argument / params file errors (RCLError)
        print(f'{name}: cannot start: {_one_line(exc)}', file=sys.stderr)
        return 2
    node = None
    try:
        try:
            node = node_class()
        except (ValueError, ParameterException) as exc:
            print(f'{name}: cannot start: {_one_line(exc)}', file=sys.stderr)
            return 2
        signal.signal(signal.SIGINT, _interrupt)
        signal.signal(signal.SIGTERM, _interrupt)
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
    return 0
