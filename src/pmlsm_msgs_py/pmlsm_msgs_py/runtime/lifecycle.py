"""The graph's nodes as ROS 2 managed nodes (``rclpy.lifecycle``), and the start that drives them.

Every node of the control graph (sim, axes, identifier, coordinator) is a :class:`GraphNode`,
a lifecycle node with the states every ROS 2 user knows (``ros2 lifecycle get/set``, or
``pmlsm lifecycle`` where ros2cli is not installed):

* built **unconfigured**: only its name and its lifecycle services exist;
* **configure**: it declares and checks its parameters, warms its kernels and creates its
  endpoints. A refused parameter fails the transition: the node stays unconfigured and logs
  ``configure refused: <reason naming the parameter and its range>``. A configure is not
  tried twice (its parameters are declared): restart the node;
* **activate**: it starts its work. The axes, the identifier and the coordinator answer what
  they receive; the sim (:attr:`GraphNode.STARTS_MOTION`) is activated after every other node
  and only then waits for the graph to match and publishes sample 0;
* **deactivate**: it stops its work (a controller then answers nothing: the sim's watchdog or
  lockstep time-out faults that drive and the coordinator holds the others). The sim refuses
  to be deactivated once motion has started: a running sim is stopped by SIGINT (the drives
  quick-stop to rest) or at the end of its run;
* **cleanup** is refused (restart the node); **shutdown** stops its work for good, and a
  process whose every node is shut down ends as on SIGINT.

The start is one sequence wherever it runs (:data:`START_ORDER`): configure every node, then
activate every node but the sim, then the sim. Across processes the manager also waits,
between the two, until every node says (its ``endpoints_matched`` service) that each of its
endpoints has matched the graph's peers it needs (:meth:`GraphNode.match_needs`: the sim's
state, every axis, the identifier and the coordinator reading it; each command, setpoint and
estimate with its writer and readers). In one process :func:`bring_up` runs it on the
nodes; across processes :class:`LifecycleManager` runs it through the nodes' lifecycle
services (``pmlsm-lifecycle up``, which ``pmlsm launch`` and the launch file start beside the
node processes, whose nodes then wait for it: :data:`MANAGED_ENV`).
"""
from __future__ import annotations

import argparse
import contextlib
import contextvars
import os
import signal
import sys
import time
import weakref
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Log
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.graph_params import MANAGED_ENV
from pmlsm_msgs_py.runtime import writer_services, writers

__all__ = ['GraphNode', 'LifecycleError', 'LifecycleManager', 'MANAGED_ENV', 'MATCH_WAIT_S', 'MatchNeed', 'TRANSITIONS',
           'bring_up',
           'built_unconfigured', 'main', 'start_order']


#: The transitions a user may ask for by label (lifecycle_msgs/Transition ids).
TRANSITIONS = {'configure': Transition.TRANSITION_CONFIGURE, 'activate': Transition.TRANSITION_ACTIVATE,
               'deactivate': Transition.TRANSITION_DEACTIVATE, 'cleanup': Transition.TRANSITION_CLEANUP,
               'shutdown': Transition.TRANSITION_UNCONFIGURED_SHUTDOWN}
#: The state each transition ends in when it succeeds.
_GOALS = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive', 'cleanup': 'unconfigured',
          'shutdown': 'finalized'}

_UNCONFIGURED: contextvars.ContextVar[bool] = contextvars.ContextVar('pmlsm_build_unconfigured', default=False)


#: One endpoint's need between configure and activate: (what, how many peers it has matched
#: now, how many of the graph's nodes it needs).
MatchNeed = tuple[str, Callable[[], int], int]

#: How long the manager waits, once every node is configured, for their endpoints to match, s.
MATCH_WAIT_S = 30.0


class LifecycleError(PmlsmError, RuntimeError):
    """A node refused a transition, or did not answer."""


@contextlib.contextmanager
def built_unconfigured() -> Iterator[None]:
    """Within it, a :class:`GraphNode` built without ``autostart`` stays unconfigured (what a
    process under a manager, or :func:`bring_up`, does with the nodes its factories build)."""
    token = _UNCONFIGURED.set(True)
    try:
        yield
    finally:
        _UNCONFIGURED.reset(token)


