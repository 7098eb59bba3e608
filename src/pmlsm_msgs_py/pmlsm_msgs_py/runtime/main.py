"""A process of the bench's nodes from start to end: ``--help``, the lifecycle start, the
spin, the summaries, a clean shutdown on a signal (``run_nodes``, every node's main)."""
from __future__ import annotations

import faulthandler
import gc
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.graph_params import MANAGED_ENV
from pmlsm_msgs_py.runtime import intra, lifecycle, scheduling, writers
from pmlsm_msgs_py.runtime.parameters import check_overrides
from pmlsm_msgs_py.runtime.spinning import ACK_TIMEOUT_S, make_executor, spin_realtime, spin_until, wait_until_delivered


def write_summary(output_dir: str | Path, name: str, doc: dict, node: Node | None = None) -> Path | None:
    """Write ``<output_dir>/<name>_summary.json`` (nothing if ``output_dir`` is empty); with
    ``node``, also what it published per topic (``published``, :func:`intra.published`) and
    what it refused as another process's (``refused_from_outside``, :func:`intra.refused_from_outside`)."""
    if not output_dir:
        return None
    if node is not None:
        doc = {**doc, 'published': intra.published(node)}
        refused = intra.refused_from_outside(node)
        if refused:
            doc['refused_from_outside'] = refused
    path = Path(output_dir) / f'{name}_summary.json'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2) + '\n')
    return path


def help_asked(argv: Sequence[str]) -> bool:
    """``-h`` or ``--help`` among a node executable's own arguments (before ``--ros-args``)."""
    own = list(argv[:list(argv).index('--ros-args')]) if '--ros-args' in argv else list(argv)
    return any(a in ('-h', '--help') for a in own)


def node_help(factories: Sequence[Callable[[], Node]], argv: Sequence[str]) -> str:
    """What ``ros2 run <package> <node> --help`` prints (nothing is started): the usage, what
    each node is (its module's first paragraph) and where its parameters are described."""
    prog = Path(argv[0]).name if argv and not str(argv[0]).startswith('-') else 'node'
    lines = [f'usage: {prog} [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r __node:=NAME]]', '']
    for make in factories:
        module = sys.modules.get(getattr(make, '__module__', ''))
        doc = (module.__doc__ or '') if module is not None else ''
        first = ' '.join(doc.strip().split('\n\n')[0].split()) if doc.strip() else getattr(make, '__name__', '')
        lines.append(first.replace('``', ''))
    lines += ['', 'Every parameter a node declares (type, default, range, whether it may change while it runs) is in',
              "doc/parameter-reference.md, and on a running node: ros2 param describe <node> <name>. A graph is",
              'started by `pmlsm launch SCENARIO` or `ros2 launch pmlsm_sim bench.launch.py`, which write each',
              "node's parameter file and drive the lifecycle start."]
    return '\n'.join(lines)


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None, executor_kind: str = 'events',
              done: Callable[[Sequence[Node]], bool] | None = None, names: Sequence[str] | None = None,
              intra_process: bool = False, recorder: Callable[[], object] | None = None,
              realtime_request: scheduling.RealtimeRequest | None = None, freeze: dict[int, float] | None = None,
              shared_topics: Sequence[str] | None = None) -> int:
    """The Jazzy main(): init, build the nodes, spin, and always shut down cleanly.

    ``intra_process``: the nodes (of one process) hand their control topics to each other
    in-process (:mod:`pmlsm_msgs_py.runtime.intra`) instead of through DDS. ``shared_topics`` (with
    ``intra_process``): every writer of the graph is in this process but for these topics,
    so a DDS message of any other topic these nodes write is another process's and refused
    (:meth:`~pmlsm_msgs_py.runtime.intra.IntraProcessBus.close_to_outside_writers`). ``recorder`` (with
    ``intra_process``): builds an in-process recorder (:class:`pmlsm_msgs_py.recording.tap.ProcessRecorder`)
    that the bus offers every message before the first node is built; it is closed once the
    last node is destroyed, and its counts are printed.

    Real time (some node's ``mode`` is ``realtime``): :func:`spin_realtime`, with
    ``realtime_request`` (a node process of its own: default from ``PMLSM_RT_PRIORITY`` /
    ``PMLSM_RT_CPUS``; with intra-process delivery only when given: the composed graph's
    control loop) and the test hook ``freeze`` (:class:`pmlsm_msgs_py.runtime.realtime.RealtimeLoop`).

    A bad parameter at start-up (out of range, wrong type, unknown, or refused by the node)
    prints ``error: <reason naming the parameter>`` and returns 2. On SIGINT/SIGTERM each
    configured graph node's ``on_exit()`` runs before it is destroyed (the sim brings the axes to
    rest there), and the status is 0.

    SIGUSR1 writes every thread's Python stack to stderr (the node's log under the launcher),
    which is how the launcher shows where a node that does not finish is stuck."""
    argv = list(sys.argv if args is None else args)
    if help_asked(argv):
        print(node_help(factories, argv))
        return 0
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    stop: list[int] = []          # the signals received (SIGINT / SIGTERM only note the request)
    bus = _init(args, intra_process, shared_topics, recorder, stop)
    renamed = [a.split(':=', 1)[1] for a in argv if a.startswith('__node:=')]
    proc = _Process(labels=list(names) if names is not None else renamed[-1:] * len(factories))
    status = 0
    finished = False          # the run ended by itself (not a signal): let subscribers catch up
    try:
        graph = _build_and_configure(proc, factories, executor_kind, stop)
        realtime = any(getattr(n, 'mode', None) == 'realtime' for n in proc.nodes)
        # Everything built so far (modules, nodes, warmed-up kernels) lives for the whole run:
        # moved out of the collector's generations, a full collection during the 1 kHz loop
        # no longer walks it (without this, one took up to 12 ms at start-up, 12 samples).
        gc.collect()
        gc.freeze()
        if not proc.managed:
            lifecycle.bring_up(graph)

        def until() -> bool:          # a signal, every node shut down (lifecycle), or the run's end
            return (bool(stop) or (bool(graph) and all(n.shut_down for n in graph))
                    or (done is not None and done(proc.nodes)))
        if not stop and realtime and (realtime_request is not None or bus is None):
            spin_realtime(proc.executor, proc.nodes, until, bus,
                          realtime_request or scheduling.RealtimeRequest.from_environ(), freeze)
        elif not stop:
            spin_until(proc.executor, until, bus=bus, watch=proc.nodes[0] if proc.nodes else None)
        status = max((getattr(n, 'exit_status', 0) for n in proc.nodes), default=0)
        finished = not stop
    except (KeyboardInterrupt, ExternalShutdownException, _EndedBeforeTheStart):
        pass
    except RuntimeError as exc:
        # rclpy's EventsExecutor (7.1) turns a SIGINT or SIGTERM that lands while it calls into
        # Python into a pybind11 "Unable to convert call argument" RuntimeError (the pending
        # KeyboardInterrupt), or raises once the context is shut down under it: both are the
        # requested shutdown, not a failure.
        if rclpy.ok() and 'Unable to convert call argument' not in str(exc):
            raise
    except scheduling.SchedulingError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        status = 2
    except (ValueError, ParameterException, lifecycle.LifecycleError) as exc:   # a bad parameter at start-up
        starting = proc.starting
        where = f'{starting}: ' if starting and not str(exc).startswith(f'{starting}:') else ''
        print(f'error: {where}{exc}', file=sys.stderr, flush=True)
        status = 2
    finally:
        status = _tear_down(proc, bus, finished, status)
    return status


