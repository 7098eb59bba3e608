"""``pmlsm launch --record`` then ``pmlsm report``: a recording reproduces the live figures.

The bag is read back three ways: by ``pmlsm report`` (mcap + mcap-ros2-support), by the
``rosbags`` library as ROS tools read it, and message by message with rclpy's deserializer.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

PMLSM = str(Path(sys.executable).with_name('pmlsm'))


def _run(args: list[str], timeout: float = 180.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.run([PMLSM, *args], capture_output=True, text=True, timeout=timeout, env=env)


@pytest.mark.timeout(240)
def test_report_of_a_recording_equals_the_live_metrics(tmp_path, ros_domain):
    live = _run(['launch', 'paper-spring-vgacc', '--duration', '1.5', '--composed', '--record',
                 '--out', str(tmp_path), '--domain-id', str(ros_domain)])
    assert live.returncode == 0, live.stderr
    report = _run(['report', str(tmp_path / 'bag'), '--out', str(tmp_path / 'report')])
    assert report.returncode == 0, report.stderr
    live_metrics = json.loads((tmp_path / 'metrics.json').read_text())
    bag_metrics = json.loads((tmp_path / 'report' / 'metrics.json').read_text())
    assert bag_metrics['engine'] == 'bag'
    assert bag_metrics['axes'] == live_metrics['axes']
    assert (tmp_path / 'report' / 'tracking.png').is_file()

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    counts: dict[str, int] = {}
    with AnyReader([tmp_path / 'bag'], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == '/pmlsm/drive/state':
                ours = deserialize_message(bytes(raw), JointState)
                assert list(ours.position) == list(msg.position)
    print('recorded per topic:', counts)
    assert counts['/pmlsm/drive/state'] == 1500
    assert counts['/pmlsm/identifier/estimates'] == 1500
    assert all(counts[f'/pmlsm/axis{i}/current_command'] == 1500 for i in (1, 2, 3))


def test_report_names_what_is_missing(tmp_path):
    (tmp_path / 'bag').mkdir()
    result = _run(['report', str(tmp_path / 'bag')], timeout=60)
    assert result.returncode == 1
    assert 'no .mcap file' in result.stderr


@pytest.mark.timeout(300)
def test_compare_through_the_graph(tmp_path, ros_domain):
    result = _run(['compare', 'paper-noload', '--strategies', 'parallel', 'acc', '--engine', 'ros',
                   '--duration', '1', '--out', str(tmp_path), '--domain-id', str(ros_domain)], timeout=280)
    assert result.returncode == 0, result.stderr
    table = (tmp_path / 'paper-noload.md').read_text()
    print(table)
    assert '| parallel M1 |' in table and '| acc M3 |' in table
    for name in ('paper-noload-parallel-ros', 'paper-noload-acc-ros'):
        assert json.loads((tmp_path / name / 'metrics.json').read_text())['engine'] == 'ros'


def _copy_bag(src: Path, dst: Path, edit) -> None:
    """A copy of the run directory ``src`` at ``dst`` (scenario and parameters beside its
    bag) whose bag holds what ``edit(topic, msg)`` returns for each message (a list: none,
    the message, or it and injected ones; bytes are written as they are)."""
    import shutil

    from mcap.reader import make_reader
    from rclpy.serialization import serialize_message

    from pmlsm_msgs_py.recording.bag import BagWriter
    from pmlsm_msgs_py.recording.types import message_class
    dst.mkdir()
    for name in ('scenario.yaml', 'params.yaml'):
        shutil.copy(src / name, dst / name)
    writer = BagWriter(dst / 'bag')
    added: dict[str, type] = {}
    with open(next((src / 'bag').glob('*.mcap')), 'rb') as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            if channel.topic not in added:
                added[channel.topic] = message_class(schema.name)
                writer.add_topic(channel.topic, schema.name)
            msg = deserialize_message(message.data, added[channel.topic])
            for out in edit(channel.topic, msg):       # a message, or bytes written as they are
                writer.write(channel.topic, out if isinstance(out, bytes) else serialize_message(out),
                             message.log_time)
    writer.close()


def _left_out(stdout: str) -> tuple[str, dict[str, str]]:
    """The report's "messages left out" line and its reasons per topic."""
    line = next(line for line in stdout.splitlines() if line.startswith('messages left out'))
    return line, dict(part.split(': ', 1) for part in line.split(': ', 1)[1].split('; '))


