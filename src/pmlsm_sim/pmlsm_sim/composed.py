"""``ros2 run pmlsm_sim composed --axes axis1 axis2 axis3 --ros-args --params-file P``.

Every node of the graph (sim, one axis node per axis, identifier, coordinator) in one
process on one executor (rclpy's EventsExecutor, spun with finite timeouts): no
inter-process hops, so lockstep runs several times faster. Parameters come from the same
file as for separate processes (each node picks its own section by node name).
"""
from __future__ import annotations

import argparse
import sys

from pmlsm_axis.axis_node import AxisNode
from pmlsm_coordinator.coordinator_node import CoordinatorNode
from pmlsm_identification.identifier_node import IdentifierNode
from pmlsm_msgs_py.runtime import run_nodes

from .sim_node import SimNode


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    own = argv[:len(argv) - len(ros_args)]
    parser = argparse.ArgumentParser(prog='composed', description=__doc__.splitlines()[0])
    parser.add_argument('--axes', nargs='+', required=True, help='axis names (one axis node each)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    opts = parser.parse_args(own)
    factories = [lambda: SimNode('sim')] + [lambda a=a: AxisNode(a) for a in opts.axes] + \
        [lambda: IdentifierNode('identifier'), lambda: CoordinatorNode('coordinator')]

    def done(nodes):
        return nodes[0].finished and nodes[-1].finished
    return run_nodes(factories, ['composed', *ros_args], executor_kind=opts.executor, done=done)


if __name__ == '__main__':
    raise SystemExit(main())
