"""Deterministic simulated time for nodes in one process: /clock stepped, every step settled.

:class:`Stepper` drives the nodes of one rclpy context on simulated time (``use_sim_time``,
set on every node it is given) with one executor:

1. it publishes ``/clock`` at the next time: the earliest due time of any node timer, at
   most ``max_step`` after the current time (so the timers fire at their exact periods of
   simulated time: 50 Hz odometry every 20 ms, 30 Hz normals every 33.3 ms);
2. it spins until the step is *settled*: every node's clock shows the new time, no timer is
   due, and every message published in the process has been handled by every matching
   subscription of the process (publications and takes are counted; before each wait of
   the executor, every subscription that still has a message coming is ready, so the set of
   callbacks of a wait never depends on how fast DDS delivered).

Nothing depends on wall time: a loaded machine makes a run slower, never different. With
Fast DDS's delivery inside one process, runs are bit-identical (``demo --deterministic``,
test/test_demo.py). A step that does not settle within ``timeout`` seconds of wall time
(a message lost, a callback that never returns) raises RuntimeError naming what is missing.

:func:`isolated_context`: a context whose nodes talk to each other only (DDS discovery off,
``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` for that context): no other process on the machine,
whatever its ROS_DOMAIN_ID, can publish into a stepped run (a second /clock, another
sim_base) or see it.
"""

import os
import time

from builtin_interfaces.msg import Time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

NS = 1_000_000_000


def isolated_context(args=None, **init_kw):
    """Return an initialised rclpy Context whose participant discovers no other process.

    rcl reads ``ROS_AUTOMATIC_DISCOVERY_RANGE`` when a context is initialised; it is set to
    OFF for this one only (the environment is restored at once). Nodes of the context still
    talk to each other (one DDS participant, delivery inside the process). ``init_kw`` go
    to rclpy.init (e.g. signal_handler_options).
    """
    key = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
    old = os.environ.get(key)
    os.environ[key] = 'OFF'
    try:
        ctx = rclpy.Context()
        rclpy.init(args=args, context=ctx, **init_kw)
    finally:
        if old is None:
            del os.environ[key]
        else:
            os.environ[key] = old
    return ctx


