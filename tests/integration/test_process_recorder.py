"""The composed graph's in-process recorder (pmlsm_msgs_py.recording.tap.ProcessRecorder) with its real
writer process: what the control thread hands over arrives in the bag value for value, a
stalled writer does not block the control thread until the high water, past it a publisher
waits and nothing is lost, and the writer runs on idle CPU time only. No ROS graph: the
publishers are stand-ins with the two attributes a tap reads (msg_type, qos_profile)."""
from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.qos import QoSProfile
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from pmlsm_msgs_py.recording.tap import ProcessRecorder
from pmlsm_msgs_py.contract.views import CurrentCommand, DriveState

NAMES = ['axis1', 'axis2', 'axis3']


class StandIn:
    """What a tap reads of an rclpy publisher."""

    def __init__(self, msg_type: type) -> None:
        self.msg_type = msg_type
        self.qos_profile = QoSProfile(depth=1000)


@pytest.fixture
def recorder(tmp_path):
    rec = ProcessRecorder(tmp_path / 'bag', ['/state', '/command'])
    yield rec
    if rec._process.poll() is None:
        os.kill(rec._process.pid, signal.SIGCONT)
        rec._process.kill()
        rec._process.wait(10)


def _publish_states(tap, n: int, start: int = 0, msg: JointState | None = None) -> list[tuple]:
    """Publish ``n`` drive states through ``tap``, filling the same message again each time
    (as a node that reuses its message does); the values published, in order."""
    msg = msg or JointState()
    sent = []
    for k in range(start, start + n):
        pos = np.array([k * 1e-6, -k * 1e-6, 0.5])
        DriveState(k * 1_000_000, NAMES, pos, pos * 2, pos * 3, 'r1').to_msg(msg)
        tap(msg)
        sent.append((k * 1_000_000, tuple(pos)))
    return sent


def _read(bag_dir) -> dict[str, list]:
    out: dict[str, list] = {}
    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def test_every_tapped_message_reaches_the_bag_with_its_values(recorder, tmp_path):
    state_tap = recorder.tap(StandIn(JointState), '/state')
    command_tap = recorder.tap(StandIn(Vector3Stamped), '/command')
    assert recorder.tap(StandIn(JointState), '/not-recorded') is None
    sent = _publish_states(state_tap, 3000)
    for k in range(500):
        command_tap(CurrentCommand(k * 1_000_000, 'axis2', k * 0.01, k * 0.75, 0.0, 'r1').to_msg())
    assert recorder.close() == {'/state': 3000, '/command': 500}
    bag = _read(tmp_path / 'bag')
    states = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, tuple(m.position)) for m in bag['/state']]
    assert states == sent
    assert [list(m.name) for m in bag['/state'][:2]] == [NAMES, NAMES]
    assert np.array_equal([m.effort[0] for m in bag['/state']], [(k * 1e-6) * 3 for k in range(3000)])
    assert [m.vector.y for m in bag['/command']] == [k * 0.01 for k in range(500)]
    assert {m.header.frame_id for m in bag['/command']} == {'axis2@r1'}


def test_a_stalled_writer_does_not_block_the_publisher_below_the_high_water(recorder, tmp_path):
    """With the writer stopped, the pipe fills (1 MiB at most) and the rest waits in the
    recorder without the publisher ever waiting; once the writer runs again, all of it is
    written."""
    tap = recorder.tap(StandIn(JointState), '/state')
    _publish_states(tap, 10)
    recorder.send()
    os.kill(recorder._process.pid, signal.SIGSTOP)
    try:
        sent = 10 + len(_publish_states(tap, 20000, start=10))
        recorder.send()
        assert recorder.waits == 0
        assert recorder._unsent_bytes > 0                   # more than the pipe takes, kept here
    finally:
        os.kill(recorder._process.pid, signal.SIGCONT)
    assert recorder.close() == {'/state': sent}
    assert len(_read(tmp_path / 'bag')['/state']) == sent


