"""``ros2 run pmlsm_identification identifier_node``: online M and B of every mover.

Takes the drives' state (/pmlsm/drive/state) and every axis's command
(/pmlsm/<axis>/current_command, whose ``vector.z`` is the thrust command F*), runs the RLS
identifier and publishes a1, a2, b0, b1, M, B, K and convergence per axis on
/pmlsm/identifier/estimates, stamped with the state sample used.

* lockstep: sample k is used once its state and the commands of sample k-1 (the thrust
  held from t_(k-1) to t_k) of every axis are in.
* realtime: each state is used at once with the newest commands.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from pmlsm_msgs_py import topics
from pmlsm_msgs_py.runtime import config_from_parameters, declare, declare_config, run_nodes
from pmlsm_msgs_py.views import ContractError, CurrentCommand, DriveState, Estimates

from .identifier import IdentifierConfig, MoverIdentifier


class IdentifierNode(Node):
    """The identifier of all axes as a node (see the module docstring)."""

    def __init__(self, node_name: str = 'identifier') -> None:
        super().__init__(node_name)
        self.axes = list(declare(self, 'axes', ['axis1', 'axis2', 'axis3'], 'axis names', read_only=True,
                                 array_type=ParameterType.PARAMETER_STRING_ARRAY))
        self.mode = declare(self, 'mode', 'lockstep', 'lockstep or realtime', read_only=True)
        n = len(self.axes)
        nominal_mass = declare(self, 'nominal_mass_kg', [5.0] * n, 'reported until a first estimate exists, kg',
                               read_only=True, array_type=ParameterType.PARAMETER_DOUBLE_ARRAY)
        nominal_friction = declare(self, 'nominal_friction_Nspm', [15.0] * n, 'reported until a first estimate, N*s/m',
                                   read_only=True, array_type=ParameterType.PARAMETER_DOUBLE_ARRAY)
        declare_config(self, 'identification', IdentifierConfig(), read_only=True)
        config = config_from_parameters(self, 'identification', IdentifierConfig)
        if len(nominal_mass) != n or len(nominal_friction) != n:
            raise ValueError(f'nominal_mass_kg, nominal_friction_Nspm: need {n} values each (one per axis)')
        self.identifier = MoverIdentifier(n, config, np.array(nominal_mass), np.array(nominal_friction))
        self.sample_time_s = config.sample_time_s
        self.period_ns = int(round(self.sample_time_s * 1e9))
        self.pub = self.create_publisher(JointState, topics.ESTIMATES, topics.CONTROL_QOS)
        self.create_subscription(JointState, topics.DRIVE_STATE, self.on_state, topics.CONTROL_QOS)
        for i, axis in enumerate(self.axes):
            self.create_subscription(Vector3Stamped, topics.current_command_topic(axis),
                                     lambda msg, i=i: self.on_command(i, msg), topics.CONTROL_QOS)
        self.states: dict[int, np.ndarray] = {}
        self.commands: dict[int, np.ndarray] = {}          # stamp -> thrust per axis (NaN: missing)
        self.latest_force = np.zeros(n)
        self.next_stamp = 0
        self.rejected = 0
        self.finished = False
        self._msg = JointState()
        self._order: list[int] | None = None

    def on_state(self, msg: JointState) -> None:
        try:
            state = DriveState.from_msg(msg)
            if self._order is None:
                self._order = [state.names.index(a) for a in self.axes]
        except (ContractError, ValueError):
            self.rejected += 1
            return
        y = state.position_m[self._order]
        if self.mode == 'realtime':
            self.identify(state.stamp_ns, y, self.latest_force)
            return
        self.states[state.stamp_ns] = y
        self.try_identify()

    def on_command(self, axis: int, msg: Vector3Stamped) -> None:
        try:
            cmd = CurrentCommand.from_msg(msg)
        except ContractError:
            self.rejected += 1
            return
        self.latest_force[axis] = cmd.thrust_N
        if self.mode == 'lockstep':
            row = self.commands.setdefault(cmd.stamp_ns, np.full(len(self.axes), np.nan))
            row[axis] = cmd.thrust_N
            self.try_identify()

    def try_identify(self) -> None:
        while self.next_stamp in self.states:
            stamp = self.next_stamp
            if stamp == 0:
                force = np.zeros(len(self.axes))
            else:
                row = self.commands.get(stamp - self.period_ns)
                if row is None or np.isnan(row).any():
                    return
                force = self.commands.pop(stamp - self.period_ns)
            self.identify(stamp, self.states.pop(stamp), force)
            self.next_stamp = stamp + self.period_ns

    def identify(self, stamp_ns: int, position_m: np.ndarray, force_N: np.ndarray) -> None:
        ident = self.identifier
        ident.update(stamp_ns * 1e-9, self.sample_time_s, position_m, force_N)
        est = Estimates(stamp_ns, self.axes, ident.arx, ident.mass_kg, ident.friction_Nspm, ident.stiffness_Npm,
                        ident.converged)
        self.pub.publish(est.to_msg(self._msg))


def main(args: list[str] | None = None) -> int:
    return run_nodes([IdentifierNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
