"""The viewer process behind a composed graph's in-process tap (:class:`.tap.ViewTap`).

:class:`.tap.ViewTap` is the control thread's side (:class:`pmlsm_msgs_py.recording.tap.ProcessRecorder`'s
tap, lossy and decimated): each publisher hands it its messages, it keeps the values of one
message per topic every 1 / ``rate_hz`` s (every message at full rate; the faults topic
always), and every 5 ms writes what it kept to a pipe that never blocks the publisher (what
the viewer process has not taken past the high water is dropped, never waited for).

:func:`main` is the viewer process (``python -m pmlsm_sim.view.sink CONFIG``), at nice 10
(:data:`.tap.VIEWER_NICE`, set by the tap when it starts the process): it encodes the CDR
(:func:`pmlsm_msgs_py.recording.writer_process.wire_encoder`), streams it through the
:class:`.bridge.FoxgloveBridge` and answers Foxglove's parameter requests through a ROS node
of its own (the nodes' parameter services are not on the control path).
"""
from __future__ import annotations

import contextlib
import ctypes
import json
import os
import pickle
import signal
import sys
import threading
import time
from typing import Any

import rclpy
from rclpy.node import Node

from pmlsm_msgs_py.recording.writer_process import wire_encoder
from pmlsm_msgs_py.recording.types import message_class
from pmlsm_sim.view.bridge import FoxgloveBridge, describe_when_known


def _spin(node: Any, stop: threading.Event) -> None:
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    while not stop.is_set() and rclpy.ok():
        executor.spin_once(timeout_sec=0.1)


#: How long the stream pauses after each batch while the graph is not described yet, s.
YIELD_UNTIL_DESCRIBED_S = 0.002


def main(argv: list[str] | None = None) -> int:
    """The viewer process of a :class:`ViewTap` (module docstring). It reads the pickled
    batches on stdin until the ``None`` that ends them or the pipe's end, then prints its
    counts as JSON (what :meth:`ProcessRecorder.close` reads)."""
    args = sys.argv[1:] if argv is None else argv
    config = json.loads(args[0])
    for sig in (signal.SIGINT, signal.SIGTERM):         # the graph's process decides when to stop
        signal.signal(sig, signal.SIG_IGN)
    parent = os.getppid()
    _die_with(parent)
    error = ''
    try:
        bridge = FoxgloveBridge(config['host'], config['port'])
    except Exception as exc:      # noqa: BLE001 - e.g. the port is taken: said, and the graph runs on
        reason = f'the Foxglove server could not start on {config["host"]}:{config["port"]}: {exc}'
        print(f'error: viewer: {reason}', file=sys.stderr, flush=True)
        print(json.dumps({'counts': {}, 'error': reason}), flush=True)
        _drain()
        return 0
    print(f'[viewer] Foxglove: open {bridge.url}', file=sys.stderr, flush=True)
    rclpy.init(args=['--ros-args', '--disable-rosout-logs'])
    node = Node('pmlsm_viewer', start_parameter_services=False)
    stop, described = threading.Event(), threading.Event()
    threads = [threading.Thread(target=_spin, args=(node, stop), daemon=True),
               threading.Thread(target=describe_when_known, args=(bridge, node, stop, 0.5, described), daemon=True)]
    for t in threads:
        t.start()
    encoders: dict[str, Any] = {}
    stream = sys.stdin.buffer
    try:
        while True:
            try:
                batch = pickle.load(stream)
            except (EOFError, pickle.UnpicklingError):      # the end, or the tap closed mid-batch
                break
            if batch is None:
                break
            for topic, values, stamp_ns, _sequence, description in batch:
                if description is not None:
                    bridge.add_topic(topic, description[0])
                    encoders[topic] = wire_encoder(message_class(description[0]))
                encoder = encoders.get(topic)
                if encoder is None:
                    continue
                try:
                    data = encoder(values)
                except Exception:         # noqa: BLE001 - a message DDS could not send either: not shown
                    continue
                bridge.log(topic, data, stamp_ns)
            # Let the other threads have the interpreter after each batch: the batches never
            # stop coming, and at the viewer's niceness beside busy CPUs the thread asking for
            # the graph's description (and the executor taking its answer) waited for the lock
            # so long that a run was described minutes late (a fresh clone beside two CPU hogs).
            time.sleep(0.0 if described.is_set() else YIELD_UNTIL_DESCRIBED_S)
    except Exception as exc:              # noqa: BLE001 - reported to the graph's process
        error = repr(exc)
    finally:
        stop.set()
        for t in threads:
            t.join(2.0)
        # The counts first (the graph's process waits 3 s for them), then the server's stop,
        # which sends every client a WebSocket close frame (os._exit below sends none).
        print(json.dumps({'counts': dict(bridge.logged), 'error': error}), flush=True)
        with contextlib.suppress(Exception):
            bridge.close()
    # Nothing is left to keep: end at once rather than wait for the server's and DDS's threads
    # to wind down (a viewer must never outlive the graph's stop).
    sys.stderr.flush()
    os._exit(0)  # contract: the standard library's exit without clean-up


def _die_with(parent: int) -> None:
    """Be killed when the graph's process ends, however it ends (Linux's PR_SET_PDEATHSIG):
    a viewer left behind would stay on the graph's domain."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG
    except OSError:
        return
    if os.getppid() != parent:            # the parent ended before the call took effect
        os._exit(0)  # contract: the standard library's exit without clean-up


def _drain() -> None:
    """Read stdin to its end (the tap's pipe must not fill while nothing streams)."""
    while sys.stdin.buffer.read(1 << 16):
        time.sleep(0)


if __name__ == '__main__':
    raise SystemExit(main())
