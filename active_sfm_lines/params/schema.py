"""The parameters of the four nodes, ROS-free: one declaration for the nodes, replay and docs.

Each :class:`Param` gives a parameter's name, default, description, range (or choices, or
array lengths) and whether it is read-only. The nodes declare exactly these
(:func:`active_sfm_lines.ros.nodes.common.declare_node`), the offline replay resolves its
parameters from them (:mod:`.layers`), and config/*.yaml and the tables of docs/nodes.md are
generated from them (:mod:`.generate`, ``python -m active_sfm_lines.params``).

The defaults are the tuned values. Where a parameter goes to a ROS-free core (Estimator,
Controller, SimWorld, SimCamera, TrackerParams), its default is read from that core's
signature (:func:`_arg`): the value is written once, in the core, and the schema, the YAML
files and the docs follow it. The paper's own simulation (:class:`core.simulation.SimConfig`)
has the paper's gains, which are not these.
"""

import array
from dataclasses import dataclass
import inspect
import math

from ..core.estimator import GAIN_SCHEDULES, Estimator
from ..core.extrinsic import Extrinsic
from ..core.law import VARIANTS
from ..core.line_filter import LineFilter
from ..core.methods import METHODS, MethodEstimator
from ..core.supervisor import Controller
from ..core.timegate import TimeGate
from ..sim.world import SimCamera, DEFAULT_K, SimWorld
from ..vision.tracker import TILE_CHOICES, TrackerParams

#: Frame names shared by the nodes (REP-105 names).
CAMERA_FRAME = 'camera_optical_frame'
BASE_FRAME = 'base_link'
ODOM_FRAME = 'odom'

#: Parameters rclpy declares on every node; accepted (and ignored) by the offline replay.
BUILTIN = ('use_sim_time', 'start_type_description_service')

KINDS = ('bool', 'integer', 'double', 'string', 'double_array')


@dataclass(frozen=True)
class Param:
    """One node parameter: default (its type is the parameter's type), description, range.

    ``lo``/``hi``: inclusive range of a number. ``choices``: the values a string or an integer
    may take (an integer's range, which a ROS descriptor enforces, must contain them).
    ``lengths``: the lengths an array may have (None: a non-empty default's length, an empty
    default's: any); ``multiple``: an array's length must be a multiple of it. ``note``:
    extra comment lines of the YAML file; ``doc_default``: the default as the docs write it;
    ``group``: docs table the parameter is listed in (None: the node's main table).
    """

    name: str
    default: object
    description: str
    lo: float = None
    hi: float = None
    read_only: bool = False
    choices: tuple = None
    lengths: tuple = None
    multiple: int = None
    note: str = None
    doc_default: str = None
    group: str = None

    @property
    def kind(self):
        """'bool', 'integer', 'double', 'string' or 'double_array' (from the default)."""
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'integer'
        if isinstance(d, float):
            return 'double'
        if isinstance(d, str):
            return 'string'
        if isinstance(d, list) and all(isinstance(x, float) for x in d):
            return 'double_array'
        raise TypeError(f'parameter {self.name}: unsupported default {d!r}')

    @property
    def allowed_lengths(self):
        """Accepted array lengths (a tuple), or None for any."""
        if self.lengths is not None:
            return tuple(self.lengths)
        if self.kind == 'double_array' and self.default:
            return (len(self.default),)
        return None


def _arg(f, name):
    """Return the default of argument ``name`` of ``f`` (function or class): the core's value."""
    d = inspect.signature(f).parameters[name].default
    if d is inspect.Parameter.empty:
        raise TypeError(f'{f.__qualname__}({name}) has no default')
    return d


def _floats(v):
    return [float(x) for x in v]


# --------------------------------------------------------------------------------------------
# Shared extrinsic
# --------------------------------------------------------------------------------------------

EXTRINSIC = (
    Param('camera_xyz', _floats(Extrinsic().t),
          'camera optical frame origin in base_link (m), x y z', read_only=True),
    Param('camera_rpy', [-math.pi / 2, 0.0, -math.pi / 2],
          'camera optical frame orientation in base_link, roll pitch yaw (rad, fixed axes as '
          'in URDF); the default looks along +x (z forward, x right, y down)',
          read_only=True, doc_default='[-pi/2, 0, -pi/2]'),
)