@dataclass
class _Process:
    """What :func:`run_nodes` holds while the process's nodes run."""

    labels: list[str]                           # the nodes' names, for the start-up errors
    nodes: list[Node] = field(default_factory=list)
    executor: Any = None
    starting: str = ''          # the node being built or configured (its name prefixes a start-up error)
    managed: bool = field(default_factory=lambda: os.environ.get(MANAGED_ENV) == 'managed')

    def label(self, i: int) -> str:
        return self.labels[i] if i < len(self.labels) else ''


def _init(args: list[str] | None, intra_process: bool, shared_topics: Sequence[str] | None,
          recorder: Callable[[], object] | None, stop: list[int]) -> intra.IntraProcessBus | None:
    """rclpy's init with the signals noted in ``stop``, and the in-process bus if asked for."""
    # SIGINT / SIGTERM only note the request: rclpy's own handlers raise KeyboardInterrupt
    # wherever Python happens to run, and inside a callback that C++ called (a service's,
    # under ``ros2 launch``'s Ctrl-C) that ended in std::terminate ("pybind11::error_already_set",
    # exit -6). The spin loop sees the note within DONE_CHECK_S and shuts down in order.
    if intra_process:
        intra.use_composed_profile()      # before the process's participant exists
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda signum, _frame: stop.append(signum))
        # An inherited blocked mask would keep them from ever arriving (see pmlsm's entry point).
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    bus = intra.enable(rclpy.get_default_context()) if intra_process else None
    if bus is not None and shared_topics is not None:
        bus.close_to_outside_writers(shared_topics)
    if bus is not None and recorder is not None:
        bus.recorder = recorder()
    return bus


def _build_and_configure(proc: _Process, factories: Sequence[Callable[[], Node]], executor_kind: str,
                         stop: list[int]) -> list[lifecycle.GraphNode]:
    """Build the nodes into ``proc``, add them to its executor and configure the graph's
    nodes; returns those. Their parameters are checked against the overrides given."""
    with lifecycle.built_unconfigured():
        for i, make in enumerate(factories):
            proc.starting = proc.label(i)
            proc.nodes.append(make())
    proc.starting = ''
    graph = [n for n in proc.nodes if isinstance(n, lifecycle.GraphNode)]
    proc.executor = make_executor(executor_kind)
    for node in proc.nodes:
        proc.executor.add_node(node)
    # The start (pmlsm_msgs_py.runtime.lifecycle): every node configured, then activated, the sim
    # last; by a manager in another process (its transitions come through the services
    # the executor serves here), or here.
    if proc.managed:
        if not _wait_until_configured(proc.executor, graph, stop):
            raise _EndedBeforeTheStart
    else:
        for i, node in enumerate(proc.nodes):
            if node in graph:
                proc.starting = proc.label(i)
                lifecycle.configure(node)
        proc.starting = ''
    for node in proc.nodes:
        if getattr(node, 'configured', True):      # a graph node's own parameters exist once configured
            check_overrides(node)
    return graph


