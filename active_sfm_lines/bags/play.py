"""Live replay: publish a bag's messages into the ROS graph with their original timing.

Like ``ros2 bag play --clock`` on a machine with rosbag2: every message is published, still
serialized (raw CDR, no conversion), at its recorded log time scaled by ``rate``, and
``/clock`` (rosgraph_msgs/Clock) carries the bag time, so nodes started with
``use_sim_time:=true`` run on the bag's timeline::

    active-sfm-lines play run1 --topics odom lines/normals --rate 1.0
    estimator --ros-args -p use_sim_time:=true --params-file config/estimator.yaml

Publishers are reliable, volatile, depth ``depth`` (they match reliable and best-effort
subscribers); ``/clock`` is published at ``clock_rate`` Hz and before each message.
"""

import signal
import time

from .bagio import BagReader, message_class

__all__ = ['BagPlayer', 'play']


class BagPlayer:
    """Publish the messages of a bag from a node of ``context`` (rclpy must be initialised).

    :param bag: bag path.
    :param topics: topic names to play (default: all but ``exclude``).
    :param exclude: topic names not to play.
    :param remap: ``{bag_topic: published name}``.
    :param rate: time scale (2.0 = twice as fast).
    :param clock: publish /clock; ``clock_rate`` Hz.
    :param delay: wall seconds to wait after creating the publishers (discovery).
    """

    def __init__(self, bag, topics=None, exclude=(), remap=None, rate=1.0, clock=True,
                 clock_rate=100.0, delay=0.0, depth=100, context=None, node_name='bag_player'):
        """Open the bag and create the node and its publishers."""
        from rclpy.node import Node
        from rclpy.qos import QoSProfile
        if not rate > 0:
            raise ValueError(f'rate must be > 0, got {rate}')
        if clock and not clock_rate > 0:
            raise ValueError(f'clock rate must be > 0, got {clock_rate}')
        if not delay >= 0:
            raise ValueError(f'delay must be >= 0, got {delay}')
        self.rate, self.clock, self.clock_period = float(rate), bool(clock), 1.0 / clock_rate
        self.delay = float(delay)
        self.reader = BagReader(bag, remap=remap)
        try:
            have = self.reader.topics()
            if topics is None:
                ex = {'/' + t.lstrip('/') for t in exclude}
                names = [n for n in have if '/' + n.lstrip('/') not in ex]
            else:
                self.reader.messages(list(topics), raw=True)    # BagTopicError if missing
                names = list(topics)
            keyed = {'/' + n.lstrip('/'): n for n in have}
            self.topics = {}
            for n in names:
                msgtype = have[keyed['/' + n.lstrip('/')]]
                if '|' in msgtype:
                    raise ValueError(f'topic {n} has several types in the bag ({msgtype})')
                self.topics[n] = msgtype
            self.node = Node(node_name, context=context)
            qos = QoSProfile(depth=int(depth))
            self.pubs = {n: self.node.create_publisher(message_class(t), n, qos)
                         for n, t in self.topics.items()}
            self.pub_clock = None
            if self.clock:
                from rosgraph_msgs.msg import Clock
                self.pub_clock = self.node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
        except BaseException:
            self.reader.close()
            raise
        self.counts = {n: 0 for n in self.topics}
        self.lateness = 0.0

    def _publish_clock(self, ns):
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock
        ns = int(ns)
        self.pub_clock.publish(Clock(clock=Time(sec=ns // 1_000_000_000,
                                                nanosec=ns % 1_000_000_000)))

    def run(self, stop=None):
        """Publish everything in real time (scaled); return ``{topic: count}``.

        ``stop``: optional ``threading.Event`` (or anything with ``is_set()``) to end early.
        """
        it = self.reader.messages(list(self.topics), raw=True)
        first = None
        if self.delay:
            time.sleep(self.delay)
        wall0 = None
        next_clock = None
        for topic, log_ns, data in it:
            if stop is not None and stop.is_set():
                break
            if first is None:
                first = log_ns
                wall0 = time.perf_counter()
                next_clock = 0.0
            due = (log_ns - first) * 1e-9 / self.rate          # wall seconds after wall0
            while True:
                now = time.perf_counter() - wall0
                if self.clock and next_clock <= min(now, due):
                    self._publish_clock(first + next_clock * self.rate * 1e9)
                    next_clock += self.clock_period
                    continue
                if now >= due:
                    break
                wake = due if not self.clock else min(due, next_clock)
                time.sleep(max(wake - now, 0.0))
                if stop is not None and stop.is_set():
                    return dict(self.counts)
            self.lateness = max(self.lateness, now - due)
            if self.clock:
                self._publish_clock(log_ns)
            self.pubs[topic].publish(bytes(data))
            self.counts[topic] += 1
        return dict(self.counts)

    def close(self):
        """Destroy the node and close the bag."""
        self.node.destroy_node()
        self.reader.close()


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f'signal {signum}')


def play(bag, args=None, **kw):
    """Play ``bag`` in its own rclpy context until done or SIGINT/SIGTERM; return the counts.

    ``kw`` go to :class:`BagPlayer`. Returns ``(counts, wall seconds, interrupted)``.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    ctx = rclpy.Context()
    rclpy.init(args=args, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    old = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    player = None
    interrupted = False
    t0 = time.perf_counter()
    try:
        player = BagPlayer(bag, context=ctx, **kw)
        try:
            counts = player.run()
        except KeyboardInterrupt:
            interrupted = True
            counts = dict(player.counts)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if player is not None:
            player.close()
        rclpy.try_shutdown(context=ctx)
    return counts, time.perf_counter() - t0, interrupted
