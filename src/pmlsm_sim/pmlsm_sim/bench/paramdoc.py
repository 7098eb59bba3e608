"""The nodes' ROS parameters as a reference page, generated from the nodes' own declarations.

``python -m pmlsm_sim.bench.paramdoc > doc/parameter-reference.md`` builds each node of the
graph once (in an rclpy Context of its own, on a domain claimed machine-wide, localhost
discovery) and lists every parameter it declares with its type, default, range, whether it
may change while the node runs, and its description: what ``ros2 param describe`` shows, for
every parameter at once. A test fails while the page is stale.
"""
from __future__ import annotations

import os
import sys

from rcl_interfaces.msg import ParameterType

_TYPES = {ParameterType.PARAMETER_BOOL: 'bool', ParameterType.PARAMETER_INTEGER: 'int',
          ParameterType.PARAMETER_DOUBLE: 'float', ParameterType.PARAMETER_STRING: 'str',
          ParameterType.PARAMETER_STRING_ARRAY: 'str[]', ParameterType.PARAMETER_DOUBLE_ARRAY: 'float[]',
          ParameterType.PARAMETER_INTEGER_ARRAY: 'int[]', ParameterType.PARAMETER_BOOL_ARRAY: 'bool[]'}
#: Node parameters set for the page (the sim needs a scenario); listed as such.
EXAMPLES = {'sim': {'scenario_file': 'paper-noload-vgacc'}}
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
    for name in sorted(node._parameters):
        if name in SKIPPED:
            continue
        d = node.describe_parameter(name)
        value = node.get_parameter(name).value
        value = f'(required; e.g. {value})' if name in examples else value
        if isinstance(value, float):
            value = f'{value:g}'
        elif isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
            value = '[' + ', '.join(f'{v:g}' if isinstance(v, float) else str(v) for v in value) + ']'
        rows.append(f'| `{name}` | {_TYPES.get(d.type, "?")} | {_cell(value)} | {_range(d)} | '
                    f'{"" if d.read_only else "yes"} | {_cell(d.description)} |')
    return rows


def page() -> str:
    """The whole reference page (Markdown)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from pmlsm_axis.axis_node import AxisNode
    from pmlsm_coordinator.coordinator_node import CoordinatorNode
    from pmlsm_identification.identifier_node import IdentifierNode
    from pmlsm_msgs_py.domains import claim_domain

    from ..sim_node import SimNode
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    nodes = (('sim', SimNode, 'pmlsm_sim sim_node'), ('axis1', AxisNode, 'pmlsm_axis axis_node (one per axis)'),
             ('identifier', IdentifierNode, 'pmlsm_identification identifier_node'),
             ('coordinator', CoordinatorNode, 'pmlsm_coordinator coordinator_node'))
    out = ['# Parameter reference', '',
           'Every ROS parameter of every node, generated from the nodes\' own declarations (which come from',
           'the config dataclasses\' field declarations, `pmlsm_msgs_py.spec`): `python -m pmlsm_sim.bench.paramdoc',
           '> doc/parameter-reference.md`; a test fails while this page is stale. *live*: may be set while the',
           'node runs (`ros2 param set`), validated as a whole; every other parameter is read-only. The launcher',
           'writes all of them into the run\'s `params.yaml` from the scenario.', '']
    with claim_domain(1, 99) as claim:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=claim.domain_id, args=['--ros-args', '--disable-rosout-logs'])
        try:
            for name, cls, command in nodes:
                examples = EXAMPLES.get(name, {})
                node = cls(name, context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in examples.items()])
                try:
                    out += [f'## {name}', '', f'`ros2 run {command}`', '', *node_table(node, examples), '']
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
