"""Shared ROS glue of the bench's nodes: parameter declaration, spinning, main().

Nothing here knows the control maths; it only turns dataclass configs into declared,
validated parameters and runs nodes the Jazzy way.
"""
from __future__ import annotations

import dataclasses
import faulthandler
import gc
import json
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from . import spec
from . import intra
from . import lifecycle
from . import realtime as rt
from . import writers
from .errors import PmlsmError
from .graph_params import MANAGED_ENV
from .intra import IntraProcessBus

try:  # EventsExecutor is much faster in one process; it needs finite spin timeouts (design.md).
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover
    EventsExecutor = None

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


def declare(node: Node, name: str, default: object, description: str, *, read_only: bool = False,
            low: float | None = None, high: float | None = None, array_type: int | None = None) -> object:
    """Declare one parameter with a descriptor (type, range, description, read-only); return its value."""
    desc = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if array_type is not None:
        desc.type = array_type
    elif type(default) in _TYPES:
        desc.type = _TYPES[type(default)]
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(min(high, 2**62)), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    if isinstance(default, list) and not default and array_type is not None:
        # rclpy would take [] for a byte array and then refuse a given list of another type:
        # declare the type alone, which leaves the parameter unset unless it is given.
        value = node.declare_parameter(name, rclpy.parameter.Parameter.Type(array_type), desc).value
        return [] if value is None else value
    return node.declare_parameter(name, default, desc).value


def declare_config(node: Node, prefix: str, config: object, skip: Iterable[str] = ()) -> dict[str, object]:
    """Declare every scalar field of a dataclass config as ``prefix.field``; return the values.

    Everything comes from the fields' declarations (:mod:`pmlsm_msgs_py.spec`), written once:
    description (with unit and range), range, and read-only unless the field is ``live``."""
    declared = spec.specs(type(config))
    descriptions = spec.descriptions(type(config))
    ranges = spec.ranges(type(config))
    values = {}
    for f in dataclasses.fields(config):
        if f.name in skip:
            continue
        default = getattr(config, f.name)
        if isinstance(default, tuple):
            continue
        name = f'{prefix}.{f.name}' if prefix else f.name
        low, high = ranges.get(f.name, (None, None))
        live = f.name in declared and declared[f.name][0].live
        values[f.name] = declare(node, name, default, descriptions.get(f.name, f'{type(config).__name__}.{f.name}'),
                                 read_only=not live, low=low, high=high)
    return values


def declare_field(node: Node, cls: type, field: str, name: str | None = None) -> object:
    """Declare one field of the config dataclass ``cls`` as the parameter ``name`` (default:
    the field's name), from its declaration (default, description, range, live); return the
    value (for a node that takes a few fields of a shared config, e.g. the supervision)."""
    declared, kind = spec.specs(cls)[field]
    name = name or field
    value = declare(node, name, getattr(cls(), field), spec.descriptions(cls)[field],
                    read_only=not declared.live, low=declared.low, high=declared.high)
    # ROS checks a number's range; a string's choices are checked here (``mode: lockstp``).
    return spec.check_value(declared, kind, name, value, ValueError)


_AXIS_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


def declare_axes(node: Node) -> list[str]:
    """Declare ``axes``, the graph's axis names in ring order (read-only); return them."""
    axes = list(declare(node, 'axes', ['axis1', 'axis2', 'axis3'], 'axis names, in ring order (the coupling '
                        'pairs each with the next, the last with the first)', read_only=True,
                        array_type=ParameterType.PARAMETER_STRING_ARRAY))
    if len(axes) < 2 or len(set(axes)) != len(axes) or not all(_AXIS_NAME.fullmatch(a) for a in axes):
        raise ValueError(f'axes = {axes!r}: at least two distinct names, each a letter then letters, digits or _ '
                         '(they name topics and parameters)')
    return axes


#: The per-axis catalogue models the identifier and the coordinator are given alike.
NOMINAL_MODELS = {
    'nominal_mass_kg': (5.0, 'per axis, the catalogue (nominal) mover mass M_i: what the estimates are compared '
                        'with and what stands for them until a first one is accepted, kg'),
    'nominal_friction_Nspm': (15.0, 'per axis, the catalogue (nominal) viscous friction B_i: what the estimates '
                              'are compared with and what stands for them until a first one is accepted, N*s/m')}


