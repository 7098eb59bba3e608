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
