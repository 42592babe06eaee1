"""line_tracker node over real rclpy + Fast DDS: normals from images, bad input dropped."""

import time

from builtin_interfaces.msg import Time
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header

from active_sfm_lines.ros import msgs
from active_sfm_lines.sim.world import SimCamera, SimWorld
from vision_helpers import true_normals

rclpy = pytest.importorskip('rclpy')
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from active_sfm_lines.ros.nodes.common import OUT_QOS, SENSOR_QOS  # noqa: E402
from active_sfm_lines.ros.nodes.line_tracker import LineTrackerNode  # noqa: E402

FRAME = 'camera_optical_frame'


class Harness(Node):
    """Publishes camera topics, collects normals and debug images."""

    def __init__(self, context):
        super().__init__('harness', context=context)
        self.pub_img = self.create_publisher(Image, 'camera/image_raw', OUT_QOS)
        self.pub_info = self.create_publisher(CameraInfo, 'camera/camera_info', OUT_QOS)
        self.normals, self.debug, self.non_finite, self.segments = [], [], 0, []
        self.create_subscription(PointCloud2, 'lines/normals', self._normals, SENSOR_QOS)
        self.create_subscription(PointCloud2, 'lines/segments', self._segments, SENSOR_QOS)
        self.create_subscription(Image, 'line_tracker/debug_image', self._debug, SENSOR_QOS)

    def _normals(self, m):
        ids, h = msgs.cloud_to_normals(m)
        if not np.all(np.isfinite(h)):
            self.non_finite += 1
        self.normals.append((msgs.stamp_to_sec(m.header.stamp), m.header.frame_id, ids, h))

    def _segments(self, m):
        ids, ends = msgs.cloud_to_segments(m)
        self.segments.append((msgs.stamp_to_sec(m.header.stamp), m.header.frame_id, ids, ends))

    def _debug(self, m):
        self.debug.append(m)


def _stamp(t):
    return Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)))


@pytest.fixture
def ros():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    world = SimWorld(n_lines=3)
    cam = SimCamera()
    ends = world.image_endpoints(cam)
    node = LineTrackerNode(context=ctx, parameter_overrides=[
        Parameter('endpoints', value=[float(v) for v in ends.ravel()]),
        Parameter('debug_image', value=True)])
    h = Harness(ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(h)

    def spin(wall=0.3):
        t_end = time.monotonic() + wall
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)

    spin(0.5)                      # discovery
    yield node, h, spin, world, cam
    ex.shutdown()
    node.destroy_node()
    h.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _image(world, cam, t, encoding='mono8', frame=FRAME):
    gray = world.render(cam)
    hdr = Header(stamp=_stamp(t), frame_id=frame)
    if encoding == 'mono8':
        return msgs.gray_to_image(hdr, gray)
    if encoding == 'bgr8':
        m = Image(header=hdr, height=gray.shape[0], width=gray.shape[1], encoding='bgr8',
                  step=3 * gray.shape[1])
        m.data = np.repeat(gray[..., None], 3, axis=2).tobytes()
        return m
    if encoding == 'mono16':
        m = Image(header=hdr, height=gray.shape[0], width=gray.shape[1], encoding='mono16',
                  step=2 * gray.shape[1])
        m.data = (gray.astype('<u2') * 256).tobytes()
        return m
    raise AssertionError(encoding)


def _info(cam, t, size=None, K=None):
    return msgs.kd_to_camera_info(Header(stamp=_stamp(t), frame_id=FRAME),
                                  cam.K if K is None else K, cam.D, size or cam.size)


