"""The writer side of a tapped recording: :class:`QueuedBag`, a bag written by a thread of its
own from a queue (the ``recorder`` node's), and the writer process behind
:class:`.tap.ProcessRecorder` (``python -m pmlsm_msgs_py.recording.writer_process BAG
FLUSH_S CHUNK``), which reads the tapped values from its stdin, encodes them to CDR
(:func:`wire_encoder`) and writes the bag at the lowest priority (:func:`run_when_idle`).
"""
from __future__ import annotations

import json
import os
import pickle
import resource
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.serialization import serialize_message

from pmlsm_msgs_py.contract.cdr import UnsupportedType, encoder_of, snapshot_of, wire_bytes_of
from pmlsm_msgs_py.recording.bag import BagWriter
from pmlsm_msgs_py.recording.types import message_class
from pmlsm_msgs_py.recording.types import RecorderError

__all__ = ['QueuedBag', 'run_as_usual', 'run_when_idle', 'snapshot_or_serialise', 'wire_encoder']


def wait_for_writer(backlog: Callable[[], int], writer_alive: Callable[[], bool], low: int) -> None:
    """Back-pressure: sleep (so the writer runs) until fewer than ``low`` messages wait."""
    while backlog() > low and writer_alive():
        time.sleep(0.0005)


class QueuedBag:
    """A bag written by a thread of its own: :meth:`put` only queues (the caller's thread
    never serialises, writes or flushes), the writer thread serialises message objects (bytes
    are stored as they are), writes them and closes a chunk every ``flush_interval_s``
    (0.25 s: what a SIGKILL can lose). It gives the interpreter lock back after every
    message, so another thread never waits for it longer than one message's work.

    The queue is bounded: past :attr:`HIGH_WATER` messages :meth:`put` waits (sleeping, so
    the writer runs) until it is down to :attr:`LOW_WATER`. Where the producer idles (real
    time) this never happens; where it never idles (lockstep) it is what lets the writer run
    at all, so the bag still holds every message.
    """

    IDLE_WAIT_S = 0.01           # the writer thread's wait when the queue is empty, s (it then takes all)
    HIGH_WATER = 2000            # queued messages at which a producer waits for the writer
    LOW_WATER = 200              # ... until it is down to this many

    def __init__(self, path: str | Path, *, flush_interval_s: float = 0.25, chunk_size: int = 256 * 1024,
                 compression: str = 'none') -> None:
        self.bag = BagWriter(path, chunk_size=chunk_size, flush_interval_s=flush_interval_s,
                             compression=compression)
        self._queue: deque = deque()
        self._wake = threading.Event()
        self._stop = False
        self.error: BaseException | None = None
        self.max_backlog = 0                     # most messages queued at once
        self.waits = 0                           # times a producer waited for the writer
        self._thread = threading.Thread(target=self._run, name='pmlsm-bag-writer', daemon=True)
        self._thread.start()

    def put(self, topic: str, data: bytes, log_ns: int, publish_ns: int, sequence: int,
            describe: Callable[[], tuple[str, str]]) -> None:
        """Queue one message's CDR bytes; ``describe()`` gives (type name, offered QoS YAML),
        asked on a topic's first message."""
        queue = self._queue
        queue.append((topic, data, log_ns, publish_ns, sequence, describe))
        if len(queue) > self.HIGH_WATER and self.error is None:
            self.waits += 1
            self._wake.set()
            wait_for_writer(lambda: len(queue), self._thread.is_alive, self.LOW_WATER)

    def _run(self) -> None:
        queue, bag = self._queue, self.bag
        try:
            while True:
                if not queue:
                    if self._stop:
                        break
                    bag.flush_if_due()
                    self._wake.wait(self.IDLE_WAIT_S)
                    self._wake.clear()
                    continue
                self.max_backlog = max(self.max_backlog, len(queue))
                topic, data, log_ns, publish_ns, sequence, describe = queue.popleft()
                if topic not in bag.topics:
                    bag.add_topic(topic, *describe())
                bag.write(topic, data, log_ns, publish_ns, sequence)
                time.sleep(0)                    # give the interpreter lock back after each message
        except BaseException as exc:             # noqa: BLE001 - reported by close()
            self.error = exc

    @property
    def closed(self) -> bool:
        return self.bag.closed

    def close(self, timeout_s: float = 30.0) -> dict[str, int]:
        """Write what is queued, finish the bag and return its counts per topic.

        :raises RuntimeError: the writer thread failed (its error) or did not finish in time.
        """
        self._stop = True
        self._wake.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise RecorderError(f'recorder: {len(self._queue)} messages still queued after {timeout_s} s')
        counts = self.bag.close()
        if self.error is not None:
            raise RecorderError(f'recorder: the writer thread failed: {self.error!r}') from self.error
        return counts



