"""The intra-process bus (pmlsm_msgs_py.runtime.intra) without DDS: order, history depth, no
recursion, the time slice, and the switch to DDS when a reader outside the process matches."""
from __future__ import annotations

import time

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pmlsm_msgs_py.runtime import intra
from pmlsm_msgs_py.runtime.intra import IntraProcessBus, IntraProcessPublisher, reusable

KEEP_10 = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
KEEP_1 = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)


class FakeRclpyPublisher:
    """Stands in for rclpy's Publisher: counts DDS publishes, reports matched readers."""

    qos_profile = KEEP_10

    def __init__(self, topic: str, matched: int) -> None:
        self.topic_name = topic
        self.matched = matched
        self.sent: list = []

    def get_subscription_count(self) -> int:
        return self.matched

    def publish(self, msg) -> None:
        self.sent.append(msg)


@pytest.fixture(autouse=True)
def _counts_read_at_every_publish(monkeypatch, request):
    """The rules below are about which readers are matched when a message is published: a
    publish reads the count every time here (in a node it trusts a count for 10 ms, tested
    on its own below)."""
    if 'count_is_trusted' not in request.node.name:
        monkeypatch.setattr(IntraProcessPublisher, 'DDS_READERS_FRESH_NS', 0)


class CountingFake(FakeRclpyPublisher):
    def __init__(self, topic: str, matched: int) -> None:
        super().__init__(topic, matched)
        self.asked = 0

    def get_subscription_count(self) -> int:
        self.asked += 1
        return self.matched


def test_the_readers_count_is_trusted_for_its_window_then_read_again(monkeypatch):
    """rclpy's count costs about 2.5 us (it takes the publisher's handle): a publish reads it
    at most once per DDS_READERS_FRESH_NS; a reader that matched is written to from the first
    publish after that window, one that left is no longer written to after it."""
    now = [10**12]
    monkeypatch.setattr(intra.time, 'perf_counter_ns', lambda: now[0])
    window = IntraProcessPublisher.DDS_READERS_FRESH_NS
    assert window == 10_000_000
    bus = IntraProcessBus()
    local = []
    bus.add_subscription('/state', local.append, KEEP_10)
    dds = CountingFake('/state', matched=1)       # the local subscription's own reader
    pub = IntraProcessPublisher(bus, dds)
    bus.local_endpoints_match = True
    pub.publish('k0')
    assert dds.asked == 1
    dds.matched = 2                               # an outside reader matched ...
    now[0] += window - 1
    pub.publish('k1')                             # ... not seen yet: still in-process only
    assert dds.asked == 1 and dds.sent == []
    now[0] += 1
    pub.publish('k2')                             # the window passed: read again, through DDS
    assert dds.asked == 2 and dds.sent == ['k2']
    dds.matched = 1                               # it left
    now[0] += window
    pub.publish('k3')
    bus.drain(1.0)
    assert dds.asked == 3 and dds.sent == ['k2'] and local == ['k0', 'k1', 'k3']
    # the exact count stays exact (the start handshake reads it)
    dds.matched = 5
    assert pub.get_subscription_count() == 5 + 1 - 1
    assert dds.asked == 4


def test_messages_are_delivered_in_publish_order_across_topics():
    bus = IntraProcessBus()
    got = []
    bus.add_subscription('/a', lambda m: got.append(('a', m)), KEEP_10)
    bus.add_subscription('/b', lambda m: got.append(('b', m)), KEEP_10)
    a = IntraProcessPublisher(bus, FakeRclpyPublisher('/a', matched=1))
    b = IntraProcessPublisher(bus, FakeRclpyPublisher('/b', matched=1))
    a.publish(1)
    b.publish(2)
    a.publish(3)
    assert got == [] and bus.pending          # queued, never run inside publish()
    assert bus.drain(1.0) == 3
    assert got == [('a', 1), ('b', 2), ('a', 3)]
    assert not bus.pending
    assert a.publisher.sent == [] and b.publisher.sent == []   # nothing went through DDS


