"""Intra-process delivery for nodes composed into one process (rclpy has none of its own).

rclcpp hands a message from a publisher to the subscriptions of the same process without
DDS (its "intra-process communication"); rclpy always goes through the middleware:
serialise, write, wake a reader, take, deserialise, build a Python message, per subscriber.
In the composed graph that is most of a sample's cost (`README`, "Speed"). This module does
for rclpy what rclcpp does, for the topics the nodes choose (the 1 kHz control topics):

* Every subscription still has its DDS reader, so publishers in other processes (a bridge,
  a test probe, a node started with ``--without``) reach it as before.
* A publisher whose topic has subscriptions in this process delivers to them directly, and
  through DDS as well where a reader outside the process takes the topic (a recorder,
  ``ros2 topic echo``). That needs the process's DDS readers not to match its own DDS
  writers, which the composed process asks of Fast DDS (:data:`PROFILE`,
  ``fastdds.ignore_local_endpoints``): then no local subscriber sees a message twice, and
  an outside reader costs the graph only the DDS write of what it reads.
* Where the local readers do match the local writers (the user gave Fast DDS a profiles
  file of their own, or a test built its nodes in a process whose profile was fixed
  before), :func:`enable` finds it out, and a topic goes either way but never both: in
  process while nobody outside subscribes, all through DDS once an outside reader matches.
  When such a topic switches back to in-process (its last outside reader left), a DDS
  message not yet taken can arrive after a newer in-process one; the real-time nodes refuse
  it as stale (lockstep has one message per topic in flight, so it cannot happen there).
* Delivery is queued, first in first out over all topics, and runs from the spin loop
  (:meth:`IntraProcessBus.drain`), never inside ``publish``: a callback that publishes
  (the axis answering a state, the sim stepping on the last command) does not recurse.
* Each subscription keeps its QoS history depth: a keep-last-1 reader (the axes' real-time
  readers) that has not run yet sees only the newest message, like its DDS reader would.
* A durable publisher (``TRANSIENT_LOCAL``: the fault reports, which a node starting late
  must still get) sends both ways: in-process at once, and through DDS, which keeps the
  history for late joiners in other processes. Where local readers match local writers,
  every local subscription drops the DDS echo of a message it already had in-process (the
  equal message it is waiting for), so it still sees each report once.
* A message handed to :meth:`IntraProcessPublisher.publish` on the local path is shared by
  every local subscriber and must not be changed afterwards; publishers that reuse a
  pre-allocated message ask :func:`reusable` whether they may.
* The control topics are published as views (:meth:`IntraProcessPublisher.publish_view`):
  on the local path the subscribers get the view record itself, and no rclpy message is
  built or read (building and reading them was most of a sample's cost); a message is built
  only where a DDS reader, the recorder's or the viewer's tap takes it. A view's arrays are
  the publisher's to give away: it does not change them afterwards.

* In real time (:class:`OutsideSender`, set as ``bus.outside`` for the real-time loop) a
  message of a volatile topic for readers outside the process is not written to DDS inside
  ``publish``: the publish keeps the newest one per topic, and a writer thread of the
  sender's writes them with the interpreter lock released, so such a write that blocks
  cannot stop the control thread (an outside reader may get fewer messages than the graph
  sends: each overwritten one is counted). A durable topic's messages are all written, in
  order, by the same thread.

* Where the whole graph runs in this process (:meth:`IntraProcessBus.close_to_outside_writers`)
  and local readers do not match local writers, a message of a topic this process writes
  that comes through DDS is another process's: refused before the callback sees it (it
  can occupy no reader slot and move nothing) and counted per subscription
  (:func:`refused_from_outside`), however briefly its writer lived. rclpy (Jazzy) gives a
  callback no publisher gid to judge a message by (ros2/rclpy#1465); in this process the
  path a message took is the writer's identity. Topics that nodes outside write too (the
  fault reports, with ``--separate``) are named as shared; where the run has a key their DDS
  messages are judged by their writer's gid (:mod:`pmlsm_msgs_py.runtime.writers`).

Nothing here imports the control code; the nodes opt in through :func:`create_publisher`
and :func:`create_subscription`, which fall back to plain rclpy when no bus is enabled for
the node's context (one process per node), or to a
:class:`~pmlsm_msgs_py.runtime.writers.CheckedSubscription` where the node has joined a keyed run.
"""
from __future__ import annotations

