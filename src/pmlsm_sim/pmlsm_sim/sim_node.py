"""``ros2 run pmlsm_sim sim_node``: the simulated drives and motors of a scenario.

The drive side of the graph (:class:`pmlsm_sim.drive_side.node.DriveSideNode`: drive state
out on /pmlsm/drive/state, one current command per axis in, watchdog, quick stop, faults,
reset, lockstep and real time; its module docstring says how) over the simulated cabinet
(:mod:`pmlsm_sim.cabinet`: motors, drive models, current loop, encoder and loads per axis,
all read-only parameters; :class:`pmlsm_sim.drives.SimulatedDrives`). In lockstep the run is
identical to the in-process engine.

Beyond the drive side's trace, ``sim_trace.npz`` holds what only a simulation knows: the
movers' true positions and velocities and the i_q the current loop reached; the summary
counts the samples in which a drive's voltage saturated. On SIGINT/SIGTERM the quick stop
to rest is computed at once, in simulated time.
"""
from __future__ import annotations

import numpy as np
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from pmlsm_msgs_py.core.quickstop import QuickStopConfig
from pmlsm_msgs_py.runtime.callback_timing import committed
from pmlsm_msgs_py.runtime.main import run_nodes
from pmlsm_msgs_py.runtime.parameters import declare, declare_axes
from pmlsm_sim.cabinet import Cabinet, cabinet_from, declarations, load_declarations
from pmlsm_sim.drive_side.interface import Drives
from pmlsm_sim.drive_side.node import DriveSideNode
from pmlsm_sim.drives import SimulatedDrives

__all__ = ['SimNode', 'declare_cabinet', 'main']

_ARRAY_TYPES = {float: ParameterType.PARAMETER_DOUBLE_ARRAY, int: ParameterType.PARAMETER_INTEGER_ARRAY,
                str: ParameterType.PARAMETER_STRING_ARRAY}
_UNSET = {float: Parameter.Type.DOUBLE_ARRAY, int: Parameter.Type.INTEGER_ARRAY}


def declare_cabinet(node: Node) -> Cabinet:
    """Declare the cabinet's parameters (:mod:`pmlsm_sim.cabinet`: motors, drive models,
    current loop, encoder, loads per axis; all read-only) and return the cabinet they give."""
    axes = declare_axes(node)
    values: dict[str, object] = {}
    for name, (default, description) in declarations(axes).items():
        kind = type(default[0]) if isinstance(default, list) else None
        values[name] = declare(node, name, default, description, read_only=True,
                               array_type=_ARRAY_TYPES[kind] if kind else None)
    for axis in axes:
        kinds = declare(node, f'loads.{axis}.kinds', [], f'the loads on {axis}, in order (spring, random, step, '
                        'mass; each kind\'s fields are loads.<axis>.<kind>.<field>, one entry per load)',
                        read_only=True, array_type=ParameterType.PARAMETER_STRING_ARRAY)
        values[f'loads.{axis}.kinds'] = list(kinds)
        for name, (kind, default, description) in load_declarations(axis, kinds).items():
            values[name] = declare(node, name, default if default is not None else _UNSET[kind], description,
                                   read_only=True, array_type=_ARRAY_TYPES[kind])
    return cabinet_from(axes, values)


class SimNode(DriveSideNode):
    """The simulated drive cabinet as a node (see the module docstring)."""

    REPORTER = 'sim'
    TRACE_FILE = 'sim_trace.npz'

    def __init__(self, node_name: str = 'sim', **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)

    def build_drives(self, quick_stop: QuickStopConfig) -> tuple[list[str], Drives, np.ndarray]:
        """The cabinet's parameters; its drives, their kernels loaded."""
        self.cabinet = declare_cabinet(self)
        self.sim_drives: SimulatedDrives = self.cabinet.drives(self.n_samples, self.sample_time_s, quick_stop)
        self.sim_drives.warm_up()
        peak = np.array([m.peak_current_A for m in self.cabinet.motors])
        return list(self.cabinet.axes), self.sim_drives, peak

    def allocate_trace(self, n: int) -> None:
        super().allocate_trace(n)
        self.trace_true = committed((self.n_samples, n))       # the movers' true positions, m
        self.trace_true_v = committed((self.n_samples, n))     # and velocities, m/s
        self.trace_iq = committed((self.n_samples, n))         # the i_q the current loop reached, A

    def record_measurement(self, k: int) -> None:
        plant = self.sim_drives.plant
        self.trace_true[k] = plant.position_m
        self.trace_true_v[k] = plant.velocity_mps
        self.trace_iq[k] = plant.current_dq_A[:, 1]

    def trace_arrays(self) -> dict[str, np.ndarray]:
        return {**super().trace_arrays(), 'true_position': self.trace_true, 'true_velocity': self.trace_true_v,
                'iq': self.trace_iq}

    def drive_figures(self) -> dict[str, object]:
        return {'saturated_samples': self.sim_drives.plant.saturated_samples}


def main(args: list[str] | None = None) -> int:
    return run_nodes([SimNode], args, done=lambda nodes: nodes[0].finished)


if __name__ == '__main__':
    raise SystemExit(main())
