"""controller node: eigenvalue-regulation command for an omnidirectional base.

Subscribes ``lines/normals``, ``lines/estimates`` and ``odom``; at ``control_rate`` publishes
``cmd_vel`` (geometry_msgs/Twist, or TwistStamped if ``stamped``), at most 10 Hz of it
``active_sfm/status``, and its summary on ``/diagnostics`` (1 Hz).
The law, the limits and the timeouts are in :class:`active_sfm_lines.controller.Controller`;
see docs/nodes.md. Publishes a zero command on shutdown.

A final state (``done`` after ``max_duration`` s of motion, ``converged``) is logged once and
stays in the status until the service ``~/restart`` (std_srvs/Trigger) or, for ``done``, a
``max_duration`` set above the motion time so far. Inputs stamped more than ``max_future``
ahead of the node clock are dropped (:mod:`...core.timegate`).
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from .common import (clock_seconds, declare_node, extrinsic, OUT_QOS, result, run, SENSOR_QOS,
                     TimeJumps, warn_dropped)
from .. import msgs
from ... import params as schema
from ...core.supervisor import Controller
from ...core.timegate import TimeGate
from ..diagnostics import NodeDiagnostics, OK, StampThrottle, WARN

#: parameters of the core that can be changed at run time
RUNTIME = tuple(p.name for p in schema.CONTROLLER_CORE if not p.read_only)


class ControllerNode(Node):

    NODE_NAME = 'controller'

    def __init__(self, **kwargs):
        """Create the node; ``kwargs`` go to rclpy.node.Node (e.g. parameter_overrides)."""
        super().__init__(self.NODE_NAME, **kwargs)
        v = declare_node(self, self.NODE_NAME)
        rate = v['control_rate']
        self.stamped, self.base_frame = v['stamped'], v['base_frame']
        self.camera_frame = v['camera_frame']
        self.core = Controller(extrinsic(v),
                               **{p.name: v[p.name] for p in schema.CONTROLLER_CORE})
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_cmd = self.create_publisher(TwistStamped if self.stamped else Twist,
                                             'cmd_vel', OUT_QOS)
        self.pub_status = self.create_publisher(DiagnosticArray, 'active_sfm/status', OUT_QOS)
        self.create_subscription(PointCloud2, 'lines/normals', self._on_normals, SENSOR_QOS)
        self.create_subscription(PointCloud2, 'lines/estimates', self._on_estimates, OUT_QOS)
        self.create_subscription(Odometry, 'odom', self._on_odom, SENSOR_QOS)
        self.period = 1.0 / rate
        self.timer = self.create_timer(self.period, self._on_timer)
        self.last_out, self.status_limit = None, StampThrottle()
        self.gate = TimeGate(('normals', 'estimates', 'odometry'), v['max_future'],
                             v['max_backward'])
        self.time_jumps = TimeJumps(self, self.gate, self._on_clock_back)
        self.create_service(Trigger, '~/restart', self._on_restart)
        self.diagnostics = NodeDiagnostics(self, 'control', self._diagnostics, OUT_QOS)
        self.get_logger().info(f'controller ready at {rate:g} Hz')

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_set(self, params):
        kw = {}
        for prm in params:
            if prm.name in RUNTIME:
                try:
                    kw[prm.name] = schema.check_value(schema.get('controller', prm.name),
                                                      prm.value, 'controller')
                except ValueError as exc:
                    return result(False, str(exc))
        gate = {p.name: float(p.value) for p in params
                if p.name in ('max_future', 'max_backward')}
        state = self.core.state
        try:
            self.gate.set_params(**gate)
            self.core.set_params(**kw)
        except ValueError as exc:
            return result(False, str(exc))
        if kw:
            self.get_logger().info(f'parameters changed: {kw}')
        if state == 'done' and self.core.state != 'done':
            self.get_logger().info(f'done left: max_duration {self.core.max_duration:g} s, '
                                   f'{self.core.motion_time:.2f} s of motion so far')
        return result(True)

    def _on_restart(self, request, response):
        left = self.core.restart()
        response.success = True
        response.message = f'restarted (was {left})'
        self.get_logger().info(response.message)
        return response

    def _on_clock_back(self, now):
        if self.gate.clock_jumped(now):
            self.gate.reset()
            self.time_jumps.log_reset('inputs received before it are stale')

    def _gate(self, stream, msg):
        """Apply the time rules to a message's stamp (FutureStamp: drop it)."""
        t = msgs.stamp_to_sec(msg.header.stamp)
        if self.gate.check(stream, t, clock_seconds(self)):
            self.gate.reset()
        self.gate.accepted(stream, t)

    def _drop(self, what, exc):
        warn_dropped(self, what, exc)

    def _check_frame(self, msg):
        if self.camera_frame and msg.header.frame_id != self.camera_frame:
            raise ValueError(f"frame_id '{msg.header.frame_id}' is not '{self.camera_frame}'")

    def _on_normals(self, msg):
        try:
            self._check_frame(msg)
            ids, h = msgs.cloud_to_normals(msg)
            self._gate('normals', msg)
            self.core.set_normals(self._now(), ids, h)
        except ValueError as exc:
            self._drop('normals', exc)

    def _on_estimates(self, msg):
        try:
            self._check_frame(msg)
            ids, d, _, l = msgs.cloud_to_estimates(msg)
            self._gate('estimates', msg)
            self.core.set_estimates(self._now(), msgs.stamp_to_sec(msg.header.stamp), ids,
                                    d / l[:, None])
        except ValueError as exc:
            self._drop('estimates', exc)

    def _on_odom(self, msg):
        try:
            if self.base_frame and msg.child_frame_id != self.base_frame:
                raise ValueError(f"child_frame_id '{msg.child_frame_id}' is not "
                                 f"'{self.base_frame}'")
            msgs.odom_twist(msg)        # validates
            self._gate('odometry', msg)
            self.core.set_odom(self._now())
        except ValueError as exc:
            self._drop('odometry', exc)

    def publish(self, u):
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self.base_frame)
        self.pub_cmd.publish(msgs.twist_msg(u, self.stamped, header))

    def _on_timer(self):
        before = self.core.state
        try:
            out = self.core.step(self._now())
        except ValueError as exc:
            self._drop('control step (zero command)', exc)
            out = {'u': np.zeros(3), 'state': 'waiting', 'reason': str(exc)}
            self.core.stop('waiting')
        self.publish(out['u'])
        self.last_out = out
        if out['state'] in ('done', 'converged') and before != out['state']:
            self.get_logger().info(
                f"{out['state']} ({out['reason']}): zero command until ~/restart"
                + (' or a larger max_duration' if out['state'] == 'done' else ''))
        # the status of the step, stamped with the step's time (node clock), at most 10 Hz
        stamp = self.get_clock().now().to_msg()
        if not self.status_limit.due(stamp):
            return
        vals = {'state': out['state'], 'reason': out['reason'],
                'cmd': np.asarray(out['u']).tolist(), 'motion_time': self.core.motion_time}
        if 'sigma2' in out:
            vals['sigma2'] = np.asarray(out['sigma2']).tolist()
        lvl = DiagnosticStatus.OK if out['state'] != 'waiting' else DiagnosticStatus.WARN
        self.pub_status.publish(msgs.status_array(
            Header(stamp=stamp, frame_id=self.base_frame), 'controller', 'active_sfm_lines', [],
            level=lvl, message=out['state'], values=vals))

    def _diagnostics(self):
        """Summary for /diagnostics: the control state; WARN while waiting for inputs."""
        if self.last_out is None:
            return WARN, 'no control step yet', {}
        out = self.last_out
        u = np.asarray(out['u'], float)
        values = {'state': out['state'], 'reason': out['reason'], 'cmd': u.tolist(),
                  'speed': float(np.hypot(u[0], u[1]))}
        msg = out['state'] + (f": {out['reason']}" if out['reason'] else '')
        return (WARN if out['state'] == 'waiting' else OK), msg, values

    def on_shutdown(self):
        """Publish a zero command before the node goes away."""
        try:
            self.publish(np.zeros(3))
            # the process exits right after: wait (bounded) until subscribers acknowledged it
            self.pub_cmd.wait_for_all_acked(Duration(seconds=0.5))
        except Exception:   # noqa: B902  the context may already be gone
            pass


def main(args=None):
    return run(ControllerNode, args)


if __name__ == '__main__':
    main()
