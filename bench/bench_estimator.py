"""Benchmark of the estimator: latency normals -> estimate, and the highest sustained rate.

Run: python bench/bench_estimator.py   (prints Markdown tables; takes about half a minute)

* core latency: :meth:`Estimator.add_normals` for 3 lines, 30 Hz normals, 50 Hz odometry,
  a moving base (the estimator node's defaults = config/estimator.yaml);
* node callback: the estimator node's normals callback called directly (conversions, core,
  message building, publish), without transport;
* DDS latency: the estimator node as its own process (console script), the benchmark
  publishing and subscribing over Fast DDS: from publishing a normals message to receiving
  the estimate it causes;
* sustained rate: normals (and odometry at the same rate) published for 2 s at a given
  rate; sustained if every message yields an estimate and the estimator is not behind at
  the end (core: the mean processing time is below the period).
"""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from active_sfm_lines import params as schema  # noqa: E402
from active_sfm_lines.ros import msgs  # noqa: E402
from active_sfm_lines.core.estimator import Estimator  # noqa: E402
from active_sfm_lines.sim.world import SimWorld  # noqa: E402

#: the estimator node's tuned gains (its declared defaults)
PARAMS = {k: schema.get('estimator', k).default
          for k in ('alpha', 'alpha_final', 'alpha_info', 'max_substep')}


def core_latency(n=600, n_lines=3, rate=30.0, odom_rate=50.0):
    w = SimWorld(n_lines=n_lines, seed=0)
    w.set_command([0.2, -0.3, 0.2])
    e = Estimator(**PARAMS)
    lat = []
    t_odom = 0.0
    for k in range(n):
        t = k / rate
        while t_odom <= t + 1e-9:
            w.advance(t_odom)
            e.add_odom(t_odom, *w.odom_twist())
            t_odom += 1 / odom_rate
        w.advance(t)
        ids, h = w.normals()
        t0 = time.perf_counter()
        e.add_normals(t, ids, h)
        lat.append(time.perf_counter() - t0)
    return np.array(lat[20:])


def core_rate(rate, seconds=2.0):
    """Mean and p99 processing time (s) of odometry + normals at ``rate`` Hz."""
    w = SimWorld(n_lines=3, seed=0)
    w.set_command([0.2, -0.3, 0.2])
    e = Estimator(**PARAMS)
    cost = []
    for k in range(int(seconds * rate)):
        t = k / rate
        w.advance(t)
        v, om = w.odom_twist()
        ids, h = w.normals()
        t0 = time.perf_counter()
        e.add_odom(t, v, om)
        e.add_normals(t, ids, h)
        cost.append(time.perf_counter() - t0)
    cost = np.array(cost[10:])
    return cost.mean(), np.percentile(cost, 99)


