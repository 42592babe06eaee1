"""Tests for active_sfm_lines.bags.bagio (rosbag2 bag writing and reading through rosbags)."""

import json
import os
from pathlib import Path
import sys

from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header
import yaml

from active_sfm_lines.bags import bagio
from active_sfm_lines.bags.bagio import (BagError, BagExistsError, BagReader, BagTopicError,
                                         BagWriter)
from active_sfm_lines.ros.msgs import cloud_to_normals, normals_to_cloud

TYPES = {
    '/odom': 'nav_msgs/msg/Odometry',
    '/lines/normals': 'sensor_msgs/msg/PointCloud2',
    '/camera/image_raw': 'sensor_msgs/msg/Image',
    '/camera/camera_info': 'sensor_msgs/msg/CameraInfo',
}
T0 = 1_700_000_000_000_000_000


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def make_odom(i, ns):
    m = Odometry()
    m.header = Header(frame_id='odom', stamp=stamp(ns))
    m.child_frame_id = 'base_link'
    m.pose.pose.position.x = 0.5 * i
    m.pose.pose.position.y = -1.25
    m.pose.pose.orientation.z = 0.6
    m.pose.pose.orientation.w = 0.8
    m.twist.twist.linear.x = 0.1 * (i + 1)
    m.twist.twist.angular.z = -0.03 * i
    m.pose.covariance[0] = 1e-3 * (i + 1)
    return m


def make_cloud(i, ns):
    rng = np.random.default_rng(i)
    h = rng.normal(size=(3, 3))
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    return normals_to_cloud(Header(frame_id='cam_optical', stamp=stamp(ns)), [4, 7, 9 + i], h)


def make_image(i, ns):
    m = Image()
    m.header = Header(frame_id='cam_optical', stamp=stamp(ns))
    m.height, m.width, m.encoding, m.step = 4, 6, 'mono8', 6
    m.data = bytes((7 * i + k) % 256 for k in range(24))
    return m


def make_info(i, ns):
    m = CameraInfo()
    m.header = Header(frame_id='cam_optical', stamp=stamp(ns))
    m.height, m.width = 480, 640
    m.distortion_model = 'plumb_bob'
    m.d = [0.01 * i, -0.02, 0.0, 0.0, 0.001]
    m.k = [500.0 + i, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0]
    m.p = [500.0, 0.0, 320.0, 0.0, 0.0, 501.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    return m


MAKERS = {
    '/odom': (make_odom, 20_000_000),               # 50 Hz
    '/lines/normals': (make_cloud, 33_333_333),     # 30 Hz
    '/camera/image_raw': (make_image, 33_333_333),
    '/camera/camera_info': (make_info, 33_333_333),
}


def expected_messages(n=5):
    """Return [(topic, stamp_ns, msg)] in time order (ties broken by topic name)."""
    out = []
    for topic, (make, period) in MAKERS.items():
        for i in range(n):
            ns = T0 + i * period + 1000
            out.append((topic, ns, make(i, ns)))
    out.sort(key=lambda x: (x[1], x[0]))
    return out


def write_bag(path, storage, messages=None, **kwargs):
    """Write ``messages`` (default: expected_messages()) in reverse time order."""
    messages = expected_messages() if messages is None else messages
    with BagWriter(path, storage=storage, **kwargs) as bag:
        for topic, msgtype in TYPES.items():
            bag.add_topic(topic.lstrip('/'), msgtype)     # relative names are accepted
        for topic, ns, msg in reversed(messages):
            bag.write(topic, ns, msg)
    return messages


def storage_file(path):
    files = [p for p in Path(path).iterdir() if p.name != 'metadata.yaml']
    assert len(files) == 1, files
    return files[0]


@pytest.fixture(params=bagio.STORAGES)
def storage(request):
    return request.param


@pytest.fixture
def bag(tmp_path, storage):
    """Return (path, messages) of a bag with the four topics, 5 messages each."""
    path = tmp_path / f'bag_{storage}'
    return path, write_bag(path, storage)


# --------------------------------------------------------------------------------------------
# Round trip
# --------------------------------------------------------------------------------------------

def test_round_trip(bag, storage):
    path, expected = bag
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]   # no temp left
    ext = {'mcap': '.mcap', 'sqlite3': '.db3'}[storage]
    assert storage_file(path).suffix == ext

    with BagReader(path) as reader:
        assert reader.topics() == TYPES
        assert reader.message_counts() == {t: 5 for t in TYPES}
        assert reader.message_count == 20
        assert reader.start_ns == expected[0][1]
        assert reader.end_ns == expected[-1][1]
        assert reader.duration_ns == expected[-1][1] - expected[0][1]
        got = list(reader.messages())

    assert len(got) == len(expected)
    stamps = [ns for _, ns, _ in got]
    assert stamps == sorted(stamps)
    # Same multiset of (topic, stamp, message); order among equal stamps is unspecified.
    key = [(t, ns) for t, ns, _ in got]
    assert sorted(key) == sorted((t, ns) for t, ns, _ in expected)
    by_key = {(t, ns): m for t, ns, m in got}
    for topic, ns, msg in expected:
        back = by_key[(topic, ns)]
        assert type(back) is type(msg)
        assert back == msg, topic
    # The normals cloud still parses with the package's own parser.
    cloud = next(m for t, _, m in got if t == '/lines/normals')
    ids, h = cloud_to_normals(cloud)
    assert ids.tolist() == [4, 7, 9]
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0)


