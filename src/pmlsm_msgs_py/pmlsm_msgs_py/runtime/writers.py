"""Each message judged by its writer: only the run's own writers reach a node of the graph.

The run id in every message's ``header.frame_id`` says which run a message belongs to, but
anyone who reads one message (``/pmlsm/faults`` is durable and open) can copy it. The gid of
the writer that sent a message is harder to copy: DDS puts it in every sample, and
``rmw_message_info_t.publisher_gid`` carries it to the reader; an ordinary ROS process gets
a participant of its own (a process that sets its participant's GUID prefix in a Fast DDS
profile, or writes raw RTPS, can take another's: the gid is not authenticated, which the
writer check's one-writer latch still catches, :class:`pmlsm_msgs_py.runtime.watching.WriterWatch`). rclpy 7.1 (Jazzy)
does not hand it to a callback (ros2/rclpy#1465: its message info has the timestamps and
sequence numbers only), so :class:`CheckedSubscription` takes the messages itself:

* it is an rclpy :class:`~rclpy.waitable.Waitable` around a subscription of its own, which
  every rclpy executor (the ``EventsExecutor`` and the ``SingleThreadedExecutor``) waits on
  like any other;
* it takes each message serialised, with its message info, by ``rcl_take_serialized_message``
  (ctypes, in the ``librcl`` rclpy has loaded), and builds the message
  (``rclpy.serialization.deserialize_message``) only once its writer is admitted, so a
  refused one occupies no reader slot and reaches no callback.

**Which writers are the run's.** The launcher gives every node process of a run a secret
key of the run (:data:`KEY_ENV`, in the process's environment: never a parameter or a
message; the launcher also leaves it, mode 0600, for its user's tools such as ``pmlsm
reset``: :func:`pmlsm_msgs_py.runtime.domains.write_run_key`). At its start each such process announces itself on
:data:`~pmlsm_msgs_py.contract.topics.WRITERS` (durable): its DDS participant (the first
:data:`GUID_PREFIX_BYTES` bytes of a gid, shared by every endpoint of one process) and an
HMAC-SHA256 of it under the key (:class:`RunWriters`). A receiver admits a participant
whose announcement carries the right HMAC *and* was written by that participant itself (its
publisher gid starts with the announced prefix), so a copied announcement replayed by another
process admits nobody new. From then on each message is judged by its writer's gid: the run's
participants' messages are taken, and a message of any other writer, however briefly it
lives, is refused and counted (:func:`refused`): it may wait for an announcement (one of the
run's own that has not arrived yet), but is never delivered after :data:`UNANNOUNCED_WAIT_S`.
The node's writer check names the writer once, and nobody is held (nothing it sent was
applied).

The start handshake (:mod:`pmlsm_msgs_py.runtime.lifecycle`) counts only announced writers as
matched (:meth:`CheckedSubscription.get_publisher_count`), so every node has its peers'
announcements before the sim's first sample. A node started without the key (by hand) takes
every writer, as before; the composed graph knows its own writers by the path a message took
(:mod:`pmlsm_msgs_py.runtime.intra`).
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import hmac
import os
import time
import weakref
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy   # rclpy's binding (its Subscription)
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.type_support import check_is_valid_msg_type
from rclpy.waitable import NumberOfEntities, Waitable
from std_msgs.msg import String

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.core.graph_params import KEY_ENV
from pmlsm_msgs_py.runtime.rcl_c import RcutilsAllocator, TakeBuffer
from pmlsm_msgs_py.core.errors import OperationError, SettingError

__all__ = ['GID_BYTES', 'GUID_PREFIX_BYTES', 'KEY_ENV', 'UNANNOUNCED_WAIT_S', 'CheckedSubscription', 'RclTaker',
           'RunWriters', 'abandon', 'announcement_readers', 'create_checked_subscription', 'join_run', 'judges',
           'keep_judged', 'leave_run',
           'publisher_gid', 'read_announcements', 'refused', 'run_writers_of']

#: The bytes of an endpoint gid that name its participant (DDS's GUID prefix): one per process.
GUID_PREFIX_BYTES = 12
#: Bytes of an rmw gid (``RMW_GID_STORAGE_SIZE`` in Jazzy).
GID_BYTES = 16


class _Gid(ctypes.Structure):                   # rmw_gid_t
    _fields_ = [('implementation_identifier', ctypes.c_char_p), ('data', ctypes.c_uint8 * GID_BYTES)]


class _MessageInfo(ctypes.Structure):           # rmw_message_info_t
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64), ('reception_sequence_number', ctypes.c_uint64),
                ('publisher_gid', _Gid), ('from_intra_process', ctypes.c_bool)]


class RclTaker:
    """``rcl_take_serialized_message`` and the publisher gid through ctypes, in the copies of
    librcl, librcutils and the rmw implementation that rclpy has loaded (found by soname)."""

    RCL_RET_OK = 0

    def __init__(self) -> None:
        rcl = ctypes.CDLL('librcl.so')
        self._take = rcl.rcl_take_serialized_message
        self._take.argtypes = [ctypes.c_void_p, ctypes.POINTER(TakeBuffer), ctypes.POINTER(_MessageInfo),
                               ctypes.c_void_p]
        self._take.restype = ctypes.c_int
        self._rmw_publisher = rcl.rcl_publisher_get_rmw_handle
        self._rmw_publisher.argtypes, self._rmw_publisher.restype = [ctypes.c_void_p], ctypes.c_void_p
        rmw = ctypes.CDLL(f'lib{os.environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp"}.so')
        self._gid = rmw.rmw_get_gid_for_publisher
        self._gid.argtypes, self._gid.restype = [ctypes.c_void_p, ctypes.POINTER(_Gid)], ctypes.c_int
        rcutils = ctypes.CDLL('librcutils.so')
        self._allocator = rcutils.rcutils_get_default_allocator
        self._allocator.argtypes, self._allocator.restype = [], RcutilsAllocator
        self._init = rcutils.rcutils_uint8_array_init
        self._init.argtypes = [ctypes.POINTER(TakeBuffer), ctypes.c_size_t, ctypes.POINTER(RcutilsAllocator)]
        self._init.restype = ctypes.c_int
        self._fini = rcutils.rcutils_uint8_array_fini
        self._fini.argtypes, self._fini.restype = [ctypes.POINTER(TakeBuffer)], ctypes.c_int
        self.reset_error = rcutils.rcutils_reset_error
        self.reset_error.argtypes, self.reset_error.restype = [], None

    def buffer(self, capacity: int = 256) -> TakeBuffer:
        """A serialised-message buffer of rcutils (grown by the middleware as needed)."""
        msg = TakeBuffer()
        allocator = self._allocator()
        if self._init(ctypes.byref(msg), capacity, ctypes.byref(allocator)) != self.RCL_RET_OK:
            raise MemoryError('rcutils_uint8_array_init failed')
        return msg

    def free(self, msg: TakeBuffer) -> None:
        self._fini(ctypes.byref(msg))

    def take_all(self, subscription_pointer: int, msg: TakeBuffer, info: Any,
                 at_most: int = 64) -> list[tuple[bytes, bytes]]:
        """The messages waiting on the rcl subscription at ``subscription_pointer``, at most
        ``at_most`` (the rest keep the subscription ready: a flood cannot hold the executor
        here), as (serialised bytes, the publisher's gid)."""
        out: list[tuple[bytes, bytes]] = []
        while len(out) < at_most:
            ret = self._take(subscription_pointer, ctypes.byref(msg), ctypes.byref(info), None)
            if ret != self.RCL_RET_OK:
                self.reset_error()        # nothing left (RCL_RET_SUBSCRIPTION_TAKE_FAILED) or an error
                return out
            out.append((ctypes.string_at(msg.buffer, msg.buffer_length), bytes(info.publisher_gid.data)))
        return out

    def publisher_gid(self, publisher: Any) -> bytes:
        """The gid of an rclpy publisher (what its readers find in each message's info)."""
        gid = _Gid()
        with publisher.handle:
            ret = self._gid(self._rmw_publisher(publisher.handle.pointer), ctypes.byref(gid))
        if ret != self.RCL_RET_OK:
            self.reset_error()
            raise OperationError(f'{publisher.topic_name}: rmw_get_gid_for_publisher failed ({ret})')
        return bytes(gid.data)


_taker = functools.cache(RclTaker)         # one per process, made on first use


def publisher_gid(publisher: Any) -> bytes:
    """The gid of an rclpy publisher (16 bytes)."""
    return _taker().publisher_gid(getattr(publisher, 'publisher', publisher))


#: How long a message of a writer not (yet) announced waits for its announcement, s.
UNANNOUNCED_WAIT_S = 2.0


class RunWriters:
    """The run's writers: the DDS participants (gid prefixes) announced under the run's key."""

    def __init__(self, key: bytes) -> None:
        if len(key) < 16:
            raise SettingError(f'{KEY_ENV}: a key of at least 16 bytes (32 hex digits) is required')
        self._key = key
        self.participants: set[bytes] = set()
        self.refused_announcements = 0
        self._on_admitted: list[Callable[[], None]] = []

    @classmethod
    def from_environ(cls, environ: 'os._Environ[str] | dict[str, str]' = os.environ) -> 'RunWriters | None':
        """The judge of a process started with the run's key (:data:`KEY_ENV`), else None."""
        text = environ.get(KEY_ENV, '')
        if not text:
            return None
        try:
            key = bytes.fromhex(text)
        except ValueError:
            raise SettingError(f'{KEY_ENV}: hex digits are required (got {len(text)} characters)') from None
        return cls(key)

    def _tag(self, prefix: bytes) -> str:
        return hmac.new(self._key, b'pmlsm-run-writer:' + prefix, hashlib.sha256).hexdigest()

    def announcement(self, prefix: bytes) -> str:
        """What a process of the run writes on :data:`~pmlsm_msgs_py.contract.topics.WRITERS` about itself."""
        return f'{prefix.hex()} {self._tag(prefix)}'

    def take_announcement(self, text: str, gid: bytes) -> bool:
        """Admit the participant of ``text`` if its tag is right and ``gid`` (the writer of the
        announcement) is of that participant; whether it was admitted (or already was)."""
        parts = text.split()
        try:
            prefix = bytes.fromhex(parts[0]) if len(parts) == 2 else b''
        except ValueError:
            prefix = b''
        if (len(prefix) != GUID_PREFIX_BYTES or gid[:GUID_PREFIX_BYTES] != prefix
                or not hmac.compare_digest(parts[1].encode('utf-8', 'replace'), self._tag(prefix).encode())):
            self.refused_announcements += 1
            return False
        if prefix not in self.participants:
            self.participants.add(prefix)
            for release in self._on_admitted:
                release()
        return True

    def on_admitted(self, release: Callable[[], None]) -> None:
        self._on_admitted.append(release)

    def forget(self, release: Callable[[], None]) -> None:
        if release in self._on_admitted:
            self._on_admitted.remove(release)

    def admits(self, gid: bytes) -> bool:
        """Whether a message from the writer ``gid`` is the run's."""
        return gid[:GUID_PREFIX_BYTES] in self.participants


class CheckedSubscription(Waitable):
    """A subscription that passes its callback only the messages of the run's writers (see
    the module docstring); the others are refused and counted (:attr:`refused`, their
    writers in :attr:`refused_writers`)."""

    def __init__(self, node: Node, msg_type: type, topic: str, callback: Callable[[Any], None], qos: QoSProfile,
                 judge: RunWriters) -> None:
        super().__init__(node.default_callback_group)
        self.topic = node.resolve_topic_name(topic)
        self.msg_type, self.callback, self.judge = msg_type, callback, judge
        check_is_valid_msg_type(msg_type)          # loads its type support, as node.create_subscription does
        with node.handle:
            self.handle = _rclpy.Subscription(node.handle, msg_type, self.topic, qos.get_c_qos_profile())
        self._taker = _taker()
        self._buffer = self._taker.buffer()
        self._info = _MessageInfo()
        self._index: int | None = None
        depth = None if qos.history == HistoryPolicy.KEEP_ALL else max(int(qos.depth), 1)
        # (taken at, bytes, gid) of writers not announced yet, oldest first
        self.waiting: deque[tuple[float, bytes, bytes]] = deque()
        self._waiting_max = depth or 1000
        self.taken = 0
        self.malformed = 0
        self.refused = 0
        self.refused_writers: set[bytes] = set()
        self._node = weakref.ref(node)
        judge.on_admitted(self.release_waiting)
        node.add_waitable(self)

    # -- the Waitable interface (what an executor calls) ---------------------------------------

    def get_num_entities(self) -> NumberOfEntities:
        return NumberOfEntities(num_subs=1)

    def add_to_wait_set(self, wait_set: Any) -> None:
        self._index = wait_set.add_subscription(self.handle)

    def is_ready(self, wait_set: Any) -> bool:
        return self._index is not None and wait_set.is_ready('subscription', self._index)

    def take_data(self) -> list[tuple[bytes, bytes]]:
        with self.handle:
            return self._taker.take_all(self.handle.pointer, self._buffer, self._info, max(self._waiting_max, 64))

    async def execute(self, taken_data: list[tuple[bytes, bytes]] | None) -> None:
        now = time.monotonic()
        for data, gid in taken_data or ():
            if self.judge.admits(gid):
                self.deliver(data, gid)
            else:
                if len(self.waiting) >= self._waiting_max:
                    self._refuse(self.waiting.popleft()[2])
                self.waiting.append((now, data, gid))
        while self.waiting and now - self.waiting[0][0] > UNANNOUNCED_WAIT_S:
            self._refuse(self.waiting.popleft()[2])

    # -- the rest ----------------------------------------------------------------------------------

    def deliver(self, data: bytes, gid: bytes) -> None:
        """A message of an admitted writer: to the callback (bytes that are not a message of
        the type are counted in :attr:`malformed` and dropped; an exception here would end the
        executor's spin)."""
        try:
            msg = deserialize_message(data, self.msg_type)
        except Exception:             # noqa: BLE001 - rclpy raises several types for bad CDR
            self.malformed += 1
            return
        self.taken += 1
        self.callback(msg)

    def _refuse(self, gid: bytes) -> None:
        self.refused += 1
        self.refused_writers.add(gid)

    def release_waiting(self) -> None:
        """A participant was admitted: its messages that waited go to the callback, in order;
        those that waited longer than UNANNOUNCED_WAIT_S are refused, whoever wrote them."""
        now = time.monotonic()
        waiting, self.waiting = self.waiting, deque()
        try:
            while waiting:
                entry = waiting.popleft()
                if now - entry[0] > UNANNOUNCED_WAIT_S:
                    self._refuse(entry[2])
                elif self.judge.admits(entry[2]):
                    self.deliver(entry[1], entry[2])
                else:
                    self.waiting.append(entry)
        finally:
            self.waiting.extend(waiting)            # a callback that raised: the rest wait on

    def refused_so_far(self) -> int:
        """Refused, counting those still waiting for an announcement that has not come."""
        return self.refused + len(self.waiting)

    def get_publisher_count(self) -> int:
        """The run's writers this subscription has matched: its DDS reader's matched writers,
        counting no more than the announced writers the graph knows (what the start handshake
        waits for)."""
        node = self._node()
        if node is None:
            return 0
        announced = sum(1 for i in node.get_publishers_info_by_topic(self.topic)
                        if self.judge.admits(bytes(i.endpoint_gid)))
        return min(self.handle.get_publisher_count(), announced)

    @property
    def topic_name(self) -> str:
        return self.topic

    def destroy(self) -> None:
        """Destroy the subscription, once no executor holds its node any more: rclpy 7.1's
        EventsExecutor keeps the rcl subscription of a Waitable it waits on (destroyed under
        it, the executor's next call crashed the process)."""
        node = self._node()
        if node is not None:
            node.remove_waitable(self)
        self.judge.forget(self.release_waiting)
        self.handle.destroy_when_not_in_use()
        self._taker.free(self._buffer)


class _Announcements(CheckedSubscription):
    """The announcements of the run's writers: each judged by :meth:`RunWriters.take_announcement`."""

    async def execute(self, taken_data: list[tuple[bytes, bytes]] | None) -> None:
        for data, gid in taken_data or ():
            try:
                text = deserialize_message(data, self.msg_type).data
            except Exception:         # noqa: BLE001 - not a String: refused like a bad tag
                text = ''
            self.taken += 1
            self.judge.take_announcement(text, gid)


class _NodeWriters:
    """What one node holds of this: its judge, its checked subscriptions, its announcement."""

    def __init__(self, judge: RunWriters) -> None:
        self.judge = judge
        self.subscriptions: list[CheckedSubscription] = []        # the checked ones, announcements apart
        self.services: list[Any] = []         # judged services (pmlsm_msgs_py.runtime.writer_services)
        self.announcements: _Announcements | None = None
        self.announcer: Any = None

    def all_entities(self) -> list[Any]:
        """What leave_run destroys: services, subscriptions, the announcements last."""
        return [*self.services, *self.subscriptions, *([self.announcements] if self.announcements is not None else [])]


_NODES: 'weakref.WeakKeyDictionary[Node, _NodeWriters]' = weakref.WeakKeyDictionary()


def join_run(node: Node, judge: RunWriters | None = None) -> RunWriters | None:
    """Make ``node`` one of the run's writers and a judge of its messages' writers, where its
    process has the run's key (:meth:`RunWriters.from_environ`; or ``judge``): it announces
    its participant on :data:`~pmlsm_msgs_py.contract.topics.WRITERS` and takes the announcements of
    the others (from its first checked subscription on). Call it before the node creates its
    subscriptions. None without a key."""
    if node in _NODES:
        return _NODES[node].judge
    judge = judge or RunWriters.from_environ()
    if judge is None:
        return None
    held = _NODES[node] = _NodeWriters(judge)
    held.announcer = node.create_publisher(String, topics.WRITERS, topics.WRITERS_QOS)
    prefix = publisher_gid(held.announcer)[:GUID_PREFIX_BYTES]
    held.announcer.publish(String(data=judge.announcement(prefix)))
    return judge


def announcement_readers(node: Node) -> int | None:
    """How many readers of the run's announcements ``node``'s own announcement has matched
    (every judging node has one); None where ``node`` has not joined a run."""
    held = _NODES.get(node)
    return held.announcer.get_subscription_count() if held is not None else None


def run_writers_of(node: Node) -> RunWriters | None:
    held = _NODES.get(node)
    return held.judge if held is not None else None


def read_announcements(node: Node) -> RunWriters:
    """Make ``node`` (which :func:`join_run` made a judge) read the others' announcements, if
    it does not yet; its judge."""
    held = _NODES[node]
    if held.announcements is None:
        # Kept all (whatever else is written there, no announcement is pushed out unread).
        reader_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=topics.WRITERS_QOS.reliability,
                                durability=topics.WRITERS_QOS.durability)
        held.announcements = _Announcements(node, String, topics.WRITERS, lambda _m: None, reader_qos, held.judge)
    return held.judge


