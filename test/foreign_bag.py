"""A bag written without the package: its own motion, lines, camera, noise and bag writer.

Everything here is numpy and rosbags only (no active_sfm_lines import), so the estimator is
judged on data whose generator it was not tuned to:

* the base follows an analytic planar path (x = 0.06 t, y = 0.25 sin(0.5 t),
  yaw = 0.15 sin(0.4 t)), its body twist differentiated analytically;
* the camera is mounted off the defaults: 0.12 m forward, 0.04 m right of the centre, 0.25 m up,
  pitched 0.1 rad down (so the estimator needs the ``camera_xyz`` / ``camera_rpy`` parameters
  derived here from the rotation matrix, not the package's helper);
* three segments 2 to 3.5 m ahead (vertical, horizontal across, slanted), each normal made the
  way a tracker makes it: both end points projected with a pinhole (fx = fy = 520), pixel noise,
  back-projected, h = r1 x r2 normalised -- not the package's tangent-plane noise;
* odometry at 50 Hz with stamp jitter, relative noise plus an additive floor (not the package's
  purely relative model); normals at 25 Hz, offset from the odometry;
* the ground truth (estimates layout) and the bag itself written with rosbags' Writer.
"""

import struct

import numpy as np

K = np.array([[520.0, 0, 330.0], [0, 520.0, 245.0], [0, 0, 1]])
CAMERA_XYZ = (0.12, -0.04, 0.25)
PITCH_DOWN = 0.1
SEGMENTS = np.array([                       # world (= odom at t 0) end points, z up
    [[2.6, 0.35, 0.05], [2.6, 0.35, 0.7]],
    [[3.4, -0.6, 0.55], [3.4, 0.7, 0.55]],
    [[2.1, -0.5, 0.1], [2.5, 0.2, 0.75]],
])
IDS = (4, 9, 17)
#: the faults :func:`write_foreign_bag` can add
FAULTS = ('signs', 'drops', 'missing', 'clutter')
#: an edge the tracker may jump to (``jump``): a fourth segment, never tracked on its own
OTHER_EDGE = np.array([[2.9, -0.3, 0.2], [2.9, 0.5, 0.35]])


def base_pose(t):
    """Analytic planar pose (x, y, yaw) of base_link in odom."""
    return 0.06 * t, 0.25 * np.sin(0.5 * t), 0.15 * np.sin(0.4 * t)


def base_twist(t):
    """Body twist (vx, vy, wz) in base_link: the pose's derivative rotated into the body."""
    _, _, yaw = base_pose(t)
    xd, yd, wz = 0.06 + 0 * t, 0.125 * np.cos(0.5 * t), 0.06 * np.cos(0.4 * t)
    c, s = np.cos(yaw), np.sin(yaw)
    return c * xd + s * yd, -s * xd + c * yd, wz


def camera_in_base():
    """R (camera optical axes in base_link) and t: optical z forward, x right, y down, tilted."""
    R0 = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])
    c, s = np.cos(PITCH_DOWN), np.sin(PITCH_DOWN)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])     # +y rotation: forward axis dips down
    return Ry @ R0, np.array(CAMERA_XYZ)


