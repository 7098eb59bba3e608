"""The Foxglove side of the viewer: a WebSocket server (foxglove-sdk) with one channel per
graph topic and the derived channels of :mod:`.derived`.

Every graph topic goes out as it was published: CDR payloads with the ``ros2msg`` schema
text a bag carries (:func:`pmlsm_msgs_py.recording.bag.schema.schema_text`), so Foxglove decodes them
with no extension. The derived channels are JSON. Where a client asks, the nodes' live gains
are offered as Foxglove parameters (:mod:`.params`); a value a node refuses is answered with
its unchanged value and a warning status carrying the node's reason.

The bridge is fed (``add_topic``, ``log``) by the viewer process: from the in-process tap of
a composed graph (:mod:`.sink`) or from DDS subscriptions (:mod:`.outside`).
"""
from __future__ import annotations

import json
import sys
import threading
import time
from typing import Any

import foxglove
from foxglove import Channel, Parameter, Schema
from foxglove.websocket import Capability, ServerListener, StatusLevel
from rclpy.parameter_client import AsyncParameterClient
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.contract.views import ContractError, CoordinatorStatus, DriveState, Estimates
from pmlsm_msgs_py.recording.bag.schema import schema_text
from pmlsm_sim.view.derived import DESCRIPTION_PARAMETERS, DerivedChannels, GraphDescription, derived_topic, json_schema
from pmlsm_sim.view.params import ParameterError, ParameterGateway, fetch
from pmlsm_sim.view.tap import DEFAULT_HOST, DEFAULT_PORT


class _Listener(ServerListener):
    """Foxglove's parameter requests, answered through the ROS parameter services."""

    def __init__(self, bridge: FoxgloveBridge) -> None:
        self.bridge = bridge

    def on_get_parameters(self, client, param_names: list[str], request_id: str | None = None) -> list[Parameter]:
        gateway = self.bridge.gateway
        if gateway is None:
            return []
        try:
            names = list(param_names)
            if not names:
                names = gateway.names()
                for reason in gateway.unanswered:
                    self.bridge.status(f'gains not listed: {reason}', StatusLevel.Warning)
            return [Parameter(name, value=value) for name, value in gateway.get(names).items()]
        except ParameterError as exc:
            self.bridge.status(str(exc), StatusLevel.Warning)
            return []

    def on_set_parameters(self, client, parameters: list[Parameter],
                          request_id: str | None = None) -> list[Parameter]:
        gateway = self.bridge.gateway
        out = []
        for p in parameters:
            if gateway is None:
                self.bridge.status(f'{p.name}: the graph is not known yet; nothing set', StatusLevel.Warning)
                continue
            try:
                outcome = gateway.set(p.name, p.get_value())
            except ParameterError as exc:
                self.bridge.status(f'{p.name} not set: {exc}', StatusLevel.Warning)
                continue
            if not outcome.successful:
                self.bridge.status(f'{p.name} = {p.get_value()!r} refused: {outcome.reason}', StatusLevel.Warning)
            if outcome.value is not None:
                out.append(Parameter(p.name, value=outcome.value))
        return out