# --------------------------------------------------------------------------------------------
# Time rules of the inputs (core/timegate.py), estimator and controller
# --------------------------------------------------------------------------------------------

TIME_GATE = (
    Param('max_future', _arg(TimeGate, 'max_future'),
          'drop an input stamped more than this (s) ahead of the node clock (offline: of '
          "the other input's newest stamp)", 1e-3, 1e6),
    Param('max_backward', _arg(TimeGate, 'max_backward'),
          'a stamp (or, with use_sim_time, the clock) going back by more than this (s) '
          'starts over: buffers and tracks reset; smaller reorderings are dropped', 1e-3, 1e6),
)

# --------------------------------------------------------------------------------------------
# estimator
# --------------------------------------------------------------------------------------------

#: the estimator's parameters that go to :class:`core.methods.MethodEstimator` (same names):
#: the method, the observer's (:class:`core.estimator.Estimator`) and the line filter's
#: (:class:`core.line_filter.LineFilter`)
ESTIMATOR_CORE = (
    Param('method', _arg(MethodEstimator, 'method'),
          "estimates published: 'observer' (the paper's eq. (obs_z) with the gain schedule "
          "below) or 'filter' (the EKF of all lines of docs/line_filter.md); both run on every "
          'message, so a change at run time takes effect on the next estimate',
          choices=METHODS),
    Param('alpha', _arg(Estimator, 'alpha'),
          'observer gain alpha of eq. (obs_z) of a line not yet informed', 1e-3, 1e6,
          note='with the schedule below it decays as the line accumulates information '
               '(I = int sigma_1^2 dt): like alpha_kappa / I down to alpha_final, the '
               'recursive-least-squares gain (see docs/nodes.md)'),
    Param('gain_schedule', _arg(Estimator, 'gain_schedule'),
          "gain schedule of each line: 'information' (1 / (1 / alpha + I / alpha_kappa), "
          "at least alpha_final) or 'exponential' (alpha_final + (alpha - alpha_final) "
          'exp(-I / alpha_info)); I = int sigma_1^2 dt the excitation the line received',
          choices=GAIN_SCHEDULES),
    Param('alpha_final', _arg(Estimator, 'alpha_final'),
          'gain schedule: floor of the gain of a line (0 = constant alpha)', 0.0, 1e6),
    Param('alpha_kappa', _arg(Estimator, 'alpha_kappa'),
          "information schedule: gain x information product once informed (the error "
          'decays like I^-alpha_kappa; 1 = least squares)', 1e-3, 1e6),
    Param('alpha_info', _arg(Estimator, 'alpha_info'),
          'exponential schedule: excitation int sigma_1^2 dt over which the gain decays '
          'by 1/e', 1e-6, 1e6),
    Param('restart_innovation', _arg(Estimator, 'restart_innovation'),
          'observer: start a line again from its normal (like a new id) when its innovation '
          '|h - h_hat| exceeds this (rad) on 3 messages in a row: a track that jumped to '
          'another edge otherwise leaves the observer stuck (0 = never; a normal that jumps '
          'to a plane the state cannot be integrated to restarts its line in any case)',
          0.0, 3.15),
    Param('initial_depth', _arg(Estimator, 'initial_depth'),
          'depth (m) of the initial guess chi_hat of a new line', 0.05, 100.0),
    Param('id_timeout', _arg(Estimator, 'id_timeout'),
          'drop a line id unseen for this long (s, stamp time)', 0.01, 60.0),
    Param('max_gap', _arg(Estimator, 'max_gap'),
          'longest measurement interval (s) integrated; longer gaps (normals or odometry) '
          'restart the interval', 0.001, 10.0),
    Param('odom_hold', _arg(Estimator, 'odom_hold'),
          'hold the newest odometry twist this long (s) past its stamp', 0.0, 1.0),
    Param('noise_h', _arg(LineFilter, 'noise_h'),
          'filter: std (rad) of the measured normals h per tangent axis', 1e-7, 0.5),
    Param('noise_twist', _arg(LineFilter, 'noise_twist'),
          'filter: relative std of each odometry twist component (0 = exact odometry)',
          0.0, 1.0),
    Param('converged_std', _arg(LineFilter, 'converged_std'),
          'filter: a line is reported converged when its largest std (chart coordinates: '
          'rad, 1/m) is at most this', 1e-9, 10.0),
    Param('gate_nis', _arg(LineFilter, 'gate_nis'),
          "filter: reject a line's normal whose normalised innovation squared (2 dof) exceeds "
          'this and whose innovation angle exceeds gate_angle, so that an outlier does not '
          'pull the lines correlated with it; 3 rejections in a row restart the line '
          '(0 = no gate)', 0.0, 1e6),
    Param('gate_angle', _arg(LineFilter, 'gate_angle'),
          'filter: innovation angle (rad) below which a normal is never rejected by the gate '
          '(guards against a noise_h set too small)', 0.0, 3.15),
    Param('adapt_twist', _arg(LineFilter, 'adapt_twist'),
          'filter: lower the twist noise (down to 1e-4 of noise_twist^2) while the normals '
          'agree with the predictions 10 times better than the model says and than the twist '
          'noise alone would allow (near-exact odometry; two CUSUM tests); it returns to '
          'noise_twist as soon as the normals fit the model'),
    Param('max_substep', _arg(Estimator, 'max_substep'), 'longest RK4 sub-step (s)',
          1e-4, 0.1, read_only=True),
    Param('odom_smoothing', _arg(Estimator, 'odom_smoothing'),
          'low-pass time constant (s) on odometry twists, 0 = off', 0.0, 5.0, read_only=True),
)

