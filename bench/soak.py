"""Soak test: the closed loop for a long time, every node in its own process, on wall time.

Run: python bench/soak.py [--duration 1800] [--json out/soak.json]
(30 minutes by default; prints a Markdown summary; exit status 1 if a criterion fails)

sim_base (30 Hz normals, 50 Hz odometry), estimator and controller (50 Hz control) run as
their console scripts with config/*.yaml (the controller with ``max_duration`` 1e6, so that
it keeps moving for the whole run), as on a robot. This process runs a probe node that
subscribes to lines/normals, odom, lines/estimates and cmd_vel, and every ``--sample`` s
reads each node's resident memory (VmRSS in /proc/<pid>/status).

Criteria (issue 12, item 7):

* memory: each node's RSS grows by less than 5 MB from the end of the first minute to the
  end of the run (the growth of the sum of the three is reported too);
* latency: the p99 of the estimate latency (receive time at the probe - the normals' stamp,
  i.e. sim_base's publication -> estimator -> probe, two DDS hops and the estimator's work)
  over the last 5 minutes is within 20 % of that over the first 5 minutes.

Wall time is what is soaked here; the figures depend on the load of the machine. Per minute
it also reports the latency median and p99, the machine's load average and each node's CPU
time per second (utime + stime from /proc/<pid>/stat): work per message that grew would show
there, whatever the load. ``--nice N`` runs the nodes and the probe at that niceness (a
negative one needs root), as a robot would give its control loop priority over other work;
``--rt P`` gives them real-time (SCHED_FIFO) priority P instead, as robot control loops
usually run, so that other work on the machine cannot delay them.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..'))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))

NODES = ('sim_base', 'estimator', 'controller')


def _script(name):
    for d in (os.path.dirname(sys.executable), os.path.join(sys.prefix, 'bin')):
        p = os.path.join(d, name)
        if os.access(p, os.X_OK):
            return p
    p = shutil.which(name)
    if p is None:
        raise SystemExit(f'soak: console script {name} not found (pip install . first)')
    return p


def rss_kb(pid):
    """Resident set size (kB) of process ``pid``; None if it is gone."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def cpu_s(pid):
    """User + system CPU time (s) of process ``pid``; None if it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return None


def loadavg():
    with open('/proc/loadavg') as f:
        return float(f.read().split()[0])


def _priority(nice=0, rt=0):
    """Apply niceness and, if ``rt`` > 0, SCHED_FIFO priority ``rt`` to this process."""
    if nice:
        os.nice(nice)
    if rt:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt))


def start_nodes(log_dir, nice=0, rt=0):
    from active_sfm_lines.ros.paths import config_file
    procs = {}
    for n in NODES:
        args = [_script(n), '--ros-args', '--params-file', config_file(n)]
        if n == 'controller':
            args += ['-p', 'max_duration:=1000000.0']
        log = open(os.path.join(log_dir, f'{n}.log'), 'w')
        procs[n] = (subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT,
                                     preexec_fn=(lambda: _priority(nice, rt))
                                     if (nice or rt) else None),
                    log)
    return procs


def stop_nodes(procs):
    for p, _ in procs.values():
        if p.poll() is None:
            p.send_signal(2)
    for p, log in procs.values():
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        log.close()


def percentile(x, q):
    return float(np.percentile(x, q)) if len(x) else float('nan')


def run(duration, sample, warmup, window, log_dir, nice=0, rt=0):
    import rclpy
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2

    from active_sfm_lines.ros import msgs
    from active_sfm_lines.ros.nodes.common import OUT_QOS, SENSOR_QOS

    os.makedirs(log_dir, exist_ok=True)
    procs = start_nodes(log_dir, nice, rt)
    _priority(nice, rt)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('soak_probe', context=ctx)
    est = []                                       # (receive wall s, latency s, n lines)
    counts = {'normals': 0, 'odom': 0, 'cmd_vel': 0, 'estimates': 0}
    cmd_t = []

    def now():
        return node.get_clock().now().nanoseconds * 1e-9

    def on_est(m):
        t = now()
        counts['estimates'] += 1
        est.append((t, t - msgs.stamp_to_sec(m.header.stamp), m.width))

    def on_cmd(m):
        counts['cmd_vel'] += 1
        cmd_t.append(now())

    node.create_subscription(PointCloud2, 'lines/estimates', on_est, OUT_QOS)
    node.create_subscription(Twist, 'cmd_vel', on_cmd, SENSOR_QOS)
    node.create_subscription(PointCloud2, 'lines/normals',
                             lambda m: counts.__setitem__('normals', counts['normals'] + 1),
                             SENSOR_QOS)
    node.create_subscription(Odometry, 'odom',
                             lambda m: counts.__setitem__('odom', counts['odom'] + 1),
                             SENSOR_QOS)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    mem = []                                       # (s since start, {node: kB})
    cpu = []                                       # (s since start, load, {node: CPU s})
    try:
        t_wait = time.monotonic() + 60.0           # until the loop is up
        while not est and time.monotonic() < t_wait:
            ex.spin_once(timeout_sec=0.05)
        if not est:
            raise SystemExit('soak: no estimate within 60 s (see the node logs in '
                             f'{log_dir})')
        t0 = time.monotonic()
        wall0 = now()
        next_sample = t0
        while time.monotonic() - t0 < duration:
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_sample:
                mem.append((time.monotonic() - t0, {n: rss_kb(p.pid)
                                                    for n, (p, _) in procs.items()}))
                cpu.append((time.monotonic() - t0, loadavg(),
                            {n: cpu_s(p.pid) for n, (p, _) in procs.items()}))
                next_sample += sample
                dead = [n for n, (p, _) in procs.items() if p.poll() is not None]
                if dead:
                    raise SystemExit(f'soak: {dead} exited (logs in {log_dir})')
        mem.append((time.monotonic() - t0, {n: rss_kb(p.pid) for n, (p, _) in procs.items()}))
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        stop_nodes(procs)
    est = np.array([e for e in est if e[0] >= wall0])
    rel = est[:, 0] - wall0
    lat = est[:, 1]
    first = lat[rel < window]
    last = lat[rel >= rel.max() - window]
    out = {'duration_s': duration, 'window_s': window, 'warmup_s': warmup,
           'rates_hz': {k: v / duration for k, v in counts.items()},
           'latency_ms': {
               'first_window': {'median': 1e3 * percentile(first, 50),
                                'p99': 1e3 * percentile(first, 99), 'n': int(len(first))},
               'last_window': {'median': 1e3 * percentile(last, 50),
                               'p99': 1e3 * percentile(last, 99), 'n': int(len(last))},
               'whole': {'median': 1e3 * percentile(lat, 50), 'p99': 1e3 * percentile(lat, 99),
                         'max': 1e3 * float(lat.max())}}}
    p99_first = out['latency_ms']['first_window']['p99']
    p99_last = out['latency_ms']['last_window']['p99']
    out['latency_ms']['p99_change'] = (p99_last - p99_first) / p99_first
    base = next(m for t, m in mem if t >= warmup)
    end = mem[-1][1]
    growth = {n: (end[n] - base[n]) / 1024 for n in NODES}
    peak = {n: (max(m[n] for t, m in mem if t >= warmup) - base[n]) / 1024 for n in NODES}
    out['memory_mb'] = {
        'after_warmup': {n: base[n] / 1024 for n in NODES},
        'end': {n: end[n] / 1024 for n in NODES},
        'growth': growth, 'peak_growth': peak,
        'growth_total': sum(growth.values()),
        'samples': [(round(t, 1), {n: m[n] for n in NODES}) for t, m in mem]}
    minutes = []
    for m in range(int(duration // 60)):
        sel = lat[(rel >= 60 * m) & (rel < 60 * (m + 1))]
        c = [x for x in cpu if 60 * m <= x[0] < 60 * (m + 1)]
        row = {'minute': m, 'median_ms': 1e3 * percentile(sel, 50),
               'p99_ms': 1e3 * percentile(sel, 99),
               'load': float(np.mean([x[1] for x in c])) if c else float('nan')}
        if len(c) >= 2 and (c[-1][0] - c[0][0]) > 0:
            row['cpu_ms_per_s'] = {n: 1e3 * (c[-1][2][n] - c[0][2][n]) / (c[-1][0] - c[0][0])
                                   for n in NODES}
        minutes.append(row)
    out['per_minute'] = minutes
    out['nice'] = nice
    out['rt'] = rt
    out['pass'] = {'memory': all(g < 5.0 for g in growth.values()),
                   'latency': abs(out['latency_ms']['p99_change']) <= 0.20}
    return out


def report(r):
    lm, mm = r['latency_ms'], r['memory_mb']
    rows = [f"Soak, {r['duration_s'] / 60:.0f} min (rates: " + ', '.join(
        f'{k} {v:.1f} Hz' for k, v in r['rates_hz'].items()) + ')', '',
        '| node | RSS after 1 min (MB) | at the end | growth | largest growth |',
        '|---|---|---|---|---|']
    for n in NODES:
        rows.append(f"| {n} | {mm['after_warmup'][n]:.1f} | {mm['end'][n]:.1f} | "
                    f"{mm['growth'][n]:+.2f} | {mm['peak_growth'][n]:+.2f} |")
    rows += ['', '| estimate latency | median (ms) | p99 (ms) | estimates |', '|---|---|---|---|']
    for k, name in (('first_window', 'first 5 min'), ('last_window', 'last 5 min')):
        rows.append(f"| {name} | {lm[k]['median']:.2f} | {lm[k]['p99']:.2f} | {lm[k]['n']} |")
    rows += ['', '| minute | latency median (ms) | p99 (ms) | load average | CPU ms/s ' +
             ' / '.join(NODES) + ' |', '|---|---|---|---|---|']
    for row in r['per_minute']:
        c = row.get('cpu_ms_per_s')
        cpu = ' / '.join(f'{c[n]:.0f}' for n in NODES) if c else ''
        rows.append(f"| {row['minute']} | {row['median_ms']:.2f} | {row['p99_ms']:.2f} | "
                    f"{row['load']:.2f} | {cpu} |")
    rows += ['', f"p99 change {100 * lm['p99_change']:+.1f} % (criterion: within 20 %); "
             f"memory growth total {mm['growth_total']:+.2f} MB (criterion: each node < 5 MB)",
             f"pass: {r['pass']}"]
    return '\n'.join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=1800.0, help='seconds (default 1800)')
    ap.add_argument('--sample', type=float, default=10.0, help='memory sample period (s)')
    ap.add_argument('--warmup', type=float, default=60.0, help='memory baseline time (s)')
    ap.add_argument('--window', type=float, default=300.0, help='latency windows (s)')
    ap.add_argument('--nice', type=int, default=0,
                    help='niceness of the nodes and the probe (negative: priority; root)')
    ap.add_argument('--rt', type=int, default=0,
                    help='SCHED_FIFO priority (1-99) of the nodes and the probe (root); 0: none')
    ap.add_argument('--json', help='write the results here')
    ap.add_argument('--logs', default='out/soak_logs', help='node logs directory')
    a = ap.parse_args(argv)
    if not (a.duration > a.warmup and a.duration >= a.window > 0):
        ap.error('need duration > warmup and duration >= window > 0')
    r = run(a.duration, a.sample, a.warmup, a.window, a.logs, a.nice, a.rt)
    print(report(r))
    if a.json:
        from active_sfm_lines.core.metrics import write_atomically
        write_atomically(a.json, lambda f: json.dump(r, f, indent=1))
    return 0 if all(r['pass'].values()) else 1


if __name__ == '__main__':
    sys.exit(main())
