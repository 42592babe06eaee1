"""Benchmark: moving-edges tracking of three lines vs full-frame LSD on 640x480 frames.

Run standalone: ``python bench/bench_tracker.py [--passes N] [--distortion]``. The frames are
the deterministic rendered sequence of the tests (three segments ~1.5 m away, camera shifting
0.2 m and yawing 4 deg over 60 frames, noise sigma 5, blur 1 px). The sequence is played
forwards and backwards ``passes`` times so that the statistics rest on a few hundred frames.
Goals: median tracking cost <= 1.5 ms per frame, and >= 5x faster than full-frame LSD.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines.vision.detect import SegmentDetector  # noqa: E402
from active_sfm_lines.vision.render import demo_sequence, render_lines  # noqa: E402
from active_sfm_lines.vision.tracker import LineTracker  # noqa: E402

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
D_BARREL = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
GOAL_MS = 1.5
GOAL_RATIO = 5.0


def stats_ms(seconds):
    """Return the median and 95th percentile of a list of durations, in milliseconds."""
    a = 1e3 * np.asarray(seconds)
    return float(np.median(a)), float(np.percentile(a, 95))


def main():
    """Render the frames, time tracking and LSD, print the figures and the goal verdicts."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--passes', type=int, default=3, help='forward+backward passes')
    ap.add_argument('--distortion', action='store_true', help='use barrel distortion')
    args = ap.parse_args()
    D = D_BARREL if args.distortion else None
    seq = demo_sequence(60, shift=0.2, yaw_deg=-4.0)
    rng = np.random.default_rng(7)
    frames = [render_lines(s, K, D, rng=rng) for s in seq]
    order = (frames + frames[::-1]) * args.passes

    tr = LineTracker(K, D)
    ids = tr.initialize(frames[0], n_lines=3)
    for img in frames[:5]:                       # warm-up (caches, allocator)
        tr.update(img)
    track_t, lost_frames = [], 0
    for img in order:
        t0 = time.perf_counter()
        out = tr.update(img)
        track_t.append(time.perf_counter() - t0)
        lost_frames += len(out.ids) < len(ids)

    det = SegmentDetector()
    for img in frames[:3]:
        det.detect(img)
    lsd_t = []
    for img in order:
        t0 = time.perf_counter()
        det.detect(img)
        lsd_t.append(time.perf_counter() - t0)

    tm, tp = stats_ms(track_t)
    lm, lp = stats_ms(lsd_t)
    ratio = lm / tm
    print(f'frames: {len(order)} of 640x480, lines: {len(ids)}, distortion: {D is not None}, '
          f'detector backend: {det.backend}, frames with a lost line: {lost_frames}')
    print(f'tracking  per frame: median {tm:.3f} ms  p95 {tp:.3f} ms')
    print(f'{det.backend.upper():<9} per frame: median {lm:.3f} ms  p95 {lp:.3f} ms')
    print(f'ratio (median LSD / median tracking): {ratio:.1f}x')
    print(f'goal median tracking <= {GOAL_MS} ms: {"met" if tm <= GOAL_MS else "NOT met"}; '
          f'goal ratio >= {GOAL_RATIO:g}x: {"met" if ratio >= GOAL_RATIO else "NOT met"}')


if __name__ == '__main__':
    main()