import os
import time
import weakref
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile

from pmlsm_msgs_py.contract.cdr import UnsupportedType, encoder_of
from pmlsm_msgs_py.core import dds_profiles
from pmlsm_msgs_py.runtime import writers
from pmlsm_msgs_py.runtime.outside_sender import OutsideSender
from pmlsm_msgs_py.runtime.writers import GUID_PREFIX_BYTES

__all__ = ['PROFILE', 'CountingPublisher', 'IntraProcessBus', 'IntraProcessPublisher',
           'LocalSubscription', 'bus_for', 'create_publisher', 'create_subscription',
           'disable', 'enable', 'local_endpoints_match', 'published', 'refused_from_outside', 'reusable',
           'use_composed_profile']

#: Fast DDS profile of a composed process: its readers do not match its own writers.
PROFILE = dds_profiles.COMPOSED

_BUSES: 'weakref.WeakKeyDictionary[object, IntraProcessBus]' = weakref.WeakKeyDictionary()   # context -> bus
# What create_publisher / create_subscription made for each node (published(), refused_from_outside()).
_NODE_PUBLISHERS: 'weakref.WeakKeyDictionary[Node, list]' = weakref.WeakKeyDictionary()
_NODE_SUBSCRIPTIONS: 'weakref.WeakKeyDictionary[Node, list[LocalSubscription]]' = weakref.WeakKeyDictionary()


class LocalSubscription:
    """One subscription's in-process queue (its QoS history depth; None: keep all)."""

    __slots__ = ('topic', 'callback', 'queue', 'delivered', 'dropped', 'echoes', 'echoes_dropped', 'from_dds_taken',
                 'urgent', 'refuses_outside', 'refused_outside')

    ECHOES_KEPT = 100             # DDS echoes a durable topic's subscription waits for, at most

    def __init__(self, topic: str, callback: Callable[[Any], None], depth: int | None, urgent: bool = False) -> None:
        self.topic = topic
        self.urgent = urgent      # delivered before everything else queued (the drives' commands in real time)
        self.callback = callback
        self.queue: deque = deque(maxlen=depth)
        self.delivered = 0
        self.dropped = 0          # overwritten before the callback ran (keep-last history full)
        self.echoes: deque = deque(maxlen=self.ECHOES_KEPT)   # durable topics: had in-process, due from DDS
        self.echoes_dropped = 0
        self.from_dds_taken = 0   # messages from DDS passed to the callback (other processes' publishers)
        # Whether a DDS message of this topic is now another process's (set by the bus).
        self.refuses_outside: Callable[[str], bool] | None = None
        self.refused_outside = 0  # DDS messages refused so (IntraProcessBus.close_to_outside_writers)

    @classmethod
    def for_qos(cls, topic: str, callback: Callable[[Any], None], qos: QoSProfile,
                urgent: bool = False) -> 'LocalSubscription':
        return cls(topic, callback, None if qos.history == HistoryPolicy.KEEP_ALL else max(int(qos.depth), 1), urgent)

    def from_dds(self, msg: Any) -> None:
        """The DDS reader's callback: run the callback unless ``msg`` is the echo of a
        message this subscription already had in-process (only durable publishers send
        both ways; otherwise ``echoes`` stays empty and this is a plain call), and refuse it
        where every writer of its topic is in this process (the module docstring)."""
        if self.refuses_outside is not None and self.refuses_outside(self.topic):
            self.refused_outside += 1
            return
        if self.echoes:
            for i, echo in enumerate(self.echoes):
                if echo == msg:
                    del self.echoes[i]
                    self.echoes_dropped += 1
                    return
        self.from_dds_taken += 1
        self.callback(msg)