@pytest.mark.timeout(300)
def test_crafted_bags_are_read_as_the_nodes_read_their_messages(tmp_path, ros_domain):
    """Issue 27: crafted bags ended in "internal error" (KeyError, IndexError), and states of
    another run were scored (a 470 000 um overshoot, rc 0). Now every recorded message is
    checked as a node checks it: refused ones, another run's, a second one of a sample are
    left out and counted, never scored; what then misses is named."""
    import copy

    from pmlsm_msgs_py.contract.views import split_frame_id
    run = tmp_path / 'run'
    live = _run(['launch', 'paper-noload-vgacc', '--duration', '1.0', '--composed', '--record',
                 '--out', str(run), '--domain-id', str(ros_domain)])
    assert live.returncode == 0, live.stderr
    live_axes = json.loads((run / 'metrics.json').read_text())['axes']

    def stamp_k(msg) -> int:
        return (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec) // 1_000_000

    def injected(topic, msg):
        out = [msg]
        if topic == '/pmlsm/drive/state' and 100 <= stamp_k(msg) < 110:
            bad = copy.deepcopy(msg)
            bad.position = [float('nan')] * len(bad.position)        # a NaN state for the sample
            other = copy.deepcopy(msg)
            other.header.frame_id = '@r000000000000'                 # the state of another run
            other.position = [0.47] * len(other.position)
            out += [bad, other]
        if topic == '/pmlsm/axis1/current_command' and 200 <= stamp_k(msg) < 205:
            wrong = copy.deepcopy(msg)
            axis, run_id = split_frame_id(msg.header.frame_id)
            wrong.header.frame_id = f'axis2@{run_id}'                # axis2's command on axis1's topic
            out.insert(0, wrong)
        if topic == '/pmlsm/coordinator/setpoint' and stamp_k(msg) == 300:
            out.append(copy.deepcopy(msg))                           # the same setpoint twice
        return out

    _copy_bag(run, tmp_path / 'injected', injected)
    done = _run(['report', str(tmp_path / 'injected' / 'bag'), '--out', str(tmp_path / 'injected' / 'report')])
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / 'injected' / 'report' / 'metrics.json').read_text())['axes'] == live_axes
    left_out, per_topic = _left_out(done.stdout)
    assert per_topic['/pmlsm/drive/state'] == '10 refused (non_finite), 10 of another run', left_out
    assert per_topic['/pmlsm/axis1/current_command'] == '5 refused (unknown_axis)', left_out
    # the coordinator's answer to the last state is the setpoint of sample 1000, outside the run
    assert set(per_topic['/pmlsm/coordinator/setpoint'].split(', ')) <= {'1 a second message of its sample',
                                                                          '1 outside the run'}, left_out
    assert '1 a second message of its sample' in per_topic['/pmlsm/coordinator/setpoint'], left_out

    def renamed(topic, msg):
        if topic == '/pmlsm/drive/state' and stamp_k(msg) == 500:
            msg.name = ['axis1', 'axis9', 'axis3']
        if topic == '/pmlsm/drive/state' and stamp_k(msg) == 501:
            msg.position = list(msg.position)[:2]
        return [msg]

    _copy_bag(run, tmp_path / 'renamed', renamed)
    done = _run(['report', str(tmp_path / 'renamed' / 'bag')])
    assert done.returncode == 1 and 'Traceback' not in done.stderr, done.stderr
    assert ('state: 2 of 1000 samples missing from the recording (gaps per topic: /pmlsm/drive/state: 500-501); '
            'left out: /pmlsm/drive/state: 1 refused (names), 1 refused (size)') in done.stderr, done.stderr

    # The bag of this run beside the parameters of another: nothing of it is scored.
    import yaml
    params = (run / 'params.yaml').read_text()
    run_id = yaml.safe_load(params)['sim']['ros__parameters']['run_id']
    _copy_bag(run, tmp_path / 'other', lambda topic, msg: [msg])
    (tmp_path / 'other' / 'params.yaml').write_text(params.replace(run_id, 'r111111111111'))
    done = _run(['report', str(tmp_path / 'other' / 'bag')])
    assert done.returncode == 1 and 'state: 1000 of 1000 samples missing' in done.stderr, done.stderr
    assert '/pmlsm/drive/state: 1000 of another run' in done.stderr, done.stderr

    # Without params.yaml the run is the one most drive states carry: a forged state of
    # another run ahead of the first real one is left out, not the run's own 1000.
    def forged_first(topic, msg):
        if topic == '/pmlsm/drive/state' and stamp_k(msg) == 0:
            other = copy.deepcopy(msg)
            other.header.frame_id = '@r222222222222'
            return [other, msg]
        return [msg]

    _copy_bag(run, tmp_path / 'forged', forged_first)
    (tmp_path / 'forged' / 'params.yaml').unlink()
    done = _run(['report', str(tmp_path / 'forged' / 'bag'), '--out', str(tmp_path / 'forged' / 'report')])
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / 'forged' / 'report' / 'metrics.json').read_text())['axes'] == live_axes
    left_out, per_topic = _left_out(done.stdout)
    assert per_topic['/pmlsm/drive/state'] == '1 of another run', left_out

    # Bytes that are not their topic's type are left out and counted, as a node would refuse
    # them (before: "corrupt MCAP ... try pmlsm recover", which cannot help).
    def undecodable(topic, msg):
        if topic == '/pmlsm/drive/state' and stamp_k(msg) == 700:
            return [b'\x00\x01\x00\x00\x05']                      # a CDR header and one byte
        return [msg]

    _copy_bag(run, tmp_path / 'undecodable', undecodable)
    done = _run(['report', str(tmp_path / 'undecodable' / 'bag')])
    assert done.returncode == 1 and 'Traceback' not in done.stderr, done.stderr
    assert done.stderr.startswith('pmlsm report: state: 1 of 1000 samples missing from the recording (gaps per '
                                  'topic: /pmlsm/drive/state: 700); left out: /pmlsm/drive/state: 1 not '
                                  'decodable ('), done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_a_topic_whose_schema_or_encoding_cannot_be_decoded_is_left_out_by_name(tmp_path):
    """A drive-state channel with a schema text that does not parse, or a foreign message
    encoding: one line naming the topic and why (it was "internal error: InvalidResourceName",
    with the parser's own line printed before it)."""
    import shutil

    from mcap.writer import Writer
    good = tmp_path / 'good'
    good.mkdir()
    (good / 'scenario.yaml').write_text('name: paper-noload-vgacc\nduration_s: 0.02\n')
    for name, encoding, schema_encoding, schema, why in (
            ('schema', 'cdr', 'ros2msg', b'this is {{ not a msg', 'not decodable (its schema: InvalidResourceName)'),
            ('json', 'json', 'jsonschema', b'{}', "not decodable (encoding 'json', schema 'jsonschema')")):
        run = tmp_path / name
        shutil.copytree(good, run)
        (run / 'bag').mkdir()
        with open(run / 'bag' / 'bag_0.mcap', 'wb') as stream:
            writer = Writer(stream)
            writer.start('ros2', 'test')
            schema_id = writer.register_schema('sensor_msgs/msg/JointState', schema_encoding, schema)
            channel = writer.register_channel('/pmlsm/drive/state', encoding, schema_id)
            for k in range(3):
                writer.add_message(channel, k * 1_000_000 + 1, b'\x00\x01\x00\x00', k * 1_000_000)
            writer.finish()
        done = _run(['report', str(run / 'bag')])
        assert done.returncode == 1 and 'Traceback' not in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert done.stderr.strip().endswith(f'left out: /pmlsm/drive/state: 3 {why}'), done.stderr
