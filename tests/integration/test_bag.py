"""Tests of pmlsm_msgs_py.recording.bag: rosbag2's schema text and bags that independent readers accept.

The oracles are independent implementations: the rosbags library (its own CDR codec and
bag reader, typestore ROS2_JAZZY), mcap-ros2-support (its own .msg parser and CDR codec,
fed only with the schema text we write) and rclpy's type support (deserialize_message).
Messages are encoded with mcap-ros2-support's encoder built from our schema text, so a
wrong schema would also show up as a wrong rclpy/rosbags decode. (rclpy's
serialize_message is not used for bag content: in these wheels it appends bytes that
rosbags refuses as a size mismatch; the wire bytes a recorder stores are clean, see
test_recorder.py.)
"""
from __future__ import annotations

import array
import shutil
import struct
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pmlsm_msgs_py.recording import bag
from pmlsm_msgs_py.recording.bag import BagError, BagWriter, DefinitionNotFoundError, TypeNameError

SHARE = Path(sys.prefix) / 'share'
SEP = '\n' + '=' * 80 + '\n'

# sensor_msgs/msg/JointState as rosbag2 (jazzy, common_interfaces 5.3.x) stores it: the root
# .msg verbatim, then std_msgs/Header, then (Header's dependency) builtin_interfaces/Time.
JOINT_STATE_SCHEMA = (
    '# This is a message that holds data to describe the state of a set of torque controlled joints.\n'
    '#\n'
    '# The state of each joint (revolute or prismatic) is defined by:\n'
    '#  * the position of the joint (rad or m),\n'
    '#  * the velocity of the joint (rad/s or m/s) and\n'
    '#  * the effort that is applied in the joint (Nm or N).\n'
    '#\n'
    '# Each joint is uniquely identified by its name\n'
    '# The header specifies the time at which the joint states were recorded. All the joint states\n'
    '# in one message have to be recorded at the same time.\n'
    '#\n'
    '# This message consists of a multiple arrays, one for each part of the joint state.\n'
    '# The goal is to make each of the fields optional. When e.g. your joints have no\n'
    '# effort associated with them, you can leave the effort array empty.\n'
    '#\n'
    '# All arrays in this message should have the same size, or be empty.\n'
    '# This is the only way to uniquely associate the joint name with the correct\n'
    '# states.\n'
    '\n'
    'std_msgs/Header header\n'
    '\n'
    'string[] name\n'
    'float64[] position\n'
    'float64[] velocity\n'
    'float64[] effort\n'
    '\n'
    '================================================================================\n'
    'MSG: std_msgs/Header\n'
    '# Standard metadata for higher-level stamped data types.\n'
    '# This is generally used to communicate timestamped data\n'
    '# in a particular coordinate frame.\n'
    '\n'
    '# Two-integer timestamp that is expressed as seconds and nanoseconds.\n'
    'builtin_interfaces/Time stamp\n'
    '\n'
    '# Transform frame with which this data is associated.\n'
    'string frame_id\n'
    '\n'
    '================================================================================\n'
    'MSG: builtin_interfaces/Time\n'
    '# This message communicates ROS Time defined here:\n'
    '# https://design.ros2.org/articles/clock_and_time.html\n'
    '\n'
    '# The seconds component, valid over all int32 values.\n'
    'int32 sec\n'
    '\n'
    '# The nanoseconds component, valid in the range [0, 1e9), to be added to the seconds component. \n'
    '# e.g.\n'
    '# The time -1.7 seconds is represented as {sec: -2, nanosec: 3e8}\n'
    '# The time 1.7 seconds is represented as {sec: 1, nanosec: 7e8}\n'
    'uint32 nanosec\n'
)

