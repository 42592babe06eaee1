"""Recording rosbag2 bags: a generic recorder node, the demo's recording, simulated bags.

* :class:`BagRecorder`: an rclpy node that subscribes to a list of topics with generic types
  (given, or discovered from the graph) and writes every message, serialized as received, into
  a :class:`bagio.BagWriter` (MCAP by default, sqlite3 on request). Usable on a live robot
  through ``active-sfm-lines record``.
* :func:`record_demo`: the closed-loop demo (ros/loop.py) with a BagRecorder in the same
  executor; for ``active-sfm-lines demo --record PATH``.
* :func:`record_sim`: a seeded simulated run (:class:`~active_sfm_lines.sim.world.SimWorld`)
  written straight to a bag without DDS (odom, lines/normals or camera images,
  ground_truth/lines), for tests and benchmarks of the replay.
* :func:`record_passive`: the passive runs of the line-filter acceptance
  (:func:`sim.passive.passive_run`: straight drive, arc, rotation in place, slow creep)
  written the same way.
"""

import time

import numpy as np

from ..guards import DeferredSignals
from ..ros import msgs
from ..ros.nodes.recorder import BagRecorder
from .bagio import BagWriter, FLUSH_PERIOD

__all__ = ['BagRecorder', 'Recorded', 'record', 'record_demo', 'record_sim', 'record_passive',
           'DEMO_TOPICS', 'demo_topics', 'DEFAULT_TOPICS', 'parse_topics']

#: Topics of the closed-loop demo and their types (the interface of docs/nodes.md).
#: ``lines/normals`` is subscribed before ``odom``, as the estimator node does: in the demo's
#: single executor, a normals and an odometry message delivered together are then handled
#: (and logged) in the order the estimator handles them, so the offline replay, which goes
#: by log time, feeds the core exactly the sequence the live node saw.
DEMO_TOPICS = {
    'lines/normals': 'sensor_msgs/msg/PointCloud2',
    'odom': 'nav_msgs/msg/Odometry',
    'lines/estimates': 'sensor_msgs/msg/PointCloud2',
    'ground_truth/lines': 'sensor_msgs/msg/PointCloud2',
    'cmd_vel': 'geometry_msgs/msg/Twist',
    'active_sfm/status': 'diagnostic_msgs/msg/DiagnosticArray',
}


def demo_topics(measurements='normals'):
    """Topics recorded from the demo: :data:`DEMO_TOPICS`, plus the camera with images."""
    topics = dict(DEMO_TOPICS)
    if measurements == 'image':
        topics['camera/image_raw'] = 'sensor_msgs/msg/Image'
        topics['camera/camera_info'] = 'sensor_msgs/msg/CameraInfo'
    return topics


#: Topics ``active-sfm-lines record`` records when none is given (types discovered).
DEFAULT_TOPICS = ['odom', 'lines/normals', 'lines/estimates', 'ground_truth/lines',
                  'cmd_vel', 'active_sfm/status', 'camera/image_raw', 'camera/camera_info']


def parse_topics(items):
    """``['odom', 'cmd_vel:geometry_msgs/msg/Twist']`` -> ``{name: type or None}``."""
    out = {}
    for item in items:
        name, sep, msgtype = item.partition(':')
        if not name:
            raise ValueError(f'bad topic {item!r}: expected NAME or NAME:pkg/msg/Type')
        out[name] = msgtype if sep else None
    return out


class Recorded(dict):
    """``{topic: message count}`` of a recording; :attr:`signum`: the signal that stopped it.

    ``signum`` is None when the recording ended by itself (duration, message count).
    """

    signum = None