def test_tracks_images_and_drops_bad_input(ros):
    node, h, spin, world, cam = ros
    t = 100.0
    # 1. images before any camera_info: dropped
    for _ in range(3):
        t += 1 / 30
        h.pub_img.publish(_image(world, cam, t))
        spin(0.05)
    spin(0.2)
    assert h.normals == [] and node.tracker is None
    # 2. an invalid camera_info (NaN K, principal point outside the image) is dropped too
    K_nan = cam.K.copy()
    K_nan[0, 0] = np.nan
    h.pub_info.publish(_info(cam, t, K=K_nan))
    h.pub_info.publish(_info(cam, t, size=(200, 150)))      # cx = 320 outside 200 px
    spin(0.2)
    assert node.camera is None
    # 3. valid camera_info, then good images of each supported encoding: normals flow
    h.pub_info.publish(_info(cam, t))
    spin(0.2)
    assert node.camera is not None
    stamps = []
    for enc in ('mono8', 'bgr8', 'mono16', 'mono8'):
        t += 1 / 30
        stamps.append(t)
        h.pub_img.publish(_image(world, cam, t, enc))
        spin(0.15)
    spin(0.3)
    assert len(h.normals) == 4, [n[0] for n in h.normals]
    n_good = len(h.normals)
    truth = true_normals(world.segments_cam())
    for (s, frame, ids, hh), st in zip(h.normals, stamps):
        assert s == pytest.approx(st, abs=1e-9) and frame == FRAME
        assert ids.tolist() == [0, 1, 2]
        a = np.arccos(np.clip(np.abs(np.sum(hh * truth, 1)), 0, 1))
        assert a.max() < 2e-3
    assert len(h.debug) == 4 and h.debug[0].encoding == 'bgr8'
    # the overlay is the node's own topic (issue 10), not one of the lines/ interface
    pubs = {p.topic_name for p in node.publishers}
    assert '/line_tracker/debug_image' in pubs and '/lines/debug_image' not in pubs
    # lines/segments: the same lines, stamps and frame; the ends lie on the projected segments
    assert [s[:2] for s in h.segments] == [n[:2] for n in h.normals]
    proj = world.image_endpoints(cam)
    for (_, _, ids, ends) in h.segments:
        assert ids.tolist() == [0, 1, 2] and ends.shape == (3, 2, 2)
        for e, p in zip(ends, proj):
            d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
            off = (e - p[0]) @ np.array([-d[1], d[0]])
            assert np.abs(off).max() < 2.0, (e, p)
    # 4. bad images: unsupported encoding, size mismatch, truncated data, old stamp
    bad = []
    m = _image(world, cam, t + 1 / 30)
    m.encoding = '32FC1'
    bad.append(m)
    small = msgs.gray_to_image(Header(stamp=_stamp(t + 2 / 30), frame_id=FRAME),
                               np.zeros((240, 320), np.uint8))
    bad.append(small)
    m = _image(world, cam, t + 3 / 30)
    m.data = bytes(m.data)[:1000]
    bad.append(m)
    bad.append(_image(world, cam, t - 1.0))               # out of order
    for m in bad:
        h.pub_img.publish(m)
        spin(0.1)
    spin(0.3)
    assert len(h.normals) == n_good
    # 5. a camera_info of another size: images of the old size are now dropped
    h.pub_info.publish(_info(cam, t, size=(800, 600), K=np.array(
        [[600.0, 0, 400], [0, 600, 300], [0, 0, 1]])))
    spin(0.2)
    h.pub_img.publish(_image(world, cam, t + 5 / 30))
    spin(0.3)
    assert len(h.normals) == n_good
    # 6. the node is still alive: the right camera_info again, then tracking resumes
    h.pub_info.publish(_info(cam, t))
    spin(0.2)
    for k in range(6, 9):
        h.pub_img.publish(_image(world, cam, t + k / 30))
        spin(0.15)
    spin(0.3)
    assert len(h.normals) >= n_good + 2
    assert h.non_finite == 0
    # ids are never reused after the restart on a changed camera_info
    assert min(h.normals[-1][2].tolist()) >= 3


