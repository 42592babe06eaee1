"""The estimator's message handling, shared by the estimator node and the offline replay.

ROS-free (message classes only, no rclpy): frame checks, conversions with :mod:`msgs` and the
:class:`estimator.Estimator` calls. Each function raises ValueError for input to drop, so the
node (which logs a throttled warning) and the replay (which counts) apply exactly the same
rules to the same messages.
"""

from . import msgs


def handle_odom(core, msg, base_frame):
    """Feed a nav_msgs/Odometry to ``core``; return (stamp, v, w). ValueError: drop it.

    ``base_frame``: required child_frame_id (the twist must be in base_link); '' accepts any.
    """
    if base_frame and msg.child_frame_id != base_frame:
        raise ValueError(f"child_frame_id '{msg.child_frame_id}' is not '{base_frame}' "
                         '(the twist must be in base_link)')
    v, w = msgs.odom_twist(msg)
    t = msgs.stamp_to_sec(msg.header.stamp)
    core.add_odom(t, v, w)
    return t, v, w


def handle_normals(core, msg, camera_frame):
    """Feed a lines/normals PointCloud2 to ``core``; return (estimates cloud, stamp, result).

    The estimates cloud carries the normals' header. ``camera_frame``: required frame_id;
    '' accepts any. ValueError: drop the message (the core's state is unchanged).
    """
    if camera_frame and msg.header.frame_id != camera_frame:
        raise ValueError(f"frame_id '{msg.header.frame_id}' is not '{camera_frame}'")
    ids, h = msgs.cloud_to_normals(msg)
    t = msgs.stamp_to_sec(msg.header.stamp)
    r = core.add_normals(t, ids, h)
    return msgs.estimates_to_cloud(msg.header, r['ids'], r['d'], r['h'], r['l']), t, r