def record(path, topics=None, storage='mcap', duration=None, overwrite=False, args=None,
           max_messages=None, on_ready=None, flush_period=FLUSH_PERIOD):
    """Record ``topics`` (default :data:`DEFAULT_TOPICS`) until ``duration`` s or SIGINT/TERM.

    Stopping with Ctrl-C (or SIGTERM) finishes the bag normally, like ``ros2 bag record``
    (a second signal does not cut the finishing short); a signal before the recording
    started, or an error while recording, discards it. Every message is in the file at
    most ``flush_period`` s (+0.1 s) after it arrived (:meth:`BagWriter.flush`), so a
    recorder killed outright loses only about that much: ``active-sfm-lines bag repair``
    recovers the rest. Returns a :class:`Recorded` ``{topic: message count}``.
    :param args: ROS arguments for rclpy.init (e.g. ``['--ros-args', '-r', '__ns:=/robot']``).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    topics = DEFAULT_TOPICS if topics is None else topics
    ctx = rclpy.Context()
    node = None
    executor = None
    # signals only set a flag, checked between two spins: never raised inside a callback
    # writing a message (which could leave a chunk inconsistent) or inside close()
    with DeferredSignals() as sig:
        rclpy.init(args=args, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
        try:
            executor = SingleThreadedExecutor(context=ctx)
            with BagWriter(path, storage=storage, overwrite=overwrite,
                           flush_period=flush_period) as w:
                node = BagRecorder(w, topics, context=ctx)
                executor.add_node(node)
                if on_ready is not None:
                    on_ready(node)
                sig.check()             # stopped before recording started: nothing kept
                t0 = time.monotonic()
                while ctx.ok() and sig.signum is None and (
                        duration is None or time.monotonic() - t0 < duration):
                    executor.spin_once(timeout_sec=0.05)
                    if max_messages is not None and sum(node.counts.values()) >= max_messages:
                        break
                counts = Recorded(node.counts)
                counts.signum = sig.signum
        finally:
            if executor is not None:
                executor.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return counts


def record_demo(path, duration=10.0, storage='mcap', overwrite=False, topics=None, **loop_kw):
    """Run the closed-loop demo (ros.loop.run_loop) while recording it into a bag.

    ``topics``: ``{name: type}`` (default :data:`DEMO_TOPICS`); ``loop_kw`` go to
    ``run_loop`` (sim, estimator, controller overrides, ...). Returns (Record, counts).
    """
    from ..ros.loop import run_loop
    holder = {}

    def make(ctx):
        holder['node'] = BagRecorder(w, topics or DEMO_TOPICS, context=ctx)
        return holder['node']
    extra = tuple(loop_kw.pop('extra_nodes', ()))
    with BagWriter(path, storage=storage, overwrite=overwrite, flush_period=FLUSH_PERIOD) as w:
        rec = run_loop(duration, extra_nodes=(make,) + extra, **loop_kw)
        counts = dict(holder['node'].counts)
    return rec, counts


# --------------------------------------------------------------------------------------------
# Simulated bags (no DDS)
# --------------------------------------------------------------------------------------------

#: Camera of the simulated image bags: 640x480, f = 600 px, no distortion.
SIM_K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
SIM_SIZE = (640, 480)
T0_NS = 1_700_000_000_000_000_000


def sim_command(t):
    """Return the smooth planar excitation of the simulated bags: (vx, vy, wz) at time t."""
    return np.array([0.3 * np.cos(0.6 * t), 0.25 * np.sin(0.5 * t), 0.08 * np.sin(0.9 * t)])


def _odom_msg(world, stamp, odom_frame='odom', base_frame='base_link'):
    from std_msgs.msg import Header
    return msgs.odom_msg(Header(stamp=stamp, frame_id=odom_frame), base_frame, world.pose(),
                         *world.odom_twist())


def _segments_cam(world, half=0.35):
    """Return the world lines as segments in the current camera optical frame, (N, 2, 3).

    Each is ``2 half`` long, centred on the line's point closest to the initial camera.
    """
    d, n = world.world_lines()
    c0 = world.extrinsic.t                      # initial camera centre in odom
    p_orig = np.cross(d, n)                     # closest point to the odom origin
    p0 = p_orig + d * np.sum((c0 - p_orig) * d, -1, keepdims=True)
    seg_w = np.stack([p0 - half * d, p0 + half * d], axis=1)
    Rwc, twc = world.camera_pose()
    return (seg_w - twc) @ Rwc


def record_sim(path, duration=5.0, n_lines=3, seed=0, storage='mcap', overwrite=False,
               odom_rate=50.0, normals_rate=30.0, images=False, odom_noise=0.02,
               normal_noise=2e-4, command=sim_command, camera_frame='camera_optical_frame',
               image_noise=5.0):
    """Write a simulated run into a bag without DDS; return the message counts.

    Topics: ``odom`` (nav_msgs/Odometry at ``odom_rate``), ``ground_truth/lines`` and either
    ``lines/normals`` (sim_base's angular noise) or, with ``images``, ``camera/image_raw``
    (rendered 640x480 mono8) + ``camera/camera_info``, at ``normals_rate``. Header stamps
    start at 1.7e9 s; log times equal the stamps. The base follows ``command(t)``.
    """
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header

    from ..sim.world import SimWorld
    world = SimWorld(n_lines=n_lines, seed=seed, odom_noise=odom_noise,
                     normal_noise=normal_noise, lag=0.1)
    events = []
    n_odom = int(np.floor(duration * odom_rate)) + 1
    n_norm = int(np.floor(duration * normals_rate)) + 1
    events += [(int(round(k * 1e9 / odom_rate)), 0) for k in range(n_odom)]
    events += [(int(round(k * 1e9 / normals_rate)), 1) for k in range(n_norm)]
    events.sort()
    counts = {}
    if images:
        from ..vision.render import render_lines
        rng = np.random.default_rng(seed + 1)
    with BagWriter(path, storage=storage, overwrite=overwrite) as w:
        w.add_topic('odom', 'nav_msgs/msg/Odometry')
        w.add_topic('ground_truth/lines', 'sensor_msgs/msg/PointCloud2')
        if images:
            w.add_topic('camera/image_raw', 'sensor_msgs/msg/Image')
            w.add_topic('camera/camera_info', 'sensor_msgs/msg/CameraInfo')
            info = None
        else:
            w.add_topic('lines/normals', 'sensor_msgs/msg/PointCloud2')

        def put(topic, ns, msg):
            w.write(topic, ns, serialize_message(msg))
            counts[topic] = counts.get(topic, 0) + 1
        for rel_ns, kind in events:
            t = rel_ns * 1e-9
            world.advance(t)
            world.set_command(command(t))
            ns = T0_NS + rel_ns
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            if kind == 0:
                put('odom', ns, _odom_msg(world, stamp))
                continue
            header = Header(stamp=stamp, frame_id=camera_frame)
            ids_t, d, l, h_t = world.true_lines()
            if images:
                if info is None:
                    info = msgs.kd_to_camera_info(header, SIM_K, np.zeros(5), SIM_SIZE)
                info.header = header
                img = render_lines(_segments_cam(world), SIM_K, None, SIM_SIZE, rng=rng,
                                   noise_sigma=image_noise)
                put('camera/camera_info', ns, info)
                put('camera/image_raw', ns, msgs.gray_to_image(header, img))
            else:
                ids, h = world.normals()
                put('lines/normals', ns, msgs.normals_to_cloud(header, ids, h))
            put('ground_truth/lines', ns, msgs.estimates_to_cloud(header, ids_t, d, h_t, l))
    return counts


def record_passive(path, motion='straight', duration=12.0, seed=0, odom_noise=0.0,
                   normal_noise=0.0, storage='mcap', overwrite=False, odom_rate=50.0,
                   normals_rate=30.0, camera_frame='camera_optical_frame'):
    """Write a passive run (:func:`sim.passive.passive_run`) into a bag; return the counts.

    ``motion``: a name of :data:`sim.passive.MOTIONS`. Topics ``odom``, ``lines/normals``
    and ``ground_truth/lines`` as :func:`record_sim` writes them (stamps from 1.7e9 s, log
    time = stamp, odometry first at equal stamps); the rotation in place has its camera
    :data:`sim.passive.ROTATION_MOUNT` m ahead of the axis, so replay such a bag with
    ``-p camera_xyz:=[0.25, 0.0, 0.3]`` (:func:`passive_params` gives the overrides).
    """
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header

    from ..sim.passive import passive_run
    run = passive_run(motion, duration=duration, seed=seed, odom_noise=odom_noise,
                      normal_noise=normal_noise, odom_rate=odom_rate,
                      normals_rate=normals_rate)
    counts = {}
    with BagWriter(path, storage=storage, overwrite=overwrite) as w:
        for topic, typ in (('odom', 'nav_msgs/msg/Odometry'),
                           ('lines/normals', 'sensor_msgs/msg/PointCloud2'),
                           ('ground_truth/lines', 'sensor_msgs/msg/PointCloud2')):
            w.add_topic(topic, typ)

        def put(topic, ns, msg):
            w.write(topic, ns, serialize_message(msg))
            counts[topic] = counts.get(topic, 0) + 1

        def stamp_of(t):
            ns = T0_NS + int(round(t * 1e9))
            return ns, Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        for kind, i in run.events:
            if kind == 'odom':
                ns, stamp = stamp_of(run.odom_t[i])
                put('odom', ns, msgs.odom_msg(Header(stamp=stamp, frame_id='odom'),
                                              'base_link', run.odom_pose[i], run.odom_v[i],
                                              run.odom_w[i]))
                continue
            t, ids, h = run.normals[i]
            _, ids_t, d, l, h_t = run.truth[i]
            ns, stamp = stamp_of(t)
            header = Header(stamp=stamp, frame_id=camera_frame)
            put('lines/normals', ns, msgs.normals_to_cloud(header, ids, h))
            put('ground_truth/lines', ns, msgs.estimates_to_cloud(header, ids_t, d, h_t, l))
    return counts


def passive_params(motion):
    """Estimator overrides a passive bag needs: the camera mount of the rotation in place."""
    from ..sim.passive import ROTATION_MOUNT
    from ..core.extrinsic import Extrinsic
    if motion != 'rotation':
        return {}
    return {'camera_xyz': [ROTATION_MOUNT, 0.0, float(Extrinsic().t[2])]}
