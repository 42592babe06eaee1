"""PointCloud2 layouts of the package: lines/normals, lines/estimates and ground truth.

With fast paths for the few lines per message of one camera.
"""

import math
import struct

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from ...core.kernels import MAX_LINES
from .checks import (_as_ids, _as_scalar_column, _as_vec3, _check_depth, _check_finite,
                     _check_header, _check_tol, _check_unique_ids, _id_hint, _unit_rows)


#: Default tolerance on ``abs(norm - 1)`` for vectors in messages that must be unit length.
#: Looser than the core's geometry.UNIT_TOL (1e-6) on purpose: other publishers' normals
#: may come as FLOAT32 fields; accepted vectors are renormalized before they reach the core.
MSG_UNIT_TOL = 1e-3
#: Default tolerance on ``abs(dot(d, h))`` for direction/normal orthogonality.
MSG_ORTHO_TOL = 1e-3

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
_SEGMENT_FIELDS = ('x0', 'y0', 'x1', 'y1')
_EST_FIELDS = ('dx', 'dy', 'dz', 'hx', 'hy', 'hz', 'l')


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
    if not _depths_ok(d, h, l, ortho_tol):
        return None
    flat = []
    for a, b, li, i in zip(d, h, l, ids):
        flat += (*a, *b, li, i)
    return PointCloud2(header=header, height=1, width=n, fields=_fields(_EST_LAYOUT),
                       is_bigendian=False, point_step=60, row_step=60 * n,
                       data=struct.pack('<' + 'dddddddI' * n, *flat), is_dense=True)


def _depths_ok(d, h, depth, ortho_tol):
    """Tell whether every depth is finite and > 0 and every d is orthogonal to its h."""
    for a, b, li in zip(d, h, depth):
        if not (li > 0.0 and math.isfinite(li)
                and abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) <= ortho_tol):
            return False
    return True


def _own_rows(msg, layout, fmt):
    """Return the points of a cloud in the package's own ``layout`` as struct tuples, or None."""
    if not isinstance(msg, PointCloud2) or msg.height != 1 or msg.is_bigendian:
        return None
    n, step = msg.width, struct.calcsize(fmt)
    if (n > MAX_LINES or msg.point_step != step or msg.row_step != step * n
            or tuple((f.name, f.offset, f.datatype, f.count) for f in msg.fields) != layout):
        return None
    data = memoryview(msg.data).cast('B')
    if len(data) != step * n:
        return None
    return list(struct.iter_unpack(fmt, data))


def _parse_normals(msg, unit_tol):
    """:func:`cloud_to_normals` for the package's own layout, or None."""
    rows = _own_rows(msg, _NORMALS_LAYOUT, '<dddI')
    if rows is None:
        return None
    n = len(rows)
    ids = [r[3] for r in rows]
    h = _unit_floats([r[:3] for r in rows], unit_tol)
    if h is None or len(set(ids)) != n:
        return None
    return np.array(ids, np.uint32), np.array(h, float).reshape(n, 3)


def _parse_estimates(msg, unit_tol, ortho_tol):
    """:func:`cloud_to_estimates` for the package's own layout, or None."""
    rows = _own_rows(msg, _EST_LAYOUT, '<dddddddI')
    if rows is None:
        return None
    n = len(rows)
    ids = [r[7] for r in rows]
    d = _unit_floats([r[0:3] for r in rows], unit_tol)
    h = _unit_floats([r[3:6] for r in rows], unit_tol)
    depth = [r[6] for r in rows]
    if d is None or h is None or len(set(ids)) != n or not _depths_ok(d, h, depth, ortho_tol):
        return None
    return (np.array(ids, np.uint32), np.array(d, float).reshape(n, 3),
            np.array(h, float).reshape(n, 3), np.array(depth, float))


def normals_to_cloud(header, ids, h, unit_tol=MSG_UNIT_TOL):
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


def segments_to_cloud(header, ids, endpoints):
    """Pack tracked segments into a ``lines/segments`` PointCloud2.

    Layout: height 1, width N, packed little-endian: FLOAT64 ``x0 y0 x1 y1`` = segment end
    points in pixels of the image as received (raw, distorted), UINT32 ``id`` = track id (the
    same ids as the matching ``lines/normals``).

    :param ids: (N,) unique non-negative integers < 2**32; ``endpoints``: (N, 2, 2) finite.
    :raises ValueError: on bad shapes, non-finite values or bad ids.
    """
    ids = _as_ids(ids)
    e = np.asarray(endpoints, dtype=float).reshape(-1, 4) if len(ids) else np.zeros((0, 4))
    if e.shape != (len(ids), 4):
        raise ValueError(f'endpoints must have shape ({len(ids)}, 2, 2), got '
                         f'{np.shape(endpoints)}')
    _check_finite(e, 'endpoints', ids)
    return _build_cloud(header, ids, [(c, e[:, k]) for k, c in enumerate(_SEGMENT_FIELDS)])


def cloud_to_segments(msg):
    """Parse a ``lines/segments`` PointCloud2: (ids (N,) uint32, endpoints (N, 2, 2))."""
    spec = {c: _FLOAT_TYPES for c in _SEGMENT_FIELDS}
    spec['id'] = _ID_TYPES
    cols = _read_fields(msg, spec)
    ids = np.asarray(cols['id']).astype(np.uint32)
    e = np.stack([np.asarray(cols[c], float) for c in _SEGMENT_FIELDS], 1).reshape(-1, 2, 2)
    return ids, e


def cloud_to_normals(msg, unit_tol=MSG_UNIT_TOL):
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


def estimates_to_cloud(header, ids, d, h, l, unit_tol=MSG_UNIT_TOL,  # noqa: E741
                       ortho_tol=MSG_ORTHO_TOL):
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


def cloud_to_estimates(msg, unit_tol=MSG_UNIT_TOL, ortho_tol=MSG_ORTHO_TOL):
    """Parse a ``lines/estimates`` / ``ground_truth/lines`` PointCloud2.

    See :func:`estimates_to_cloud` for the layout and :func:`cloud_to_normals` for the
    parsing rules (lookup by name, FLOAT32 accepted for float fields, endianness,
    ``row_step``).

    :returns: ``(ids, d, h, l)``: uint32 ``(N,)``, float64 ``(N, 3)`` unit directions,
        float64 ``(N, 3)`` unit normals, float64 ``(N,)`` depths.
    :raises ValueError: as :func:`cloud_to_normals`, plus non-orthogonal d/h (beyond
        ``ortho_tol``) and depths that are not finite and > 0.
    """
    unit_tol = _check_tol(unit_tol, 'unit_tol')
    ortho_tol = _check_tol(ortho_tol, 'ortho_tol')
    fast = _parse_estimates(msg, unit_tol, ortho_tol)
    if fast is not None:
        return fast
    spec = {c: _FLOAT_TYPES for c in _EST_FIELDS}
    spec['id'] = _ID_TYPES
    cols = _read_fields(msg, spec)
    d = np.stack([cols[c] for c in _EST_FIELDS[0:3]], axis=1).reshape(-1, 3)
    h = np.stack([cols[c] for c in _EST_FIELDS[3:6]], axis=1).reshape(-1, 3)
    return _validate_estimates(cols['id'], d, h, cols['l'], unit_tol, ortho_tol)
