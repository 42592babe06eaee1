"""The estimator's message handling, shared by the estimator node and the offline replay.

ROS-free (message classes only, no rclpy): frame checks, conversions with :mod:`msgs`, the
time rules of :class:`timegate.TimeGate` and the :class:`estimator.Estimator` calls. Each
function raises ValueError for input to drop, so the node (which logs a throttled warning)
and the replay (which counts) apply exactly the same rules to the same messages.

Time (:mod:`..core.timegate`): with a ``gate``, a stamp more than ``max_future`` ahead of
``now`` (the node's clock; None offline: the other input's newest stamp) is dropped before
the estimator sees it, and a stamp more than ``max_backward`` before its input's newest one
resets the estimator (buffers and tracks) and is then taken as the first of the new time
line (confirmed by the next message; the first one is held back meanwhile and fed first
after the reset); ``gate.resets`` counts the resets and ``gate.last_event`` says why (for one
log line).
"""

from . import msgs

ODOMETRY, NORMALS = 'odometry', 'normals'
#: the streams of the estimator's time gate
STREAMS = (ODOMETRY, NORMALS)


def _gate(core, gate, stream, t, now, payload):
    """Apply the time rules; reset ``core`` if time went back. ValueError: drop (for now).

    On a reset, the message held back by the gate (the first one back in time) is fed to
    the new core first, so the new time line starts with it, as if nothing had happened.
    """
    if gate is None or not gate.check(stream, t, now, payload):
        return
    held = gate.held
    core.reset()
    gate.reset()
    if held is not None:
        h_stream, h_t, h_payload = held
        try:
            (core.add_odom if h_stream == ODOMETRY else core.add_normals)(h_t, *h_payload)
        except ValueError:
            return
        gate.accepted(h_stream, h_t)


def handle_odom(core, msg, base_frame, gate=None, now=None):
    """Feed a nav_msgs/Odometry to ``core``; return (stamp, v, w). ValueError: drop it.

    ``base_frame``: required child_frame_id (the twist must be in base_link); '' accepts any.
    ``gate``, ``now``: the time rules (module docstring); None: none.
    """
    if base_frame and msg.child_frame_id != base_frame:
        raise ValueError(f"child_frame_id '{msg.child_frame_id}' is not '{base_frame}' "
                         '(the twist must be in base_link)')
    v, w = msgs.odom_twist(msg)
    t = msgs.stamp_to_sec(msg.header.stamp)
    _gate(core, gate, ODOMETRY, t, now, (v, w))
    core.add_odom(t, v, w)
    if gate is not None:
        gate.accepted(ODOMETRY, t)
    return t, v, w


def handle_normals(core, msg, camera_frame, gate=None, now=None):
    """Feed a lines/normals PointCloud2 to ``core``; return (estimates cloud, stamp, result).

    The estimates cloud carries the normals' header. ``camera_frame``: required frame_id;
    '' accepts any. ``gate``, ``now``: the time rules (module docstring). ValueError: drop
    the message (the core's state is unchanged, unless time went back: then it was reset).
    """
    if camera_frame and msg.header.frame_id != camera_frame:
        raise ValueError(f"frame_id '{msg.header.frame_id}' is not '{camera_frame}'")
    ids, h = msgs.cloud_to_normals(msg)
    t = msgs.stamp_to_sec(msg.header.stamp)
    _gate(core, gate, NORMALS, t, now, (ids, h))
    r = core.add_normals(t, ids, h)
    if gate is not None:
        gate.accepted(NORMALS, t)
    return msgs.estimates_to_cloud(msg.header, r['ids'], r['d'], r['h'], r['l']), t, r


def handle_clock_jump(core, gate, now):
    """Reset ``core`` if due after the node clock jumped back to ``now`` (s); True if so."""
    if gate.clock_jumped(now):
        core.reset()
        gate.reset()
        return True
    return False
