"""Evaluation of the line tracker on any folder of images, without ground truth.

A *track-frame* (one track reported in one frame) is *supported* when at least half of its
segment's length lies within ``SUPPORT_DIST`` px and ``SUPPORT_ANGLE`` of segments that
OpenCV's LSD finds on the same full frame (independently of the tracker). A frame-to-frame
*jump* of a track is the largest distance of its previous segment's ends to its new line; a
jump over ``JUMP_PX`` is *explained* when the new segment is supported and the place it jumped
to had no LSD support in the previous frame (the edge itself moved there), and *unexplained*
otherwise (e.g. a track that hopped onto another, already present, edge).

Only numpy and OpenCV (no rclpy). Used by ``active-sfm-lines track`` and bench/.
"""

import math
import os
import re
import time

import cv2
import numpy as np

from .tracker import LineTracker, TrackerParams

SUPPORT_DIST = 2.5
SUPPORT_ANGLE = math.radians(3.0)
SUPPORT_FRACTION = 0.5
JUMP_PX = 8.0
IMAGE_EXT = ('.png', '.pgm', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.ppm')


def image_files(folder):
    """Image files of ``folder`` in natural order (image.2 before image.10)."""
    names = [n for n in os.listdir(folder) if n.lower().endswith(IMAGE_EXT)]
    key = [(re.sub(r'\d+', lambda m: f'{int(m.group()):012d}', n), n) for n in names]
    return [os.path.join(folder, n) for _, n in sorted(key)]


def load_gray(path):
    """Read an image file as uint8 grey (ValueError if unreadable)."""
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f'cannot read image {path}')
    return img


def lsd_segments(image):
    """Full-frame OpenCV LSD segments (M, 4) of ``image`` (the reference of the support test)."""
    segs = cv2.createLineSegmentDetector().detect(image)[0]
    return np.zeros((0, 4)) if segs is None else segs.reshape(-1, 4).astype(float)


def supported_fraction(seg, lsd, max_dist=SUPPORT_DIST, max_angle=SUPPORT_ANGLE, step=1.0):
    """Fraction of segment ``seg`` (x0 y0 x1 y1) within max_dist / max_angle of LSD segments.

    The segment is sampled every ``step`` px; a sample is covered by an LSD segment of
    direction within ``max_angle`` whose closest point (on the segment, ends included) is
    within ``max_dist``.
    """
    a, b = np.asarray(seg, float)[:2], np.asarray(seg, float)[2:]
    L = float(np.linalg.norm(b - a))
    if L < 1e-9 or len(lsd) == 0:
        return 0.0
    d = (b - a) / L
    la, lb = lsd[:, :2], lsd[:, 2:]
    ld = lb - la
    ll = np.maximum(np.linalg.norm(ld, axis=1), 1e-9)
    cos = np.abs(ld @ d) / ll
    ok = cos >= math.cos(max_angle)
    if not ok.any():
        return 0.0
    la, ld, ll = la[ok], ld[ok], ll[ok]
    k = max(int(L / step), 1)
    pts = a + np.linspace(0.0, 1.0, k + 1)[:, None] * (b - a)          # (P, 2)
    rel = pts[:, None, :] - la[None]                                     # (P, S, 2)
    u = np.clip(np.einsum('psk,sk->ps', rel, ld) / ll ** 2, 0.0, 1.0)
    closest = la[None] + u[..., None] * ld[None]
    dist = np.linalg.norm(pts[:, None, :] - closest, axis=2)
    return float((dist.min(1) <= max_dist).mean())


def _jump(prev, cur):
    """Largest distance of the previous segment's ends to the current line (px)."""
    a, b = cur[0], cur[1]
    d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    n = np.array([-d[1], d[0]])
    return float(max(abs((prev[0] - a) @ n), abs((prev[1] - a) @ n)))


def track_sequence(frames, K, D=None, params=None, n_lines=3, endpoints=None, timing=True):
    """Run the tracker over ``frames`` (uint8 grey); return (tracker, outputs, seconds)."""
    tr = LineTracker(K, D, params or TrackerParams())
    outs, secs = [], []
    for f, img in enumerate(frames):
        t0 = time.perf_counter()
        if f == 0:
            tr.initialize(img, n_lines, endpoints)
        outs.append(tr.update(img))
        secs.append(time.perf_counter() - t0)
    return tr, outs, secs