def keep_judged(node: Node, service: Any) -> None:
    """Count ``service`` (a judged service of ``node``: ``topic``, ``refused_so_far()``,
    ``destroy()``) with the node's checked subscriptions in :func:`refused` and :func:`leave_run`."""
    _NODES[node].services.append(service)


def create_checked_subscription(node: Node, msg_type: type, topic: str, callback: Callable[[Any], None],
                                qos: QoSProfile) -> CheckedSubscription:
    """A :class:`CheckedSubscription` of ``node`` (which :func:`join_run` made a judge)."""
    held = _NODES[node]
    read_announcements(node)                         # the first: the others' announcements, too
    sub = CheckedSubscription(node, msg_type, topic, callback, qos, held.judge)
    held.subscriptions.append(sub)
    return sub


def judges(node: Node, topic: str) -> RunWriters | None:
    """The judge of ``node``'s messages of ``topic`` where they are judged by writer, else None."""
    held = _NODES.get(node)
    if held is None or not any(s.topic == topic for s in held.subscriptions):
        return None
    return held.judge


def refused(node: Node) -> dict[str, int]:
    """Messages refused per topic on ``node``'s checked subscriptions (writers not the run's),
    those still waiting for an announcement included."""
    out: dict[str, int] = {}
    held = _NODES.get(node)
    if held is None:
        return out
    for sub in [*held.subscriptions, *held.services]:
        if sub.refused_so_far():
            out[sub.topic] = out.get(sub.topic, 0) + sub.refused_so_far()
    if held.judge.refused_announcements:
        out[topics.WRITERS] = held.judge.refused_announcements
    return out


_ABANDONED: list[_NodeWriters] = []


def abandon(node: Node) -> None:
    """Keep ``node``'s checked subscriptions alive until the process ends, undestroyed (an
    executor may still hold them: :meth:`CheckedSubscription.destroy`)."""
    held = _NODES.pop(node, None)
    if held is not None:
        _ABANDONED.append(held)


def leave_run(node: Node) -> None:
    """Destroy ``node``'s checked subscriptions (before the node itself; see
    :meth:`CheckedSubscription.destroy`)."""
    held = _NODES.pop(node, None)
    for entity in held.all_entities() if held is not None else ():
        entity.destroy()
