"""``ros2 run pmlsm_sim composed --axes axis1 axis2 axis3 [--without NODE ...] --ros-args --params-file P``.

Every node of the graph (sim, one axis node per axis, identifier, coordinator) in one
process on one executor (rclpy's EventsExecutor, spun with finite timeouts): no
inter-process hops, so lockstep runs several times faster. Parameters come from the same
file as for separate processes (each node picks its own section by node name).

The control topics (drive state, current commands, setpoint, estimates, status) are handed
from node to node in-process (:mod:`pmlsm_msgs_py.runtime.intra`) while no other process subscribes
to them; ``--no-intra-process`` sends everything through DDS as between processes.
"""
from __future__ import annotations

import argparse
import sys
import time

from pmlsm_axis.axis_node import AxisNode
from pmlsm_coordinator.coordinator_node import CoordinatorNode
from pmlsm_identification.identifier_node import IdentifierNode
from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.runtime.main import run_nodes
from pmlsm_msgs_py.runtime.scheduling import RealtimeRequest, SchedulingError
from pmlsm_sim.sim_node import SimNode


COORDINATOR_GRACE_S = 10.0     # s after the sim finished (pmlsm launch passes its own, also 10 s by default)


class RunEnd:
    """``done(nodes)`` for :func:`run_nodes`: the composed run has ended when the sim and the
    coordinator (those of them that run here) have finished, or when the coordinator has not
    within :data:`COORDINATOR_GRACE_S` of the sim, as the launcher gives a coordinator
    process of its own. The coordinator then logs why and its summary says it was stopped."""

    def __init__(self, names: list[str], grace_s: float = COORDINATOR_GRACE_S, clock=time.monotonic) -> None:
        self.names, self.grace_s, self.clock = names, grace_s, clock
        self.sim_done_at: float | None = None

    def __call__(self, nodes: list) -> bool:
        finishers = {name: node for name, node in zip(self.names, nodes) if name in ('sim', 'coordinator')}
        if not finishers or all(node.finished for node in finishers.values()):
            return bool(finishers)
        sim, coordinator = finishers.get('sim'), finishers.get('coordinator')
        if sim is None or coordinator is None or not sim.finished:
            return False
        if self.sim_done_at is None:
            self.sim_done_at = self.clock()
        if self.clock() - self.sim_done_at <= self.grace_s:
            return False
        coordinator.get_logger().error(coordinator.unfinished_reason(self.grace_s))
        return True


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='composed', description=__doc__.splitlines()[0])
    parser.add_argument('--axes', nargs='+', required=True, help='axis names (one axis node each)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--drive-bridge', action='store_true', help="the CANopen drive bridge in the sim's place "
                        '(its parameters: drives, can_interface, can_channel, node_ids)')
    parser.add_argument('--no-intra-process', dest='intra_process', action='store_false',
                        help='send the control topics through DDS even between the nodes of this process')
    parser.add_argument('--without', nargs='+', default=[], metavar='NODE',
                        help='leave these nodes out (they run as processes of their own): sim, identifier, '
                             'coordinator or axis names')
    parser.add_argument('--trust-outside-writers', action='store_true',
                        help='take the topics these nodes write from writers in other processes too (by default '
                             'refused per message where every writer of the topic is here; for tests that inject '
                             'messages to check the nodes\' own refusals)')
    parser.add_argument('--record', metavar='BAG', help='record the graph in this process into the bag directory '
                        'BAG (the control path stays in-process; see pmlsm_msgs_py.recording.tap)')
    parser.add_argument('--coordinator-grace-s', type=float, default=COORDINATOR_GRACE_S, metavar='S',
                        help='how long the coordinator may take to finish after the sim, s (default %(default)s)')
    parser.add_argument('--record-topics', nargs='+', metavar='TOPIC', default=[],
                        help='with --record: the topics to record (default: every topic of the graph)')
    parser.add_argument('--view', metavar='HOST:PORT', help='stream the graph to Foxglove from this process '
                        '(a WebSocket server on HOST:PORT; see pmlsm_sim.view)')
    parser.add_argument('--view-rate', type=float, default=None, metavar='HZ',
                        help='with --view: messages per topic and second (0: every message; default 100)')
    parser.add_argument('--freeze-at', action='append', default=[], metavar='TICK:MS',
                        help='real time, fault injection for tests: stop the control thread MS ms right after '
                             'its TICK-th tick, as a stall of the process would (repeatable)')
    return parser


