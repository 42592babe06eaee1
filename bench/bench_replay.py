"""Benchmark: offline replay speed (bag seconds per wall second), normals bags and image bags.

Run standalone: ``python bench/bench_replay.py [--duration S] [--image-duration S]
[--method observer|filter] [--no-images]``.

* normals bag: three lines, ``lines/normals`` at 30 Hz and ``odom`` at 50 Hz (simulated,
  record.record_sim), replayed through the estimator (goal >= 50x real time). Reported for
  the replay loop (read, deserialize, estimator, estimates) and for the whole ``replay``
  command (plus the output bag, CSVs, figures), with a breakdown of where the time goes.
* image bag: 640x480 mono8 images at 30 Hz with camera_info, three lines, half the motion of
  the normals bag (the lines stay in view), the tracker run first (goal >= 5x real time).
"""

import argparse
import os
import shutil
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from active_sfm_lines.ros import msgs  # noqa: E402
from active_sfm_lines.bags.bagio import BagReader  # noqa: E402
from active_sfm_lines.bags.record import record_sim, sim_command  # noqa: E402
from active_sfm_lines.bags.replay import (estimator_params, NodeCore, replay,  # noqa: E402
                                          replay_bag)

GOAL_NORMALS = 50.0
GOAL_IMAGES = 5.0
GOAL_FILTER = 30.0


def best(f, repeats):
    """Run f() ``repeats`` times; return (min wall time, last result)."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times)), out


def breakdown(bag, params):
    """Seconds spent reading + deserializing, in the node path (core), in the core alone.

    Only the core of ``params['method']`` runs, as in the replay loop (replay_bag).
    """
    t0 = time.perf_counter()
    with BagReader(bag) as rd:
        items = list(rd.messages(['odom', 'lines/normals', 'ground_truth/lines']))
    t_read = time.perf_counter() - t0
    node = NodeCore(params, both=False)
    t0 = time.perf_counter()
    for topic, _, m in items:
        if topic == 'odom':
            node.on_odom(m)
        elif topic == 'lines/normals':
            node.on_normals(m)
    t_node = time.perf_counter() - t0
    conv = [(topic, msgs.stamp_to_sec(m.header.stamp),
             msgs.odom_twist(m) if topic == 'odom' else msgs.cloud_to_normals(m))
            for topic, _, m in items if topic != 'ground_truth/lines']
    core = NodeCore(params, both=False).core
    t0 = time.perf_counter()
    for topic, t, x in conv:
        if topic == 'odom':
            core.add_odom(t, *x)
        else:
            core.add_normals(t, *x)
    t_core = time.perf_counter() - t0
    return t_read, t_node, t_core


def main():
    """Write the bags, time the replays, print the figures and the goal verdicts."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=30.0, help='normals bag length (s)')
    ap.add_argument('--image-duration', type=float, default=10.0, help='image bag length (s)')
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--method', choices=('observer', 'filter'), default='observer',
                    help='estimator parameter method (only its core runs, as in replay)')
    ap.add_argument('--no-images', action='store_true', help='skip the image bag')
    a = ap.parse_args()
    params = estimator_params('', {'method': a.method})
    tmp = tempfile.mkdtemp(prefix='bench_replay_')
    try:
        bag = os.path.join(tmp, 'normals')
        c = record_sim(bag, duration=a.duration, n_lines=3)
        print(f'normals bag: {a.duration:g} s, {c}')
        print(f'method {a.method}')
        t_loop, m_loop, res = best(lambda: replay_bag(bag, params), a.repeats)
        dur = res.bag_duration
        n = 0

        def full():
            nonlocal n
            n += 1
            return replay(bag, os.path.join(tmp, f'out{n}'), method=a.method)
        t_full, m_full, _ = best(full, a.repeats)
        t_nofig, _, _ = best(lambda: replay(bag, os.path.join(tmp, f'nofig{time.time_ns()}'),
                                            figures=False, method=a.method), a.repeats)
        t_read, t_node, t_core = breakdown(bag, params)
        v_loop, v_full = dur / t_loop, dur / t_full
        print(f'  replay loop (read + estimator): {t_loop:.3f} s best, {m_loop:.3f} s median '
              f'-> {v_loop:.1f}x real time')
        print(f'  whole replay command: {t_full:.3f} s best ({m_full:.3f} median) -> '
              f'{v_full:.1f}x; without figures {t_nofig:.3f} s -> {dur / t_nofig:.1f}x')
        print(f'  breakdown per bag second: read+deserialize {1e3 * t_read / dur:.1f} ms, '
              f'node path (checks, conversions, core) {1e3 * t_node / dur:.1f} ms, '
              f'core ({params["method"]}) alone {1e3 * t_core / dur:.1f} ms '
              f'(ceiling {dur / t_core:.0f}x)')
        print(f'  goal >= {GOAL_NORMALS:g}x: {"MET" if v_loop >= GOAL_NORMALS else "NOT MET"} '
              f'(loop), {"MET" if v_full >= GOAL_NORMALS else "NOT MET"} (whole command)')
        if a.method == 'filter':
            print(f'  issue 11 goal >= {GOAL_FILTER:g}x with the filter: '
                  f'{"MET" if v_loop >= GOAL_FILTER else "NOT MET"} (loop), '
                  f'{"MET" if v_full >= GOAL_FILTER else "NOT MET"} (whole command)')
        if a.no_images:
            return

        ibag = os.path.join(tmp, 'images')
        t0 = time.perf_counter()
        # half the excitation of the normals bag, so that the three lines stay in the
        # 640x480 view (the tracker loses a line leaving the image and re-acquires it later)
        c = record_sim(ibag, duration=a.image_duration, n_lines=3, images=True,
                       command=lambda t: 0.5 * sim_command(t))
        print(f'image bag: {a.image_duration:g} s, {c} (rendered in '
              f'{time.perf_counter() - t0:.1f} s)')
        t_img, m_img, res = best(lambda: replay_bag(ibag), a.repeats)
        v_img = res.bag_duration / t_img
        tr = res.tracker
        print(f'  replay loop with the tracker: {t_img:.3f} s best ({m_img:.3f} median) -> '
              f'{v_img:.1f}x real time; tracker {1e3 * tr["tracker_time_s"] / tr["frames"]:.2f}'
              f' ms/frame, {tr["frames_without_lines"]} frames without lines, '
              f'{len({i for _, _, _, r in res.est for i in r["ids"].tolist()})} ids')
        print(f'  goal >= {GOAL_IMAGES:g}x: {"MET" if v_img >= GOAL_IMAGES else "NOT MET"}')
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
