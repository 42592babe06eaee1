"""sim_base node: a simulated 3-dof omnidirectional base with a camera in front of lines.

Subscribes ``cmd_vel`` (Twist, or TwistStamped if ``stamped``); publishes ``odom`` at
``odom_rate`` (twist in base_link with relative noise), ``lines/normals`` at ``normals_rate``
(camera optical frame, angular noise), ``ground_truth/lines`` (same stamps as the normals)
and ``lines/markers`` (true lines). The world is :class:`active_sfm_lines.sim_world.SimWorld`,
advanced to the node clock at every callback, so use_sim_time works.

With ``measurements: image`` it publishes no normals: it renders the world lines (segments
of ``segment_length``) at ``image_rate`` on ``camera/image_raw`` (mono8, 640x480 by default,
intrinsics ``camera_k``, distortion ``camera_d``, noise ``image_noise``, blur ``image_blur``,
optional occluder ``occluder_rect`` during ``occluder_window``) with ``camera/camera_info``
of the same stamp, and ``ground_truth/lines`` with that stamp too; a line_tracker turns the
images into ``lines/normals``.
"""

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from .common import declare, declare_extrinsic, OUT_QOS, run, SENSOR_QOS, warn_dropped
from .. import msgs
from ...sim.world import Occluder, SimCamera, SimWorld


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
            'segment_length': declare(self, 'segment_length', 0.8,
                                      'length (m) of the rendered line segments (image mode)',
                                      0.05, 10.0, **ro),
        }
        self.measurements = declare(self, 'measurements', 'normals',
                                    "'normals': publish lines/normals; 'image': render "
                                    'camera/image_raw + camera_info instead', **ro)
        if self.measurements not in ('normals', 'image'):
            raise ValueError(f"measurements must be 'normals' or 'image', "
                             f'got {self.measurements!r}')
        image_rate = declare(self, 'image_rate', 30.0, 'image rate (Hz, image mode)',
                             1.0, 200.0, **ro)
        width = declare(self, 'image_width', 640, 'image width (px)', 8, 8192, **ro)
        height = declare(self, 'image_height', 480, 'image height (px)', 8, 8192, **ro)
        k = declare(self, 'camera_k', [600.0, 600.0, 320.0, 240.0],
                    'intrinsics fx fy cx cy (px)', array=True, **ro)
        dist = declare(self, 'camera_d', [0.0, 0.0, 0.0, 0.0, 0.0],
                       'plumb_bob distortion k1 k2 p1 p2 k3', array=True, **ro)
        noise = declare(self, 'image_noise', 5.0, 'image noise std (grey levels)',
                        0.0, 100.0, **ro)
        blur = declare(self, 'image_blur', 1.0, 'Gaussian blur sigma (px), 0 = none',
                       0.0, 20.0, **ro)
        occ_rect = declare(self, 'occluder_rect', [0.0, 0.0, 0.0, 0.0],
                           'occluder rectangle x0 y0 x1 y1 (px); all zero = no occluder',
                           array=True, **ro)
        occ_win = declare(self, 'occluder_window', [0.0, 0.0],
                          'occluder shown from t_start to t_end (s since the first callback)',
                          array=True, **ro)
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
        self.camera = self.occluder = None
        if self.measurements == 'image':
            if len(k) != 4:
                raise ValueError(f'camera_k must be fx fy cx cy, got {list(k)}')
            K = [[k[0], 0.0, k[2]], [0.0, k[1], k[3]], [0.0, 0.0, 1.0]]
            self.camera = SimCamera(K, list(dist), (width, height), noise, blur,
                                    texture_seed=kw['seed'])
            if any(occ_rect):
                self.occluder = Occluder(list(occ_rect), list(occ_win))
        self.t0 = None
        self.t_cmd = None
        self.create_subscription(TwistStamped if self.stamped else Twist, 'cmd_vel',
                                 self._on_cmd, SENSOR_QOS)
        self.pub_odom = self.create_publisher(Odometry, 'odom', OUT_QOS)
        self.pub_truth = self.create_publisher(PointCloud2, 'ground_truth/lines', OUT_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'lines/markers', OUT_QOS)
        self.create_timer(1.0 / odom_rate, self._on_odom_timer)
        if self.camera is None:        # image mode: the line_tracker publishes the normals
            self.pub_normals = self.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
            self.create_timer(1.0 / normals_rate, self._on_normals_timer)
        else:
            self.pub_image = self.create_publisher(Image, 'camera/image_raw', OUT_QOS)
            self.pub_info = self.create_publisher(CameraInfo, 'camera/camera_info', OUT_QOS)
            self.create_timer(1.0 / image_rate, self._on_image_timer)
        self.n_normals = 0
        self.get_logger().info(f'sim_base ready: {kw["n_lines"]} line(s) at {kw["distance"]} m, '
                               f'measurements: {self.measurements}')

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
        m = msgs.odom_msg(Header(stamp=stamp, frame_id=self.odom_frame), self.base_frame,
                          self.world.pose(), *self.world.odom_twist())
        self.pub_odom.publish(m)

    def _truth(self, header):
        ids_t, d, l, h_t = self.world.true_lines()
        truth = msgs.estimates_to_cloud(header, ids_t, d, h_t, l)
        markers = msgs.lines_to_markers(header, ids_t, d, h_t, l, 'true', (0.1, 0.9, 0.1, 1.0))
        return truth, markers

    def _on_image_timer(self):
        stamp = self._advance()
        header = Header(stamp=stamp, frame_id=self.camera_frame)
        try:
            truth, markers = self._truth(header)
            occ = None if self.occluder is None else self.occluder.at(self.world.t)
            image = msgs.gray_to_image(header, self.world.render(self.camera, occ))
            info = msgs.kd_to_camera_info(header, self.camera.K, self.camera.D,
                                          self.camera.size)
        except ValueError as exc:
            warn_dropped(self, 'image (not published)', exc)
            return
        self.pub_info.publish(info)
        self.pub_image.publish(image)
        self.pub_truth.publish(truth)
        if self.n_normals % 10 == 0:
            self.pub_markers.publish(markers)
        self.n_normals += 1

    def _on_normals_timer(self):
        stamp = self._advance()
        header = Header(stamp=stamp, frame_id=self.camera_frame)
        try:       # e.g. the camera centre on a line: its normal is undefined
            ids, h = self.world.normals()
            normals = msgs.normals_to_cloud(header, ids, h)
            truth, markers = self._truth(header)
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
