"""Odometry and velocity commands: nav_msgs/Odometry, geometry_msgs/Twist(Stamped)."""

import math

from geometry_msgs.msg import Twist, TwistStamped, Vector3
from nav_msgs.msg import Odometry
import numpy as np

from .clouds import MSG_UNIT_TOL
from .checks import _check_finite, _check_header, _check_tol, _unit_rows


def _xyz(v):
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def odom_twist(msg):
    """Return the twist of a nav_msgs/Odometry.

    Per the nav_msgs/Odometry definition the twist is expressed in ``msg.child_frame_id``
    (the body frame), not in ``header.frame_id``.

    :returns: ``(v, w)``: float64 ``(3,)`` linear velocity [m/s] and angular velocity
        [rad/s].
    :raises ValueError: if ``msg`` is not an Odometry or any component is non-finite.
    """
    if not isinstance(msg, Odometry):
        raise ValueError(f'expected a nav_msgs/Odometry, got {type(msg).__name__}')
    a, b = msg.twist.twist.linear, msg.twist.twist.angular
    v, w = (a.x, a.y, a.z), (b.x, b.y, b.z)
    if math.isfinite(sum(map(abs, v + w))):
        return np.array(v), np.array(w)
    v, w = np.array(v), np.array(w)
    _check_finite(v, 'odometry twist linear')
    _check_finite(w, 'odometry twist angular')
    return v, w


def odom_pose(msg, unit_tol=MSG_UNIT_TOL):
    """Return the pose of a nav_msgs/Odometry (child frame in ``header.frame_id``).

    :param unit_tol: the quaternion must satisfy ``abs(|q| - 1) <= unit_tol``; it is
        returned normalised.
    :returns: ``(t, q)``: float64 ``(3,)`` position and ``(4,)`` quaternion ``x y z w``.
    :raises ValueError: if ``msg`` is not an Odometry, a value is non-finite, or the
        quaternion is zero or not unit within ``unit_tol``.
    """
    if not isinstance(msg, Odometry):
        raise ValueError(f'expected a nav_msgs/Odometry, got {type(msg).__name__}')
    unit_tol = _check_tol(unit_tol, 'unit_tol')
    t = _xyz(msg.pose.pose.position)
    o = msg.pose.pose.orientation
    q = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
    _check_finite(t, 'odometry position')
    q = _unit_rows(q[None, :], 'odometry orientation quaternion', unit_tol)[0]
    return t, q


def twist_msg(v_xy_wz, stamped, header=None):
    """Build a planar velocity command.

    :param v_xy_wz: ``(vx, vy, wz)`` [m/s, m/s, rad/s], finite.
    :param stamped: return geometry_msgs/TwistStamped (``header`` required) if true, else
        geometry_msgs/Twist (``header`` ignored).
    :returns: Twist/TwistStamped with ``linear.x, linear.y, angular.z`` set, the rest 0.
    :raises ValueError: on a wrong shape, non-finite values, or a missing header.
    """
    try:
        v = np.array(v_xy_wz, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'v_xy_wz must be 3 numbers: {exc}') from None
    if v.shape != (3,):
        raise ValueError(f'v_xy_wz must have shape (3,), got {v.shape}')
    _check_finite(v, 'v_xy_wz')
    twist = Twist(linear=Vector3(x=float(v[0]), y=float(v[1]), z=0.0),
                  angular=Vector3(x=0.0, y=0.0, z=float(v[2])))
    if not stamped:
        return twist
    if header is None:
        raise ValueError('a stamped twist requires a header')
    _check_header(header)
    return TwistStamped(header=header, twist=twist)


def odom_msg(header, child_frame_id, pose_xy_yaw, v, w):
    """Return a nav_msgs/Odometry as a planar base driver publishes it.

    Pose (x, y, yaw) in header.frame_id (odom), twist (v, w) in ``child_frame_id``
    (base_link).
    """
    x, y, yaw = (float(c) for c in pose_xy_yaw)
    m = Odometry(header=header, child_frame_id=child_frame_id)
    m.pose.pose.position.x, m.pose.pose.position.y = x, y
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = np.sin(yaw / 2), np.cos(yaw / 2)
    t = m.twist.twist
    t.linear.x, t.linear.y, t.linear.z = (float(c) for c in v)
    t.angular.x, t.angular.y, t.angular.z = (float(c) for c in w)
    return m
