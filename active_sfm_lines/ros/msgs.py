"""Pure conversions between ROS 2 messages and numpy arrays.

This module never imports ``rclpy``: it only builds and parses message objects, so it can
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

import math
import struct

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Twist, TwistStamped, Vector3
from nav_msgs.msg import Odometry
import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ..core.kernels import MAX_LINES

__all__ = [
    'UNIT_TOL', 'ORTHO_TOL',
    'normals_to_cloud', 'cloud_to_normals',
    'estimates_to_cloud', 'cloud_to_estimates',
    'odom_twist', 'odom_pose',
    'stamp_to_sec', 'sec_to_stamp',
    'lines_to_markers', 'delete_all_marker',
    'diagnostic_status', 'status_array',
    'twist_msg',
]

#: Default tolerance on ``abs(norm - 1)`` for vectors that must be unit length.
UNIT_TOL = 1e-3
#: Default tolerance on ``abs(dot(d, h))`` for direction/normal orthogonality.
ORTHO_TOL = 1e-3

# PointField datatype -> numpy type code (without byte order) and printable name.
_PF_CODE = {
    PointField.INT8: 'i1', PointField.UINT8: 'u1',
    PointField.INT16: 'i2', PointField.UINT16: 'u2',
    PointField.INT32: 'i4', PointField.UINT32: 'u4',
    PointField.FLOAT32: 'f4', PointField.FLOAT64: 'f8',
}
_PF_NAME = {
    PointField.INT8: 'INT8', PointField.UINT8: 'UINT8',
    PointField.INT16: 'INT16', PointField.UINT16: 'UINT16',
    PointField.INT32: 'INT32', PointField.UINT32: 'UINT32',
    PointField.FLOAT32: 'FLOAT32', PointField.FLOAT64: 'FLOAT64',
}
_FLOAT_TYPES = (PointField.FLOAT64, PointField.FLOAT32)
_ID_TYPES = (PointField.UINT32,)

_NORMAL_FIELDS = ('x', 'y', 'z')
_EST_FIELDS = ('dx', 'dy', 'dz', 'hx', 'hy', 'hz', 'l')

_INT32_MIN = -2 ** 31
_INT32_MAX = 2 ** 31 - 1
_NSEC_PER_SEC = 1_000_000_000


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------

def _check_header(header, what='header'):
    if not isinstance(header, Header):
        raise ValueError(f'{what} must be a std_msgs/Header, got {type(header).__name__}')


def _check_tol(value, name):
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
    return value


def _id_hint(ids, index):
    if ids is None or index >= len(ids):
        return f'index {index}'
    return f'index {index} (id {int(ids[index])})'


def _check_finite(arr, name, ids=None):
    finite = np.isfinite(arr)
    if not finite.all():
        row_ok = finite.reshape(len(arr), -1).all(axis=1)
        i = int(np.flatnonzero(~row_ok)[0])
        raise ValueError(f'{name} contains non-finite values (NaN/Inf) at {_id_hint(ids, i)}')


def _as_ids(ids):
    """Return ``ids`` as a validated ``uint32`` array of shape ``(N,)`` with unique values."""
    arr = np.asarray(ids)
    if arr.ndim != 1:
        raise ValueError(f'ids must be a 1-D sequence, got shape {arr.shape}')
    if arr.size == 0:
        return np.zeros(0, dtype=np.uint32)
    if arr.dtype.kind not in 'iu':
        raise ValueError(f'ids must be integers, got dtype {arr.dtype}')
    if arr.min() < 0 or arr.max() > np.iinfo(np.uint32).max:
        raise ValueError('ids must be in the uint32 range [0, 2**32 - 1]')
    arr = arr.astype(np.uint32)
    _check_unique_ids(arr)
    return arr


def _check_unique_ids(ids):
    uniq, counts = np.unique(ids, return_counts=True)
    if np.any(counts > 1):
        dup = uniq[counts > 1]
        raise ValueError(f'duplicate ids: {dup[:10].tolist()}')


def _as_vec3(v, name, n):
    try:
        arr = np.array(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be a numeric (N, 3) array: {exc}') from None
    if n == 0 and arr.size == 0:
        return arr.reshape(0, 3)
    if arr.shape != (n, 3):
        raise ValueError(f'{name} must have shape ({n}, 3), got {arr.shape}')
    return arr


def _as_scalar_column(v, name, n):
    try:
        arr = np.array(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be a numeric (N,) array: {exc}') from None
    if n == 0 and arr.size == 0:
        return arr.reshape(0)
    if arr.shape != (n,):
        raise ValueError(f'{name} must have shape ({n},), got {arr.shape}')
    return arr


def _unit_rows(v, name, unit_tol, ids=None):
    """Check rows of ``v`` are unit length within ``unit_tol`` and return them normalised."""
    _check_finite(v, name, ids)
    if len(v) == 0:
        return v
    with np.errstate(over='ignore'):  # huge finite components: norm inf, rejected below
        norms = np.linalg.norm(v, axis=1)
    zero = norms == 0.0
    if zero.any():
        i = int(np.flatnonzero(zero)[0])
        raise ValueError(f'{name} has a zero-norm vector at {_id_hint(ids, i)}')
    dev = np.abs(norms - 1.0)
    bad = dev > unit_tol
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f'{name} is not unit length at {_id_hint(ids, i)}: |{name}| = {norms[i]:.6g}, '
            f'deviation {dev[i]:.3g} > unit_tol {unit_tol:.3g}')
    return v / norms[:, None]


def _check_depth(depth, ids):
    _check_finite(depth, 'l (depth)', ids)
    bad = ~(depth > 0.0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f'l (depth) must be > 0, got {depth[i]!r} at {_id_hint(ids, i)}')


def _validate_estimates(ids, d, h, depth, unit_tol, ortho_tol):
    """Validate a full line estimate set; return normalised ``(ids, d, h, depth)``."""
    unit_tol = _check_tol(unit_tol, 'unit_tol')
    ortho_tol = _check_tol(ortho_tol, 'ortho_tol')
    ids = _as_ids(ids)
    n = len(ids)
    d = _unit_rows(_as_vec3(d, 'd', n), 'd', unit_tol, ids)
    h = _unit_rows(_as_vec3(h, 'h', n), 'h', unit_tol, ids)
    depth = _as_scalar_column(depth, 'l (depth)', n)
    _check_depth(depth, ids)
    if n:
        dots = np.abs(np.einsum('ij,ij->i', d, h))
        bad = dots > ortho_tol
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f'd and h are not orthogonal at {_id_hint(ids, i)}: |d.h| = {dots[i]:.3g} '
                f'> ortho_tol {ortho_tol:.3g}')
    return ids, d, h, depth


# --------------------------------------------------------------------------------------------
# PointCloud2 packing / unpacking
# --------------------------------------------------------------------------------------------

def _build_cloud(header, ids, columns):
    """Pack float64 ``columns`` (list of ``(name, (N,) array)``) plus uint32 ``id``.

    The layout is packed (no padding), little-endian, height 1.
    """
    _check_header(header)
    n = len(ids)
    names = [name for name, _ in columns] + ['id']
    dtype = np.dtype([(name, '<f8') for name, _ in columns] + [('id', '<u4')])
    arr = np.empty(n, dtype=dtype)
    for name, col in columns:
        arr[name] = col
    arr['id'] = ids
    fields = [
        PointField(
            name=name, offset=dtype.fields[name][1],
            datatype=PointField.UINT32 if name == 'id' else PointField.FLOAT64, count=1)
        for name in names
    ]
    return PointCloud2(
        header=header, height=1, width=n, fields=fields, is_bigendian=False,
        point_step=dtype.itemsize, row_step=dtype.itemsize * n, data=arr.tobytes(),
        is_dense=True)


def _read_fields(msg, spec):
    """Read named fields from a PointCloud2 as flat native arrays.

    ``spec`` maps a field name to the tuple of accepted ``PointField`` datatypes. Fields
    are found by name (any order, offset, padding). Organised clouds (``height > 1``) are
    flattened in row-major order, honouring ``row_step`` (padding at row ends allowed).
    Float fields are returned as float64, others in their native-endian integer type.
    """
    if not isinstance(msg, PointCloud2):
        raise ValueError(f'expected a sensor_msgs/PointCloud2, got {type(msg).__name__}')
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    n = height * width

    by_name = {}
    for f in msg.fields:
        if f.name in by_name:
            raise ValueError(f"PointCloud2 has duplicate field '{f.name}'")
        by_name[f.name] = f

    endian = '>' if msg.is_bigendian else '<'
    names, formats, offsets = [], [], []
    for name, accepted in spec.items():
        f = by_name.get(name)
        if f is None:
            raise ValueError(
                f"PointCloud2 is missing field '{name}' (has {sorted(by_name)})")
        if f.datatype not in accepted:
            got = _PF_NAME.get(f.datatype, f'unknown({f.datatype})')
            want = ' or '.join(_PF_NAME[t] for t in accepted)
            raise ValueError(f"PointCloud2 field '{name}' has datatype {got}, expected {want}")
        if f.count != 1:
            raise ValueError(f"PointCloud2 field '{name}' has count {f.count}, expected 1")
        code = np.dtype(endian + _PF_CODE[f.datatype])
        if f.offset + code.itemsize > point_step:
            raise ValueError(
                f"PointCloud2 field '{name}' (offset {f.offset}, size {code.itemsize}) "
                f'does not fit in point_step {point_step}')
        names.append(name)
        formats.append(code)
        offsets.append(int(f.offset))

    if row_step < width * point_step:
        raise ValueError(
            f'PointCloud2 row_step {row_step} < width*point_step {width}*{point_step}')
    raw = np.frombuffer(memoryview(msg.data).cast('B'), dtype=np.uint8)
    if raw.size != height * row_step:
        raise ValueError(
            f'PointCloud2 data length {raw.size} inconsistent with height*row_step = '
            f'{height}*{row_step} (width {width}, point_step {point_step})')

    dtype = np.dtype(
        {'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': point_step})
    if n == 0:
        arr = np.zeros(0, dtype=dtype)
    else:
        rows = raw.reshape(height, row_step)[:, :width * point_step]
        arr = np.ascontiguousarray(rows).view(dtype).reshape(n)

    out = {}
    for name, code in zip(names, formats):
        target = np.float64 if code.kind == 'f' else code.newbyteorder('=')
        out[name] = arr[name].astype(target)
    return out


# Fast paths for the package's own layouts (a few lines per message): plain Python on floats
# and struct instead of numpy, whose per-call overhead dominates at this size. They accept
# exactly what the general code accepts and return None for anything else, so that the
# general code handles it (and raises its errors). Up to the one line limit of the scalar
# paths, kernels.MAX_LINES.


def _layout(names, id_type=PointField.UINT32):
    """((name, offset, datatype, count), ...) of a packed float64 + uint32 id layout."""
    return (tuple((n, 8 * i, PointField.FLOAT64, 1) for i, n in enumerate(names))
            + (('id', 8 * len(names), id_type, 1),))


_NORMALS_LAYOUT = _layout(_NORMAL_FIELDS)
_EST_LAYOUT = _layout(_EST_FIELDS)
_FIELDS_CACHE = {}


def _fields(layout):
    """Return the PointField list of a layout (descriptors shared between messages)."""
    f = _FIELDS_CACHE.get(layout)
    if f is None:
        f = _FIELDS_CACHE[layout] = [PointField(name=n, offset=o, datatype=t, count=c)
                                     for n, o, t, c in layout]
    return list(f)


def _unit_floats(rows, unit_tol):
    """Rows (lists of 3 floats) normalised, or None if one is non-finite or not unit."""
    out = []
    for x, y, z in rows:
        n = math.sqrt(x * x + y * y + z * z)
        if not abs(n - 1.0) <= unit_tol:          # NaN and Inf fail this test too
            return None
        out.append((x / n, y / n, z / n))
    return out


def _fast_ids(ids, n):
    """Return ids as a list of distinct uint32-range ints, or None."""
    if type(ids) is np.ndarray:
        if ids.shape != (n,) or ids.dtype.kind not in 'iu':
            return None
        ids = ids.tolist()
    else:
        ids = list(ids)
        if len(ids) != n or not all(type(i) is int for i in ids):
            return None
    if len(set(ids)) != n or (n and not (min(ids) >= 0 and max(ids) <= 0xFFFFFFFF)):
        return None
    return ids


def _pack_estimates(header, ids, d, h, l, unit_tol, ortho_tol):  # noqa: E741
    """:func:`estimates_to_cloud` for well-formed input, or None."""
    try:
        d, h, l = (np.asarray(x, float).tolist() for x in (d, h, l))
        n = len(l)
        if not (isinstance(header, Header) and n <= MAX_LINES and len(d) == len(h) == n):
            return None
        ids = _fast_ids(ids, n)
        d, h = _unit_floats(d, unit_tol), _unit_floats(h, unit_tol)
    except (TypeError, ValueError):
        return None
    if ids is None or d is None or h is None:
        return None
    flat = []
    for a, b, li, i in zip(d, h, l, ids):
        if not (li > 0.0 and math.isfinite(li)
                and abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) <= ortho_tol):
            return None
        flat += (*a, *b, li, i)
    return PointCloud2(header=header, height=1, width=n, fields=_fields(_EST_LAYOUT),
                       is_bigendian=False, point_step=60, row_step=60 * n,
                       data=struct.pack('<' + 'dddddddI' * n, *flat), is_dense=True)


def _parse_normals(msg, unit_tol):
    """:func:`cloud_to_normals` for the package's own layout, or None."""
    if not isinstance(msg, PointCloud2) or msg.height != 1 or msg.is_bigendian:
        return None
    n = msg.width
    if (n > MAX_LINES or msg.point_step != 28 or msg.row_step != 28 * n
            or tuple((f.name, f.offset, f.datatype, f.count) for f in msg.fields)
            != _NORMALS_LAYOUT):
        return None
    data = memoryview(msg.data).cast('B')
    if len(data) != 28 * n:
        return None
    rows = list(struct.iter_unpack('<dddI', data))
    ids = [r[3] for r in rows]
    h = _unit_floats([r[:3] for r in rows], unit_tol)
    if h is None or len(set(ids)) != n:
        return None
    return np.array(ids, np.uint32), np.array(h, float).reshape(n, 3)