def _checked_options(parser: argparse.ArgumentParser,
                     opts: argparse.Namespace) -> tuple[dict[int, float], tuple[str, int] | None]:
    """The freezes asked for (tick -> s) and where to stream to; a bad option ends the
    process through ``parser.error`` (one line, exit 2)."""
    freeze: dict[int, float] = {}
    for item in opts.freeze_at:
        tick, _, ms = item.partition(':')
        try:
            if int(tick) < 1 or not 0 < float(ms) <= 10_000:
                raise ValueError
        except ValueError:
            parser.error(f'--freeze-at {item}: expected TICK:MS with TICK >= 1 and 0 < MS <= 10000')
        freeze[int(tick)] = float(ms) / 1e3
    if opts.record and not opts.intra_process:
        parser.error('--record records the in-process delivery; it needs intra-process delivery')
    if opts.view and not opts.intra_process:
        parser.error('--view taps the in-process delivery; it needs intra-process delivery')
    view_at: tuple[str, int] | None = None
    if opts.view:
        host, _, port = opts.view.rpartition(':')
        if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            parser.error(f'--view {opts.view}: expected HOST:PORT, PORT in [0, 65535]')
        view_at = (host, int(port))
        # deferred: the viewer's modules are loaded only by a process that streams
        from pmlsm_sim.view.options import view_problem
        from pmlsm_sim.view.tap import DEFAULT_RATE_HZ  # deferred: as above
        problem = view_problem(int(port), DEFAULT_RATE_HZ if opts.view_rate is None else opts.view_rate, '--view-')
        if problem:
            parser.error(problem)
    return freeze, view_at


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    own = argv[:len(argv) - len(ros_args)]
    parser = _parser()
    opts = parser.parse_args(own)
    freeze, view_at = _checked_options(parser, opts)
    known = ['sim', *opts.axes, 'identifier', 'coordinator']
    for name in opts.without:
        if name not in known:
            parser.error(f'--without {name}: no such node; nodes: {", ".join(known)}')
    drive_side: type = SimNode
    if opts.drive_bridge:
        # deferred: the CANopen stack, only for a graph on the drive bridge
        from pmlsm_sim.canopen.bridge_node import DriveBridgeNode
        drive_side = DriveBridgeNode
    makers = {'sim': lambda: drive_side('sim'), 'identifier': lambda: IdentifierNode('identifier'),
              'coordinator': lambda: CoordinatorNode('coordinator'),
              **{a: (lambda a=a: AxisNode(a)) for a in opts.axes}}
    names = [n for n in known if n not in opts.without]
    factories = [makers[n] for n in names]

    done = RunEnd(names, grace_s=opts.coordinator_grace_s)
    recorder = None
    if opts.record or view_at:
        from pmlsm_msgs_py.recording.tap import ProcessRecorder, TapSet  # deferred: recording, only with --record
        wanted = opts.record_topics or topics.graph_topics(opts.axes)

        def recorder():
            taps = [ProcessRecorder(opts.record, wanted)] if opts.record else []
            if view_at:
                from pmlsm_sim.view.tap import DEFAULT_RATE_HZ, ViewTap  # deferred: the viewer's tap, only with --view
                rate = DEFAULT_RATE_HZ if opts.view_rate is None else opts.view_rate
                taps.append(ViewTap(topics.graph_topics(opts.axes), *view_at, rate))
            return taps[0] if len(taps) == 1 else TapSet(taps)
    try:
        request = RealtimeRequest.from_environ()
    except SchedulingError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    # With nodes in other processes (--without) the graph's 1 kHz work crosses DDS every
    # sample; the control loop and its scheduling are for the graph composed whole (with
    # them, such a graph lost an axis process's commands to the watchdog within 10-250
    # samples on this 2-core machine): it spins as a node process of its own does.
    # Every writer of the topics these nodes write is here, but for the fault reports of the
    # nodes left out: a message of those topics from another process is refused.
    shared = None if opts.trust_outside_writers else ([topics.FAULTS] if opts.without else [])
    return run_nodes(factories, ['composed', *ros_args], executor_kind=opts.executor, done=done, names=names,
                     intra_process=opts.intra_process, recorder=recorder, freeze=freeze,
                     realtime_request=None if opts.without else request, shared_topics=shared)


if __name__ == '__main__':
    raise SystemExit(main())