def time_msg(ns):
    """Return builtin_interfaces/Time of ``ns`` nanoseconds."""
    return Time(sec=int(ns // NS), nanosec=int(ns % NS))


class CountingExecutor(SingleThreadedExecutor):
    """A SingleThreadedExecutor that counts what it executed (per subscription, in total)."""

    def __init__(self, context):
        """Create the executor on ``context``."""
        super().__init__(context=context)
        self.work = 0
        self.taken = {}

    def _take_subscription(self, sub):
        out = super()._take_subscription(sub)
        if out is not None:
            self.work += 1
            self.taken[sub] = self.taken.get(sub, 0) + 1
        return out

    def _take_timer(self, tmr):
        out = super()._take_timer(tmr)
        self.work += out is not None
        return out

    def _take_service(self, srv):
        out = super()._take_service(srv)
        self.work += out is not None
        return out

    def _take_client(self, client):
        out = super()._take_client(client)
        self.work += out is not None
        return out


def _delivers(pub_qos, sub_qos):
    """Return True if a ``pub_qos`` publisher delivers to a ``sub_qos`` subscription."""
    if (pub_qos.reliability == ReliabilityPolicy.BEST_EFFORT
            and sub_qos.reliability == ReliabilityPolicy.RELIABLE):
        return False
    return not (pub_qos.durability == DurabilityPolicy.VOLATILE
                and sub_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL)


class Stepper:
    """Step simulated time for ``nodes`` (one context) and settle every step (module doc)."""

    def __init__(self, context, nodes, t0=100.0, max_step=0.05, timeout=60.0):
        """Set ``use_sim_time`` on the nodes, add them to one executor, start at ``t0`` s."""
        if not t0 > 0:
            raise ValueError(f't0 must be > 0 (0 is "no clock yet"), got {t0}')
        self.context = context
        self.clock_node = Node('sim_clock', context=context)
        self.pub_clock = self.clock_node.create_publisher(Clock, '/clock',
                                                          QoSProfile(depth=10))
        self.nodes = list(nodes)
        self.max_step_ns = int(round(max_step * NS))
        self.timeout = float(timeout)
        self.executor = CountingExecutor(context)
        self.published = {}            # publisher -> count
        self._feeds = {}               # subscription -> the publishers that deliver to it
        self._entities = None
        self.now_ns = None
        for n in self.nodes:
            if not n.get_parameter('use_sim_time').value:
                n.set_parameters([Parameter('use_sim_time', value=True)])
            self.executor.add_node(n)
        self.executor.add_node(self.clock_node)
        # take what was queued before (e.g. at construction), then count from here on
        for _ in range(10000):
            work = self.executor.work
            self.executor.spin_once(timeout_sec=0)
            if self.executor.work == work:
                break
        self.executor.taken.clear()
        self._instrument()
        self.t0_ns = int(round(t0 * NS))
        self.steps = 0
        self.set_time(self.t0_ns)

    # -- bookkeeping ------------------------------------------------------------------------
    def _all_nodes(self):
        return self.nodes + [self.clock_node]

    def _instrument(self):
        """Count the publications of every publisher; map subscriptions to their publishers.

        Cheap when nothing changed; publishers and subscriptions created later are taken in.
        """
        nodes = self._all_nodes()
        key = tuple((len(list(n.publishers)), len(list(n.subscriptions))) for n in nodes)
        if key == self._entities:
            return
        self._entities = key
        pubs = [p for n in nodes for p in n.publishers]
        for pub in pubs:
            if pub in self.published:
                continue
            self.published[pub] = 0
            orig = pub.publish

            def publish(msg, _orig=orig, _pub=pub):
                _orig(msg)
                self.published[_pub] += 1
            pub.publish = publish
        self._feeds = {}
        for n in nodes:
            for sub in n.subscriptions:
                feeds = [p for p in pubs if p.topic_name == sub.topic_name
                         and _delivers(p.qos_profile, sub.qos_profile)]
                if feeds:
                    self._feeds[sub] = feeds
                    # what was published before this subscription existed never reaches it
                    self.executor.taken.setdefault(
                        sub, sum(self.published[p] for p in feeds)
                        if self.now_ns is not None else 0)

    def pending(self):
        """{subscription: messages published to it in the process and not yet handled}."""
        taken, out = self.executor.taken, {}
        for sub, feeds in self._feeds.items():
            k = sum(self.published[p] for p in feeds) - taken.get(sub, 0)
            if k > 0:
                out[sub] = k
        return out

    def _ready(self, sub):
        """Return True if ``sub`` has a message to take (a wait set of its own, no take)."""
        with sub.handle, self.context.handle:
            ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, self.context.handle)
            ws.clear_entities()
            ws.add_subscription(sub.handle)
            ws.wait(0)
            return sub.handle.pointer in ws.get_ready_entities('subscription')

    def _due_ns(self):
        """Nanoseconds until the next timer of any node (None: no active timer)."""
        due = []
        for n in self.nodes:
            for tm in n.timers:
                if not tm.is_canceled():
                    due.append(tm.time_until_next_call())
        return min(due) if due else None

    def _clocks_at(self, ns):
        return all(n.get_clock().now().nanoseconds == ns for n in self.nodes)

    # -- stepping ---------------------------------------------------------------------------
    def settle(self):
        """Spin until every clock is at the current time, no timer is due, nothing pending."""
        deadline = time.monotonic() + self.timeout
        while True:
            self._instrument()
            pend = self.pending()
            for sub in pend:                 # the whole step's messages are there to take
                while not self._ready(sub):
                    if time.monotonic() > deadline:
                        raise RuntimeError(f'step to {self.now_ns / NS:.3f} s: a message to '
                                           f'{sub.topic_name} never arrived')
                    time.sleep(1e-4)
            work = self.executor.work
            self.executor.spin_once(timeout_sec=0)
            if self.executor.work == work:
                due = self._due_ns()
                if not pend and (due is None or due > 0) and self._clocks_at(self.now_ns):
                    return
            if time.monotonic() > deadline:
                raise RuntimeError(f'step to {self.now_ns / NS:.3f} s did not settle within '
                                   f'{self.timeout:g} s: pending '
                                   f'{({s.topic_name: k for s, k in pend.items()})}, '
                                   f'next timer in {self._due_ns()} ns')

    def set_time(self, ns):
        """Publish /clock = ``ns`` (nanoseconds) and settle."""
        self.now_ns = int(ns)
        self.pub_clock.publish(Clock(clock=time_msg(self.now_ns)))
        self.settle()
        self.steps += 1

    def step(self, end_ns=None):
        """Advance to the next timer (at most ``max_step``, not past ``end_ns``); time (s)."""
        due = self._due_ns()
        dt = self.max_step_ns if due is None else max(1, min(due, self.max_step_ns))
        ns = self.now_ns + dt
        self.set_time(ns if end_ns is None else min(ns, end_ns))
        return self.now_ns / NS

    @property
    def elapsed(self):
        """Simulated seconds since ``t0``."""
        return (self.now_ns - self.t0_ns) / NS

    def run(self, duration, on_step=None):
        """Step ``duration`` simulated seconds on; ``on_step(elapsed)`` after every step."""
        end = self.now_ns + int(round(duration * NS))
        while self.now_ns < end:
            self.step(end)
            if on_step is not None:
                on_step(self.elapsed)

    def spin_until(self, done, timeout=10.0):
        """Spin without moving the clock until ``done()`` (e.g. a service response)."""
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                raise RuntimeError(f'spin_until: not done within {timeout:g} s')
            self.executor.spin_once(timeout_sec=0.01)
        self.settle()

    def shutdown(self):
        """Shut the executor down and destroy the clock node (not the nodes)."""
        self.executor.shutdown()
        self.clock_node.destroy_node()
