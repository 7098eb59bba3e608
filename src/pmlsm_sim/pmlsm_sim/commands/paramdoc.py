"""The nodes' ROS parameters as a reference page, generated from the nodes' own declarations.

``python -m pmlsm_sim.commands.paramdoc > doc/parameter-reference.md`` builds each node of the
graph once (in an rclpy Context of its own, on a domain claimed machine-wide, localhost
discovery) and lists every parameter it declares with its type, default, range, whether it
may change while the node runs, and its description: what ``ros2 param describe`` shows, for
every parameter at once. A test fails while the page is stale.
"""
from __future__ import annotations

import sys

from rcl_interfaces.msg import ParameterType
from rclpy.exceptions import ParameterUninitializedException

from pmlsm_msgs_py.core import dds_profiles
from pmlsm_sim.bench.params import sim_parameters
from pmlsm_sim.bench.scenario import load_scenario, scenario_from_dict

_TYPES = {ParameterType.PARAMETER_BOOL: 'bool', ParameterType.PARAMETER_INTEGER: 'int',
          ParameterType.PARAMETER_DOUBLE: 'float', ParameterType.PARAMETER_STRING: 'str',
          ParameterType.PARAMETER_STRING_ARRAY: 'str[]', ParameterType.PARAMETER_DOUBLE_ARRAY: 'float[]',
          ParameterType.PARAMETER_INTEGER_ARRAY: 'int[]', ParameterType.PARAMETER_BOOL_ARRAY: 'bool[]'}
#: Scenario whose loads the page shows (the sim declares a load's parameters only for the
#: kinds its axes carry): a random load on every axis, a spring on axis1, a step on axis3.
EXAMPLE_LOADS = {'axis1': [{'kind': 'spring', 'stiffness_Npm': 10000.0}, {'kind': 'random', 'variance_N2': 2.0}],
                 'axis3': [{'kind': 'step', 'time_s': 4.0, 'force_N': 50.0}, {'kind': 'mass', 'time_s': 6.0,
                                                                                 'mass_kg': 7.0}]}


def example_parameters() -> dict[str, dict[str, object]]:
    """Node parameters set for the page (the sim's loads), listed as examples."""
    data = dict(load_scenario('paper-noload-vgacc').source, loads=EXAMPLE_LOADS)
    loads = {k: v for k, v in sim_parameters(scenario_from_dict(data)).items() if k.startswith('loads.')}
    return {'sim': loads}
SKIPPED = ('use_sim_time', 'start_type_description_service')    # rclpy's own, on every node


def _cell(text: object) -> str:
    return str(text).replace('|', '\\|').replace('\n', ' ')


def _range(descriptor) -> str:
    for ranges in (descriptor.floating_point_range, descriptor.integer_range):
        if ranges:
            r = ranges[0]
            return f'[{r.from_value:g}, {r.to_value:g}]'
    return ''


def node_table(node, examples: dict[str, object]) -> list[str]:
    """One node's parameters as Markdown table rows."""
    rows = ['| parameter | type | default | range | live | description |', '|---|---|---|---|---|---|']
    for name in sorted(node.list_parameters([], 0).names):
        if name in SKIPPED:
            continue
        d = node.describe_parameter(name)
        try:
            value = node.get_parameter(name).value
        except ParameterUninitializedException:         # a list declared empty: unset unless given
            value = []
        if isinstance(value, float):
            value = f'{value:g}'
        elif isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
            value = '[' + ', '.join(f'{v:g}' if isinstance(v, float) else str(v) for v in value) + ']'
        value = f'(from the scenario; e.g. {value})' if name in examples else value
        rows.append(f'| `{name}` | {_TYPES.get(d.type, "?")} | {_cell(value)} | {_range(d)} | '
                    f'{"" if d.read_only else "yes"} | {_cell(d.description)} |')
    return rows


def page() -> str:
    """The whole reference page (Markdown)."""
    import rclpy  # deferred: rclpy and every node, only while the page is generated
    from rclpy.context import Context
    from rclpy.parameter import Parameter  # deferred: rclpy, only while the page is generated

    from pmlsm_axis.axis_node import AxisNode  # deferred: the nodes (rclpy), only while the page is generated
    from pmlsm_coordinator.coordinator_node import CoordinatorNode
    # deferred: the nodes (rclpy), only while the page is generated
    from pmlsm_identification.identifier_node import IdentifierNode
    # deferred: the node runtime (rclpy), only while the page is generated
    from pmlsm_msgs_py.runtime.domains import claim_domain


    from pmlsm_sim.sim_node import SimNode  # deferred: the nodes (rclpy), only while the page is generated
    # deferred: as above (and the CANopen stack)
    from pmlsm_sim.canopen.bridge_node import DriveBridgeNode
    dds_profiles.on_this_host()
    nodes = (('sim', 'sim', SimNode, 'pmlsm_sim sim_node'),
             ('sim (the drive bridge, in the sim\'s place)', 'sim', DriveBridgeNode, 'pmlsm_sim drive_bridge'),
             ('axis1', 'axis1', AxisNode, 'pmlsm_axis axis_node (one per axis)'),
             ('identifier', 'identifier', IdentifierNode, 'pmlsm_identification identifier_node'),
             ('coordinator', 'coordinator', CoordinatorNode, 'pmlsm_coordinator coordinator_node'))
    out = ['# Parameter reference', '',
           'Every ROS parameter of every node, generated from the nodes\' own declarations (which come from',
           'the config dataclasses\' field declarations, `pmlsm_msgs_py.core.spec`):',
           '`python -m pmlsm_sim.commands.paramdoc',
           '> doc/parameter-reference.md`; a test fails while this page is stale. *live*: may be set while the',
           'node runs (`ros2 param set`), validated as a whole; every other parameter is read-only. The launcher',
           'writes all of them into the run\'s `params.yaml` from the scenario.', '']
    given = example_parameters()
    with claim_domain(1, 99) as claim:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=claim.domain_id, args=['--ros-args', '--disable-rosout-logs'])
        try:
            for title, name, cls, command in nodes:
                examples = given.get(name, {})
                node = cls(name, context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in examples.items()])
                try:
                    out += [f'## {title}', '', f'`ros2 run {command}`', '', *node_table(node, examples), '']
                finally:
                    node.destroy_node()
        finally:
            rclpy.shutdown(context=ctx)
    return '\n'.join(out).rstrip('\n') + '\n'


def main() -> int:
    sys.stdout.write(page())
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
