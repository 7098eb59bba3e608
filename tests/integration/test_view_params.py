"""The viewer's parameter gateway (pmlsm_sim.view.params) against the graph's real nodes.

The nodes live in one rclpy Context and the viewer's node in another (two DDS participants,
as the viewer process and the graph's process are), both spun by their own executors. The
gateway is made the moment the graph is known, as the viewer makes it, and asked at once:
it must wait for the nodes' parameter services to match rather than offer nothing.
"""
from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient

from pmlsm_axis.axis_node import AxisNode
from pmlsm_coordinator.coordinator_node import CoordinatorNode
from pmlsm_msgs_py.runtime.lifecycle import built_unconfigured
from pmlsm_sim.bench.params import dump_yaml, node_parameters
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.view.derived import DESCRIPTION_PARAMETERS, GraphDescription
from pmlsm_sim.view.params import ParameterGateway, fetch

SCENARIO = 'paper-noload-vgacc'


@contextlib.contextmanager
def _graph_and_viewer(tmp_path: Path, domain: int, build) -> Iterator[tuple[list, Node]]:
    """``build(graph_context)``'s nodes in one Context (with the scenario's parameter file,
    as a node process gets it) and the viewer's node in another, each spun by a thread of
    its own until the end; everything destroyed after, also when building fails."""
    params = tmp_path / 'params.yaml'
    params.write_text(dump_yaml(node_parameters(load_scenario(SCENARIO, {'duration_s': 0.2}), tmp_path, 'lockstep')))
    graph, viewer = Context(), Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=graph, domain_id=domain)
    rclpy.init(context=viewer, domain_id=domain)
    stop = threading.Event()
    nodes: list = []
    spinners = []
    try:
        nodes = build(graph)
        viewer_node = Node('pmlsm_viewer', context=viewer, start_parameter_services=False)
        for ctx, members in ((graph, nodes), (viewer, [viewer_node])):
            executor = SingleThreadedExecutor(context=ctx)
            for n in members:
                executor.add_node(n)
            thread = threading.Thread(target=lambda e=executor: [e.spin_once(timeout_sec=0.05)
                                                                for _ in iter(stop.is_set, True)], daemon=True)
            thread.start()
            spinners.append((executor, thread, members))
        yield nodes, viewer_node
    finally:
        stop.set()
        for executor, thread, members in spinners:
            thread.join(5.0)
            executor.shutdown()
            for n in members:
                n.destroy_node()
        for ctx in (graph, viewer):
            rclpy.shutdown(context=ctx)
            ctx.destroy()


def _axes_and_coordinator(ctx) -> list:
    axes = [AxisNode(a, context=ctx) for a in ('axis1', 'axis2', 'axis3')]
    return axes + [CoordinatorNode('coordinator', context=ctx)]


@pytest.mark.timeout(120)
def test_a_gateway_asked_as_soon_as_it_is_made_lists_every_live_gain_and_sets_through_the_nodes(tmp_path, ros_domain):
    with _graph_and_viewer(tmp_path, ros_domain, _axes_and_coordinator) as (nodes, viewer_node):
        gateway = ParameterGateway(viewer_node, ['axis1', 'axis2', 'axis3'])
        names = gateway.names()                     # at once: the clients were made a moment ago
        assert gateway.unanswered == []
        declared = {f'/{n.get_name()}.{d.name}' for n in nodes                # the nodes' own API, not a service
                    for d in n.describe_parameters(n.list_parameters([], 0).names)
                    if not d.read_only and d.name not in ('use_sim_time', 'start_type_description_service')}
        assert set(names) == declared
        assert {'/axis1.smc.damping', '/axis3.pid.pole_radps', '/coordinator.coupling.kp'} <= set(names)
        assert not any(name.startswith('/coordinator.reference') for name in names)
        axis2 = nodes[1]
        before = axis2.get_parameter('smc.damping').value
        refused = gateway.set('/axis2.smc.damping', -1.0)
        assert not refused.successful and 'smc.damping' in refused.reason and refused.value == before
        assert axis2.get_parameter('smc.damping').value == before
        accepted = gateway.set('/axis1.pid.pole_radps', 80)     # a whole number for a double gain
        assert accepted.successful and accepted.value == 80.0
        assert nodes[0].get_parameter('pid.pole_radps').value == 80.0


def _unconfigured_coordinator(ctx) -> list:
    with built_unconfigured():
        return [CoordinatorNode('coordinator', context=ctx)]


@pytest.mark.timeout(120)
def test_the_description_is_asked_until_the_coordinator_is_configured(tmp_path, ros_domain):
    """Before its configure, the coordinator has declared none of the description's
    parameters and rclpy answers a get with no values at all: that is "not yet" (the viewer
    once took it for a description, and its describing thread died on KeyError 'axes')."""
    with _graph_and_viewer(tmp_path, ros_domain, _unconfigured_coordinator) as ((coordinator,), viewer_node):
        client = AsyncParameterClient(viewer_node, '/coordinator')
        assert client.wait_for_services(timeout_sec=30.0)
        raw = client.get_parameters(list(DESCRIPTION_PARAMETERS))
        deadline = time.monotonic() + 10.0
        while not raw.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert raw.done() and list(raw.result().values) == []              # rclpy's answer, as it is
        assert fetch(client, list(DESCRIPTION_PARAMETERS)) is None          # unconfigured: not yet
        assert coordinator.trigger_configure() == TransitionCallbackReturn.SUCCESS
        values = fetch(client, list(DESCRIPTION_PARAMETERS))
        assert values is not None
        description = GraphDescription.from_parameters(values)
        assert description.axes == ('axis1', 'axis2', 'axis3')
        assert description.sample_time_s == load_scenario(SCENARIO).sample_time_s