PROJECT_TYPES = ['rosgraph_msgs/msg/Clock', 'sensor_msgs/msg/JointState',
                 'trajectory_msgs/msg/JointTrajectory', 'geometry_msgs/msg/Vector3Stamped']


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def plain(obj, like):
    """``obj`` (an rclpy, rosbags or mcap_ros2 message) as plain Python values, walking the
    fields of the rclpy message ``like``, so decodes from different libraries compare."""
    if hasattr(like, 'get_fields_and_field_types'):
        return {f: plain(getattr(obj, f), getattr(like, f))
                for f in like.get_fields_and_field_types()}
    if isinstance(like, (list, tuple, array.array, bytes)) or (
            hasattr(like, 'tolist') and getattr(like, 'ndim', 0) > 0):
        items, likes = list(obj), list(like)
        return [plain(o, likes[i] if i < len(likes) else o) for i, o in enumerate(items)]
    if isinstance(like, bool):
        return bool(obj)
    if isinstance(like, float):
        return float(obj)
    if isinstance(like, int):
        return int(obj)
    return obj


def encoder(type_name: str):
    """mcap-ros2-support's CDR encoder built from our schema text (not from rclpy)."""
    from mcap_ros2._dynamic import serialize_dynamic
    return serialize_dynamic(type_name, bag.schema_text(type_name, SHARE))[type_name]


def rclpy_class(type_name: str):
    pkg, ns, name = type_name.split('/')
    return getattr(__import__(f'{pkg}.{ns}', fromlist=[name]), name)


def sample_messages():
    """(topic, type, rclpy message) triples covering the bench's types."""
    from builtin_interfaces.msg import Duration, Time
    from geometry_msgs.msg import Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    out = []
    for k in range(60):
        stamp = Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
        out.append(('/clock', 'rosgraph_msgs/msg/Clock', Clock(clock=stamp)))
        js = JointState(name=['x1', 'x2', 'x3'], position=[1e-6 * k, -0.03, 0.015],
                        velocity=[0.1, -0.2, 3.5e-3 * k], effort=[12.5, -7.0, float(k)])
        js.header.stamp = stamp
        js.header.frame_id = 'bench'
        out.append(('/pmlsm/drive/state', 'sensor_msgs/msg/JointState', js))
        if k % 3 == 0:
            jt = JointTrajectory(joint_names=['x1', 'x2', 'x3'], points=[
                JointTrajectoryPoint(positions=[0.03, 0.03, 0.03], velocities=[0.0] * 3,
                                     time_from_start=Duration(sec=0, nanosec=1_000_000)),
                JointTrajectoryPoint(positions=[0.0, -0.01 * k, 0.0],
                                     time_from_start=Duration(sec=1, nanosec=5))])
            jt.header.stamp = stamp
            out.append(('/pmlsm/coordinator/setpoint', 'trajectory_msgs/msg/JointTrajectory', jt))
        cmd = Vector3Stamped()
        cmd.header.stamp = stamp
        cmd.header.frame_id = 'x2'
        cmd.vector.x, cmd.vector.y, cmd.vector.z = 0.0, 1.25 * k, -3.0
        out.append(('/pmlsm/x2/current_command', 'geometry_msgs/msg/Vector3Stamped', cmd))
    return out


def write_sample_bag(path: Path, **writer_kwargs):
    """Write sample_messages() to a bag; return the list of (topic, type, msg, log, pub)."""
    qos = bag.qos_profiles_yaml([bag.qos_profile_dict(depth=10)])
    written = []
    encoders = {}
    with BagWriter(path, **writer_kwargs) as writer:
        for i, (topic, type_name, msg) in enumerate(sample_messages()):
            if topic not in writer.topics:
                writer.add_topic(topic, type_name, qos)
            enc = encoders.setdefault(type_name, encoder(type_name))
            log_ns, pub_ns = 1_700_000_000_000_000_000 + 1000 * i, 1_700_000_000_000_000_000 + 1000 * i - 7
            writer.write(topic, enc(msg), log_ns, pub_ns)
            written.append((topic, type_name, msg, log_ns, pub_ns))
    return written


