"""The line tracker on real camera images (ViSP's test images) and the tracker's new behaviours.

The real sequences are read from ``$VISP_INPUT_IMAGE_PATH`` (ViSP's convention: a clone of the
lagadic/visp-images repository, or the project's ``../shared/data/visp-images``); the tests
that need them skip with the reason when the variable or the folders are absent. No ground
truth comes with them: tracks are judged against OpenCV's LSD on the same full frame
(:mod:`active_sfm_lines.vision.evaluate`).
"""

import os

import cv2
import numpy as np
import pytest

from active_sfm_lines.vision import evaluate as ev
from active_sfm_lines.vision.camera import Camera
from active_sfm_lines.vision.render import demo_sequence, render_lines
from active_sfm_lines.vision.tracker import LineTracker, TrackerParams
from vision_helpers import true_normals

K_VISP = np.array([[384.0, 0.0, 192.0], [0.0, 384.0, 144.0], [0.0, 0.0, 1.0]])
K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
# rad: a track on a rendered line. Measured over the four phantom variants (187 track-frames on
# rendered lines): median 0.28 mrad, 99 % 3.5 mrad, max 5.4 mrad (a bar track shortened to 35 px,
# ends 0.1 px off); every other track is > 180 mrad from every rendered line. 10 mrad is about
# twice the worst measured (30 mrad, as before, would take a parallel edge ~18 px away).
TRUE_TOL = 0.010


def _visp_dir(name):
    root = os.environ.get('VISP_INPUT_IMAGE_PATH')
    if not root:
        pytest.skip('VISP_INPUT_IMAGE_PATH is not set (clone github.com/lagadic/visp-images '
                    'and point the variable at it, or at ../shared/data/visp-images)')
    d = os.path.join(root, name)
    if not os.path.isdir(d) or not ev.image_files(d):
        pytest.skip(f'no images in {d} (VISP_INPUT_IMAGE_PATH={root})')
    return d


def _frames(name):
    return [ev.load_gray(f) for f in ev.image_files(_visp_dir(name))]


@pytest.fixture(scope='module', params=['cube', 'mire-2'])
def real_run(request):
    frames = _frames(request.param)
    tr, outs, secs = ev.track_sequence(frames, K_VISP)
    return request.param, frames, tr, outs, ev.evaluate(frames, outs, secs)


def test_real_sequences_meet_the_acceptance_figures(real_run):
    name, frames, tr, outs, r = real_run
    print(f"{name}: {r['frames']} frames, {r['tracks']} tracks {r['track_lengths']}, "
          f"{r['track_frames']} track-frames, supported {100 * r['supported_fraction']:.1f} %, "
          f">= 2 tracks in {100 * r['frames_with_2']:.1f} % of frames, jumps > 8 px "
          f"{r['jumps_over_8px']}, {r['ms_median']:.2f} ms median per frame")
    assert r['tracks'] >= 3
    assert r['supported_fraction'] >= 0.95, r['unsupported']
    assert r['frames_with_2'] >= 0.90
    assert not r['unexplained_jumps'], r['unexplained_jumps']


def test_real_sequences_every_track_is_a_real_edge_most_of_its_life(real_run):
    """No track lives on texture: each one is LSD-supported in most of its frames."""
    name, frames, tr, outs, r = real_run
    bad = {}
    for f, i in r['unsupported']:
        bad[i] = bad.get(i, 0) + 1
    life = {}
    for out in outs:
        for i in out.ids.tolist():
            life[i] = life.get(i, 0) + 1
    assert all(bad.get(i, 0) <= max(5, 0.1 * n) for i, n in life.items()), (bad, life)


# ----------------------------------------------------------------------------- phantoms

def _composite(name, step, n_frames=60):
    """Render the test scene's lines over the real frames of ``name`` as backgrounds."""
    files = ev.image_files(_visp_dir(name))
    bgs = [cv2.resize(ev.load_gray(f), (640, 480)).astype(np.float32) for f in files]
    seq = demo_sequence(n_frames, shift=0.2, yaw_deg=-4.0)
    rng = np.random.default_rng(7)
    return seq, [render_lines(s, K, rng=rng, background=bgs[(f * step) % len(bgs)],
                              contrast=-100.0) for f, s in enumerate(seq)]


def _longest_run(flags):
    best = cur = 0
    for x in flags:
        cur = cur + 1 if x else 0
        best = max(best, cur)
    return best


@pytest.mark.parametrize('name, step', [('cube', 1), ('mire-2', 1), ('mire-2', 3),
                                        ('cube', 2)])
def test_phantoms_on_real_texture_die_and_true_lines_keep_their_ids(name, step):
    """Rendered lines over real textured frames, LSD initialisation of 5 lines, re-detection.

    A track-frame is *on texture* when it is neither on a rendered line (h within 10 mrad) nor
    supported by LSD on that frame: no track stays on texture more than 5 frames in a row. A
    track that is ever on a rendered line is on that same line in every frame it is reported.
    """
    seq, frames = _composite(name, step)
    tr = LineTracker(K)
    tr.initialize(frames[0], n_lines=5)
    on_true, texture = {}, {}
    for f, img in enumerate(frames):
        out = tr.update(img)
        if not len(out.ids):
            continue
        lsd = ev.lsd_segments(img)
        a = np.arccos(np.clip(np.abs(out.normals @ true_normals(seq[f]).T), 0.0, 1.0))
        for i, ai, e in zip(out.ids.tolist(), a, out.endpoints):
            true = int(ai.argmin()) if ai.min() < TRUE_TOL else None
            on_true.setdefault(i, []).append(true)
            texture.setdefault(i, []).append(
                true is None and ev.supported_fraction(e.ravel(), lsd) < ev.SUPPORT_FRACTION)
    runs = {i: _longest_run(v) for i, v in texture.items()}
    print(f'{name} step {step}: ids on true lines '
          f'{ {i: sorted(set(v) - {None}) for i, v in on_true.items() if set(v) - {None}} }, '
          f'longest run on texture per id {runs}')
    assert max(runs.values()) <= 5, runs
    true_ids = [i for i, v in on_true.items() if set(v) - {None}]
    assert true_ids, 'no rendered line was tracked'
    for i in true_ids:
        assert len(set(on_true[i])) == 1, (i, on_true[i])


