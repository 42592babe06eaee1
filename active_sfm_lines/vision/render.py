"""Synthetic camera images of 3D line segments, for testing and benchmarking the line tracker.

Segments are given in the camera optical frame (REP-103: z forward, x right, y down) and
projected by the tracker's camera model (:class:`~.camera.Camera`: pinhole K, skew included,
plumb_bob distortion D = k1 k2 p1 p2 k3).
Each segment is sampled densely in 3D so that distorted lines curve as they should, drawn as an
antialiased bar (analytic distance-based coverage) over a seeded low-contrast texture,
optionally covered by an occluder, then blurred and corrupted with Gaussian noise.

Only numpy and OpenCV are used (no rclpy).
"""

import functools

import cv2
import numpy as np

from .camera import Camera

#: Segment parts closer than this to the camera plane (m) are clipped away before projection.
NEAR_PLANE = 0.05
#: Supersampling factor of the occluder coverage canvas (antialiasing).
SUPERSAMPLE = 4
#: Fixed-point bits used when drawing on the canvas (sub-canvas-pixel placement).
_SHIFT = 4


def _check_segments(segments_cam):
    seg = np.asarray(segments_cam, dtype=float)
    if seg.size == 0:
        return seg.reshape(0, 2, 3)
    if seg.ndim != 3 or seg.shape[1:] != (2, 3):
        raise ValueError(f'segments_cam must have shape (N, 2, 3), got {seg.shape}')
    if not np.all(np.isfinite(seg)):
        raise ValueError('segments_cam contains non-finite values')
    return seg


def clip_near(segments_cam, near=NEAR_PLANE):
    """Clip (N, 2, 3) segments to z >= near; return the kept segments and a keep mask."""
    seg = _check_segments(segments_cam).copy()
    z = seg[:, :, 2]
    keep = (z >= near).any(axis=1)
    a, b = seg[:, 0], seg[:, 1]
    dz = b[:, 2] - a[:, 2]
    with np.errstate(divide='ignore', invalid='ignore'):
        t = (near - a[:, 2]) / dz
    cut = np.clip(t, 0.0, 1.0)[:, None]
    crossing = a + cut * (b - a)
    # move whichever endpoint is behind the near plane onto it
    seg[:, 0] = np.where((z[:, 0] < near)[:, None], crossing, a)
    seg[:, 1] = np.where((z[:, 1] < near)[:, None], crossing, b)
    return seg[keep], keep


def _polylines_px(segments_cam, cam, near):
    """Distorted pixel polylines of the segments seen by ``cam`` (list of (M, 2) arrays)."""
    seg, _ = clip_near(segments_cam, near)
    if seg.shape[0] == 0:
        return []
    w, h = cam.size
    distorted = cam.distorted
    # normalized radius beyond which the polynomial model is no longer trusted (it folds back)
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float)
    r_lim = 1.5 * np.max(np.linalg.norm(cam.normalized(corners), axis=1))
    lines = []
    for a, b in seg:   # a handful of segments: per-segment loop is fine here
        if distorted:
            ua, ub = a[:2] / a[2], b[:2] / b[2]
            n = int(np.clip(np.linalg.norm((ua - ub) * cam.f) / 2.0, 2, 4000))
            t = np.linspace(0.0, 1.0, n + 1)[:, None]
        else:
            t = np.array([[0.0], [1.0]])
        pts = a + t * (b - a)
        xn = pts[:, :2] / pts[:, 2:3]
        good = np.linalg.norm(xn, axis=1) < r_lim if distorted else np.ones(len(pts), bool)
        uv = cam.project(pts)
        # split into runs of trusted samples
        idx = np.flatnonzero(good)
        if idx.size < 2:
            continue
        breaks = np.flatnonzero(np.diff(idx) > 1) + 1
        for run in np.split(idx, breaks):
            if run.size >= 2:
                lines.append(uv[run])
    return lines


def _to_canvas(pts_px, s):
    """Native pixel coords -> fixed-point canvas coords (pixel centres at integers)."""
    # native pixel x covers canvas pixels s*x .. s*x+s-1, whose centre is s*x + (s-1)/2
    c = (np.asarray(pts_px, float) * s + (s - 1) / 2.0) * (1 << _SHIFT)
    return np.round(c).astype(np.int32)