class FoxgloveBridge:
    """The WebSocket server and its channels (see the module docstring).

    Args:
        host, port: where to listen (port 0: any free port; :attr:`port` says which).
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> None:
        self.gateway: ParameterGateway | None = None
        self._channels: dict[str, Channel] = {}
        self._derived: DerivedChannels | None = None
        self._derived_channels: dict[str, Channel] = {}
        self._lock = threading.Lock()
        self.logged: dict[str, int] = {}          # messages streamed per topic
        self.refused: dict[str, int] = {}         # messages whose derived values could not be read
        self.server = foxglove.start_server(name='pmlsm', host=host, port=port,
                                            capabilities=[Capability.Parameters], server_listener=_Listener(self),
                                            supported_encodings=['cdr', 'json'])
        self.host, self.port = host, self.server.port

    @property
    def url(self) -> str:
        return f'ws://{self.host}:{self.port}'

    def status(self, message: str, level: StatusLevel = StatusLevel.Info) -> None:
        self.server.publish_status(message, level)

    def add_topic(self, topic: str, type_name: str) -> None:
        """Advertise ``topic`` (``pkg/msg/Type``) with its ``ros2msg`` schema."""
        with self._lock:
            if topic not in self._channels:
                schema = Schema(name=type_name, encoding='ros2msg', data=schema_text(type_name).encode())
                self._channels[topic] = Channel(topic, message_encoding='cdr', schema=schema)
                self.logged[topic] = 0

    def describe(self, description: GraphDescription, gateway: ParameterGateway | None) -> None:
        """The graph is known: advertise the derived channels; offer its live gains."""
        with self._lock:
            self._derived = DerivedChannels(description)
            for axis in description.axes:
                topic = derived_topic(axis)
                self._derived_channels[axis] = Channel(topic, message_encoding='json', schema=Schema(
                    name='pmlsm.AxisView', encoding='jsonschema', data=json_schema()))
                self.logged.setdefault(topic, 0)
            self.gateway = gateway

    def log(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """Stream one message of ``topic`` (its CDR bytes, stamped ``stamp_ns``, wall clock
        ns); a drive state also streams the derived channels."""
        channel = self._channels.get(topic)
        if channel is None:
            return
        channel.log(data, log_time=stamp_ns)
        self.logged[topic] += 1
        derived = self._derived
        if derived is None or topic not in (topics.DRIVE_STATE, topics.COORDINATOR_STATUS, topics.ESTIMATES):
            return
        try:
            msg = deserialize_message(data, JointState)
            if topic == topics.COORDINATOR_STATUS:
                derived.on_status(CoordinatorStatus.from_msg(msg))
            elif topic == topics.ESTIMATES:
                derived.on_estimates(Estimates.from_msg(msg))
            else:
                for axis, values in derived.on_drive_state(DriveState.from_msg(msg)).items():
                    self._derived_channels[axis].log(json.dumps(values).encode(), log_time=stamp_ns)
                    self.logged[derived_topic(axis)] += 1
        except (ContractError, ValueError) as exc:
            self.refused[topic] = self.refused.get(topic, 0) + 1
            if self.refused[topic] == 1:
                print(f'[viewer] {topic}: no derived values from a message: {exc}', file=sys.stderr, flush=True)

    def close(self) -> None:
        """Stop the server: each connected client is sent a WebSocket close frame first."""
        self.server.stop()


#: How long the viewer waits for one answer of the coordinator's description (nobody waits on
#: it: on a loaded machine, at the viewer's niceness, an answer can take seconds), s.
DESCRIBE_WAIT_S = 30.0


def describe_when_known(bridge: FoxgloveBridge, node: Any, stop: threading.Event, poll_s: float = 0.5,
                        described: threading.Event | None = None) -> None:
    """Ask the coordinator for the graph's description until it answers (or ``stop``);
    then describe the bridge and set ``described`` (a thread's target)."""
    coordinator = AsyncParameterClient(node, '/coordinator')
    said = False
    started = time.monotonic()
    while not stop.is_set():
        values = fetch(coordinator, list(DESCRIPTION_PARAMETERS), DESCRIBE_WAIT_S)
        if values is not None:
            try:
                description = GraphDescription.from_parameters(values)
            except (KeyError, TypeError, ValueError) as exc:    # a coordinator of another version: asked again
                if not said:
                    print(f'[viewer] the coordinator\'s description is not usable ({exc!r}); asking again',
                          file=sys.stderr, flush=True)
                    said = True
                stop.wait(poll_s)
                continue
            bridge.describe(description, ParameterGateway(node, list(description.axes)))
            if described is not None:
                described.set()
            print(f'[viewer] graph of {", ".join(description.axes)} described '
                  f'{time.monotonic() - started:.1f} s after the viewer asked; derived channels and live gains '
                  'offered', file=sys.stderr, flush=True)
            return
        stop.wait(poll_s)