ESTIMATOR = ESTIMATOR_CORE + (
    Param('camera_frame', CAMERA_FRAME, 'required frame_id of lines/normals (empty: any)',
          read_only=True),
    Param('base_frame', BASE_FRAME, 'required child_frame_id of odom (empty: any)',
          read_only=True),
    Param('marker_half_length', 1.0,
          'half length (m) of the line segments drawn in lines/markers', 0.01, 100.0),
    Param('aux_period', 0.1, 'publish lines/markers and active_sfm/status at most once per '
          'this stamp interval (s); 0 = markers with every estimate (the status never more '
          'often than 0.1 s)', 0.0, 10.0),
) + TIME_GATE + EXTRINSIC

# --------------------------------------------------------------------------------------------
# controller
# --------------------------------------------------------------------------------------------

#: the controller's parameters that go to :class:`core.supervisor.Controller` (same names)
CONTROLLER_CORE = (
    Param('k1', float(_arg(Controller, 'k1')),
          'eigenvalue regulation gain k1 of eq. (control_law)', 1e-6, 1e3),
    Param('k2', float(_arg(Controller, 'k2')), 'null-space gain k2 of eq. (control_law)',
          1e-6, 1e3),
    Param('sigma_des', _floats(_arg(Controller, 'sigma_des')),
          'target eigenvalues [sigma_1^2, sigma_2^2] of Omega Omega^T (positive, ascending)'),
    Param('variant', _arg(Controller, 'variant'),
          "law variant: 'bounded' (eigenvalue regulation, damped null space, |nu| bounded), "
          "'paper' (eq. control_law as printed), 'passive' (constant velocity in the start "
          "direction, same hold, limits and stops) or 'information' (the least-known line's "
          'information grows fastest, docs/information_law.md)',
          choices=VARIANTS),
    Param('speed_max', _arg(Controller, 'speed_max'),
          'bound on the base speed |(vx, vy)| (m/s)', 1e-3, 5.0),
    Param('accel_max', _arg(Controller, 'accel_max'),
          'bound on the base acceleration |d(vx, vy)/dt| (m/s^2)', 1e-3, 20.0),
    Param('wz_max', _arg(Controller, 'wz_max'), 'bound on |wz| (rad/s)', 1e-3, 5.0),
    Param('wz_accel_max', _arg(Controller, 'wz_accel_max'), 'bound on |d wz/dt| (rad/s^2)',
          1e-3, 50.0),
    Param('start_speed', _arg(Controller, 'start_speed'),
          'speed (m/s, at most speed_max) reached along the most informative direction '
          'before the law takes over (the law is singular at rest)', 1e-3, 5.0),
    Param('input_timeout', _arg(Controller, 'input_timeout'),
          'inputs older than this (s) are stale: zero command', 1e-3, 10.0),
    Param('max_duration', _arg(Controller, 'max_duration'),
          'zero command (done, latched until ~/restart or a larger value) after this long '
          '(s) in motion (starting or active; waiting does not count)', 0.1, 1e6),
    Param('stop_on_convergence', _arg(Controller, 'stop_on_convergence'),
          'publish zero once every line estimate is steady (see docs/nodes.md)'),
)