class IntraProcessBus:
    """The in-process message queue of one rclpy context (see the module docstring)."""

    def __init__(self, local_endpoints_match: bool = True) -> None:
        #: Whether this process's DDS readers match its own DDS writers (module docstring).
        self.local_endpoints_match = local_endpoints_match
        self._subscriptions: dict[str, list[LocalSubscription]] = {}
        self._ready: deque[LocalSubscription] = deque()   # one entry per queued message, in order
        self._urgent: deque[LocalSubscription] = deque()  # the same for urgent subscriptions, run first
        self.local_messages = 0     # messages handed over in-process
        self.dds_messages = 0       # messages of bus topics that went through DDS (an outside reader)
        self.recorder = None        # an in-process recorder (recording.tap.ProcessRecorder): taps every publisher
        self._written: dict[str, set[str]] = {}   # topic -> the nodes (full names) that write it here
        #: The GUID prefix of this process's participant (every local endpoint's gid starts
        #: with it; b'' where unknown): what tells a local writer from a namesake elsewhere.
        self.participant_prefix = b''
        self._closed = False                   # close_to_outside_writers was called
        self._shared: frozenset[str] = frozenset()
        #: Where messages for outside readers wait for the samples' slack (real time), or None:
        #: written inside the publish.
        self.outside: OutsideSender | None = None

    # -- wiring ----------------------------------------------------------------------------

    def add_subscription(self, topic: str, callback: Callable[[Any], None], qos: QoSProfile) -> LocalSubscription:
        """A local subscription of ``topic`` (resolved name) with ``qos``'s history depth."""
        return self.register(LocalSubscription.for_qos(topic, callback, qos))

    def register(self, sub: LocalSubscription) -> LocalSubscription:
        self._subscriptions.setdefault(sub.topic, []).append(sub)
        sub.refuses_outside = self.refuses_outside
        return sub

    def register_writer(self, topic: str, node_name: str) -> None:
        """A publisher of ``topic`` (resolved name) in this process, of the node ``node_name``
        (its full name)."""
        self._written.setdefault(topic, set()).add(node_name)

    def local_writers(self, topic: str) -> set[str]:
        """The full names of this process's nodes that write ``topic``."""
        return set(self._written.get(topic, ()))

    def is_local(self, gid: bytes, node_name: str, topic: str) -> bool:
        """Whether the writer of ``topic`` with endpoint ``gid`` (of the node ``node_name``, its
        full name) is one of this process's: by its participant where that is known, by its
        node's name otherwise."""
        if self.participant_prefix:
            return bytes(gid)[:len(self.participant_prefix)] == self.participant_prefix
        return node_name in self._written.get(topic, ())

    def close_to_outside_writers(self, shared: Iterable[str] = ()) -> None:
        """Every node of the graph that writes a topic this process writes runs in this
        process, but for the topics in ``shared`` (written by nodes outside too): from now on
        a DDS message of such a topic is refused (module docstring). Without effect where
        local readers match local writers: there a message of this process's own can come
        through DDS."""
        self._closed, self._shared = True, frozenset(shared)

    def shares(self, topic: str) -> bool:
        """Whether ``topic`` is one that nodes outside this process write too, where the graph
        is otherwise closed to outside writers (:meth:`close_to_outside_writers`)."""
        return self._closed and topic in self._shared

    def refuses_outside(self, topic: str) -> bool:
        """Whether a message of ``topic`` that came through DDS is refused."""
        return self._closed and not self.local_endpoints_match and topic in self._written and \
            topic not in self._shared

    def subscriptions(self, topic: str) -> list[LocalSubscription]:
        """The live list of ``topic``'s local subscriptions (later ones join it)."""
        return self._subscriptions.setdefault(topic, [])

    # -- delivery --------------------------------------------------------------------------

    def deliver(self, subscriptions: list[LocalSubscription], msg: Any, echoed: bool = False) -> None:
        """Queue ``msg`` for every subscription in ``subscriptions`` (run later by drain());
        ``echoed``: it also goes through DDS, whose copy the subscriptions are to drop."""
        for sub in subscriptions:
            if echoed:
                sub.echoes.append(msg)
            if len(sub.queue) == sub.queue.maxlen:
                sub.dropped += 1          # deque(maxlen) drops the oldest; its ready entry finds it gone
            sub.queue.append(msg)
            (self._urgent if sub.urgent else self._ready).append(sub)
        self.local_messages += 1

    @property
    def pending(self) -> bool:
        return bool(self._ready or self._urgent)

    def drain(self, max_s: float) -> int:
        """Run queued callbacks in order until the queue is empty or ``max_s`` of wall time
        has passed (callbacks may queue more); return how many ran. Urgent subscriptions'
        messages go first: in real time a drive's command is taken the moment its axis has
        sent it, before the identifier and the coordinator take the state it answers."""
        ready, urgent = self._ready, self._urgent
        deadline = time.perf_counter() + max_s
        ran = 0
        while urgent or ready:
            sub = urgent.popleft() if urgent else ready.popleft()
            if not sub.queue:
                continue                  # its message was overwritten by a newer one (depth reached)
            msg = sub.queue.popleft()
            sub.delivered += 1
            sub.callback(msg)
            ran += 1
            if not ran & 15 and time.perf_counter() > deadline:
                break
        return ran

    def counts(self) -> dict[str, object]:
        counts: dict[str, object] = {
            'local_messages': self.local_messages, 'dds_messages': self.dds_messages,
            'dropped': {t: sum(s.dropped for s in subs) for t, subs in self._subscriptions.items()
                        if any(s.dropped for s in subs)}}
        if self.outside is not None:
            counts['outside'] = self.outside.figures()
        return counts


