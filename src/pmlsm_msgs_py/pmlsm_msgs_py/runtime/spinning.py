"""Spinning the bench's nodes: the executor, the loop that interleaves it with the
in-process bus, and the real-time loop (the control thread's policy, its CPUs and locked
memory, :mod:`pmlsm_msgs_py.runtime.scheduling`)."""
from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

from pmlsm_msgs_py.runtime import logrelay, outside_sender, realtime as rt, scheduling
from pmlsm_msgs_py.runtime.intra import IntraProcessBus
from pmlsm_msgs_py.runtime.watching import wall_timer

try:  # EventsExecutor is much faster in one process; it needs finite spin timeouts (design.md).
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover
    EventsExecutor = None


def make_executor(kind: str = 'events'):
    """An executor: ``events`` (rclpy.experimental.EventsExecutor) or ``single``."""
    if kind == 'events' and EventsExecutor is not None:
        return EventsExecutor()
    return SingleThreadedExecutor()


INTRA_SLICE_S = 0.02   # longest run of in-process deliveries before the executor gets a turn, s


DONE_CHECK_S = 0.05     # how often the loop asks done() while the executor runs a slice, s
SLICE_S = 0.5           # longest slice of the executor without an intra-process bus, s


def spin_until(executor, done: Callable[[], bool], timeout_sec: float = 0.05, bus: IntraProcessBus | None = None,
               watch: Node | None = None) -> None:
    """Spin until ``done()`` is true or rclpy shuts down.

    The executor runs in slices of ``timeout_sec`` (a finite timeout: EventsExecutor ignores
    signals and other processes without one); within a slice it dispatches events without
    returning to Python, which is much cheaper than one spin_once() per event. With a
    ``watch`` node (and no bus) the slices are SLICE_S long instead, and a wall timer on that
    node asks ``done()`` every DONE_CHECK_S and ends the slice at once when it is true: the
    same reaction for a tenth of the calls (see below for why calls count).

    With an intra-process ``bus`` the loop also runs its queued deliveries: while messages
    are queued it drains them (at most INTRA_SLICE_S at a time, then the executor dispatches
    what is ready: timers, services, messages from other processes); when the queue is empty
    it waits in the executor for the next event (a timer, a message from DDS), runs it and
    drains what it queued. That wait is ``spin_once``, not ``spin_until_future_complete``:
    rclpy 7.1's EventsExecutor keeps about 32 bytes for good on every call of the latter
    (measured: the same with a fresh, a done or a never-completed future; none with
    spin_once), which the real-time graph would otherwise pay once per 1 ms sample. Where it
    is still called it costs that twice a second with a ``watch`` node (about 5.5 MB a
    day), 20 times a second without one (2.3 MB an hour), and 50 times a second in a
    composed lockstep run, whose queue never empties (about 6 MB an hour).
    """
    never = Future()
    if bus is None and watch is not None:
        finished = Future()

        def check() -> None:
            if done() and not finished.done():
                finished.set_result(True)
        timer = wall_timer(watch, DONE_CHECK_S, check)
        try:
            while rclpy.ok() and not done():
                executor.spin_until_future_complete(finished, timeout_sec=SLICE_S)
        finally:
            timer.cancel()
            watch.destroy_timer(timer)
        return
    while rclpy.ok() and not done():
        if bus is None:
            executor.spin_until_future_complete(never, timeout_sec=timeout_sec)
        elif bus.pending:
            bus.drain(INTRA_SLICE_S)
            if bus.pending:
                executor.spin_until_future_complete(never, timeout_sec=0.0)
        else:
            executor.spin_once(timeout_sec=timeout_sec)


def _other_tasks() -> list[int]:
    """Thread ids of this process but the caller's, and of its child processes (the bag
    writer, the viewer), as /proc lists them."""
    me = threading.get_native_id()
    tids = []
    for task in Path('/proc/self/task').iterdir():
        tid = int(task.name)
        if tid != me:
            tids.append(tid)
        try:
            children = (task / 'children').read_text().split()
        except OSError:
            continue
        for pid in children:
            try:
                tids += [int(t.name) for t in Path(f'/proc/{pid}/task').iterdir()]
            except OSError:
                pass
    return tids


