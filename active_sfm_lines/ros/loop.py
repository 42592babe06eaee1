"""The simulated closed loop in one process: sim_base, estimator, controller and a recorder.

The nodes talk over DDS exactly as separate processes would (one executor, one context);
the recorder subscribes to what an evaluation needs and matches estimates with the ground
truth by stamp (the estimator copies the normals' stamp, sim_base publishes the truth with
the same stamp). Used by ``active-sfm-lines demo`` and the closed-loop tests.

Two clocks: ``clock='wall'`` spins for ``duration`` seconds of wall time (the real-time demo:
how many messages get through, and in which order, depends on the machine's load, so two
runs are never bit-identical); ``clock='sim'`` runs every node on simulated time stepped by
:class:`stepping.Stepper` (each step settled before the next), so a run gives the same
messages and the same numbers whatever the load (``demo --deterministic``, the tests).

``measurements='image'``: sim_base renders camera images instead of publishing normals and a
line_tracker node turns them into ``lines/normals`` (sim_base -> line_tracker -> estimator ->
controller -> sim_base). The tracker is initialised on the projected segment endpoints of
the initial pose (as the paper clicked them), so its id i is the simulated line i.
"""

from dataclasses import dataclass, field
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import PointCloud2

from .nodes.common import OUT_QOS, SENSOR_QOS
from .nodes.controller import ControllerNode
from .nodes.estimator import EstimatorNode
from .nodes.line_tracker import LineTrackerNode
from .nodes.sim_base import SimBaseNode
from . import msgs
from ..core import metrics
from ..guards import DeferredSignals
from .paths import config_file


@dataclass
class Record:
    """What the recorder saw; times are stamps relative to the first ground truth."""

    truth: dict = field(default_factory=dict)      # stamp -> (ids, d, l, h)
    est: dict = field(default_factory=dict)        # stamp -> (ids, d, l, h)
    cmd: list = field(default_factory=list)        # (receive time, vx, vy, wz)
    odom: list = field(default_factory=list)       # (stamp, x, y, yaw, vx, vy, wz)
    sigma2: list = field(default_factory=list)     # (stamp, s1, s2) from the controller
    states: list = field(default_factory=list)     # (receive time, state)

    def errors(self):
        """Per-id error series: {id: (t (T,), err (T,))}, t relative to the first truth."""
        stamps = sorted(set(self.truth) & set(self.est))
        t0 = min(self.truth) if self.truth else 0.0
        out = {}
        for s in stamps:
            ids = self.est[s][0]
            errs = metrics.truth_errors(self.truth, s, *self.est[s])
            for i, e in zip(ids.tolist(), errs.tolist()):
                if np.isfinite(e):
                    out.setdefault(int(i), ([], []))
                    out[int(i)][0].append(s - t0)
                    out[int(i)][1].append(e)
        return {i: (np.array(t), np.array(e)) for i, (t, e) in out.items()}


class Recorder(Node):
    """Subscribes ground_truth/lines, lines/estimates, cmd_vel, odom and the status."""

    def __init__(self, **kwargs):
        """Create the recorder node."""
        super().__init__('recorder', **kwargs)
        self.rec = Record()
        self.create_subscription(PointCloud2, 'ground_truth/lines', self._truth, OUT_QOS)
        self.create_subscription(PointCloud2, 'lines/estimates', self._est, OUT_QOS)
        self.create_subscription(Twist, 'cmd_vel', self._cmd, SENSOR_QOS)
        self.create_subscription(Odometry, 'odom', self._odom, SENSOR_QOS)
        self.create_subscription(DiagnosticArray, 'active_sfm/status', self._status, OUT_QOS)

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _truth(self, m):
        ids, d, h, l = msgs.cloud_to_estimates(m)
        self.rec.truth[msgs.stamp_to_sec(m.header.stamp)] = (ids, d, l, h)

    def _est(self, m):
        ids, d, h, l = msgs.cloud_to_estimates(m)
        self.rec.est[msgs.stamp_to_sec(m.header.stamp)] = (ids, d, l, h)

    def _cmd(self, m):
        self.rec.cmd.append((self._now(), m.linear.x, m.linear.y, m.angular.z))

    def _odom(self, m):
        p, o, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        yaw = 2 * np.arctan2(o.z, o.w)
        self.rec.odom.append((msgs.stamp_to_sec(m.header.stamp), p.x, p.y, yaw,
                              tw.linear.x, tw.linear.y, tw.angular.z))

    def _status(self, m):
        if not m.status or m.status[0].name != 'controller':
            return
        vals = {kv.key: kv.value for kv in m.status[0].values}
        self.rec.states.append((self._now(), vals.get('state', '')))
        if 'sigma2' in vals:
            s = [float(x) for x in vals['sigma2'].strip('[]').split(',')]
            self.rec.sigma2.append((msgs.stamp_to_sec(m.header.stamp), *s))


