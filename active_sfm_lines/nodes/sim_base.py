"""sim_base node: a simulated 3-dof omnidirectional base with a camera in front of lines.

Subscribes ``cmd_vel`` (Twist, or TwistStamped if ``stamped``); publishes ``odom`` at
``odom_rate`` (twist in base_link with relative noise), ``lines/normals`` at ``normals_rate``
(camera optical frame, angular noise), ``ground_truth/lines`` (same stamps as the normals)
and ``lines/markers`` (true lines). The world is :class:`active_sfm_lines.sim_world.SimWorld`,
advanced to the node clock at every callback, so use_sim_time works.
"""

from geometry_msgs.msg import Quaternion, Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from .common import declare, declare_extrinsic, OUT_QOS, run, SENSOR_QOS, warn_dropped
from .. import msgs
from ..sim_world import SimWorld


class SimBaseNode(Node):

    def __init__(self, **kwargs):
        """Create the node; ``kwargs`` go to rclpy.node.Node (e.g. parameter_overrides)."""
        super().__init__('sim_base', **kwargs)
        ext = declare_extrinsic(self)
        ro = {'read_only': True}
        kw = {
            'n_lines': declare(self, 'n_lines', 3, 'number of board lines (1..3)', 1, 3, **ro),
            'distance': declare(self, 'distance', 1.5, 'distance (m) of the lines ahead',
                                0.2, 50.0, **ro),
            'lag': declare(self, 'lag', 0.1, 'first-order actuator time constant (s)',
                           0.0, 10.0, **ro),
            'start_delay': declare(self, 'start_delay', 0.0,
                                   'delay (s) between the first non-zero command and motion',
                                   0.0, 60.0, **ro),
            'odom_noise': declare(self, 'odom_noise', 0.02,
                                  'relative noise (std) on each odometry twist component',
                                  0.0, 1.0, **ro),
            'normal_noise': declare(self, 'normal_noise', 2e-4,
                                    'angular noise (std, rad) on the normals', 0.0, 0.1, **ro),
            'seed': declare(self, 'seed', 0, 'random seed', 0, 2 ** 31 - 1, **ro),
        }
        odom_rate = declare(self, 'odom_rate', 50.0, 'odometry rate (Hz)', 1.0, 1000.0, **ro)
        normals_rate = declare(self, 'normals_rate', 30.0, 'normals rate (Hz)', 1.0, 1000.0,
                               **ro)
        self.cmd_timeout = declare(self, 'cmd_timeout', 0.5,
                                   'stop the base when no cmd_vel came for this long (s)',
                                   0.01, 60.0)
        self.stamped = declare(self, 'stamped', False, 'cmd_vel is TwistStamped', **ro)
        self.odom_frame = declare(self, 'odom_frame', 'odom', 'odometry frame', **ro)
        self.base_frame = declare(self, 'base_frame', 'base_link', 'base frame', **ro)
        self.camera_frame = declare(self, 'camera_frame', 'camera_optical_frame',
                                    'camera optical frame', **ro)
        self.world = SimWorld(ext, **kw)
        self.t0 = None
        self.t_cmd = None
        self.create_subscription(TwistStamped if self.stamped else Twist, 'cmd_vel',
                                 self._on_cmd, SENSOR_QOS)
        self.pub_odom = self.create_publisher(Odometry, 'odom', OUT_QOS)
        self.pub_normals = self.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
        self.pub_truth = self.create_publisher(PointCloud2, 'ground_truth/lines', OUT_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'lines/markers', OUT_QOS)
        self.create_timer(1.0 / odom_rate, self._on_odom_timer)
        self.create_timer(1.0 / normals_rate, self._on_normals_timer)
        self.n_normals = 0
        self.get_logger().info(f'sim_base ready: {kw["n_lines"]} line(s) at {kw["distance"]} m')

    def _now(self):
        return self.get_clock().now()

    def _advance(self):
        """Advance the world to the node clock; return the stamp (builtin Time)."""
        now = self._now()
        t = now.nanoseconds * 1e-9
        if self.t0 is None:
            self.t0 = t
        if self.t_cmd is not None and t - self.t_cmd > self.cmd_timeout:
            self.world.set_command(np.zeros(3))
            self.t_cmd = None
        self.world.advance(t - self.t0)
        return now.to_msg()

    def _on_cmd(self, msg):
        tw = msg.twist if self.stamped else msg
        u = [tw.linear.x, tw.linear.y, tw.angular.z]
        try:
            self._advance()
            self.world.set_command(u)
            self.t_cmd = self._now().nanoseconds * 1e-9
        except ValueError as exc:
            warn_dropped(self, 'cmd_vel', exc)

    def _on_odom_timer(self):
        stamp = self._advance()
        x, y, yaw = self.world.pose()
        v, w = self.world.odom_twist()
        m = Odometry(header=Header(stamp=stamp, frame_id=self.odom_frame),
                     child_frame_id=self.base_frame)
        m.pose.pose.position.x, m.pose.pose.position.y = float(x), float(y)
        m.pose.pose.orientation = Quaternion(z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))
        (m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z) = \
            (float(c) for c in v)
        (m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z) = \
            (float(c) for c in w)
        self.pub_odom.publish(m)

    def _on_normals_timer(self):
        stamp = self._advance()
        header = Header(stamp=stamp, frame_id=self.camera_frame)
        try:       # e.g. the camera centre on a line: its normal is undefined
            ids, h = self.world.normals()
            ids_t, d, l, h_t = self.world.true_lines()
            normals = msgs.normals_to_cloud(header, ids, h)
            truth = msgs.estimates_to_cloud(header, ids_t, d, h_t, l)
            markers = msgs.lines_to_markers(header, ids_t, d, h_t, l, 'true',
                                            (0.1, 0.9, 0.1, 1.0))
        except ValueError as exc:
            warn_dropped(self, 'normals (not published)', exc)
            return
        self.pub_normals.publish(normals)
        self.pub_truth.publish(truth)
        if self.n_normals % 10 == 0:
            self.pub_markers.publish(markers)
        self.n_normals += 1


def main(args=None):
    run(SimBaseNode, args)


if __name__ == '__main__':
    main()
