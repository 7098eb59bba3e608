"""The real-time graph's writer for readers outside the process
(pmlsm_msgs_py.runtime.outside_sender.OutsideSender): the newest message per topic,
overwritten ones counted, written by a thread of its own, so a DDS write that blocks never
delays a tick; and RclWriter's bytes as a real reader gets them."""
from __future__ import annotations

import threading
import time

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64

from pmlsm_msgs_py.runtime import realtime as rt
from pmlsm_msgs_py.runtime.intra import IntraProcessBus, IntraProcessPublisher, reusable
from pmlsm_msgs_py.runtime.outside_sender import OutsideSender, RclWriter

KEEP_10 = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


class FakeRclpyPublisher:
    """Stands in for rclpy's Publisher: one reader outside the process; ``block_s`` makes
    each write take that long without the interpreter lock (as an rcl write through ctypes)."""

    qos_profile = KEEP_10

    def __init__(self, topic: str, block_s: float = 0.0) -> None:
        self.topic_name = topic
        self.block_s = block_s
        self.sent: list[bytes] = []

    def get_subscription_count(self) -> int:
        return 1

    def publish(self, data: bytes) -> None:
        if self.block_s:
            time.sleep(self.block_s)
        self.sent.append(data)


def values(publisher: FakeRclpyPublisher) -> list[float]:
    return [deserialize_message(d, Float64).data for d in publisher.sent]


def test_an_outside_reader_gets_the_newest_message_of_each_topic_and_the_overwritten_are_counted():
    """Three messages on /a and one on /b before the writer runs: /a's third and /b's one are
    written, /a first (its slot is the older), and /a's first two are counted as overwritten;
    the local subscription still gets all three of /a's."""
    bus = IntraProcessBus(local_endpoints_match=False)
    bus.outside = sender = OutsideSender()
    sender.writer = None                          # the fakes' publish, not rcl
    local: list = []
    bus.add_subscription('/a', local.append, KEEP_10)
    a = IntraProcessPublisher(bus, FakeRclpyPublisher('/a'))
    b = IntraProcessPublisher(bus, FakeRclpyPublisher('/b'))
    for v in (1.0, 2.0, 3.0):
        a.publish(Float64(data=v))
    b.publish(Float64(data=9.0))
    assert a.publisher.sent == [] and b.publisher.sent == [] and sender.pending == 2   # nothing inside publish
    bus.drain(1.0)
    assert [m.data for m in local] == [1.0, 2.0, 3.0]
    order: list[str] = []
    a.publisher.publish = lambda d, p=a.publisher: (order.append('/a'), p.sent.append(d))
    b.publisher.publish = lambda d, p=b.publisher: (order.append('/b'), p.sent.append(d))
    sender.close(flush=True)
    assert values(a.publisher) == [3.0] and values(b.publisher) == [9.0] and order == ['/a', '/b']
    figures = sender.figures()
    assert figures['overwritten'] == {'/a': 2} and figures['sent'] == {'/a': 1, '/b': 1}
    # a publisher that handed a message of its own to the sender may not fill it again; one
    # that did not (no outside reader yet) may
    msg = Float64()
    assert reusable(b, msg) is None
    c = IntraProcessPublisher(bus, FakeRclpyPublisher('/c'))
    assert reusable(c, msg) is msg