class GraphNode(LifecycleNode):
    """A managed node of the control graph (see the module docstring).

    Subclasses put what their constructor did into :meth:`configure_node`, the start of
    their work into :meth:`activate_node`. Built with ``autostart`` (the default outside
    :func:`built_unconfigured`) the node configures and activates itself at once, and a
    refused parameter raises from the constructor as before (the node destroys itself first,
    so its name leaves the domain at once)."""

    #: The node whose activation starts motion (the sim): activated after every other node.
    STARTS_MOTION = False
    # What a process's loop reads of every node, configured or not.
    mode: str | None = None
    finished = False
    exit_status = 0

    def __init__(self, node_name: str, *, autostart: bool | None = None, **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)
        self.configured = False
        self.active = False
        self.shut_down = False
        self.refusal: BaseException | None = None      # why configure failed
        # What the manager asks between configure and activate (MatchNeed).
        self.create_service(Trigger, f'{self.get_fully_qualified_name().rstrip("/")}/endpoints_matched',
                            self._on_endpoints_matched)
        # A process of a run started with the run's key: it announces itself as one of the
        # run's writers and judges each message by its writer (pmlsm_msgs_py.runtime.writers).
        self.run_writers = writers.join_run(self)
        if self.run_writers is not None:
            self._judge_change_state()
        if autostart is None:
            autostart = not _UNCONFIGURED.get()
        if autostart:
            try:
                configure(self)
                activate(self)
            except BaseException:
                with contextlib.suppress(Exception):
                    self.destroy_node()
                raise

    # -- what a subclass writes ------------------------------------------------------------

    def configure_node(self) -> None:
        """Declare and check the parameters, warm the kernels, create the endpoints; raise
        ValueError (naming the parameter and its range) to refuse."""
        raise NotImplementedError

    def activate_node(self) -> None:
        """Start the work (default: answer what comes)."""

    def create_run_service(self, srv_type: type, name: str, callback: Callable[[Any, Any], Any]) -> Any:
        """A service that only the run's processes reach where this node judges by writer
        (:func:`pmlsm_msgs_py.runtime.writer_services.create_run_service`): the resets."""
        return writer_services.create_run_service(self, srv_type, name, callback)

    def match_needs(self) -> list[MatchNeed]:
        """Each endpoint whose peers are nodes of the graph, with how many it needs: what the
        manager waits for between configure and activate (:meth:`unmatched`)."""
        return []

    def unmatched(self) -> list[str]:
        """The endpoints that have matched fewer peers than they need ('what: got of need')."""
        if not self.configured:
            return ['not configured']
        return [f'{what} {count()} of {need}' for what, count, need in self.match_needs() if count() < need]

    def _on_endpoints_matched(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        missing = self.unmatched()
        response.success, response.message = not missing, '; '.join(missing) or 'every endpoint matched'
        return response

    def deactivate_refusal(self) -> str:
        """Why the node may not be deactivated now ('' : it may)."""
        return ''

    def on_exit(self) -> None:
        """Run once before the node is destroyed at the end of its process (configured nodes
        only): write the summary; the sim brings the axes to rest."""

    # -- the transitions -------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.refusal is not None:
            self.get_logger().error(f'configure refused: it failed before ({self.refusal}); restart the node')
            return TransitionCallbackReturn.FAILURE
        try:
            self.configure_node()
        except Exception as exc:        # noqa: BLE001 - the transition fails and says why
            self.refusal = exc
            self.get_logger().error(f'configure refused: {exc}')
            return TransitionCallbackReturn.FAILURE
        self.configured = True
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            if self.run_writers is not None:
                self.get_logger().info(f"the run's writers: {len(self.run_writers.participants)} process(es) "
                                       "announced; every other writer's messages are refused")
            self.activate_node()
        except Exception as exc:        # noqa: BLE001
            self.get_logger().error(f'activate refused: {exc}')
            return TransitionCallbackReturn.FAILURE
        self.active = True
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        reason = self.deactivate_refusal()
        if reason:
            self.get_logger().warning(f'deactivate refused: {reason}')
            return TransitionCallbackReturn.FAILURE
        self.active = False
        self.get_logger().warning('deactivated: this node answers nothing until it is activated again')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().warning('cleanup refused: a node of the graph is configured once; restart it to '
                                  'configure it again')
        return TransitionCallbackReturn.FAILURE

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.shut_down = True
        return super().on_shutdown(state)

    def destroy_node(self) -> None:
        """rclpy's, and the lifecycle state machine too: it holds the rcl node (rclpy 7.1
        leaves it to the garbage collector, and the node's callbacks make a cycle), so the
        node, and the participant of a destroyed context, stayed on the domain until a
        collection found it (a later test's domain look saw "/coordinator")."""
        writers.leave_run(self)
        taken = getattr(self, '_judged_change_state', None)
        if taken is not None:             # off the node's list (_judge_change_state): destroyed here
            taken.destroy()
        super().destroy_node()
        machine = getattr(self, '_state_machine', None)
        if machine is not None:
            machine.destroy_when_not_in_use()
        self._callbacks = {}

    @property
    def state_label(self) -> str:
        return self._state_machine.current_state[1]

    def _judge_change_state(self) -> None:
        """In a run with a key, only the run's processes change this node's state (the
        launcher's manager, ``pmlsm lifecycle``, which join with the key): rclpy's own
        change_state service is taken off the node's list (no executor waits on it) and its
        rcl service's requests are judged by their caller, as the resets are
        (:class:`pmlsm_msgs_py.runtime.writer_services.CheckedService`). The other lifecycle
        services only tell, and answer anyone (``ros2 lifecycle get``)."""
        plain = self._service_change_state                   # rclpy's wrapper (LifecycleNodeMixin)
        self._services.remove(plain)
        self._judged_change_state = plain                    # destroy_node destroys it (rclpy no longer does)
        self.default_callback_group.entities.discard(weakref.ref(plain))
        writers.read_announcements(self)
        service = writer_services.CheckedService(
            self, ChangeState, plain.srv_name, self._LifecycleNodeMixin__on_change_state, self.run_writers,
            refuse=self._refuse_change, handle=plain.handle)
        writers.keep_judged(self, service)

    def _refuse_change(self, response: ChangeState.Response, reason: str) -> ChangeState.Response:
        """A change_state that is not answered: ``success: false``, and the reason in the
        node's log (what :meth:`LifecycleManager.why` reads)."""
        self.get_logger().warning(f'change_state refused: {reason}')
        response.success = False
        return response

    def _LifecycleNodeMixin__on_change_state(self, request: ChangeState.Request,
                                             response: ChangeState.Response) -> ChangeState.Response:
        """The change_state service (rclpy 7.1 binds it under this name when the node is
        built): a transition the current state does not have (``cleanup`` while active) is
        answered no, where rclpy's handler raised out of the executor and ended the
        node's process."""
        available = {t[0]: t[1] for t in self._state_machine.available_transitions}
        label = request.transition.label
        if (label not in available.values()) if label else (request.transition.id not in available):
            wanted = label or f'transition {request.transition.id}'
            self.get_logger().warning(f'{wanted} refused: not available in state {self.state_label} '
                                      f'(available: {", ".join(available.values()) or "none"})')
            response.success = False
            return response
        return LifecycleNode._LifecycleNodeMixin__on_change_state(self, request, response)  # contract: rclpy's own


def configure(node: GraphNode) -> None:
    """Configure ``node`` in this process; raise what refused it."""
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        raise node.refusal if node.refusal is not None else LifecycleError(f'{node.get_name()}: configure failed')


def activate(node: GraphNode) -> None:
    if node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
        raise LifecycleError(f'{node.get_name()}: activate failed (see its log)')


def start_order(names: Sequence[str], starts_motion: Sequence[bool]) -> list[str]:
    """The activation order: every node but those that start motion, in the given order,
    then those (the sim)."""
    return [n for n, s in zip(names, starts_motion) if not s] + [n for n, s in zip(names, starts_motion) if s]


#: The start, wherever it runs: configure all, activate all but the sim, activate the sim
#: (the manager waits for every endpoint to match before the activations).
START_ORDER = ('configure every node', 'activate every node but the sim', 'activate the sim')


def bring_up(nodes: Sequence[GraphNode]) -> None:
    """The start in one process (:data:`START_ORDER`); a node that refuses raises what it
    refused (the others stay as they are)."""
    for node in nodes:
        if not node.configured:
            configure(node)
    by_name = {node.get_name(): node for node in nodes}
    for name in start_order(list(by_name), [n.STARTS_MOTION for n in by_name.values()]):
        if not by_name[name].active:
            activate(by_name[name])


class LifecycleManager:
    """The start across processes, through the services ``ros2 lifecycle`` calls
    (``/<node>/change_state``, ``/<node>/get_state``), on ``node``'s domain. ``timeout_s``:
    the longest wait for one answer (a configure warms the node's kernels: seconds on a
    loaded machine)."""

    #: A get_state without an answer after this long is sent again, s. A service is "ready"
    #: once its request path has matched; its answer path may match later, and an answer
    #: sent before that is lost (seen on a loaded machine: a get_state never answered). A
    #: get_state is safe to repeat; a change is not, so while a change waits for its answer
    #: the node's state is asked too, and the goal state reached counts as its success.
    RESEND_S = 1.0

    def __init__(self, node, timeout_s: float = 60.0) -> None:
        self.node, self.timeout_s = node, timeout_s
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self._change: dict[str, object] = {}
        self._get: dict[str, object] = {}
        # Why a node refused: its own log line (the change_state answer says only no), per
        # node: (stamp ns, line), the lines of a refusal only.
        self._logged: dict[str, list[tuple[int, str]]] = {}
        self._asked_ns: dict[str, int] = {}
        self._rosout = node.create_subscription(
            Log, '/rosout', self._on_log, QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    @staticmethod
    def _key(name: str) -> str:
        """A node name as /rosout names its logger."""
        return name.lstrip('/').replace('/', '.')

    def _on_log(self, msg) -> None:
        if msg.level >= 30 and msg.msg.partition(': ')[0].endswith(' refused'):    # 'configure refused: ...'
            stamp = msg.stamp.sec * 10**9 + msg.stamp.nanosec
            self._logged.setdefault(msg.name, []).append((stamp, msg.msg))

    def why(self, name: str, transition: str, wait_s: float = 1.0) -> str:
        """The refusal of ``transition`` that ``name`` logged since it was asked (waits at
        most ``wait_s`` for its log line)."""
        key, since = self._key(name), self._asked_ns.get(self._key(name), 0)

        def found() -> str:
            return next((line for stamp, line in self._logged.get(key, []) if stamp >= since and
                         line.startswith((f'{transition} refused:', 'change_state refused:'))), '')
        deadline = time.monotonic() + wait_s
        while not found() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return found() or f'{transition} refused (its log says why)'

    def _clients(self, name: str):
        if name not in self._change:
            base = name if name.startswith('/') else f'/{name}'
            self._change[name] = self.node.create_client(ChangeState, f'{base}/change_state')
            self._get[name] = self.node.create_client(GetState, f'{base}/get_state')
        return self._change[name], self._get[name]

    def wait_for(self, names: Sequence[str], timeout_s: float) -> list[str]:
        """Wait until every node's lifecycle services are there; those still missing."""
        deadline = time.monotonic() + timeout_s
        missing = list(names)
        while missing and time.monotonic() < deadline:
            missing = [n for n in missing if not all(c.service_is_ready() for c in self._clients(n))]
            if missing:
                self.executor.spin_once(timeout_sec=0.05)
        return missing

    def states(self, names: Sequence[str], timeout_s: float | None = None) -> dict[str, str]:
        """Every node's state label (unconfigured, inactive, active, finalized, ...), asked
        at once, each asked again every RESEND_S until it answers."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        futures = {n: self._clients(n)[1].call_async(GetState.Request()) for n in names}
        sent = dict.fromkeys(names, time.monotonic())
        while not all(f.done() for f in futures.values()) and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            for n, f in futures.items():
                if not f.done() and time.monotonic() - sent[n] > self.RESEND_S:
                    futures[n], sent[n] = self._clients(n)[1].call_async(GetState.Request()), time.monotonic()
        late = [n for n, f in futures.items() if not f.done()]
        if late:
            raise LifecycleError(f'{", ".join(late)}: no answer to get_state within {timeout_s:g} s')
        return {n: f.result().current_state.label for n, f in futures.items()}

    def get(self, name: str, timeout_s: float | None = None) -> str:
        return self.states([name], timeout_s)[name]

    def change(self, names: Sequence[str], transition: str) -> dict[str, bool]:
        """Ask every node of ``names`` for ``transition`` (a label of :data:`TRANSITIONS`) at
        once; per node, whether it succeeded. A change without an answer counts as done once
        the node's state is its goal (see RESEND_S), and a shutdown once the node's services
        have left the graph."""
        if transition not in TRANSITIONS:
            raise LifecycleError(f'transition {transition!r}: allowed {", ".join(TRANSITIONS)}')
        goal = _GOALS[transition]
        request = ChangeState.Request()
        request.transition.label = transition      # the node resolves it from its state (shutdown from any)
        now_ns = time.time_ns()
        for n in names:
            self._asked_ns[self._key(n)] = now_ns
        futures = {n: self._clients(n)[0].call_async(request) for n in names}
        probes: dict[str, object] = {}
        probed = dict.fromkeys(names, time.monotonic())
        result: dict[str, bool] = {}
        deadline = time.monotonic() + self.timeout_s
        while len(result) < len(names) and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            for n in names:
                if n in result:
                    continue
                if futures[n].done():
                    result[n] = bool(futures[n].result().success)
                elif n in probes and probes[n].done() and probes[n].result().current_state.label == goal:
                    result[n] = True                # the answer was lost; the node got there
                elif goal == 'finalized' and not self._clients(n)[0].service_is_ready():
                    # Shut down, and its process ended before the answer reached us (a process
                    # whose every node is shut down ends at once, taking an unsent answer along).
                    result[n] = True
                elif time.monotonic() - probed[n] > self.RESEND_S:
                    probes[n], probed[n] = self._clients(n)[1].call_async(GetState.Request()), time.monotonic()
        late = [n for n in names if n not in result]
        if late:
            raise LifecycleError(f'{", ".join(late)}: no answer to {transition} within {self.timeout_s:g} s')
        return result

    def wait_matched(self, names: Sequence[str], timeout_s: float) -> None:
        """Ask every configured node's ``endpoints_matched`` until each says every endpoint
        has matched the graph's peers it needs (:meth:`GraphNode.match_needs`); raise naming
        what has not after ``timeout_s``."""
        clients = {n: self.node.create_client(Trigger, f'{n if n.startswith("/") else "/" + n}/endpoints_matched')
                   for n in names}
        last = dict.fromkeys(names, 'no answer')
        pending: dict[str, object] = {}
        asked = dict.fromkeys(names, 0.0)
        deadline = time.monotonic() + timeout_s
        try:
            while last and time.monotonic() < deadline:
                self.executor.spin_once(timeout_sec=0.02)
                for n in list(last):
                    f = pending.get(n)
                    if f is not None and f.done():
                        answer = f.result()
                        if answer.success:
                            del last[n]
                            continue
                        last[n], pending[n] = answer.message, None
                    if (pending.get(n) is None or time.monotonic() - asked[n] > self.RESEND_S) \
                            and time.monotonic() - asked[n] > 0.05 and clients[n].service_is_ready():
                        pending[n], asked[n] = clients[n].call_async(Trigger.Request()), time.monotonic()
        finally:
            for client in clients.values():
                self.node.destroy_client(client)
        if last:
            raise LifecycleError(f'endpoints not matched within {timeout_s:g} s: '
                                 + '; '.join(f'{n}: {why}' for n, why in last.items()))

    def wait_announced(self, readers: int, timeout_s: float) -> None:
        """Where this manager is one of a run's processes (:func:`pmlsm_msgs_py.runtime.writers.join_run`),
        wait until its announcement has matched ``readers`` readers (one per node): a node
        judges each change_state by its caller and refuses one whose announcement it has not
        had within :data:`~pmlsm_msgs_py.runtime.writers.UNANNOUNCED_WAIT_S`, which discovery on a
        loaded machine could pass."""
        deadline = time.monotonic() + timeout_s
        while True:
            matched = writers.announcement_readers(self.node)
            if matched is None or matched >= readers:
                return
            if time.monotonic() > deadline:
                raise LifecycleError(f"the manager's announcement reached {matched} of {readers} nodes "
                                     f'within {timeout_s:g} s')
            self.executor.spin_once(timeout_sec=0.05)

    def set(self, name: str, transition: str) -> bool:
        """Ask ``name`` for ``transition``; whether it succeeded."""
        return self.change([name], transition)[name]

    def bring_up(self, names: Sequence[str], starts_motion: Sequence[str], wait_s: float = 60.0,
                 report=print) -> None:
        """:data:`START_ORDER` on the nodes ``names`` (those in ``starts_motion`` last)."""
        missing = self.wait_for(names, wait_s)
        if missing:
            raise LifecycleError(f'no lifecycle services of {", ".join(missing)} within {wait_s:g} s')
        self.wait_announced(len(names), wait_s)
        states = self.states(names)
        stuck = [f'{n} ({s})' for n, s in states.items() if s not in ('unconfigured', 'inactive', 'active')]
        if stuck:
            raise LifecycleError(f'cannot be started: {", ".join(stuck)}')
        done = self.change([n for n in names if states[n] == 'unconfigured'], 'configure')
        refused = [n for n, ok in done.items() if not ok]
        if refused:
            raise LifecycleError('; '.join(f'{n}: {self.why(n, "configure")}' for n in refused))
        report(f'configured: {", ".join(names)}')
        self.wait_matched(names, MATCH_WAIT_S)
        report(f'matched: {", ".join(names)}')
        order = start_order(list(names), [n in starts_motion for n in names])
        for name in order:
            if states[name] != 'active' and not self.set(name, 'activate'):
                raise LifecycleError(f'{name}: {self.why(name, "activate")}')
        report(f'active: {", ".join(order)}')


def _manager_node(name: str):
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context, start_parameter_services=False,
                             enable_rosout=False)
    return context, node


def main(args: list[str] | None = None) -> int:
    """``pmlsm-lifecycle get NODE`` | ``set NODE TRANSITION`` | ``up NODE... [--starts-motion
    NODE...]`` on the domain of ``ROS_DOMAIN_ID`` (``pmlsm lifecycle`` too). Exit 0 done, 1 a
    node refused or did not answer, 2 a bad option, 130 stopped by SIGINT. ``--wait-s``
    bounds the wait for the nodes' services; each answer has LifecycleManager's 60 s."""
    parser = argparse.ArgumentParser(prog='pmlsm lifecycle', description='the graph nodes\' lifecycle states and '
                                     'transitions (like ros2 lifecycle)')
    sub = parser.add_subparsers(dest='command', required=True)
    get = sub.add_parser('get', help="a node's state")
    get.add_argument('node')
    put = sub.add_parser('set', help='ask a node for a transition')
    put.add_argument('node')
    put.add_argument('transition', choices=list(TRANSITIONS))
    up = sub.add_parser('up', help='the start: configure all, activate all but the sim, then the sim')
    up.add_argument('nodes', nargs='+')
    up.add_argument('--starts-motion', nargs='*', default=['sim'], metavar='NODE',
                    help='activated after every other node (default: sim)')
    up.add_argument('--wait-s', type=float, default=60.0, help="how long to wait for the nodes' services, s")
    opts = parser.parse_args(args)
    if opts.command == 'up' and not 0 < opts.wait_s <= 3600:
        parser.error(f'--wait-s {opts.wait_s:g}: allowed 0 < S <= 3600')
    context, node = _manager_node(f'_pmlsm_lifecycle_{os.getpid()}')
    try:
        # One of the run's processes (a run with a key judges change_state by its caller):
        # with the key it was given (the launcher's manager), else the one the launcher
        # leaves for its user (pmlsm lifecycle from a shell); a run without a key takes anyone.
        if writers.join_run(node) is None:
            writer_services.join_with_run_key(node, int(os.environ.get('ROS_DOMAIN_ID') or 0))
        manager = LifecycleManager(node)
        if opts.command == 'up':
            manager.bring_up(opts.nodes, opts.starts_motion, opts.wait_s,
                             report=lambda line: print(f'pmlsm lifecycle: {line}', flush=True))
            # Done: a stop of the graph while this closes (motion has just started) is not ours.
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, signal.SIG_IGN)
            return 0
        if manager.wait_for([opts.node], 5.0):
            print(f'error: {opts.node}: no lifecycle services found on ROS_DOMAIN_ID='
                  f'{os.environ.get("ROS_DOMAIN_ID", "0")} within 5 s', file=sys.stderr)
            return 1
        if opts.command == 'get':
            print(manager.get(opts.node))
            return 0
        ok = manager.set(opts.node, opts.transition)
        outcome = 'done' if ok else manager.why(opts.node, opts.transition)
        try:
            now = f'now {manager.get(opts.node, timeout_s=3.0)}'
        except LifecycleError:                  # a node that ended (shutdown) answers no more
            now = 'the node no longer answers'
        print(f'{opts.transition}: {outcome}; {now}', flush=True)
        return 0 if ok else 1
    except LifecycleError as exc:
        print(f'error: {exc}', file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:                   # SIGINT: the launcher stopping the graph
        print('pmlsm lifecycle: stopped', file=sys.stderr, flush=True)
        return 130
    finally:
        node.destroy_node()
        context.try_shutdown()


if __name__ == '__main__':
    raise SystemExit(main())