def declare_nominal_models(node: Node, n_axes: int) -> tuple[list[float], list[float]]:
    """Declare ``nominal_mass_kg`` and ``nominal_friction_Nspm`` (one finite value > 0 per
    axis, read-only); return them. Raises ValueError naming the parameter."""
    out = []
    for name, (default, description) in NOMINAL_MODELS.items():
        values = [float(v) for v in declare(node, name, [default] * n_axes, description, read_only=True,
                                            array_type=ParameterType.PARAMETER_DOUBLE_ARRAY)]
        if len(values) != n_axes or not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f'{name} = {values!r}: need {n_axes} finite values > 0, one per axis')
        out.append(values)
    return out[0], out[1]


def declare_fields(node: Node, prefix: str, fields: dict[str, tuple[object, str, float | None, float | None]],
                   read_only: bool = False) -> dict[str, object]:
    """Declare ``prefix.name`` for every ``name: (default, description, low, high)`` of
    ``fields`` (a group a pure module describes, e.g. the reference); return the values."""
    return {name: declare(node, f'{prefix}.{name}', default, description, read_only=read_only, low=low, high=high)
            for name, (default, description, low, high) in fields.items()}


def config_from_parameters(node: Node, prefix: str, cls: type, base: object | None = None,
                           overrides: dict[str, object] | None = None) -> object:
    """Build ``cls`` from the node's current ``prefix.*`` parameters (plus ``overrides``)."""
    base = base if base is not None else cls()
    kwargs = {}
    for f in dataclasses.fields(cls):
        name = f'{prefix}.{f.name}' if prefix else f.name
        if node.has_parameter(name):
            kwargs[f.name] = node.get_parameter(name).value
    kwargs.update(overrides or {})
    return dataclasses.replace(base, **kwargs)


def validating_callback(node: Node, apply: Callable[[dict[str, object]], None]) -> Callable:
    """An on-set-parameters callback that refuses non-finite numbers and any set ``apply``
    raises ValueError for (its message is the reason); the node stays as it was."""
    def callback(params: Sequence[rclpy.parameter.Parameter]) -> SetParametersResult:
        changes = {}
        for p in params:
            if isinstance(p.value, float) and not math.isfinite(p.value):
                return SetParametersResult(successful=False, reason=f'{p.name}: non-finite value {p.value}')
            changes[p.name] = p.value
        try:
            apply(changes)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(callback)
    return callback


def check_overrides(node: Node) -> None:
    """Refuse parameters given to ``node`` (parameter file, ``-p``) that it does not declare:
    a misspelt field would otherwise be ignored without a word. Raises ValueError naming them."""
    overrides = getattr(node, '_parameter_overrides', {}) or {}   # contract: rclpy's (no public accessor)
    unknown = sorted(name for name in overrides if not node.has_parameter(name))
    if unknown:
        raise ValueError(f'{node.get_name()}: unknown parameter(s) {", ".join(unknown)}; declared: '
                         f'{", ".join(sorted(node.list_parameters([], 0).names))}')