def test_a_callback_that_publishes_does_not_recurse():
    """A ping-pong of 10 000 messages (the sim and an axis in lockstep) runs flat."""
    bus = IntraProcessBus()
    ping = IntraProcessPublisher(bus, FakeRclpyPublisher('/ping', matched=1))
    pong = IntraProcessPublisher(bus, FakeRclpyPublisher('/pong', matched=1))
    seen = []

    def on_ping(k):
        pong.publish(k)

    def on_pong(k):
        seen.append(k)
        if k < 9999:
            ping.publish(k + 1)
    bus.add_subscription('/ping', on_ping, KEEP_10)
    bus.add_subscription('/pong', on_pong, KEEP_10)
    ping.publish(0)
    while bus.pending:
        bus.drain(10.0)
    assert seen == list(range(10000))


def test_keep_last_depth_is_honoured_like_a_dds_reader():
    """A depth-1 reader that has not run yet sees only the newest message; depth 10 keeps 10."""
    bus = IntraProcessBus()
    newest, ten, everything = [], [], []
    bus.add_subscription('/s', newest.append, KEEP_1)
    bus.add_subscription('/s', ten.append, KEEP_10)
    bus.add_subscription('/s', everything.append, KEEP_ALL)
    pub = IntraProcessPublisher(bus, FakeRclpyPublisher('/s', matched=3))
    for k in range(25):
        pub.publish(k)
    bus.drain(1.0)
    assert newest == [24]
    assert ten == list(range(15, 25))
    assert everything == list(range(25))
    assert bus.counts()['dropped'] == {'/s': 24 + 15}


def test_drain_stops_after_its_time_slice_and_keeps_the_rest():
    bus = IntraProcessBus()
    pub = IntraProcessPublisher(bus, FakeRclpyPublisher('/slow', matched=1))
    bus.add_subscription('/slow', lambda m: time.sleep(0.001), KEEP_ALL)
    for k in range(200):
        pub.publish(k)
    ran = bus.drain(0.02)
    assert 16 <= ran < 200          # checks the clock every 16 callbacks
    assert bus.pending
    assert bus.drain(10.0) == 200 - ran


def test_an_outside_reader_sends_every_message_through_dds_instead():
    """One reader more than the local subscriptions is someone in another process (a
    recorder): then DDS carries the message to everyone, and the local path carries nothing,
    so no subscriber gets it twice."""
    bus = IntraProcessBus()
    local = []
    bus.add_subscription('/state', local.append, KEEP_10)
    dds = FakeRclpyPublisher('/state', matched=1)
    pub = IntraProcessPublisher(bus, dds)
    pub.publish('k0')
    dds.matched = 2                       # a recorder matched
    pub.publish('k1')
    dds.matched = 1                       # and left
    pub.publish('k2')
    bus.drain(1.0)
    assert local == ['k0', 'k2']
    assert dds.sent == ['k1']
    assert bus.counts()['local_messages'] == 2 and bus.counts()['dds_messages'] == 1


def test_subscriptions_added_after_the_publisher_are_reached():
    bus = IntraProcessBus()
    pub = IntraProcessPublisher(bus, FakeRclpyPublisher('/late', matched=1))
    got = []
    bus.add_subscription('/late', got.append, KEEP_10)
    pub.publish(7)
    bus.drain(1.0)
    assert got == [7]


def test_a_message_is_reusable_only_without_local_subscribers():
    bus = IntraProcessBus()
    msg = object()
    alone = IntraProcessPublisher(bus, FakeRclpyPublisher('/nobody', matched=0))
    assert reusable(alone, msg) is msg
    bus.add_subscription('/x', lambda m: None, KEEP_10)
    shared = IntraProcessPublisher(bus, FakeRclpyPublisher('/x', matched=1))
    assert reusable(shared, msg) is None          # a local subscriber may still hold it
    assert reusable(FakeRclpyPublisher('/plain', matched=3), msg) is msg   # plain rclpy copies


