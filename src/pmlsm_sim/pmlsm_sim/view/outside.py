"""``pmlsm view``: stream a running graph to Foxglove from a process of its own.

It subscribes through DDS to every graph topic it discovers (raw: the CDR bytes as they
arrive, deserialised only for the derived channels), best effort and keeping one message
(a reliable writer never waits for the viewer), decimated per topic to ``rate_hz``. A
composed graph then sends those topics through DDS as well, which costs its control thread
time: to view a composed graph, prefer ``pmlsm launch --composed --view`` (the in-process
tap, :mod:`.sink`).
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from pmlsm_msgs_py import topics
from pmlsm_msgs_py.recorder import message_class

from .bridge import Decimator, FoxgloveBridge, describe_when_known
from .tap import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_RATE_HZ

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
        self.decimator = Decimator(rate_hz)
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
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        streamed = sum(bridge.logged.values())
        bridge.close()
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'pmlsm view: streamed {streamed} messages; {node.decimator.dropped} not streamed (decimated)',
          file=sys.stderr)
    return 0


def add_arguments(parser) -> None:
    """The viewer's options (``pmlsm view`` and the ``viewer`` executable)."""
    parser.add_argument('--host', default=DEFAULT_HOST, help='address to listen on (default %(default)s: this '
                        'machine only)')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT, help='WebSocket port (default %(default)s; 0: '
                        'any free one)')
    rate = parser.add_mutually_exclusive_group()
    rate.add_argument('--rate', type=float, default=DEFAULT_RATE_HZ, metavar='HZ',
                      help='messages per topic and second sent to Foxglove (default %(default)g)')
    rate.add_argument('--full-rate', dest='rate', action='store_const', const=0.0, help='every message')
    parser.add_argument('--duration', type=float, default=None, metavar='S', help='stop after S seconds')
    parser.add_argument('--write-layout', metavar='FILE', help='write the Foxglove layout for --axes to FILE and '
                        'exit (the one installed, pmlsm_sim/view/pmlsm.foxglove-layout.json, is for axis1-axis3)')
    parser.add_argument('--axes', nargs='+', metavar='AXIS', default=['axis1', 'axis2', 'axis3'],
                        help='with --write-layout: the axis names (default %(default)s)')


def check_arguments(parser, args) -> None:
    if not 0 <= args.port <= 65535:
        parser.error(f'--port {args.port}: allowed 0-65535')
    if not (args.rate >= 0 and args.rate < float('inf')):
        parser.error(f'--rate {args.rate}: a number of messages per second >= 0 (0: every message)')
    if args.duration is not None and not args.duration > 0:
        parser.error(f'--duration {args.duration}: a time > 0 s')


def cli(argv: list[str] | None = None) -> int:
    """The ``viewer`` executable (``ros2 run pmlsm_sim viewer``; ``pmlsm launch --view``)."""
    import argparse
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
        from .layout import write
        write(Path(args.write_layout), args.axes)
        print(f'pmlsm view: Foxglove layout for {", ".join(args.axes)} written to {args.write_layout}',
              file=sys.stderr)
        return 0
    return main(args.host, args.port, args.rate, args.duration)

