"""Process-level tests of the recorder and of pmlsm-topic (real processes, real DDS).

Each test runs on its own ROS domain (61-101, away from the 1-60 the other test suites
use), with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and ROS_LOG_DIR / ROS_HOME in the test's
temp dir. The programs under test run as subprocesses in their own process group (signals
go to the group); the test's own publisher runs in the pytest process in its own rclpy
Context, spun by a SingleThreadedExecutor in a thread. Every wait is bounded, and every
process and context is cleaned up in a fixture's finally.

Discovery between two fresh processes on this kind of machine takes from ~0 to ~3 s, so the
waits for a match are generous (20 s) while the assertions on what was recorded are exact.
"""
from __future__ import annotations

import json
import os
import re
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pmlsm_msgs_py.runtime.domains import claim_domain
from pmlsm_sim.faults.harness import Process, SpunNode

MATCH_TIMEOUT_S = 20.0


@pytest.fixture
def ros_env(tmp_path, monkeypatch):
    """Environment for this test's ROS processes (and the in-process test publisher), on a
    domain in 61-101 claimed machine-wide for the test (above 101 Fast DDS's ports fall into
    Linux's ephemeral port range)."""
    claim = claim_domain(61, 101)
    domain = claim.domain_id
    env = dict(os.environ)
    env.update({
        'ROS_DOMAIN_ID': str(domain),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'ROS_LOG_DIR': str(tmp_path / 'ros_log'),
        'ROS_HOME': str(tmp_path / 'ros_home'),
        'PYTHONUNBUFFERED': '1',
    })
    env.pop('ROS_LOCALHOST_ONLY', None)
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', 'ROS_HOME'):
        monkeypatch.setenv(key, env[key])
    yield env
    claim.release()


@pytest.fixture
def procs(tmp_path, ros_env):
    """Start programs with ``procs(args, name)``; all are killed at the end of the test."""
    started: list[Process] = []

    def start(args: list[str], name: str) -> Process:
        proc = Process(args, ros_env, tmp_path, name, cwd=tmp_path)
        started.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in started:
            proc.close()


