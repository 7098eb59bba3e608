"""The composed graph's messages to readers outside its process, written off the control
thread: :class:`OutsideSender` queues the newest value of each topic and a thread of its own
(on the other CPUs, at a real-time priority below the control thread's) encodes and writes
them, through :class:`RclWriter` (``rcl_publish_serialized_message``, which lets go of the
interpreter lock during the call). Used by :mod:`.intra` where a topic has outside readers."""
from __future__ import annotations

import ctypes
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.serialization import serialize_message

from pmlsm_msgs_py.runtime.rcl_c import RcutilsAllocator as _RcutilsAllocator, SerializedMessage as _SerializedMessage

__all__ = ['OutsideSender', 'RclWriter']


class RclWriter:
    """Writes serialised messages with ``rcl_publish_serialized_message`` through ctypes,
    which lets go of the interpreter lock during the call (rclpy's ``publish`` holds it: a
    write that blocks in the middleware would stop every Python thread of the process)."""

    def __init__(self) -> None:
        lib = ctypes.CDLL('librcl.so')      # the copies rclpy has loaded (found by their sonames)
        self._publish = lib.rcl_publish_serialized_message
        self._publish.argtypes = [ctypes.c_void_p, ctypes.POINTER(_SerializedMessage), ctypes.c_void_p]
        self._publish.restype = ctypes.c_int
        rcutils = ctypes.CDLL('librcutils.so')
        # rcl keeps a failed call's error per thread; reset it (as rclpy does) so that a later
        # rcl call on the same thread does not find it and warn that it is overwritten.
        self._reset_error = rcutils.rcutils_reset_error
        self._reset_error.argtypes, self._reset_error.restype = [], None

    @classmethod
    def load(cls) -> 'RclWriter | None':
        """A writer, or None where librcl cannot be loaded or lacks the function."""
        try:
            return cls()
        except (OSError, AttributeError):
            return None

    def write(self, publisher: Any, data: bytes) -> bool:
        """Publish ``data`` (a message of ``publisher``'s type, serialised) on ``publisher``
        (an rclpy publisher); whether rcl took it. The publisher's handle is held for the
        call, as rclpy's own ``publish`` does: a node destroyed meanwhile waits for it."""
        msg = _SerializedMessage(data, len(data), len(data), _RcutilsAllocator())
        with publisher.handle:
            ok = self._publish(publisher.handle.pointer, ctypes.byref(msg), None) == 0
        if not ok:
            self._reset_error()
        return ok


