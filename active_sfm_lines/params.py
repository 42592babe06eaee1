"""Parameter schemas of the nodes, ROS-free: one declaration read by the nodes and the replay.

Each :class:`Param` gives a parameter's name, default, description, range and whether it is
read-only. The nodes declare exactly these (:func:`nodes.common.declare_schema`); the offline
replay takes its defaults and checks its ranges here (:func:`check`), so a YAML file is
accepted or refused the same way by both.
"""

from dataclasses import dataclass
import math

from .vision.tracker import TrackerParams


@dataclass(frozen=True)
class Param:
    """One node parameter: default (its type is the parameter's type), description, range."""

    name: str
    default: object
    description: str
    lo: float = None
    hi: float = None
    read_only: bool = False
    #: a list of doubles (declared by type when the default is None)
    array: bool = False


EXTRINSIC = (
    Param('camera_xyz', [0.0, 0.0, 0.3],
          'camera optical frame origin in base_link (m), x y z', read_only=True, array=True),
    Param('camera_rpy', [-1.5707963267948966, 0.0, -1.5707963267948966],
          'camera optical frame orientation in base_link, roll pitch yaw (rad, fixed axes as '
          'in URDF); the default looks along +x (z forward, x right, y down)',
          read_only=True, array=True),
)

#: the estimator's parameters that go to :class:`estimator.Estimator` (the core)
ESTIMATOR_CORE = (
    Param('alpha', 2000.0, 'observer gain alpha of eq. (obs_z)', 1e-3, 1e6),
    Param('alpha_final', 0.0, 'gain schedule: alpha of a line decays to this value '
          '(0 = constant alpha)', 0.0, 1e6),
    Param('alpha_info', 0.5, 'gain schedule: excitation int sigma_1^2 dt over which the gain '
          'decays by 1/e', 1e-6, 1e6),
    Param('initial_depth', 1.0, 'depth (m) of the initial guess chi_hat of a new line',
          0.05, 100.0),
    Param('id_timeout', 1.0, 'drop a line id unseen for this long (s, stamp time)', 0.01, 60.0),
    Param('max_gap', 0.5, 'longest measurement interval (s) integrated; longer gaps (normals '
          'or odometry) restart the interval', 0.001, 10.0),
    Param('odom_hold', 0.05, 'hold the newest odometry twist this long (s) past its stamp',
          0.0, 1.0),
    Param('max_substep', 0.005, 'longest RK4 sub-step (s)', 1e-4, 0.1, read_only=True),
    Param('odom_smoothing', 0.0, 'low-pass time constant (s) on odometry twists, 0 = off',
          0.0, 5.0, read_only=True),
)

ESTIMATOR = ESTIMATOR_CORE + (
    Param('camera_frame', 'camera_optical_frame',
          'required frame_id of lines/normals (empty: any)', read_only=True),
    Param('base_frame', 'base_link', 'required child_frame_id of odom (empty: any)',
          read_only=True),
) + EXTRINSIC

#: estimator parameters of the node only (drawing and publishing; not used offline)
ESTIMATOR_NODE = (
    Param('marker_half_length', 1.0, 'half length (m) of the line segments drawn in '
          'lines/markers', 0.01, 100.0),
    Param('aux_period', 0.1, 'publish lines/markers and active_sfm/status at most once per '
          'this stamp interval (s); 0 = with every estimate', 0.0, 10.0),
)

_T = TrackerParams()
#: the line_tracker's tuning values, named as the fields of :class:`tracker.TrackerParams`
TRACKER_TUNING = (
    Param('sample_step', _T.sample_step, 'site spacing along a line (px)', 1.0, 100.0,
          read_only=True),
    Param('search_range', _T.search_range, 'search +- this many px along the normal', 1, 50,
          read_only=True),
    Param('threshold', _T.threshold, 'minimum contrast of a site (grey levels)', 0.1, 255.0,
          read_only=True),
    Param('profile', _T.profile, "'bar' (thin line) or 'edge' (step edge)", read_only=True),
    Param('bar_width', _T.bar_width, 'bar width (px)', 1.0, 30.0, read_only=True),
    Param('min_sites', _T.min_sites, 'a line with fewer inlier sites is lost', 2, 1000,
          read_only=True),
    Param('max_lost_frames', _T.max_lost_frames, 'forget a track lost for this many frames',
          1, 100000, read_only=True),
)

TRACKER = (
    Param('camera_frame', 'camera_optical_frame',
          'frame_id of the normals when the image has none', read_only=True),
    Param('n_lines', 3, 'lines to initialise from LSD (longest)', 1, 50, read_only=True),
    Param('endpoints', None, 'initial endpoints x0 y0 x1 y1 per line (raw px, flat list); '
          'unset or empty: the n_lines longest LSD segments', read_only=True, array=True),
) + TRACKER_TUNING + (
    Param('debug_image', False, 'publish an annotated image on lines/debug_image',
          read_only=True),
)


def ranges(schema):
    """{name: (lo, hi)} of the parameters of ``schema`` that have a range."""
    return {p.name: (p.lo, p.hi) for p in schema if p.lo is not None}


def check_value(p, v, who):
    """Return ``v`` as parameter ``p`` takes it (type and range checked); ValueError if not.

    The rules of a declared ROS 2 parameter: the default's type (an integer is accepted for
    a double), the descriptor's range, lists of numbers for arrays.
    """
    what = f'{who} parameter {p.name}'
    if p.array:
        if v is None and p.default is None:
            return None
        if (not isinstance(v, (list, tuple)) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            raise ValueError(f'{what} must be a list of numbers, got {v!r}')
        if p.default is not None and len(v) != len(p.default):
            raise ValueError(f'{what} must have {len(p.default)} values, got {len(v)}')
        return [float(x) for x in v]
    if isinstance(p.default, bool):
        if not isinstance(v, bool):
            raise ValueError(f'{what} must be true or false, got {v!r}')
        return v
    if isinstance(p.default, str):
        if not isinstance(v, str):
            raise ValueError(f'{what} must be a string, got {v!r}')
        return v
    if isinstance(p.default, int):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f'{what} must be an integer, got {v!r}')
    elif isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f'{what} must be a number, got {v!r}')
    v = type(p.default)(v)
    if p.lo is not None and not (math.isfinite(v) and p.lo <= v <= p.hi):
        raise ValueError(f'{what} = {v:g} outside its range [{p.lo:g}, {p.hi:g}]')
    return v


def check(schema, values, who):
    """Return {name: value} for ``schema``: ``values`` where given, else the defaults."""
    return {p.name: check_value(p, values.get(p.name, p.default), who) for p in schema}
