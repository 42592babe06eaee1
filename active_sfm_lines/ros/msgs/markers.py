"""visualization_msgs markers of the estimated lines."""


from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .clouds import _validate_estimates, MSG_ORTHO_TOL, MSG_UNIT_TOL
from .checks import _check_header, _positive


def _color(rgba):
    try:
        c = np.array(rgba, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'rgba must be 4 numbers: {exc}') from None
    if c.shape != (4,):
        raise ValueError(f'rgba must have 4 components, got shape {c.shape}')
    if not np.all(np.isfinite(c)) or np.any(c < 0.0) or np.any(c > 1.0):
        raise ValueError(f'rgba components must be finite and in [0, 1], got {c.tolist()}')
    return ColorRGBA(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3]))


def lines_to_markers(header, ids, d, h, l, ns, rgba, half_length=1.0,  # noqa: E741
                     line_width=0.01, marker_id=0, unit_tol=MSG_UNIT_TOL, ortho_tol=MSG_ORTHO_TOL):
    """Draw lines as a single LINE_LIST Marker wrapped in a MarkerArray.

    Each line is a segment centred at its point closest to the origin
    ``p0 = l * cross(d, h)`` (since ``n = p x d = l h``), from ``p0 - half_length * d`` to
    ``p0 + half_length * d``. The marker has namespace ``ns`` and id ``marker_id``, so
    republishing replaces the previous drawing; with N = 0 the marker has no points (an
    empty drawing). ``ids`` are validated but not drawn.

    :param header: std_msgs/Header of the frame the lines are expressed in.
    :param ids, d, h, l: as :func:`estimates_to_cloud` (same validation).
    :param ns: marker namespace.
    :param rgba: 4 floats in [0, 1].
    :param half_length: half segment length [m], > 0.
    :param line_width: LINE_LIST ``scale.x`` [m], > 0.
    :returns: visualization_msgs/MarkerArray with one Marker.
    :raises ValueError: on invalid lines, colour, lengths or header.
    """
    _check_header(header)
    ids, d, h, depth = _validate_estimates(ids, d, h, l, unit_tol, ortho_tol)
    half_length = _positive(half_length, 'half_length')
    line_width = _positive(line_width, 'line_width')
    p0 = depth[:, None] * np.cross(d, h)
    ends = np.stack([p0 - half_length * d, p0 + half_length * d], axis=1).reshape(-1, 3)
    m = Marker(header=header, ns=str(ns), id=int(marker_id), type=Marker.LINE_LIST,
               action=Marker.ADD, color=_color(rgba), frame_locked=False)
    m.pose.orientation.w = 1.0
    m.scale.x = line_width
    m.points = [Point(x=x, y=y, z=z) for x, y, z in ends.tolist()]
    return MarkerArray(markers=[m])


def delete_all_marker(header, ns):
    """Return a DELETEALL Marker for namespace ``ns``.

    In RViz 2 a DELETEALL with a non-empty ``ns`` deletes only that namespace's markers;
    an empty ``ns`` deletes every marker of the display. Place it before ADD markers in a
    MarkerArray (they are processed in order).
    """
    _check_header(header)
    return Marker(header=header, ns=str(ns), action=Marker.DELETEALL)
