"""Node status on ``/diagnostics`` and the rate limit of the per-line detail topic.

Every node publishes one diagnostic_msgs/DiagnosticStatus about itself on ``/diagnostics``
(absolute: one topic per ROS graph, as diagnostic_updater does) about once a second, named
``'<node name>: <task>'`` the way diagnostic_updater names its tasks, so that a
diagnostic_aggregator analyzer can group the four nodes, with ``hardware_id`` set (the
node's fully qualified name, which tells two robots in two namespaces apart). The stamp is
the node clock (ROS time: simulated time under ``use_sim_time``), the period is a node
timer on that clock.

The per-line detail (``active_sfm/status``) is published at most every
:data:`DETAIL_MIN_PERIOD` of message stamps (:class:`StampThrottle`).
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from std_msgs.msg import Header

from . import msgs

#: topic of the node summaries (diagnostic_updater's)
TOPIC = '/diagnostics'
#: period (s) of the summaries (diagnostic_updater's default)
PERIOD = 1.0
#: the detail topic ``active_sfm/status`` at most 10 Hz, judged by message stamps
DETAIL_MIN_PERIOD = 0.1

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


class NodeDiagnostics:
    """Publish ``report()`` of ``node`` on /diagnostics every ``period`` (node clock).

    ``report`` returns ``(level, message, values)``: a DiagnosticStatus level, a short
    message and a dict of values (formatted by :func:`msgs.diagnostic_status`). An exception
    in ``report`` becomes an ERROR status naming it; the node goes on.
    """

    def __init__(self, node, task, report, qos, period=PERIOD):
        """Create the publisher and the timer on ``node``."""
        self.node = node
        self.name = f'{node.get_name()}: {task}'
        self.hardware_id = node.get_fully_qualified_name()
        self.report = report
        self.pub = node.create_publisher(DiagnosticArray, TOPIC, qos)
        self.timer = node.create_timer(period, self.publish)

    def status(self):
        """Return the node's DiagnosticStatus now."""
        try:
            level, message, values = self.report()
            return msgs.diagnostic_status(self.name, level, message, values, self.hardware_id)
        except Exception as exc:  # noqa: B902 - a status must not take the node down
            return msgs.diagnostic_status(self.name, ERROR, f'status failed: {exc!r}', {},
                                          self.hardware_id)

    def publish(self):
        """Publish one DiagnosticArray with the node's status, stamped with the node clock."""
        header = Header(stamp=self.node.get_clock().now().to_msg())
        self.pub.publish(DiagnosticArray(header=header, status=[self.status()]))


def stamp_ns(stamp):
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class StampThrottle:
    """Let a message through when its stamp is ``period`` or more after the last one.

    Judged in integer nanoseconds of the stamps, so the rate bound holds exactly whatever
    the clock (wall, simulated, a bag's). A stamp earlier than the last one let through
    (the clock went back: a bag restarted, simulated time reset) starts over.
    """

    def __init__(self, period=DETAIL_MIN_PERIOD):
        """``period``: the shortest stamp interval let through (s)."""
        self.period = float(period)
        self.last = None

    def due(self, stamp, period=None):
        """Return True (and remember ``stamp``) if a message stamped ``stamp`` may go out.

        ``period``: this call's interval (s), at least the throttle's own ``period``.
        """
        p = self.period if period is None else max(self.period, float(period))
        t = stamp_ns(stamp)
        if self.last is not None and 0 <= t - self.last < round(p * 1e9):
            return False
        self.last = t
        return True
