"""The viewer's side of ROS parameters: the nodes' live gains, read and set through their
own parameter services, so a value set from Foxglove goes through the same validation as
``ros2 param set`` (a refused value is refused with the node's reason and nothing changes).

A parameter is named ``/<node>.<parameter>`` towards Foxglove (``/axis1.smc.lam``), as the
ROS Foxglove bridge names them. Only the live gains are offered: what each axis node and the
coordinator declare writable (their parameter descriptors, from the fields' ``live`` flag:
today ``smc.*`` and ``pid.*`` of the axes, ``coupling.kp``, ``.ki``, ``.kd`` of the
coordinator), never rclpy's own (:data:`ROS_OWN`); everything else a node has is read-only
while it runs. Nothing here lists them again: a field declared live is offered.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from pmlsm_msgs_py.core.errors import PmlsmError

#: rclpy's own parameters: writable by their descriptors, but not a gain (and the nodes
#: refuse a change of the clock source while they run).
ROS_OWN = frozenset({'use_sim_time', 'start_type_description_service'})
TIMEOUT_S = 3.0          # how long a parameter service may take to answer, s


class ParameterError(PmlsmError, RuntimeError):
    """A parameter service did not answer, or the name is not one the viewer offers."""


@dataclass(frozen=True)
class SetOutcome:
    """What a set came to: ``value`` is the node's value afterwards (the old one if refused)."""

    name: str
    successful: bool
    reason: str
    value: object


RESEND_S = 1.0           # a call without an answer after this long is sent again, s


def _wait(call, what: str, timeout_s: float = TIMEOUT_S):
    """The answer of ``call()`` (it sends the request and returns its future), sent again
    every RESEND_S without one, for at most ``timeout_s`` in all; the first answer to any of
    the requests sent counts. A client's first requests can be answered before the answers'
    way back has matched, and such an answer is lost (the viewer then listed no gain at all,
    1 of about 10 composed runs under load); on a loaded machine an answer can come after the
    next request has gone (taking only the newest request's answer, the viewer beside two CPU
    hogs never described the graph: every answer came more than RESEND_S after its request).
    These calls are all safe to repeat (a list, a describe, a get, a set to the same value)."""
    deadline = time.monotonic() + timeout_s
    answered = threading.Event()
    futures = []
    while True:
        future = call()
        futures.append(future)
        future.add_done_callback(lambda _f: answered.set())
        if answered.wait(min(RESEND_S, max(deadline - time.monotonic(), 0.0))):
            return next(f for f in futures if f.done()).result()
        if time.monotonic() >= deadline:
            raise ParameterError(f'{what}: no answer within {timeout_s:g} s')


