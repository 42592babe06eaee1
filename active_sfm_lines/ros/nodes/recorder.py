"""The recorder node: subscribes topics with generic types and hands raw CDR to a bag writer.

Used by ``active-sfm-lines record`` and ``demo --record`` (:mod:`active_sfm_lines.bags.record`),
which own the bag; this node only subscribes and forwards ``(topic, log time, bytes)``.
"""

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ..msgtypes import message_class


def _sub_qos(infos, depth):
    """Subscription QoS matching the publishers: reliable only if every publisher is."""
    reliable = bool(infos) and all(
        i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    return QoSProfile(depth=depth,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=DurabilityPolicy.VOLATILE)


class BagRecorder(Node):
    """Record topics into an open :class:`BagWriter`, messages kept serialized (raw CDR).

    :param writer: an open BagWriter (the caller closes it, which finishes the bag).
    :param topics: ``{name: 'pkg/msg/Type' or None}`` or a list of names; a topic without a
        type is subscribed once a publisher shows up in the graph (its type taken from there).
    :param depth: subscription queue depth.
    :param reliable: QoS reliability for topics with a given type: True (default, matches
        reliable publishers), False (best effort, matches any), None (as the publishers
        already in the graph, best effort if none).
    Log times are the node clock at reception (use_sim_time makes them bag/sim time).

    A writer with a ``flush_period`` (crash-safe recording) is flushed by a steady-clock
    timer too, so messages do not wait in memory when the topics fall silent.
    """

    def __init__(self, writer, topics, node_name='bag_recorder', depth=100, reliable=True,
                 **kwargs):
        """Create the node and subscribe what can be subscribed."""
        super().__init__(node_name, **kwargs)
        self.writer = writer
        if not isinstance(topics, dict):
            topics = {t: None for t in topics}
        self.depth = int(depth)
        self.reliable = reliable
        self.pending = {}
        self.types = {}
        self.counts = {}
        self._subs = []
        for name, msgtype in topics.items():
            full = self.resolve_topic_name(name)
            if msgtype:
                self._subscribe(full, msgtype, given=True)
            else:
                self.pending[full] = None
        if self.pending:
            self._discover()
            self.create_timer(0.2, self._discover)
        period = getattr(writer, 'flush_period', None)
        if period is not None:
            # steady clock: with use_sim_time and no /clock a ROS-time timer never fires
            self.create_timer(min(0.1, period / 2), writer.flush_due,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _discover(self):
        if not self.pending:
            return
        graph = dict(self.get_topic_names_and_types())
        for name in list(self.pending):
            types = graph.get(name)
            if not types:
                continue
            if len(types) > 1:
                self.get_logger().warn(f'topic {name} has several types {types}; recording '
                                       f'{types[0]}', throttle_duration_sec=5.0)
            del self.pending[name]
            self._subscribe(name, types[0], given=False)

    def _subscribe(self, name, msgtype, given):
        cls = message_class(msgtype)
        if given and self.reliable is not None:
            qos = QoSProfile(depth=self.depth, reliability=(
                ReliabilityPolicy.RELIABLE if self.reliable else ReliabilityPolicy.BEST_EFFORT))
        else:
            qos = _sub_qos(self.get_publishers_info_by_topic(name), self.depth)
        self.writer.add_topic(name, msgtype, qos=qos)
        self.types[name] = msgtype
        self.counts[name] = 0
        self._subs.append(self.create_subscription(
            cls, name, lambda data, n=name: self._on_msg(n, data), qos, raw=True))
        self.get_logger().debug(f'recording {name} [{msgtype}]')

    def _on_msg(self, name, data):
        self.writer.write(name, self.get_clock().now().nanoseconds, data)
        self.counts[name] += 1