def take_realtime(nodes: Sequence[Node], request: scheduling.RealtimeRequest, control: Sequence[int],
                  others: Sequence[int], threaded_log: bool = True):
    """Real time: every node logs through a :class:`~pmlsm_msgs_py.runtime.logrelay.LogRelay`
    (``threaded_log``: from a thread of its own; else the caller gives its
    ``write_in_slack`` to the real-time loop), every
    other thread of the process (and its children) moves to the others' CPUs, and the
    calling thread becomes the control thread (:func:`~pmlsm_msgs_py.runtime.scheduling.make_realtime`).
    Returns (the relay, what was obtained); the obtained is handed to every node that has a
    ``scheduling`` attribute (the sim reports it), a warning line printed if something was
    refused."""
    # A control thread waiting for the interpreter (the log relay's Python, rclpy's caller
    # lookup) gets it within 0.2 ms instead of the default 5 ms.
    sys.setswitchinterval(0.0002)
    relay = logrelay.LogRelay(threaded=threaded_log)
    for node in nodes:
        deferred = relay.wrap(node.get_logger())
        node.get_logger = lambda deferred=deferred: deferred
    for tid in _other_tasks():
        try:
            os.sched_setaffinity(tid, set(others))
        except OSError:                  # a thread that ended meanwhile
            pass
    got = scheduling.make_realtime(request, control, others)
    line = scheduling.warning_line(got)
    if line is not None:
        print(line, file=sys.stderr, flush=True)
    for node in nodes:
        if hasattr(node, 'scheduling'):
            node.scheduling = got
    return relay, got


def spin_realtime(executor, nodes: Sequence[Node], done: Callable[[], bool], bus: IntraProcessBus | None,
                  request: scheduling.RealtimeRequest, freeze: dict[int, float] | None = None) -> None:
    """Spin a real-time process until ``done()``: the calling thread becomes the control
    thread (:func:`take_realtime`). Composed (a ``bus``): it runs a
    :class:`~pmlsm_msgs_py.runtime.realtime.RealtimeLoop` (the drives' tick source: every node with a
    ``tick_source`` attribute gets it) that serves ``executor`` between samples. A node
    process of its own: it spins ``executor`` as :func:`spin_until` does."""
    if bus is None and scheduling.ENV_PRIORITY not in os.environ:
        # A node process of its own asks for real-time scheduling only when told to (the
        # launcher tells one process per node; a node split off a composed graph is not).
        spin_until(executor, done, watch=nodes[0] if nodes else None)
        return
    control, others = scheduling.split_cpus(request, sorted(os.sched_getaffinity(0)), composed=bus is not None)
    relay, got = take_realtime(nodes, request, control, others, threaded_log=bus is None)
    try:
        if bus is None:
            spin_until(executor, done, watch=nodes[0] if nodes else None)
            return
        # The log lines and the in-process recorder's (or viewer's) batches go out in the
        # samples' slack, on the control thread: no other Python thread runs beside it but
        # the writer of the messages for readers outside the process, which holds the
        # interpreter lock only between its writes (outside_sender.OutsideSender).
        sender = getattr(bus.recorder, 'slack_sender', None)
        bus.outside = outside_sender.OutsideSender()
        bus.outside.start(lambda: scheduling.take_helper_thread(got, others))
        loop = rt.RealtimeLoop(bus, lambda timeout_s: executor.spin_once(timeout_sec=timeout_s), freeze=freeze,
                               slack_work=[relay.write_in_slack, bus.outside.send_in_slack,
                                           *([sender()] if sender is not None else [])])
        for node in nodes:
            if hasattr(node, 'tick_source'):
                node.tick_source = loop
        loop.run(lambda: not rclpy.ok() or done())
    finally:
        if bus is not None and bus.outside is not None:
            outside, bus.outside = bus.outside, None     # from here on written inside the publish
            outside.close(flush=rclpy.ok())              # the last messages for outside readers
            if outside.stuck or outside.errors:
                print(f'pmlsm: outside readers\' writer: {outside.errors} write(s) raised '
                      f'({outside.first_error or "none"}){"; still in a write at exit" if outside.stuck else ""}',
                      file=sys.stderr, flush=True)
        relay.close()
        if relay.failed or relay.dropped:
            print(f'pmlsm: log relay: {relay.failed} line(s) not written ({relay.first_error}), '
                  f'{relay.dropped} dropped', file=sys.stderr, flush=True)


ACK_TIMEOUT_S = 5.0   # longest wait at exit for subscribers (a recorder) to acknowledge, s


def wait_until_delivered(nodes: Sequence[Node], timeout_s: float) -> bool:
    """Wait (at most ``timeout_s`` in all) until every reliable publisher of ``nodes`` has its
    messages acknowledged by the subscribers still matched, so a process that exits does not
    take the last samples a slower subscriber (the recorder) has not read yet with it.
    Returns whether everything was acknowledged in time."""
    deadline = time.monotonic() + timeout_s
    try:
        for node in nodes:
            for publisher in node.publishers:
                left = deadline - time.monotonic()
                if left <= 0 or not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    return False
    except Exception:          # context already shut down (a signal): nothing left to wait for
        return False
    return True
