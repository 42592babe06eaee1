"""Tests for active_sfm_lines.ros.msgs (message <-> numpy conversions)."""

import importlib.util
import math
import os
import struct
import subprocess
import sys

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from active_sfm_lines.ros import msgs

F32, F64, U32, I32 = PointField.FLOAT32, PointField.FLOAT64, PointField.UINT32, PointField.INT32
_STRUCT = {F32: 'f', F64: 'd', U32: 'I', I32: 'i', PointField.UINT8: 'B'}


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

def header(frame='cam_optical', sec=12, nanosec=345):
    """Return a Header in the camera optical frame."""
    return Header(frame_id=frame, stamp=Time(sec=sec, nanosec=nanosec))


def unit(rng, n):
    """Return n random unit vectors, shape (n, 3)."""
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_lines(rng, n):
    """Lines from a random point p and direction d: h = (p x d)/|p x d|, l = |p x d|."""
    d = unit(rng, n)
    p = rng.uniform(-3.0, 3.0, size=(n, 3))
    m = np.cross(p, d)
    depth = np.linalg.norm(m, axis=1)
    h = m / depth[:, None]
    ids = rng.choice(10_000, size=n, replace=False).astype(np.uint32)
    return ids, d, h, depth, p


def roundtrip_cdr(msg):
    """Serialise to CDR and back: proves every field has a publishable type."""
    return deserialize_message(serialize_message(msg), type(msg))


def hand_cloud(fields, points, point_step, big_endian=False, height=1, row_pad=0,
               pad_byte=b'\xff', row_step=None, extra=b''):
    """Build a PointCloud2 with struct (independently of the module under test).

    :param fields: list of (name, offset, datatype).
    :param points: list of dicts name -> value, height*width of them, row-major.
    """
    end = '>' if big_endian else '<'
    width = len(points) // height if height else 0
    rows = []
    for r in range(height):
        row = b''
        for pt in points[r * width:(r + 1) * width]:
            buf = bytearray(pad_byte * point_step)
            for name, offset, dt in fields:
                code = _STRUCT.get(dt)
                if name not in pt or code is None \
                        or offset + struct.calcsize(code) > point_step:
                    continue  # leave padding bytes where a field cannot be packed
                value = pt[name] if code in 'fd' else int(round(pt[name]))
                struct.pack_into(end + code, buf, offset, value)
            row += bytes(buf)
        rows.append(row + pad_byte * row_pad)
    step = width * point_step + row_pad if row_step is None else row_step
    return PointCloud2(
        header=header(), height=height, width=width,
        fields=[PointField(name=n, offset=o, datatype=t, count=1) for n, o, t in fields],
        is_bigendian=big_endian, point_step=point_step, row_step=step,
        data=b''.join(rows) + extra, is_dense=True)


# A deliberately scrambled layout: id first, padding, z, a foreign field, x, y, tail padding.
SCRAMBLED = [('id', 0, U32), ('z', 8, F64), ('rgb', 16, F32), ('x', 20, F64), ('y', 28, F64)]
SCRAMBLED_STEP = 44


def normal_points(ids, h):
    """Return hand_cloud points for a normals cloud (plus a foreign rgb field)."""
    return [{'id': int(i), 'x': v[0], 'y': v[1], 'z': v[2], 'rgb': 1.5} for i, v in zip(ids, h)]


def good_normals_cloud(**kw):
    """Return a valid scrambled-layout normals cloud and its ids and normals."""
    ids = [7, 3, 11]
    h = unit(np.random.default_rng(5), 3)
    return hand_cloud(SCRAMBLED, normal_points(ids, h), SCRAMBLED_STEP, **kw), ids, h


EST_FIELDS = [('l', 0, F64), ('id', 8, U32), ('hz', 12, F64), ('hy', 20, F64),
              ('hx', 28, F64), ('dz', 36, F64), ('dy', 44, F64), ('dx', 52, F64)]
EST_STEP = 64


def est_points(ids, d, h, depth):
    """Return hand_cloud points for an estimates cloud."""
    return [{'id': int(i), 'dx': a[0], 'dy': a[1], 'dz': a[2], 'hx': b[0], 'hy': b[1],
             'hz': b[2], 'l': c} for i, a, b, c in zip(ids, d, h, depth)]


def est_cloud(ids, d, h, depth, fields=EST_FIELDS, step=EST_STEP):
    """Return an estimates cloud built by hand with a non-default field order."""
    return hand_cloud(fields, est_points(ids, d, h, depth), step)