def rpy_of(R):
    """URDF roll-pitch-yaw (fixed axes x-y-z: R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    return (float(np.arctan2(R[2, 1], R[2, 2])), float(-np.arcsin(R[2, 0])),
            float(np.arctan2(R[1, 0], R[0, 0])))


def camera_in_odom(t):
    """Camera optical frame in odom at t: (R_wc, t_wc), x_w = R_wc x_c + t_wc."""
    x, y, yaw = base_pose(t)
    c, s = np.cos(yaw), np.sin(yaw)
    Rb = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    Rbc, tbc = camera_in_base()
    return Rb @ Rbc, Rb @ tbc + np.array([x, y, 0.0])


def truth_at(t):
    """Return the true (d, l, h) of each line in the camera frame at t: (3, 3), (3,), (3, 3)."""
    R, tc = camera_in_odom(t)
    p = (SEGMENTS[:, 0] - tc) @ R                           # R^T (P - t), row-wise
    q = (SEGMENTS[:, 1] - tc) @ R
    d = (q - p) / np.linalg.norm(q - p, axis=1, keepdims=True)
    m = np.cross(p, d)
    l = np.linalg.norm(m, axis=1)
    return d, l, m / l[:, None]


def normals_at(t, rng, pixel_noise, segments=SEGMENTS):
    """Measured normals from noisy projected end points (and whether all are in the image)."""
    R, tc = camera_in_odom(t)
    ends = (segments - tc) @ R                              # (3, 2, 3) camera frame
    uv = ends @ K.T
    uv = uv[..., :2] / uv[..., 2:]
    visible = bool(np.all(ends[..., 2] > 0.2) and np.all((uv >= 0) & (uv < [660, 490])))
    uv = uv + rng.normal(scale=pixel_noise, size=uv.shape)
    rays = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], -1) @ np.linalg.inv(K).T
    n = np.cross(rays[:, 0], rays[:, 1])
    return n / np.linalg.norm(n, axis=1, keepdims=True), visible


def line_error(d, l, h, d2, l2, h2):
    """min(|L - L2|, |L + L2|), L = [d; l h], per line (the paper's error, written again)."""
    a = np.concatenate([d, l[:, None] * h], 1)
    b = np.concatenate([d2, l2[:, None] * h2], 1)
    return np.minimum(np.linalg.norm(a - b, axis=1), np.linalg.norm(a + b, axis=1))


def _header(store, t, frame):
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    whole = int(np.floor(t))
    carry, nanosec = divmod(int(round((t - whole) * 1e9)), 1000000000)  # 1e9 ns: next second
    return Header(stamp=Time(sec=whole + carry, nanosec=nanosec), frame_id=frame)


def _cloud(store, t, frame, names, rows):
    """PointCloud2 of FLOAT64 fields ``names`` then UINT32 id, packed with struct."""
    PointCloud2 = store.types['sensor_msgs/msg/PointCloud2']
    PointField = store.types['sensor_msgs/msg/PointField']
    step = 8 * len(names) + 4
    fields = [PointField(name=n, offset=8 * i, datatype=8, count=1) for i, n in enumerate(names)]
    fields.append(PointField(name='id', offset=8 * len(names), datatype=6, count=1))
    data = b''.join(struct.pack('<' + 'd' * len(names) + 'I', *vals, int(i)) for i, vals in rows)
    return PointCloud2(header=_header(store, t, frame), height=1, width=len(rows), fields=fields,
                       is_bigendian=False, point_step=step, row_step=step * len(rows),
                       data=np.frombuffer(data, np.uint8), is_dense=True)


def _odometry(store, t, twist):
    m = store.types
    x, y, yaw = base_pose(t)
    pose = m['geometry_msgs/msg/PoseWithCovariance'](
        pose=m['geometry_msgs/msg/Pose'](
            position=m['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=0.0),
            orientation=m['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=float(np.sin(yaw / 2)),
                                                          w=float(np.cos(yaw / 2)))),
        covariance=np.zeros(36))
    V = m['geometry_msgs/msg/Vector3']
    tw = m['geometry_msgs/msg/TwistWithCovariance'](
        twist=m['geometry_msgs/msg/Twist'](linear=V(x=float(twist[0]), y=float(twist[1]), z=0.0),
                                           angular=V(x=0.0, y=0.0, z=float(twist[2]))),
        covariance=np.zeros(36))
    return m['nav_msgs/msg/Odometry'](header=_header(store, t, 'odom'), child_frame_id='base_link',
                                      pose=pose, twist=tw)


#: length (m) of a phantom segment
PHANTOM_LENGTH = 0.4


def _phantom(rng, t):
    """Return a spurious segment 1 to 4 m ahead of the camera at t, in odom (clutter)."""
    R, tc = camera_in_odom(t)
    z = rng.uniform(1.0, 4.0)
    centre = z * np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 1.0])
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    ends = centre + np.outer([-0.5, 0.5], PHANTOM_LENGTH * u)  # camera frame
    return ends @ R.T + tc                                   # static in odom while it lives