def normals_to_cloud(header, ids, h, unit_tol=UNIT_TOL):
    """Pack line normals into a ``lines/normals`` PointCloud2.

    Layout: height 1, width N (N may be 0), one point per line, little-endian, packed:
    FLOAT64 ``x y z`` = unit normal ``h`` in the camera optical frame, UINT32 ``id`` =
    persistent track id.

    :param header: std_msgs/Header (frame should be the camera optical frame).
    :param ids: (N,) non-negative integers < 2**32, unique.
    :param h: (N, 3) normals; each must have ``abs(|h| - 1) <= unit_tol`` and is
        normalised before packing.
    :param unit_tol: tolerance on the norm deviation.
    :returns: sensor_msgs/PointCloud2.
    :raises ValueError: on bad shapes, non-finite values, non-unit or zero normals,
        duplicate or out-of-range ids, or a header that is not a std_msgs/Header.
    """
    unit_tol = _check_tol(unit_tol, 'unit_tol')
    ids = _as_ids(ids)
    h = _unit_rows(_as_vec3(h, 'h', len(ids)), 'h', unit_tol, ids)
    return _build_cloud(header, ids, [(c, h[:, k]) for k, c in enumerate(_NORMAL_FIELDS)])


def cloud_to_normals(msg, unit_tol=UNIT_TOL):
    """Parse a ``lines/normals`` PointCloud2 (see :func:`normals_to_cloud`).

    Fields are looked up by name, so any order, offsets and extra/padding fields are
    accepted; ``x y z`` may be FLOAT64 or FLOAT32 (converted to float64), ``id`` must be
    UINT32. ``is_bigendian`` is honoured. Clouds with ``height > 1`` are flattened in
    row-major order using ``row_step``.

    :param msg: sensor_msgs/PointCloud2.
    :param unit_tol: normals with ``abs(|h| - 1) <= unit_tol`` are normalised, others
        rejected.
    :returns: ``(ids, h)``: uint32 ``(N,)`` and float64 ``(N, 3)`` unit normals.
    :raises ValueError: if a field is missing or has a wrong datatype/count, the data
        length is inconsistent with ``height * row_step`` (``row_step >= width *
        point_step``), a value is non-finite, a normal is zero or not unit within
        ``unit_tol``, or ids are duplicated.
    """
    unit_tol = _check_tol(unit_tol, 'unit_tol')
    fast = _parse_normals(msg, unit_tol)
    if fast is not None:
        return fast
    spec = {c: _FLOAT_TYPES for c in _NORMAL_FIELDS}
    spec['id'] = _ID_TYPES
    cols = _read_fields(msg, spec)
    ids = cols['id'].astype(np.uint32)
    _check_unique_ids(ids)
    h = np.stack([cols[c] for c in _NORMAL_FIELDS], axis=1).reshape(-1, 3)
    h = _unit_rows(h, 'h', unit_tol, ids)
    return ids, h


