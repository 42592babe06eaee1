"""line_tracker node: camera images -> ``lines/normals`` with the moving-edges tracker.

Subscribes ``camera/image_raw`` (sensor-data QoS; mono8, bgr8, rgb8, mono16) and
``camera/camera_info``; publishes ``lines/normals`` (one point per tracked line, unit normal
h in the camera optical frame and the persistent track id; header = the image's header,
``camera_frame`` if the image has no frame_id), ``lines/segments`` (the same lines' segment end
points ``x0 y0 x1 y1`` in pixels of the image as received, same ids, stamp and frame_id) and,
with ``debug_image``, an annotated bgr8 image (sites by state, segment, id, good-site ratio) on
``line_tracker/debug_image``; its summary on ``/diagnostics`` (1 Hz), with each line's quality.

The tracker (:class:`active_sfm_lines.vision.tracker.LineTracker`) starts on the first image that
has a matching camera_info: from the ``n_lines`` longest LSD segments, or, if ``endpoints``
is not empty (flat list x0 y0 x1 y1 per line, raw pixels), from the segments nearest to them
(id i = i-th pair). Lost lines are re-acquired with their id; if every track is forgotten the
tracker starts again with new ids (ids are never reused). A changed camera_info restarts it.
Without endpoints, while fewer than ``n_lines`` lines are valid, new lines are re-detected
(new ids).

Bad input is dropped with a throttled warning, never a crash: unsupported encodings, an
image whose size differs from camera_info, images before any camera_info, duplicate or
out-of-order stamps, an invalid camera_info.
"""

import cv2
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from .common import declare_node, OUT_QOS, run, SENSOR_QOS, warn_dropped
from ... import params as schema
from ...vision.evaluate import overlay
from ...vision.tracker import TrackerParams
from ..diagnostics import NodeDiagnostics, OK, WARN
from ..tracker_io import Dropped, TrackerSession

#: the overlay topic (issue 10): the node's own namespace, not the lines/ interface
DEBUG_TOPIC = 'line_tracker/debug_image'


class LineTrackerNode(Node):

    NODE_NAME = 'line_tracker'

    def __init__(self, **kwargs):
        """Create the node; ``kwargs`` go to rclpy.node.Node (e.g. parameter_overrides)."""
        super().__init__(self.NODE_NAME, **kwargs)
        v = declare_node(self, self.NODE_NAME)
        self.camera_frame, self.n_lines, self.debug = (v['camera_frame'], v['n_lines'],
                                                       v['debug_image'])
        ends = v['endpoints']             # a multiple of 4 (the schema); empty: LSD
        if not np.all(np.isfinite(ends)):
            raise ValueError('endpoints must be finite numbers')
        self.endpoints = np.asarray(ends, float).reshape(-1, 2, 2) if len(ends) else None
        self.params = TrackerParams(**{p.name: v[p.name] for p in schema.TRACKER_TUNING})
        self.pub = self.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
        self.pub_segments = self.create_publisher(PointCloud2, 'lines/segments', OUT_QOS)
        self.pub_debug = (self.create_publisher(Image, DEBUG_TOPIC, OUT_QOS)
                          if self.debug else None)
        self.create_subscription(Image, 'camera/image_raw', self._on_image, SENSOR_QOS)
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_info, SENSOR_QOS)
        self.session = TrackerSession(self.params, self.n_lines, self.endpoints,
                                      self.camera_frame)
        self.n_published = 0
        self.n_images, self.n_reported, self.n_tracked = 0, 0, 0
        self.quality = {}          # id -> good-site ratio of the last image
        self.diagnostics = NodeDiagnostics(self, 'line tracking', self._diagnostics, OUT_QOS)
        self.get_logger().info('line_tracker ready: ' + (
            f'{len(self.endpoints)} line(s) from endpoints' if self.endpoints is not None
            else f'{self.n_lines} longest LSD line(s)'))

    @property
    def camera(self):
        """(K, D, (w, h)) of the latest valid camera_info, or None."""
        return self.session.camera

    @property
    def tracker(self):
        """The running vision.tracker.LineTracker, or None before initialisation."""
        return self.session.tracker

    def _on_info(self, msg):
        try:
            if self.session.set_camera_info(msg) == 'changed':
                self.get_logger().warn('camera_info changed: the tracker restarts (new ids)')
        except ValueError as exc:
            warn_dropped(self, 'camera_info', exc)

    def _on_image(self, msg):
        self.n_images += 1
        try:
            header, gray, out, events, cloud = self.session.process(msg)
        except Dropped as exc:
            warn_dropped(self, f'{exc.kind} image', exc)
            return
        except (ValueError, cv2.error) as exc:
            warn_dropped(self, 'image', exc)
            return
        if events['all_lost']:
            self.get_logger().warn('every track was lost and forgotten: re-initialising')
        if events['initialised']:
            self.get_logger().info(f'tracking {len(events["initialised"])} line(s), ids '
                                   f'{events["initialised"]}')
        for i in out.reacquired_ids:
            self.get_logger().info(f'line {i} re-acquired')
        self.n_tracked = len(out.ids)
        self.quality = {int(i): round(float(q), 2) for i, q in zip(out.ids, out.quality)}
        if cloud is not None:
            self.pub.publish(cloud)
            self.pub_segments.publish(events['segments'])
            self.n_published += 1
        if self.pub_debug is not None:
            self.pub_debug.publish(self._debug_image(header, gray, out))

    def _diagnostics(self):
        """Summary for /diagnostics: WARN without camera_info, images or tracked lines."""
        fresh, self.n_reported = self.n_images - self.n_reported, self.n_images
        values = {'tracked_lines': self.n_tracked, 'images_received': self.n_images,
                  'normals_published': self.n_published,
                  'camera_info': self.session.camera is not None,
                  'line_quality': ' '.join(f'{i}:{q:.2f}' for i, q in self.quality.items())}
        if not fresh:
            return WARN, ('no images for a period' if self.n_images
                          else 'waiting for images'), values
        if self.session.camera is None:
            return WARN, 'waiting for camera_info', values
        if not self.n_tracked:
            return WARN, 'no line tracked', values
        return OK, f'tracking {self.n_tracked} line(s)', values

    def _debug_image(self, header, gray, out):
        """bgr8 image: sites by state, segment, id and good-site ratio of each line."""
        img = overlay(gray, out, self.session.tracker)
        m = Image(header=header, height=img.shape[0], width=img.shape[1], encoding='bgr8',
                  is_bigendian=0, step=3 * img.shape[1])
        m.data = img.tobytes()
        return m


def main(args=None):
    return run(LineTrackerNode, args)


if __name__ == '__main__':
    main()
