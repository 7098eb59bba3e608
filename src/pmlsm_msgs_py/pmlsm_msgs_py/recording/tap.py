"""Recording the composed graph from inside its process, without touching the control path.

An outside recorder is one more DDS reader: every topic it subscribes to leaves the
in-process path (:mod:`.intra`) for DDS, which runs the composed graph at about a third of
its in-process speed, and the recorder's CPU comes on top. :class:`ProcessRecorder`
instead *taps* the process's publishers: :meth:`IntraProcessPublisher.publish
<pmlsm_msgs_py.runtime.intra.IntraProcessPublisher.publish>` hands it each message once, whatever
path the message then takes; the control thread keeps its values (:func:`.cdr.snapshot_of`,
about 1 us) and queues them, and a writer process on the other core encodes them to CDR
(:func:`.cdr.encoder_of`) and writes the bag (closing a chunk every 0.25 s: what a
SIGKILL can lose). Because nothing is dropped between publish and bag, the bag holds
exactly what the nodes published.

The writer process, and :class:`~.writer_process.QueuedBag`, the same writer as a thread for
a process that does nothing else (the ``recorder`` node), are :mod:`.writer_process`. Log
time and publish time of a tapped message are the wall clock (ns since the epoch) at
publish, as a recorder without ``use_sim_time`` stamps them; the sequence number counts per
topic.
"""
from __future__ import annotations

import fcntl
import json
import os
import pickle
import select
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.serialization import serialize_message

from pmlsm_msgs_py.recording.bag import BagError, qos_profiles_yaml
from pmlsm_msgs_py.recording.types import qos_to_dict
from pmlsm_msgs_py.recording.writer_process import run_as_usual, run_when_idle, snapshot_or_serialise
from pmlsm_msgs_py.core.errors import SettingError
from pmlsm_msgs_py.recording.types import RecorderError

__all__ = ['Decimator', 'ProcessRecorder', 'TapSet', 'offered_qos_yaml', 'type_name_of']


class Decimator:
    """Keeps a message of a topic only if the last one it kept of that topic is at least
    1 / ``rate_hz`` old (``rate_hz`` 0: every message); a topic's first message is kept, and
    the ``exempt`` topics always (the faults: few, and none may be missed)."""

    def __init__(self, rate_hz: float, exempt: frozenset[str] = frozenset()) -> None:
        if not (rate_hz == 0 or 1e-6 <= rate_hz <= 1e9):
            raise SettingError(f'rate_hz = {rate_hz!r}: 0 (every message) or 1e-6-1e9 messages per second')
        self.period_ns = int(round(1e9 / rate_hz)) if rate_hz > 0 else 0
        self.exempt = frozenset(exempt)
        self._last: dict[str, int] = {}
        self.dropped = 0

    def keep(self, topic: str, now_ns: int) -> bool:
        if not self.period_ns or topic in self.exempt:
            return True
        last = self._last.get(topic)
        if last is not None and now_ns - last < self.period_ns:
            self.dropped += 1
            return False
        self._last[topic] = now_ns
        return True


def type_name_of(msg: Any) -> str:
    """``pkg/msg/Type`` of a generated ROS message class or instance (e.g.
    ``sensor_msgs/msg/JointState``)."""
    cls = msg if isinstance(msg, type) else type(msg)
    package = cls.__module__.split('.')[0]
    return f'{package}/msg/{cls.__name__}'


def offered_qos_yaml(publisher: Any) -> str:
    """A publisher's QoS as rosbag2's ``offered_qos_profiles`` YAML."""
    return qos_profiles_yaml([qos_to_dict(publisher.qos_profile)])