def write_foreign_bag(path, seed=0, duration=12.0, pixel_noise=0.3, odom_rel=0.01,
                      odom_abs=0.002, truth=True, jump=None, faults=()):
    """Write the bag (mcap) at ``path``; return the stamps and true lines of its normals.

    ``jump``: (t0, t1, index): from t0 to t1 s the track of line ``IDS[index]`` follows
    :data:`OTHER_EDGE` instead (a tracker that jumped to another edge and came back); the
    ground truth keeps the true line.

    ``faults``: names of what a tracker and a robot's bus do (:data:`FAULTS`):
    'signs' each normal's sign random (h and -h are the same plane); 'drops' 5 % of the
    normals messages and 5 % of the odometry messages lost; 'missing' one real line left out
    of 10 % of the messages; 'clutter' a phantom segment with a new id (1000, 1001, ...)
    appears with probability 0.05 per message and lives 3 to 15 messages.
    """
    unknown = set(faults) - set(FAULTS)
    if unknown:
        raise ValueError(f'unknown faults {sorted(unknown)}; known: {FAULTS}')
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    rng = np.random.default_rng(seed)
    frng = np.random.default_rng([seed, 7])   # the faults' own stream: the same noise as clean
    t_odom = np.arange(0.0, duration, 0.02) + rng.uniform(-0.002, 0.002, int(duration / 0.02))
    t_odom[0] = 0.0
    t_norm = np.arange(0.007, duration - 0.05, 0.04)
    events = sorted([(t, 0) for t in t_odom] + [(t, 1) for t in t_norm])
    start = 1.7e9                                            # wall-like stamps
    kept_t, kept = [], []
    phantoms = []                                            # [id, ends (2, 3), messages left]
    next_phantom = 1000
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conn = {name: w.add_connection(name, typ, typestore=store) for name, typ in (
            ('odom', 'nav_msgs/msg/Odometry'), ('lines/normals', 'sensor_msgs/msg/PointCloud2'),
            ('ground_truth/lines', 'sensor_msgs/msg/PointCloud2'))}

        def put(name, t, msg, typ):
            w.write(conn[name], int((start + t) * 1e9), store.serialize_cdr(msg, typ))
        for t, kind in events:
            if kind == 0:
                u = np.array(base_twist(t))
                u = u * (1 + odom_rel * rng.normal(size=3)) + odom_abs * rng.normal(size=3)
                if not ('drops' in faults and frng.random() < 0.05):
                    put('odom', t, _odometry(store, start + t, u), 'nav_msgs/msg/Odometry')
                continue
            segments = SEGMENTS
            if jump is not None and jump[0] <= t < jump[1]:
                segments = SEGMENTS.copy()
                segments[jump[2]] = OTHER_EDGE
            h, visible = normals_at(t, rng, pixel_noise, segments)
            if not visible:
                raise AssertionError(f'a segment leaves the image at {t:.2f} s')
            rows = list(zip(IDS, h.tolist()))
            if 'signs' in faults:
                rows = [(i, (v if frng.random() < 0.5 else [-x for x in v])) for i, v in rows]
            if 'missing' in faults and frng.random() < 0.1:
                del rows[int(frng.integers(len(rows)))]
            if 'clutter' in faults:
                if frng.random() < 0.05:
                    phantoms.append([next_phantom, _phantom(frng, t),
                                     int(frng.integers(3, 16))])
                    next_phantom += 1
                for ph in phantoms:
                    hp, _ = normals_at(t, frng, pixel_noise, ph[1][None])
                    rows.append((ph[0], hp[0].tolist()))
                    ph[2] -= 1
                phantoms = [ph for ph in phantoms if ph[2] > 0]
            if 'drops' in faults and frng.random() < 0.05:
                rows = []                                    # the message is lost
            if rows:
                put('lines/normals', t, _cloud(store, start + t, 'camera_optical_frame',
                                               ('x', 'y', 'z'), rows),
                    'sensor_msgs/msg/PointCloud2')
            d, l, ht = truth_at(t)
            kept_t.append(start + t)
            kept.append((d, l, ht))
            if truth:
                rows = [(i, (*d[j], *ht[j], l[j])) for j, i in enumerate(IDS)]
                put('ground_truth/lines', t,
                    _cloud(store, start + t, 'camera_optical_frame',
                           ('dx', 'dy', 'dz', 'hx', 'hy', 'hz', 'l'), rows),
                    'sensor_msgs/msg/PointCloud2')
    return np.array(kept_t), kept


def read_estimates(bag):
    """Per stamp {id: (d, l, h)} of the lines/estimates of a bag, parsed by field name."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == 'lines/estimates']
        for c, _, raw in r.messages(connections=conns):
            m = store.deserialize_cdr(raw, c.msgtype)
            off = {f.name: f.offset for f in m.fields}
            buf = bytes(m.data)
            rows = {}
            for k in range(m.width):
                base = k * m.point_step

                def f(name):
                    return struct.unpack_from('<d', buf, base + off[name])[0]
                i = struct.unpack_from('<I', buf, base + off['id'])[0]
                rows[i] = (np.array([f('dx'), f('dy'), f('dz')]), f('l'),
                           np.array([f('hx'), f('hy'), f('hz')]))
            out[m.header.stamp.sec + m.header.stamp.nanosec * 1e-9] = rows
    return out