class InProcessPublisher(SpunNode):
    """JointState publisher in the test process (the fault suite's spun node)."""

    def __init__(self, domain: int, topic: str, *, depth: int = 1000, rate_hz: float | None = None):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        super().__init__(domain, 'test_publisher', enable_rosout=False, start_parameter_services=False)
        self.JointState = JointState
        self.pub = self.node.create_publisher(
            JointState, topic, QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
        self.published = 0
        if rate_hz:
            self.node.create_timer(1.0 / rate_hz, lambda: self.publish(1))
        self.start()

    def message(self, k: int):
        msg = self.JointState(name=['x1', 'x2'], position=[0.25, float(k)],
                              velocity=[1e-3 * k, -1.0], effort=[])
        msg.header.stamp.sec, msg.header.stamp.nanosec = k // 1000, (k % 1000) * 1_000_000
        msg.header.frame_id = 'test'
        return msg

    def publish(self, n: int, pause_s: float = 0.0) -> None:
        for _ in range(n):
            self.pub.publish(self.message(self.published))
            self.published += 1
            if pause_s:
                time.sleep(pause_s)

    def wait_matched(self, timeout_s: float = MATCH_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while self.pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, 'no subscriber matched the test publisher'
            time.sleep(0.05)

    def wait_acked(self, timeout_s: float = 10.0) -> None:
        from rclpy.duration import Duration
        assert self.pub.wait_for_all_acked(Duration(seconds=timeout_s))


@pytest.fixture
def publisher(ros_env):
    """``publisher(topic, rate_hz=None)`` creates a InProcessPublisher on this test's domain."""
    made: list[InProcessPublisher] = []

    def make(topic: str, **kwargs) -> InProcessPublisher:
        pub = InProcessPublisher(int(ros_env['ROS_DOMAIN_ID']), topic, **kwargs)
        made.append(pub)
        return pub

    try:
        yield make
    finally:
        for pub in made:
            pub.close()


def recorder_cmd(*args: str) -> list[str]:
    return [sys.executable, '-m', 'pmlsm_msgs_py.recording.recorder', *args]


def topic_cmd(*args: str) -> list[str]:
    return [sys.executable, '-m', 'pmlsm_msgs_py.cli.topic', *args]


# --------------------------------------------------------------------------------------------
# bag checks
# --------------------------------------------------------------------------------------------

def expected_fields(k: int) -> dict:
    return {'name': ['x1', 'x2'], 'position': [0.25, float(k)], 'velocity': [1e-3 * k, -1.0],
            'effort': [], 'sec': k // 1000, 'nanosec': (k % 1000) * 1_000_000, 'frame_id': 'test'}


def fields_of(msg) -> dict:
    return {'name': list(msg.name), 'position': [float(v) for v in msg.position],
            'velocity': [float(v) for v in msg.velocity],
            'effort': [float(v) for v in msg.effort], 'sec': int(msg.header.stamp.sec),
            'nanosec': int(msg.header.stamp.nanosec), 'frame_id': msg.header.frame_id}


def check_bag(bag_dir: Path, topic: str, n: int, t_start_ns: int, t_end_ns: int) -> None:
    """The bag holds exactly messages 0..n-1 of the test publisher on ``topic``, readable by
    rosbags (Reader and AnyReader), mcap + mcap_ros2 and rclpy, with counts in metadata."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState

    meta = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts[topic] == n
    assert meta['message_count'] == sum(counts.values())
    entry = next(t['topic_metadata'] for t in meta['topics_with_message_count']
                 if t['topic_metadata']['name'] == topic)
    assert entry['type'] == 'sensor_msgs/msg/JointState'
    assert [q['reliability'] for q in entry['offered_qos_profiles']] == ['reliable']

    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag_dir) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        raw_rosbags = [(t, raw) for _, t, raw in reader.messages(connections=conns)]
    assert len(raw_rosbags) == n
    with AnyReader([bag_dir], default_typestore=typestore) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        any_values = [fields_of(reader.deserialize(raw, c.msgtype))
                      for c, _, raw in reader.messages(connections=conns)]
    with open(bag_dir / f'{bag_dir.name}_0.mcap', 'rb') as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        decoded = [(m, v) for _, c, m, v in reader.iter_decoded_messages(topics=[topic])]
    expected = [expected_fields(k) for k in range(n)]
    assert any_values == expected
    assert [fields_of(v) for _, v in decoded] == expected
    assert [fields_of(deserialize_message(m.data, JointState)) for m, _ in decoded] == expected
    for message, _ in decoded:
        # log time: the recorder's receive time; publish time: the publisher's source stamp
        assert t_start_ns <= message.publish_time <= message.log_time + 1_000_000
        assert message.log_time <= t_end_ns
    assert [t for t, _ in raw_rosbags] == [m.log_time for m, _ in decoded]


# --------------------------------------------------------------------------------------------
# recorder
# --------------------------------------------------------------------------------------------

@pytest.mark.timeout(90)
def test_recorder_sigint_records_every_message(tmp_path, procs, publisher):
    topic = '/test/drive/state'
    bag_dir = tmp_path / 'bag_sigint'
    t_start = time.time_ns()
    rec = procs(recorder_cmd('-o', str(bag_dir), topic), 'recorder')
    pub = publisher(topic)
    pub.wait_matched()
    pub.publish(500)
    pub.wait_acked()  # all 500 are in the recorder's reader queue, maybe not yet taken:
    t0 = time.monotonic()  # the recorder drains its subscriptions before it closes the bag
    rec.signal(signal.SIGINT)
    rc = rec.wait(timeout=5)
    elapsed = time.monotonic() - t0
    t_end = time.time_ns()
    assert rc == 0, rec.stderr
    assert elapsed < 5
    assert f'{topic}: 500 messages' in rec.stdout
    check_bag(bag_dir, topic, 500, t_start, t_end)


#: The recorder with its Python thread stalled for STALL_S in its first message callback, as
#: a loaded machine starves it (DDS's own threads go on receiving and acknowledging).
STALLED_RECORDER = (
    'import sys, time\n'
    'import pmlsm_msgs_py.recording.recorder as r\n'
    'take, stalled = r.BagRecorder._on_message, []\n'
    'def slow(self, topic, describe, data, info):\n'
    '    if not stalled:\n'
    '        stalled.append(1); time.sleep(float(sys.argv[1]))\n'
    '    take(self, topic, describe, data, info)\n'
    'r.BagRecorder._on_message = slow\n'
    'raise SystemExit(r.main(sys.argv[2:]))\n')


@pytest.mark.timeout(120)
def test_a_recorder_that_falls_far_behind_still_records_every_message(tmp_path, procs, publisher):
    """5000 messages at about 2 kHz while the recorder's thread stands for 4 s, 8000 samples'
    worth. DDS acknowledges a sample when it arrives, not when the recorder takes it, so a
    keep-last reader (as the recorder had, depth 1000) dropped the oldest it had not taken:
    1329 of 5000 kept in a trial, the cause of a bag that once held 19906 of 19999 commands.
    Reliable topics are now recorded KEEP_ALL with unlimited reader resources: every one."""
    topic = '/test/burst'
    bag_dir = tmp_path / 'bag_burst'
    t_start = time.time_ns()
    rec = procs([sys.executable, '-c', STALLED_RECORDER, '4.0', '-o', str(bag_dir), topic], 'recorder')
    pub = publisher(topic)
    pub.wait_matched()
    start = time.monotonic()
    pub.publish(5000, pause_s=0.0004)
    burst_s = time.monotonic() - start
    pub.wait_acked(60.0)
    # The stall (4 s) is over and the recorder takes its backlog (about 1.3 s of CPU beside two
    # CPU hogs) before SIGINT, whose drain is bounded at 2 s.
    time.sleep(max(0.0, 9.0 - burst_s))
    rec.signal(signal.SIGINT)
    assert rec.wait(timeout=60) == 0, rec.stderr
    print(f'5000 messages published in {burst_s:.2f} s; recorder: {rec.stdout.strip()[-120:]}')
    assert f'{topic}: 5000 messages' in rec.stdout, rec.stdout
    check_bag(bag_dir, topic, 5000, t_start, time.time_ns())


@pytest.mark.timeout(90)
def test_recorder_sigterm_with_ros_parameters(tmp_path, procs, publisher):
    topic = '/test/coordinator/status'
    bag_dir = tmp_path / 'bag_sigterm'
    t_start = time.time_ns()
    rec = procs(recorder_cmd('--ros-args', '-p', f'output:={bag_dir}',
                             '-p', f"topics:=['{topic}']"), 'recorder')
    pub = publisher(topic)
    pub.wait_matched()
    pub.publish(50, pause_s=0.002)
    pub.wait_acked()
    rec.signal(signal.SIGTERM)
    assert rec.wait(timeout=5) == 0, rec.stderr
    assert f'{topic}: 50 messages' in rec.stdout
    check_bag(bag_dir, topic, 50, t_start, time.time_ns())


def _stream_messages(path: Path, topic: str) -> list:
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    out = []
    with open(path, 'rb') as stream:
        reader = NonSeekingReader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        try:
            for _, channel, message, value in reader.iter_decoded_messages(
                    topics=[topic], log_time_order=False):
                out.append((message, value))
        except (McapError, EOFError, ValueError, struct.error):
            pass  # the file ends where the killed recorder stopped writing
    return out


@pytest.mark.timeout(90)
def test_recorder_sigkill_leaves_readable_chunks(tmp_path, procs, publisher):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from pmlsm_msgs_py.recording.bag import recover

    topic = '/test/identifier/estimates'
    bag_dir = tmp_path / 'bag_kill'
    rec = procs(recorder_cmd('-o', str(bag_dir), '--chunk-size', '4096'), 'recorder')  # all topics
    pub = publisher(topic)
    pub.wait_matched()
    pub.publish(300, pause_s=0.001)
    pub.wait_acked()
    time.sleep(2.5)  # > flush_interval (1 s) + flush timer period: phase 1 is on disk
    pub.publish(200)
    rec.signal(signal.SIGKILL)
    assert rec.wait(timeout=5) == -signal.SIGKILL

    mcap_path = bag_dir / 'bag_kill_0.mcap'
    assert mcap_path.is_file() and not (bag_dir / 'metadata.yaml').exists()
    with open(mcap_path, 'rb') as stream:  # no summary / footer: not a finished file
        try:
            summary = make_reader(stream).get_summary()
        except Exception:
            summary = None
        assert summary is None
    got = _stream_messages(mcap_path, topic)
    n = len(got)
    assert 300 <= n <= 500, f'recovered {n} of 500'
    assert [fields_of(v) for _, v in got] == [expected_fields(k) for k in range(n)]

    counts = recover(bag_dir, tmp_path / 'bag_fixed')
    assert counts[topic] == n
    with AnyReader([tmp_path / 'bag_fixed'],
                   default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        values = [fields_of(reader.deserialize(raw, c.msgtype))
                  for c, _, raw in reader.messages(connections=conns)]
    assert values == [expected_fields(k) for k in range(n)]
    print(f'SIGKILL: {n} of 500 messages recovered (300 were older than the flush interval)')


def test_qos_adaptation_rules():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from pmlsm_msgs_py.recording.types import adapt_qos_to_publishers, qos_to_dict

    class Endpoint:
        def __init__(self, reliability, durability):
            self.qos_profile = QoSProfile(depth=5, reliability=reliability, durability=durability)

    R, B = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    V, T = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL
    q = adapt_qos_to_publishers([Endpoint(R, T), Endpoint(R, T)], depth=7)
    assert (q.reliability, q.durability, q.history, q.depth) == (R, T, HistoryPolicy.KEEP_LAST, 7)   # echo, hz
    q = adapt_qos_to_publishers([Endpoint(R, T), Endpoint(R, T)], depth=7, keep_all=True)
    assert (q.reliability, q.durability, q.history) == (R, T, HistoryPolicy.KEEP_ALL)   # the recorder: every sample
    q = adapt_qos_to_publishers([Endpoint(R, V), Endpoint(B, T)], depth=7)
    assert (q.reliability, q.durability, q.history, q.depth) == (B, V, HistoryPolicy.KEEP_LAST, 7)
    d = qos_to_dict(QoSProfile(depth=5, reliability=B, durability=T))
    assert d['history'] == 'keep_last' and d['depth'] == 5
    assert (d['reliability'], d['durability']) == ('best_effort', 'transient_local')
    assert d['deadline'] == {'sec': 9223372036, 'nsec': 854775807}


# --------------------------------------------------------------------------------------------
# pmlsm-topic
# --------------------------------------------------------------------------------------------

def _run(procs, args: list[str], name: str, timeout: float = 40.0) -> tuple[int, str, str]:
    proc = procs(topic_cmd(*args), name)
    rc = proc.wait(timeout=timeout)
    return rc, proc.stdout, proc.stderr


@pytest.mark.timeout(60)
def test_topic_list_shows_publisher_topic(procs, publisher):
    topic = '/test/list/state'
    publisher(topic)
    rc, out, err = _run(procs, ['list', '-t', '--spin-time', '5'], 'list')
    assert rc == 0, err
    assert f'{topic} [sensor_msgs/msg/JointState]' in out.splitlines()
    rc, out, err = _run(procs, ['list', '--spin-time', '5'], 'list_plain')
    assert rc == 0 and topic in out.splitlines()


@pytest.mark.timeout(60)
def test_topic_echo_once_prints_fields(procs, publisher):
    topic = '/test/echo/state'
    publisher(topic, rate_hz=50)
    rc, out, err = _run(procs, ['echo', topic, '--once', '--timeout', '20'], 'echo')
    assert rc == 0, err
    assert out.endswith('---\n') and out.count('---\n') == 1
    doc = yaml.safe_load(out.split('---\n')[0])
    assert doc['name'] == ['x1', 'x2'] and doc['position'][0] == 0.25
    assert doc['header']['frame_id'] == 'test'
    assert 'position:\n- 0.25\n' in out
    rc, out, err = _run(procs, ['echo', topic, '--count', '3', '--field', 'name',
                                '--timeout', '20'], 'echo_count')
    assert rc == 0, err
    assert out == '- x1\n- x2\n---\n' * 3


@pytest.mark.timeout(60)
def test_topic_hz_measures_100hz(procs, publisher):
    topic = '/test/hz/state'
    publisher(topic, rate_hz=100)
    rc, out, err = _run(procs, ['hz', topic, '--duration', '4', '--timeout', '20'], 'hz')
    assert rc == 0, err
    rates = [float(x) for x in re.findall(r'^average rate: ([0-9.]+)$', out, re.M)]
    assert rates, out
    assert 80.0 <= rates[-1] <= 120.0, out
    assert re.search(r'min: [0-9.]+s max: [0-9.]+s std dev: [0-9.]+s window: \d+', out)


@pytest.mark.timeout(60)
def test_topic_info_type_and_counts(procs, publisher):
    topic = '/test/info/state'
    publisher(topic)
    rc, out, err = _run(procs, ['info', topic, '--timeout', '20'], 'info')
    assert rc == 0, err
    assert out.splitlines() == ['Type: sensor_msgs/msg/JointState', 'Publisher count: 1',
                                'Subscription count: 0']
    rc, out, err = _run(procs, ['info', topic, '-v', '--timeout', '20'], 'info_v')
    assert rc == 0, err
    assert 'Node name: test_publisher' in out and 'Reliability: RELIABLE' in out


@pytest.mark.timeout(60)
def test_topic_cli_missing_topic_and_usage(procs):
    t0 = time.monotonic()
    rc, _, err = _run(procs, ['info', '/nope', '--timeout', '1'], 'info_missing')
    assert rc == 1 and 'not found' in err
    rc, _, err = _run(procs, ['echo', '/nope', '--once', '--timeout', '1'], 'echo_missing')
    assert rc == 1
    rc, _, err = _run(procs, ['hz', '/nope', '--timeout', '1'], 'hz_missing')
    assert rc == 1
    assert time.monotonic() - t0 < 30
    rc, _, err = _run(procs, ['frobnicate'], 'usage')
    assert rc == 2


def test_topic_cli_main_usage_codes(capsys):
    from pmlsm_msgs_py.cli.topic import main, rate_stats

    assert main([]) == 2
    assert main(['bogus']) == 2
    assert main(['echo']) == 2
    assert main(['hz', '/x', '--window', '0']) == 2
    assert main(['echo', '/x', '--count', '0']) == 2
    assert main(['info', '/x', '--timeout', '-1']) == 2
    assert main(['--help']) == 0
    stats = rate_stats([0.01, 0.01, 0.012, 0.008])
    assert stats is not None and abs(stats.rate_hz - 100.0) < 1e-9 and stats.window == 5
    assert rate_stats([]) is None


#: What ``pmlsm topic`` must not load: the bench's engine, numba's kernels, matplotlib
#: (seconds of imports, which a ``pmlsm topic hz`` would spend before it measures anything).
BENCH_MODULES = ('pmlsm_sim.bench.engine', 'pmlsm_sim.commands.cli', 'numba', 'matplotlib')

HZ_PROBE = """
import json, sys, time
from pmlsm_sim.commands.entry import main
import pmlsm_msgs_py.cli.topic, rclpy              # loaded before the clock starts, as hz's own clock
start = time.monotonic()
code = main(['topic', 'hz', sys.argv[1], '--duration', '4'])
elapsed = time.monotonic() - start
print(json.dumps({'code': code, 'elapsed_s': elapsed,
                  'bench': sorted(m for m in sys.modules if m.startswith(tuple(sys.argv[2:])))}), flush=True)
"""


@pytest.mark.timeout(90)
def test_pmlsm_topic_help_and_a_quick_hz_that_ends_at_its_duration(ros_env, publisher):
    """``pmlsm topic -h`` prints the usage (it used to be "unrecognized arguments: -h");
    ``pmlsm topic hz`` loads nothing of the bench (:data:`BENCH_MODULES`) and ends at
    ``--duration``, counted from its own start (discovery included), not from its first
    message. Its elapsed time is taken inside its process, so the interpreter's start on a
    loaded machine (4.9 s to the first line beside two CPU hogs, 2026-12-24) is not counted."""
    pmlsm = str(Path(sys.executable).with_name('pmlsm'))
    done = subprocess.run([pmlsm, 'topic', '-h'], capture_output=True, text=True, timeout=30, env=ros_env)
    assert done.returncode == 0 and done.stdout.startswith('usage: pmlsm topic'), done.stdout + done.stderr
    topic = '/test/hz/quick'
    publisher(topic, rate_hz=200)
    run = subprocess.run([sys.executable, '-c', HZ_PROBE, topic, *BENCH_MODULES], capture_output=True, text=True,
                         timeout=60, env=ros_env)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.strip().splitlines()
    result = json.loads(lines[-1])
    print(result, lines[:2])
    assert result['code'] == 0 and result['bench'] == [], result
    rates = [float(x) for x in re.findall(r'^average rate: ([0-9.]+)$', run.stdout, re.M)]
    assert rates and 160.0 <= rates[-1] <= 240.0, run.stdout
    # It ends at its duration from its own start: 4.0 s plus the node's shutdown (a regression
    # that counted from discovery or from the first message would add 1-2 s).
    assert 4.0 <= result['elapsed_s'] < 4.0 + 1.5, result