class ParameterGateway:
    """Reads and sets the live gains of the graph's nodes (``axes``, and ``/coordinator``).

    ``node``'s executor must spin in another thread: the calls here wait for the services'
    answers."""

    def __init__(self, node: Node, axes: list[str]) -> None:
        self.node = node
        self._nodes = [f'/{a}' for a in axes] + ['/coordinator']
        self._clients: dict[str, AsyncParameterClient] = {}
        self._types: dict[str, int] = {}        # offered name -> ParameterType, as the node declared it
        self._live: dict[str, frozenset[str]] = {}   # node -> its writable parameters, by its descriptors
        self.unanswered: list[str] = []          # why the last names() left a node out, one line per node
        self._waited: set[str] = set()           # nodes whose parameter services were waited for once
        for node_name in self._nodes:            # made now: they match long before the first request
            self._client(node_name)

    def _client(self, node_name: str) -> AsyncParameterClient:
        if node_name not in self._clients:
            self._clients[node_name] = AsyncParameterClient(self.node, node_name)
        return self._clients[node_name]

    def live(self, node_name: str) -> frozenset[str]:
        """The parameters ``node_name`` declares writable (not read-only), asked until it has
        some: a node not configured yet (lifecycle) has declared none of its own, and an
        answer kept then hid every gain of the run (a viewer asking early listed nothing).

        :raises ParameterError: the node's parameter services do not answer."""
        if node_name not in self._live:
            client = self._client(node_name)
            # A client made a moment ago is waited for once; after that a node whose services
            # are gone is said at once (a request naming several of its gains must not wait
            # TIMEOUT_S for each).
            first = node_name not in self._waited
            self._waited.add(node_name)
            if not (client.wait_for_services(timeout_sec=TIMEOUT_S) if first else client.services_are_ready()):
                raise ParameterError(f'{node_name}: its parameter services are not there'
                                     + (f' (waited {TIMEOUT_S:g} s)' if first else ''))
            listed = list(_wait(lambda: client.list_parameters(), f'{node_name} list_parameters').result.names)
            described = _wait(lambda: client.describe_parameters(listed),
                              f'{node_name} describe_parameters').descriptors
            live = frozenset(d.name for d in described if not d.read_only and d.name not in ROS_OWN)
            if not live:
                return live
            self._live[node_name] = live
        return self._live[node_name]

    def _split(self, name: str) -> tuple[str, str]:
        node_name, _, parameter = name.partition('.')
        if not parameter or node_name not in self._nodes:
            raise ParameterError(f'{name}: not a live gain of this graph (offered: /<node>.<parameter> of '
                                 f'{", ".join(self._nodes)})')
        if parameter not in self.live(node_name):
            raise ParameterError(f'{name}: not a live gain of {node_name} (it declares it read-only, or has none '
                                 'of that name)')
        return node_name, parameter

    def names(self) -> list[str]:
        """Every live gain of every node that answers, as ``/<node>.<parameter>``; why a
        node was left out is in :attr:`unanswered`."""
        out, self.unanswered = [], []
        for node_name in self._nodes:
            try:
                live = self.live(node_name)
            except ParameterError as exc:
                self.unanswered.append(str(exc))
                continue
            if not live:
                self.unanswered.append(f'{node_name}: declares no live gain (not configured yet?)')
            out += [f'{node_name}.{p}' for p in sorted(live)]
        return out

    def get(self, names: list[str]) -> dict[str, object]:
        """The current values of ``names`` (``/<node>.<parameter>``); unknown or unanswered
        ones are left out."""
        by_node: dict[str, list[str]] = {}
        for name in names:
            try:
                node_name, parameter = self._split(name)
            except ParameterError:
                continue
            by_node.setdefault(node_name, []).append(parameter)
        out = {}
        for node_name, parameters in by_node.items():
            try:
                client = self._client(node_name)
                result = _wait(lambda: client.get_parameters(parameters), f'{node_name} get_parameters')
            except ParameterError:
                continue
            for parameter, value in zip(parameters, result.values):
                if value.type != ParameterType.PARAMETER_NOT_SET:
                    self._types[f'{node_name}.{parameter}'] = value.type
                    out[f'{node_name}.{parameter}'] = parameter_value_to_python(value)
        return out

    def set(self, name: str, value: object) -> SetOutcome:
        """Ask the node to take ``value``; a number is given the type the node declared
        (a whole number typed in Foxglove for a double gain is sent as a double)."""
        node_name, parameter = self._split(name)
        if name not in self._types:
            self.get([name])
        kind = self._types.get(name)
        if kind == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        try:
            ros_value = Parameter(parameter, value=value)
        except (TypeError, ValueError) as exc:
            return SetOutcome(name, False, f'{name}: {exc}', self.get([name]).get(name))
        result = _wait(lambda: self._client(node_name).set_parameters([ros_value]), f'{node_name} set_parameters')
        outcome = result.results[0]
        current = self.get([name]).get(name)
        return SetOutcome(name, bool(outcome.successful), outcome.reason, current)


def fetch(client: AsyncParameterClient, parameters: list[str],
          timeout_s: float = TIMEOUT_S) -> dict[str, object] | None:
    """``parameters`` of the client's node as Python values, or None while it does not answer
    (or lacks one of them). A node that has not declared one of them answers with no values
    at all (rclpy's get_parameters service): a lifecycle node before its configure does so,
    and the viewer, started with the graph's process, asks that early."""
    try:
        if not client.services_are_ready():
            return None
        result = _wait(lambda: client.get_parameters(parameters), 'get_parameters', timeout_s)
    except ParameterError:
        return None
    if len(result.values) != len(parameters) or any(v.type == ParameterType.PARAMETER_NOT_SET
                                                    for v in result.values):
        return None
    return {p: parameter_value_to_python(v) for p, v in zip(parameters, result.values)}