# --------------------------------------------------------------------------------------------
# lines/normals
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('n', [0, 1, 3])
def test_normals_round_trip(n):
    """Writer then parser (through CDR) returns the normalised input."""
    rng = np.random.default_rng(n)
    ids = rng.choice(2 ** 32, size=n, replace=False).astype(np.uint64)
    h_true = unit(rng, n)
    h_in = h_true * (1.0 + rng.uniform(-5e-4, 5e-4, size=(n, 1)))  # within unit_tol
    msg = msgs.normals_to_cloud(header(), ids, h_in)
    assert msg.height == 1 and msg.width == n
    assert msg.header.frame_id == 'cam_optical'
    assert len(msg.data) == msg.row_step == n * msg.point_step
    assert {f.name: f.datatype for f in msg.fields} == {'x': F64, 'y': F64, 'z': F64,
                                                        'id': U32}
    ids_out, h_out = msgs.cloud_to_normals(roundtrip_cdr(msg))
    assert ids_out.dtype == np.uint32 and ids_out.shape == (n,)
    assert h_out.dtype == np.float64 and h_out.shape == (n, 3)
    np.testing.assert_array_equal(ids_out, ids)
    np.testing.assert_allclose(h_out, h_true, rtol=0, atol=1e-12)
    if n:
        np.testing.assert_allclose(np.linalg.norm(h_out, axis=1), 1.0, rtol=0, atol=1e-14)


def test_normals_writer_layout_is_little_endian_and_exact():
    """Writer bytes decode with struct at the advertised offsets."""
    h = np.array([[0.0, 0.6, 0.8], [1.0, 0.0, 0.0]])
    msg = msgs.normals_to_cloud(header(), [5, 4294967295], h)
    assert msg.is_bigendian is False
    offs = {f.name: f.offset for f in msg.fields}
    raw = bytes(msg.data)
    for k in range(2):
        base = k * msg.point_step
        xyz = [struct.unpack_from('<d', raw, base + offs[c])[0] for c in 'xyz']
        assert xyz == pytest.approx(h[k], abs=1e-15)
        assert struct.unpack_from('<I', raw, base + offs['id'])[0] == [5, 4294967295][k]


def test_normals_field_order_and_padding_independent():
    """Fields are found by name, whatever their order, offsets and padding."""
    msg, ids, h = good_normals_cloud()
    ids_out, h_out = msgs.cloud_to_normals(msg)
    np.testing.assert_array_equal(ids_out, ids)
    np.testing.assert_allclose(h_out, h, rtol=0, atol=1e-12)


