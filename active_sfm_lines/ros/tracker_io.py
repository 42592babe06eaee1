"""The line tracker's message handling, shared by the line_tracker node and the offline replay.

ROS-free (message classes only, no rclpy): camera_info -> camera, image -> size and stamp
checks, grey conversion, (re)initialisation,
:meth:`~active_sfm_lines.vision.tracker.LineTracker.update`, the ``lines/normals`` cloud and
the matching ``lines/segments`` cloud. Input to drop raises :class:`Dropped` (a ValueError with
a kind, so the node can throttle each kind on its own); the node logs, the replay counts.
"""

import numpy as np
from std_msgs.msg import Header

from . import msgs
from ..vision.camera import Camera
from ..vision.tracker import LineTracker


class Dropped(ValueError):
    """An input to drop, with the kind of problem."""

    def __init__(self, kind, message):
        """Keep ``kind`` (e.g. 'uncalibrated', 'wrong_size', 'stamp') with the message."""
        super().__init__(message)
        self.kind = kind


class TrackerSession:
    """Track lines in a stream of sensor_msgs/Image with its camera_info."""

    def __init__(self, params, n_lines=3, endpoints=None, camera_frame='camera_optical_frame'):
        """``params``: tracker.TrackerParams; ``endpoints``: (M, 2, 2) raw px, or None."""
        self.params = params
        self.n_lines = int(n_lines)
        self.endpoints = endpoints
        self.camera_frame = camera_frame
        self.camera = None          # (K, D, (w, h)) of the latest valid camera_info
        self.tracker = None
        self.next_id = 0            # ids are never reused across restarts
        self.last_stamp = None

    def set_camera_info(self, msg):
        """Take a camera_info; return 'new', 'unchanged' or 'changed' (tracker restarted)."""
        try:
            K, D, size = msgs.camera_info_to_kd(msg)
            if self.camera is not None and size == self.camera[2] \
                    and np.array_equal(K, self.camera[0]) and np.array_equal(D, self.camera[1]):
                return 'unchanged'                               # the usual case
            Camera(K, D, size)                                   # validates
        except ValueError as exc:
            raise Dropped('camera_info', str(exc)) from None
        state = 'new' if self.camera is None else 'changed'
        if state == 'changed':
            self.restart()
        self.camera = (K, D, size)
        return state

    def restart(self):
        """Forget the tracker (the next image initialises a new one; ids continue)."""
        if self.tracker is not None:
            self.next_id = max(self.next_id, self.tracker.next_id)
        self.tracker = None

    def process(self, msg):
        """Track one image; return (header, gray, TrackFrame, events, cloud or None).

        ``events``: 'initialised' (list of new ids), 'all_lost' (every track had been
        forgotten, so the tracker restarted) and 'segments' (the ``lines/segments`` cloud of
        the same lines, or None). The cloud is None when no line is tracked.
        Raises :class:`Dropped` for an image to drop (state unchanged).
        """
        if self.camera is None:
            raise Dropped('uncalibrated', 'no valid camera_info received yet on '
                          'camera/camera_info')
        K, D, (w, h) = self.camera
        if (msg.width, msg.height) != (w, h):
            raise Dropped('wrong_size', f'image size {msg.width}x{msg.height} does not '
                          f'match camera_info {w}x{h}')
        stamp = msgs.stamp_to_sec(msg.header.stamp)
        if self.last_stamp is not None and stamp <= self.last_stamp:
            raise Dropped('stamp', f'stamp {stamp:.9f} not after the previous '
                          f'{self.last_stamp:.9f}')
        try:
            gray = msgs.image_to_gray(msg)
        except ValueError as exc:
            raise Dropped('image', str(exc)) from None
        if gray.shape != (h, w):
            raise Dropped('image', f'image shape {gray.shape} does not match camera_info')
        self.last_stamp = stamp
        events = {'initialised': None, 'all_lost': False, 'segments': None}
        if self.tracker is not None and not self.tracker.lines and not self.tracker.pending:
            events['all_lost'] = True
            self.restart()
        if self.tracker is None:
            tr = LineTracker(K, D, self.params, image_size=(w, h), first_id=self.next_id)
            try:
                ids = tr.initialize(gray, self.n_lines, self.endpoints)
            except ValueError as exc:
                raise Dropped('initialisation', f'initialisation failed ({exc}); retrying '
                              'on the next image') from None
            if not ids and not tr.lines and not tr.pending:
                self.next_id = max(self.next_id, tr.next_id)
                raise Dropped('initialisation', 'initialisation found no line; retrying on '
                              'the next image')
            self.tracker = tr
            events['initialised'] = ids
        out = self.tracker.update(gray)
        header = Header(stamp=msg.header.stamp,
                        frame_id=msg.header.frame_id or self.camera_frame)
        good = np.all(np.isfinite(out.normals), axis=1) if len(out.ids) else []
        cloud = None
        if len(out.ids) and np.any(good):
            ids = out.ids[good].astype(np.uint32)
            cloud = msgs.normals_to_cloud(header, ids, out.normals[good])
            events['segments'] = msgs.segments_to_cloud(header, ids, out.endpoints[good])
        return header, gray, out, events, cloud