def estimates_to_cloud(header, ids, d, h, l, unit_tol=UNIT_TOL,  # noqa: E741
                       ortho_tol=ORTHO_TOL):
    """Pack line estimates into a ``lines/estimates`` / ``ground_truth/lines`` PointCloud2.

    Layout: height 1, width N (N may be 0), little-endian, packed: FLOAT64 ``dx dy dz``
    (unit direction d), ``hx hy hz`` (unit normal h), ``l`` (depth > 0), UINT32 ``id``.

    :param header: std_msgs/Header (camera optical frame).
    :param ids: (N,) unique uint32-range integers.
    :param d: (N, 3) directions, unit within ``unit_tol`` (normalised before packing).
    :param h: (N, 3) normals, unit within ``unit_tol`` (normalised before packing).
    :param l: (N,) depths, finite and > 0.
    :param unit_tol: tolerance on ``abs(norm - 1)``.
    :param ortho_tol: tolerance on ``abs(dot(d, h))`` (checked after normalisation; the
        vectors are not re-orthogonalised).
    :returns: sensor_msgs/PointCloud2.
    :raises ValueError: on bad shapes, non-finite values, non-unit/zero vectors,
        non-orthogonal d and h, non-positive depth, or duplicate/out-of-range ids.
    """
    unit_tol = _check_tol(unit_tol, 'unit_tol')
    ortho_tol = _check_tol(ortho_tol, 'ortho_tol')
    fast = _pack_estimates(header, ids, d, h, l, unit_tol, ortho_tol)
    if fast is not None:
        return fast
    ids, d, h, depth = _validate_estimates(ids, d, h, l, unit_tol, ortho_tol)
    cols = [(c, d[:, k]) for k, c in enumerate(_EST_FIELDS[0:3])]
    cols += [(c, h[:, k]) for k, c in enumerate(_EST_FIELDS[3:6])]
    cols.append(('l', depth))
    return _build_cloud(header, ids, cols)


