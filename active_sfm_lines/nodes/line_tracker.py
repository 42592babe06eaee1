"""line_tracker node (stub): will turn camera images into ``lines/normals``.

The image processing (moving edges, :mod:`active_sfm_lines.tracker`) is wired in by the next
issue. For now the node declares its interface -- it subscribes ``camera/image_raw`` and
``camera/camera_info`` with sensor-data QoS and advertises ``lines/normals`` -- and logs
(throttled) that it awaits the tracker integration; in simulation ``sim_base`` publishes the
normals itself.
"""

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from .common import declare, OUT_QOS, run, SENSOR_QOS


class LineTrackerNode(Node):

    def __init__(self, **kwargs):
        """Create the node; ``kwargs`` go to rclpy.node.Node (e.g. parameter_overrides)."""
        super().__init__('line_tracker', **kwargs)
        self.camera_frame = declare(self, 'camera_frame', 'camera_optical_frame',
                                    'frame_id of the published normals (camera optical frame)',
                                    read_only=True)
        self.pub = self.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
        self.create_subscription(Image, 'camera/image_raw', self._on_image, SENSOR_QOS)
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_info, SENSOR_QOS)
        self.get_logger().info('line_tracker stub: awaiting the image pipeline (next issue); '
                               'sim_base publishes lines/normals in simulation')

    def _on_image(self, msg):
        self.get_logger().warn('line_tracker is a stub: image ignored, no normals published',
                               throttle_duration_sec=2.0)

    def _on_info(self, msg):
        pass


def main(args=None):
    run(LineTrackerNode, args)


if __name__ == '__main__':
    main()