def test_initialises_from_lsd_without_endpoints():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = LineTrackerNode(context=ctx)
        world, cam = SimWorld(n_lines=3), SimCamera()
        node._on_info(_info(cam, 1.0))
        published = []
        node.pub.publish = published.append
        node._on_image(_image(world, cam, 1.0))
        node._on_image(_image(world, cam, 1.0 + 1 / 30))
        assert len(published) == 2
        ids, h = msgs.cloud_to_normals(published[-1])
        assert sorted(ids.tolist()) == [0, 1, 2]
        truth = true_normals(world.segments_cam())
        a = np.arccos(np.clip(np.abs(h @ truth.T), 0, 1))
        assert sorted(a.argmin(1).tolist()) == [0, 1, 2] and a.min(1).max() < 2e-3
        with pytest.raises(ValueError, match='endpoints must have a multiple of 4 values, got 3'):
            LineTrackerNode(context=ctx, parameter_overrides=[
                Parameter('endpoints', value=[1.0, 2.0, 3.0])])
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_redetect_tiles_takes_only_its_choices(capfd):
    """An integer with choices: 1, 2, 4, 6 or 9 tiles; 5 (inside the ROS range) is refused.

    ROS integer parameters have ranges, not choices: the descriptor carries the range 1..9
    and states the choices; the schema check refuses 5 with one line, and the node's main
    exits with status 2 (the convention of every bad parameter), no traceback.
    """
    from active_sfm_lines.ros.nodes.common import run
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = LineTrackerNode(context=ctx, parameter_overrides=[
            Parameter('redetect_tiles', value=4)])
        assert node.params.redetect_tiles == 4
        d = node.describe_parameter('redetect_tiles')
        assert [(r.from_value, r.to_value) for r in d.integer_range] == [(1, 9)]
        assert d.additional_constraints == 'one of 1, 2, 4, 6, 9' and d.read_only
        node.destroy_node()
        msg = 'line_tracker parameter redetect_tiles must be one of 1, 2, 4, 6, 9; got 5'
        with pytest.raises(ValueError, match=msg):
            LineTrackerNode(context=ctx, parameter_overrides=[
                Parameter('redetect_tiles', value=5)])
    finally:
        rclpy.try_shutdown(context=ctx)
    capfd.readouterr()
    assert run(LineTrackerNode, ['--ros-args', '-p', 'redetect_tiles:=5']) == 2
    err = capfd.readouterr().err.strip()
    assert err == f'line_tracker: cannot start: {msg}', err
    assert run(LineTrackerNode, ['--ros-args', '-p', 'redetect_tiles:=10']) == 2
    err = capfd.readouterr().err.strip()
    assert err == ('line_tracker: cannot start: line_tracker parameter redetect_tiles = 10 '
                   'outside its range [1, 9]'), err


def test_sim_base_image_mode_publishes_images_not_normals():
    from active_sfm_lines.ros.nodes.sim_base import SimBaseNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = SimBaseNode(context=ctx, parameter_overrides=[
            Parameter('measurements', value='image'),
            Parameter('occluder_rect', value=[100.0, 50.0, 500.0, 100.0]),
            Parameter('occluder_window', value=[0.0, 1.0])])
        pubs = {p.topic_name for p in node.publishers}
        assert {'/camera/image_raw', '/camera/camera_info', '/ground_truth/lines'} <= pubs
        assert '/lines/normals' not in pubs
        got = {}
        node.pub_image.publish = lambda m: got.setdefault('image', m)
        node.pub_info.publish = lambda m: got.setdefault('info', m)
        node.pub_truth.publish = lambda m: got.setdefault('truth', m)
        node._on_image_timer()
        img, info = msgs.image_to_gray(got['image']), got['info']
        assert img.shape == (480, 640) and (info.width, info.height) == (640, 480)
        assert got['image'].header == info.header == got['truth'].header
        assert got['image'].header.frame_id == FRAME
        assert np.median(img[55:95, 150:450]) == pytest.approx(205, abs=15)   # occluder
        with pytest.raises(ValueError,
                           match="measurements must be one of normals, image; got 'pixels'"):
            SimBaseNode(context=ctx, parameter_overrides=[
                Parameter('measurements', value='pixels')])
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_session_accepts_and_uses_a_skewed_camera_info():
    """Track with a CameraInfo K of skew K[0, 1] = 5 px (the sim renders with it too)."""
    from active_sfm_lines.ros.tracker_io import Dropped, TrackerSession
    from active_sfm_lines.vision.tracker import TrackerParams
    K = SimCamera().K.copy()
    K[0, 1] = 5.0
    world, cam = SimWorld(n_lines=3), SimCamera(K)
    session = TrackerSession(TrackerParams(), endpoints=world.image_endpoints(cam))
    assert session.set_camera_info(_info(cam, 1.0)) == 'new'
    assert session.camera[0][0, 1] == 5.0
    truth = true_normals(world.segments_cam())
    for k in range(3):
        _, _, out, _, cloud = session.process(_image(world, cam, 1.0 + k / 30))
        ids, h = msgs.cloud_to_normals(cloud)
        assert ids.tolist() == [0, 1, 2]
        assert np.arccos(np.clip(np.abs(np.sum(h * truth, 1)), 0, 1)).max() < 2e-3
    K_bad = K.copy()
    K_bad[1, 0] = 1.0                    # not a pinhole K: refused, with the expected form
    with pytest.raises(Dropped, match=r'\[0, fy, cy\]'):
        session.set_camera_info(_info(cam, 2.0, K=K_bad))
