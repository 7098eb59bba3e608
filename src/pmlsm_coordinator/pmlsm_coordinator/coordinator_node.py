"""``ros2 run pmlsm_coordinator coordinator_node``: reference, synergistic errors, compensation.

Takes the drives' state (/pmlsm/drive/state) and the identifier's estimates
(/pmlsm/identifier/estimates); publishes each axis's setpoint on /pmlsm/coordinator/setpoint
(the coupled reference r + c_i with dr/dt and d2r/dt2) and the errors and gains on
/pmlsm/coordinator/status.

Timing (as in the engine): from the state of sample k and the estimates of sample k-1 it
computes the compensation for sample k+1 and publishes the setpoint stamped k+1; the setpoint
of sample 0 (no compensation) goes out with the first state (in lockstep once the setpoint
writer has matched its readers, :class:`pmlsm_msgs_py.runtime.watching.FirstSampleGate`). In
realtime mode it uses the newest estimates instead of waiting for those of sample k-1.

Faults (not safety-rated):

* Hold. When any node reports an ERROR on /pmlsm/faults (an axis is being stopped: drive
  watchdog or lockstep time-out in the sim, following error in an axis) the coordinator
  holds every axis where it is: from then on each setpoint is the axis's position at the
  sample the report arrived (rate and acceleration 0), so the coupled axes stop in a
  controlled way while the faulted one quick-stops by itself. The hold is reported (WARN
  ``hold``) and ends only through std_srvs/Trigger /pmlsm/coordinator/reset_faults, which
  is refused while an ERROR is still active.
* Identifier lost or bad estimates. Estimates that are non-finite or implausible are refused
  (the pure :class:`~.coupling.Coordinator` keeps each axis's last good one). In lockstep,
  when the estimates of sample k-1 have not come ``estimates_timeout_s`` of wall time after
  the state of sample k, the identifier is declared lost and the coordinator goes on with
  the last good estimates without waiting again; in real time it is declared lost when the
  newest estimates are ``estimates_timeout_samples`` old. Tracking is unaffected: only the
  fuzzy gains would have used newer estimates.

With ``run_samples`` > 0 the node writes ``coordinator_trace.npz`` and
``coordinator_summary.json`` into ``output_dir`` after that many samples (once the estimates
of the last one are in, or at once if the identifier is lost) and exits.
"""
from __future__ import annotations

import dataclasses
import time
from collections import Counter
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterType
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pmlsm_msgs_py.runtime import intra
from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.runtime.lifecycle import GraphNode, MatchNeed
from pmlsm_msgs_py.runtime.callback_timing import callback_timing, committed
from pmlsm_msgs_py.core.protocol import (LOCKSTEP_DEPTH_SAMPLES, Freshness, NewestInbox, SampleClock, SequentialInbox,
                                         StateStream, held_setpoint, lockstep_wait, run_refusal, span_s)
from pmlsm_msgs_py.core.graph_params import GraphParams
from pmlsm_msgs_py.runtime.watching import FirstSampleGate, WriterWatch, wall_timer
from pmlsm_msgs_py.runtime.parameters import (config_from_parameters, declare, declare_axes, declare_config,
                                              declare_field, declare_fields, declare_nominal_models, declare_run_id,
                                              keep_clock_fixed, validating_callback)
from pmlsm_msgs_py.runtime.main import run_nodes, write_summary
from pmlsm_msgs_py.core.spec import groups
from pmlsm_msgs_py.core.supervision import Supervision
from pmlsm_msgs_py.contract.views import (AXIS_STOP_CODES, DRIVE_STOP_CODES, ERROR, WARN, AxisFault, ContractError,
                                          CoordinatorStatus, Estimates, FaultReport, Setpoint, decode_state)

from .coupling import STRATEGIES, Coordinator, CoordinatorConfig, coordinated_reference
from .profile import REJOIN_ACCEL_FRACTION, REJOIN_SPEED_MPS, RejoinOffsets, rejoin, target_position
from . import reference_kernels
from .reference import reference_fields, reference_from
from pmlsm_coordinator.errors import CoordinatorConfigError