CONTROLLER = (
    Param('control_rate', 50.0, 'control frequency (Hz)', 1.0, 1000.0, read_only=True),
) + CONTROLLER_CORE + (
    Param('stamped', False, 'publish cmd_vel as TwistStamped instead of Twist',
          read_only=True),
    Param('base_frame', BASE_FRAME, 'frame_id of a stamped cmd_vel and required '
          'child_frame_id of odom (empty: any)', read_only=True),
    Param('camera_frame', CAMERA_FRAME,
          'required frame_id of normals and estimates (empty: any)', read_only=True),
) + TIME_GATE + EXTRINSIC

# --------------------------------------------------------------------------------------------
# sim_base
# --------------------------------------------------------------------------------------------

#: the sim_base parameters that go to :class:`sim.world.SimWorld` (same names)
SIM_WORLD = (
    Param('n_lines', _arg(SimWorld, 'n_lines'),
          'number of board lines about distance ahead (1: the vertical one)', 1, 3,
          read_only=True),
    Param('distance', _arg(SimWorld, 'distance'), 'distance (m) of the lines ahead',
          0.2, 50.0, read_only=True),
    Param('lag', _arg(SimWorld, 'lag'), 'first-order actuator time constant (s)', 0.0, 10.0,
          read_only=True),
    Param('start_delay', _arg(SimWorld, 'start_delay'),
          'delay (s) between the first non-zero command and motion', 0.0, 60.0,
          read_only=True),
    Param('odom_noise', _arg(SimWorld, 'odom_noise'),
          'relative noise (std) on each odometry twist component', 0.0, 1.0, read_only=True),
    Param('normal_noise', _arg(SimWorld, 'normal_noise'),
          'angular noise (std, rad) on the normals', 0.0, 0.1, read_only=True),
    Param('seed', _arg(SimWorld, 'seed'), 'random seed of all simulated noise', 0,
          2 ** 31 - 1, read_only=True),
)

_K = DEFAULT_K
_SIZE = _arg(SimCamera, 'size')

SIM_BASE = SIM_WORLD + (
    Param('odom_rate', 50.0, 'odometry rate (Hz)', 1.0, 1000.0, read_only=True),
    Param('normals_rate', 30.0, 'normals rate (Hz)', 1.0, 1000.0, read_only=True),
    Param('cmd_timeout', 0.5, 'stop the base when no cmd_vel came for this long (s)',
          0.01, 60.0),
    Param('stamped', False, 'cmd_vel is TwistStamped', read_only=True),
    Param('odom_frame', ODOM_FRAME, 'odometry frame', read_only=True),
    Param('base_frame', BASE_FRAME, 'base frame', read_only=True),
    Param('camera_frame', CAMERA_FRAME, 'camera optical frame', read_only=True),
) + EXTRINSIC + (
    Param('measurements', 'normals', "'normals': publish lines/normals; 'image': render "
          'camera/image_raw + camera_info for the line_tracker instead (ground_truth/lines '
          'in both modes)', read_only=True, choices=('normals', 'image'), group='image'),
    Param('image_rate', 30.0, 'image rate (Hz, image mode)', 1.0, 200.0, read_only=True,
          group='image'),
    Param('image_width', int(_SIZE[0]), 'image width (px)', 8, 8192, read_only=True,
          group='image'),
    Param('image_height', int(_SIZE[1]), 'image height (px)', 8, 8192, read_only=True,
          group='image'),
    Param('camera_k', _floats((_K[0][0], _K[1][1], _K[0][2], _K[1][2])),
          'intrinsics fx fy cx cy (px)', read_only=True, group='image'),
    Param('camera_d', [0.0] * 5, 'plumb_bob distortion k1 k2 p1 p2 [k3]', read_only=True,
          lengths=(4, 5), group='image'),
    Param('image_noise', _arg(SimCamera, 'noise_sigma'), 'image noise std (grey levels)',
          0.0, 100.0, read_only=True, group='image'),
    Param('image_blur', _arg(SimCamera, 'blur_px'),
          'Gaussian blur sigma (px), 0 = none', 0.0, 20.0, read_only=True, group='image'),
    Param('segment_length', _arg(SimWorld, 'segment_length'),
          'length (m) of the rendered line segments', 0.05, 10.0, read_only=True,
          group='image'),
    Param('occluder_rect', [0.0, 0.0, 0.0, 0.0],
          'occluder rectangle x0 y0 x1 y1 (px); all zero = no occluder', read_only=True,
          group='image'),
    Param('occluder_window', [0.0, 0.0],
          'occluder shown from t_start to t_end (s since the first callback)',
          read_only=True, group='image'),
)