class IntraProcessPublisher:
    """An rclpy publisher that hands messages to this process's subscriptions directly while
    no reader outside the process is matched (every other attribute is the rclpy publisher's)."""

    #: How long a publish trusts the matched DDS readers' count it read last, ns.
    DDS_READERS_FRESH_NS = 10_000_000

    def __init__(self, bus: IntraProcessBus, publisher, node_name: str = '') -> None:
        self.publisher = publisher
        self.bus = bus
        self.topic = publisher.topic_name
        self._local = bus.subscriptions(self.topic)    # the bus's own list: later subscriptions join it
        self.durable = publisher.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self.published = 0                              # messages published, whatever the path
        self._handed_over = False                       # a message of its own went to an OutsideSender
        # The DDS readers matched, as a publish asks for them: read again when older than
        # DDS_READERS_FRESH_NS (rclpy's count takes the publisher's handle, about 2.5 us here,
        # and seven publishes of a 3-axis sample asked it every sample). A reader that
        # matches later gets the topic from at most that much later on; the matching is
        # itself asynchronous, and the start handshake reads the exact count.
        self._dds_readers = 0
        self._dds_readers_at = -self.DDS_READERS_FRESH_NS
        bus.register_writer(self.topic, node_name)
        # The in-process recorder's (or viewer's) tap of this topic, made at start-up, not at
        # the first publish (run_nodes sets bus.recorder before the first node is built).
        self._tap: Callable[[Any], None] | None = None
        if bus.recorder is not None:
            self._tap = bus.recorder.tap(publisher, self.topic)
        # A view's CDR for readers outside the process (publish_view), made here, not at a publish.
        self._encode: Callable[[tuple], bytes] | None = None
        msg_type = getattr(publisher, 'msg_type', None)
        if msg_type is not None:
            try:
                self._encode = encoder_of(msg_type)
            except UnsupportedType:
                pass

    def _own_dds_readers(self) -> int:
        # Where local readers match local writers, each local subscription's DDS reader is
        # matched to this writer as well.
        return len(self._local) if self.bus.local_endpoints_match else 0

    def _outside_readers(self) -> bool:
        return self._dds_reader_count() > self._own_dds_readers()

    def _dds_reader_count(self) -> int:
        """The DDS readers matched to this writer, read at most DDS_READERS_FRESH_NS ago."""
        now = time.perf_counter_ns()
        if now - self._dds_readers_at >= self.DDS_READERS_FRESH_NS:
            self._dds_readers, self._dds_readers_at = self.publisher.get_subscription_count(), now
        return self._dds_readers

    def publish(self, msg: Any) -> None:
        self.published += 1
        if self._tap is not None:
            self._tap(msg)
        if not self.bus.local_endpoints_match:
            if self._local:
                self.bus.deliver(self._local, msg)
            if self.durable or self._dds_reader_count():
                self._to_outside(None, msg)
        elif self._local and self.durable:
            self.bus.deliver(self._local, msg, echoed=True)
            self.publisher.publish(msg)           # the history for late joiners elsewhere
        elif self._local and not self._outside_readers():
            self.bus.deliver(self._local, msg)
        elif not self._local and not self.durable and not self._dds_reader_count():
            return                                # a volatile topic nobody reads (the recorder has it)
        else:
            if self._local:
                self.bus.dds_messages += 1
            self.publisher.publish(msg)

    def publish_view(self, view: Any, build: Callable[[], Any]) -> None:
        """Publish ``view`` (a :mod:`pmlsm_msgs_py.contract.views` record): to this process's
        subscriptions as the view itself, so no rclpy message is read on the way; to readers
        outside the process (and on a durable topic) the message ``build()`` makes. Where
        local readers match local writers, a topic with an outside reader goes all through
        :meth:`publish` instead. A tap (the recorder's, the viewer's) gets the view itself
        where it has a ``wire_snapshot`` (what the bag needs, without the message), else
        ``build``, which it calls only for a message it keeps (the viewer keeps one per
        10 ms); the message is built once however many take it. Readers outside the process
        get the view's CDR, encoded from its wire snapshot (rclpy publishes bytes as they
        are): for a 3-axis graph's state, command, setpoint and estimates, building the rclpy
        message and serialising it cost 22 / 14 / 22 / 35 us against 6 / 3 / 9 / 31 us for the
        snapshot and its encoding (2026-12-23, 5000 calls each). The subscribers' views read either
        the same way (``from_msg`` takes both, with the same checks)."""
        if not self._local or self.durable or (self.bus.local_endpoints_match and self._outside_readers()):
            self.publish(build())
            return
        self.published += 1
        outside = not self.bus.local_endpoints_match and self._dds_reader_count() > 0
        if self._tap is None and not outside:
            self.bus.deliver(self._local, view)       # the usual sample: nothing built, nothing allocated
            return
        wire = getattr(view, 'wire_snapshot', None)
        if wire is not None and getattr(type(view), 'WIRE_TYPE', None) is getattr(self.publisher, 'msg_type', None):
            if self._tap is not None:
                self._tap(view)
            self.bus.deliver(self._local, view)
            if outside:
                if self._encode is not None:
                    self._to_outside(self._encode, wire())
                else:
                    self._to_outside(None, build())
            return
        built: list[Any] = []

        def make() -> Any:
            if not built:
                built.append(build())
            return built[0]
        if self._tap is not None:
            self._tap(make)
        self.bus.deliver(self._local, view)
        if outside:
            self._to_outside(None, make())

    def _to_outside(self, encode: Callable[[Any], Any] | None, value: Any) -> None:
        """Write ``encode(value)`` (``value`` where ``encode`` is None) to DDS for readers
        outside the process: at once, or by the writer thread of the bus's
        :class:`OutsideSender` (real time: the newest message per volatile topic, every
        message of a durable one, in order)."""
        if self._local:
            self.bus.dds_messages += 1
        sender = self.bus.outside
        if sender is None:
            self.publisher.publish(value if encode is None else encode(value))
            return
        self._handed_over |= encode is None
        (sender.put_in_order if self.durable else sender.put)(self.publisher, self.topic, encode, value)

    def reusable(self, msg: Any) -> Any | None:
        """``msg`` if the caller may fill and publish it again (no local subscriber can still
        hold it, nor the writer thread of an :class:`OutsideSender`; the in-process recorder
        copies its values at publish), else None (build a new message)."""
        return None if self._local or self._handed_over else msg

    def get_subscription_count(self) -> int:
        """Matched readers: outside the process, in it, and the in-process recorder counted as
        one (a node that publishes only while someone listens, like the coordinator's status,
        publishes for it)."""
        return (self.publisher.get_subscription_count() + len(self._local) - self._own_dds_readers()
                + (1 if self._tap is not None else 0))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.publisher, name)