def test_past_the_high_water_a_publisher_waits_for_the_writer_and_nothing_is_lost(recorder, tmp_path):
    recorder.HIGH_WATER_BYTES = 64 * 1024
    tap = recorder.tap(StandIn(JointState), '/state')
    _publish_states(tap, 10)
    recorder.send()
    os.kill(recorder._process.pid, signal.SIGSTOP)
    publisher = threading.Thread(target=_publish_states, args=(tap, 20000, 10), daemon=True)
    try:
        publisher.start()
        deadline = time.monotonic() + 20
        while recorder.waits == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        assert recorder.waits >= 1 and publisher.is_alive()     # held by the full pipe
        # While a publisher waits, the writer has its usual priority: at SCHED_IDLE, beside
        # CPU hogs it would get no time and the publisher would wait forever.
        assert os.sched_getscheduler(recorder._process.pid) == os.SCHED_OTHER
    finally:
        os.kill(recorder._process.pid, signal.SIGCONT)
    publisher.join(60)
    assert not publisher.is_alive()
    assert recorder.close() == {'/state': 20010}
    assert len(_read(tmp_path / 'bag')['/state']) == 20010


def test_the_writer_runs_on_idle_cpu_time_only(recorder):
    tap = recorder.tap(StandIn(JointState), '/state')
    _publish_states(tap, 10)
    recorder.send()
    deadline = time.monotonic() + 10
    while os.sched_getscheduler(recorder._process.pid) != os.SCHED_IDLE and time.monotonic() < deadline:
        time.sleep(0.01)                                         # the recording process sets it after the start
    assert os.sched_getscheduler(recorder._process.pid) == os.SCHED_IDLE
    assert recorder.close() == {'/state': 10}


def test_a_writer_given_its_usual_priority_while_it_starts_keeps_it(recorder):
    """run_as_usual (as close calls it) while the writer is still importing: the writer does
    not go back to idle once it has started (it did, and a close beside CPU hogs then waited
    for CPU time that never came)."""
    from pmlsm_msgs_py.recording.writer_process import run_as_usual
    pid = recorder._process.pid
    assert run_as_usual(pid)                  # the constructor has just started it
    deadline = time.monotonic() + 20
    while not recorder.bag_file.exists() and time.monotonic() < deadline:
        time.sleep(0.01)                     # past its imports: it has opened the bag
    assert recorder.bag_file.exists()
    assert {os.sched_getscheduler(int(t)) for t in os.listdir(f'/proc/{pid}/task')} == {os.SCHED_OTHER}
    assert recorder.close() == {}


def test_a_writer_that_died_is_reported_by_close(recorder):
    tap = recorder.tap(StandIn(JointState), '/state')
    _publish_states(tap, 10)
    recorder.send()
    recorder._process.kill()
    recorder._process.wait(10)
    _publish_states(tap, 3000, start=10)
    recorder.send()
    with pytest.raises(RuntimeError, match='writer process is gone'):
        recorder.close()


def test_a_message_the_writer_cannot_encode_is_counted_and_the_rest_recorded(recorder, tmp_path):
    """A string that is not UTF-8 (a lone surrogate) cannot go on the wire; the writer refuses
    that one message, records the others and says so."""
    from std_msgs.msg import String
    rec = ProcessRecorder(tmp_path / 'strings', ['/s'])
    tap = rec.tap(StandIn(String), '/s')
    for k in range(601):
        tap(String(data='bad \udcff' if k == 100 else f'message {k}'))
    with pytest.raises(RuntimeError, match=r"1 messages could not be encoded .*'/s': 1.*message 101"):
        rec.close()
    texts = [m.data for m in _read(tmp_path / 'strings')['/s']]
    assert texts == [f'message {k}' for k in range(601) if k != 100]