def cloud_to_estimates(msg, unit_tol=UNIT_TOL, ortho_tol=ORTHO_TOL):
    """Parse a ``lines/estimates`` / ``ground_truth/lines`` PointCloud2.

    See :func:`estimates_to_cloud` for the layout and :func:`cloud_to_normals` for the
    parsing rules (lookup by name, FLOAT32 accepted for float fields, endianness,
    ``row_step``).

    :returns: ``(ids, d, h, l)``: uint32 ``(N,)``, float64 ``(N, 3)`` unit directions,
        float64 ``(N, 3)`` unit normals, float64 ``(N,)`` depths.
    :raises ValueError: as :func:`cloud_to_normals`, plus non-orthogonal d/h (beyond
        ``ortho_tol``) and depths that are not finite and > 0.
    """
    spec = {c: _FLOAT_TYPES for c in _EST_FIELDS}
    spec['id'] = _ID_TYPES
    cols = _read_fields(msg, spec)
    d = np.stack([cols[c] for c in _EST_FIELDS[0:3]], axis=1).reshape(-1, 3)
    h = np.stack([cols[c] for c in _EST_FIELDS[3:6]], axis=1).reshape(-1, 3)
    return _validate_estimates(cols['id'], d, h, cols['l'], unit_tol, ortho_tol)