class CountingPublisher:
    """A plain rclpy publisher that counts what it publishes (one process per node)."""

    def __init__(self, publisher) -> None:
        self.publisher = publisher
        self.published = 0

    def publish(self, msg: Any) -> None:
        self.published += 1
        self.publisher.publish(msg)

    def publish_view(self, view: Any, build: Callable[[], Any]) -> None:
        self.publish(build())

    def __getattr__(self, name: str) -> Any:
        return getattr(self.publisher, name)


def published(node: Node) -> dict[str, int]:
    """Messages ``node`` published per topic through :func:`create_publisher` (what the
    launcher compares with a recording)."""
    out: dict[str, int] = {}
    for pub in _NODE_PUBLISHERS.get(node, ()):
        out[pub.topic_name] = out.get(pub.topic_name, 0) + pub.published
    return out


def refused_from_outside(node: Node) -> dict[str, int]:
    """Messages refused per topic on ``node``'s subscriptions because they came from another
    process where every writer of their topic is in this one
    (:meth:`IntraProcessBus.close_to_outside_writers`), or from a writer that is not the
    run's (one process per node: :mod:`pmlsm_msgs_py.runtime.writers`); empty if none."""
    out = writers.refused(node)
    for sub in _NODE_SUBSCRIPTIONS.get(node, ()):
        if sub.refused_outside:
            out[sub.topic] = out.get(sub.topic, 0) + sub.refused_outside
    return out