def test_close_is_bounded_by_its_time_out_when_the_writer_takes_nothing(recorder):
    tap = recorder.tap(StandIn(JointState), '/state')
    _publish_states(tap, 10)
    recorder.send()
    os.kill(recorder._process.pid, signal.SIGSTOP)
    _publish_states(tap, 20000, start=10)                      # more than the pipe takes
    start = time.monotonic()
    with pytest.raises(RuntimeError, match='time-out|did not finish'):
        recorder.close(timeout_s=2.0)
    assert time.monotonic() - start < 10.0


def test_after_close_a_tap_records_nothing_and_writes_nowhere(recorder, tmp_path):
    tap = recorder.tap(StandIn(JointState), '/state')
    _publish_states(tap, 10)
    assert recorder.close() == {'/state': 10}
    _publish_states(tap, 3000, start=10)                        # the nodes may still publish
    recorder.send()
    assert recorder.offered == {'/state': 10, '/command': 0}


def test_the_writer_has_a_process_group_of_its_own_and_close_gives_every_thread_its_usual_priority(recorder):
    from pmlsm_msgs_py.recording.writer_process import run_as_usual, run_when_idle
    tap = recorder.tap(StandIn(JointState), '/state')
    _publish_states(tap, 10)
    recorder.send()
    pid = recorder._process.pid
    assert os.getpgid(pid) == pid != os.getpgid(0)   # a SIGKILL to the graph's group leaves it to finish the bag
    assert os.getsid(pid) == os.getsid(0)            # the same session: the same autogroup, where SCHED_IDLE yields
    assert run_as_usual(pid)                         # so that it starts beside CPU hogs too
    deadline = time.monotonic() + 20
    while not recorder.bag_file.exists() and time.monotonic() < deadline:
        time.sleep(0.01)                             # it has opened the bag and started its flusher thread
    threads = [int(t) for t in os.listdir(f'/proc/{pid}/task')]
    assert len(threads) >= 2
    run_when_idle(pid)
    assert {os.sched_getscheduler(t) for t in threads} == {os.SCHED_IDLE}
    assert run_as_usual(pid)
    assert {os.sched_getscheduler(t) for t in threads} == {os.SCHED_OTHER}
    assert recorder.close() == {'/state': 10}


def test_with_a_loop_sending_in_its_slack_a_publish_only_queues_and_views_reach_the_bag(recorder, tmp_path):
    """Once a real-time loop takes the sending (slack_sender), a publish keeps its message
    and sends nothing (the topic's first message excepted: it is due at once); the batch
    goes out when the loop offers enough slack and it is due, not with less slack. A view
    handed to the tap (its wire snapshot, no message built) reads back as its message."""
    recorder.SEND_LATE_NS = 10**12               # no publish sends a late batch in this test
    send_in_slack = recorder.slack_sender()
    state_tap = recorder.tap(StandIn(JointState), '/state')
    views = [DriveState(k * 1_000_000, NAMES, np.array([k * 1e-6, -k * 1e-6, 0.5]), np.array([1.0, -0.0, 2.0]),
                        np.array([k * 0.5, 0.0, -3.0]), 'r1') for k in range(10)]
    for view in views:
        state_tap(view)
    assert recorder.max_backlog == 1                # the first, sent at once; nine wait
    time.sleep(recorder.SEND_EVERY_NS / 1e9 + 0.002)
    send_in_slack(recorder.SEND_SLACK_NS - 1)       # too little slack: still waiting
    assert recorder.max_backlog == 1
    send_in_slack(recorder.SEND_SLACK_NS)
    assert recorder.max_backlog == 9
    assert recorder.close() == {'/state': 10}
    got = _read(tmp_path / 'bag')['/state']
    for view, msg in zip(views, got, strict=True):
        want = view.to_msg()
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id, list(msg.name)) == \
            (want.header.stamp.sec, want.header.stamp.nanosec, want.header.frame_id, list(want.name))
        for field in ('position', 'velocity', 'effort'):
            assert np.asarray(getattr(msg, field)).tobytes() == np.asarray(getattr(want, field)).tobytes()