# --------------------------------------------------------------------------------------------
# Odometry, time
# --------------------------------------------------------------------------------------------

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


def odom_pose(msg, unit_tol=UNIT_TOL):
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


def stamp_to_sec(stamp):
    """Convert a builtin_interfaces/Time to float seconds ``sec + nanosec * 1e-9``.

    Note that float64 has ~0.2 us resolution at current epoch times.

    :raises ValueError: if ``nanosec`` is outside ``[0, 1e9)``.
    """
    sec, nsec = int(stamp.sec), int(stamp.nanosec)
    if not 0 <= nsec < _NSEC_PER_SEC:
        raise ValueError(f'stamp nanosec {nsec} outside [0, 1e9)')
    return sec + nsec * 1e-9


def sec_to_stamp(t):
    """Convert float seconds to a builtin_interfaces/Time.

    ``sec = floor(t)`` and ``nanosec`` is the rounded fractional part, always in
    ``[0, 1e9)`` (so ``-0.25`` becomes ``sec=-1, nanosec=750000000``); a fraction rounding
    up to 1e9 ns carries into ``sec``.

    :raises ValueError: if ``t`` is non-finite or ``sec`` does not fit in int32.
    """
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f'time {t!r} is not finite')
    sec = math.floor(t)
    nsec = int(round((t - sec) * _NSEC_PER_SEC))
    if nsec >= _NSEC_PER_SEC:
        sec += 1
        nsec -= _NSEC_PER_SEC
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise ValueError(f'time {t!r} s out of the int32 seconds range')
    return Time(sec=int(sec), nanosec=int(nsec))