def reusable(publisher, msg: Any) -> Any | None:
    """``msg`` if it may be filled and published again through ``publisher`` (plain rclpy
    copies at publish), else None: build a new message."""
    return publisher.reusable(msg) if isinstance(publisher, IntraProcessPublisher) else msg


def use_composed_profile() -> bool:
    """Give this process's Fast DDS :data:`PROFILE` (the process's readers do not match its
    own writers) on top of the graph's (:func:`pmlsm_msgs_py.core.dds_profiles.use`), unless the
    user gives it a profiles file of their own; call it before ``rclpy.init``. Whether it
    holds, :func:`enable` finds out (Fast DDS reads the file once per process)."""
    return dds_profiles.use(PROFILE)


def _probe(context) -> tuple[bool, bytes]:
    """Whether a DDS reader of ``context`` matches a DDS writer of the same context (the
    Fast DDS default; not under :data:`PROFILE`), and the GUID prefix (the first 12 bytes
    of an endpoint gid) of the context's participant, which every endpoint of its nodes
    shares. Found out with a throw-away node, writer and reader on a hidden topic of this
    process: a participant matches and knows its own endpoints the moment they are created."""
    from std_msgs.msg import Empty       # deferred: only a process that enables a bus needs it
    probe = Node(f'_pmlsm_intra_probe_{os.getpid()}', context=context, start_parameter_services=False,
                  enable_rosout=False)
    try:
        topic = f'/_pmlsm/intra_probe_{os.getpid()}'
        publisher = probe.create_publisher(Empty, topic, 1)
        probe.create_subscription(Empty, topic, lambda _msg: None, 1)
        own = [bytes(i.endpoint_gid)[:GUID_PREFIX_BYTES] for i in probe.get_publishers_info_by_topic(topic)]
        return publisher.get_subscription_count() > 0, own[0] if len(own) == 1 else b''
    finally:
        probe.destroy_node()