class ProcessRecorder:
    """An in-process recorder whose bag is written by a process of its own.

    In real time the control thread has no time to spare, and it must never wait for another
    thread: a writer *thread* in the same process needs the interpreter lock for every
    message (measured 2026-12-17: a composed real-time run went from 4 % to 70 % missed
    deadlines), and even a sender thread that only pickled and piped the messages every 5 ms
    tripled the periods the sim's timer overran (2026-12-18: 88 gaps of 2-6 ms between ticks
    in 16 s against 7): the control thread waits for the interpreter lock until that thread
    has been scheduled, on a core where the writer runs. So there is no thread here. The
    control thread only keeps each published message's values (:func:`.cdr.snapshot_of`,
    0.2-1.2 us against 6-10 us for rclpy's serialiser) and, every 5 ms, pickles what it kept
    and writes it to a pipe that does not block (1 MiB buffer; what does not fit waits for
    the next turn). The writer process encodes the CDR, writes the bag and closes a chunk
    every ``flush_interval_s`` (0.25 s); it runs only on CPU time that nothing else wants
    (SCHED_IDLE), back at the usual priority once :meth:`close` is called, so that the bag
    is finished even on a busy machine. If the recording process dies the writer still
    finishes the bag from what it had received.

    Back-pressure: past :attr:`HIGH_WATER_BYTES` not yet written (the writer fell that far
    behind: about a minute of a 3-axis run, e.g. while CPU hogs take every core), a
    publisher waits until the pipe has taken it all, so the bag still holds every message;
    the writer has its usual priority while a publisher waits for it.
    """

    SEND_EVERY_NS = 5_000_000       # the batching period, ns
    #: With a real-time loop sending in its slack (:meth:`slack_sender`): how long a batch may
    #: wait past its period before a publish sends it anyway (no slack came), ns.
    SEND_LATE_NS = 5_000_000
    #: The slack a send needs, ns (pickling 5 ms of a 3-axis graph and writing the pipe).
    SEND_SLACK_NS = 150_000
    PIPE_BYTES = 1 << 20            # the pipe's buffer asked for (Linux allows 1 MiB unprivileged)
    HIGH_WATER_BYTES = 64 << 20     # pickled bytes waiting for the pipe at which a publisher waits (about 60 s)

    label = 'recorder'              # the log lines' prefix
    process_name = 'bag writer'     # what the sink process is called in errors

    def __init__(self, path: str | Path, topics: list[str], *, flush_interval_s: float = 0.25,
                 chunk_size: int = 256 * 1024) -> None:
        if Path(path).exists() and any(Path(path).iterdir()):
            raise BagError(f'bag directory {path} exists and is not empty')
        self.path = Path(path)
        self._start([sys.executable, '-m', 'pmlsm_msgs_py.recording.writer_process', str(path), str(flush_interval_s),
                     str(chunk_size)], topics)

    def _start(self, command: list[str], topics: list[str], *, lossy: bool = False,
               decimator: Decimator | None = None, nice: int | None = None) -> None:
        """Start the sink process ``command`` (it reads the pickled batches on its stdin) for
        ``topics``. ``lossy``: past :attr:`HIGH_WATER_BYTES` unsent, batches are dropped
        instead of making a publisher wait (a viewer, never a bag). ``decimator``: which
        messages are offered at all (wall clock; default every one). ``nice``: the sink's
        niceness; None: idle CPU time only (:func:`run_when_idle`)."""
        self.topics = set(topics)
        # A process group of its own: a SIGKILL to the graph's group (pmlsm launch's last
        # resort) leaves the writer to finish the bag from what it has. Not a session of its
        # own: with Linux's autogroup scheduling a session is a group that shares the CPU
        # fairly with the graph's, and SCHED_IDLE then yields only within it (a writer in a
        # new session took the CPU from the control thread: 2.9-4.5 % missed deadlines
        # against 0.2-0.5 %, 2026-12-18).
        self._process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, process_group=0)
        self._idle = nice is None
        if nice is None:
            run_when_idle(self._process.pid)     # from its first instruction: its imports compete with nothing
        else:
            try:
                os.setpriority(os.PRIO_PROCESS, self._process.pid, nice)   # its threads inherit it
            except OSError:
                pass
        self._lossy = lossy
        self._decimator = decimator
        self._lost = 0                          # messages dropped because the sink was behind (lossy)
        self._fd = self._process.stdin.fileno()
        self._closed = False
        self._closing = False
        try:
            fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, self.PIPE_BYTES)
        except (ImportError, AttributeError, OSError):       # not Linux, or a lower limit: the default pipe
            pass
        os.set_blocking(self._fd, False)
        self._pending: deque = deque()
        self._unsent: deque = deque()           # pickled batches (memoryviews) the pipe has not taken yet
        self._unsent_counts: deque = deque()    # per unsent batch: its messages, or 0 if it must not be dropped
        self._unsent_bytes = 0
        self._send_lock = threading.Lock()
        self._first_lock = threading.Lock()       # a topic's first message, described once
        self._next_send_ns = 0
        self._send_grace_ns = 0                 # SEND_LATE_NS once a loop sends in its slack
        self._described: set[str] = set()
        self._offered: dict[str, int] = {t: 0 for t in topics}
        self.error: str = ''
        self.max_backlog = 0                    # most messages in one batch
        self.waits = 0                          # times a publisher waited for the writer

    def wants(self, topic: str) -> bool:
        return topic in self.topics

    def tap(self, publisher: Any, topic: str) -> Callable[[Any], None] | None:
        """The function that records what ``publisher`` publishes on ``topic`` (None: the
        topic is not recorded). It runs on the control thread at every publish, so it only
        keeps the message's values (:func:`.cdr.snapshot_of`, 0.2-1.2 us) with the wall clock
        and the topic's sequence number, and queues them; every 5 ms it also hands the queue
        to the pipe (:meth:`send`, about 20 us)."""
        if topic not in self.topics:
            return None
        cls = publisher.msg_type
        snapshot = snapshot_or_serialise(cls)
        first = (type_name_of(cls), offered_qos_yaml(publisher))   # made here, not at a publish
        offered, described, append, time_ns = self._offered, self._described, self._pending.append, time.time_ns
        keep = self._decimator.keep if self._decimator is not None else None
        takes_views = snapshot is not serialize_message     # a view's wire snapshot is snapshot_of's tuple

        def offer(msg: Any) -> None:
            if self._closed:                  # published after the recording ended: not offered
                return
            now = time_ns()
            if keep is not None and not keep(topic, now):
                return
            wire = getattr(msg, 'wire_snapshot', None)
            if wire is not None and takes_views and getattr(type(msg), 'WIRE_TYPE', None) is cls:
                values = wire()               # a view (intra.publish_view): its values, no message built
            else:
                if wire is not None:          # a view of another type than the topic's: its message
                    msg = msg.to_msg()
                elif callable(msg):           # a view's builder (intra.publish_view): build it now
                    msg = msg()
                values = snapshot(msg)
            if topic in described:
                seq = offered[topic] = offered[topic] + 1
                append((topic, values, now, seq, None))
            else:                             # the topic's first message carries its type and QoS
                with self._first_lock:        # (and is queued first, whichever thread publishes)
                    seq = offered[topic] = offered[topic] + 1
                    append((topic, values, now, seq, None if topic in described else first))
                    described.add(topic)
            if now >= self._next_send_ns + self._send_grace_ns:
                self.send(now)
        return offer

    def slack_sender(self) -> Callable[[int], None]:
        """Hand the sending to a real-time loop: it calls the returned ``send_in_slack(slack_ns)``
        after every sample with the time it has left (ns), and the batch goes out there when
        it is due and the slack is at least :attr:`SEND_SLACK_NS`, instead of inside whichever
        publish finds it due (the pickling then landed in one sample in five: 40 messages).
        A publish still sends a batch :attr:`SEND_LATE_NS` overdue (samples without slack: a
        batch then holds 10 ms of messages, not more). While the loop has no clock it offers
        its idle time, so nothing waits for a publish after the run (the viewer's last reports)."""
        self._send_grace_ns = self.SEND_LATE_NS

        def send_in_slack(slack_ns: int) -> None:
            if slack_ns >= self.SEND_SLACK_NS and time.time_ns() >= self._next_send_ns:
                self.send()
        return send_in_slack

    def send(self, now_ns: int | None = None) -> None:
        """Pickle what is queued and write what the pipe takes without blocking; past
        :attr:`HIGH_WATER_BYTES` unwritten, wait until the pipe has taken it all."""
        if not self._send_lock.acquire(blocking=False):      # another thread is sending
            return
        try:
            if self._closed:
                return
            pending = self._pending
            batch = [pending.popleft() for _ in range(len(pending))]
            if batch:
                self.max_backlog = max(self.max_backlog, len(batch))
                describes = any(item[4] is not None for item in batch)
                self._queue_bytes(pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL), 0 if describes else len(batch))
            over = self._unsent_bytes > self.HIGH_WATER_BYTES
            if over and self._lossy:
                self._drop_unsent()
            if over and not self._lossy and self._idle:
                # The publisher waits for the writer now, so the writer's idle priority
                # protects nothing: at it, on a machine whose every CPU is busy it would get
                # no time and the publisher would wait forever. Back to idle once caught up.
                run_as_usual(self._process.pid)
                try:
                    self._write(block=True)
                finally:
                    if not self._closing:       # close() gave it its usual priority for good
                        run_when_idle(self._process.pid)
            else:
                self._write(block=over and not self._lossy)
            self._next_send_ns = (time.time_ns() if now_ns is None else now_ns) + self.SEND_EVERY_NS
        finally:
            self._send_lock.release()

    def _queue_bytes(self, data: bytes, messages: int = 0) -> None:
        if not self.error:
            self._unsent.append(memoryview(data))
            self._unsent_counts.append(messages)
            self._unsent_bytes += len(data)

    def _drop_unsent(self) -> None:
        """Lossy: drop the oldest whole batches that carry no topic description (not the one
        the pipe has begun to take) until half the high water is left."""
        unsent, counts = self._unsent, self._unsent_counts
        kept, kept_counts = deque(), deque()
        if unsent:
            kept.append(unsent.popleft())
            kept_counts.append(counts.popleft())
        while unsent:
            data, messages = unsent.popleft(), counts.popleft()
            if messages and self._unsent_bytes > self.HIGH_WATER_BYTES // 2:
                self._unsent_bytes -= len(data)
                self._lost += messages
                continue
            kept.append(data)
            kept_counts.append(messages)
        self._unsent, self._unsent_counts = kept, kept_counts

    def _write(self, block: bool, deadline: float | None = None) -> None:
        """Write what the pipe takes; with ``block``, all of it, or until ``deadline``
        (time.monotonic), after which the rest is given up as an error."""
        unsent = self._unsent
        if block:
            self.waits += 1
        while unsent and not self.error:
            head = unsent[0]
            try:
                written = os.write(self._fd, head)
            except BlockingIOError:
                if not block:
                    return
                if deadline is not None and time.monotonic() > deadline:
                    self.error = (f'the bag writer took no more within the time-out: {self._unsent_bytes} bytes '
                                  f'of messages are not in the bag')
                    unsent.clear()
                    self._unsent_counts.clear()
                    return
                select.select([], [self._fd], [], 0.2)
                continue
            except OSError as exc:                  # BrokenPipeError: the writer process is gone
                self.error = f'the {self.process_name} process is gone ({exc!r})'
                unsent.clear()
                self._unsent_counts.clear()
                return
            self._unsent_bytes -= written
            if written == len(head):
                unsent.popleft()
                self._unsent_counts.popleft()
            else:
                unsent[0] = head[written:]
                self._unsent_counts[0] = 0        # begun: it must reach the pipe whole

    @property
    def dropped(self) -> int:
        """Messages not offered (decimated) or dropped because the sink was behind (lossy)."""
        return self._lost + (self._decimator.dropped if self._decimator is not None else 0)

    @property
    def offered(self) -> dict[str, int]:
        return dict(self._offered)

    def summary(self) -> str:
        """One line on how the recording went, for the log once it is closed."""
        return (f'at most {self.max_backlog} messages in one batch; publishers waited {self.waits} times; '
                f'bag {self.bag_file}')

    @property
    def bag_file(self) -> Path:
        return self.path / f'{self.path.resolve().name}_0.mcap'

    def close(self, timeout_s: float = 60.0) -> dict[str, int]:
        """Send what is queued, let the writer finish the bag; its counts per topic.

        :raises RuntimeError: the writer failed, or did not finish within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        self._closing = True            # before run_as_usual: a send waiting past the high water leaves it so
        usual = run_as_usual(self._process.pid)        # the bag is finished even on a busy machine
        with self._send_lock:
            self._closed = True
            pending = self._pending
            batch = [pending.popleft() for _ in range(len(pending))]
            if batch:
                self._queue_bytes(pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL))
            self._queue_bytes(pickle.dumps(None))       # the end of the batches
            self._write(block=True, deadline=deadline)
        error = self.error
        if error and not usual:
            error += ' (the writer could not be given back its usual priority)'
        try:
            out, _ = self._process.communicate(timeout=max(deadline - time.monotonic(), 1.0))   # EOF: it finishes
        except subprocess.TimeoutExpired:
            self._process.kill()
            raise RecorderError(f'{self.label}: the {self.process_name} did not finish within {timeout_s} s') from None
        return self._sink_counts(out, error)

    def _sink_counts(self, out: bytes, error: str = '') -> dict[str, int]:
        """The counts the sink printed last on its stdout (JSON); RuntimeError with its own
        account of an error first (it knows why it stopped), else ``error``."""
        try:
            result = json.loads(out.decode().strip().splitlines()[-1])
        except (ValueError, IndexError):
            what = error or f'the {self.process_name}'
            code = self._process.returncode
            raise RecorderError(f'{self.label}: {what} (it ended with {code} and no counts)') from None
        error = result['error'] or error
        if error:
            raise RecorderError(f'{self.label}: {error}')
        return result['counts']



class TapSet:
    """Several in-process taps (a recorder and a viewer) that the bus offers every message
    as one: ``bus.recorder`` holds it in their place."""

    def __init__(self, taps: list[Any]) -> None:
        self.taps = list(taps)

    def wants(self, topic: str) -> bool:
        return any(t.wants(topic) for t in self.taps)

    def tap(self, publisher: Any, topic: str) -> Callable[[Any], None] | None:
        offers = [f for f in (t.tap(publisher, topic) for t in self.taps) if f is not None]
        if len(offers) <= 1:
            return offers[0] if offers else None

        def offer(msg: Any) -> None:
            for each in offers:
                each(msg)
        return offer

    def slack_sender(self) -> Callable[[int], None]:
        """Every tap's :meth:`ProcessRecorder.slack_sender`, as one."""
        senders = [t.slack_sender() for t in self.taps if hasattr(t, 'slack_sender')]

        def send_in_slack(slack_ns: int) -> None:
            for each in senders:
                each(slack_ns)
        return send_in_slack
