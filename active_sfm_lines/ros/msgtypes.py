"""ROS message types by name: ``pkg/msg/Name`` <-> rclpy message classes (bags, recorder, player).

The generated message modules are imported on demand, so a bag with a type whose package is
not installed can still be read raw.
"""

import importlib
import re

_MSGTYPE_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*/msg/[A-Za-z][A-Za-z0-9_]*$')
_CLASSES = {}


class MessageTypeError(ValueError):
    """A message type name that does not resolve to an importable rclpy message class."""


def check_msgtype(msgtype):
    """Return ``msgtype`` if it is spelled ``package/msg/Name``; ValueError otherwise."""
    if not isinstance(msgtype, str) or not _MSGTYPE_RE.match(msgtype):
        raise ValueError(
            f"invalid message type {msgtype!r}: expected 'package/msg/Name', "
            "e.g. 'nav_msgs/msg/Odometry'")
    return msgtype


def is_message(obj):
    """Whether ``obj`` is an instance of a generated rclpy message class."""
    return hasattr(type(obj), '_fields_and_field_types') and hasattr(type(obj), '__slots__')


def msgtype_of(msg):
    """Return the rosbag2 type name (``pkg/msg/Name``) of an rclpy message object."""
    if not is_message(msg):
        raise TypeError(f'not a ROS 2 message object: {type(msg).__name__}')
    cls = type(msg)
    parts = cls.__module__.split('.')
    if len(parts) < 2 or parts[1] != 'msg':
        raise TypeError(f'cannot determine the ROS type of {cls.__module__}.{cls.__name__}')
    return f'{parts[0]}/msg/{cls.__name__}'


def message_class(msgtype):
    """Return the rclpy message class for ``pkg/msg/Name``; MessageTypeError if unavailable."""
    cls = _CLASSES.get(msgtype)
    if cls is not None:
        return cls
    try:
        check_msgtype(msgtype)
        pkg, _, name = msgtype.split('/')
        cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise MessageTypeError(f'cannot load message type {msgtype!r} '
                               f'(is its package installed?): {exc}') from None
    _CLASSES[msgtype] = cls
    return cls