def _densify(poly, max_len):
    """Subdivide a polyline so that no piece is longer than ``max_len`` pixels."""
    a, b = poly[:-1], poly[1:]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / max_len).astype(int), 1)
    f = np.concatenate([np.arange(k) / k for k in n])   # per-piece loop over vertices only
    i = np.repeat(np.arange(len(a)), n)
    return np.vstack([a[i] + f[:, None] * (b[i] - a[i]), poly[-1:]])


def _bar_coverage(polylines, size, width_px, piece=3.0):
    """Antialiased coverage in [0, 1] of bars of ``width_px`` centred on the polylines.

    Uses the exact distance d of each pixel centre to the polyline and the box-filter
    approximation clip(w/2 + 1/2 - d, 0, 1): symmetric about the centreline, so the bar centre
    is unbiased to well below 0.01 px (rasterising thick lines on a canvas is biased by ~0.1 px).
    """
    w, h = size
    dist = np.full((h, w), np.inf, np.float32)
    r = width_px / 2.0 + 1.0
    pieces = [_densify(np.asarray(p, float), piece) for p in polylines]
    a = np.vstack([p[:-1] for p in pieces])
    b = np.vstack([p[1:] for p in pieces])
    # every piece is tested against a fixed square window of pixels around its start point
    half = int(np.ceil(piece + r)) + 1
    off = np.arange(-half, half + 1)
    gx = np.floor(a[:, 0])[:, None, None] + off[None, None, :]
    gy = np.floor(a[:, 1])[:, None, None] + off[None, :, None]
    gx, gy = np.broadcast_arrays(gx, gy)
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(1), 1e-12)[:, None, None]
    t = ((gx - a[:, 0, None, None]) * ab[:, 0, None, None]
         + (gy - a[:, 1, None, None]) * ab[:, 1, None, None]) / L2
    t = np.clip(t, 0.0, 1.0)
    d = np.hypot(gx - a[:, 0, None, None] - t * ab[:, 0, None, None],
                 gy - a[:, 1, None, None] - t * ab[:, 1, None, None])
    inside = (gx >= 0) & (gx < w) & (gy >= 0) & (gy < h) & (d < r)
    np.minimum.at(dist, (gy[inside].astype(int), gx[inside].astype(int)),
                  d[inside].astype(np.float32))
    return np.clip(width_px / 2.0 + 0.5 - dist, 0.0, 1.0)


def _fill_coverage(polygons, size, s=SUPERSAMPLE):
    """Antialiased coverage in [0, 1] of filled polygons (supersampled canvas)."""
    w, h = size
    canvas = np.zeros((h * s, w * s), np.uint8)
    cv2.fillPoly(canvas, [_to_canvas(p, s) for p in polygons], 255, cv2.LINE_8, _SHIFT)
    cov = cv2.resize(canvas, (w, h), interpolation=cv2.INTER_AREA)
    return cov.astype(np.float32) * (1.0 / 255.0)


@functools.lru_cache(maxsize=8)
def _texture(w, h, seed, amplitude):
    """Deterministic smooth low-contrast texture, zero mean, std ``amplitude`` grey levels."""
    rng = np.random.default_rng(seed)
    tex = np.zeros((h, w), np.float32)
    for cell, weight in ((48, 1.0), (16, 0.6), (6, 0.3)):
        coarse = rng.standard_normal((h // cell + 2, w // cell + 2)).astype(np.float32)
        tex += weight * cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    tex *= amplitude / max(float(tex.std()), 1e-6)
    tex.setflags(write=False)
    return tex


def _occluder_polygons(occluder):
    if occluder is None:
        return []
    occ = np.asarray(occluder, dtype=float)
    if occ.ndim == 1 and occ.size == 4:
        x0, y0, x1, y1 = occ
        return [np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])]
    if occ.ndim == 2 and occ.shape[1] == 2 and occ.shape[0] >= 3:
        return [occ]
    if occ.ndim == 3 and occ.shape[2] == 2:
        return list(occ)
    raise ValueError('occluder must be a rectangle (x0, y0, x1, y1) or a polygon (M, 2) '
                     f'in pixels, got shape {occ.shape}')