def snapshot_or_serialise(cls: type) -> Callable[[Any], Any]:
    """What the control thread keeps of a message of ``cls``: its :func:`.cdr.snapshot_of`
    values, or (a type the snapshot does not take) rclpy's CDR bytes."""
    try:
        return snapshot_of(cls)
    except UnsupportedType:
        return serialize_message


def wire_encoder(cls: type) -> Callable[[Any], bytes]:
    """The writer's side of :func:`snapshot_or_serialise` (the same type, the same choice):
    the wire bytes of what the control thread kept."""
    try:
        return encoder_of(cls)
    except UnsupportedType:
        return lambda data: wire_bytes_of(data, cls)     # rclpy's bytes, cut to the wire end


def run_when_idle(pid: int) -> None:
    """Run every thread of process ``pid`` (threads it starts later inherit it) only on CPU
    time nobody else wants: Linux's SCHED_IDLE where :func:`run_as_usual` may undo it (root,
    CAP_SYS_NICE or an RLIMIT_NICE that allows nice 0), else nice 10, which a busy machine
    still gives some time."""
    may_undo = os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_NICE)[0] >= 20
    for tid in _threads_of(pid):
        try:
            if not may_undo:
                raise PermissionError
            os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
        except ProcessLookupError:
            pass
        except (AttributeError, OSError):
            try:
                os.setpriority(os.PRIO_PROCESS, tid, 10)
            except (AttributeError, OSError):
                pass


def _threads_of(pid: int) -> set[int]:
    try:
        return {int(t) for t in os.listdir(f'/proc/{pid}/task')}
    except OSError:                             # not Linux, or gone: the process's main thread
        return {pid}


def run_as_usual(pid: int) -> bool:
    """Undo :func:`run_when_idle` for every thread of process ``pid`` (the bag must be
    finished even if the machine stays busy); False where that is not allowed (a user
    without CAP_SYS_NICE and with RLIMIT_NICE 0 cannot leave SCHED_IDLE)."""
    done = True
    seen: set[int] = set()
    for _ in range(2):          # a thread started while the first pass ran inherited the old policy
        threads = _threads_of(pid)
        for tid in threads - seen:
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                os.setpriority(os.PRIO_PROCESS, tid, 0)
            except ProcessLookupError:
                pass
            except (AttributeError, OSError):
                done = False
        seen |= threads
    return done


def _writer_main(path: str, flush_interval_s: float, chunk_size: int) -> int:
    """The bag writer of a :class:`ProcessRecorder` (``python -m pmlsm_msgs_py.recording.writer_process``): takes
    pickled batches from stdin until the ``None`` that ends them, or the pipe's end (the
    recording process died), finishes the bag either way, and prints its counts as JSON."""
    for sig in (signal.SIGINT, signal.SIGTERM):         # the recording process decides when to stop
        signal.signal(sig, signal.SIG_IGN)
    # No run_when_idle(0) here: the recording process set it from the first instruction, and
    # asking again would undo a run_as_usual that came while this was still importing (its
    # close on a busy machine then waited for CPU time that never came).
    bag = BagWriter(path, chunk_size=chunk_size, flush_interval_s=flush_interval_s)
    encoders: dict[str, Callable[[Any], bytes]] = {}
    stream = sys.stdin.buffer
    error = ''
    refused: dict[str, int] = {}             # messages that could not be encoded, per topic
    first_refusal = ''
    stop = threading.Event()

    def flusher() -> None:                              # a chunk at least every flush_interval_s
        while not stop.wait(flush_interval_s / 5):
            with lock:
                if not bag.closed:
                    bag.flush_if_due()
    lock = threading.Lock()
    thread = threading.Thread(target=flusher, daemon=True)
    thread.start()
    try:
        while True:
            try:
                batch = pickle.load(stream)
            except EOFError:
                break
            if batch is None:
                break
            with lock:
                for topic, values, stamp_ns, sequence, description in batch:
                    if description is not None:
                        bag.add_topic(topic, *description)
                        encoders[topic] = wire_encoder(message_class(description[0]))
                    try:
                        data = encoders[topic](values)
                    except Exception as exc:            # noqa: BLE001 - one message DDS could not send either
                        refused[topic] = refused.get(topic, 0) + 1
                        first_refusal = first_refusal or f'{topic} message {sequence}: {exc!r}'
                        continue
                    bag.write(topic, data, stamp_ns, stamp_ns, sequence)
    except Exception as exc:                            # noqa: BLE001 - reported to the parent
        error = repr(exc)
    finally:
        stop.set()
        thread.join()
        counts = bag.close()
        if refused and not error:
            error = (f'{sum(refused.values())} messages could not be encoded and are not in the bag '
                     f'{refused}; the first: {first_refusal}')
        print(json.dumps({'counts': counts, 'error': error, 'refused': refused}), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(_writer_main(sys.argv[1], float(sys.argv[2]), int(sys.argv[3])))