# --------------------------------------------------------------------------------------------
# line_tracker
# --------------------------------------------------------------------------------------------

#: the line_tracker's tuning values, named as the fields of :class:`vision.tracker.TrackerParams`
TRACKER_TUNING = (
    Param('sample_step', _arg(TrackerParams, 'sample_step'),
          'site spacing along a line (px)', 1.0, 100.0, read_only=True),
    Param('search_range', _arg(TrackerParams, 'search_range'),
          'search +- this many px along the normal', 1, 50, read_only=True),
    Param('threshold', _arg(TrackerParams, 'threshold'),
          'minimum contrast of a site (grey levels)', 0.1, 255.0, read_only=True),
    Param('profile', _arg(TrackerParams, 'profile'),
          "edge model: 'auto' (chosen per line: step edge of either polarity or thin bar), "
          "'edge' (step edges) or 'bar' (thin lines)", read_only=True,
          choices=('auto', 'bar', 'edge')),
    Param('bar_width', _arg(TrackerParams, 'bar_width'), 'bar width (px)', 1.0, 30.0,
          read_only=True),
    Param('min_sites', _arg(TrackerParams, 'min_sites'),
          'a line with fewer inlier sites is lost', 2, 1000, read_only=True),
    Param('min_good_ratio', _arg(TrackerParams, 'min_good_ratio'),
          'good-site ratio (inliers / expected sites) below which a frame is weak: the line '
          'is not published, and lost after weak_frames such frames in a row', 0.0, 1.0,
          read_only=True),
    Param('weak_frames', _arg(TrackerParams, 'weak_frames'),
          'weak frames tolerated in a row before a line is lost', 0, 100, read_only=True),
    Param('max_scale', _arg(TrackerParams, 'max_scale'),
          'a frame whose inlier sites scatter more than this about the line (robust scale, '
          'px) is weak', 0.05, 10.0, read_only=True),
    Param('extremity_sites', _arg(TrackerParams, 'extremity_sites'),
          'sites tried beyond each end per frame: the bound on growth per frame', 0, 50,
          read_only=True),
    Param('redetect_interval', _arg(TrackerParams, 'redetect_interval'),
          'without endpoints, while fewer than n_lines lines are valid, LSD on one image tile '
          'every this many frames finds new lines (0: never)', 0, 1000, read_only=True),
    Param('redetect_tiles', _arg(TrackerParams, 'redetect_tiles'),
          'tiles the image is cut into for re-detection, visited in turn', 1, 9,
          read_only=True, choices=TILE_CHOICES),
    Param('confirm_frames', _arg(TrackerParams, 'confirm_frames'),
          'a re-detected line is published after this many good frames', 0, 100,
          read_only=True),
    Param('reacquire_max_distance', _arg(TrackerParams, 'reacquire_max_distance'),
          'a lost line takes its id back only on a candidate within this distance (px) of its '
          'predicted line (the gate grows from reacquire_distance with the frames lost)',
          1.0, 500.0, read_only=True),
    Param('max_lost_frames', _arg(TrackerParams, 'max_lost_frames'),
          'forget a track lost for this many frames', 1, 100000, read_only=True),
)