def _tear_down(proc: _Process, bus: intra.IntraProcessBus | None, finished: bool, status: int) -> int:
    """Every configured graph node's ``on_exit``, the deliveries' wait (a run that ended by
    itself), the executor, the nodes, the bus and its recorder, rclpy: in that order. Returns
    the status, raised by a recorder that failed."""
    nodes, executor = proc.nodes, proc.executor
    for node in nodes:
        if isinstance(node, lifecycle.GraphNode) and node.configured:
            try:
                node.on_exit()
            except Exception as exc:          # never let one node's hook keep the others alive
                print(f'error: {node.get_name()} shutdown: {exc!r}', file=sys.stderr, flush=True)
    if finished:
        wait_until_delivered(nodes, ACK_TIMEOUT_S)
    if executor is not None and not executor.shutdown(timeout_sec=EXECUTOR_SHUTDOWN_S):
        # Before the nodes: the EventsExecutor keeps the rcl subscription of a node's
        # CheckedSubscription (a Waitable) until it lets go of the node. Where it has not
        # within the time, those subscriptions are left to the process's end (a node
        # process stopped by SIGTERM beside two CPU hogs was killed after 7 s, its summary
        # written, with an unbounded shutdown here).
        for node in nodes:
            writers.abandon(node)
    for node in nodes:
        node.destroy_node()
    if bus is not None:
        if bus.recorder is not None:
            status = max(status, _close_recorder(bus.recorder))
        intra.disable(rclpy.get_default_context())
    rclpy.try_shutdown()
    # Stopped: a further SIGINT (the terminal's and then ros2 launch's) is ignored from here
    # on, also while Python tears the C++ objects down (it raised there) or exits (-2).
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    return status


CONFIGURE_WAIT_S = 120.0     # a managed process's longest wait for its manager's configure, s
EXECUTOR_SHUTDOWN_S = 1.0    # how long the end of a process waits for its executor's callbacks, s


class _EndedBeforeTheStart(PmlsmError):
    """A managed process stopped (a signal, every node shut down) before its nodes were
    configured: it ends as on SIGINT, status 0."""


def _wait_until_configured(executor, graph: Sequence[Node], stop: list[int]) -> bool:
    """A managed process (:data:`~pmlsm_msgs_py.core.graph_params.MANAGED_ENV`): serve the
    lifecycle services until every node is configured (True), or a signal or a shutdown of
    every node ends the wait (False). A node that refused its configure stays unconfigured
    and answers (its state, a shutdown) until then. After CONFIGURE_WAIT_S without, raise
    what a node refused, else :class:`~pmlsm_msgs_py.runtime.lifecycle.LifecycleError`."""
    deadline = time.monotonic() + CONFIGURE_WAIT_S
    while not stop and rclpy.ok():
        if all(n.configured for n in graph):
            return True
        if all(n.shut_down for n in graph):
            return False
        if time.monotonic() > deadline:
            refused = next((n for n in graph if n.refusal is not None), None)
            if refused is not None:
                exc = refused.refusal
                raise exc if str(exc).startswith(f'{refused.get_name()}:') else ValueError(
                    f'{refused.get_name()}: {exc}')
            waiting = ', '.join(n.get_name() for n in graph if not n.configured)
            raise lifecycle.LifecycleError(
                f'{waiting}: not configured within {CONFIGURE_WAIT_S:g} s ({MANAGED_ENV}=managed: the nodes '
                'wait for a manager, e.g. pmlsm-lifecycle up)')
        executor.spin_once(timeout_sec=0.05)
    return False


def _close_recorder(recorder) -> int:
    """Close the in-process taps (:class:`pmlsm_msgs_py.recording.tap.ProcessRecorder`, or each of a
    ``TapSet``: a recorder and a viewer): finish the bag, print the counts (1 if one failed).
    A SIGINT or SIGTERM meanwhile waits until they are closed (a launcher stopping the process
    must not cut a bag's index short)."""
    masked = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)} \
        if threading.current_thread() is threading.main_thread() else {}
    status = 0
    try:
        for tap in getattr(recorder, 'taps', [recorder]):
            try:
                counts = tap.close()
            except RuntimeError as exc:
                print(f'error: {exc}', file=sys.stderr, flush=True)
                status = 1
                continue
            for topic, count in sorted(counts.items()):
                print(f'[{tap.label}] {topic}: {count} messages', flush=True)
            print(f'[{tap.label}] {tap.summary()}', flush=True)
    finally:
        for sig, handler in masked.items():
            signal.signal(sig, handler)
    return status