# --------------------------------------------------------------------------------------------
# schema_text
# --------------------------------------------------------------------------------------------

def test_schema_text_joint_state_is_rosbag2_text():
    text = bag.schema_text('sensor_msgs/msg/JointState', SHARE)
    assert text == JOINT_STATE_SCHEMA
    # the root first, then Header, then Header's own dependency Time: depth first
    assert text.index('MSG: std_msgs/Header') < text.index('MSG: builtin_interfaces/Time')
    assert text.count('MSG: ') == 2
    # short form of the name is accepted
    assert bag.schema_text('sensor_msgs/JointState', SHARE) == text


def test_schema_text_default_share_dirs_find_the_venv():
    assert bag.schema_text('sensor_msgs/msg/JointState') == JOINT_STATE_SCHEMA


def test_schema_text_joint_trajectory_each_dependency_once_depth_first():
    text = bag.schema_text('trajectory_msgs/msg/JointTrajectory', SHARE)
    heads = [line for line in text.splitlines() if line.startswith('MSG: ')]
    # JointTrajectory's deps sorted: std_msgs/Header (-> builtin_interfaces/Time), then
    # trajectory_msgs/JointTrajectoryPoint (-> builtin_interfaces/Duration)
    assert heads == ['MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time',
                     'MSG: trajectory_msgs/JointTrajectoryPoint',
                     'MSG: builtin_interfaces/Duration']
    root = (SHARE / 'trajectory_msgs' / 'msg' / 'JointTrajectory.msg').read_text()
    assert text.startswith(root + SEP + 'MSG: std_msgs/Header\n')