def test_a_callback_that_raises_leaves_the_rest_queued():
    bus = IntraProcessBus()
    got = []

    def boom(m):
        raise RuntimeError(f'bad message {m}')
    bus.add_subscription('/e', boom, KEEP_10)
    bus.add_subscription('/f', got.append, KEEP_10)
    IntraProcessPublisher(bus, FakeRclpyPublisher('/e', matched=1)).publish(1)
    IntraProcessPublisher(bus, FakeRclpyPublisher('/f', matched=1)).publish(2)
    with pytest.raises(RuntimeError, match='bad message 1'):
        bus.drain(1.0)
    assert bus.drain(1.0) == 1 and got == [2]


DURABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class FakeDurablePublisher(FakeRclpyPublisher):
    qos_profile = DURABLE


def test_a_durable_topic_takes_both_paths_and_each_subscriber_sees_a_report_once():
    """Fault reports: in-process at once and through DDS (its history serves late joiners in
    other processes); the local subscription drops the DDS echo of what it already had, but
    takes a report from another process (not had in-process) and a repeated equal report."""
    bus = IntraProcessBus()
    got = []
    sub = bus.add_subscription('/faults', got.append, DURABLE)
    dds = FakeDurablePublisher('/faults', matched=1)
    pub = IntraProcessPublisher(bus, dds)
    pub.publish({'source': 'axis2', 'level': 2})
    assert dds.sent == [{'source': 'axis2', 'level': 2}]       # the history is written at once
    bus.drain(1.0)
    assert got == [{'source': 'axis2', 'level': 2}]
    sub.from_dds({'source': 'axis2', 'level': 2})              # its DDS echo: dropped
    sub.from_dds({'source': 'sim', 'level': 2})                # another process's report: taken
    assert got == [{'source': 'axis2', 'level': 2}, {'source': 'sim', 'level': 2}]
    sub.from_dds({'source': 'axis2', 'level': 2})              # the same again, no echo due: taken
    assert len(got) == 3 and sub.echoes_dropped == 1


def test_last_decoded_checks_each_message_object_once():
    """The composed graph's five drive-state subscribers share one message object: it is
    checked once; another object (from DDS) is checked again, and a refused one is not kept."""
    import numpy as np
    from pmlsm_msgs_py.contract.views import ContractError, DriveState, LastDecoded

    calls = []

    def counting(msg):
        calls.append(msg)
        return DriveState.from_msg(msg)
    decode = LastDecoded(counting)
    msg = DriveState(1_000_000, ['axis1', 'axis2'], np.array([0.01, 0.02]), np.zeros(2), np.array([5.0, 6.0])).to_msg()
    first = decode(msg)
    assert decode(msg) is first and len(calls) == 1
    copy = DriveState.from_msg(msg).to_msg()
    assert decode(copy) is not first and len(calls) == 2
    bad = DriveState(2_000_000, ['axis1', 'axis2'], np.array([np.nan, 0.0]), np.zeros(2), np.zeros(2)).to_msg()
    for _ in range(2):
        with pytest.raises(ContractError, match='position: non-finite'):
            decode(bad)
    assert len(calls) == 4                 # checked each time, never kept


def test_a_volatile_local_reader_of_a_durable_publisher_drops_the_echo_too():
    """Echoes are kept for every local subscription of a durable publisher, whatever the
    subscription's own durability (DDS matches a volatile reader to a durable writer)."""
    bus = IntraProcessBus()
    got = []
    sub = bus.add_subscription('/faults', got.append, KEEP_10)          # volatile
    IntraProcessPublisher(bus, FakeDurablePublisher('/faults', matched=1)).publish('report')
    bus.drain(1.0)
    sub.from_dds('report')
    assert got == ['report'] and sub.echoes_dropped == 1