# --------------------------------------------------------------------------------------------
# Visualisation
# --------------------------------------------------------------------------------------------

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


def _positive(value, name):
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f'{name} must be finite and > 0, got {value!r}')
    return value


def lines_to_markers(header, ids, d, h, l, ns, rgba, half_length=1.0,  # noqa: E741
                     line_width=0.01, marker_id=0, unit_tol=UNIT_TOL, ortho_tol=ORTHO_TOL):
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


# --------------------------------------------------------------------------------------------
# Diagnostics, commands
# --------------------------------------------------------------------------------------------

def _level_byte(level):
    if isinstance(level, (bytes, bytearray)):
        if len(level) != 1:
            raise ValueError(f'diagnostic level must be a single byte, got {level!r}')
        value = level[0]
    elif isinstance(level, (int, np.integer)) and not isinstance(level, (bool, np.bool_)):
        value = int(level)
    else:
        raise ValueError(f'diagnostic level must be an int or 1-byte bytes, got {level!r}')
    if value not in (0, 1, 2, 3):
        raise ValueError(f'diagnostic level must be OK/WARN/ERROR/STALE (0..3), got {value}')
    return bytes([value])


def _format_value(value):
    """Format a diagnostic value: floats with '%.6g', sequences element-wise."""
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return '%.6g' % float(value)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_format_value(v) for v in value) + ']'
    return str(value)


def diagnostic_status(name, level, message, values=None, hardware_id=''):
    """Build a diagnostic_msgs/DiagnosticStatus.

    :param level: ``DiagnosticStatus.OK/WARN/ERROR/STALE`` (1-byte bytes) or int 0..3.
    :param values: dict whose keys become KeyValue keys (``str(key)``) and values are
        formatted as strings: floats with ``'%.6g'``, ints/bools/str as is, lists, tuples
        and arrays element-wise as ``'[a, b]'``. Non-finite floats print as nan/inf.
    :raises ValueError: on an invalid level.
    """
    kv = [KeyValue(key=str(k), value=_format_value(v)) for k, v in (values or {}).items()]
    return DiagnosticStatus(level=_level_byte(level), name=str(name), message=str(message),
                            hardware_id=str(hardware_id), values=kv)


def status_array(header, name, hardware_id, per_line, level=None, message='', values=None):
    """Build a DiagnosticArray: one summary status followed by one status per line.

    The summary status is named ``name`` and carries ``num_lines`` plus ``values``. Each
    entry of ``per_line`` is a dict; the reserved keys ``'level'`` (default OK) and
    ``'message'`` (default '') set that status' level and message, all other keys become
    values. The per-line status is named ``'<name>/line_<id>'`` when the entry has an
    ``'id'`` key, else ``'<name>/line#<index>'``.

    :param level: summary level; ``None`` means the maximum of the per-line levels (OK if
        there are none).
    :raises ValueError: on invalid levels or a header that is not a std_msgs/Header.
    """
    _check_header(header)
    statuses = []
    for i, entry in enumerate(per_line):
        entry = dict(entry)
        lvl = entry.pop('level', DiagnosticStatus.OK)
        msg = entry.pop('message', '')
        label = f'line_{entry["id"]}' if 'id' in entry else f'line#{i}'
        statuses.append(diagnostic_status(f'{name}/{label}', lvl, msg, entry, hardware_id))
    if level is None:
        level = max((s.level[0] for s in statuses), default=0)
    summary_values = {'num_lines': len(statuses)}
    summary_values.update(values or {})
    summary = diagnostic_status(name, level, message, summary_values, hardware_id)
    return DiagnosticArray(header=header, status=[summary] + statuses)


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


