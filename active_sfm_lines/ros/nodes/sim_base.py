"""sim_base node: a simulated 3-dof omnidirectional base with a camera in front of lines.

Subscribes ``cmd_vel`` (Twist, or TwistStamped if ``stamped``); publishes ``odom`` at
``odom_rate`` (twist in base_link with relative noise), ``lines/normals`` at ``normals_rate``
(camera optical frame, angular noise), ``ground_truth/lines`` (same stamps as the normals)
and ``lines/markers`` (true lines). The world is :class:`active_sfm_lines.sim.world.SimWorld`,
advanced to the node clock at every callback, so use_sim_time works.

With ``measurements: image`` it publishes no normals: it renders the world lines (segments
of ``segment_length``) at ``image_rate`` on ``camera/image_raw`` (mono8, 640x480 by default,
intrinsics ``camera_k``, distortion ``camera_d``, noise ``image_noise``, blur ``image_blur``,
optional occluder ``occluder_rect`` during ``occluder_window``) with ``camera/camera_info``
of the same stamp, and ``ground_truth/lines`` with that stamp too; a line_tracker turns the
images into ``lines/normals``. Its summary goes to ``/diagnostics`` (1 Hz).
"""

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from .common import (declare_node, extrinsic, OUT_QOS, result, run, SENSOR_QOS,
                     warn_dropped)
from .. import msgs
from ... import params as schema
from ...sim.world import Occluder, SimCamera, SimWorld
from ..diagnostics import NodeDiagnostics, OK


class SimBaseNode(Node):

    NODE_NAME = 'sim_base'

    def __init__(self, **kwargs):
        """Create the node; ``kwargs`` go to rclpy.node.Node (e.g. parameter_overrides)."""
        super().__init__(self.NODE_NAME, **kwargs)
        v = declare_node(self, self.NODE_NAME)
        ext = extrinsic(v)
        kw = {p.name: v[p.name] for p in schema.SIM_WORLD}
        kw['segment_length'] = v['segment_length']
        self.measurements = v['measurements']
        self.cmd_timeout, self.stamped = v['cmd_timeout'], v['stamped']
        self.odom_frame, self.base_frame = v['odom_frame'], v['base_frame']
        self.camera_frame = v['camera_frame']
        k, dist, occ_rect = v['camera_k'], v['camera_d'], v['occluder_rect']
        width, height = v['image_width'], v['image_height']
        self.world = SimWorld(ext, **kw)
        self.camera = self.occluder = None
        if self.measurements == 'image':
            K = [[k[0], 0.0, k[2]], [0.0, k[1], k[3]], [0.0, 0.0, 1.0]]
            self.camera = SimCamera(K, list(dist), (width, height), v['image_noise'],
                                    v['image_blur'], texture_seed=kw['seed'])
            if any(occ_rect):
                self.occluder = Occluder(list(occ_rect), list(v['occluder_window']))
        self.t0 = None
        self.t_cmd = None
        self.create_subscription(TwistStamped if self.stamped else Twist, 'cmd_vel',
                                 self._on_cmd, SENSOR_QOS)
        self.pub_odom = self.create_publisher(Odometry, 'odom', OUT_QOS)
        self.pub_truth = self.create_publisher(PointCloud2, 'ground_truth/lines', OUT_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'lines/markers', OUT_QOS)
        self.create_timer(1.0 / v['odom_rate'], self._on_odom_timer)
        if self.camera is None:        # image mode: the line_tracker publishes the normals
            self.pub_normals = self.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
            self.create_timer(1.0 / v['normals_rate'], self._on_normals_timer)
        else:
            self.pub_image = self.create_publisher(Image, 'camera/image_raw', OUT_QOS)
            self.pub_info = self.create_publisher(CameraInfo, 'camera/camera_info', OUT_QOS)
            self.create_timer(1.0 / v['image_rate'], self._on_image_timer)
        self.n_normals = 0
        self.add_on_set_parameters_callback(self._on_set)
        self.diagnostics = NodeDiagnostics(self, 'simulated base', self._diagnostics, OUT_QOS)
        self.get_logger().info(f'sim_base ready: {kw["n_lines"]} line(s) at {kw["distance"]} m, '
                               f'measurements: {self.measurements}')

    def _on_set(self, params):
        for prm in params:
            if prm.name == 'cmd_timeout':         # the only runtime parameter
                self.cmd_timeout = float(prm.value)
        return result(True)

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

    def _diagnostics(self):
        """Summary for /diagnostics: simulated time, command, velocity, pose."""
        w = self.world
        return OK, f'simulating {len(w.ids)} line(s), {self.measurements}', {
            'time': w.t, 'cmd': w.cmd, 'velocity': w.u, 'position': w.p,
            'measurements_published': self.n_normals, 'cmd_vel_fresh': self.t_cmd is not None}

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
    return run(SimBaseNode, args)


if __name__ == '__main__':
    main()
