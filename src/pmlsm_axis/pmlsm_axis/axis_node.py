"""``ros2 run pmlsm_axis axis_node --ros-args -p axis:=axis2``: one motor's position loop.

Takes the drives' state (/pmlsm/drive/state, its own axis by name) and the coordinator's
setpoint (/pmlsm/coordinator/setpoint: the coupled reference r + c_i and dr/dt, d2r/dt2),
runs the sliding-mode law (or the PID baseline) and sends i_q* (i_d* = 0) to its drive on
/pmlsm/<axis>/current_command, stamped with the state sample it answers.

* lockstep: sample k is answered once both the state and the setpoint stamped k are in.
* realtime: each state is answered at once with the newest setpoint.

Callbacks only store samples; the control step runs on complete samples. Malformed or
non-finite messages are refused and counted (they never reach the controller). The gains
(``smc.*``, ``pid.*``) may be changed while running; any other parameter is read-only.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pmlsm_msgs_py import topics
from pmlsm_msgs_py.runtime import config_from_parameters, declare, declare_config, run_nodes, validating_callback
from pmlsm_msgs_py.views import ContractError, CurrentCommand, DriveState, Setpoint

from .axis import AxisConfig, AxisController, AxisInputError
from .pid import PidGains
from .smc import SmcGains

SMC_RANGES = {'natural_frequency_radps': (0.1, 1e4), 'damping': (0.1, 10.0), 'surface_slope_per_s': (0.0, 1e5),
              'reaching_rate_per_s': (0.0, 1e5), 'reaching_state_gain_per_s': (0.0, 1e5),
              'switching_force_N': (0.0, 1e6), 'boundary_layer_mps': (1e-9, 1e3)}
PID_RANGES = {'pole_radps': (0.1, 1e4)}


class AxisNode(Node):
    """One axis's position loop as a node (see the module docstring)."""

    def __init__(self, node_name: str = 'axis', **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)
        self.axis = declare(self, 'axis', node_name, 'axis name as in the drive state', read_only=True)
        self.mode = declare(self, 'mode', 'lockstep', 'lockstep or realtime', read_only=True)
        self.sample_time_s = declare(self, 'sample_time_s', 1e-3, 'position loop period, s', read_only=True,
                                     low=1e-4, high=0.01)
        base = AxisConfig()
        values = declare_config(self, '', base, {
            'controller': 'position law: smc or pid',
            'nominal_mass_kg': 'mover mass the law assumes, kg',
            'nominal_friction_Nspm': 'viscous friction the law assumes, N*s/m',
            'force_constant_NpA': 'thrust constant k_t, N/A',
            'peak_current_A': 'largest |i_q*| sent to the drive, A',
            'velocity_cutoff_hz': 'encoder velocity filter cut-off, Hz'},
            ranges={'nominal_mass_kg': (1e-3, 1e4), 'nominal_friction_Nspm': (0.0, 1e5),
                    'force_constant_NpA': (1e-3, 1e5), 'peak_current_A': (1e-3, 1e5),
                    'velocity_cutoff_hz': (1.0, 1e5)},
            read_only=True, skip=('smc', 'pid'))
        declare_config(self, 'smc', SmcGains(), ranges=SMC_RANGES)
        declare_config(self, 'pid', PidGains(), ranges=PID_RANGES)
        self.config = AxisConfig(**values, smc=config_from_parameters(self, 'smc', SmcGains),
                                 pid=config_from_parameters(self, 'pid', PidGains))
        self.controller = AxisController([self.config])
        validating_callback(self, self.apply_parameters)

        self.command_pub = self.create_publisher(Vector3Stamped, topics.current_command_topic(self.axis),
                                                 topics.CONTROL_QOS)
        self.create_subscription(JointState, topics.DRIVE_STATE, self.on_state, topics.CONTROL_QOS)
        self.create_subscription(JointTrajectory, topics.SETPOINT, self.on_setpoint, topics.CONTROL_QOS)
        self.period_ns = int(round(self.sample_time_s * 1e9))
        self.states: dict[int, float] = {}                     # stamp -> encoder position, m
        self.setpoints: dict[int, tuple[float, float, float]] = {}
        self.latest_setpoint: tuple[float, float, float] | None = None
        self.next_stamp = 0
        self.index: int | None = None
        self.rejected = 0
        self.answered = 0
        self.finished = False
        self._msg = Vector3Stamped()
        self._one = np.zeros(1)

    def apply_parameters(self, changes: dict[str, object]) -> None:
        """Validate and apply gain changes; anything invalid raises and changes nothing."""
        smc = {k[4:]: v for k, v in changes.items() if k.startswith('smc.')}
        pid = {k[4:]: v for k, v in changes.items() if k.startswith('pid.')}
        if not smc and not pid:
            return
        for name, value in {**smc, **pid}.items():
            low, high = {**SMC_RANGES, **PID_RANGES}[name]
            if not (isinstance(value, (int, float)) and low <= value <= high):
                raise ValueError(f'{name} = {value!r} is outside the allowed range [{low}, {high}]')
        config = dataclasses.replace(self.config, smc=dataclasses.replace(self.config.smc, **smc),
                                     pid=dataclasses.replace(self.config.pid, **pid))
        new = AxisController([config])
        old = self.controller
        new.velocity = old.velocity                      # keep the estimator and integral states
        if type(new.law) is type(old.law):
            for attr in ('z', 'integral', 'surface'):
                if hasattr(old.law, attr):
                    setattr(new.law, attr, getattr(old.law, attr))
            if hasattr(old.law, '_started'):
                new.law._started = old.law._started
        self.config, self.controller = config, new
        self.get_logger().info(f'gains changed: {smc or pid}')

    def on_state(self, msg: JointState) -> None:
        try:
            state = DriveState.from_msg(msg)
            if self.index is None:
                self.index = state.names.index(self.axis)
        except (ContractError, ValueError):
            self.rejected += 1
            return
        position = float(state.position_m[self.index])
        if self.mode == 'realtime':
            if self.latest_setpoint is not None:
                self.control(state.stamp_ns, position, self.latest_setpoint)
            return
        self.states[state.stamp_ns] = position
        self.try_control()

    def on_setpoint(self, msg: JointTrajectory) -> None:
        try:
            sp = Setpoint.from_msg(msg)
            i = sp.names.index(self.axis)
        except (ContractError, ValueError):
            self.rejected += 1
            return
        point = msg.points[0]
        value = (float(point.positions[i]), sp.rate_mps, sp.accel_mps2)
        self.latest_setpoint = value
        if self.mode == 'lockstep':
            self.setpoints[sp.stamp_ns] = value
            self.try_control()

    def try_control(self) -> None:
        """Answer every sample whose state and setpoint are both in, in order."""
        while self.next_stamp in self.states and self.next_stamp in self.setpoints:
            stamp = self.next_stamp
            position = self.states.pop(stamp)
            self.control(stamp, position, self.setpoints.pop(stamp))
            self.next_stamp = stamp + self.period_ns
        # Drop anything older than what has been answered (duplicates, stale samples).
        for book in (self.states, self.setpoints):
            for old in [s for s in book if s < self.next_stamp]:
                del book[old]
                self.rejected += 1

    def control(self, stamp_ns: int, position_m: float, setpoint: tuple[float, float, float]) -> None:
        coupled_reference, rate, accel = setpoint
        self._one[0] = position_m
        t = stamp_ns * 1e-9
        try:
            iq = self.controller.update(t, self.sample_time_s, self._one, coupled_reference, rate, accel, 0.0)
        except AxisInputError:
            self.rejected += 1
            return
        thrust = self.controller.force_constant * iq
        self.command_pub.publish(CurrentCommand(stamp_ns, self.axis, float(iq[0]), float(thrust[0])).to_msg(self._msg))
        self.answered += 1


def main(args: list[str] | None = None) -> int:
    return run_nodes([AxisNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