# --- images ------------------------------------------------------------------------------

#: Supported sensor_msgs/Image encodings -> (dtype, channels).
IMAGE_ENCODINGS = {'mono8': (np.uint8, 1), 'mono16': (np.uint16, 1),
                   'bgr8': (np.uint8, 3), 'rgb8': (np.uint8, 3)}


def image_to_gray(msg):
    """Return a sensor_msgs/Image as a uint8 grey image (H, W), without cv_bridge.

    Supports mono8, bgr8, rgb8 and mono16 (scaled by 1/256), honouring ``step`` padding and
    ``is_bigendian``. Raises ValueError for other encodings or inconsistent sizes.
    """
    enc = msg.encoding
    if enc not in IMAGE_ENCODINGS:
        raise ValueError(f'unsupported image encoding {enc!r}; supported: '
                         f'{", ".join(IMAGE_ENCODINGS)}')
    dtype, ch = IMAGE_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    if h <= 0 or w <= 0:
        raise ValueError(f'image has no pixels ({w}x{h})')
    if step < w * ch * itemsize:
        raise ValueError(f'image step {step} is smaller than width * pixel size '
                         f'({w * ch * itemsize})')
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if data.size != h * step:
        raise ValueError(f'image data has {data.size} bytes, expected height * step = '
                         f'{h * step}')
    rows = data.reshape(h, step)[:, :w * ch * itemsize]
    dt = np.dtype(dtype).newbyteorder('>' if msg.is_bigendian else '<')
    img = np.ascontiguousarray(rows).view(dt).reshape(h, w, ch)
    if enc == 'mono16':
        return (img[..., 0] >> 8).astype(np.uint8)
    if ch == 1:
        return img[..., 0].copy()
    b, g, r = (img[..., 0], img[..., 1], img[..., 2]) if enc == 'bgr8' else \
        (img[..., 2], img[..., 1], img[..., 0])
    # ITU-R BT.601 luma, as cv2.cvtColor(..., COLOR_BGR2GRAY)
    return np.clip(0.114 * b + 0.587 * g + 0.299 * r + 0.5, 0, 255).astype(np.uint8)


def gray_to_image(header, img):
    """Return a mono8 sensor_msgs/Image of a uint8 (H, W) array."""
    from sensor_msgs.msg import Image
    img = np.ascontiguousarray(img)
    if img.dtype != np.uint8 or img.ndim != 2:
        raise ValueError(f'expected a uint8 (H, W) image, got {img.dtype} {img.shape}')
    msg = Image(header=header, height=img.shape[0], width=img.shape[1], encoding='mono8',
                is_bigendian=0, step=img.shape[1])
    msg.data = img.tobytes()
    return msg


def camera_info_to_kd(msg):
    """Return (K (3, 3), D (5,), (width, height)) of a sensor_msgs/CameraInfo (plumb_bob)."""
    K = np.asarray(msg.k, float).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1:
        raise ValueError('camera_info K is not a valid pinhole matrix (fx, fy > 0, K[2,2] = 1)')
    model = msg.distortion_model or 'plumb_bob'
    D = np.asarray(msg.d, float)
    if model not in ('plumb_bob', 'none', '') or D.size not in (0, 4, 5):
        raise ValueError(f'unsupported distortion model {model!r} with {D.size} coefficients '
                         '(plumb_bob with 4 or 5 is supported)')
    if not np.all(np.isfinite(D)):
        raise ValueError('camera_info D contains non-finite values')
    D = np.concatenate([D, np.zeros(5 - D.size)])
    if msg.width <= 0 or msg.height <= 0:
        raise ValueError('camera_info has no image size')
    return K, D, (int(msg.width), int(msg.height))


def kd_to_camera_info(header, K, D, size):
    """Return a plumb_bob sensor_msgs/CameraInfo for intrinsics K, distortion D, (w, h)."""
    from sensor_msgs.msg import CameraInfo
    K = np.asarray(K, float).reshape(3, 3)
    P = np.hstack([K, np.zeros((3, 1))])
    return CameraInfo(header=header, width=int(size[0]), height=int(size[1]),
                      distortion_model='plumb_bob', d=[float(x) for x in np.ravel(D)],
                      k=K.ravel().tolist(), r=np.eye(3).ravel().tolist(),
                      p=P.ravel().tolist())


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