def _overrides(d):
    return [Parameter(k, value=v) for k, v in (d or {}).items()]


def run_loop(duration=10.0, sim=None, estimator=None, controller=None, use_config=True,
             extra_nodes=(), on_spin=None, measurements='normals', tracker=None, clock='wall',
             max_step=0.05, isolated=None):
    """Run the closed loop for ``duration`` seconds; return the Record.

    ``clock``: 'wall' (``duration`` s of wall time, real-time timers) or 'sim' (``duration``
    s of simulated time, every node with use_sim_time, /clock stepped from timer to timer,
    at most ``max_step`` s at a time, by :class:`.stepping.Stepper`; deterministic).
    ``isolated`` (default: with clock 'sim'): the nodes discover no other process
    (:func:`.stepping.isolated_context`), so nothing outside can disturb the run.

    ``sim``, ``estimator``, ``controller``, ``tracker``: parameter overrides (dicts) on top
    of the YAML files in config/ (unless ``use_config`` is false). ``measurements``:
    'normals' (sim_base publishes them) or 'image' (sim_base renders images, a line_tracker
    node tracks them). ``extra_nodes``: callables
    ``f(context) -> Node`` added to the executor. ``on_spin(t, nodes)`` is called after
    every spin_once (clock 'sim': every step) with the elapsed time.
    """
    if measurements not in ('normals', 'image'):
        raise ValueError(f"measurements must be 'normals' or 'image', got {measurements!r}")
    if clock not in ('wall', 'sim'):
        raise ValueError(f"clock must be 'wall' or 'sim', got {clock!r}")
    image = measurements == 'image'
    if image:
        sim = dict(sim or {}, measurements='image')
    args = ['--ros-args']
    if use_config:
        for n in ('sim_base', 'estimator', 'controller') + (('line_tracker',) if image else ()):
            args += ['--params-file', config_file(n)]
    # no rclpy signal handlers: they would shut the context down on Ctrl-C and leave the
    # loop spinning on a dead context; Ctrl-C is checked between two spins instead
    if isolated is None:
        isolated = clock == 'sim'
    if isolated:
        from .stepping import isolated_context
        ctx = isolated_context(args, signal_handler_options=SignalHandlerOptions.NO)
    else:
        ctx = rclpy.Context()
        rclpy.init(args=args, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    executor = SingleThreadedExecutor(context=ctx)
    try:
        rec = Recorder(context=ctx)
        nodes = [rec,
                 SimBaseNode(context=ctx, parameter_overrides=_overrides(sim)),
                 EstimatorNode(context=ctx, parameter_overrides=_overrides(estimator)),
                 ControllerNode(context=ctx, parameter_overrides=_overrides(controller))]
        if image:
            sim_node = nodes[1]
            ends = sim_node.world.image_endpoints(sim_node.camera)
            trk = dict({'endpoints': [float(v) for v in ends.ravel()],
                        'n_lines': len(ends)}, **(tracker or {}))
            nodes.append(LineTrackerNode(context=ctx, parameter_overrides=_overrides(trk)))
        nodes += [f(ctx) for f in extra_nodes]
        if clock == 'sim':
            from .stepping import Stepper
            executor.shutdown()
            stepper = Stepper(ctx, nodes, max_step=max_step)
            executor = stepper.executor
            with DeferredSignals() as sig:   # KeyboardInterrupt between steps
                def on_step(t):
                    sig.check()
                    if on_spin is not None:
                        on_spin(t, nodes)
                stepper.run(duration, on_step)
            nodes[3].on_shutdown()
            stepper.settle()
            stepper.clock_node.destroy_node()
            return rec.rec
        for n in nodes:
            executor.add_node(n)
        t_start = time.monotonic()
        with DeferredSignals() as sig:   # KeyboardInterrupt between spins, not in a callback
            while time.monotonic() - t_start < duration:
                executor.spin_once(timeout_sec=0.01)
                sig.check()
                if on_spin is not None:
                    on_spin(time.monotonic() - t_start, nodes)
        nodes[3].on_shutdown()
        return rec.rec
    finally:
        executor.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


__all__ = ['run_loop', 'Record', 'Recorder', 'config_file']