def _write_msgs(share: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        pkg, type_name = name.split('/')
        path = share / pkg / 'msg' / f'{type_name}.msg'
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_schema_text_field_type_forms(tmp_path):
    """Arrays, bounded and fixed arrays, same-package short names, constants, comments,
    bounded strings; sorted order (by pkg/Type string) and each dependency once."""
    _write_msgs(tmp_path, {
        'pkg_a/Root': ('# a comment mentioning pkg_z/Nothing here\n'
                       'int32 LIMIT=3\n'
                       'string<=8 label\n'
                       'Leaf[] leaves\n'
                       'pkg_b/Other[<=4] others\n'
                       'pkg_a/Leaf[2] pair\n'
                       '  builtin_interfaces/Time   stamp  # indented, with a comment\n'),
        'pkg_a/Leaf': 'float64 value\nbuiltin_interfaces/Time t\n',
        'pkg_b/Other': 'Inner inner\nuint8[] data\n',
        'pkg_b/Inner': 'bool flag\n',
        'builtin_interfaces/Time': 'int32 sec\nuint32 nanosec\n',
    })
    text = bag.schema_text('pkg_a/msg/Root', [tmp_path])
    root = (tmp_path / 'pkg_a/msg/Root.msg').read_text()
    expected = (root
                + SEP + 'MSG: builtin_interfaces/Time\n' + 'int32 sec\nuint32 nanosec\n'
                + SEP + 'MSG: pkg_a/Leaf\n' + 'float64 value\nbuiltin_interfaces/Time t\n'
                + SEP + 'MSG: pkg_b/Other\n' + 'Inner inner\nuint8[] data\n'
                + SEP + 'MSG: pkg_b/Inner\n' + 'bool flag\n')
    assert text == expected


def test_schema_text_errors(tmp_path):
    _write_msgs(tmp_path, {'pkg_a/Root': 'pkg_a/Missing m\n'})
    with pytest.raises(DefinitionNotFoundError):
        bag.schema_text('pkg_a/msg/Root', [tmp_path])
    with pytest.raises(DefinitionNotFoundError):
        bag.schema_text('pkg_a/msg/Nope', [tmp_path])
    for bad in ['JointState', 'sensor_msgs/msg/JointState/x', '/sensor_msgs/JointState', '']:
        with pytest.raises(TypeNameError):
            bag.schema_text(bad, [tmp_path])
    assert issubclass(DefinitionNotFoundError, BagError)


@pytest.mark.parametrize('type_name', PROJECT_TYPES)
def test_mcap_ros2_parses_schema_and_decodes_real_messages(type_name):
    """mcap-ros2-support parses our text; its decoder reads CDR from rclpy's type support
    (the wire format) and rosbags reads what its encoder writes from our text."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore

    text = bag.schema_text(type_name, SHARE)
    schema = Schema(id=1, name=type_name, encoding='ros2msg', data=text.encode())
    decode = DecoderFactory().decoder_for('cdr', schema)
    assert decode is not None
    typestore = get_typestore(Stores.ROS2_JAZZY)
    cls = rclpy_class(type_name)
    for topic, tname, msg in sample_messages():
        if tname != type_name:
            continue
        truth = plain(msg, msg)
        assert plain(decode(serialize_message(msg)), msg) == truth
        data = encoder(type_name)(msg)
        assert plain(deserialize_message(data, cls), msg) == truth
        assert plain(typestore.deserialize_cdr(data, type_name), msg) == truth
        assert plain(decode(data), msg) == truth


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(names=st.lists(st.text(st.characters(exclude_characters='\x00',  # C strings in ROS
                                            exclude_categories=('Cs',)), max_size=12),
                      max_size=5),
       values=st.lists(st.floats(allow_nan=False, width=64), max_size=5),
       sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 999_999_999))
def test_joint_state_schema_round_trip_property(names, values, sec, nanosec):
    """Any JointState encoded from our schema text decodes identically in rclpy and rosbags."""
    from rclpy.serialization import deserialize_message
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState

    msg = JointState(name=names, position=values, velocity=values[::-1], effort=[])
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    data = encoder('sensor_msgs/msg/JointState')(msg)
    truth = plain(msg, msg)
    assert plain(deserialize_message(data, JointState), msg) == truth
    typestore = get_typestore(Stores.ROS2_JAZZY)
    assert plain(typestore.deserialize_cdr(data, 'sensor_msgs/msg/JointState'), msg) == truth


def test_qos_yaml_is_rosbag2_v9_form_and_parses_in_rosbags():
    from rosbags.rosbag2.metadata import parse_qos

    text = bag.qos_profiles_yaml([bag.qos_profile_dict(depth=10),
                                  bag.qos_profile_dict(history='unknown', depth=0,
                                                       reliability='best_effort',
                                                       durability='transient_local',
                                                       lifespan_ns=10_000_000_000)])
    assert text.startswith('- history: keep_last\n  depth: 10\n  reliability: reliable\n')
    assert '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n' in text
    assert not text.endswith('\n')
    parsed = yaml.safe_load(text)
    assert parsed[1]['lifespan'] == {'sec': 10, 'nsec': 0}
    qos = parse_qos(text)
    assert [q.reliability.name for q in qos] == ['RELIABLE', 'BEST_EFFORT']
    assert qos == parse_qos(parsed)  # string form (channel) == list form (metadata.yaml)
    assert bag.qos_profiles_yaml([]) == ''


# --------------------------------------------------------------------------------------------
# BagWriter
# --------------------------------------------------------------------------------------------

@pytest.mark.timeout(120)
@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
def test_bag_round_trip_rosbags_mcap_ros2_rclpy(tmp_path, compression):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    if compression == 'zstd':
        pytest.importorskip('zstandard')
    if compression == 'lz4':
        pytest.importorskip('lz4')
    path = tmp_path / 'bag_rt'
    written = write_sample_bag(path, chunk_size=2048, compression=compression)
    expected_counts: dict[str, int] = {}
    for topic, *_ in written:
        expected_counts[topic] = expected_counts.get(topic, 0) + 1

    # --- metadata.yaml ---
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] <= 9 and meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['bag_rt_0.mcap']
    assert (path / 'bag_rt_0.mcap').is_file()
    assert meta['message_count'] == len(written)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == expected_counts
    assert meta['files'][0]['message_count'] == len(written)
    assert meta['starting_time']['nanoseconds_since_epoch'] == written[0][3]
    assert meta['duration']['nanoseconds'] == written[-1][3] - written[0][3]
    types = {t['topic_metadata']['name']: t['topic_metadata']['type']
             for t in meta['topics_with_message_count']}

    # --- the MCAP file itself, with mcap's reader (CRCs checked) ---
    with open(path / 'bag_rt_0.mcap', 'rb') as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(written)
        assert summary.statistics.chunk_count > 1
        assert all(ci.compression == ('' if compression == 'none' else compression)
                   for ci in summary.chunk_indexes)
        for schema in summary.schemas.values():
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode() == bag.schema_text(schema.name, SHARE)
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            entry = next(t['topic_metadata'] for t in meta['topics_with_message_count']
                         if t['topic_metadata']['name'] == channel.topic)
            assert yaml.safe_load(channel.metadata['offered_qos_profiles']) \
                == entry['offered_qos_profiles']
            assert channel.metadata['topic_type_hash'] == entry['type_description_hash']
            assert entry['type_description_hash'].startswith('RIHS01_')
        assert 'rosbag2' in {m.name for m in reader.iter_metadata()}
        decoded = list(reader.iter_decoded_messages(log_time_order=False))
    assert len(decoded) == len(written)
    for (schema, channel, message, value), (topic, type_name, msg, log_ns, pub_ns) in zip(
            decoded, written):
        assert channel.topic == topic and schema.name == type_name
        assert (message.log_time, message.publish_time) == (log_ns, pub_ns)
        assert plain(value, msg) == plain(msg, msg)
        assert plain(deserialize_message(message.data, rclpy_class(type_name)), msg) \
            == plain(msg, msg)

    # --- rosbags: the directory reader and the high-level AnyReader ---
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(path) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == expected_counts
        got = [(c.topic, t, raw) for c, t, raw in reader.messages()]
    assert len(got) == len(written)
    for (topic, t, raw), (wtopic, type_name, msg, log_ns, _) in zip(got, written):
        assert (topic, t) == (wtopic, log_ns)
        assert plain(typestore.deserialize_cdr(raw, type_name), msg) == plain(msg, msg)
    with AnyReader([path], default_typestore=typestore) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == types
        n = 0
        for (connection, t, raw), (wtopic, type_name, msg, log_ns, _) in zip(
                reader.messages(), written):
            assert (connection.topic, t) == (wtopic, log_ns)
            assert plain(reader.deserialize(raw, connection.msgtype), msg) == plain(msg, msg)
            n += 1
    assert n == len(written)


def test_rosbags_reads_bare_mcap_file(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    written = write_sample_bag(tmp_path / 'b')
    with AnyReader([tmp_path / 'b' / 'b_0.mcap'],
                   default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert sum(1 for _ in reader.messages()) == len(written)


def test_bag_writer_errors(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('')
    with pytest.raises(BagError):
        BagWriter(tmp_path / 'full')
    with pytest.raises(BagError):
        BagWriter(tmp_path / 'c', compression='bz2')
    writer = BagWriter(tmp_path / 'w')
    channel = writer.add_topic('/a', 'sensor_msgs/JointState')
    assert writer.add_topic('/a', 'sensor_msgs/msg/JointState') == channel
    with pytest.raises(BagError):
        writer.add_topic('/a', 'geometry_msgs/msg/Vector3Stamped')
    with pytest.raises(BagError):
        writer.add_topic('/b', 'sensor_msgs/msg/JointState', qos_yaml='{not: [valid')
    with pytest.raises(DefinitionNotFoundError):
        writer.add_topic('/c', 'nonexistent_msgs/msg/Thing')
    with pytest.raises(BagError):
        writer.write('/unknown', b'', 1)
    assert writer.close() == {'/a': 0}
    assert writer.close() == {'/a': 0}  # idempotent
    with pytest.raises(BagError):
        writer.write('/a', b'', 1)
    meta = yaml.safe_load((tmp_path / 'w' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['message_count'] == 0


# --------------------------------------------------------------------------------------------
# Crash safety: what a killed writer leaves behind
# --------------------------------------------------------------------------------------------

def _stream_messages(path: Path) -> list:
    """Messages of a (possibly cut) MCAP file, front to back, chunk CRCs checked."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader

    out = []
    with open(path, 'rb') as stream:
        try:
            reader = NonSeekingReader(stream, validate_crcs=True)
            for _, channel, message in reader.iter_messages(log_time_order=False):
                out.append((channel.topic, message))
        except (McapError, EOFError, ValueError, struct.error):
            pass  # the file ends inside a record (CRC errors are ValueErrors)
    return out


def test_unclosed_bag_reads_up_to_last_chunk_and_recovers(tmp_path):
    """A writer that is never closed (as after SIGKILL) leaves every completed chunk readable;
    cutting the file anywhere loses only the chunk that was cut; recover() repairs it."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    enc = encoder('sensor_msgs/msg/JointState')
    from sensor_msgs.msg import JointState
    path = tmp_path / 'crash'
    writer = BagWriter(path, chunk_size=1024, flush_interval_s=None)
    writer.add_topic('/js', 'sensor_msgs/msg/JointState')
    for k in range(400):
        writer.write('/js', enc(JointState(name=['a'], position=[float(k)])), 10_000 + k)
    # no close(): snapshot the file as a killed process would leave it
    snapshot = tmp_path / 'snapshot.mcap'
    shutil.copyfile(writer.file_path, snapshot)
    messages = _stream_messages(snapshot)
    per_chunk = 1024 // 60 + 2
    assert 400 - per_chunk <= len(messages) < 400
    assert [m.log_time for _, m in messages] == list(range(10_000, 10_000 + len(messages)))

    data = snapshot.read_bytes()
    for cut in (len(data) - 1, len(data) * 2 // 3, len(data) // 2, 200):
        cut_file = tmp_path / f'cut_{cut}.mcap'
        cut_file.write_bytes(data[:cut])
        got = _stream_messages(cut_file)
        assert len(got) <= len(messages)
        assert [m.log_time for _, m in got] == list(range(10_000, 10_000 + len(got)))

    # a time-based flush puts the chunk in progress on disk too
    writer.flush()
    shutil.copyfile(writer.file_path, snapshot)
    assert len(_stream_messages(snapshot)) == 400

    broken = tmp_path / 'broken'
    broken.mkdir()
    shutil.copyfile(snapshot, broken / 'broken_0.mcap')
    counts = bag.recover(broken, tmp_path / 'fixed')
    assert counts == {'/js': 400}
    with AnyReader([tmp_path / 'fixed'], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        positions = [r.deserialize(raw, c.msgtype).position[0] for c, _, raw in r.messages()]
    assert positions == [float(k) for k in range(400)]
    writer.close()


def test_flush_interval_closes_chunks_by_time(tmp_path):
    from sensor_msgs.msg import JointState
    enc = encoder('sensor_msgs/msg/JointState')
    writer = BagWriter(tmp_path / 'f', chunk_size=1 << 20, flush_interval_s=0.0)
    writer.add_topic('/js', 'sensor_msgs/msg/JointState')
    for k in range(5):
        writer.write('/js', enc(JointState(position=[float(k)])), k)
        assert len(_stream_messages(writer.file_path)) == k + 1  # each write already on disk
    writer.close()


def _chunked_bag(tmp_path: Path) -> bytes:
    """The .mcap bytes of a bag of 3000 JointState messages (log times 10 000-12 999) in
    4 KiB chunks."""
    from sensor_msgs.msg import JointState
    enc = encoder('sensor_msgs/msg/JointState')
    writer = BagWriter(tmp_path / 'good', chunk_size=4096, flush_interval_s=None)
    writer.add_topic('/js', 'sensor_msgs/msg/JointState')
    for k in range(3000):
        writer.write('/js', enc(JointState(name=['a'], position=[float(k)])), 10_000 + k)
    writer.close()
    return next((tmp_path / 'good').glob('*.mcap')).read_bytes()


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of every chunk record (opcode 0x06) of an MCAP file, by its framing."""
    chunks, pos = [], 8
    while pos + 9 <= len(data):
        length = int.from_bytes(data[pos + 1:pos + 9], 'little')
        if data[pos] == 0x06:
            chunks.append((pos, pos + 9 + length))
        pos += 9 + length
    return chunks


def _recover_flipped(tmp_path: Path, data: bytes, name: str, at: int, mask: int) -> tuple[dict, list, list[int]]:
    """recover() of ``data`` with the bits ``mask`` flipped at byte ``at``: the counts, the
    damage it reported, and the log times it kept."""
    flipped = bytearray(data)
    flipped[at] ^= mask
    damaged_bag = tmp_path / name
    damaged_bag.mkdir()
    (damaged_bag / 'x.mcap').write_bytes(bytes(flipped))
    damaged: list[dict] = []
    counts = bag.recover(damaged_bag, tmp_path / f'{name}-out', damaged)
    kept = [m.log_time for _, m in _stream_messages(next((tmp_path / f'{name}-out').glob('*.mcap')))]
    return counts, damaged, kept


def test_recover_leaves_out_a_damaged_chunk_and_keeps_everything_after_it(tmp_path):
    """Issue 27: recover stopped at the first chunk whose CRC failed (160-2368 of 3000
    messages kept after a 1-bit flip). A flipped bit now costs that chunk's messages only."""
    data = _chunked_bag(tmp_path)
    chunks = _chunks(data)
    assert len(chunks) > 40
    for share in (0.1, 0.5, 0.9):             # a bit in the middle of a chunk near the start, middle, end
        start, end = chunks[int(len(chunks) * share)]
        counts, damaged, kept = _recover_flipped(tmp_path, data, f'flip{share}', (start + end) // 2, 0x10)
        assert len(damaged) == 1 and damaged[0]['opcode'] == 0x06 and 'crc' in damaged[0]['why'].lower(), damaged
        lost = sorted(set(range(10_000, 13_000)) - set(kept))
        # one chunk's messages, in one block, and everything after them kept
        assert counts == {'/js': len(kept)} and 0 < len(lost) < 100 and lost == list(range(lost[0], lost[-1] + 1))
        assert kept == sorted(kept) and kept[-1] == 12_999, (share, len(kept))


def test_recover_resumes_after_a_record_whose_framing_is_damaged(tmp_path):
    """A flipped bit in a chunk's opcode or length field (its framing, not its CRC-checked
    body): the reading skips to the next sound chunk instead of ending there."""
    data = _chunked_bag(tmp_path)
    start = _chunks(data)[len(_chunks(data)) // 2][0]
    for where, at, mask in (('opcode', start, 0x40), ('length', start + 8, 0x01)):   # 0x06 -> 0x46; +2^56 bytes
        counts, damaged, kept = _recover_flipped(tmp_path, data, f'framing-{where}', at, mask)
        lost = sorted(set(range(10_000, 13_000)) - set(kept))
        assert damaged and 'resumed at the next sound chunk' in damaged[0]['why'], (where, damaged)
        assert counts == {'/js': len(kept)} and 0 < len(lost) < 100 and kept[-1] == 12_999, (where, len(kept))