def test_a_volatile_topic_nobody_reads_is_not_written_to_dds_but_a_durable_one_is():
    """No local subscriber and no matched reader: a volatile DDS write would reach nobody (a
    reader that matches later gets only later samples), so it is skipped, and it is counted
    as published (the in-process recorder has it). A durable topic keeps its history for late
    joiners: written. Once a reader matches, the volatile topic goes out again."""
    bus = IntraProcessBus()
    status = FakeRclpyPublisher('/status', matched=0)
    pub = IntraProcessPublisher(bus, status)
    pub.publish('s0')
    status.matched = 1                      # ros2 topic echo, say
    pub.publish('s1')
    assert status.sent == ['s1'] and pub.published == 2

    class Durable(FakeRclpyPublisher):
        qos_profile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
    faults = Durable('/faults', matched=0)
    IntraProcessPublisher(bus, faults).publish('f0')
    assert faults.sent == ['f0']


# -- a process whose DDS readers do not match its own writers (the composed profile) ---------

def test_with_local_endpoints_ignored_an_outside_reader_gets_dds_copies_and_locals_stay_in_process():
    """Under the composed profile a local subscription's DDS reader never sees this
    process's writers: the local path carries every message, and DDS carries a copy only
    while someone outside reads (then the matched count is that reader alone)."""
    bus = IntraProcessBus(local_endpoints_match=False)
    local = []
    bus.add_subscription('/state', local.append, KEEP_10)
    dds = FakeRclpyPublisher('/state', matched=0)
    pub = IntraProcessPublisher(bus, dds)
    pub.publish('k0')
    dds.matched = 1                       # ros2 topic echo matched
    pub.publish('k1')
    assert pub.get_subscription_count() == 2          # the local subscription and the echo
    dds.matched = 0                       # and left
    pub.publish('k2')
    bus.drain(1.0)
    assert local == ['k0', 'k1', 'k2']
    assert dds.sent == ['k1']
    assert bus.counts()['local_messages'] == 3 and bus.counts()['dds_messages'] == 1


def test_with_local_endpoints_ignored_a_view_goes_in_process_and_its_message_is_built_once():
    """A view reaches the local subscription as itself; an outside reader and the tap share
    one built message; with nobody outside nothing is built unless the tap keeps it."""
    bus = IntraProcessBus(local_endpoints_match=False)
    tapped = []

    class Tap:
        def tap(self, _publisher, _topic):
            return lambda make: tapped.append(make())
    bus.recorder = Tap()
    local = []
    bus.add_subscription('/state', local.append, KEEP_10)
    dds = FakeRclpyPublisher('/state', matched=0)
    pub = IntraProcessPublisher(bus, dds)
    builds = []

    def build(k):
        def make():
            builds.append(k)
            return f'msg{k}'
        return make
    pub.publish_view('view0', build(0))
    dds.matched = 1
    pub.publish_view('view1', build(1))
    bus.drain(1.0)
    assert local == ['view0', 'view1']
    assert dds.sent == ['msg1'] and tapped == ['msg0', 'msg1']
    assert builds == [0, 1]               # one build per message, shared by the tap and DDS


def test_with_local_endpoints_ignored_a_durable_topic_keeps_no_echoes():
    """No DDS echo can come back to a local reader: a report is delivered in-process once
    and written to DDS for late joiners elsewhere, and nothing waits for an echo."""
    bus = IntraProcessBus(local_endpoints_match=False)
    got = []
    sub = bus.add_subscription('/faults', got.append, DURABLE)
    dds = FakeDurablePublisher('/faults', matched=0)
    IntraProcessPublisher(bus, dds).publish('report')
    bus.drain(1.0)
    assert got == ['report'] and dds.sent == ['report'] and not sub.echoes
    sub.from_dds('report')                # the same report from another process: taken
    assert got == ['report', 'report']


# -- writers outside the process -----------------------------------------------------------

