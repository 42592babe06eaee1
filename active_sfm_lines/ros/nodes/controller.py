"""controller node: eigenvalue-regulation command for an omnidirectional base.

Subscribes ``lines/normals``, ``lines/estimates`` and ``odom``; at ``control_rate`` publishes
``cmd_vel`` (geometry_msgs/Twist, or TwistStamped if ``stamped``) and ``active_sfm/status``.
The law, the limits and the timeouts are in :class:`active_sfm_lines.controller.Controller`;
see docs/nodes.md. Publishes a zero command on shutdown.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from .common import (declare, declare_extrinsic, OUT_QOS, result, run, SENSOR_QOS,
                     warn_dropped)
from .. import msgs
from ...core.supervisor import Controller

RANGES = {'k1': (1e-6, 1e3), 'k2': (1e-6, 1e3), 'speed_max': (1e-3, 5.0),
          'accel_max': (1e-3, 20.0), 'wz_max': (1e-3, 5.0), 'wz_accel_max': (1e-3, 50.0),
          'start_speed': (1e-3, 5.0), 'input_timeout': (1e-3, 10.0),
          'max_duration': (0.1, 1e6)}
DESCRIPTIONS = {
    'k1': 'eigenvalue regulation gain k1 of eq. (control_law)',
    'k2': 'null-space gain k2 of eq. (control_law)',
    'speed_max': 'bound on the base speed |(vx, vy)| (m/s)',
    'accel_max': 'bound on the base acceleration |d(vx, vy)/dt| (m/s^2)',
    'wz_max': 'bound on |wz| (rad/s)',
    'wz_accel_max': 'bound on |d wz/dt| (rad/s^2)',
    'start_speed': 'speed (m/s) reached along the most informative direction before the law '
                   'takes over (the law is singular at rest)',
    'input_timeout': 'inputs older than this (s) are stale: zero command',
    'max_duration': 'zero command after this long (s) since the motion started',
}
DEFAULTS = {'k1': 1.0, 'k2': 1.0, 'speed_max': 0.5, 'accel_max': 1.0, 'wz_max': 0.5,
            'wz_accel_max': 2.0, 'start_speed': 0.2, 'input_timeout': 0.25,
            'max_duration': 60.0}


class ControllerNode(Node):

    def __init__(self, **kwargs):
        """Create the node; ``kwargs`` go to rclpy.node.Node (e.g. parameter_overrides)."""
        super().__init__('controller', **kwargs)
        ext = declare_extrinsic(self)
        kw = {k: declare(self, k, DEFAULTS[k], DESCRIPTIONS[k], *RANGES[k]) for k in RANGES}
        kw['sigma_des'] = declare(self, 'sigma_des', [0.1, 0.2],
                                  'target eigenvalues [sigma_1^2, sigma_2^2] of Omega Omega^T '
                                  '(positive, ascending)', array=True)
        kw['variant'] = declare(self, 'variant', 'bounded',
                                "law variant: 'bounded' (damped null space) or 'paper'")
        kw['stop_on_convergence'] = declare(
            self, 'stop_on_convergence', False,
            'publish zero once every line estimate is steady (see docs/nodes.md)')
        rate = declare(self, 'control_rate', 50.0, 'control frequency (Hz)', 1.0, 1000.0,
                       read_only=True)
        self.stamped = declare(self, 'stamped', False,
                               'publish cmd_vel as TwistStamped instead of Twist',
                               read_only=True)
        self.base_frame = declare(self, 'base_frame', 'base_link',
                                  'frame_id of a stamped cmd_vel and required child_frame_id '
                                  'of odom (empty: any)', read_only=True)
        self.camera_frame = declare(self, 'camera_frame', 'camera_optical_frame',
                                    'required frame_id of normals and estimates (empty: any)',
                                    read_only=True)
        kw['sigma_des'] = list(kw['sigma_des'])
        self.core = Controller(ext, **kw)
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_cmd = self.create_publisher(TwistStamped if self.stamped else Twist,
                                             'cmd_vel', OUT_QOS)
        self.pub_status = self.create_publisher(DiagnosticArray, 'active_sfm/status', OUT_QOS)
        self.create_subscription(PointCloud2, 'lines/normals', self._on_normals, SENSOR_QOS)
        self.create_subscription(PointCloud2, 'lines/estimates', self._on_estimates, OUT_QOS)
        self.create_subscription(Odometry, 'odom', self._on_odom, SENSOR_QOS)
        self.last_stamp = None
        self.period = 1.0 / rate
        self.timer = self.create_timer(self.period, self._on_timer)
        self.get_logger().info(f'controller ready at {rate:g} Hz')

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_set(self, params):
        kw = {}
        for prm in params:
            if prm.name in RANGES:
                kw[prm.name] = float(prm.value)
            elif prm.name == 'sigma_des':
                kw['sigma_des'] = list(prm.value)
            elif prm.name in ('variant', 'stop_on_convergence'):
                kw[prm.name] = prm.value
        try:
            self.core.set_params(**kw)
        except ValueError as exc:
            return result(False, str(exc))
        if kw:
            self.get_logger().info(f'parameters changed: {kw}')
        return result(True)

    def _drop(self, what, exc):
        warn_dropped(self, what, exc)

    def _check_frame(self, msg):
        if self.camera_frame and msg.header.frame_id != self.camera_frame:
            raise ValueError(f"frame_id '{msg.header.frame_id}' is not '{self.camera_frame}'")

    def _on_normals(self, msg):
        try:
            self._check_frame(msg)
            ids, h = msgs.cloud_to_normals(msg)
            self.core.set_normals(self._now(), ids, h)
            self.last_stamp = msg.header.stamp
        except ValueError as exc:
            self._drop('normals', exc)

    def _on_estimates(self, msg):
        try:
            self._check_frame(msg)
            ids, d, _, l = msgs.cloud_to_estimates(msg)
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
            self.core.set_odom(self._now())
        except ValueError as exc:
            self._drop('odometry', exc)

    def publish(self, u):
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=self.base_frame)
        self.pub_cmd.publish(msgs.twist_msg(u, self.stamped, header))

    def _on_timer(self):
        try:
            out = self.core.step(self._now())
        except ValueError as exc:
            self._drop('control step (zero command)', exc)
            out = {'u': np.zeros(3), 'state': 'waiting', 'reason': str(exc)}
            self.core.stop('waiting')
        self.publish(out['u'])
        stamp = self.last_stamp if self.last_stamp is not None else \
            self.get_clock().now().to_msg()
        vals = {'state': out['state'], 'reason': out['reason'],
                'cmd': np.asarray(out['u']).tolist()}
        if 'sigma2' in out:
            vals['sigma2'] = np.asarray(out['sigma2']).tolist()
        lvl = DiagnosticStatus.OK if out['state'] != 'waiting' else DiagnosticStatus.WARN
        self.pub_status.publish(msgs.status_array(
            Header(stamp=stamp, frame_id=self.base_frame), 'controller', 'active_sfm_lines', [],
            level=lvl, message=out['state'], values=vals))

    def on_shutdown(self):
        """Publish a zero command before the node goes away."""
        try:
            self.publish(np.zeros(3))
            # the process exits right after: wait (bounded) until subscribers acknowledged it
            self.pub_cmd.wait_for_all_acked(Duration(seconds=0.5))
        except Exception:   # noqa: B902  the context may already be gone
            pass


def main(args=None):
    run(ControllerNode, args)


if __name__ == '__main__':
    main()