def _wait_until(condition, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, 'timed out'
        time.sleep(0.005)


@pytest.mark.timeout(60)
def test_while_one_write_blocks_the_other_topics_slots_take_newer_messages():
    """/a's write blocks for 0.3 s; /b's message b0, replaced by b1 meanwhile, is never
    written: the writer takes one slot at a time, each with its newest message."""
    bus = IntraProcessBus(local_endpoints_match=False)
    bus.outside = sender = OutsideSender()
    sender.writer = None
    a = IntraProcessPublisher(bus, FakeRclpyPublisher('/a', block_s=0.3))
    b = IntraProcessPublisher(bus, FakeRclpyPublisher('/b'))
    sender.start()
    try:
        a.publish(Float64(data=1.0))
        b.publish(Float64(data=10.0))
        sender.send_in_slack(0)
        _wait_until(lambda: sender.pending == 1)       # the writer is in /a's write
        b.publish(Float64(data=11.0))
        _wait_until(lambda: sender.pending == 0 and b.publisher.sent)
    finally:
        sender.close(flush=True)
    assert values(a.publisher) == [1.0] and values(b.publisher) == [11.0]
    assert sender.figures()['overwritten'] == {'/b': 1}


@pytest.mark.timeout(60)
def test_a_write_that_raises_is_counted_and_the_writer_goes_on():
    bus = IntraProcessBus(local_endpoints_match=False)
    bus.outside = sender = OutsideSender()
    sender.writer = None
    bad = IntraProcessPublisher(bus, FakeRclpyPublisher('/bad'))
    good = IntraProcessPublisher(bus, FakeRclpyPublisher('/good'))
    sender.start()
    try:
        bad.publish('not a message')                 # serialize_message raises on it
        good.publish(Float64(data=2.0))
        sender.send_in_slack(0)
        _wait_until(lambda: good.publisher.sent)
        good.publish(Float64(data=3.0))
        sender.send_in_slack(0)
        _wait_until(lambda: len(good.publisher.sent) == 2)
        figures = sender.figures()
        assert figures['alive'] and figures['errors'] == 1 and figures['first_error'].startswith('/bad: ')
    finally:
        sender.close(flush=True)
    assert values(good.publisher) == [2.0, 3.0] and bad.publisher.sent == []
    assert not sender.figures()['alive'] and not sender.stuck


def _run_loop(bus: IntraProcessBus, publisher: IntraProcessPublisher, ticks: int) -> list[int]:
    """A real-time loop of 1 ms periods whose tick publishes one message; the tick times, ns."""
    at: list[int] = []
    slack = [bus.outside.send_in_slack] if bus.outside is not None else []
    loop = rt.RealtimeLoop(bus, lambda timeout_s: time.sleep(timeout_s), slack_work=slack)

    def tick() -> None:
        at.append(time.perf_counter_ns())
        publisher.publish(Float64(data=float(len(at))))
        if len(at) == ticks:
            loop.cancel()
    loop.start(1_000_000, time.perf_counter_ns(), tick)
    loop.run(lambda: not loop.running)
    return at


@pytest.mark.timeout(60)
def test_a_blocked_outside_write_delays_no_tick_where_written_inline_it_delays_one():
    """Each DDS write blocks for 60 ms. Written by the OutsideSender's thread, 200 ticks of a
    1 ms loop come without a gap of 30 ms or more, the reader gets the newest messages (about
    one per 60 ms), the rest counted as overwritten, and the last is written at close.
    Written inside the publish (no OutsideSender), the same loop has gaps of 60 ms: what the
    thread is for."""
    block_s, ticks = 0.060, 200
    bus = IntraProcessBus(local_endpoints_match=False)
    bus.outside = sender = OutsideSender()
    sender.writer = None
    fake = FakeRclpyPublisher('/a', block_s=block_s)
    pub = IntraProcessPublisher(bus, fake)
    sender.start()
    try:
        at = _run_loop(bus, pub, ticks)
    finally:
        sender.close(flush=True)
    gaps_ms = [(b - a) / 1e6 for a, b in zip(at, at[1:])]
    assert len(at) == ticks and max(gaps_ms) < block_s * 1e3 / 2, max(gaps_ms)
    written = values(fake)
    assert written[-1] == float(ticks) and written == sorted(written) and 2 <= len(written) < ticks / 2
    assert sender.figures()['overwritten']['/a'] == ticks - len(written)

    inline_bus = IntraProcessBus(local_endpoints_match=False)
    inline = FakeRclpyPublisher('/a', block_s=block_s)
    at = _run_loop(inline_bus, IntraProcessPublisher(inline_bus, inline), 5)
    assert max((b - a) / 1e6 for a, b in zip(at, at[1:])) >= block_s * 1e3


@pytest.mark.timeout(60)
def test_rcl_writer_bytes_reach_a_reader_as_the_message(context, ros_domain):
    """RclWriter.write (rcl_publish_serialized_message through ctypes) on an rclpy publisher:
    a reader of the topic takes the message that was serialised."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    node = rclpy.create_node('outside_writer_test', context=context)
    got: list[float] = []
    done = threading.Event()
    node.create_subscription(Float64, '/outside_writer_test', lambda m: (got.append(m.data), done.set()), 10)
    pub = node.create_publisher(Float64, '/outside_writer_test', 10)
    writer = RclWriter.load()
    assert writer is not None
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 20
        while not done.is_set() and time.monotonic() < deadline:
            assert writer.write(pub, serialize_message(Float64(data=-2.5)))
            executor.spin_once(timeout_sec=0.1)
        assert got and got[0] == -2.5
    finally:
        executor.shutdown()
        node.destroy_node()


def test_a_durable_topics_messages_are_all_written_in_order_and_before_the_slots():
    """Three fault reports (a durable topic) and two volatile messages: all three reports
    are written, in order and first, none counted as overwritten; the volatile topic's
    newest only."""
    bus = IntraProcessBus(local_endpoints_match=False)
    bus.outside = sender = OutsideSender()
    sender.writer = None
    durable = FakeRclpyPublisher('/faults')
    durable.qos_profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                                     reliability=ReliabilityPolicy.RELIABLE,
                                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    faults = IntraProcessPublisher(bus, durable)
    state = IntraProcessPublisher(bus, FakeRclpyPublisher('/state'))
    order: list[str] = []
    for pub in (faults, state):
        pub.publisher.publish = lambda d, p=pub.publisher: (order.append(p.topic_name), p.sent.append(d))
    state.publish(Float64(data=1.0))
    for v in (7.0, 8.0, 9.0):
        faults.publish(Float64(data=v))
    state.publish(Float64(data=2.0))
    assert durable.sent == [] and sender.pending == 4       # nothing inside the publish
    sender.close(flush=True)
    assert values(durable) == [7.0, 8.0, 9.0] and values(state.publisher) == [2.0]
    assert order == ['/faults', '/faults', '/faults', '/state']
    assert sender.figures()['overwritten'] == {'/state': 1}