class OutsideSender:
    """The real-time graph's messages for readers outside the process, written to DDS by a
    thread of their own, not by the control thread.

    A DDS write from the control thread cost 30-60 us a message at the median and blocked
    for up to 95 ms (Fast DDS, synchronous publication, reliable writers; a ``pmlsm topic
    hz`` reader on every topic, 2026-12-24): seven topics read from outside made a sample
    cost twice as much, and a write that blocked for longer than the drives' watchdog
    faulted them (5 or 6 faults in every such run, written inline or in the samples' slack).

    Here a publish only keeps its message in its topic's slot (the newest replaces one not
    yet written, counted as ``overwritten``), as realtime_tools' ``RealtimePublisher`` skips
    a message while the previous one is being written: an outside reader gets the newest
    message of a topic when the writer comes to it, and the in-process recorder still gets
    every message. The real-time loop's slack work (:meth:`send_in_slack`) wakes the writer
    thread, which takes the slots one at a time, the longest waiting first (so a write that
    blocked leaves the other topics' slots to be refreshed meanwhile), serialises each and
    writes it through :class:`RclWriter`, with the interpreter lock free while the
    middleware has the write (where librcl cannot be loaded: through rclpy, which holds it).
    It runs on the other CPUs at SCHED_FIFO one below the control thread where permitted
    (:meth:`start`, :func:`pmlsm_msgs_py.runtime.scheduling.take_helper_thread`): a thread that holds the interpreter
    lock when it is preempted stalls the control thread for milliseconds (doc/graph.md,
    "log relay"), and at SCHED_FIFO the processes beside it do not preempt it. A write that
    raises is counted (``errors``, the first one's text kept) and the thread goes on.

    Durable topics (the fault reports: few, and each must reach its readers) are queued
    in order instead (:meth:`put_in_order`: none replaced, written before the slots); the
    DDS writer's history then keeps them for late joiners as before.

    A slot holds ``(topic, encode, value)``: ``encode(value)`` is the serialised message
    (``encode`` None: ``value`` is an rclpy message, serialised by the writer thread). A
    publisher must not fill a message it handed over again
    (:meth:`IntraProcessPublisher.reusable` says so)."""

    #: How long :meth:`close` waits for the writer thread to finish its write, s.
    JOIN_S = 5.0

    def __init__(self, clock_ns: Callable[[], int] = time.perf_counter_ns) -> None:
        self.clock_ns = clock_ns
        self.writer = RclWriter.load()
        self._slots: dict[Any, tuple[str, Callable[[Any], Any] | None, Any]] = {}   # rclpy publisher -> slot
        # Durable topics' messages, every one in order (a fault report must not be replaced).
        self._in_order: deque[tuple[Any, str, Callable[[Any], Any] | None, Any]] = deque()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._stop = False
        self.sent: dict[str, int] = {}
        self.overwritten: dict[str, int] = {}
        self.failed = 0                 # writes rcl refused
        self.errors = 0                 # writes that raised
        self.first_error = ''
        self.stuck = False              # the writer thread did not end within JOIN_S at close
        self.longest_write_ns = 0
        self.scheduling = 'not started'

    def start(self, setup: Callable[[], str] | None = None) -> None:
        """Start the writer thread; it first calls ``setup()`` (its scheduling: where it runs
        and at which policy, :func:`pmlsm_msgs_py.runtime.scheduling.take_helper_thread`), whose
        answer :meth:`figures` reports."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, args=(setup,), name='pmlsm-outside-writer',
                                            daemon=True)
            self._thread.start()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def put(self, publisher: Any, topic: str, encode: Callable[[Any], Any] | None, value: Any) -> None:
        """Keep ``(encode, value)`` as the newest message of ``publisher`` (an rclpy
        publisher of ``topic``)."""
        with self._lock:
            if publisher in self._slots:
                self.overwritten[topic] = self.overwritten.get(topic, 0) + 1
            self._slots[publisher] = (topic, encode, value)     # a waiting slot keeps its place

    def put_in_order(self, publisher: Any, topic: str, encode: Callable[[Any], Any] | None, value: Any) -> None:
        """Queue ``(encode, value)`` on ``publisher`` behind the messages queued before it,
        none replaced (a durable topic: the fault reports), and wake the writer at once."""
        with self._lock:
            self._in_order.append((publisher, topic, encode, value))
        self._wake.set()

    @property
    def pending(self) -> int:
        return len(self._slots) + len(self._in_order)

    def send_in_slack(self, slack_ns: int) -> None:
        """The real-time loop's slack work: wake the writer thread if a slot waits."""
        if (self._slots or self._in_order) and not self._wake.is_set():
            self._wake.set()

    def close(self, flush: bool = True) -> None:
        """Stop the writer thread and write what waits (``flush``; the run has ended: no
        deadline now). A writer thread still in a write after :attr:`JOIN_S` is left to it
        (``stuck``), and nothing more is written from here."""
        if self._thread is not None:
            self._stop = True
            self._wake.set()
            self._thread.join(self.JOIN_S)
            self.stuck = self._thread.is_alive()
        if flush and not self.stuck:
            while self._write_oldest():
                pass

    def _run(self, setup: Callable[[], str] | None) -> None:
        self.scheduling = setup() if setup is not None else 'as started'
        while not self._stop:
            self._wake.wait()            # no time-out: an idle writer never asks for the interpreter
            self._wake.clear()
            while not self._stop and self._write_oldest():
                pass

    def _write_oldest(self) -> bool:
        """Write the oldest durable message, else the slot that has waited longest (its
        newest message); False if none waits."""
        with self._lock:
            if self._in_order:
                publisher, topic, encode, value = self._in_order.popleft()
            elif self._slots:
                publisher = next(iter(self._slots))
                topic, encode, value = self._slots.pop(publisher)
            else:
                return False
        start = self.clock_ns()
        try:
            data = encode(value) if encode is not None else serialize_message(value)
            if self.writer is not None:
                self.failed += not self.writer.write(publisher, data)
            else:
                publisher.publish(data)
        except Exception as exc:         # noqa: BLE001 - counted and kept; the writer goes on
            self.errors += 1
            if not self.first_error:
                self.first_error = f'{topic}: {exc!r}'
            return True
        self.longest_write_ns = max(self.longest_write_ns, self.clock_ns() - start)
        self.sent[topic] = self.sent.get(topic, 0) + 1
        return True

    def figures(self) -> dict[str, Any]:
        """How the writer thread ran and wrote (``alive``: it still runs), per topic the
        messages written and those overwritten before their turn, writes rcl refused and
        writes that raised (with the first one's text), and the longest write, us."""
        return {'writer': f"{self.scheduling}, {'rcl (lock released)' if self.writer else 'rclpy (lock held)'}",
                'alive': self.alive, 'sent': dict(self.sent), 'overwritten': dict(self.overwritten),
                'failed': self.failed, 'errors': self.errors, 'first_error': self.first_error,
                'longest_write_us': self.longest_write_ns / 1e3}