def test_normals_float32_accepted():
    """FLOAT32 x y z are accepted and returned as float64."""
    h = unit(np.random.default_rng(1), 4)
    fields = [('x', 0, F32), ('y', 4, F32), ('z', 8, F32), ('id', 12, U32)]
    msg = hand_cloud(fields, normal_points(range(4), h), 16)
    ids_out, h_out = msgs.cloud_to_normals(msg)
    assert h_out.dtype == np.float64
    np.testing.assert_allclose(h_out, h, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(h_out, axis=1), 1.0, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(ids_out, [0, 1, 2, 3])


def test_normals_big_endian():
    """The is_bigendian flag is honoured (and matters)."""
    msg, ids, h = good_normals_cloud(big_endian=True)
    ids_out, h_out = msgs.cloud_to_normals(msg)
    np.testing.assert_array_equal(ids_out, ids)
    np.testing.assert_allclose(h_out, h, rtol=0, atol=1e-12)
    assert ids_out.dtype.byteorder in ('=', '|') and h_out.dtype.isnative
    # Control: the same bytes read as little-endian are garbage and must be rejected.
    msg.is_bigendian = False
    with pytest.raises(ValueError):
        msgs.cloud_to_normals(msg)


def test_normals_organised_cloud_with_row_padding():
    """An organised cloud (height 2, padded rows) is flattened row-major via row_step."""
    h = unit(np.random.default_rng(2), 6)
    msg = hand_cloud(SCRAMBLED, normal_points(range(10, 16), h), SCRAMBLED_STEP, height=2,
                     row_pad=12)
    assert msg.row_step == 3 * SCRAMBLED_STEP + 12
    ids_out, h_out = msgs.cloud_to_normals(msg)
    np.testing.assert_array_equal(ids_out, np.arange(10, 16))
    np.testing.assert_allclose(h_out, h, rtol=0, atol=1e-12)


def test_normals_unit_tol_normalises_within_and_is_configurable():
    """Norms within unit_tol are normalised, beyond it rejected."""
    msg = hand_cloud(SCRAMBLED, normal_points([1], [[0.0, 0.0, 1.0009]]), SCRAMBLED_STEP)
    _, h_out = msgs.cloud_to_normals(msg)
    np.testing.assert_allclose(h_out, [[0.0, 0.0, 1.0]], rtol=0, atol=1e-15)
    msg = hand_cloud(SCRAMBLED, normal_points([1], [[0.0, 0.0, 1.002]]), SCRAMBLED_STEP)
    with pytest.raises(ValueError, match='unit length'):
        msgs.cloud_to_normals(msg)
    _, h_out = msgs.cloud_to_normals(msg, unit_tol=1e-2)
    np.testing.assert_allclose(h_out, [[0.0, 0.0, 1.0]], rtol=0, atol=1e-15)


def _replace_field(fields, name, new):
    return [new if f[0] == name else f for f in fields]


@pytest.mark.parametrize('fields,step,match', [
    ([f for f in SCRAMBLED if f[0] != 'z'], SCRAMBLED_STEP, "missing field 'z'"),
    ([f for f in SCRAMBLED if f[0] != 'id'], SCRAMBLED_STEP, "missing field 'id'"),
    (_replace_field(SCRAMBLED, 'x', ('x', 20, I32)), SCRAMBLED_STEP,
     "'x' has datatype INT32"),
    (_replace_field(SCRAMBLED, 'id', ('id', 0, F32)), SCRAMBLED_STEP,
     "'id' has datatype FLOAT32"),
    (_replace_field(SCRAMBLED, 'id', ('id', 0, 42)), SCRAMBLED_STEP,
     "'id' has datatype unknown"),
    (SCRAMBLED + [('x', 36, F64)], SCRAMBLED_STEP, "duplicate field 'x'"),
    (_replace_field(SCRAMBLED, 'y', ('y', 40, F64)), SCRAMBLED_STEP,
     "'y'.*does not fit in point_step"),
])
def test_normals_reject_bad_fields(fields, step, match):
    """Missing, mistyped, duplicate or overflowing fields are rejected."""
    h = unit(np.random.default_rng(3), 2)
    msg = hand_cloud(fields, normal_points([1, 2], h), step)
    with pytest.raises(ValueError, match=match):
        msgs.cloud_to_normals(msg)


def test_normals_reject_field_count():
    """A field with count != 1 is rejected."""
    msg, _, _ = good_normals_cloud()
    msg.fields[1].count = 3
    with pytest.raises(ValueError, match="'z' has count 3"):
        msgs.cloud_to_normals(msg)


@pytest.mark.parametrize('mutate,match', [
    (lambda m: setattr(m, 'data', bytes(m.data)[:-1]), 'data length'),
    (lambda m: setattr(m, 'data', bytes(m.data) + b'\0'), 'data length'),
    (lambda m: setattr(m, 'width', m.width + 1), 'row_step'),
    (lambda m: (setattr(m, 'width', m.width + 1),
                setattr(m, 'row_step', m.row_step + m.point_step)), 'data length'),
    (lambda m: setattr(m, 'row_step', 0), 'row_step'),
    (lambda m: setattr(m, 'height', 2), 'data length'),
])
def test_normals_reject_inconsistent_size(mutate, match):
    """Data length inconsistent with height, width, point_step, row_step is rejected."""
    msg, _, _ = good_normals_cloud()
    mutate(msg)
    with pytest.raises(ValueError, match=match):
        msgs.cloud_to_normals(msg)


@pytest.mark.parametrize('bad,match', [
    ([math.nan, 0.0, 1.0], 'non-finite'),
    ([0.0, math.inf, 1.0], 'non-finite'),
    ([0.0, 0.0, -math.inf], 'non-finite'),
    ([0.0, 0.0, 0.0], 'zero-norm'),
    ([0.0, 0.0, 0.99], 'unit length'),
    ([3.0, 4.0, 0.0], 'unit length'),
])
def test_normals_reject_bad_values(bad, match):
    """Non-finite, zero and non-unit normals are rejected."""
    h = [[1.0, 0.0, 0.0], bad]
    msg = hand_cloud(SCRAMBLED, normal_points([1, 2], h), SCRAMBLED_STEP)
    with pytest.raises(ValueError, match=match) as info:
        msgs.cloud_to_normals(msg)
    assert 'id 2' in str(info.value)  # the offending line is identified


def test_normals_reject_duplicate_ids():
    """Duplicate ids in a cloud are rejected and named."""
    msg = hand_cloud(SCRAMBLED, normal_points([4, 9, 4], unit(np.random.default_rng(0), 3)),
                     SCRAMBLED_STEP)
    with pytest.raises(ValueError, match=r'duplicate ids: \[4\]'):
        msgs.cloud_to_normals(msg)


def test_normals_reject_not_a_cloud():
    """A message of another type is rejected."""
    with pytest.raises(ValueError, match='PointCloud2'):
        msgs.cloud_to_normals(Odometry())


@pytest.mark.parametrize('ids,h,match', [
    ([1, 2], np.zeros((2, 2)), 'shape'),
    ([1, 2], np.eye(3), 'shape'),
    ([[1, 2]], np.eye(3)[:2], '1-D'),
    ([1, -2], np.eye(3)[:2], 'uint32 range'),
    ([1, 2 ** 32], np.eye(3)[:2], 'uint32 range'),
    ([1.0, 2.0], np.eye(3)[:2], 'integers'),
    ([5, 5], np.eye(3)[:2], 'duplicate ids'),
    ([1, 2], [[1.0, 0.0, 0.0], [math.nan, 0.0, 1.0]], 'non-finite'),
    ([1, 2], [[1.0, 0.0, 0.0], [0.0, 0.0, 1.1]], 'unit length'),
    ([1, 2], [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], 'zero-norm'),
    ([1, 2], [['a', 'b', 'c'], [0.0, 0.0, 1.0]], 'numeric'),
])
def test_normals_writer_rejects(ids, h, match):
    """The writer validates ids and normals too."""
    with pytest.raises(ValueError, match=match):
        msgs.normals_to_cloud(header(), ids, h)


def test_writer_rejects_bad_header_and_tolerance():
    """Bad header type and tolerances are rejected."""
    with pytest.raises(ValueError, match='Header'):
        msgs.normals_to_cloud('cam', [1], [[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match='unit_tol'):
        msgs.normals_to_cloud(header(), [1], [[1.0, 0.0, 0.0]], unit_tol=-1.0)
    with pytest.raises(ValueError, match='unit_tol'):
        msgs.cloud_to_normals(good_normals_cloud()[0], unit_tol=math.nan)


# --------------------------------------------------------------------------------------------
# lines/estimates, ground_truth/lines
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('n', [0, 1, 3])
def test_estimates_round_trip(n):
    """Writer then parser (through CDR) returns the normalised input."""
    rng = np.random.default_rng(100 + n)
    ids, d, h, depth, _ = random_lines(rng, n)
    msg = msgs.estimates_to_cloud(header(), ids, d * 1.0004, h * 0.9997, depth)
    assert msg.height == 1 and msg.width == n and len(msg.data) == n * msg.point_step
    assert sorted(f.name for f in msg.fields) == sorted(
        ['dx', 'dy', 'dz', 'hx', 'hy', 'hz', 'l', 'id'])
    ids_o, d_o, h_o, l_o = msgs.cloud_to_estimates(roundtrip_cdr(msg))
    assert ids_o.dtype == np.uint32 and d_o.shape == h_o.shape == (n, 3) and l_o.shape == (n,)
    assert d_o.dtype == h_o.dtype == l_o.dtype == np.float64
    np.testing.assert_array_equal(ids_o, ids)
    np.testing.assert_allclose(d_o, d, rtol=0, atol=1e-12)
    np.testing.assert_allclose(h_o, h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(l_o, depth, rtol=1e-15, atol=0)


@pytest.mark.parametrize('n', [0, 1, 3, 48])
def test_estimates_fast_parser_equals_the_general_one(n, monkeypatch):
    """The package's own layout takes the struct path, with the general parser's result."""
    rng = np.random.default_rng(200 + n)
    ids, d, h, depth, _ = random_lines(rng, n)
    msg = msgs.estimates_to_cloud(header(), ids, d * 1.0004, h * 0.9997, depth)
    assert msgs.clouds._parse_estimates(msg, 1e-3, 1e-3) is not None
    fast = msgs.cloud_to_estimates(msg)
    monkeypatch.setattr(msgs.clouds, '_parse_estimates', lambda *a: None)
    general = msgs.cloud_to_estimates(msg)
    for a, b in zip(fast, general):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-15, atol=1e-15)
    ids, d, h, depth, _ = random_lines(rng, 49)     # past kernels.MAX_LINES: general only
    big = msgs.estimates_to_cloud(header(), ids, d, h, depth)
    assert msgs.clouds._parse_estimates(big, 1e-3, 1e-3) is None


def test_estimates_field_order_float32_and_big_endian():
    """Scrambled order, FLOAT32 depth and both byte orders are parsed."""
    ids, d, h, depth, _ = random_lines(np.random.default_rng(9), 3)
    fields = _replace_field(EST_FIELDS, 'l', ('l', 0, F32))
    pts = est_points(ids, d, h, depth)
    for big in (False, True):
        msg = hand_cloud(fields, pts, EST_STEP, big_endian=big)
        ids_o, d_o, h_o, l_o = msgs.cloud_to_estimates(msg)
        np.testing.assert_array_equal(ids_o, ids)
        np.testing.assert_allclose(d_o, d, rtol=0, atol=1e-12)
        np.testing.assert_allclose(h_o, h, rtol=0, atol=1e-12)
        np.testing.assert_allclose(l_o, depth, rtol=1e-6, atol=0)
        assert not np.allclose(l_o, depth, rtol=1e-12, atol=0)  # really went via float32


def _est_base():
    ids, d, h, depth, _ = random_lines(np.random.default_rng(11), 3)
    return list(ids), d.copy(), h.copy(), depth.copy()


def _perp(v):
    a = np.cross(v, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 0.1:
        a = np.cross(v, [0.0, 1.0, 0.0])
    return a / np.linalg.norm(a)


def _tilt_d(ids, d, h, depth):
    d[1] = np.cos(0.01) * _perp(h[1]) + np.sin(0.01) * h[1]  # unit, but d.h = 0.01


@pytest.mark.parametrize('mutate,match', [
    (lambda i, d, h, dep: dep.__setitem__(1, 0.0), 'must be > 0'),
    (lambda i, d, h, dep: dep.__setitem__(1, -0.5), 'must be > 0'),
    (lambda i, d, h, dep: dep.__setitem__(1, math.nan), 'non-finite'),
    (lambda i, d, h, dep: dep.__setitem__(1, math.inf), 'non-finite'),
    (lambda i, d, h, dep: d.__setitem__(1, d[1] * 1.01), 'd is not unit'),
    (lambda i, d, h, dep: h.__setitem__(1, h[1] * 0.98), 'h is not unit'),
    (lambda i, d, h, dep: d.__setitem__(1, 0.0), 'd has a zero-norm'),
    (lambda i, d, h, dep: h.__setitem__((1, 2), math.nan), 'h contains non-finite'),
    (_tilt_d, 'not orthogonal'),
    (lambda i, d, h, dep: i.__setitem__(1, i[0]), 'duplicate ids'),
])
def test_estimates_reject_bad_values(mutate, match):
    """Parser, writer and marker builder reject the same bad estimates."""
    ids, d, h, depth = _est_base()
    mutate(ids, d, h, depth)
    with pytest.raises(ValueError, match=match):
        msgs.cloud_to_estimates(est_cloud(ids, d, h, depth))
    with pytest.raises(ValueError, match=match):
        msgs.estimates_to_cloud(header(), ids, d, h, depth)
    with pytest.raises(ValueError, match=match):
        msgs.lines_to_markers(header(), ids, d, h, depth, 'ns', (1, 0, 0, 1))


def test_estimates_orthogonality_tolerance_is_a_parameter():
    """The ortho_tol parameter is honoured both ways."""
    ids, d, h, depth = _est_base()
    _tilt_d(ids, d, h, depth)
    out = msgs.cloud_to_estimates(est_cloud(ids, d, h, depth), ortho_tol=0.02)
    np.testing.assert_allclose(out[1], d, rtol=0, atol=1e-12)
    # Just inside the default tolerance passes.
    ids, d, h, depth = _est_base()
    d[1] = np.cos(9e-4) * _perp(h[1]) + np.sin(9e-4) * h[1]
    msgs.cloud_to_estimates(est_cloud(ids, d, h, depth))


@pytest.mark.parametrize('missing', ['dx', 'hy', 'l', 'id'])
def test_estimates_reject_missing_field(missing):
    """Each required field is checked."""
    ids, d, h, depth = _est_base()
    fields = [f for f in EST_FIELDS if f[0] != missing]
    with pytest.raises(ValueError, match=f"missing field '{missing}'"):
        msgs.cloud_to_estimates(est_cloud(ids, d, h, depth, fields=fields))


def test_estimates_reject_wrong_type_and_length():
    """Wrong datatype and short data are rejected."""
    ids, d, h, depth = _est_base()
    fields = _replace_field(EST_FIELDS, 'l', ('l', 0, U32))
    with pytest.raises(ValueError, match="'l' has datatype UINT32"):
        msgs.cloud_to_estimates(hand_cloud(fields, est_points(ids, d, h, [1, 2, 3]), EST_STEP))
    msg = est_cloud(ids, d, h, depth)
    msg.data = bytes(msg.data)[:-EST_STEP]
    with pytest.raises(ValueError, match='data length'):
        msgs.cloud_to_estimates(msg)


def test_estimates_writer_rejects_shape_mismatch():
    """Arrays of inconsistent lengths are rejected."""
    ids, d, h, depth = _est_base()
    with pytest.raises(ValueError, match=r'l \(depth\) must have shape \(3,\)'):
        msgs.estimates_to_cloud(header(), ids, d, h, depth[:2])
    with pytest.raises(ValueError, match=r'd must have shape \(3, 3\)'):
        msgs.estimates_to_cloud(header(), ids, d[:2], h, depth)


# --------------------------------------------------------------------------------------------
# Odometry and time
# --------------------------------------------------------------------------------------------

def _odom():
    m = Odometry()
    m.header.frame_id, m.child_frame_id = 'odom', 'base_link'
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = 1.0, -2.0, 3.5
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    o = m.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(c) for c in q)
    lin, ang = m.twist.twist.linear, m.twist.twist.angular
    lin.x, lin.y, lin.z = 0.5, -0.25, 0.125
    ang.x, ang.y, ang.z = 0.01, 0.02, -0.3
    return m, q


def test_odom_twist_and_pose():
    """Twist and pose are extracted component by component, q as xyzw."""
    m, q = _odom()
    v, w = msgs.odom_twist(m)
    np.testing.assert_array_equal(v, [0.5, -0.25, 0.125])
    np.testing.assert_array_equal(w, [0.01, 0.02, -0.3])
    assert v.shape == w.shape == (3,) and v.dtype == w.dtype == np.float64
    t, q_out = msgs.odom_pose(m)
    np.testing.assert_array_equal(t, [1.0, -2.0, 3.5])
    np.testing.assert_allclose(q_out, q, rtol=0, atol=1e-15)  # x y z w order
    assert q_out.shape == (4,)


@pytest.mark.parametrize('attr', ['linear.y', 'angular.z'])
def test_odom_twist_rejects_non_finite(attr):
    """A NaN twist component is rejected."""
    m, _ = _odom()
    part, comp = attr.split('.')
    setattr(getattr(m.twist.twist, part), comp, math.nan)
    with pytest.raises(ValueError, match='non-finite'):
        msgs.odom_twist(m)


def test_odom_pose_rejects():
    """Non-finite position, non-unit and zero quaternions are rejected."""
    m, _ = _odom()
    m.pose.pose.position.z = math.inf
    with pytest.raises(ValueError, match='position contains non-finite'):
        msgs.odom_pose(m)
    m, _ = _odom()
    m.pose.pose.orientation.w = 2.0
    with pytest.raises(ValueError, match='quaternion is not unit'):
        msgs.odom_pose(m)
    m, _ = _odom()
    o = m.pose.pose.orientation
    o.x = o.y = o.z = o.w = 0.0
    with pytest.raises(ValueError, match='zero-norm'):
        msgs.odom_pose(m)
    with pytest.raises(ValueError, match='Odometry'):
        msgs.odom_twist(Twist())


def test_stamp_to_sec():
    """Stamps convert to seconds; invalid nanosec is rejected."""
    assert msgs.stamp_to_sec(Time(sec=5, nanosec=250_000_000)) == 5.25
    assert msgs.stamp_to_sec(Time(sec=-1, nanosec=750_000_000)) == -0.25
    with pytest.raises(ValueError, match='nanosec'):
        msgs.stamp_to_sec(Time(sec=0, nanosec=1_000_000_000))


@pytest.mark.parametrize('t,sec,nanosec', [
    (0.0, 0, 0),
    (1.5, 1, 500_000_000),
    (-0.25, -1, 750_000_000),
    (-2.0, -2, 0),
    (0.9999999996, 1, 0),  # rounds up: carry into sec
    (-1e-10, 0, 0),  # -1 s + 1e9 ns carries to 0
    (-1.0000000004, -1, 0),
    (2.000000001, 2, 1),
])
def test_sec_to_stamp_exact(t, sec, nanosec):
    """The stamp is (floor(t), rounded fraction in ns), with carry."""
    s = msgs.sec_to_stamp(t)
    assert isinstance(s, Time)
    assert (s.sec, s.nanosec) == (sec, nanosec)


def test_sec_to_stamp_random_round_trip_and_range():
    """Random times round trip to 1 ns and nanosec stays in [0, 1e9)."""
    rng = np.random.default_rng(0)
    ts = np.concatenate([rng.uniform(-1e4, 1e4, 2000), np.round(rng.uniform(-50, 50, 500)),
                         np.round(rng.uniform(-50, 50, 500)) - 1e-10])
    for t in ts:
        s = msgs.sec_to_stamp(t)
        assert 0 <= s.nanosec < 1_000_000_000
        assert abs(msgs.stamp_to_sec(s) - t) <= 1e-9
    epoch = msgs.sec_to_stamp(1_700_000_000.123456789)
    assert epoch.sec == 1_700_000_000 and abs(epoch.nanosec - 123_456_789) < 500
    assert isinstance(msgs.sec_to_stamp(np.float32(2.5)), Time)


@pytest.mark.parametrize('t,match', [
    (math.nan, 'not finite'), (math.inf, 'not finite'), (-math.inf, 'not finite'),
    (3e9, 'int32'), (-3e9, 'int32'),
])
def test_sec_to_stamp_rejects(t, match):
    """Non-finite and int32-overflowing times are rejected."""
    with pytest.raises(ValueError, match=match):
        msgs.sec_to_stamp(t)


# --------------------------------------------------------------------------------------------
# Markers
# --------------------------------------------------------------------------------------------

def test_lines_to_markers_geometry():
    """Segments are centred at the closest point to the origin, along d, on the line."""
    ids, d, h, depth, p = random_lines(np.random.default_rng(21), 3)
    half = 0.75
    arr = msgs.lines_to_markers(header(), ids, d, h, depth, 'est', (0.1, 0.2, 0.3, 0.9),
                                half_length=half, line_width=0.02)
    arr = roundtrip_cdr(arr)
    assert isinstance(arr, MarkerArray) and len(arr.markers) == 1
    m = arr.markers[0]
    assert m.type == Marker.LINE_LIST and m.action == Marker.ADD
    assert m.ns == 'est' and m.header.frame_id == 'cam_optical'
    assert m.scale.x == pytest.approx(0.02)
    assert (m.color.r, m.color.g, m.color.b, m.color.a) == pytest.approx((0.1, 0.2, 0.3, 0.9))
    assert m.pose.orientation.w == 1.0
    pts = np.array([[q.x, q.y, q.z] for q in m.points])
    assert pts.shape == (6, 3)
    a, b = pts[0::2], pts[1::2]
    mid = 0.5 * (a + b)
    # Closest point to the origin, computed independently from the generating point p.
    closest = p - np.einsum('ij,ij->i', p, d)[:, None] * d
    np.testing.assert_allclose(mid, closest, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.einsum('ij,ij->i', mid, d), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.cross(mid, d), depth[:, None] * h, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b - a, 2 * half * d, rtol=0, atol=1e-9)
    # Both endpoints lie on the true line (through p with direction d).
    for e in (a, b):
        np.testing.assert_allclose(np.cross(e - p, d), 0.0, atol=1e-9)


def test_lines_to_markers_empty_and_rejects():
    """N = 0 gives an empty marker; bad colour and sizes are rejected."""
    arr = msgs.lines_to_markers(header(), [], [], [], [], 'gt', [0, 1, 0, 1])
    assert len(arr.markers) == 1 and len(arr.markers[0].points) == 0
    roundtrip_cdr(arr)
    ids, d, h, depth = _est_base()
    for rgba in ([1, 0, 0], [1, 0, 0, 1.5], [1, 0, math.nan, 1], ['r', 'g', 'b', 'a']):
        with pytest.raises(ValueError, match='rgba'):
            msgs.lines_to_markers(header(), ids, d, h, depth, 'x', rgba)
    for hl in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError, match='half_length'):
            msgs.lines_to_markers(header(), ids, d, h, depth, 'x', (1, 1, 1, 1), half_length=hl)
    with pytest.raises(ValueError, match='line_width'):
        msgs.lines_to_markers(header(), ids, d, h, depth, 'x', (1, 1, 1, 1), line_width=0)


def test_delete_all_marker():
    """DELETEALL marker carries the namespace."""
    m = roundtrip_cdr(msgs.delete_all_marker(header(), 'est'))
    assert m.action == Marker.DELETEALL and m.ns == 'est' and m.header.frame_id == 'cam_optical'


# --------------------------------------------------------------------------------------------
# Diagnostics and twist
# --------------------------------------------------------------------------------------------

def test_diagnostic_status_formatting():
    """Values are formatted as documented; level is bytes."""
    s = msgs.diagnostic_status('est', DiagnosticStatus.WARN, 'hi', {
        'f': 1.23456789, 'i': 3, 'b': True, 's': 'txt', 'f32': np.float32(0.5),
        'lst': [1.0, 2.5e-7], 'arr': np.array([1e-9, 12345678.0]), 'nan': math.nan,
        7: np.int64(-4)}, hardware_id='cam0')
    s = roundtrip_cdr(s)
    assert s.level == DiagnosticStatus.WARN and isinstance(s.level, bytes)
    assert (s.name, s.message, s.hardware_id) == ('est', 'hi', 'cam0')
    assert {kv.key: kv.value for kv in s.values} == {
        'f': '1.23457', 'i': '3', 'b': 'True', 's': 'txt', 'f32': '0.5',
        'lst': '[1, 2.5e-07]', 'arr': '[1e-09, 1.23457e+07]', 'nan': 'nan', '7': '-4'}


@pytest.mark.parametrize('level,expected', [
    (0, b'\x00'), (2, b'\x02'), (np.uint8(3), b'\x03'), (DiagnosticStatus.ERROR, b'\x02')])
def test_diagnostic_level_conversion(level, expected):
    """Int and bytes levels become 1-byte bytes."""
    assert msgs.diagnostic_status('n', level, '', {}).level == expected


@pytest.mark.parametrize('level', [4, -1, True, b'\x00\x01', 'OK', 1.0])
def test_diagnostic_level_rejects(level):
    """Out-of-range or oddly typed levels are rejected."""
    with pytest.raises(ValueError, match='level'):
        msgs.diagnostic_status('n', level, '', {})


def test_status_array():
    """Summary plus per-line statuses with names, levels and values."""
    per_line = [{'id': 4, 'level': DiagnosticStatus.WARN, 'message': 'slow', 'sigma': 0.0123},
                {'id': 9, 'sigma': 1.5}, {'sigma': 2.0, 'level': 1}]
    arr = roundtrip_cdr(msgs.status_array(header(), 'lines', 'cam0', per_line,
                                          message='ok', values={'rate': 29.97}))
    assert isinstance(arr, DiagnosticArray) and arr.header.frame_id == 'cam_optical'
    assert [s.name for s in arr.status] == ['lines', 'lines/line_4', 'lines/line_9',
                                            'lines/line#2']
    assert [s.level for s in arr.status] == [b'\x01', b'\x01', b'\x00', b'\x01']
    assert all(s.hardware_id == 'cam0' for s in arr.status)
    summary = {kv.key: kv.value for kv in arr.status[0].values}
    assert summary == {'num_lines': '3', 'rate': '29.97'} and arr.status[0].message == 'ok'
    line4 = {kv.key: kv.value for kv in arr.status[1].values}
    assert line4 == {'id': '4', 'sigma': '0.0123'} and arr.status[1].message == 'slow'
    assert per_line[0]['level'] == DiagnosticStatus.WARN  # input not mutated
    forced = msgs.status_array(header(), 'lines', '', per_line, level=DiagnosticStatus.ERROR)
    assert forced.status[0].level == DiagnosticStatus.ERROR
    empty = msgs.status_array(header(), 'lines', '', [])
    assert len(empty.status) == 1 and empty.status[0].level == DiagnosticStatus.OK
    with pytest.raises(ValueError, match='level'):
        msgs.status_array(header(), 'lines', '', [{'level': 9}])


def test_twist_msg():
    """Only linear.x, linear.y and angular.z are set."""
    t = roundtrip_cdr(msgs.twist_msg([0.5, -0.25, 0.75], stamped=False))
    assert isinstance(t, Twist)
    assert (t.linear.x, t.linear.y, t.linear.z) == (0.5, -0.25, 0.0)
    assert (t.angular.x, t.angular.y, t.angular.z) == (0.0, 0.0, 0.75)
    assert isinstance(msgs.twist_msg(np.zeros(3), False, header()), Twist)
    ts = roundtrip_cdr(msgs.twist_msg(np.array([1, 2, 3]), stamped=True, header=header()))
    assert isinstance(ts, TwistStamped) and ts.header.frame_id == 'cam_optical'
    assert (ts.twist.linear.x, ts.twist.linear.y, ts.twist.angular.z) == (1.0, 2.0, 3.0)
    assert (ts.twist.linear.z, ts.twist.angular.x, ts.twist.angular.y) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize('v,stamped,hdr,match', [
    ([1, 2], False, None, 'shape'),
    ([[1, 2, 3]], False, None, 'shape'),
    ([1, math.nan, 3], False, None, 'non-finite'),
    ([1, 2, math.inf], True, header(), 'non-finite'),
    ([1, 2, 3], True, None, 'header'),
    ([1, 2, 3], True, 'base_link', 'Header'),
])
def test_twist_msg_rejects(v, stamped, hdr, match):
    """Bad shape, non-finite values and missing header are rejected."""
    with pytest.raises(ValueError, match=match):
        msgs.twist_msg(v, stamped, hdr)


# --------------------------------------------------------------------------------------------
# Module hygiene
# --------------------------------------------------------------------------------------------

def test_module_does_not_import_rclpy():
    """The msgs package stays importable without rclpy (every message family)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    assert importlib.util.find_spec('active_sfm_lines.ros.msgs').origin.startswith(root)
    # by its name (it imports the line limit from core.kernels), from this checkout
    code = ('import sys\n'
            'import active_sfm_lines.ros.msgs\n'
            'import active_sfm_lines.ros.msgs.images\n'
            'bad = sorted(k for k in sys.modules if k.split(".")[0] == "rclpy")\n'
            'assert not bad, bad\n')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [root] + [p for p in [os.environ.get('PYTHONPATH')] if p]))
    subprocess.run([sys.executable, '-c', code], check=True, env=env)


def test_check_fields_active():
    """Generated-message field checks are on (see conftest)."""
    # conftest turns on generated-message type checks unless the caller overrode them;
    # make sure they really are on, otherwise the type checks here are weaker than they look.
    if os.environ.get('ROS_PYTHON_CHECK_FIELDS') != '1':
        pytest.skip('ROS_PYTHON_CHECK_FIELDS overridden by the caller')
    with pytest.raises(AssertionError):
        Time(sec=0, nanosec=-1)