def evaluate(frames, outs, secs=None, lsd=None):
    """Figures of a tracked sequence (see the module docstring); a dict.

    ``lsd``: per-frame reference segments (computed when None).
    """
    if lsd is None:
        lsd = [lsd_segments(img) for img in frames]
    n = len(outs)
    support = {}
    tracks = {}
    for f, out in enumerate(outs):
        for i, e in zip(out.ids.tolist(), out.endpoints):
            s = supported_fraction(e.ravel(), lsd[f])
            support[(f, i)] = s
            tracks.setdefault(i, []).append(f)
    tf = len(support)
    sup = sum(1 for s in support.values() if s >= SUPPORT_FRACTION)
    per_frame = [len(o.ids) for o in outs]
    jumps, big, unexplained = [], [], []
    for f in range(1, n):
        prev = dict(zip(outs[f - 1].ids.tolist(), outs[f - 1].endpoints))
        for i, e in zip(outs[f].ids.tolist(), outs[f].endpoints):
            if i not in prev:
                continue
            j = _jump(prev[i], e)
            jumps.append(j)
            if j > JUMP_PX:
                moved = (support[(f, i)] >= SUPPORT_FRACTION
                         and supported_fraction(e.ravel(), lsd[f - 1]) < SUPPORT_FRACTION)
                big.append((f, i, round(j, 1), moved))
                if not moved:
                    unexplained.append((f, i, round(j, 1)))
    lengths = [len(v) for v in tracks.values()]
    res = {
        'frames': n,
        'tracks': len(tracks),
        'track_frames': tf,
        'supported': sup,
        'supported_fraction': sup / tf if tf else 0.0,
        'frames_with_1': sum(1 for k in per_frame if k >= 1) / max(n, 1),
        'frames_with_2': sum(1 for k in per_frame if k >= 2) / max(n, 1),
        'mean_tracks_per_frame': float(np.mean(per_frame)) if n else 0.0,
        'track_lengths': sorted(lengths, reverse=True),
        'max_jump_px': max(jumps) if jumps else 0.0,
        'p95_jump_px': float(np.percentile(jumps, 95)) if jumps else 0.0,
        'jumps_over_8px': big,
        'unexplained_jumps': unexplained,
        'unsupported': sorted(k for k, s in support.items() if s < SUPPORT_FRACTION),
    }
    if secs:
        ms = 1e3 * np.asarray(secs[1:] if len(secs) > 1 else secs)
        res['ms_median'] = float(np.median(ms))
        res['ms_p95'] = float(np.percentile(ms, 95))
        res['ms_first'] = 1e3 * float(secs[0])
    return res


def format_table(rows):
    """Markdown table of (name, evaluate() dict) rows."""
    head = ('| sequence | frames | tracks | track-frames | supported | frames >= 1 track | '
            'frames >= 2 tracks | jumps > 8 px (unexplained) | max jump px | ms/frame median '
            '(p95) |')
    out = [head, '|' + '---|' * 10]
    for name, r in rows:
        out.append(
            f"| {name} | {r['frames']} | {r['tracks']} | {r['track_frames']} | "
            f"{100 * r['supported_fraction']:.1f} % | {100 * r['frames_with_1']:.1f} % | "
            f"{100 * r['frames_with_2']:.1f} % | {len(r['jumps_over_8px'])} "
            f"({len(r['unexplained_jumps'])}) | {r['max_jump_px']:.1f} | "
            f"{r.get('ms_median', float('nan')):.2f} ({r.get('ms_p95', float('nan')):.2f}) |")
    return '\n'.join(out)


_STATE_BGR = {0: (0, 255, 0), 1: (255, 0, 0), 2: (255, 0, 255), 4: (0, 0, 255)}


def overlay(gray, out, tracker=None):
    """bgr8 picture of a frame: sites by state, segments and ids of the reported lines.

    Sites (with ``tracker``): green good, blue contrast test failed, magenta below threshold,
    red M-estimator reject (ViSP's colours); segment red, id and good-site ratio in yellow.
    """
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    for k, i in enumerate(out.ids.tolist()):
        ln = None if tracker is None else tracker.lines.get(int(i))
        if ln is not None:
            for (x, y), s in zip(np.asarray(ln.site_px_all, float).reshape(-1, 2),
                                 ln.site_states):
                if int(s) in _STATE_BGR:
                    cv2.circle(img, (int(round(x)), int(round(y))), 1, _STATE_BGR[int(s)], -1)
        a, b = np.asarray(out.endpoints[k], float)
        cv2.line(img, tuple(int(v) for v in a.round()), tuple(int(v) for v in b.round()),
                 (0, 0, 255), 1, cv2.LINE_AA)
        q = f' {out.quality[k]:.2f}' if len(out.quality) == len(out.ids) else ''
        cv2.putText(img, f'{int(i)}{q}', tuple(int(v) + 4 for v in (0.5 * (a + b)).round()),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 255), 1)
    return img
