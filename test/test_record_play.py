"""Recording over DDS, live replay with /clock, and the equivalence of the three paths.

A short closed-loop demo run (sim_base + estimator + controller over Fast DDS) is recorded
with the generic recorder; the bag replayed offline must reproduce the estimates the live
estimator published, and played into a fresh estimator with use_sim_time must give the same
final errors (within 10 %). The runs are on simulated time (:class:`stepping.Stepper`: the
demo with ``clock='sim'``, the play with :meth:`BagPlayer.run_stepped`), so they are the
same on a loaded machine.
"""

import json
import os
import signal
import time

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
import yaml

rclpy = pytest.importorskip('rclpy')
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from active_sfm_lines import cli  # noqa: E402
from active_sfm_lines.ros import msgs  # noqa: E402
from active_sfm_lines.bags.bagio import BagReader, BagWriter  # noqa: E402
from geometry_helpers import final_errors  # noqa: E402
from active_sfm_lines.ros.nodes.estimator import EstimatorNode  # noqa: E402
from active_sfm_lines.ros.loop import config_file  # noqa: E402
from active_sfm_lines.bags.record import record, record_demo, record_sim  # noqa: E402
from active_sfm_lines.ros.nodes.player import BagPlayer  # noqa: E402
from active_sfm_lines.ros.nodes.recorder import BagRecorder  # noqa: E402
from active_sfm_lines.bags.replay import replay_bag  # noqa: E402
from active_sfm_lines.ros.stepping import isolated_context, Stepper  # noqa: E402


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_recorder_generic_types_read_back_by_rosbags(tmp_path, storage):
    ctx = isolated_context()
    try:
        talker = rclpy.create_node('talker', context=ctx)
        pub_s = talker.create_publisher(String, 'chatter', 10)
        pub_o = talker.create_publisher(
            Odometry, 'odom', QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        n = {'k': 0}

        def tick():
            n['k'] += 1
            pub_s.publish(String(data=f'hello {n["k"]}'))
            o = Odometry(child_frame_id='base_link')
            o.twist.twist.linear.x = 0.1 * n['k']
            pub_o.publish(o)
        talker.create_timer(0.02, tick)
        bag = tmp_path / 'bag'
        with BagWriter(bag, storage=storage) as w:
            # types discovered from the graph (one publisher best effort), one given
            rec = BagRecorder(w, {'chatter': None, 'odom': None,
                                  'cmd_vel': 'geometry_msgs/msg/Twist'}, context=ctx)
            stepper = Stepper(ctx, [talker, rec])
            while min(rec.counts.get('/odom', 0), rec.counts.get('/chatter', 0)) <= 20:
                assert stepper.elapsed < 3.0, rec.counts
                stepper.step()
            stepper.shutdown()
            counts = dict(rec.counts)
            rec.destroy_node()
        talker.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert counts['/chatter'] > 20 and counts['/odom'] > 20 and counts['/cmd_vel'] == 0
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == storage and meta['version'] == 9
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types == {'/chatter': 'std_msgs/msg/String', '/odom': 'nav_msgs/msg/Odometry',
                         '/cmd_vel': 'geometry_msgs/msg/Twist'}
        texts, vx = [], []
        for c, _, data in r.messages():
            m = store.deserialize_cdr(data, c.msgtype)
            if c.topic == '/chatter':
                texts.append(m.data)
            else:
                vx.append(m.twist.twist.linear.x)
                assert m.child_frame_id == 'base_link'
        odom_qos = [c for c in r.connections if c.topic == '/odom'][0]
        assert 'best_effort' in str(odom_qos.ext.offered_qos_profiles).lower() or \
            'BEST_EFFORT' in str(odom_qos.ext.offered_qos_profiles)
    assert texts[0].startswith('hello') and len(texts) == counts['/chatter']
    assert np.all(np.diff(vx) > 0)


def test_record_stops_cleanly_on_sigint(tmp_path):
    bag = tmp_path / 'bag'

    def ready(node):
        pub = node.create_publisher(String, 'chatter', 10)
        node.create_timer(0.02, lambda: pub.publish(String(data='x')))
        t0 = time.monotonic()

        def maybe_stop():
            if time.monotonic() - t0 > 1.0:
                os.kill(os.getpid(), signal.SIGINT)
        node.create_timer(0.1, maybe_stop)
    counts = record(bag, {'chatter': 'std_msgs/msg/String'}, storage='sqlite3', duration=10.0,
                    on_ready=ready)
    assert counts['/chatter'] > 10
    with BagReader(bag) as rd:
        assert rd.message_counts() == {'/chatter': counts['/chatter']}


def _clouds(bag, topic):
    with BagReader(bag) as rd:
        return {msgs.stamp_to_sec(m.header.stamp): msgs.cloud_to_estimates(m)
                for _, _, m in rd.messages([topic])}


def test_demo_bag_replays_offline_and_live_like_the_live_run(tmp_path):
    bag = tmp_path / 'demo'
    rec, counts = record_demo(bag, duration=5.0, sim={'n_lines': 3, 'seed': 0}, clock='sim')
    assert counts['/lines/normals'] > 100 and counts['/odom'] > 200
    live = _clouds(bag, 'lines/estimates')
    truth = _clouds(bag, 'ground_truth/lines')
    assert len(live) > 100

    # offline: same estimates as the live estimator, same final errors
    r = replay_bag(bag)
    off = {t: (x['ids'], x['d'], x['h'], x['l']) for _, _, t, x in r.est}
    common = sorted(set(live) & set(off))
    assert len(common) >= len(live) - 2
    diff = max(max(np.abs(live[t][k] - off[t][k]).max() for k in (1, 2, 3)) for t in common)
    # final errors at the last stamp both have (a run can end between a normals message
    # and its estimate reaching the recorder)
    both = set(common)
    e_live = final_errors({t: live[t] for t in both}, truth)
    e_off = final_errors({t: off[t] for t in both}, truth)
    print(f'\noffline replay vs live estimates: largest difference {diff:.3g} over '
          f'{len(common)} messages; final errors live {e_live}, offline {e_off}')
    assert sorted(e_live) == [0, 1, 2]
    assert diff < 1e-9
    for i in e_live:
        assert e_off[i] == pytest.approx(e_live[i], rel=1e-6, abs=1e-9)
    e_rec = {i: float(e[-1]) for i, (_, e) in rec.errors().items()}
    assert sorted(e_rec) == [0, 1, 2] and all(np.isfinite(list(e_rec.values())))

    # live replay: play odom + normals into a fresh estimator running on /clock
    ctx = isolated_context(['--ros-args', '--params-file', config_file('estimator')])
    got = {}
    try:
        est = EstimatorNode(context=ctx,
                            parameter_overrides=[Parameter('use_sim_time', value=True)])
        col = rclpy.create_node('collector', context=ctx)
        col.create_subscription(PointCloud2, 'lines/estimates', lambda m: got.__setitem__(
            msgs.stamp_to_sec(m.header.stamp), msgs.cloud_to_estimates(m)), 10)
        reader = BagReader(bag)
        player = BagPlayer(reader, topics=['odom', 'lines/normals'], context=ctx, clock=False)
        stepper = Stepper(ctx, [est, col, player], t0=1.0)
        played = player.run_stepped(stepper)       # /clock = log time, each message handled
        sim_now = est.get_clock().now().nanoseconds
        stepper.shutdown()
        player.destroy_node()
        reader.close()
        est.destroy_node()
        col.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    with BagReader(bag) as rd:
        end_ns = rd.end_ns
    assert played == {'odom': counts['/odom'], 'lines/normals': counts['/lines/normals']}
    assert abs(sim_now - end_ns) < 0.2e9          # the estimator's clock followed /clock
    both &= set(got)
    e_live = final_errors({t: live[t] for t in both}, truth)
    e_play = final_errors({t: got[t] for t in both}, truth)
    print(f'live replay (play into an estimator with use_sim_time): {len(got)} estimates, '
          f'final errors {e_play} (live {e_live})')
    assert sorted(e_play) == [0, 1, 2] and len(got) >= len(live) - 2
    for i in e_live:
        assert e_play[i] == pytest.approx(e_live[i], rel=0.10)


def test_play_cli_publishes_everything(tmp_path, capsys):
    bag = tmp_path / 'sim'
    c = record_sim(bag, duration=1.0)
    js = tmp_path / 'p.json'
    rc = cli.main(['play', str(bag), '--rate', '4', '--delay', '0', '--json', str(js)])
    assert rc == 0
    s = json.loads(js.read_text())
    assert s['messages'] == {'/' + k: v for k, v in c.items()} or \
        {k.lstrip('/'): v for k, v in s['messages'].items()} == c
    assert s['wall_time'] < 2.0
    rc = cli.main(['play', str(bag), '--topics', 'nope'])
    assert rc == 2 and 'missing topic' in capsys.readouterr().err


def test_replay_builds_the_estimator_the_node_builds():
    """Same declared parameters, defaults, ranges and the same core as the estimator node."""
    from active_sfm_lines.bags import replay as rp
    ctx = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', config_file('estimator')], context=ctx)
    try:
        node = EstimatorNode(context=ctx)
        from active_sfm_lines import params as schema
        names = {n for n in node._parameters if n not in
                 ('use_sim_time', 'start_type_description_service')}
        assert names == {q.name for q in schema.ESTIMATOR}
        p = rp.estimator_params()
        for d in node.describe_parameters(sorted(names)):
            value = node.get_parameter(d.name).value
            if isinstance(value, str):
                assert value == p[d.name], d.name
            else:
                assert np.allclose(np.asarray(value, float), p[d.name]), d.name
            q = next(q for q in schema.ESTIMATOR if q.name == d.name)
            assert d.description == q.description and d.read_only == q.read_only, d.name
            if q.lo is not None:
                r = d.floating_point_range[0]
                assert (r.from_value, r.to_value) == (q.lo, q.hi), d.name
        assert node.core.method == rp.make_estimator(p).method
        for attr in ('noise_h', 'noise_twist', 'converged_std', 'initial_depth', 'max_gap'):
            assert getattr(node.core.filter, attr) == getattr(rp.make_estimator(p).filter, attr)
        a, b = node.core.observer, rp.make_estimator(p).observer
        for attr in ('alpha', 'alpha_final', 'alpha_info', 'initial_depth', 'id_timeout',
                     'max_gap', 'odom_hold', 'gain_bucket'):
            assert getattr(a, attr) == getattr(b, attr), attr
        assert a.obs.max_substep == b.obs.max_substep
        assert a.twists.smoothing == b.twists.smoothing
        assert getattr(a, 'odom_knots', None) == getattr(b, 'odom_knots', None)
        assert np.array_equal(a.extrinsic.R, b.extrinsic.R)
        assert np.array_equal(a.extrinsic.t, b.extrinsic.t)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_replay_tracks_images_like_the_line_tracker_node(tmp_path):
    """The offline TrackerCore publishes what LineTrackerNode publishes, image for image."""
    from active_sfm_lines.bags import replay as rp
    from active_sfm_lines.ros.nodes.line_tracker import LineTrackerNode
    bag = tmp_path / 'img'
    record_sim(bag, duration=1.0, images=True)
    ctx = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', config_file('line_tracker')], context=ctx)
    try:
        node = LineTrackerNode(context=ctx)
        published = []
        node.pub.publish = published.append          # capture, no DDS needed
        from active_sfm_lines import params as schema
        names = {n for n in node._parameters
                 if n not in ('use_sim_time', 'start_type_description_service')}
        assert names == {q.name for q in schema.TRACKER}
        p = rp.tracker_params()
        assert p['n_lines'] == node.n_lines and p['camera_frame'] == node.camera_frame
        assert rp.TrackerCore(p).params == node.params
        core = rp.TrackerCore(p)
        offline = []
        with BagReader(bag) as rd:
            for topic, _, m in rd.messages(['camera/camera_info', 'camera/image_raw']):
                if topic.endswith('camera_info'):
                    node._on_info(m)
                    core.on_info(m)
                else:
                    node._on_image(m)
                    c = core.on_image(m)
                    if c is not None:
                        offline.append(c)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert len(published) == len(offline) == 31
    for a, b in zip(published, offline):
        assert a.header == b.header and bytes(a.data) == bytes(b.data)
