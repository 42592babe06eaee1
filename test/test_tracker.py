"""Tests of the moving-edges line tracker on deterministic rendered sequences."""

import cv2
import numpy as np
import pytest

from active_sfm_lines.core.supervisor import Controller
from active_sfm_lines.sim.world import Occluder, SimCamera, SimWorld
from active_sfm_lines.vision.camera import Camera
from active_sfm_lines.vision.edges import bilinear
from active_sfm_lines.vision.fit import normal_from_points
from active_sfm_lines.vision.render import demo_sequence, render_lines
from active_sfm_lines.vision.tracker import LineTracker, MovingEdgeLine, TrackerParams
from vision_helpers import true_normals

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
CAM = Camera(K)
D_BARREL = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
K_SKEW = K + np.array([[0.0, 5.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])   # s = 5 px
N_FRAMES = 60
HIDDEN = range(20, 35)          # 15 frames = 0.5 s at 30 Hz
HIDDEN_LINE = 1


def angles(h_est, h_true):
    """Return sign-free angles in rad between rows of h_est and of h_true, shape (M, N)."""
    return np.arccos(np.clip(np.abs(np.asarray(h_est) @ np.asarray(h_true).T), 0.0, 1.0))


def render_sequence(seq, D=None, occluder_for=None, seed=7):
    rng = np.random.default_rng(seed)
    return [render_lines(s, K, D, rng=rng, noise_sigma=5.0, blur_px=1.0,
                         occluder=None if occluder_for is None else occluder_for(f))
            for f, s in enumerate(seq)]


def run_tracker(frames, seq, D=None, tracker=None):
    """Track a sequence; return per-frame outputs and a list of (frame, id, line, angle)."""
    tr = tracker or LineTracker(K, D)
    if not tr.lines:
        tr.initialize(frames[0], n_lines=3)
    outs, rows = [], []
    for f, (img, s) in enumerate(zip(frames, seq)):
        out = tr.update(img)
        outs.append(out)
        if len(out.ids):
            a = angles(out.normals, true_normals(s))
            for i, ai in zip(out.ids, a):
                rows.append((f, int(i), int(ai.argmin()), float(ai.min())))
    return tr, outs, rows


@pytest.fixture(scope='module')
def seq():
    return demo_sequence(N_FRAMES, shift=0.2, yaw_deg=-4.0)


@pytest.fixture(scope='module')
def clean_run(seq):
    frames = render_sequence(seq)
    return frames, run_tracker(frames, seq)


# ----------------------------------------------------------------------------- renderer

def test_bilinear_is_exact_at_any_sub_pixel_position_and_zero_outside():
    """The edge search's sampler: bilinear interpolation without OpenCV 4's 1/32 px rounding."""
    rng = np.random.default_rng(11)
    img = (rng.random((48, 64)) * 255).astype(np.uint8)
    x = rng.uniform(-1.0, 64.0, (40, 9)).astype(np.float32)
    y = rng.uniform(-1.0, 48.0, (40, 9)).astype(np.float32)
    x[0, :3] = [0.0, 63.0, 63.0]                  # the image's corners are inside
    y[0, :3] = [0.0, 47.0, 0.0]
    x[1, 0], y[1, 1] = np.nan, np.inf
    out = bilinear(img, x, y)
    ok = (x >= 0) & (x <= 63) & (y >= 0) & (y <= 47)
    xs, ys = np.where(ok, x, 0).astype(float), np.where(ok, y, 0).astype(float)
    x0, y0 = np.minimum(np.floor(xs), 62).astype(int), np.minimum(np.floor(ys), 46).astype(int)
    ax, ay, f = xs - x0, ys - y0, img.astype(float)
    ref = ((1 - ay) * ((1 - ax) * f[y0, x0] + ax * f[y0, x0 + 1])
           + ay * ((1 - ax) * f[y0 + 1, x0] + ax * f[y0 + 1, x0 + 1]))
    assert out.dtype == np.float32 and out.shape == x.shape
    np.testing.assert_allclose(out[ok], ref[ok], rtol=0, atol=1e-3)
    assert np.all(out[~ok] == 0) and (~ok).sum() > 10 and not ok[1, 0] and not ok[1, 1]
    assert out[0, 0] == img[0, 0] and out[0, 1] == img[47, 63] and out[0, 2] == img[0, 63]
    # a ramp of 1 grey level per px read at 1/100 px steps: OpenCV 4's remap would step by 1/32
    ramp = np.tile(np.arange(64, dtype=np.uint8), (4, 1))
    xs = np.linspace(10.0, 11.0, 101, dtype=np.float32)[None, :]
    np.testing.assert_allclose(bilinear(ramp, xs, np.ones_like(xs)), xs, rtol=0, atol=1e-4)
    # a 20.5 MP image: pixel indices past 2^24 (not exact in float32)
    big = np.zeros((4100, 5000), np.uint8)
    big[4099, 4998:5000] = (200, 100)
    x, y = np.array([4998.5, 4999.0], np.float32), np.array([4099.0, 4099.0], np.float32)
    at = bilinear(big, x, y)
    assert at.tolist() == [150.0, 100.0]


def test_render_is_deterministic_and_bar_centred():
    z = 1.0
    y_px = 241.3
    seg = np.array([[[-0.3, (y_px - 240) / 600 * z, z], [0.3, (y_px - 240) / 600 * z, z]]])
    a = render_lines(seg, K, rng=3)
    b = render_lines(seg, K, rng=3)
    assert a.dtype == np.uint8 and a.shape == (480, 640)
    assert np.array_equal(a, b)
    flat = render_lines(seg, K, noise_sigma=0, blur_px=0, background='flat').astype(float)
    dark = 150.0 - flat[:, 320]
    centre = (dark * np.arange(480)).sum() / dark.sum()
    assert abs(centre - y_px) < 0.02
    assert abs(dark.sum() / 80.0 - 3.0) < 0.05      # bar width in pixels


def test_render_clips_near_plane_and_draws_occluder():
    seg = np.array([[[0.0, 0.0, -1.0], [0.0, 0.2, 2.0]]])   # crosses the camera plane
    img = render_lines(seg, K, noise_sigma=0, background='flat', occluder=(0, 0, 100, 100))
    assert img[50, 50] == 205
    assert img[300:480, 318:323].min() < 100             # the visible part is drawn
    with pytest.raises(ValueError, match='shape'):
        render_lines(np.zeros((2, 3)), K)


def test_render_applies_skew():
    """A vertical 3D line images as u = cx + s (v - cy) / fy: the renderer uses K[0, 1]."""
    seg = np.array([[[0.0, -0.35, 1.0], [0.0, 0.35, 1.0]]])
    flat = render_lines(seg, K_SKEW, noise_sigma=0, blur_px=0, background='flat')
    for v in (60, 240, 420):
        dark = 150.0 - flat[v].astype(float)
        centre = (dark * np.arange(640)).sum() / dark.sum()
        assert abs(centre - (320.0 + 5.0 * (v - 240.0) / 600.0)) < 0.02, v


# ----------------------------------------------------------------------------- camera

@pytest.mark.parametrize('D', [None, D_BARREL])
def test_skew_camera_projects_and_undistorts_with_k(D):
    """Camera with K[0, 1] = s: pixel = K (x_d, 1); undistort inverts it (OpenCV drops s)."""
    rng = np.random.default_rng(1)
    P = rng.uniform([-0.6, -0.4, 1.0], [0.6, 0.4, 2.5], (50, 3))
    xn = P[:, :2] / P[:, 2:]
    cam = Camera(K_SKEW, D)
    px = cam.project(P)
    plain = Camera(K, D).project(P)          # the same camera without skew
    assert np.allclose(px[:, 1], plain[:, 1], rtol=0, atol=1e-9)
    assert np.allclose(px[:, 0] - plain[:, 0], 5.0 * (plain[:, 1] - 240.0) / 600.0,
                       rtol=0, atol=1e-9)
    if D is None:
        assert np.allclose(px, xn @ K_SKEW[:2, :2].T + K_SKEW[:2, 2], rtol=0, atol=1e-9)
    assert np.allclose(cam.undistort(px, normalized=True, accurate=True), xn, rtol=0,
                       atol=1e-9)
    und = cam.undistort(px, accurate=True)                 # undistorted pixels K (x, 1)
    assert np.allclose(und, xn @ K_SKEW[:2, :2].T + K_SKEW[:2, 2], rtol=0, atol=1e-6)
    assert np.allclose(cam.normalized(und), xn, rtol=0, atol=1e-9)
    assert np.allclose(cam.distort(und), px, rtol=0, atol=1e-6)


@pytest.mark.parametrize('D', [None, D_BARREL])
def test_skew_normal_from_points_exact(D):
    rng = np.random.default_rng(4)
    for _ in range(10):
        P1 = rng.uniform([-0.6, -0.4, 1.0], [0.6, 0.4, 2.5])
        P2 = rng.uniform([-0.6, -0.4, 1.0], [0.6, 0.4, 2.5])
        px = Camera(K_SKEW, D).project(P1 + np.linspace(0, 1, 15)[:, None] * (P2 - P1))
        h = normal_from_points(px, K_SKEW, D)
        h_true = true_normals([[P1, P2]])[0]
        assert h @ h_true > 0 and np.linalg.norm(np.cross(h, h_true)) < 1e-10


@pytest.mark.parametrize('D', [None, D_BARREL])
def test_skew_tracking_accuracy_and_ignoring_skew_fails(seq, D):
    """Skewed camera (5 px): tracked with K_SKEW, as accurate as without skew; K without it fails.

    Dropping K[0, 1] is what OpenCV's projectPoints and undistortPoints would do.
    """
    sub = seq[::3]
    rng = np.random.default_rng(7)
    frames = [render_lines(s, K_SKEW, D, rng=rng, noise_sigma=5.0, blur_px=1.0) for s in sub]
    _, outs, rows = run_tracker(frames, sub, D, tracker=LineTracker(K_SKEW, D))
    assert all(len(o.ids) == 3 for o in outs)
    err = np.array([r[3] for r in rows])
    assert np.median(err) <= 1e-3, f'median angle {np.median(err):.2e} rad'
    first = {i: line for f, i, line, _ in rows if f == 0}
    assert all(first[i] == line for _, i, line, _ in rows)
    _, _, rows = run_tracker(frames, sub, D, tracker=LineTracker(K, D))
    assert np.median([r[3] for r in rows]) > 2e-3


# ----------------------------------------------------------------------------- normals

@pytest.mark.parametrize('D', [None, D_BARREL, [0.1, -0.05, 0.002, 0.001, 0.01]])
def test_normal_from_points_exact(D):
    rng = np.random.default_rng(0)
    for _ in range(20):
        P1 = rng.uniform([-0.6, -0.4, 1.0], [0.6, 0.4, 2.5])
        P2 = rng.uniform([-0.6, -0.4, 1.0], [0.6, 0.4, 2.5])
        pts3 = P1 + np.linspace(0, 1, 15)[:, None] * (P2 - P1)
        px = Camera(K, D).project(pts3)
        h = normal_from_points(px, K, D)
        h_true = true_normals([[P1, P2]])[0]
        assert abs(np.linalg.norm(h) - 1.0) < 1e-12
        assert h @ h_true > 0                          # documented sign convention
        # |h x h_true| = sin(angle): arccos near 1 cannot resolve below ~2e-8 rad
        assert np.linalg.norm(np.cross(h, h_true)) < 1e-10


def test_normal_from_points_matches_kt_l():
    a, b = np.array([100.0, 50.0]), np.array([500.0, 400.0])
    px = a + np.linspace(0, 1, 9)[:, None] * (b - a)
    l_px = np.cross([*a, 1.0], [*b, 1.0])
    h = K.T @ l_px
    h /= np.linalg.norm(h)
    assert abs(abs(normal_from_points(px, K) @ h) - 1.0) < 1e-12


def test_normal_from_points_rejects_bad_input():
    with pytest.raises(ValueError, match='N >= 2'):
        normal_from_points(np.zeros((1, 2)), K)
    with pytest.raises(ValueError, match='all equal'):
        normal_from_points(np.ones((5, 2)), K)
    with pytest.raises(ValueError, match='3x3'):
        normal_from_points(np.random.rand(5, 2), np.eye(2))
    with pytest.raises(ValueError, match='plumb_bob'):
        normal_from_points(np.random.rand(5, 2), K, [0.1, 0.2])


# ----------------------------------------------------------------------------- tracking

def test_tracking_accuracy_and_no_id_swaps(clean_run, seq):
    frames, (tr, outs, rows) = clean_run
    assert all(len(o.ids) == 3 for o in outs), 'a line was lost in the clean sequence'
    err = np.array([r[3] for r in rows])
    assert np.median(err) <= 1e-3, f'median angle {np.median(err):.2e} rad'
    assert np.percentile(err, 95) <= 3e-3
    # each id stays on the true line it started on, and is well separated from the others
    first = {i: line for f, i, line, _ in rows if f == 0}
    assert sorted(first.values()) == [0, 1, 2]
    assert all(first[i] == line for _, i, line, _ in rows)


def test_normal_sign_is_continuous(clean_run):
    _, (tr, outs, _) = clean_run
    prev = {}
    for out in outs:
        for i, h in zip(out.ids, out.normals):
            if i in prev:
                assert h @ prev[i] > 0.99
            prev[i] = h


def test_tracking_with_distortion(seq):
    sub = seq[::2]        # 30 frames: twice the inter-frame motion, half the runtime
    frames = render_sequence(sub, D_BARREL)
    _, outs, rows = run_tracker(frames, sub, D_BARREL)
    assert all(len(o.ids) == 3 for o in outs)
    err = np.array([r[3] for r in rows])
    assert np.median(err) <= 1e-3, f'median angle {np.median(err):.2e} rad'
    first = {i: line for f, i, line, _ in rows if f == 0}
    assert all(first[i] == line for _, i, line, _ in rows)


def test_wrong_intrinsics_are_detected(clean_run, seq):
    """The accuracy check is not vacuous: a 5 % focal error must fail it."""
    frames, _ = clean_run
    K_bad = K.copy()
    K_bad[0, 0] = K_bad[1, 1] = 630.0
    _, _, rows = run_tracker(frames[:20], seq[:20], tracker=LineTracker(K_bad))
    assert np.median([r[3] for r in rows]) > 1e-3


def test_occluded_line_is_reacquired_with_its_id(seq):
    pts = CAM.project(seq[HIDDEN.start:HIDDEN.stop, HIDDEN_LINE]).reshape(-1, 2)
    box = (*(pts.min(0) - 25.0), *(pts.max(0) + 25.0))
    frames = render_sequence(seq, occluder_for=lambda f: box if f in HIDDEN else None)
    tr = LineTracker(K)
    ids = tr.initialize(frames[0], n_lines=3)
    h0 = np.stack([tr.lines[i].h for i in ids])
    line_of = dict(zip(ids, angles(h0, true_normals(seq[0])).argmin(1)))
    hidden_id = [i for i, line in line_of.items() if line == HIDDEN_LINE][0]
    _, outs, rows = run_tracker(frames, seq, tracker=tr)
    for f in HIDDEN:
        assert hidden_id not in outs[f].ids, f'hidden line reported in frame {f}'
        assert len(outs[f].ids) == 2
    back = [f for f in range(HIDDEN.stop, N_FRAMES) if hidden_id in outs[f].ids]
    assert back and back[0] <= HIDDEN.stop + 3, 'not re-acquired within 3 frames'
    assert all(hidden_id in outs[f].ids for f in range(back[0], N_FRAMES))
    assert all(line_of[i] == line for _, i, line, _ in rows), 'id swap'
    after = [r[3] for r in rows if r[1] == hidden_id and r[0] >= back[0]]
    assert np.median(after) <= 1e-3
    assert sorted(set(r[1] for r in rows)) == sorted(ids)    # no new ids were created


def test_initialize_from_endpoints_keeps_requested_order(seq):
    img = render_lines(seq[0], K, rng=11)
    ends = CAM.project(seq[0])[::-1] + np.array([2.0, -3.0])   # reversed, offset
    tr = LineTracker(K)
    ids = tr.initialize(img, endpoints=ends)
    h = np.stack([tr.lines[i].h for i in ids])
    a = angles(h, true_normals(seq[0])[::-1])
    assert np.all(a.argmin(1) == np.arange(3))
    assert np.all(np.diag(a) < 1e-3)


def test_hough_fallback_initialises_the_same_lines(seq):
    img = render_lines(seq[0], K, rng=13)
    tr = LineTracker(K)
    assert tr.detector.backend == 'lsd'          # this OpenCV build has LSD
    tr.detector.backend = 'hough'                # the documented Canny + HoughLinesP path
    ids = tr.initialize(img, n_lines=3)
    a = angles(np.stack([tr.lines[i].h for i in ids]), true_normals(seq[0]))
    assert sorted(a.argmin(1)) == [0, 1, 2]
    assert np.all(a.min(1) < 1e-3)


def test_redetection_lsd_is_coarse_and_leaves_weak_blurred_texture_out():
    """Re-detection's LSD (scale 0.5, gradient bound 4): the strong edge, not a weak blurred one.

    The coarse level alone (quant 2) finds a 25 grey-level step blurred over sigma 2 px (a
    curtain fold), which the full-resolution LSD misses; the bound leaves it out again.
    """
    from active_sfm_lines.vision.detect import SegmentDetector
    yy = np.mgrid[0:240, 0:320][0].astype(np.float32)
    img = np.full((240, 320), 100, np.float32)
    img[:, 100:] += 80.0                                        # strong vertical step, x = 100
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    img += cv2.GaussianBlur(np.where(yy > 150, 25.0, 0.0).astype(np.float32), (0, 0), 2.0)
    img = np.clip(img + np.random.default_rng(0).normal(0, 2, img.shape), 0, 255)
    img = img.astype(np.uint8)
    tr = LineTracker(K)
    assert (tr.redetector.scale, tr.redetector.quant) == (0.5, 4.0)

    def kinds(det):
        s = det.detect(img, min_length=30)
        return (sum(abs(x[2] - x[0]) < 5 and abs(x[0] - 99.5) < 1.5 for x in s),
                sum(abs(x[3] - x[1]) < 5 for x in s))
    assert kinds(tr.redetector) == (1, 0)
    assert kinds(tr.detector) == (1, 0)
    assert kinds(SegmentDetector(0.5))[1] >= 1                  # without the bound: found
    with pytest.raises(ValueError, match='scale'):
        SegmentDetector(1.5)
    with pytest.raises(ValueError, match='redetect_scale'):
        TrackerParams(redetect_quant=0.0)


def test_two_tracks_on_one_line_do_not_coexist(seq):
    img = render_lines(seq[0], K, rng=5)
    ends = CAM.project(seq[0, :1])
    tr = LineTracker(K)
    a, b = tr.initialize(img, endpoints=np.concatenate([ends, ends + 2.0]))
    for f in range(1, 6):
        out = tr.update(render_lines(seq[f], K, rng=5 + f))
        assert (a in out.ids) != (b in out.ids), f'frame {f}: {out.ids}'


def test_edge_profile_tracks_a_step_edge():
    yy, xx = np.mgrid[0:480, 0:640].astype(float)
    img_f = np.where(0.3 * (xx - 320) - (yy - 240) > 5.0, 60.0, 170.0)
    img = cv2.GaussianBlur(img_f.astype(np.float32), (0, 0), 1.0)
    img = np.clip(img + np.random.default_rng(2).normal(0, 5, img.shape), 0, 255)
    img = img.astype(np.uint8)
    params = TrackerParams(profile='edge')
    line = MovingEdgeLine((150, 187), (500, 292), Camera(K), params)   # 3 px off
    assert line.refine(img)
    # true boundary: 0.3 (x - 320) - (y - 240) = 5 -> l = (0.3, -1, -96 + 240 - 5)
    l_px = np.array([0.3, -1.0, -0.3 * 320 + 240 - 5.0])
    h_true = K.T @ l_px
    h_true /= np.linalg.norm(h_true)
    assert angles([line.h], [h_true])[0, 0] < 1e-3


# ----------------------------------------------------------------------------- bad input

def test_bad_input_raises_value_error():
    tr = LineTracker(K)
    with pytest.raises(ValueError, match='empty'):
        tr.update(np.zeros((0, 0), np.uint8))
    with pytest.raises(ValueError, match='uint8'):
        tr.update(np.zeros((480, 640), np.float64))
    with pytest.raises(ValueError, match='single-channel'):
        tr.update(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ValueError, match='numpy array'):
        tr.update([[0, 1], [2, 3]])
    with pytest.raises(ValueError, match='K must be a 3x3'):
        LineTracker(np.eye(4))
    with pytest.raises(ValueError, match='fx, fy > 0'):
        LineTracker(np.diag([600.0, -600.0, 1.0]))
    with pytest.raises(ValueError, match='plumb_bob'):
        LineTracker(K, D=[0.1, 0.2, 0.3])
    K_low = K.copy()
    K_low[1, 0] = 1.0
    with pytest.raises(ValueError, match=r'\[0, fy, cy\]'):
        LineTracker(K_low)
    assert LineTracker(K_SKEW).cam.skew == 5.0          # skew is supported (test_skew_*)
    with pytest.raises(ValueError, match='does not match the image'):
        LineTracker(K).update(np.zeros((200, 200), np.uint8))   # cx = 320 outside a 200 px
    with pytest.raises(ValueError, match='does not match the image'):
        LineTracker(K, image_size=(300, 200))
    tr.update(np.zeros((480, 640), np.uint8))
    with pytest.raises(ValueError, match='differs from the tracker image shape'):
        tr.update(np.zeros((240, 320), np.uint8))
    with pytest.raises(ValueError, match=r'shape \(M, 2, 2\)'):
        tr.initialize(np.zeros((480, 640), np.uint8), endpoints=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="profile must be 'bar' or 'edge'"):
        TrackerParams(profile='ridge')


# ----------------------------------------------------------------------------- demo motion
# The tracker on images rendered along the demo's closed-loop motion (no DDS).
#
# SimWorld (default world, 0.8 m segments, 640x480 camera f = 600 px) is driven by the
# controller core with config/controller.yaml gains from the true normals and depths at 50 Hz;
# frames are rendered at 30 Hz with noise sigma 5 and 1 px blur, and the horizontal line is
# hidden by an occluder for 0.5 s. The tracker starts from the projected endpoints (id i =
# line i), as the demo's line_tracker node does.

SIM_DURATION = 10.0
SIM_HIDE = (2.0, 2.5)            # s: 0.5 s = 15 frames at 30 Hz
SIM_HIDDEN_LINE = 1              # the horizontal line
SIM_STEP = 1.0 / 150.0           # 50 Hz control every 3 steps, 30 Hz frames every 5


def _demo_motion():
    """Closed-loop motion: (t, camera-frame segments) at every frame time."""
    w = SimWorld(n_lines=3, odom_noise=0.02)
    c = Controller(sigma_des=(0.3, 0.6), speed_max=0.5, accel_max=1.0, wz_max=0.5,
                   wz_accel_max=2.0, start_speed=0.2)
    out = []
    for k in range(int(round(SIM_DURATION / SIM_STEP)) + 1):
        t = k * SIM_STEP
        w.advance(t)
        if k % 3 == 0:
            ids, d, l, h = w.true_lines()
            c.set_normals(t, ids, h)
            c.set_estimates(t, t, ids, d / l[:, None])
            c.set_odom(t)
            w.set_command(c.step(t)['u'])
        if k % 5 == 0:
            out.append((t, w.segments_cam()))
    return w, out


def _visible_px(seg, cam, margin=5.0):
    """Length (px) of the segment's image inside the image, ``margin`` px from the border."""
    p = cam.project(seg[0] + np.linspace(0, 1, 201)[:, None] * (seg[1] - seg[0]))
    w, h = cam.size
    inside = ((p[:, 0] > margin) & (p[:, 0] < w - margin) & (p[:, 1] > margin)
              & (p[:, 1] < h - margin))
    return inside.mean() * np.linalg.norm(p[-1] - p[0])


def _angles(h_est, h_true):
    return np.arccos(np.clip(np.abs(np.asarray(h_est) @ np.asarray(h_true).T), 0.0, 1.0))


@pytest.fixture(scope='module')
def sim_run():
    world, frames = _demo_motion()
    cam = SimCamera()                # the sim_base defaults: noise 5, blur 1 px
    # occluder: the hidden line's extent over the window plus 15 px
    pts = np.concatenate([cam.project(s[SIM_HIDDEN_LINE]) for t, s in frames
                          if SIM_HIDE[0] <= t < SIM_HIDE[1]])
    rect = (*(pts.min(0) - 15.0), *(pts.max(0) + 15.0))
    occ = Occluder(rect, SIM_HIDE)
    rng = np.random.default_rng(3)
    images = [render_lines(s, cam.K, cam.D, cam.size, rng, cam.noise_sigma, cam.blur_px,
                           occluder=occ.at(t)) for t, s in frames]
    tr = LineTracker(cam.K, cam.D)
    ids = tr.initialize(images[0], endpoints=cam.project(frames[0][1]))
    outs = [tr.update(img) for img in images]
    return frames, outs, ids, rect, cam


def test_demo_motion_moves_the_lines(sim_run):
    frames, _, _, rect, cam = sim_run
    shift = [np.linalg.norm(cam.project(s) - cam.project(frames[0][1]), axis=-1).max()
             for _, s in frames]
    assert max(shift) > 30.0, 'the lines hardly moved in the image'
    # the occluder covers no point of the other lines during the window
    x0, y0, x1, y1 = rect
    for t, s in frames:
        if SIM_HIDE[0] <= t < SIM_HIDE[1]:
            for j in set(range(3)) - {SIM_HIDDEN_LINE}:
                p = cam.project(s[j, 0] + np.linspace(0, 1, 50)[:, None] * (s[j, 1] - s[j, 0]))
                assert not np.any((p[:, 0] > x0) & (p[:, 0] < x1)
                                  & (p[:, 1] > y0) & (p[:, 1] < y1))


def test_demo_motion_accuracy_no_id_swaps_and_reacquisition(sim_run):
    frames, outs, ids, _, cam = sim_run
    assert ids == [0, 1, 2]
    err, swaps = [], 0
    for (t, s), out in zip(frames, outs):
        a = _angles(out.normals, true_normals(s))
        for i, ai in zip(out.ids, a):
            err.append(ai[i])
            swaps += int(ai.argmin() != i)
    err = np.array(err)
    med, p95 = np.median(err), np.percentile(err, 95)
    print(f'{len(frames)} frames, {len(err)} line measurements: median angle {med:.2e} rad, '
          f'95 % {p95:.2e} rad, max {err.max():.2e} rad')
    assert med <= 1e-3, f'median angle {med:.2e} rad'
    assert swaps == 0
    # every line tracked outside the window; the hidden one absent inside, back afterwards
    hidden = [f for f, (t, _) in enumerate(frames) if SIM_HIDE[0] <= t < SIM_HIDE[1]]
    assert len(hidden) == 15
    for f, out in enumerate(outs):
        if f in hidden:
            assert SIM_HIDDEN_LINE not in out.ids, f'hidden line reported at frame {f}'
            assert len(out.ids) == 2
    back = [f for f in range(hidden[-1] + 1, len(outs)) if SIM_HIDDEN_LINE in outs[f].ids]
    assert back and back[0] <= hidden[-1] + 3, 'not re-acquired within 3 frames'
    # outside the window a line may only be missing once it has (nearly) left the image:
    # the demo's motion takes the diagonal line out of the field of view after ~8 s
    missing = [(f, j, _visible_px(frames[f][1][j], cam)) for f in range(len(outs))
               for j in sorted(set(range(3)) - set(outs[f].ids.tolist()))
               if not (f in hidden and j == SIM_HIDDEN_LINE)]
    print(f're-acquired {back[0] - hidden[-1]} frame(s) after the window; '
          f'{len(missing)} (frame, line) missing outside it, most visible '
          f'{max([m[2] for m in missing], default=0):.0f} px (first at frame '
          f'{min([m[0] for m in missing], default=-1)})')
    assert all(v < 80.0 for _, _, v in missing), missing
    assert set(np.concatenate([o.ids for o in outs]).tolist()) == {0, 1, 2}   # no new ids
