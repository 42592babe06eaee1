"""The player node: publishes a bag's messages, still serialized, with their original timing.

Like ``ros2 bag play --clock``: each message at its recorded log time scaled by ``rate``,
``/clock`` (rosgraph_msgs/Clock) carrying the bag time. ``active-sfm-lines play``
(:mod:`active_sfm_lines.bags.play`) opens the bag and runs this node.
"""

import time

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

from ..msgtypes import message_class


class BagPlayer(Node):
    """Publish the messages of an open bag reader (rclpy must be initialised).

    :param reader: an open :class:`~active_sfm_lines.bags.bagio.BagReader` (the caller closes
        it); anything with ``topics()`` and ``messages(names, raw=True)`` will do.
    :param topics: topic names to play (default: all but ``exclude``).
    :param exclude: topic names not to play.
    :param rate: time scale (2.0 = twice as fast).
    :param clock: publish /clock; ``clock_rate`` Hz.
    :param delay: wall seconds to wait after creating the publishers (discovery).
    """

    def __init__(self, reader, topics=None, exclude=(), rate=1.0, clock=True,
                 clock_rate=100.0, delay=0.0, depth=100, node_name='bag_player', **kwargs):
        """Check the options, then create the node and its publishers."""
        if not rate > 0:
            raise ValueError(f'rate must be > 0, got {rate}')
        if clock and not clock_rate > 0:
            raise ValueError(f'clock rate must be > 0, got {clock_rate}')
        if not delay >= 0:
            raise ValueError(f'delay must be >= 0, got {delay}')
        self.rate, self.clock, self.clock_period = float(rate), bool(clock), 1.0 / clock_rate
        self.delay = float(delay)
        self.reader = reader
        have = reader.topics()
        if topics is None:
            ex = {'/' + t.lstrip('/') for t in exclude}
            names = [n for n in have if '/' + n.lstrip('/') not in ex]
        else:
            reader.messages(list(topics), raw=True)    # BagTopicError if missing
            names = list(topics)
        keyed = {'/' + n.lstrip('/'): n for n in have}
        self.topics = {}
        for n in names:
            msgtype = have[keyed['/' + n.lstrip('/')]]
            if '|' in msgtype:
                raise ValueError(f'topic {n} has several types in the bag ({msgtype})')
            self.topics[n] = msgtype
        classes = {n: message_class(t) for n, t in self.topics.items()}
        super().__init__(node_name, **kwargs)
        qos = QoSProfile(depth=int(depth))
        self.pubs = {n: self.create_publisher(classes[n], n, qos) for n in self.topics}
        self.pub_clock = None
        if self.clock:
            self.pub_clock = self.create_publisher(Clock, '/clock', QoSProfile(depth=10))
        self.counts = {n: 0 for n in self.topics}
        self.lateness = 0.0

    def _publish_clock(self, ns):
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

    def run_stepped(self, stepper):
        """Publish everything on simulated time, deterministically; return ``{topic: count}``.

        ``stepper``: a :class:`~active_sfm_lines.ros.stepping.Stepper` that has this node
        (create it with ``clock=False``: the stepper publishes /clock). Before each message
        the clock is set to its log time, after it the stepper settles (every subscriber
        handled it), so the nodes see the bag exactly in its order whatever the load. A bag
        played twice sets the clock back at the start of the second play.
        """
        for topic, log_ns, data in self.reader.messages(list(self.topics), raw=True):
            if log_ns != stepper.now_ns:
                stepper.set_time(log_ns)
            self.pubs[topic].publish(bytes(data))
            self.counts[topic] += 1
            stepper.settle()
        return dict(self.counts)