def local_endpoints_match(context) -> bool:
    """Whether a DDS reader of ``context`` matches a DDS writer of the same context (:func:`_probe`)."""
    return _probe(context)[0]


def enable(context) -> IntraProcessBus:
    """Turn on intra-process delivery for the nodes of ``context`` created after this call."""
    bus = _BUSES.get(context)
    if bus is None:
        match, prefix = _probe(context)
        bus = _BUSES[context] = IntraProcessBus(match)
        bus.participant_prefix = prefix
    return bus


def disable(context) -> None:
    _BUSES.pop(context, None)


def bus_for(context) -> IntraProcessBus | None:
    return _BUSES.get(context)


def create_publisher(node: Node, msg_type: type, topic: str, qos: QoSProfile):
    """``node.create_publisher``, in-process where a bus is enabled for the node's context;
    either way it counts its messages (:func:`published`)."""
    publisher = node.create_publisher(msg_type, topic, qos)
    bus = bus_for(node.context)
    wrapped = (CountingPublisher(publisher) if bus is None else
               IntraProcessPublisher(bus, publisher, node.get_fully_qualified_name()))
    _NODE_PUBLISHERS.setdefault(node, []).append(wrapped)
    return wrapped


def matched_writers(node: Node, subscription) -> int:
    """The writers a message of ``subscription`` (of ``node``) can come from: the DDS writers
    it has matched and, where this process's DDS readers do not match its own DDS writers
    (the composed profile), the writers of its topic in this process (the bus's path)."""
    count = subscription.get_publisher_count()
    bus = bus_for(node.context)
    if bus is not None and not bus.local_endpoints_match:
        count += len(bus.local_writers(subscription.topic_name))
    return count


def create_subscription(node: Node, msg_type: type, topic: str, callback: Callable[[Any], None], qos: QoSProfile,
                        urgent: bool = False):
    """``node.create_subscription``; in a node that judges each message by its writer (a
    node of a run with a key, :func:`pmlsm_msgs_py.runtime.writers.join_run`, outside a bus) a
    :class:`~pmlsm_msgs_py.runtime.writers.CheckedSubscription`; where a bus is enabled the same
    callback also takes the messages of this process's publishers in-process (and, where local readers match local
    writers, drops the DDS echoes of a durable topic); ``urgent`` ones before any other
    queued message."""
    bus = bus_for(node.context)
    if bus is None and writers.run_writers_of(node) is not None:
        return writers.create_checked_subscription(node, msg_type, topic, callback, qos)
    if bus is None:
        return node.create_subscription(msg_type, topic, callback, qos)
    local = LocalSubscription.for_qos(node.resolve_topic_name(topic), callback, qos, urgent)
    if bus.shares(local.topic) and writers.run_writers_of(node) is not None:
        # written by the run's nodes outside too (--separate): judged by writer like theirs
        subscription = writers.create_checked_subscription(node, msg_type, topic, local.from_dds, qos)
    else:
        subscription = node.create_subscription(msg_type, topic, local.from_dds, qos)
    bus.register(local)              # only once its DDS reader exists (the outside-reader count relies on it)
    _NODE_SUBSCRIPTIONS.setdefault(node, []).append(local)
    return subscription
