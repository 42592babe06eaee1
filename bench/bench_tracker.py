"""Benchmark: moving-edges tracking of four lines vs full-frame LSD on 640x480 frames.

Run standalone: ``python bench/bench_tracker.py [--passes N] [--distortion] [--rt P]``. The
frames are the deterministic rendered scene of the tests plus a fourth segment (four segments
~1.5 m away, camera shifting 0.2 m and yawing 4 deg over 60 frames, noise sigma 5, blur 1 px). The
tracker runs from LSD (``n_lines`` 4, the default parameters otherwise); in every tenth
frame's window of five frames an occluder hides one line, so that the tracker is short of a
line and re-detection (one LSD tile per ``redetect_interval`` frames) and re-acquisition run.
The sequence is played forwards and backwards ``passes`` times.
Goals: median <= 2 ms per frame for 4 lines, 95th percentile (re-detection included) <= 8 ms.
Both figures are given as wall-clock time and as the thread's own CPU time (what the tracking
costs, whatever else the machine runs); the verdicts are printed for both. ``--rt P`` runs the
benchmark at SCHED_FIFO priority P (root, or CAP_SYS_NICE), as a robot's camera pipeline
would run, so that other processes on a loaded machine do not preempt the timed frames.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines.vision.camera import Camera  # noqa: E402
from active_sfm_lines.vision.detect import SegmentDetector  # noqa: E402
from active_sfm_lines.vision.render import (demo_segments_world, demo_sequence,  # noqa: E402
                                            render_lines)
from active_sfm_lines.vision.tracker import LineTracker  # noqa: E402

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
D_BARREL = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
GOAL_MEDIAN_MS = 2.0
GOAL_P95_MS = 8.0


def stats_ms(seconds):
    """Return the median and 95th percentile of a list of durations, in milliseconds."""
    a = 1e3 * np.asarray(seconds)
    return float(np.median(a)), float(np.percentile(a, 95))


def scene(n_frames=60, D=None):
    """Four-segment frames and the occluder rectangle per frame (None or x0 y0 x1 y1)."""
    w = demo_segments_world()
    extra = np.array([[[-0.20, 0.42, 1.5], [0.30, 0.47, 1.5]]])     # a fourth, lower line
    seq = demo_sequence(n_frames, shift=0.2, yaw_deg=-4.0,
                        segments_world=np.concatenate([w, extra]))
    cam = Camera(K, D, (640, 480))
    rng = np.random.default_rng(7)
    frames, occl = [], []
    for f, s in enumerate(seq):
        box = None
        if f % 10 in (5, 6, 7, 8, 9) and f % 20 >= 10:      # hide line 3 now and then
            p = cam.project(s[3])
            box = (*(p.min(0) - 15.0), *(p.max(0) + 15.0))
        frames.append(render_lines(s, K, D, rng=rng, occluder=box))
        occl.append(box)
    return frames, occl


def main():
    """Render the frames, time tracking and LSD, print the figures and the goal verdicts."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--passes', type=int, default=3, help='forward+backward passes')
    ap.add_argument('--distortion', action='store_true', help='use barrel distortion')
    ap.add_argument('--rt', type=int, default=0, metavar='P',
                    help='run at SCHED_FIFO priority P (1..99; needs root or CAP_SYS_NICE)')
    args = ap.parse_args()
    if args.rt:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt))
        except (OSError, ValueError) as exc:
            ap.error(f'--rt {args.rt}: cannot set SCHED_FIFO priority: {exc}')
    D = D_BARREL if args.distortion else None
    frames, occl = scene(60, D)
    order = (frames + frames[::-1]) * args.passes

    tr = LineTracker(K, D)
    ids = tr.initialize(frames[0], n_lines=4)
    for img in frames[:5]:                       # warm-up (caches, allocator)
        tr.update(img)
    track_t, track_cpu, short = [], [], 0
    for img in order:
        c0 = time.thread_time()
        t0 = time.perf_counter()
        out = tr.update(img)
        track_t.append(time.perf_counter() - t0)
        track_cpu.append(time.thread_time() - c0)
        short += len(out.ids) < 4

    det = SegmentDetector()
    for img in frames[:3]:
        det.detect(img)
    lsd_t, lsd_cpu = [], []
    for img in order:
        c0 = time.thread_time()
        t0 = time.perf_counter()
        det.detect(img)
        lsd_t.append(time.perf_counter() - t0)
        lsd_cpu.append(time.thread_time() - c0)

    tm, tp = stats_ms(track_t)
    lm, lp = stats_ms(lsd_t)
    cm, cp = stats_ms(track_cpu)
    clm, clp = stats_ms(lsd_cpu)
    sched = f'SCHED_FIFO {args.rt}' if args.rt else 'SCHED_OTHER'
    print(f'frames: {len(order)} of 640x480, lines initialised: {len(ids)}, distortion: '
          f'{D is not None}, detector backend: {det.backend}, frames with < 4 lines '
          f'reported: {short}, tracker counters: {tr.stats}, scheduling: {sched}, load '
          f'average {os.getloadavg()[0]:.2f}')
    print(f'tracking  per frame: median {tm:.3f} ms  p95 {tp:.3f} ms  max '
          f'{1e3 * max(track_t):.3f} ms')
    print(f'{det.backend.upper():<9} per frame: median {lm:.3f} ms  p95 {lp:.3f} ms')
    print(f'thread CPU time (what this process used, less sensitive to other load): tracking '
          f'median {cm:.3f} ms p95 {cp:.3f} ms; {det.backend.upper()} median {clm:.3f} ms '
          f'p95 {clp:.3f} ms')
    print(f'ratio (median full-frame LSD / median tracking): {lm / tm:.1f}x wall clock, '
          f'{clm / cm:.1f}x CPU time')
    for what, m, p in (('wall clock', tm, tp), ('thread CPU', cm, cp)):
        print(f'{what}: goal median <= {GOAL_MEDIAN_MS} ms: '
              f'{"met" if m <= GOAL_MEDIAN_MS else "NOT met"}; goal p95 <= {GOAL_P95_MS} ms: '
              f'{"met" if p <= GOAL_P95_MS else "NOT met"}')


if __name__ == '__main__':
    main()