def test_round_trip_raw_bytes_and_raw_reading(tmp_path, storage):
    path = tmp_path / 'raw'
    msg = make_odom(3, T0)
    data = serialize_message(msg)
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic('/odom', 'nav_msgs/msg/Odometry')
        bag.write('odom', T0, data)
        bag.write('/odom', T0 + 5, msg)          # object on the same topic
        assert bag.message_count == 2
    with BagReader(path) as reader:
        raw = list(reader.messages(raw=True))
        # raw bytes come back unchanged; a message serialized again may differ in its CDR
        # padding bytes (unspecified), so the second is compared after deserializing
        assert raw[0] == ('/odom', T0, data)
        assert raw[1][:2] == ('/odom', T0 + 5)
        assert deserialize_message(raw[1][2], Odometry) == msg
        assert [m for _, _, m in reader.messages()] == [msg, msg]


def test_rosbags_reader_independent_check(bag, storage):
    """Read back with rosbags' own Reader and the Jazzy typestore, compare field values."""
    path, expected = bag
    typestore = get_typestore(Stores.ROS2_JAZZY)
    exp = {(t, ns): m for t, ns, m in expected}
    seen = 0
    with Reader(path) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TYPES
        assert reader.message_count == 20
        for conn in reader.connections:
            assert conn.digest == typestore.hash_rihs01(conn.msgtype)
            (qos,) = conn.ext.offered_qos_profiles
            assert qos.reliability == QosReliability.RELIABLE
            assert qos.durability == QosDurability.VOLATILE
        for conn, ns, raw in reader.messages():
            ref = exp[(conn.topic, ns)]
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            assert msg.header.frame_id == ref.header.frame_id
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (
                ref.header.stamp.sec, ref.header.stamp.nanosec)
            if conn.topic == '/odom':
                assert msg.child_frame_id == 'base_link'
                p, rp = msg.pose.pose.position, ref.pose.pose.position
                assert (p.x, p.y, p.z) == (rp.x, rp.y, rp.z)
                assert msg.pose.pose.orientation.w == ref.pose.pose.orientation.w
                assert msg.twist.twist.linear.x == ref.twist.twist.linear.x
                assert msg.twist.twist.angular.z == ref.twist.twist.angular.z
                assert msg.pose.covariance.tolist() == list(ref.pose.covariance)
            elif conn.topic == '/lines/normals':
                assert (msg.height, msg.width, msg.point_step) == (
                    ref.height, ref.width, ref.point_step)
                assert [f.name for f in msg.fields] == [f.name for f in ref.fields]
                assert [f.datatype for f in msg.fields] == [f.datatype for f in ref.fields]
                assert bytes(msg.data) == bytes(ref.data)
                assert msg.is_bigendian == ref.is_bigendian
            elif conn.topic == '/camera/image_raw':
                assert (msg.height, msg.width, msg.step, msg.encoding) == (
                    ref.height, ref.width, ref.step, ref.encoding)
                assert bytes(msg.data) == bytes(ref.data)
            else:
                assert msg.distortion_model == 'plumb_bob'
                assert msg.k.tolist() == list(ref.k)
                assert msg.d.tolist() == list(ref.d)
                assert msg.p.tolist() == list(ref.p)
            seen += 1
    assert seen == 20