@pytest.mark.parametrize('match, closed, shared, refused', [
    (False, True, (), True),            # the composed process under its profile, the whole graph in it
    (False, True, ('/a',), False),      # /a is written outside too (the faults, with --without)
    (False, False, (), False),          # not closed (--trust-outside-writers, or a bus of a test)
    (True, True, (), False),            # local readers match local writers: own messages come through DDS
])
def test_a_dds_message_of_a_topic_written_here_is_refused_where_the_graph_is_closed(match, closed, shared, refused):
    bus = IntraProcessBus(local_endpoints_match=match)
    got = []
    sub = bus.add_subscription('/a', got.append, KEEP_10)
    other = bus.add_subscription('/b', got.append, KEEP_10)   # nobody here writes /b
    IntraProcessPublisher(bus, FakeRclpyPublisher('/a', matched=0), '/sim')
    if closed:
        bus.close_to_outside_writers(shared)
    assert bus.local_writers('/a') == {'/sim'} and bus.local_writers('/b') == set()
    sub.from_dds('hijack')           # what the subscription's DDS reader hands over
    other.from_dds('from a bridge')
    assert got == (['from a bridge'] if refused else ['hijack', 'from a bridge'])
    assert sub.refused_outside == (1 if refused else 0) and sub.from_dds_taken == (0 if refused else 1)
    assert other.refused_outside == 0 and other.from_dds_taken == 1


def test_a_local_writer_is_told_from_a_namesake_elsewhere_by_its_participant():
    bus = IntraProcessBus(local_endpoints_match=False)
    IntraProcessPublisher(bus, FakeRclpyPublisher('/a', matched=0), '/sim')
    own, other = bytes(range(12)), bytes(range(1, 13))
    bus.participant_prefix = own
    assert bus.is_local(own + b'\x00\x00\x01\x03', '/sim', '/a')
    assert not bus.is_local(other + b'\x00\x00\x01\x03', '/sim', '/a')      # another run's /sim
    bus.participant_prefix = b''                                              # unknown: by name
    assert bus.is_local(other + b'\x00\x00\x01\x03', '/sim', '/a') and not bus.is_local(own, '/x', '/a')


def test_an_outside_reader_of_a_view_gets_its_cdr_without_the_message_being_built():
    """publish_view to a reader outside the process: the bytes rclpy publishes as they are
    (publish_raw) are the view's CDR, which reads back as the message ``to_msg`` builds; the
    builder is not called, and the local subscription gets the view itself."""
    import numpy as np
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from pmlsm_msgs_py.contract.views import DriveState
    bus = IntraProcessBus(local_endpoints_match=False)
    local = []
    bus.add_subscription('/state', local.append, KEEP_10)
    dds = FakeRclpyPublisher('/state', matched=1)
    dds.msg_type = JointState
    pub = IntraProcessPublisher(bus, dds)
    view = DriveState(7_000_000, ['axis1', 'axis2'], np.array([0.1, -0.0]), np.array([1.5, 2.5]),
                      np.array([-3.0, 1e-9]), 'r1')
    built = []
    pub.publish_view(view, lambda: built.append(1) or view.to_msg())
    bus.drain(1.0)
    assert local == [view] and built == []
    assert len(dds.sent) == 1 and isinstance(dds.sent[0], bytes)
    assert deserialize_message(dds.sent[0], JointState) == view.to_msg()


def test_a_view_on_a_topic_of_another_type_is_built_not_encoded_as_its_own():
    """The CDR path only where the view's WIRE_TYPE is the publisher's type: a DriveState on a
    Vector3Stamped publisher goes out as what its builder makes (here a marker), to DDS and
    to the tap, so no reader gets well-formed bytes of the wrong type."""
    import numpy as np
    from geometry_msgs.msg import Vector3Stamped

    from pmlsm_msgs_py.contract.views import DriveState
    bus = IntraProcessBus(local_endpoints_match=False)
    tapped = []

    class Tap:
        def tap(self, _publisher, _topic):
            return lambda msg: tapped.append(msg() if callable(msg) else msg)
    bus.recorder = Tap()
    bus.add_subscription('/odd', lambda _m: None, KEEP_10)
    dds = FakeRclpyPublisher('/odd', matched=1)
    dds.msg_type = Vector3Stamped
    pub = IntraProcessPublisher(bus, dds)
    view = DriveState(0, ['axis1'], np.zeros(1), np.zeros(1), np.zeros(1), 'r1')
    pub.publish_view(view, lambda: 'built')
    assert dds.sent == ['built'] and tapped == ['built']
