"""``pmlsm view``: stream a running graph to Foxglove from a process of its own.

It subscribes through DDS to every graph topic it discovers (raw: the CDR bytes as they
arrive, deserialised only for the derived channels), best effort and keeping one message
(a reliable writer never waits for the viewer), decimated per topic to ``rate_hz``. A
composed graph then sends those topics through DDS as well, which costs its control thread
time: to view a composed graph, prefer ``pmlsm launch --composed --view`` (the in-process
tap, :mod:`.sink`).
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.recording.types import message_class
from pmlsm_sim.view.bridge import FoxgloveBridge, describe_when_known
from pmlsm_sim.view.layout import write
from pmlsm_sim.view.options import add_arguments, check_arguments
from pmlsm_sim.view.tap import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_RATE_HZ, view_decimator

VIEW_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Topics kept reliable (few, and none may be missed): the faults, with their own QoS.
DISCOVERY_S = 0.5          # how often new topics are looked for, s


def is_graph_topic(name: str) -> bool:
    return name == topics.CLOCK or name.startswith(topics.NAMESPACE + '/')


class ViewerNode(Node):
    """Subscribes to the graph's topics as they appear and streams them to ``bridge``."""

    def __init__(self, bridge: FoxgloveBridge, rate_hz: float) -> None:
        super().__init__('pmlsm_viewer', start_parameter_services=False)
        self.bridge = bridge
        self.decimator = view_decimator(rate_hz)
        self._viewed: dict[str, object] = {}
        self.create_timer(DISCOVERY_S, self.on_discovery)

    def on_discovery(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._viewed or not is_graph_topic(name) or len(types) != 1:
                continue
            cls = message_class(types[0])
            qos = topics.FAULTS_QOS if name == topics.FAULTS else VIEW_QOS
            self.bridge.add_topic(name, types[0])
            self._viewed[name] = self.create_subscription(
                cls, name, lambda data, topic=name: self.on_message(topic, data), qos, raw=True)

    def on_message(self, topic: str, data: bytes) -> None:
        now = time.time_ns()
        if self.decimator.keep(topic, now):
            self.bridge.log(topic, data, now)


def main(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, rate_hz: float = DEFAULT_RATE_HZ,
         duration_s: float | None = None) -> int:
    """Stream until Ctrl-C (or ``duration_s``); returns the exit status."""
    try:
        bridge = FoxgloveBridge(host, port)
    except Exception as exc:      # noqa: BLE001 - e.g. the port is taken
        print(f'pmlsm view: the Foxglove server could not start on {host}:{port}: {exc}', file=sys.stderr)
        return 1
    rclpy.init(args=['--ros-args', '--disable-rosout-logs'])
    node = ViewerNode(bridge, rate_hz)
    stop = threading.Event()
    describer = threading.Thread(target=describe_when_known, args=(bridge, node, stop), daemon=True)
    print(f'pmlsm view: Foxglove: open {bridge.url} (Ctrl-C stops)', file=sys.stderr, flush=True)
    executor = rclpy.executors.MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    describer.start()
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while rclpy.ok() and (end is None or time.monotonic() < end):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:               # noqa: BLE001 - re-raised unless the context was shut down
        # Ctrl-C inside spin_once: rclpy's handler shut the context down while the executor
        # was making its wait's timer (RCLError "the given context is not valid"; a fresh
        # clone's make test saw it once): a stop, not an error. Anything else still raises.
        if rclpy.ok():
            raise
    finally:
        stop.set()
        streamed = sum(bridge.logged.values())
        bridge.close()
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'pmlsm view: streamed {streamed} messages; {node.decimator.dropped} not streamed (decimated)',
          file=sys.stderr)
    return 0


def cli(argv: list[str] | None = None) -> int:
    """The ``viewer`` executable (``ros2 run pmlsm_sim viewer``; ``pmlsm launch --view``)."""
    parser = argparse.ArgumentParser(prog='viewer', description=__doc__.splitlines()[0])
    add_arguments(parser)
    argv = list(sys.argv[1:] if argv is None else argv)
    own = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    args = parser.parse_args(own)
    check_arguments(parser, args)
    return run(args)


def run(args) -> int:
    """``--write-layout``, or stream (the checked arguments of :func:`add_arguments`)."""
    if args.write_layout:
        try:
            write(Path(args.write_layout), args.axes)
        except OSError as exc:
            print(f'pmlsm view: --write-layout {args.write_layout}: cannot write it: {exc.strerror or exc}',
                  file=sys.stderr)
            return 2
        print(f'pmlsm view: Foxglove layout for {", ".join(args.axes)} written to {args.write_layout}',
              file=sys.stderr)
        return 0
    return main(args.host, args.port, args.rate, args.duration)