class CoordinatorNode(GraphNode):
    """The coordinator as a node (see the module docstring)."""

    def __init__(self, node_name: str = 'coordinator', **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)

    def configure_node(self) -> None:           # GraphNode.configure_node: parameters, kernels, endpoints
        self._configure_parameters()
        self._create_endpoints()
        self._init_sample_state()
        if self.mode == 'lockstep':
            self.wait_timer = wall_timer(self, 0.02, self.timing.wrap('on_wait_check', self.on_wait_check))
        self.writers = WriterWatch(self, [topics.DRIVE_STATE, topics.ESTIMATES], self.on_foreign_writer)

    def _configure_parameters(self) -> None:
        """Declare and check every parameter; build the coordinator and its reference from them and
        warm their kernels."""
        self.axes = declare_axes(self)
        n = len(self.axes)
        self.mode = declare_field(self, GraphParams, 'mode')
        self.run_id = declare_run_id(self)
        keep_clock_fixed(self)
        self.sample_time_s = declare_field(self, GraphParams, 'sample_time_s')
        strategy = declare(self, 'strategy', 'vgacc', f'one of {", ".join(STRATEGIES)}', read_only=True)
        self.run_samples = declare_field(self, GraphParams, 'run_samples')
        self.output_dir = Path(declare_field(self, GraphParams, 'output_dir') or '.')
        self.timing = callback_timing(declare_field(self, GraphParams, 'profile_callbacks'))
        nominal_mass, nominal_friction = declare_nominal_models(self, n)
        self.estimates_timeout_samples = declare_field(self, Supervision, 'estimates_timeout_samples')
        self.estimates_timeout_s = declare_field(self, Supervision, 'estimates_timeout_s')
        self.reference = reference_from(declare_fields(self, 'reference', reference_fields(), read_only=True))
        # CoordinatorConfig's groups (coupling, fuzzy, estimate_bounds, sync): gains live
        # (coupling.kp, ki, kd), the rest read-only: the declarations say so.
        coordinator_groups = groups(CoordinatorConfig)
        for group, cls in coordinator_groups.items():
            declare_config(self, group, cls())
        force_limit = declare(self, 'force_limit_N', [600.0] * n, 'per-axis thrust limit k_t I_peak, N',
                              read_only=True, array_type=ParameterType.PARAMETER_DOUBLE_ARRAY)
        config = CoordinatorConfig(strategy=strategy, **{group: config_from_parameters(self, group, cls)
                                                         for group, cls in coordinator_groups.items()})
        if len(nominal_mass) != n or len(nominal_friction) != n or len(force_limit) != n:
            raise CoordinatorConfigError(f'nominal_mass_kg, nominal_friction_Nspm, force_limit_N: need {n} values each '
                             '(one per axis)')
        self.coordinator = Coordinator(config, np.array(nominal_mass), np.array(nominal_friction),
                                       np.array(force_limit))
        # The setpoints follow the synchronised version of the reference (acc, vgacc), whose
        # moves are planned with the masses the coordinator knows at the time.
        self.reference = coordinated_reference(config, self.reference, np.array(force_limit), np.array(nominal_mass),
                                               self.coordinator)
        # Load the numba kernels on a throwaway coordinator, so the first sample is not late.
        reference_kernels.warm_up()          # r(t) is sampled from the first sample on
        warm = Coordinator(config, np.array(nominal_mass), np.array(nominal_friction))
        for k in range(3):
            warm.update(k * self.sample_time_s, self.sample_time_s, 0.03, np.full(n, 1e-3 * k), warm.nominal_mass,
                        warm.nominal_friction, np.ones(n, dtype=bool))
        validating_callback(self, self.apply_parameters)

    def _create_endpoints(self) -> None:
        """The publishers, subscriptions and service of the coordinator."""
        self.setpoint_pub = intra.create_publisher(self, JointTrajectory, topics.SETPOINT, topics.CONTROL_QOS)
        self.status_pub = intra.create_publisher(self, JointState, topics.COORDINATOR_STATUS, topics.CONTROL_QOS)
        self.fault_pub = intra.create_publisher(self, DiagnosticArray, topics.FAULTS, topics.FAULTS_QOS)
        self.first_setpoint = FirstSampleGate(self, lambda: self.setpoint_pub.get_subscription_count(),
                                              topics.SETPOINT, at_least=len(self.axes))
        timed = self.timing.wrap
        self.state_sub = intra.create_subscription(self, JointState, topics.DRIVE_STATE,
                                                   timed('on_state', self.on_state), topics.CONTROL_QOS)
        self.estimates_sub = intra.create_subscription(self, JointState, topics.ESTIMATES,
                                                       timed('on_estimates', self.on_estimates), topics.CONTROL_QOS)
        intra.create_subscription(self, DiagnosticArray, topics.FAULTS, timed('on_faults', self.on_faults),
                                  topics.FAULTS_QOS)
        self.create_run_service(Trigger, topics.COORDINATOR_RESET_FAULTS, self.on_reset_faults)

    def _init_sample_state(self) -> None:
        """The sample protocol's state, the fault table, the holds and the preallocated trace."""
        n = len(self.axes)
        self.period_ns = int(round(self.sample_time_s * 1e9))
        # The sample protocol: lockstep takes the states in order (it may fall behind axes that
        # went on uncoupled, by at most the topics' history) and the estimates of k - 1 with
        # the state of k; real time takes the newest of each within its own sample clock.
        self.clock = SampleClock(self.period_ns)
        self.state_stream = StateStream(self.clock)
        self.states: SequentialInbox[np.ndarray] = SequentialInbox(LOCKSTEP_DEPTH_SAMPLES)
        self.states_lost = 0
        self.estimates: SequentialInbox[Estimates] = SequentialInbox(LOCKSTEP_DEPTH_SAMPLES)
        self.newest_estimates: NewestInbox[Estimates] = NewestInbox(self.clock)
        self.freshness = Freshness(self.estimates_timeout_samples)
        self.latest_estimates: Estimates | None = None
        self.last_sample = -1          # newest sample coordinated
        self._coordinated_k: int | None = None   # the same, for the time a sample spans
        self.rejected = 0
        self.rejected_detail: Counter[str] = Counter()
        self.finished = False
        self.comp = np.zeros(n)
        self.comp_gains = np.ones(n)
        self.r_next = self.reference.sample(0.0)[0]   # r of the setpoint published for the next sample
        self.fault_table: dict[tuple[str, str], AxisFault] = {}
        self._sources = frozenset({'sim', 'identifier', *self.axes})   # who reports on /pmlsm/faults
        self._axis_index = {a: i for i, a in enumerate(self.axes)}
        self.hold: np.ndarray | None = None           # positions every axis is held at, m
        self.hold_r = 0.0                             # r of the held setpoint, m
        self.rejoining: RejoinOffsets | None = None   # after a release: the axes held off the others
        self.holds: list[dict] = []
        self.identifier_events: list[dict] = []
        self._waiting_since: float | None = None
        self._order: list[int] | None = None
        self._setpoint_msg = JointTrajectory()
        self._status_msg = JointState()
        size = max(self.run_samples, 1)
        self.trace = {k: committed((size, n)) for k in ('position', 'compensation', 'gain', 'mass_hat',
                                                       'friction_hat', 'converged')}
        self.trace['t'] = committed(size)
        self.trace['reference'] = committed(size)
        self.trace['hold'] = committed(size, dtype=bool)
        self.trace['seen'] = committed(size, dtype=bool)       # real time: the states that came in
        self.final_stiffness = np.zeros(n)

    @property
    def identifier_lost(self) -> bool:
        return self.freshness.lost

    @property
    def next_stamp(self) -> int:
        """Stamp of the sample coordinated next (lockstep), ns."""
        return self.states.expected * self.period_ns

    def apply_parameters(self, changes: dict[str, object]) -> None:
        """Coupling PID gains may change while running (validated as a whole)."""
        pid = {k[len('coupling.'):]: v for k, v in changes.items() if k.startswith('coupling.')}
        if pid:
            # replace() raises naming the field and its range, and nothing changes
            self.coordinator.retune(dataclasses.replace(self.coordinator.config.coupling, **pid))

    # -- input -----------------------------------------------------------------------------

    def match_needs(self) -> list[MatchNeed]:
        return [(f'{topics.SETPOINT} readers', self.setpoint_pub.get_subscription_count, len(self.axes)),
                (f'{topics.DRIVE_STATE} writers', lambda: intra.matched_writers(self, self.state_sub), 1),
                (f'{topics.ESTIMATES} writers', lambda: intra.matched_writers(self, self.estimates_sub), 1)]

    def _refuse(self, kind: str) -> None:
        self.rejected += 1
        self.rejected_detail[kind] += 1

    def on_state(self, msg: JointState) -> None:
        if not self.active:             # deactivated (lifecycle): this node answers nothing
            self._refuse('inactive')
            return
        try:
            state, self._order = decode_state(msg, self.axes, self._order, self.period_ns)
        except ContractError as exc:
            self._refuse(exc.kind)
            return
        k = state.stamp_ns // self.period_ns
        y = state.position_m[self._order]
        why = run_refusal(state.run_id, self.run_id) or (
            self.state_stream.offer(k) if self.mode == 'realtime' else self.states.offer(k, y))
        if why is not None:
            self._refuse(why)
            return
        if self.mode == 'realtime':
            self.check_identifier_realtime(k)
            self.coordinate(state.stamp_ns, y, self.latest_estimates)
        else:
            self.try_coordinate()

    def on_estimates(self, msg: JointState) -> None:
        try:
            est = Estimates.from_msg(msg)
        except ContractError as exc:
            self._refuse(exc.kind)
            return
        k, rem = divmod(est.stamp_ns, self.period_ns)
        if rem:
            self._refuse('stamp')
            return
        if est.names != self.axes:
            self._refuse('unknown_axis')
            return
        why = run_refusal(est.run_id, self.run_id) or (
            self.newest_estimates if self.mode == 'realtime' else self.estimates).offer(k, est)
        if why is not None:
            self._refuse(why)
            return
        if self.latest_estimates is None or est.stamp_ns > self.latest_estimates.stamp_ns:
            self.latest_estimates = est
        if 0 <= k < self.run_samples:
            self.trace['mass_hat'][k] = est.mass_kg
            self.trace['friction_hat'][k] = est.friction_Nspm
            self.trace['converged'][k] = est.converged
            self.final_stiffness = est.stiffness_Npm
            if k >= self.run_samples - 1 and self.last_sample >= self.run_samples - 1:
                self.finish()
        if self.mode == 'lockstep':
            self.try_coordinate()

    def on_faults(self, msg: DiagnosticArray) -> None:
        try:
            report = FaultReport.from_msg(msg)
        except ContractError as exc:
            self._refuse(exc.kind)
            return
        why = run_refusal(report.run_id, self.run_id)
        if why is not None:
            self._refuse(why)
            return
        if report.source == self.get_name():
            return
        # Only the graph's nodes report, and only on its axes (an axis node only on its own):
        # a report of any other source, or an axis's about another axis, would latch a hold
        # that no node's reset could ever answer with an OK.
        if report.source not in self._sources or any(a.axis not in self.axes for a in report.axes) or \
                (report.source in self._axis_index and any(a.axis != report.source for a in report.axes)):
            self._refuse('names')
            return
        for a in report.axes:
            self.fault_table[(report.source, a.axis)] = a

    def _stopped_axes(self) -> np.ndarray:
        """The axes with a fault latched by their drive (the sim's report) or by their own
        controller (the axis's): both quick-stop the mover, whatever the setpoint says."""
        stopped = np.zeros(len(self.axes), dtype=bool)
        for (src, axis), a in self.fault_table.items():
            if a.level >= ERROR and ((src == 'sim' and a.code in DRIVE_STOP_CODES)
                                     or (src == axis and a.code in AXIS_STOP_CODES)):
                stopped[self._axis_index[axis]] = True
        return stopped

    def active_errors(self) -> list[str]:
        own = ([f'{self.get_name()}: foreign_writer ({self.writers.describe()})'] if self.writers.foreign is not None
               else [])
        return own + [f'{src}/{a.axis}: {a.code}' for (src, _), a in sorted(self.fault_table.items())
                      if a.level >= ERROR]

    # -- lockstep waiting for the identifier -----------------------------------------------

    def try_coordinate(self) -> None:
        if self.states.expected == 0 and self.states.ready() and not self.first_setpoint.open():
            return                             # on_wait_check tries again every 20 ms
        while self.states.ready() or self._skip_lost_states():
            k = self.states.expected
            previous = None
            if k > 0:
                self.estimates.skip_to(k - 1)
                if self.estimates.ready():
                    previous = self.estimates.take()
                    if self.identifier_lost:
                        self.identifier_back(k)
                elif not self.identifier_lost:
                    if self._waiting_since is None:
                        self._waiting_since = time.monotonic()
                    return
                else:
                    previous = self.latest_estimates          # lost: the last good ones, no waiting
            self._waiting_since = None
            self.coordinate(k * self.period_ns, self.states.take(), previous)

    def _skip_lost_states(self) -> bool:
        """Lockstep: a later state came while the expected one did not (lost on its way: the
        sim sends in order): coordinate from there on."""
        first = self.states.expected
        skipped = self.states.skip_lost()
        if skipped:
            self.states_lost += skipped
            self.get_logger().warning(f'{skipped} drive state(s) lost before sample {self.states.expected}: '
                                      'coordinating from there on')
            # The setpoints that coordinating the lost states would have sent (the axes answer
            # those samples with them), with the compensation as it stands.
            for j in range(first + 1, self.states.expected + 1):
                self.publish_setpoint(j, self.comp)
        return bool(skipped)

    def on_wait_check(self) -> None:
        if not self.active:             # deactivated (lifecycle): no answer, no time-out taken
            return
        if self.states.expected == 0 and self.states.ready():
            self.try_coordinate()              # the first sample waits for the axes' setpoint readers
            return
        if self.identifier_lost or self._waiting_since is None or self.finished:
            return
        waited = time.monotonic() - self._waiting_since
        k = self.states.expected
        if waited > lockstep_wait(self.estimates_timeout_s, k == 1, 1):     # estimates of sample 0: one gate
            k = self.next_stamp // self.period_ns
            self.lose_identifier(k, f'{waited:.2f} s without the estimates of sample {k - 1}', waited)
            self.try_coordinate()

    def check_identifier_realtime(self, k: int) -> None:
        newest = self.newest_estimates.newest
        change = self.freshness.check(k, newest)
        if change == 'lost':
            self.announce_identifier_lost(k, f'newest estimates for sample {newest} at state {k}')
        elif change == 'back':
            self.announce_identifier_back(k)

    def lose_identifier(self, k: int, detail: str, waited_s: float | None = None) -> None:
        self.freshness.lost = True
        self.announce_identifier_lost(k, detail, waited_s)

    def identifier_back(self, k: int) -> None:
        self.freshness.lost = False
        self.announce_identifier_back(k)

    def announce_identifier_lost(self, k: int, detail: str, waited_s: float | None = None) -> None:
        newest = self.latest_estimates.stamp_ns // self.period_ns if self.latest_estimates is not None else -1
        event = {'lost_at_sample': int(k), 'newest_estimates_sample': int(newest)}
        if waited_s is not None:
            event['waited_s'] = waited_s
        self.identifier_events.append(event)
        self.get_logger().warning(f'identifier lost ({detail}): going on with the last good estimates')
        self.publish_faults(k)

    def announce_identifier_back(self, k: int) -> None:
        if self.identifier_events:
            self.identifier_events[-1]['back_at_sample'] = int(k)
        self.get_logger().info(f'identifier back at sample {k}')
        self.publish_faults(k)

    # -- the sample ------------------------------------------------------------------------

    def publish_setpoint(self, k: int, comp: np.ndarray) -> None:
        if self.hold is not None:
            r, rate, accel, comp = held_setpoint(self.hold, self.hold_r)
        else:
            r, rate, accel = self.reference.sample(k * self.sample_time_s)
        self.r_next = r
        setpoint = Setpoint(k * self.period_ns, self.axes, r, rate, accel, comp, self.run_id)
        self.setpoint_pub.publish_view(setpoint, lambda: setpoint.to_msg(intra.reusable(self.setpoint_pub,
                                                                                        self._setpoint_msg)))

    def coordinate(self, stamp_ns: int, position_m: np.ndarray, est: Estimates | None) -> None:
        k = stamp_ns // self.period_ns
        self.last_sample = max(self.last_sample, k)
        if k == 0:
            self.publish_setpoint(0, self.comp)
        r_k = self.r_next                          # r of the setpoint that applies to this sample
        held_k = self.hold is not None
        if self.hold is None:
            errors = self.active_errors()
            if errors:
                self.hold = position_m.copy()
                self.hold_r = float(self.hold[0])         # r of the held setpoint, for the whole hold
                self.rejoining = None
                self.holds.append({'sample': int(k), 'because': errors,
                                   'positions_m': [float(v) for v in self.hold]})
                self.get_logger().error(f'holding every axis at its position from sample {k + 1} on: {errors}; '
                                        f'release with {topics.COORDINATOR_RESET_FAULTS}')
                self.publish_faults(k)
        if self.hold is not None:
            # An axis its drive (or its own controller) is stopping is held where it stops,
            # so that the reset of that fault does not send it back to where the hold began.
            stopping = self._stopped_axes()
            if stopping.any():
                self.hold[stopping] = position_m[stopping]
        t = k * self.sample_time_s
        r, _, accel = self.reference.sample(t)
        coord = self.coordinator
        target = target_position(self.reference, t)
        dt = span_s(k, self._coordinated_k, self.sample_time_s)
        self._coordinated_k = k
        seen, rejoining = position_m, False
        if self.rejoining is not None:
            # The coupling sees each axis against its own way back (not as an error to
            # spread to its neighbours), and holds its integral while any axis is on it.
            seen, rejoining = position_m - self.rejoining.at(t), not self.rejoining.done(t)
        if est is None:
            comp_next = coord.update(t, dt, r, seen, coord.nominal_mass, coord.nominal_friction,
                                     np.zeros(len(self.axes), dtype=bool), target, accel, rejoining)
        else:
            comp_next = coord.update(t, dt, r, seen, est.mass_kg, est.friction_Nspm, est.converged, target,
                                     accel, rejoining)
        if self.status_pub.get_subscription_count():          # monitoring only: skip the cost when unwatched
            self.status_pub.publish(CoordinatorStatus(stamp_ns, self.axes, coord.errors, coord.synergistic,
                                                      coord.gains, self.run_id)
                                    .to_msg(intra.reusable(self.status_pub, self._status_msg)))
        if k < self.run_samples:
            tr = self.trace
            tr['t'][k], tr['reference'][k] = t, r_k
            tr['position'][k], tr['compensation'][k], tr['gain'][k] = position_m, self.comp, self.comp_gains
            tr['hold'][k] = held_k
            tr['seen'][k] = True
            if self.identifier_lost and est is not None:
                tr['mass_hat'][k], tr['friction_hat'][k], tr['converged'][k] = \
                    est.mass_kg, est.friction_Nspm, est.converged
        self.comp = comp_next.copy() if self.hold is None else held_setpoint(self.hold, self.hold_r)[3]
        if self.rejoining is not None and self.hold is None:
            t_next = (k + 1) * self.sample_time_s
            self.comp += self.rejoining.at(t_next)         # the setpoint of sample k + 1 carries it
            if self.rejoining.done(t_next):
                self.rejoining = None
        self.comp_gains = coord.gains.copy()         # the gains that went into self.comp
        self.publish_setpoint(k + 1, self.comp)
        if self.run_samples and k >= self.run_samples - 1 and (
                self.identifier_lost or (self.latest_estimates is not None and
                                         self.latest_estimates.stamp_ns >= (self.run_samples - 1) * self.period_ns)):
            self.finish()

    # -- faults ----------------------------------------------------------------------------

    def on_foreign_writer(self, topic: str, endpoints: list[str]) -> None:
        """A second writer on a topic the coordinator reads: an ERROR like any other (every axis
        is held from the next sample on), latched until reset_faults once it has gone."""
        self.get_logger().error(f'foreign writer on {topic}: {", ".join(endpoints)}')
        self.publish_faults(self.last_sample)

    def publish_faults(self, k: int) -> None:
        if self.writers.foreign is not None:
            axes = [AxisFault(a, ERROR, 'foreign_writer', int(max(k, 0)), self.writers.describe()) for a in self.axes]
        elif self.hold is not None:
            why = '; '.join(self.holds[-1]['because'])
            axes = [AxisFault(a, WARN, 'hold', self.holds[-1]['sample'], f'held at its position ({why})')
                    for a in self.axes]
        elif self.identifier_lost:
            axes = [AxisFault(a, WARN, 'identifier_lost', self.identifier_events[-1]['lost_at_sample'],
                              'identifier lost: last good estimates') for a in self.axes]
        else:
            axes = [AxisFault(a) for a in self.axes]
        self.fault_pub.publish(FaultReport(max(k, 0) * self.period_ns, self.get_name(), axes, self.run_id).to_msg())

    def on_reset_faults(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.writers.reset():
            response.success = False
            response.message = f'hold kept: {self.writers.describe()} (still there)'
            return response
        errors = self.active_errors()
        if errors:
            response.success = False
            response.message = f'{topics.HOLD_KEPT_LATCHED}: {errors} (reset them first)'
            return response
        if self.hold is None:
            response.success, response.message = True, 'no hold was active'
            return response
        # Bumpless: the setpoint of the next sample is still the held one; the reference
        # leaves the held positions' median from there by a synchronised move to its target
        # (from the first axis's position, as the hold's setpoint is written, every other
        # axis would have to come back when that one is the axis off track). Each axis's
        # distance from the median (um in a hold at rest; an axis held off track, after a
        # fault of its own, by its offset) is carried in its setpoint and brought to 0 by a
        # move of its own (RejoinOffsets); a plain reference is rejoined as a step.
        t_next = (self.last_sample + 1) * self.sample_time_s
        median = float(np.median(self.hold))
        rejoined = rejoin(self.reference, t_next, median)
        if rejoined:      # each axis comes to where r rejoins by a move of its own (RejoinOffsets)
            self.rejoining = RejoinOffsets(self.hold - median, t_next, REJOIN_SPEED_MPS,
                                           REJOIN_ACCEL_FRACTION * self.reference.acceleration())
        self.hold = None
        self.coordinator.reset()
        self.holds[-1]['released_at_sample'] = int(self.last_sample)
        self.holds[-1]['rejoined_by_move'] = rejoined
        if self.rejoining is not None:
            self.holds[-1]['rejoin_offsets_m'] = [float(v) for v in self.rejoining.offsets_m]
            self.holds[-1]['rejoin_s'] = float(self.rejoining.duration_s.max())
        response.success, response.message = True, f'hold released at sample {self.last_sample}'
        self.get_logger().info(response.message)
        self.publish_faults(self.last_sample)
        return response

    # -- the end ---------------------------------------------------------------------------

    def summary(self) -> dict:
        doc = {'rejected': self.rejected, 'rejected_detail': dict(sorted(self.rejected_detail.items())),
               'rejected_estimates': self.coordinator.rejected_estimates, 'holds': self.holds,
               'identifier_lost': self.identifier_events, 'samples': int(self.last_sample + 1),
               'states_lost': self.states_lost,
               'foreign_writers': self.writers.events}
        timing = self.timing.report()
        if timing is not None:
            doc['callback_us'] = timing
        return doc

    def finish(self) -> None:
        if self.finished:
            return
        self.output_dir.mkdir(parents=True, exist_ok=True)
        np.savez(self.output_dir / 'coordinator_trace.npz', stiffness_hat=self.final_stiffness, **self.trace)
        write_summary(self.output_dir, 'coordinator', self.summary(), self)
        self.get_logger().info(f'run finished after {self.run_samples} samples; rejected {self.rejected} '
                               f'{dict(self.rejected_detail)}, '
                               f'estimates refused {self.coordinator.rejected_estimates}, '
                               f'holds {len(self.holds)}, identifier lost {len(self.identifier_events)}x')
        self.finished = True

    def unfinished_reason(self, waited_s: float) -> str:
        """Why the run has not finished, in words (for a log line when it is given up)."""
        est = self.latest_estimates
        last_est = 'none' if est is None else str(est.stamp_ns // self.period_ns)
        return (f'not finished {waited_s:g} s after the sim: newest drive state {self.last_sample}, newest estimates '
                f'{last_est}, of {self.run_samples} samples; identifier lost: {bool(self.identifier_lost)}; '
                'stopping')

    def on_exit(self) -> None:
        if not self.finished and self.run_samples:
            write_summary(self.output_dir, 'coordinator', {**self.summary(), 'stopped_by_signal': True}, self)
            print(f'[coordinator] stopped at sample {self.last_sample}; rejected {self.rejected} '
                  f'{dict(self.rejected_detail)}', flush=True)


def main(args: list[str] | None = None) -> int:
    return run_nodes([CoordinatorNode], args, done=lambda nodes: nodes[0].finished)


if __name__ == '__main__':
    raise SystemExit(main())