def test_metadata_yaml(bag, storage):
    path, expected = bag
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == bagio.METADATA_VERSION == 9
    assert info['storage_identifier'] == storage
    assert info['message_count'] == 20
    assert info['starting_time']['nanoseconds_since_epoch'] == expected[0][1]
    assert info['duration']['nanoseconds'] == expected[-1][1] - expected[0][1]
    assert info['relative_file_paths'] == [storage_file(path).name]
    assert [f['path'] for f in info['files']] == [storage_file(path).name]
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {k: v['topic_metadata']['type'] for k, v in topics.items()} == TYPES
    for entry in topics.values():
        assert entry['message_count'] == 5
        md = entry['topic_metadata']
        assert md['serialization_format'] == 'cdr'
        assert md['type_description_hash'].startswith('RIHS01_')
        (qos,) = md['offered_qos_profiles']         # v9: a list with string enum names
        assert (qos['history'], qos['depth'], qos['reliability'], qos['durability']) == (
            'keep_last', 10, 'reliable', 'volatile')


def test_type_hash_matches_installed_interfaces():
    """The hash rosbags stores equals the one rosidl generated for the installed packages."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    checked = 0
    for msgtype in TYPES.values():
        pkg, _, name = msgtype.split('/')
        jpath = Path(sys.prefix, 'share', pkg, 'msg', f'{name}.json')
        if not jpath.is_file():
            continue
        hashes = json.loads(jpath.read_text())['type_hashes']
        ours = next(h['hash_string'] for h in hashes if h['type_name'] == msgtype)
        assert typestore.hash_rihs01(msgtype) == ours, msgtype
        checked += 1
    if not checked:
        pytest.skip('no rosidl type description json files installed')


def test_qos_profile_recorded(tmp_path, storage):
    path = tmp_path / 'qos'
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic('ground_truth/lines', 'sensor_msgs/msg/PointCloud2', qos=latched)
        bag.write('ground_truth/lines', T0, make_cloud(0, T0))
    with Reader(path) as reader:
        (conn,) = reader.connections
        (qos,) = conn.ext.offered_qos_profiles
        assert qos.durability == QosDurability.TRANSIENT_LOCAL
        assert qos.depth == 1
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    md = info['topics_with_message_count'][0]['topic_metadata']
    assert md['offered_qos_profiles'][0]['durability'] == 'transient_local'


def test_empty_bag(tmp_path, storage):
    path = tmp_path / 'empty'
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic('odom', 'nav_msgs/msg/Odometry')
    with BagReader(path) as reader:
        assert reader.topics() == {'/odom': 'nav_msgs/msg/Odometry'}
        assert reader.message_count == 0
        assert reader.duration_ns == 0
        assert reader.start_ns is None
        assert list(reader.messages()) == []


def test_write_undeclared_topic_from_message(tmp_path):
    path = tmp_path / 'auto'
    with BagWriter(path) as bag:
        bag.write('camera/camera_info', T0, make_info(0, T0))
    with BagReader(path) as reader:
        assert reader.topics() == {'/camera/camera_info': 'sensor_msgs/msg/CameraInfo'}


# --------------------------------------------------------------------------------------------
# Topic selection, names, remapping, required topics
# --------------------------------------------------------------------------------------------

def test_select_topics_and_names(bag):
    path, expected = bag
    with BagReader(path) as reader:
        got = list(reader.messages(['odom', '/camera/camera_info']))
        assert {t for t, _, _ in got} == {'odom', '/camera/camera_info'}
        assert len(got) == 10
        assert all(isinstance(m, Odometry) for t, _, m in got if t == 'odom')
        assert all(isinstance(m, CameraInfo) for t, _, m in got if t != 'odom')
        assert [ns for t, ns, _ in got if t == 'odom'] == [
            ns for t, ns, _ in expected if t == '/odom']
        assert list(reader.messages([])) == []
        with pytest.raises(BagTopicError, match='missing topic.*nope.*/odom'):
            reader.messages(['odom', 'nope'])        # raised at the call, not on iteration


def test_require_ok_and_missing(bag):
    path, _ = bag
    with BagReader(path) as reader:
        reader.require({'odom': 'nav_msgs/msg/Odometry',
                        '/lines/normals': 'sensor_msgs/msg/PointCloud2'})
        with pytest.raises(BagTopicError) as err:
            reader.require({'odom': 'nav_msgs/msg/Odometry',
                            'lines/estimates': 'sensor_msgs/msg/PointCloud2'})
    text = str(err.value)
    assert isinstance(err.value, ValueError) and isinstance(err.value, BagError)
    assert '\n' not in text
    assert 'missing topic lines/estimates [sensor_msgs/msg/PointCloud2]' in text
    assert str(path) in text
    for topic, msgtype in TYPES.items():      # lists everything the bag has, with types
        assert f'{topic} [{msgtype}]' in text


def test_require_wrong_type(bag):
    path, _ = bag
    with BagReader(path) as reader:
        with pytest.raises(BagTopicError) as err:
            reader.require({'odom': 'geometry_msgs/msg/TwistStamped'})
    text = str(err.value)
    assert 'topic odom has type nav_msgs/msg/Odometry, expected geometry_msgs/msg/TwistStamped' \
        in text
    assert '/camera/image_raw [sensor_msgs/msg/Image]' in text


def test_remap(tmp_path):
    path = tmp_path / 'remap'
    with BagWriter(path) as bag:
        bag.write('/robot/odom', T0, make_odom(0, T0))
        bag.write('/robot/cam/info', T0 + 1, make_info(0, T0 + 1))
    remap = {'/robot/odom': 'odom', 'robot/cam/info': 'camera/camera_info'}
    with BagReader(path, remap=remap) as reader:
        assert reader.topics() == {'odom': 'nav_msgs/msg/Odometry',
                                   'camera/camera_info': 'sensor_msgs/msg/CameraInfo'}
        reader.require({'odom': 'nav_msgs/msg/Odometry',
                        '/camera/camera_info': 'sensor_msgs/msg/CameraInfo'})
        assert [(t, ns) for t, ns, _ in reader.messages()] == [
            ('odom', T0), ('camera/camera_info', T0 + 1)]
        assert [t for t, _, _ in reader.messages(['/odom'])] == ['/odom']
        with pytest.raises(BagTopicError, match='robot/odom'):   # original name is gone
            reader.messages(['/robot/odom'])
        with pytest.raises(BagTopicError) as err:
            reader.require({'lines/normals': 'sensor_msgs/msg/PointCloud2'})
        assert 'odom (bag topic /robot/odom) [nav_msgs/msg/Odometry]' in str(err.value)
        assert 'remap: /robot/odom -> odom' in str(err.value)
    with pytest.raises(BagTopicError, match='both map to'):
        BagReader(path, remap={'/robot/odom': 'x', '/robot/cam/info': '/x'})


# --------------------------------------------------------------------------------------------
# Bad input bags
# --------------------------------------------------------------------------------------------

def assert_bag_error(path, match=None):
    with pytest.raises(BagError) as err:
        with BagReader(path) as reader:
            for _ in reader.messages():
                pass
    text = str(err.value)
    assert '\n' not in text and str(path) in text
    assert not isinstance(err.value, BagTopicError)
    if match:
        assert match in text, text
    return text


@pytest.mark.parametrize('fraction', [0.0, 0.5, 0.97])
def test_truncated_storage_file(bag, fraction):
    path, _ = bag
    f = storage_file(path)
    with open(f, 'r+b') as fh:
        fh.truncate(int(os.path.getsize(f) * fraction))
    assert_bag_error(path, 'truncated or corrupt')


def test_missing_storage_file(bag):
    path, _ = bag
    storage_file(path).unlink()
    assert_bag_error(path)


@pytest.mark.parametrize('text', [
    b'\x00\xff\xfe rosbag2: [unclosed',
    b'just a string',
    b'rosbag2_bagfile_information: {version: 9}',
    b'',
])
def test_garbage_metadata(bag, text):
    path, _ = bag
    (path / 'metadata.yaml').write_bytes(text)
    assert_bag_error(path, 'truncated or corrupt')


def test_not_a_bag(tmp_path):
    empty = tmp_path / 'empty_dir'
    empty.mkdir()
    assert_bag_error(empty, 'no metadata.yaml')
    assert_bag_error(tmp_path / 'does_not_exist', 'no such file')
    other = tmp_path / 'notes.txt'
    other.write_text('hello')
    assert_bag_error(other)


def test_corrupt_message_data(tmp_path, storage):
    path = tmp_path / 'corrupt_msg'
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic('odom', 'nav_msgs/msg/Odometry')
        bag.write('odom', T0, make_odom(0, T0))
        bag.write('odom', T0 + 1, b'\x00\x01\x00\x00garbage')
    with BagReader(path) as reader:
        assert len(list(reader.messages(raw=True))) == 2        # storage itself is fine
        it = reader.messages()
        assert isinstance(next(it)[2], Odometry)
        with pytest.raises(BagError, match='corrupt nav_msgs/msg/Odometry message on /odom'):
            next(it)


def test_unknown_message_type_in_bag(tmp_path, storage):
    """A type the typestore knows but whose Python package is missing gives a BagError."""
    path = tmp_path / 'unknown'
    typestore = get_typestore(Stores.ROS2_JAZZY)
    msgtype = 'tf2_msgs/msg/TFMessage'
    try:
        __import__('tf2_msgs.msg')
        pytest.skip('tf2_msgs is installed here')
    except ImportError:
        pass
    data = typestore.serialize_cdr(typestore.types[msgtype](transforms=[]), msgtype)
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic('tf', msgtype)
        bag.write('tf', T0, data)
    with BagReader(path) as reader:
        assert reader.topics() == {'/tf': msgtype}
        assert list(reader.messages(raw=True)) == [('/tf', T0, data)]
        with pytest.raises(BagError, match="cannot load message type 'tf2_msgs/msg/TFMessage'"):
            reader.messages()


# --------------------------------------------------------------------------------------------
# Output safety: existing output, atomic write, interrupted writes
# --------------------------------------------------------------------------------------------

def test_existing_output_refused(tmp_path, storage):
    path = tmp_path / 'out'
    path.mkdir()
    (path / 'keep.txt').write_text('precious')
    with pytest.raises(BagExistsError, match=str(path)) as err:
        BagWriter(path, storage=storage)
    assert isinstance(err.value, ValueError)
    # Not a bag: refused even with overwrite, and left alone.
    with pytest.raises(BagExistsError, match='not a bag'):
        BagWriter(path, storage=storage, overwrite=True)
    assert (path / 'keep.txt').read_text() == 'precious'
    afile = tmp_path / 'afile'
    afile.write_text('x')
    with pytest.raises(BagExistsError, match=str(afile)):
        BagWriter(afile, storage=storage)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['afile', 'out']


def test_overwrite_replaces_bag(bag, storage):
    path, _ = bag
    with pytest.raises(BagExistsError):
        BagWriter(path, storage=storage)
    other = 'sqlite3' if storage == 'mcap' else 'mcap'
    msgs = [('/odom', T0 + 7, make_odom(9, T0 + 7))]
    with BagWriter(path, storage=other, overwrite=True) as out:
        out.add_topic('odom', 'nav_msgs/msg/Odometry')
        out.write('odom', T0 + 7, msgs[0][2])
        with BagReader(path) as reader:        # the old bag stays until the new one is done
            assert reader.message_count == 20
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
    with BagReader(path) as reader:
        assert list(reader.messages()) == msgs
    assert storage_file(path).suffix == {'mcap': '.mcap', 'sqlite3': '.db3'}[other]


def test_output_appears_only_on_success(tmp_path, storage):
    path = tmp_path / 'sub' / 'out'
    with BagWriter(path, storage=storage) as bag:
        bag.write('odom', T0, make_odom(0, T0))
        assert not path.exists()
        (tmp_dir,) = path.parent.iterdir()
        assert tmp_dir.name.startswith('.out.')
    assert [p.name for p in path.parent.iterdir()] == ['out']
    with BagReader(path) as reader:
        assert reader.message_count == 1


@pytest.mark.parametrize('exc_type', [RuntimeError, KeyboardInterrupt])
def test_exception_leaves_nothing(tmp_path, storage, exc_type):
    path = tmp_path / 'out'
    with pytest.raises(exc_type):
        with BagWriter(path, storage=storage) as bag:
            bag.add_topic('odom', 'nav_msgs/msg/Odometry')
            for i in range(50):
                bag.write('odom', T0 + i, make_odom(i, T0 + i))
            raise exc_type('interrupted')
    assert list(tmp_path.iterdir()) == []


def test_exception_keeps_old_bag_when_overwriting(bag, storage):
    path, expected = bag
    with pytest.raises(KeyboardInterrupt):
        with BagWriter(path, storage=storage, overwrite=True) as out:
            out.write('odom', T0, make_odom(0, T0))
            raise KeyboardInterrupt
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
    with BagReader(path) as reader:
        assert reader.message_count == len(expected)


def test_failed_final_rename_restores_old_bag(bag, storage, monkeypatch):
    path, expected = bag
    real_rename = os.rename

    def rename(src, dst):
        if Path(dst) == path and Path(src).name == path.name:   # new bag into place
            raise OSError('simulated failure')
        real_rename(src, dst)

    monkeypatch.setattr(bagio.os, 'rename', rename)
    with pytest.raises(OSError, match='simulated'):
        with BagWriter(path, storage=storage, overwrite=True) as out:
            out.write('odom', T0, make_odom(0, T0))
    monkeypatch.undo()
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
    with BagReader(path) as reader:
        assert reader.message_count == len(expected)


# --------------------------------------------------------------------------------------------
# Writer argument validation
# --------------------------------------------------------------------------------------------

def test_writer_validation(tmp_path):
    with pytest.raises(ValueError, match='unknown storage'):
        BagWriter(tmp_path / 'x', storage='rosbag1')
    path = tmp_path / 'v'
    with pytest.raises(ValueError):
        with BagWriter(path) as bag:
            bag.add_topic('odom', 'nav_msgs/msg/Odometry')
            with pytest.raises(ValueError, match='already added'):
                bag.add_topic('/odom', 'nav_msgs/msg/Odometry')
            with pytest.raises(ValueError, match='invalid message type'):
                bag.add_topic('x', 'nav_msgs/Odometry')
            with pytest.raises(ValueError, match='unknown to the rosbags'):
                bag.add_topic('y', 'my_pkg/msg/Nothing')
            with pytest.raises(ValueError, match='raw bytes need add_topic'):
                bag.write('other', T0, b'\x00\x01\x00\x00')
            with pytest.raises(ValueError, match='has type nav_msgs/msg/Odometry'):
                bag.write('odom', T0, make_info(0, T0))
            with pytest.raises(TypeError):
                bag.write('odom', 1.5, make_odom(0, T0))
            with pytest.raises(ValueError, match='out of range'):
                bag.write('odom', -1, make_odom(0, T0))
            with pytest.raises(TypeError, match='not a ROS 2 message'):
                bag.write('odom', T0, {'x': 1})
            assert bag.message_count == 0
            raise ValueError('discard')
    assert list(tmp_path.iterdir()) == []