# ----------------------------------------------------------------------------- behaviours

def _step_image(offset_x=0.0, size=(640, 480), angle_deg=75.0, contrast=80.0, seed=0,
                second=None):
    """Render a straight step edge through (320 + offset_x, 240), noise sigma 3, 1 px blur."""
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    t = np.radians(angle_deg)
    nrm = (np.cos(t), np.sin(t))
    img = np.where((xx - 320 - offset_x) * nrm[0] + (yy - 240) * nrm[1] > 0,
                   100.0 + contrast, 100.0).astype(np.float32)
    if second is not None:           # a second, later edge: a vertical dark bar at x = second
        img[60:420, int(second) - 1:int(second) + 2] = 30.0
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    img += np.random.default_rng(seed).normal(0, 3, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_step_edge_is_initialised_and_followed_at_16_px_per_frame():
    """One strong diagonal step edge: initialised from LSD (edge model), tracked at 16 px/frame."""
    tr = LineTracker(K)
    ids = tr.initialize(_step_image(), n_lines=3)
    assert len(ids) == 1 and tr.lines[ids[0]].family == 'edge'
    for f in range(1, 16):
        out = tr.update(_step_image(16.0 * f, seed=f))
        assert list(out.ids) == ids, f'frame {f}: {out.ids}'
        # the edge passes through (320 + 16 f, 240)
        a, b = out.endpoints[0]
        d = (b - a) / np.linalg.norm(b - a)
        p = np.array([320.0 + 16.0 * f, 240.0]) - a
        assert abs(p[0] * d[1] - p[1] * d[0]) < 1.0, f


def test_a_line_that_appears_later_gets_a_new_id():
    tr = LineTracker(K)
    ids = tr.initialize(_step_image(), n_lines=2)
    assert len(ids) == 1
    seen = set()
    for f in range(1, 12):
        out = tr.update(_step_image(seed=f, second=500))
        seen |= set(out.ids.tolist())
    assert ids[0] in seen and len(seen) == 2, seen
    new = (seen - set(ids)).pop()
    assert new > ids[0]
    # re-detected under the initial lines' family (edge), the 3 px bar is still tracked as a
    # bar, on its centre line x = 500 (one flank tracked as a step edge would be 1.5 px off)
    assert tr.lines[new].family == 'bar'
    (a, b), = out.endpoints[out.ids == new]
    assert abs(a[0] - 500.0) < 0.3 and abs(b[0] - 500.0) < 0.3, (a, b)


def test_lost_track_is_not_reacquired_on_a_far_parallel_edge():
    """After a long loss, a parallel edge 60 px away (along its normal) is a new line."""
    tr = LineTracker(K, params=TrackerParams(redetect_interval=1, redetect_tiles=1))
    ids = tr.initialize(_step_image(), n_lines=1)
    blank = np.full((480, 640), 100, np.uint8)
    for _ in range(40):
        assert not len(tr.update(blank).ids)
    got = set()
    for f in range(6):
        got |= set(tr.update(_step_image(60.0 / np.cos(np.radians(75.0)), seed=f))
                   .ids.tolist())
    assert got and ids[0] not in got, got


def test_failed_endpoint_pair_does_not_stop_the_others_and_is_retried():
    seq = demo_sequence(10, shift=0.2, yaw_deg=-4.0)
    ends = Camera(K).project(seq[0])
    bogus = np.array([[[20.0, 20.0], [60.0, 30.0]]])            # nothing there
    tr = LineTracker(K)
    ids = tr.initialize(render_lines(seq[0], K, rng=1), endpoints=np.concatenate([ends, bogus]))
    assert ids == [0, 1, 2]
    out = tr.update(render_lines(seq[1], K, rng=2))
    assert 3 in out.lost_ids and sorted(out.ids) == [0, 1, 2]


def test_user_endpoints_are_not_stretched_past_the_edge():
    """A 60 px edge on flat grey: the track ends where the edge ends, whatever the frames."""
    img = np.full((480, 640), 120.0, np.float32)
    img[200:260, 300:] = 180.0                      # a horizontal step edge ends at x = 300
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    img = np.clip(img + np.random.default_rng(0).normal(0, 3, img.shape), 0, 255)
    img = img.astype(np.uint8)
    tr = LineTracker(K)
    ids = tr.initialize(img, endpoints=np.array([[[330.0, 200.0], [390.0, 200.0]]]))
    for _ in range(10):
        out = tr.update(img)
    (a, b), = out.endpoints
    assert ids == [0] and min(a[0], b[0]) > 300.0 - 6.0