LINE_TRACKER = (
    Param('camera_frame', CAMERA_FRAME, 'frame_id of the normals when an image comes '
          'without one', read_only=True),
    Param('n_lines', 3, 'lines initialised from LSD (the longest ones), without endpoints',
          1, 50, read_only=True),
    Param('endpoints', [], 'initial endpoints x0 y0 x1 y1 per line (raw px, flat list; id i '
          '= i-th pair); empty: the n_lines longest LSD segments', read_only=True,
          multiple=4, doc_default='[] (LSD)',
          note='e.g. endpoints: [180.0, 440.0, 180.0, 120.0, 470.0, 71.0, 170.0, 71.0] '
               '(the demo sets them from the simulated segments)'),
) + TRACKER_TUNING + (
    Param('debug_image', False, 'publish an annotated image on line_tracker/debug_image',
          read_only=True),
)
#: former name
TRACKER = LINE_TRACKER

#: every node's schema, by node name (the order of config/<node>.yaml)
NODES = {
    'estimator': ESTIMATOR,
    'controller': CONTROLLER,
    'sim_base': SIM_BASE,
    'line_tracker': LINE_TRACKER,
}


def schema_of(node):
    """Return the tuple of :class:`Param` of ``node``; ValueError naming the nodes if unknown."""
    try:
        return NODES[node]
    except KeyError:
        raise ValueError(f'unknown node {node!r} (nodes: {", ".join(NODES)})') from None


def get(node, name):
    """Return the :class:`Param` ``name`` of ``node`` (KeyError if it has none)."""
    for p in schema_of(node):
        if p.name == name:
            return p
    raise KeyError(f'{node} has no parameter {name!r}')


def defaults(node):
    """{name: default} of ``node`` (copies of the lists)."""
    return {p.name: (list(p.default) if isinstance(p.default, list) else p.default)
            for p in schema_of(node)}


def ranges(schema):
    """{name: (lo, hi)} of the parameters of ``schema`` that have a range."""
    return {p.name: (p.lo, p.hi) for p in schema if p.lo is not None}


def _number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def check_value(p, v, who):
    """Return ``v`` as parameter ``p`` takes it (type and range checked); ValueError if not.

    The rules of a declared ROS 2 parameter: the default's type, except that an integer is
    accepted for a double (and integers for an array of doubles); the range, the choices,
    the array lengths. ``None`` (what rcl makes of an empty YAML list, ``[]``) is an empty
    array. The message is one line naming ``who``'s parameter and what was expected.
    """
    what = f'{who} parameter {p.name}'
    kind = p.kind
    if kind == 'double_array':
        if v is None:
            v = []
        if not isinstance(v, (list, tuple, array.array)) or not all(_number(x) for x in v):
            raise ValueError(f'{what} must be a list of numbers, got {v!r}')
        n, ok = len(v), p.allowed_lengths
        if ok is not None and n not in ok:
            raise ValueError(f'{what} must have {" or ".join(map(str, ok))} values, got {n}')
        if p.multiple and n % p.multiple:
            raise ValueError(f'{what} must have a multiple of {p.multiple} values, got {n}')
        return [float(x) for x in v]
    if kind == 'bool':
        if not isinstance(v, bool):
            raise ValueError(f'{what} must be true or false, got {v!r}')
        return v
    if kind == 'string':
        if not isinstance(v, str):
            raise ValueError(f'{what} must be a string, got {v!r}')
        _check_choice(p, v, what)
        return v
    if kind == 'integer':
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f'{what} must be an integer, got {v!r}')
        v = int(v)
    else:
        if not _number(v):
            raise ValueError(f'{what} must be a number, got {v!r}')
        v = float(v)
    if p.lo is not None and not (math.isfinite(v) and p.lo <= v <= p.hi):
        raise ValueError(f'{what} = {v:g} outside its range [{p.lo:g}, {p.hi:g}]')
    _check_choice(p, v, what)
    return v


def _check_choice(p, v, what):
    """Raise ValueError unless ``v`` is one of ``p.choices`` (when it has choices)."""
    if p.choices is not None and v not in p.choices:
        raise ValueError(f'{what} must be one of {", ".join(map(str, p.choices))}; got {v!r}')


def check(schema, values, who):
    """Return {name: value} for ``schema``: ``values`` where given, else the defaults."""
    return {p.name: check_value(p, values.get(p.name, p.default), who) for p in schema}
