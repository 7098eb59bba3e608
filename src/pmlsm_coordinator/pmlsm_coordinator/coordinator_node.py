"""``ros2 run pmlsm_coordinator coordinator_node``: reference, synergistic errors, compensation.

Takes the drives' state (/pmlsm/drive/state) and the identifier's estimates
(/pmlsm/identifier/estimates); publishes each axis's setpoint on /pmlsm/coordinator/setpoint
(the coupled reference r + c_i with dr/dt and d2r/dt2) and the errors and gains on
/pmlsm/coordinator/status.

Timing (as in the engine): from the state of sample k and the estimates of sample k-1 it
computes the compensation for sample k+1 and publishes the setpoint stamped k+1; the setpoint
of sample 0 (no compensation) goes out with the first state. In realtime mode it uses the
newest estimates instead of waiting for those of sample k-1.

With ``run_samples`` > 0 the node writes ``coordinator_trace.npz`` into ``output_dir`` after
that many samples (once the estimates of the last one are in) and exits.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from pmlsm_msgs_py import topics
from pmlsm_msgs_py.runtime import config_from_parameters, declare, declare_config, run_nodes, validating_callback
from pmlsm_msgs_py.views import ContractError, CoordinatorStatus, DriveState, Estimates, Setpoint

from .coupling import STRATEGIES, Coordinator, CoordinatorConfig, CouplingPid
from .fuzzy import FuzzyScheduleConfig
from .reference import REFERENCE_KINDS


class CoordinatorNode(Node):
    """The coordinator as a node (see the module docstring)."""

    def __init__(self, node_name: str = 'coordinator', **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)
        self.axes = list(declare(self, 'axes', ['axis1', 'axis2', 'axis3'], 'axis names, in ring order',
                                 read_only=True, array_type=ParameterType.PARAMETER_STRING_ARRAY))
        n = len(self.axes)
        self.mode = declare(self, 'mode', 'lockstep', 'lockstep or realtime', read_only=True)
        self.sample_time_s = declare(self, 'sample_time_s', 1e-3, 'position loop period, s', read_only=True,
                                     low=1e-4, high=0.01)
        strategy = declare(self, 'strategy', 'vgacc', f'one of {", ".join(STRATEGIES)}', read_only=True)
        self.run_samples = declare(self, 'run_samples', 0, 'samples to run before writing the trace and exiting '
                                   '(0: run until stopped)', read_only=True, low=0, high=2**40)
        self.output_dir = Path(declare(self, 'output_dir', '.', 'directory for coordinator_trace.npz', read_only=True))
        nominal_mass = declare(self, 'nominal_mass_kg', [5.0] * n, 'per-axis nominal mass, kg', read_only=True,
                               array_type=ParameterType.PARAMETER_DOUBLE_ARRAY)
        nominal_friction = declare(self, 'nominal_friction_Nspm', [15.0] * n, 'per-axis nominal friction, N*s/m',
                                   read_only=True, array_type=ParameterType.PARAMETER_DOUBLE_ARRAY)
        kind = declare(self, 'reference.kind', 'square', f'one of {", ".join(REFERENCE_KINDS)}', read_only=True)
        ref_values = {
            'amplitude_m': declare(self, 'reference.amplitude_m', 0.03, 'amplitude, m', read_only=True,
                                   low=-10.0, high=10.0),
            'frequency_hz': declare(self, 'reference.frequency_hz', 0.2, 'square-wave frequency, Hz', read_only=True,
                                    low=1e-3, high=100.0),
            'move_time_s': declare(self, 'reference.move_time_s', 0.2, 'p2p move time, s', read_only=True,
                                   low=1e-3, high=1e3),
            'time_s': declare(self, 'reference.time_s', 0.0, 'step time, s', read_only=True, low=0.0, high=1e6)}
        if kind not in REFERENCE_KINDS:
            raise ValueError(f'reference.kind = {kind!r}; allowed: {", ".join(REFERENCE_KINDS)}')
        import inspect
        wanted = inspect.signature(REFERENCE_KINDS[kind]).parameters
        self.reference = REFERENCE_KINDS[kind](**{k: v for k, v in ref_values.items() if k in wanted})
        declare_config(self, 'coupling', CouplingPid(), ranges={
            'kp': (0.0, 1e6), 'ki': (0.0, 1e6), 'kd': (0.0, 1e6), 'derivative_cutoff_hz': (0.1, 1e5),
            'max_compensation_m': (1e-9, 1.0)})
        declare_config(self, 'fuzzy', FuzzyScheduleConfig(), read_only=True)
        config = CoordinatorConfig(strategy=strategy, coupling=config_from_parameters(self, 'coupling', CouplingPid),
                                   fuzzy=config_from_parameters(self, 'fuzzy', FuzzyScheduleConfig))
        if len(nominal_mass) != n or len(nominal_friction) != n:
            raise ValueError(f'nominal_mass_kg, nominal_friction_Nspm: need {n} values each (one per axis)')
        self.coordinator = Coordinator(config, np.array(nominal_mass), np.array(nominal_friction))
        validating_callback(self, self.apply_parameters)

        self.setpoint_pub = self.create_publisher(JointTrajectory, topics.SETPOINT, topics.CONTROL_QOS)
        self.status_pub = self.create_publisher(JointState, topics.COORDINATOR_STATUS, topics.CONTROL_QOS)
        self.create_subscription(JointState, topics.DRIVE_STATE, self.on_state, topics.CONTROL_QOS)
        self.create_subscription(JointState, topics.ESTIMATES, self.on_estimates, topics.CONTROL_QOS)
        self.period_ns = int(round(self.sample_time_s * 1e9))
        self.states: dict[int, np.ndarray] = {}
        self.estimates: dict[int, Estimates] = {}
        self.latest_estimates: Estimates | None = None
        self.next_stamp = 0
        self.last_sample = -1          # newest sample coordinated
        self.rejected = 0
        self.finished = False
        self.comp = np.zeros(n)
        self.comp_gains = np.ones(n)
        self._order: list[int] | None = None
        self._setpoint_msg = JointTrajectory()
        self._status_msg = JointState()
        size = max(self.run_samples, 1)
        self.trace = {k: np.zeros((size, n)) for k in ('position', 'compensation', 'gain', 'mass_hat',
                                                       'friction_hat', 'converged')}
        self.trace['t'] = np.zeros(size)
        self.trace['reference'] = np.zeros(size)
        self.final_stiffness = np.zeros(n)

    def apply_parameters(self, changes: dict[str, object]) -> None:
        """Coupling PID gains may change while running (validated as a whole)."""
        pid = {k[len('coupling.'):]: v for k, v in changes.items() if k.startswith('coupling.')}
        if pid:
            import dataclasses
            cfg = self.coordinator.config
            new_pid = dataclasses.replace(cfg.coupling, **pid)           # raises with the field's range
            self.coordinator.config = dataclasses.replace(cfg, coupling=new_pid)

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
            self.coordinate(state.stamp_ns, y, self.latest_estimates)
            return
        self.states[state.stamp_ns] = y
        self.try_coordinate()

    def on_estimates(self, msg: JointState) -> None:
        try:
            est = Estimates.from_msg(msg)
        except ContractError:
            self.rejected += 1
            return
        self.latest_estimates = est
        if self.mode == 'lockstep':
            self.estimates[est.stamp_ns] = est
        k = est.stamp_ns // self.period_ns
        if 0 <= k < self.run_samples:
            self.trace['mass_hat'][k] = est.mass_kg
            self.trace['friction_hat'][k] = est.friction_Nspm
            self.trace['converged'][k] = est.converged
            self.final_stiffness = est.stiffness_Npm
            if k >= self.run_samples - 1 and self.last_sample >= self.run_samples - 1:
                self.finish()
        if self.mode == 'lockstep':
            self.try_coordinate()

    def try_coordinate(self) -> None:
        while self.next_stamp in self.states:
            stamp = self.next_stamp
            previous = None
            if stamp > 0:
                previous = self.estimates.pop(stamp - self.period_ns, None)
                if previous is None:
                    return
            self.coordinate(stamp, self.states.pop(stamp), previous)
            self.next_stamp = stamp + self.period_ns

    def publish_setpoint(self, k: int, comp: np.ndarray) -> None:
        r, rate, accel = self.reference.sample(k * self.sample_time_s)
        self.setpoint_pub.publish(Setpoint(k * self.period_ns, self.axes, r, rate, accel, comp)
                                  .to_msg(self._setpoint_msg))

    def coordinate(self, stamp_ns: int, position_m: np.ndarray, est: Estimates | None) -> None:
        k = stamp_ns // self.period_ns
        self.last_sample = max(self.last_sample, k)
        if k == 0:
            self.publish_setpoint(0, self.comp)
        t = k * self.sample_time_s
        r, _, _ = self.reference.sample(t)
        coord = self.coordinator
        if est is None:
            comp_next = coord.update(t, self.sample_time_s, r, position_m, coord.nominal_mass, coord.nominal_friction,
                                     np.zeros(len(self.axes), dtype=bool))
        else:
            comp_next = coord.update(t, self.sample_time_s, r, position_m, est.mass_kg, est.friction_Nspm,
                                     est.converged)
        if self.status_pub.get_subscription_count():          # monitoring only: skip the cost when unwatched
            self.status_pub.publish(CoordinatorStatus(stamp_ns, self.axes, coord.errors, coord.synergistic,
                                                      coord.gains).to_msg(self._status_msg))
        if k < self.run_samples:
            tr = self.trace
            tr['t'][k], tr['reference'][k] = t, r
            tr['position'][k], tr['compensation'][k], tr['gain'][k] = position_m, self.comp, self.comp_gains
        self.comp = comp_next.copy()
        self.comp_gains = coord.gains.copy()         # the gains that went into self.comp
        self.publish_setpoint(k + 1, self.comp)
        if self.run_samples and k >= self.run_samples - 1 and self.latest_estimates is not None and \
                self.latest_estimates.stamp_ns >= (self.run_samples - 1) * self.period_ns:
            self.finish()

    def finish(self) -> None:
        if self.finished:
            return
        self.output_dir.mkdir(parents=True, exist_ok=True)
        np.savez(self.output_dir / 'coordinator_trace.npz', stiffness_hat=self.final_stiffness, **self.trace)
        self.get_logger().info(f'run finished after {self.run_samples} samples; rejected {self.rejected}')
        self.finished = True


def main(args: list[str] | None = None) -> int:
    return run_nodes([CoordinatorNode], args, done=lambda nodes: nodes[0].finished)


if __name__ == '__main__':
    raise SystemExit(main())
