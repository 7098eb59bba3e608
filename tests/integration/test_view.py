"""The live viewer (pmlsm_sim.view) against a Foxglove WebSocket client, without the app.

The client is the ``websockets`` package speaking the Foxglove subprotocol on loopback. The
graph's messages it receives are decoded with an independent decoder (rosbags' CDR) and
compared with the engine's trace of the same scenario, bit for bit (lockstep: the graph is
the engine's sample for sample). Parameters go through the protocol to the nodes' own
parameter services: a refused value comes back unchanged with the node's reason in a status
message, an accepted one is what the node then reports.
"""
from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import websockets
from rosbags.typesys import Stores, get_typestore

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.recording.bag.schema import schema_text
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.commands.procs import leftovers
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.view import layout
from pmlsm_sim.view.bridge import FoxgloveBridge
from pmlsm_sim.view.derived import FIELDS, derived_topic
from pmlsm_sim.view.tap import view_decimator

PMLSM = str(Path(sys.executable).with_name('pmlsm'))
SCENARIO = 'paper-noload-vgacc'
SUBPROTOCOL = 'foxglove.sdk.v1'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class Client:
    """A Foxglove WebSocket client that subscribes to every advertised channel and keeps
    what arrives: ``channels`` by topic, ``messages`` (topic, log time ns, payload),
    ``statuses`` and ``parameters`` (the answers by request id)."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.channels: dict[str, dict] = {}
        self.messages: list[tuple[str, int, bytes]] = []
        self.statuses: list[dict] = []
        self.parameters: dict[str, list[dict]] = {}
        self._by_subscription: dict[int, str] = {}
        self.resubscribed: list[str] = []      # topics subscribed again (_subscribe_again)
        self.closed: websockets.exceptions.ConnectionClosed | None = None     # how the server ended it

    async def connect(self, within_s: float) -> None:
        deadline = time.monotonic() + within_s
        while True:
            try:
                self.ws = await websockets.connect(f'ws://127.0.0.1:{self.port}', subprotocols=[SUBPROTOCOL],
                                                   ping_interval=None)     # a loaded server may answer late
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)

    async def receive_for(self, seconds: float, until=None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            try:
                frame = await asyncio.wait_for(self.ws.recv(), 0.2)
            except asyncio.TimeoutError:
                continue
            except websockets.exceptions.ConnectionClosed as exc:
                self.closed = exc
                return
            if isinstance(frame, bytes):
                subscription, log_ns = struct.unpack_from('<IQ', frame, 1)
                self.messages.append((self._by_subscription[subscription], log_ns, frame[13:]))
                continue
            doc = json.loads(frame)
            if doc['op'] == 'advertise':
                for channel in doc['channels']:
                    self.channels[channel['topic']] = channel
                    sid = len(self._by_subscription) + 1
                    self._by_subscription[sid] = channel['topic']
                    await self.ws.send(json.dumps({'op': 'subscribe',
                                                   'subscriptions': [{'id': sid, 'channelId': channel['id']}]}))
            elif doc['op'] == 'status':
                self.statuses.append(doc)
                await self._subscribe_again(doc.get('message', ''))
            elif doc['op'] == 'parameterValues':
                self.parameters[doc.get('id', '')] = doc['parameters']

    async def request(self, op: str, request_id: str, **fields) -> list[dict]:
        await self.ws.send(json.dumps({'op': op, 'id': request_id, **fields}))
        await self.receive_for(10.0, until=lambda: request_id in self.parameters)
        return self.parameters.get(request_id, [])

    async def _subscribe_again(self, message: str) -> None:
        """foxglove-sdk 0.30.3 sends a channel's advertisement before it enters the channel
        into the client's map (rust/foxglove/src/websocket/connected_client.rs,
        ``advertise_channels``): a subscription that arrives in between is refused with
        "Unknown channel ID: N" (seen beside 2 CPU hogs, 2 runs in 18). The channel is known
        a moment later; subscribe once more, as a user would by opening the connection again."""
        prefix = 'Unknown channel ID: '
        if not message.startswith(prefix):
            return
        channel_id = int(message[len(prefix):])
        for sid, topic in list(self._by_subscription.items()):
            if self.channels.get(topic, {}).get('id') == channel_id:
                await asyncio.sleep(0.05)
                self.resubscribed.append(topic)
                await self.ws.send(json.dumps({'op': 'subscribe',
                                               'subscriptions': [{'id': sid, 'channelId': channel_id}]}))

    def payloads(self, topic: str) -> list[bytes]:
        return [data for t, _, data in self.messages if t == topic]


def test_the_bridge_advertises_the_bag_schema_and_streams_cdr_a_decoder_reads():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    bridge = FoxgloveBridge('127.0.0.1', 0)
    try:
        bridge.add_topic(topics.DRIVE_STATE, 'sensor_msgs/msg/JointState')
        msg = JointState(name=['axis1', 'axis2'], position=[0.01, -0.02], velocity=[0.5, 0.25], effort=[1.0, 2.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 500_000_000

        async def run():
            client = Client(bridge.port)
            await client.connect(5.0)
            await client.receive_for(5.0, until=lambda: topics.DRIVE_STATE in client.channels)
            await asyncio.sleep(0.3)            # the subscription reaches the server
            bridge.log(topics.DRIVE_STATE, serialize_message(msg), 123_456_789)
            await client.receive_for(5.0, until=lambda: client.messages)
            await client.ws.close()
            return client
        client = asyncio.run(run())
    finally:
        bridge.close()
    channel = client.channels[topics.DRIVE_STATE]
    assert (channel['encoding'], channel['schemaEncoding'], channel['schemaName']) == \
        ('cdr', 'ros2msg', 'sensor_msgs/msg/JointState')
    assert channel['schema'] == schema_text('sensor_msgs/msg/JointState')
    (topic, log_ns, data), = client.messages
    assert (topic, log_ns) == (topics.DRIVE_STATE, 123_456_789)
    decoded = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
    assert list(decoded.name) == ['axis1', 'axis2'] and list(decoded.position) == [0.01, -0.02]
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == (1, 500_000_000)


def test_decimation_keeps_one_message_per_period_and_every_fault():
    d = view_decimator(100.0)
    kept = [d.keep(topics.DRIVE_STATE, t) for t in range(0, 50_000_000, 1_000_000)]     # 1 kHz for 50 ms
    assert sum(kept) == 5 and d.dropped == 45
    assert all(d.keep(topics.FAULTS, 1) for _ in range(10))
    assert all(view_decimator(0.0).keep(topics.DRIVE_STATE, 1) for _ in range(10))


def test_the_shipped_layout_is_the_generated_one_and_reads_only_what_the_viewer_sends():
    document = json.loads(layout.SHIPPED.read_text())
    assert document == layout.layout()
    graph = set(topics.graph_topics(list(layout.DEFAULT_AXES)))
    for path in layout.referenced_paths(document):
        if path in graph:
            continue
        topic, field = path.rsplit('.', 1)
        assert topic in {derived_topic(a) for a in layout.DEFAULT_AXES} and field in FIELDS, path
    kinds = [key.split('!')[0] for key in document['configById']]
    assert kinds.count('Plot') >= 6 and kinds.count('RawMessages') == 2


def _launch(out: Path, domain: int, port: int, duration_s: float, *options: str) -> subprocess.Popen:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.Popen([PMLSM, 'launch', SCENARIO, '--duration', str(duration_s), '--out', str(out), '--domain-id',
                             str(domain), '--view', '--view-port', str(port), '--view-rate', '0', *options],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _watch(port: int, launcher: subprocess.Popen, with_parameters: bool) -> Client:
    """Watch until 200 drive states are in; with ``with_parameters``, ask for the gains and
    set two; then stop the run (Ctrl-C) and watch until it has ended: the viewer runs on
    idle CPU time only (and as a process of its own it starts once motion has), so on a
    loaded machine it may be far behind the graph, and the run must last until then (a
    node-process run of 6 s once ended before its viewer had sent a state)."""
    async def run():
        client = Client(port)
        await client.connect(120.0)
        # every axis's derived channel (they are advertised one by one, and the viewer, on idle
        # CPU time only, was stopped beside two CPU hogs before it had sent axis3's: 1 of 20)
        described = [derived_topic(a) for a in ('axis1', 'axis2', 'axis3')]
        await client.receive_for(120.0, until=lambda: len(client.payloads(topics.DRIVE_STATE)) >= 200
                                 and all(t in client.channels for t in described))
        assert all(t in client.channels for t in described), 'the viewer did not describe the graph within 120 s'
        if with_parameters:
            client.listed = await client.request('getParameters', 'all', parameterNames=[])
            client.refused = await client.request('setParameters', 'bad', parameters=[
                {'name': '/axis2.smc.damping', 'value': -1.0}])
            client.accepted = await client.request('setParameters', 'good', parameters=[
                {'name': '/axis1.pid.pole_radps', 'value': 80}])         # an SMC axis: its PID is not used
            client.after = await client.request('getParameters', 'after', parameterNames=[
                '/axis1.pid.pole_radps', '/axis2.smc.damping'])
        launcher.send_signal(signal.SIGINT)
        await client.receive_for(60.0, until=lambda: launcher.poll() is not None)
        await client.receive_for(10.0, until=lambda: client.closed is not None)
        return client
    return asyncio.run(run())


def _assert_closed_with_a_close_frame(client: Client) -> None:
    """Issue 29: the viewer ends each connection with a WebSocket close frame (the client
    received one, and answered it), not by cutting it."""
    assert client.closed is not None, 'the connection was still open 10 s after the run ended'
    assert client.closed.rcvd is not None and client.closed.rcvd_then_sent, repr(client.closed)


def _assert_drive_states_are_the_engines(client: Client, engine) -> int:
    trace = engine.trace
    states = client.payloads(topics.DRIVE_STATE)
    for data in states:
        msg = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        k = (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec) // 1_000_000
        assert list(msg.name) == ['axis1', 'axis2', 'axis3']
        assert np.array_equal(np.asarray(msg.position), trace.position[k]), k
    return len(states)


@pytest.mark.timeout(240)
def test_a_composed_graph_streams_from_its_tap_and_takes_gains_through_the_protocol(tmp_path, ros_domain):
    port = free_port()
    launcher = _launch(tmp_path / 'run', ros_domain, port, 300.0, '--composed')   # stopped when checked
    try:
        client = _watch(port, launcher, with_parameters=True)
        _, stderr = launcher.communicate(timeout=120)
    finally:
        launcher.kill()
    assert launcher.returncode == 0, stderr          # stopped by Ctrl-C, cleanly
    graph = topics.graph_topics(['axis1', 'axis2', 'axis3'])
    for topic in graph:
        if topic == topics.CLOCK:
            continue
        channel = client.channels[topic]
        assert channel['encoding'] == 'cdr' and channel['schema'] == schema_text(channel['schemaName']), topic
    engine = Engine(load_scenario(SCENARIO, {'duration_s': 300.0})).run()
    n = _assert_drive_states_are_the_engines(client, engine)
    # The derived channel: e_i against the plain reference, at the drive state's sample.
    scenario = load_scenario(SCENARIO)      # once: read per message it took over 240 s beside CPU hogs
    plain, nominal_mass = scenario.make_reference(), scenario.nominal_motors[1].mass_kg
    derived = [json.loads(d) for d in client.payloads(derived_topic('axis2'))]
    for values in derived:
        k = int(round(values['t_s'] * 1000))
        assert values['e_um'] == pytest.approx((plain.sample(k * 1e-3)[0] - engine.trace.position[k, 1]) * 1e6,
                                               abs=1e-9)
        assert values['M_nominal_kg'] == nominal_mass
    listed = {p['name']: p['value'] for p in client.listed}
    assert {'/axis1.smc.damping', '/axis3.pid.pole_radps', '/coordinator.coupling.kp'} <= set(listed), \
        [s['message'] for s in client.statuses]
    assert not any(name.startswith('/coordinator.reference') for name in listed)    # only live gains
    refusals = [s['message'] for s in client.statuses if 'refused' in s['message']]
    assert refusals and '/axis2.smc.damping' in refusals[0] and 'damping' in refusals[0].split('refused: ')[1]
    after = {p['name']: p['value'] for p in client.after}
    assert after == {'/axis1.pid.pole_radps': 80.0, '/axis2.smc.damping': listed['/axis2.smc.damping']}
    _assert_closed_with_a_close_frame(client)
    print(f'composed: {n} drive states and {len(derived)} derived messages of axis2 compared; '
          f'refused with: {refusals[0]}; subscribed again (foxglove-sdk race): {client.resubscribed}')
    assert n >= 200 and len(derived) >= 100
    assert not leftovers(tmp_path / 'run')


@pytest.mark.timeout(240)
def test_a_graph_of_node_processes_is_streamed_by_a_viewer_process(tmp_path, ros_domain):
    port = free_port()
    launcher = _launch(tmp_path / 'run', ros_domain, port, 300.0)         # stopped when checked
    try:
        client = _watch(port, launcher, with_parameters=False)
        _, stderr = launcher.communicate(timeout=120)
    finally:
        launcher.kill()
    assert launcher.returncode == 0, stderr          # stopped by Ctrl-C, cleanly
    engine = Engine(load_scenario(SCENARIO, {'duration_s': 300.0})).run()
    n = _assert_drive_states_are_the_engines(client, engine)
    _assert_closed_with_a_close_frame(client)
    print(f'node processes: {n} drive states compared; subscribed again (foxglove-sdk race): {client.resubscribed}')
    assert n >= 100 and derived_topic('axis3') in client.channels
    assert (tmp_path / 'run' / 'logs' / 'viewer.log').exists()
    assert not leftovers(tmp_path / 'run')