def node_callback(n=600):
    """Seconds spent in EstimatorNode._on_normals (parse, core, build and publish), no DDS."""
    import rclpy
    from rclpy.parameter import Parameter

    from active_sfm_lines.ros.nodes.estimator import EstimatorNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = EstimatorNode(context=ctx, parameter_overrides=[
        Parameter(k, value=float(v)) for k, v in PARAMS.items()])
    w = SimWorld(n_lines=3, seed=0)
    w.set_command([0.2, -0.3, 0.2])
    lat = []
    try:
        for k in range(n):
            t = k / 30
            o, msg = _messages(w, t)
            node._on_odom(o)
            t0 = time.perf_counter()
            node._on_normals(msg)
            lat.append(time.perf_counter() - t0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return np.array(lat[20:])


def _messages(w, t):
    """Advance the world to t; return (Odometry, lines/normals PointCloud2) at 1000 + t."""
    from std_msgs.msg import Header
    w.advance(t)
    v, om = w.odom_twist()
    o = msgs.odom_msg(Header(stamp=msgs.sec_to_stamp(1000 + t), frame_id='odom'),
                      'base_link', (0.0, 0.0, 0.0), v, om)
    ids, h = w.normals()
    hdr = Header(stamp=msgs.sec_to_stamp(1000 + t), frame_id='camera_optical_frame')
    return o, msgs.normals_to_cloud(hdr, ids, h)


def _key(stamp):
    return int(round(stamp * 1e6))      # microseconds: float stamps do not round-trip


def echo():
    """Run the floor's stand-in: the estimator's subscriptions, no work, normals echoed."""
    import rclpy
    from rclpy.node import Node
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from active_sfm_lines.ros.nodes.common import OUT_QOS

    rclpy.init()
    node = Node('echo')
    pub = node.create_publisher(PointCloud2, 'lines/estimates', OUT_QOS)
    node.create_subscription(PointCloud2, 'lines/normals', pub.publish, OUT_QOS)
    node.create_subscription(Odometry, 'odom', lambda m: None, OUT_QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


def dds(rates=(100, 300, 500, 1000), n_latency=300, floor=False):
    """Measure the estimator node in its own process (console script, its YAML config).

    ``floor``: measure :func:`echo` instead (same messages, same loop): what rclpy and Fast
    DDS cost on this machine before the estimator does anything.
    """
    import shutil
    import subprocess

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from active_sfm_lines.ros.nodes.common import OUT_QOS
    from active_sfm_lines.ros.loop import config_file

    exe = os.path.join(os.path.dirname(sys.executable), 'estimator')
    exe = exe if os.path.exists(exe) else shutil.which('estimator')
    cmd = ([sys.executable, os.path.abspath(__file__), '--echo'] if floor else
           [exe, '--ros-args', '--params-file', config_file('estimator'),
            '-p', f'max_substep:={PARAMS["max_substep"]}', '-p', 'id_timeout:=5.0'])
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    io = Node('bench_io', context=ctx)
    got = {}
    io.create_subscription(PointCloud2, 'lines/estimates',
                           lambda m: got.setdefault(_key(msgs.stamp_to_sec(m.header.stamp)),
                                                    time.perf_counter()), OUT_QOS)
    pub_n = io.create_publisher(PointCloud2, 'lines/normals', OUT_QOS)
    pub_o = io.create_publisher(Odometry, 'odom', OUT_QOS)
    ex.add_node(io)
    w = SimWorld(n_lines=3, seed=0)
    w.set_command([0.2, -0.3, 0.2])
    state = {'t': 0.0}

    def send(t):
        o, msg = _messages(w, t)
        pub_o.publish(o)
        t0 = time.perf_counter()
        pub_n.publish(msg)
        return _key(1000 + t), t0

    try:
        t_end = time.perf_counter() + 30.0     # wait for the node and discovery
        while time.perf_counter() < t_end and not got:
            state['t'] += 1 / 30
            send(state['t'])
            ex.spin_once(timeout_sec=0.05)
        lat = []
        for k in range(n_latency):
            state['t'] += 1 / 30
            s, t0 = send(state['t'])
            t_end = time.perf_counter() + 1.0
            while s not in got and time.perf_counter() < t_end:
                ex.spin_once(timeout_sec=0.001)
            if s in got:
                lat.append(got[s] - t0)
            while time.perf_counter() < t0 + 1 / 30:
                ex.spin_once(timeout_sec=0.001)
        lat = np.array(lat[20:])
        res = []
        for rate in rates:
            sent = []
            t_start = time.perf_counter()
            n = int(2.0 * rate)
            for k in range(n):
                while time.perf_counter() < t_start + k / rate:
                    ex.spin_once(timeout_sec=0)
                state['t'] += 1 / rate
                sent.append(send(state['t'])[0])
            t_last = time.perf_counter()
            while time.perf_counter() < t_last + 0.5 and not all(s in got for s in sent):
                ex.spin_once(timeout_sec=0.001)
            recv = [got[s] for s in sent if s in got]
            lag = (max(recv) - t_last) if recv else float('nan')
            res.append((rate, len(recv), n, lag))
            state['t'] += 1.0
        return lat, res
    finally:
        ex.shutdown()
        io.destroy_node()
        rclpy.try_shutdown(context=ctx)
        proc.send_signal(2)
        proc.wait(10)


def main():
    lat = core_latency()
    print('| estimator core, 3 lines, 30 Hz | median (ms) | p99 (ms) |')
    print('|---|---|---|')
    print(f'| add_normals | {np.median(lat) * 1e3:.3f} | {np.percentile(lat, 99) * 1e3:.3f} |')
    print()
    print('| core input rate (Hz) | mean cost (ms) | p99 cost (ms) | sustained |')
    print('|---|---|---|---|')
    for r in (100, 300, 500, 1000, 2000, 5000):
        m, p = core_rate(r)
        print(f'| {r} | {m * 1e3:.3f} | {p * 1e3:.3f} | {"yes" if m < 1 / r else "no"} |')
    print()
    lat = node_callback()
    print('| estimator node callback (no DDS), 3 lines | median (ms) | p99 (ms) |')
    print('|---|---|---|')
    print(f'| _on_normals: parse, core, estimates (+ markers, status at 10 Hz), publish | '
          f'{np.median(lat) * 1e3:.3f} | {np.percentile(lat, 99) * 1e3:.3f} |')
    print()
    lat, res = dds()
    floor, _ = dds(rates=(), floor=True)
    print('| estimator node (own process) over DDS, 3 lines | median (ms) | p99 (ms) |')
    print('|---|---|---|')
    print(f'| normals published -> estimate received | {np.median(lat) * 1e3:.3f} | '
          f'{np.percentile(lat, 99) * 1e3:.3f} |')
    print(f'| floor: an echo node with the same subscriptions and no work (normals '
          f'republished) | {np.median(floor) * 1e3:.3f} | {np.percentile(floor, 99) * 1e3:.3f} |')
    print()
    print('| node input rate (Hz), 2 s | estimates / sent | last estimate after last input '
          '(ms) | sustained |')
    print('|---|---|---|---|')
    for rate, nrecv, n, lag in res:
        ok = nrecv == n and lag < 0.05
        print(f'| {rate} | {nrecv} / {n} | {lag * 1e3:.1f} | {"yes" if ok else "no"} |')


if __name__ == '__main__':
    if '--echo' in sys.argv:
        echo()
    else:
        main()