def render_lines(segments_cam, K, D=None, size=(640, 480), rng=None, noise_sigma=5.0,
                 blur_px=1.0, background='texture', occluder=None, line_width=3.0,
                 contrast=-80.0, background_level=150.0, texture_amplitude=10.0,
                 texture_seed=0, occluder_level=205.0, near=NEAR_PLANE):
    """Render (N, 2, 3) camera-frame segments into a uint8 mono image of ``size`` = (w, h).

    Args:
        segments_cam: (N, 2, 3) segment endpoints in the camera optical frame (m).
        K: 3x3 pinhole intrinsics (skew allowed); D: plumb_bob distortion (k1 k2 p1 p2 [k3])
            or None.
        size: (width, height) in pixels, at least 8x8 with the principal point inside
            (:class:`~.camera.Camera` checks all three).
        rng: numpy Generator, int seed or None (None = seed 0, so output is deterministic).
        noise_sigma: std of additive Gaussian noise (grey levels).
        blur_px: sigma of the Gaussian blur (pixels), 0 disables it.
        background: 'texture' (seeded smooth texture), 'flat', or an (h, w) array.
        occluder: None, rectangle (x0, y0, x1, y1), polygon (M, 2) or (K, M, 2) polygons (px),
            drawn on top of the lines in ``occluder_level`` grey.
        line_width: bar width in pixels.
        contrast: bar grey level minus ``background_level`` (negative = dark on light).
        texture_amplitude: std of the background texture (grey levels).
        texture_seed: seed of the background texture (fixed across frames).
        near: near plane (m) the segments are clipped to.

    Returns:
        (h, w) uint8 image.
    """
    cam = Camera(K, D, size)
    w, h = cam.size
    if line_width <= 0:
        raise ValueError('line_width must be positive')
    if isinstance(background, str):
        if background == 'texture':
            img = background_level + _texture(w, h, int(texture_seed), float(texture_amplitude))
        elif background == 'flat':
            img = np.full((h, w), background_level, np.float32)
        else:
            raise ValueError(f"background must be 'texture', 'flat' or an array, "
                             f'got {background!r}')
    else:
        img = np.asarray(background, np.float32)
        if img.shape != (h, w):
            raise ValueError(f'background array must have shape {(h, w)}, got {img.shape}')
    img = img.astype(np.float32, copy=True)
    lines = _polylines_px(segments_cam, cam, near)
    if lines:
        a = _bar_coverage(lines, (w, h), line_width)
        img += a * ((background_level + contrast) - img)
    polys = _occluder_polygons(occluder)
    if polys:
        a = _fill_coverage(polys, (w, h))
        img += a * (occluder_level - img)
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise_sigma > 0:
        if not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(0 if rng is None else rng)
        img += rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _yaw_pose(x_shift, yaw):
    """Camera pose (R, t) in the world after a sideways shift (m) and a yaw about camera y.

    The world frame is the first camera optical frame; yaw > 0 turns the camera towards +x.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return R, np.array([x_shift, 0.0, 0.0])


def demo_segments_world():
    """Three non-crossing segments about 1.5 m in front of the first camera (world frame)."""
    return np.array([
        [[-0.45, -0.35, 1.40], [-0.25, 0.35, 1.60]],   # steep, left
        [[-0.10, -0.40, 1.50], [0.50, -0.15, 1.45]],   # shallow, top right
        [[0.10, 0.35, 1.30], [0.55, 0.05, 1.70]],      # rising, bottom right
    ])


def demo_sequence(n_frames=60, shift=0.2, yaw_deg=-4.0, segments_world=None):
    """Segments in the camera frame for a smooth sideways move plus yaw: (F, N, 2, 3).

    The camera translates ``shift`` m along its x axis and yaws ``yaw_deg`` degrees, both with
    a smooth (cosine) velocity profile over ``n_frames`` frames.
    """
    seg_w = demo_segments_world() if segments_world is None else _check_segments(segments_world)
    u = 0.5 - 0.5 * np.cos(np.pi * np.arange(n_frames) / max(n_frames - 1, 1))
    out = np.empty((n_frames,) + seg_w.shape)
    for i, s in enumerate(u):   # per-frame loop in a test helper, not a hot path
        R, t = _yaw_pose(shift * s, np.deg2rad(yaw_deg) * s)
        out[i] = (seg_w - t) @ R   # P_c = R^T (P_w - t), row-vector form
    return out
