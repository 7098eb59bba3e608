"""``ros2 run pmlsm_sim sim_node``: the simulated drives and motors of a scenario.

Publishes the drives' measurements on /pmlsm/drive/state (and /clock in lockstep), takes
one current command per axis on /pmlsm/<axis>/current_command.

* lockstep (default): sample k is published only after every axis has answered sample
  k-1; the run is deterministic and identical to the in-process engine.
* realtime: a wall-clock timer steps the drives at 1/T_s; each drive holds the last valid
  command it has. A command that has not arrived for the sample being stepped is a deadline
  miss; latency from publishing a state to receiving its command is recorded.

Nothing moves before every axis, the identifier and the coordinator are matched. Commands
that are malformed, non-finite, above the peak current, for an unknown axis, or stamped for
another sample are refused and counted; they never reach a motor model. At the end of the
run the node writes ``sim_trace.npz`` and ``sim_summary.json`` into ``output_dir`` and exits.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from pmlsm_msgs_py import topics
from pmlsm_msgs_py.runtime import declare, run_nodes
from pmlsm_msgs_py.views import ContractError, CurrentCommand, DriveState, ns_to_stamp

from .bench.scenario import load_scenario
from .drives import SimulatedDrives

MODES = ('lockstep', 'realtime')


class SimNode(Node):
    """The drive cabinet as a node (see the module docstring)."""

    def __init__(self, node_name: str = 'sim', **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)
        scenario_file = declare(self, 'scenario_file', '', 'scenario YAML (or shipped name) with motors and loads',
                                read_only=True)
        self.mode = declare(self, 'mode', 'lockstep', 'lockstep or realtime', read_only=True)
        self.output_dir = Path(declare(self, 'output_dir', '.', 'directory for sim_trace.npz', read_only=True))
        self.extra_subscribers = declare(
            self, 'extra_subscribers', 0, 'subscribers beyond the graph itself (a recorder: 1) that every topic '
            'must have before motion starts', read_only=True, low=0, high=100)
        self.clock_every = declare(self, 'clock_period_samples', 10,
                                   'publish /clock every this many samples (lockstep); the nodes read no time '
                                   'for control, every control message carries its exact sample stamp',
                                   read_only=True, low=1, high=1000)
        self.start_timeout_s = declare(self, 'start_timeout_s', 60.0, 'longest wait for the graph to match, s',
                                       read_only=True, low=0.1, high=3600.0)
        if self.mode not in MODES:
            raise ValueError(f'mode = {self.mode!r}; allowed: {", ".join(MODES)}')
        if not scenario_file:
            raise ValueError('scenario_file: a scenario is required')
        sc = self.scenario = load_scenario(scenario_file)
        self.names = sc.axis_names
        self.n_samples = int(round(sc.duration_s / sc.sample_time_s))
        self.period_ns = int(round(sc.sample_time_s * 1e9))
        self.drives = SimulatedDrives(sc.motors, sc.loads, self.n_samples, sc.sample_time_s, sc.current_loop,
                                      sc.encoder.resolution_m)
        self.peak_current = np.array([m.peak_current_A for m in sc.motors])
        n, extra = len(self.names), self.extra_subscribers
        # Who must listen before anything moves: the graph's own nodes, plus any recorder.
        self.expected = {topics.DRIVE_STATE: n + 2 + extra, topics.SETPOINT: n + extra,
                         topics.ESTIMATES: 1 + extra, topics.COORDINATOR_STATUS: extra,
                         **{topics.current_command_topic(a): 1 + extra for a in self.names}}
        self.state_pub = self.create_publisher(JointState, topics.DRIVE_STATE, topics.CONTROL_QOS)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, topics.CLOCK_QOS) if self.mode == 'lockstep' else None
        self.command_subs = [
            self.create_subscription(Vector3Stamped, topics.current_command_topic(name),
                                     lambda msg, i=i: self.on_command(i, msg), topics.CONTROL_QOS)
            for i, name in enumerate(self.names)]
        n = len(self.names)
        self.pending = np.zeros(n)                  # i_q* for the sample being stepped, A
        self.pending_thrust = np.zeros(n)           # its thrust command F*, N
        self.applied_thrust = np.zeros(n)           # F* held over the previous sample, N
        self.held_thrust = np.zeros(n)
        self.answered = np.zeros(n, dtype=bool)
        self.held = np.zeros(n)                     # last valid command (realtime hold), A
        self.rejected = {'malformed': 0, 'unknown_axis': 0, 'late': 0, 'wrong_sample': 0}
        self.trace_y = np.zeros((self.n_samples, n))
        self.trace_true = np.zeros((self.n_samples, n))
        self.trace_iq_ref = np.zeros((self.n_samples, n))
        self.trace_iq = np.zeros((self.n_samples, n))
        self.latency_ns: list[int] = []
        self.deadline_misses = 0
        self.misses_in_a_row_max = 0
        self._miss_run = 0
        self._published_at = 0
        self.sample = 0
        self.started = False
        self.finished = False
        self.exit_status = 0
        self._state_msg = JointState()
        self._clock_msg = Clock()
        self._wait_started = time.monotonic()
        self.wall_start = 0.0
        self.start_timer = self.create_timer(0.01, self.on_start_check)
        self.step_timer = None
        self.get_logger().info(f'{sc.name}: {n} axes, {self.n_samples} samples, mode {self.mode}')

    # -- start-up --------------------------------------------------------------------------

    def on_start_check(self) -> None:
        """Start once every node is matched; give up after start_timeout_s."""
        subscribers = {t: self.count_subscribers(t) for t in self.expected}
        commanders = [self.count_publishers(topics.current_command_topic(n)) for n in self.names]
        if all(subscribers[t] >= need for t, need in self.expected.items()) and all(c >= 1 for c in commanders):
            self.start_timer.cancel()
            self.started = True
            self.wall_start = time.perf_counter()
            self.get_logger().info('graph matched: starting motion')
            self.publish_state()
            if self.mode == 'realtime':
                self.step_timer = self.create_timer(self.scenario.sample_time_s, self.on_realtime_tick)
        elif time.monotonic() - self._wait_started > self.start_timeout_s:
            self.get_logger().error(f'graph not matched after {self.start_timeout_s} s: subscribers {subscribers} '
                                    f'(needed {self.expected}), command publishers {commanders}')
            self.exit_status = 3
            self.finished = True

    # -- the sample loop ---------------------------------------------------------------------

    def publish_state(self) -> None:
        """Measure sample k and publish it (with /clock in lockstep)."""
        k = self.sample
        y, velocity, _ = self.drives.measure()
        self.trace_y[k] = y
        self.trace_true[k] = self.drives.plant.position_m
        self.trace_iq[k] = self.drives.plant.current_dq_A[:, 1]
        stamp_ns = k * self.period_ns
        if self.clock_pub is not None and k % self.clock_every == 0:
            self._clock_msg.clock = ns_to_stamp(stamp_ns)
            self.clock_pub.publish(self._clock_msg)
        self.answered[:] = False
        self._published_at = time.perf_counter_ns()
        self.state_pub.publish(DriveState(stamp_ns, self.names, y, velocity, self.applied_thrust).to_msg(self._state_msg))

    def on_command(self, axis: int, msg: Vector3Stamped) -> None:
        """Store a valid command for the sample being stepped; refuse anything else."""
        try:
            cmd = CurrentCommand.from_msg(msg, float(self.peak_current[axis]))
        except ContractError:
            self.rejected['malformed'] += 1
            return
        if cmd.axis != self.names[axis]:
            self.rejected['unknown_axis'] += 1
            return
        if not self.started or self.finished or cmd.stamp_ns != self.sample * self.period_ns:
            late = self.started and cmd.stamp_ns < self.sample * self.period_ns
            self.rejected['late' if late else 'wrong_sample'] += 1
            return
        if not self.answered[axis]:
            self.latency_ns.append(time.perf_counter_ns() - self._published_at)
        self.pending[axis] = cmd.iq_ref_A
        self.pending_thrust[axis] = cmd.thrust_N
        self.answered[axis] = True
        if self.mode == 'lockstep' and self.answered.all():
            self.step(self.pending, self.pending_thrust)

    def on_realtime_tick(self) -> None:
        """Wall-clock sample: step with what has arrived, holding the last command otherwise."""
        if self.finished:
            return
        missed = ~self.answered
        if missed.any():
            self.deadline_misses += 1
            self._miss_run += 1
            self.misses_in_a_row_max = max(self.misses_in_a_row_max, self._miss_run)
        else:
            self._miss_run = 0
        self.held = np.where(self.answered, self.pending, self.held)
        self.held_thrust = np.where(self.answered, self.pending_thrust, self.held_thrust)
        self.step(self.held, self.held_thrust)

    def step(self, iq_ref: np.ndarray, thrust_N: np.ndarray) -> None:
        self.trace_iq_ref[self.sample] = iq_ref
        self.applied_thrust = thrust_N.copy()
        self.drives.apply(iq_ref)
        self.sample += 1
        if self.sample >= self.n_samples:
            self.finish()
        else:
            self.publish_state()

    def finish(self) -> None:
        wall = time.perf_counter() - self.wall_start
        self.output_dir.mkdir(parents=True, exist_ok=True)
        np.savez(self.output_dir / 'sim_trace.npz', position=self.trace_y, true_position=self.trace_true,
                 iq_ref=self.trace_iq_ref, iq=self.trace_iq)
        lat = np.array(self.latency_ns, dtype=float) / 1e3
        summary = {'samples': self.n_samples, 'wall_s': wall, 'mode': self.mode, 'rejected': self.rejected,
                   'saturated_samples': self.drives.plant.saturated_samples}
        if self.mode == 'realtime':
            summary['realtime'] = {
                'ticks': self.n_samples, 'deadline_misses': self.deadline_misses,
                'deadline_miss_ratio': self.deadline_misses / self.n_samples,
                'max_misses_in_a_row': self.misses_in_a_row_max,
                'latency_us': {'p50': float(np.percentile(lat, 50)) if lat.size else None,
                               'p99': float(np.percentile(lat, 99)) if lat.size else None,
                               'max': float(lat.max()) if lat.size else None}}
        (self.output_dir / 'sim_summary.json').write_text(json.dumps(summary, indent=2) + '\n')
        self.get_logger().info(f'run finished: {self.n_samples} samples in {wall:.2f} s wall, rejected {self.rejected}')
        if self.step_timer is not None:
            self.step_timer.cancel()
        self.finished = True


def main(args: list[str] | None = None) -> int:
    return run_nodes([SimNode], args, done=lambda nodes: nodes[0].finished)


if __name__ == '__main__':
    raise SystemExit(main())
