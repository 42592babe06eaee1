"""Pure conversions between ROS 2 messages and numpy arrays, one module per message family.

``clouds`` (lines/normals, lines/estimates PointCloud2 layouts), ``stamps`` (Time),
``motion`` (Odometry, Twist), ``markers``, ``diagnostics``, ``images`` (Image, CameraInfo);
``checks`` holds the input checks they share. The names below are the public API, used as
``msgs.cloud_to_normals(...)``.

This package never imports ``rclpy``: it only builds and parses message objects, so it can
be unit tested (and used offline, e.g. on rosbag contents) without a ROS context.

Conventions
-----------
Lines are represented in Plücker-like form in the camera optical frame:

* ``d`` -- unit direction of the line, shape ``(N, 3)``;
* ``h`` -- unit normal of the plane through the camera centre and the line, ``(N, 3)``;
* ``l`` -- depth, i.e. the distance of the line from the camera centre, ``(N,)``, ``> 0``;
* ``ids`` -- persistent track ids, ``uint32``, ``(N,)``, unique within a message.

A point ``p`` of the line gives the moment ``n = p x d = l * h``; the point of the line
closest to the origin is ``p0 = d x n = l * (d x h)``.

All parsers and builders validate their input and raise :class:`ValueError` with a message
naming the problem; they never return NaN or Inf.
"""

from .clouds import (cloud_to_estimates, cloud_to_normals, estimates_to_cloud,
                     normals_to_cloud, MSG_ORTHO_TOL, MSG_UNIT_TOL, cloud_to_segments,
                     segments_to_cloud)
from .diagnostics import diagnostic_status, status_array
from .images import (camera_info_to_kd, gray_to_image, IMAGE_ENCODINGS, image_to_gray,
                     kd_to_camera_info)
from .markers import delete_all_marker, lines_to_markers
from .motion import odom_msg, odom_pose, odom_twist, twist_msg
from .stamps import sec_to_stamp, stamp_to_sec

__all__ = [
    'MSG_UNIT_TOL', 'MSG_ORTHO_TOL',
    'normals_to_cloud', 'cloud_to_normals', 'segments_to_cloud', 'cloud_to_segments',
    'estimates_to_cloud', 'cloud_to_estimates',
    'odom_twist', 'odom_pose', 'odom_msg', 'twist_msg',
    'stamp_to_sec', 'sec_to_stamp',
    'lines_to_markers', 'delete_all_marker',
    'diagnostic_status', 'status_array',
    'IMAGE_ENCODINGS', 'image_to_gray', 'gray_to_image', 'camera_info_to_kd',
    'kd_to_camera_info',
]