def wall_timer(node: Node, period_s: float, callback: Callable[[], None]):
    """A timer on the steady (wall) clock, whatever ``use_sim_time`` says: for time-outs that
    must fire while sim time stands still (lockstep waits)."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class FirstSampleGate:
    """Lockstep start-up across hosts: hold a node's answer to the first sample until its
    writer on ``topic`` has matched every reader discovered there (and at least
    ``at_least``), for at most ``wait_s`` (then go on and log it). ``matched`` returns how
    many readers the writer has matched (its publisher's ``get_subscription_count``).

    The sim starts once it has *discovered* every reader and writer, which across hosts can
    come before a writer has matched its readers; a message of sample 0 sent then is lost
    (volatile QoS) and the lockstep time-outs fire. :meth:`open` is polled by the node (its
    20 ms wait timer) while it holds the sample.

    The readers waited for are those discovered at the first poll (the graph's, started
    before motion): a reader that comes later (a viewer, ``ros2 topic echo``) is not waited
    for. Counted at every poll, a viewer discovered while the gate waited for a slow match
    kept the first setpoint back until it matched too, up to ``wait_s``, and an axis took the
    coordinator for lost."""

    def __init__(self, node: Node, matched: Callable[[], int], topic: str, at_least: int = 1,
                 wait_s: float | None = None) -> None:
        from .protocol import START_MATCH_S
        wait_s = START_MATCH_S if wait_s is None else wait_s
        self.node, self.matched, self.topic = node, matched, topic
        self.at_least, self.wait_s = at_least, wait_s
        self.passed = False
        self._since: float | None = None
        self._need: int | None = None

    def open(self) -> bool:
        """Whether the first sample may go now (True from then on)."""
        if self.passed:
            return True
        if self._need is None:
            self._need = max(self.at_least, self.node.count_subscribers(self.topic))
        need = self._need
        matched = self.matched()
        now = time.monotonic()
        self._since = self._since if self._since is not None else now
        if matched < need and now - self._since < self.wait_s:
            return False
        if matched < need:
            self.node.get_logger().warning(f'{self.topic}: the writer matched {matched} of {need} readers within '
                                           f'{self.wait_s} s; sending the first sample anyway')
        self.passed = True
        return True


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


def keep_clock_fixed(node: Node) -> None:
    """Refuse a change of rclpy's own ``use_sim_time`` while the node runs: the graph's time
    is fixed at start (lockstep: the samples' stamps; real time: the wall clock), and a
    switch to /clock in a real-time run froze the drives (as issue 27 reports: accepted on
    /sim, the launcher gave up after 180 s). A value given at start (a parameter file) still applies;
    everything else is left to the node's other callbacks."""
    def callback(params: Sequence[rclpy.parameter.Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == 'use_sim_time' and p.value != node.get_parameter('use_sim_time').value:
                return SetParametersResult(successful=False, reason=(
                    'use_sim_time: fixed while the node runs (the graph keeps the clock it started with); '
                    'start the run again to change it'))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(callback)


def declare_run_id(node: Node) -> str:
    """Declare ``run_id`` (read-only): the id of the run the node belongs to, which it sends in
    every message and requires of every message it takes (:mod:`pmlsm_msgs_py.protocol`)."""
    from .protocol import check_run_id
    return check_run_id(declare(node, 'run_id', '', 'id of the run (handed out by the launcher): sent in every '
                                "message's frame_id and required of every message taken; empty: a node started by "
                                'hand, which takes only messages without one', read_only=True))


class WriterWatch:
    """One writer per control topic: every ``period_s`` of wall time, count the writers of each
    of ``topics`` (the control topics a node reads); a second one (another run on the same
    domain, a stray tool, a misconfigured bridge) latches :attr:`foreign` and calls
    ``on_foreign(topic, endpoints)`` once, naming the writers that came after the first.

    The latch is cleared by :meth:`reset`, which refuses while the second writer is still
    there; with ``on_clear`` it clears itself once the second writer has gone, and calls it
    (for a node that only reports and has no reset service of its own).

    A topic whose messages are judged one by one before any callback (the composed graph's,
    whose every writer is in its process: :meth:`intra.IntraProcessBus.refuses_outside`; a
    node process's, which takes only the run's announced writers: :mod:`pmlsm_msgs_py.writers`)
    records a writer it refuses (:attr:`events`, with ``refused_per_message``) and logs it
    once, but latches nothing: nothing it sent was applied, and the run goes on with its own
    writers' messages. Two admitted writers on one such topic are latched as above."""

    def __init__(self, node: Node, topics: Sequence[str], on_foreign: Callable[[str, list[str]], None],
                 period_s: float = 0.25, on_clear: Callable[[], None] | None = None) -> None:
        self.node, self.topics, self.on_foreign, self.on_clear = node, list(topics), on_foreign, on_clear
        self.foreign: dict | None = None          # {'topic', 'endpoints'} while latched
        self.events: list[dict] = []              # every detection, for the summary
        self._first: dict[str, bytes] = {}        # topic -> gid of its writer while it was alone
        self._refused: dict[str, set[bytes]] = {}   # closed topic -> the other writers recorded
        self.timer = wall_timer(node, period_s, self.check)

    @staticmethod
    def _name(info: object) -> str:
        ns = info.node_namespace.rstrip('/')
        gid = bytes(info.endpoint_gid).hex()[:16]
        return f'{ns}/{info.node_name} (gid {gid})'

    def writers(self, topic: str) -> list:
        return self.node.get_publishers_info_by_topic(topic)

    UNKNOWN = '_NODE_NAME_UNKNOWN_'     # what the graph says of a writer whose node is not known yet

    def check(self) -> None:
        if self.foreign is not None and self.on_clear is not None and self.reset():
            self.on_clear()
        if self.foreign is not None and any(self.UNKNOWN in e for e in self.foreign['endpoints']):
            self._name_again()
        for topic in self.topics:
            if self.node.count_publishers(topic) <= 1:
                if topic not in self._first:
                    infos = self.writers(topic)
                    if len(infos) == 1:
                        self._first[topic] = bytes(infos[0].endpoint_gid)
                continue
            bus = intra.bus_for(self.node.context)
            if bus is not None and bus.refuses_outside(topic):
                self._record_refused(topic, lambda gid, name, t=topic: bus.is_local(gid, name, t),
                                     'every writer of the topic is in this process')
                continue
            judge = writers.judges(self.node, topic)
            if judge is not None:
                self._record_refused(topic, lambda gid, _name, j=judge: j.admits(gid),
                                     "it is not one of the run's announced writers")
                if sum(judge.admits(bytes(i.endpoint_gid)) for i in self.writers(topic)) <= 1:
                    continue
                # Two admitted writers of a one-writer topic (a gid is not authenticated: a
                # forged participant prefix): latched below, as without the judge.
            if self.foreign is not None:
                continue
            infos = self.writers(topic)
            first = self._first.get(topic)
            others = [self._name(i) for i in infos if bytes(i.endpoint_gid) != first]
            if len(infos) <= 1 or not others:
                continue
            self.foreign = {'topic': topic, 'endpoints': others}
            self.events.append({'topic': topic, 'endpoints': others, 'writers': len(infos)})
            self.on_foreign(topic, others)

    def _record_refused(self, topic: str, is_own: Callable[[bytes, str], bool], why: str) -> None:
        """A foreign writer on a topic whose messages are judged one by one (``is_own(gid,
        node name)``: the composed graph's :meth:`intra.IntraProcessBus.is_local`, which tells
        this process's writers by their participant, so a namesake of a local node counts
        too; or the run's writers of :mod:`pmlsm_msgs_py.writers`): recorded once per writer."""
        seen = self._refused.setdefault(topic, set())
        infos = self.writers(topic)
        new = [i for i in infos if bytes(i.endpoint_gid) not in seen and self.UNKNOWN not in i.node_name
               and not is_own(bytes(i.endpoint_gid), f'{i.node_namespace.rstrip("/")}/{i.node_name}')]
        if not new:
            return
        seen.update(bytes(i.endpoint_gid) for i in new)
        names = [self._name(i) for i in new]
        self.events.append({'topic': topic, 'endpoints': names, 'writers': len(infos), 'refused_per_message': True})
        self.node.get_logger().warning(f'foreign writer on {topic}: {", ".join(names)}; its messages are refused '
                                       f'({why})')

    def _name_again(self) -> None:
        """The foreign writer was seen before its node's name: report it again once named."""
        topic = self.foreign['topic']
        first = self._first.get(topic)
        others = [self._name(i) for i in self.writers(topic) if bytes(i.endpoint_gid) != first]
        if others and others != self.foreign['endpoints'] and not any(self.UNKNOWN in e for e in others):
            self.foreign['endpoints'] = others
            self.events[-1]['endpoints'] = others
            self.on_foreign(topic, others)

    def describe(self) -> str:
        if self.foreign is None:
            return 'one writer per topic'
        return f'foreign writer on {self.foreign["topic"]}: {", ".join(self.foreign["endpoints"])}'

    def reset(self) -> bool:
        """Clear the latch unless a second writer is still there (then False)."""
        if self.foreign is None:
            return True
        if self.node.count_publishers(self.foreign['topic']) > 1:
            return False
        self.foreign = None
        return True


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


def take_realtime(nodes: Sequence[Node], request: rt.RealtimeRequest, control: Sequence[int],
                  others: Sequence[int], threaded_log: bool = True):
    """Real time: every node logs through a :class:`~pmlsm_msgs_py.realtime.LogRelay`
    (``threaded_log``: from a thread of its own; else the caller gives its
    ``write_in_slack`` to the real-time loop), every
    other thread of the process (and its children) moves to the others' CPUs, and the
    calling thread becomes the control thread (:func:`~pmlsm_msgs_py.realtime.make_realtime`).
    Returns (the relay, what was obtained); the obtained is handed to every node that has a
    ``scheduling`` attribute (the sim reports it), a warning line printed if something was
    refused."""
    # A control thread waiting for the interpreter (the log relay's Python, rclpy's caller
    # lookup) gets it within 0.2 ms instead of the default 5 ms.
    sys.setswitchinterval(0.0002)
    relay = rt.LogRelay(threaded=threaded_log)
    for node in nodes:
        deferred = relay.wrap(node.get_logger())
        node.get_logger = lambda deferred=deferred: deferred
    for tid in _other_tasks():
        try:
            os.sched_setaffinity(tid, set(others))
        except OSError:                  # a thread that ended meanwhile
            pass
    got = rt.make_realtime(request, control, others)
    line = rt.warning_line(got)
    if line is not None:
        print(line, file=sys.stderr, flush=True)
    for node in nodes:
        if hasattr(node, 'scheduling'):
            node.scheduling = got
    return relay, got


def spin_realtime(executor, nodes: Sequence[Node], done: Callable[[], bool], bus: IntraProcessBus | None,
                  request: rt.RealtimeRequest, freeze: dict[int, float] | None = None) -> None:
    """Spin a real-time process until ``done()``: the calling thread becomes the control
    thread (:func:`take_realtime`). Composed (a ``bus``): it runs a
    :class:`~pmlsm_msgs_py.realtime.RealtimeLoop` (the drives' tick source: every node with a
    ``tick_source`` attribute gets it) that serves ``executor`` between samples. A node
    process of its own: it spins ``executor`` as :func:`spin_until` does."""
    if bus is None and rt.ENV_PRIORITY not in os.environ:
        # A node process of its own asks for real-time scheduling only when told to (the
        # launcher tells one process per node; a node split off a composed graph is not).
        spin_until(executor, done, watch=nodes[0] if nodes else None)
        return
    control, others = rt.split_cpus(request, sorted(os.sched_getaffinity(0)), composed=bus is not None)
    relay, got = take_realtime(nodes, request, control, others, threaded_log=bus is None)
    try:
        if bus is None:
            spin_until(executor, done, watch=nodes[0] if nodes else None)
            return
        # The log lines and the in-process recorder's (or viewer's) batches go out in the
        # samples' slack, on the control thread: no other Python thread runs beside it but
        # the writer of the messages for readers outside the process, which holds the
        # interpreter lock only between its writes (intra.OutsideSender).
        sender = getattr(bus.recorder, 'slack_sender', None)
        bus.outside = intra.OutsideSender()
        bus.outside.start(lambda: rt.take_helper_thread(got, others))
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
              realtime_request: rt.RealtimeRequest | None = None, freeze: dict[int, float] | None = None,
              shared_topics: Sequence[str] | None = None) -> int:
    """The Jazzy main(): init, build the nodes, spin, and always shut down cleanly.

    ``intra_process``: the nodes (of one process) hand their control topics to each other
    in-process (:mod:`pmlsm_msgs_py.intra`) instead of through DDS. ``shared_topics`` (with
    ``intra_process``): every writer of the graph is in this process but for these topics,
    so a DDS message of any other topic these nodes write is another process's and refused
    (:meth:`~pmlsm_msgs_py.intra.IntraProcessBus.close_to_outside_writers`). ``recorder`` (with
    ``intra_process``): builds an in-process recorder (:class:`pmlsm_msgs_py.tap.ProcessRecorder`)
    that the bus offers every message before the first node is built; it is closed once the
    last node is destroyed, and its counts are printed.

    Real time (some node's ``mode`` is ``realtime``): :func:`spin_realtime`, with
    ``realtime_request`` (a node process of its own: default from ``PMLSM_RT_PRIORITY`` /
    ``PMLSM_RT_CPUS``; with intra-process delivery only when given: the composed graph's
    control loop) and the test hook ``freeze`` (:class:`pmlsm_msgs_py.realtime.RealtimeLoop`).

    A bad parameter at start-up (out of range, wrong type, unknown, or refused by the node)
    prints ``error: <reason naming the parameter>`` and returns 2. On SIGINT/SIGTERM each
    configured graph node's ``on_exit()`` runs before it is destroyed (the sim brings the axes to
    rest there), and the status is 0.

    SIGUSR1 writes every thread's Python stack to stderr (the node's log under the launcher),
    which is how the launcher shows where a node that does not finish is stuck."""
    argv_given = list(sys.argv if args is None else args)
    if help_asked(argv_given):
        print(node_help(factories, argv_given))
        return 0
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    # SIGINT / SIGTERM only note the request: rclpy's own handlers raise KeyboardInterrupt
    # wherever Python happens to run, and inside a callback that C++ called (a service's,
    # under ``ros2 launch``'s Ctrl-C) that ended in std::terminate ("pybind11::error_already_set",
    # exit -6). The spin loop sees the note within DONE_CHECK_S and shuts down in order.
    stop: list[int] = []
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
    nodes: list[Node] = []
    executor = None
    status = 0
    finished = False          # the run ended by itself (not a signal): let subscribers catch up
    argv = list(sys.argv if args is None else args)
    renamed = [a.split(':=', 1)[1] for a in argv if a.startswith('__node:=')]
    labels = list(names) if names is not None else renamed[-1:] * len(factories)
    starting = ''
    managed = os.environ.get(MANAGED_ENV) == 'managed'
    try:
        nodes = []
        with lifecycle.built_unconfigured():
            for i, make in enumerate(factories):
                starting = labels[i] if i < len(labels) else ''
                nodes.append(make())
        starting = ''
        graph = [n for n in nodes if isinstance(n, lifecycle.GraphNode)]
        executor = make_executor(executor_kind)
        for node in nodes:
            executor.add_node(node)
        # The start (pmlsm_msgs_py.lifecycle): every node configured, then activated, the sim
        # last; by a manager in another process (its transitions come through the services
        # the executor serves here), or here.
        if managed:
            if not _wait_until_configured(executor, graph, stop):
                raise _EndedBeforeTheStart
        else:
            for i, node in enumerate(nodes):
                if node in graph:
                    starting = labels[i] if i < len(labels) else ''
                    lifecycle.configure(node)
            starting = ''
        for node in nodes:
            if getattr(node, 'configured', True):      # a graph node's own parameters exist once configured
                check_overrides(node)
        realtime = any(getattr(n, 'mode', None) == 'realtime' for n in nodes)
        # Everything built so far (modules, nodes, warmed-up kernels) lives for the whole run:
        # moved out of the collector's generations, a full collection during the 1 kHz loop
        # no longer walks it (without this, one took up to 12 ms at start-up, 12 samples).
        gc.collect()
        gc.freeze()
        if not managed:
            lifecycle.bring_up(graph)
        def until() -> bool:          # a signal, every node shut down (lifecycle), or the run's end
            return (bool(stop) or (bool(graph) and all(n.shut_down for n in graph))
                    or (done is not None and done(nodes)))
        if not stop and realtime and (realtime_request is not None or bus is None):
            spin_realtime(executor, nodes, until, bus, realtime_request or rt.RealtimeRequest.from_environ(), freeze)
        elif not stop:
            spin_until(executor, until, bus=bus, watch=nodes[0] if nodes else None)
        status = max((getattr(n, 'exit_status', 0) for n in nodes), default=0)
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
    except rt.SchedulingError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        status = 2
    except (ValueError, ParameterException, lifecycle.LifecycleError) as exc:   # a bad parameter at start-up
        where = f'{starting}: ' if starting and not str(exc).startswith(f'{starting}:') else ''
        print(f'error: {where}{exc}', file=sys.stderr, flush=True)
        status = 2
    finally:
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
    """A managed process (:data:`~pmlsm_msgs_py.graph_params.MANAGED_ENV`): serve the
    lifecycle services until every node is configured (True), or a signal or a shutdown of
    every node ends the wait (False). A node that refused its configure stays unconfigured
    and answers (its state, a shutdown) until then. After CONFIGURE_WAIT_S without, raise
    what a node refused, else :class:`~pmlsm_msgs_py.lifecycle.LifecycleError`."""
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
    """Close the in-process taps (:class:`pmlsm_msgs_py.tap.ProcessRecorder`, or each of a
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
