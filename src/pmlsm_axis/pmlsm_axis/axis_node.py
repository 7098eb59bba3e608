"""``ros2 run pmlsm_axis axis_node --ros-args -p axis:=axis2``: one motor's position loop.

Takes the drives' state (/pmlsm/drive/state, its own axis by name) and the coordinator's
setpoint (/pmlsm/coordinator/setpoint: the coupled reference r + c_i and dr/dt, d2r/dt2),
runs the sliding-mode law (or the PID baseline) and sends i_q* (i_d* = 0) to its drive on
/pmlsm/<axis>/current_command, stamped with the state sample it answers.

* lockstep: sample k is answered once both the state and the setpoint stamped k are in.
* realtime: each state is answered at once with the newest setpoint (the readers keep only
  the newest state and setpoint, so after a stall the axis answers the present, not a
  backlog).

Callbacks only store samples; the control step runs on complete samples. Which message is
taken for which sample is the graph's sample protocol (:mod:`pmlsm_msgs_py.core.protocol`):
malformed, non-finite, absurd, foreign (another run's), stale (already answered) and future
(beyond the axis's own sample clock) messages are refused and counted by kind (they never
reach the controller). In real time the axis answers state k with the newest setpoint
stamped at or before k. The gains
(``smc.*``, ``pid.*``) may be changed while running; any other parameter is read-only.

Faults (not safety-rated):

* Soft limits and the following-error window run in the position loop
  (:class:`~pmlsm_axis.axis.AxisController`, the same code as the engine). A latched
  following-error fault quick-stops the axis and is reported on /pmlsm/faults (ERROR), so
  the coordinator holds the other axes; std_srvs/Trigger /pmlsm/<axis>/reset_faults clears
  it.
* Coordinator lost. In real time, when the newest setpoint is more than
  ``coordinator_timeout_samples`` behind the drive state; in lockstep, when the setpoint of
  the sample to answer has not come ``coordinator_timeout_s`` of wall time after its state.
  The axis then continues *uncoupled*: pure position law on the plain reference r, which
  it computes itself from its own copy of the reference parameters (``reference.*``), so
  no stale compensation is held; if an ERROR fault is active in the graph it keeps its last
  setpoint instead (it does not restart motion the coordinator was holding). It reports
  WARN ``coordinator_lost`` and re-couples only on /pmlsm/<axis>/rearm_coupling, which is
  refused while the coordinator's setpoints are not fresh.
* Drive fault on its own axis: the drive quick-stops the mover by itself; the axis resets
  its position law and disarms its window until it has settled again after the drive is
  reset. It learns it from the drive state itself (``DriveState.stopped``, answered in
  sample order) or from the sim's fault report, whichever it reads first: a report read
  after the state (an axis that was stopped, then reads the newest state at once) would
  otherwise latch a following error the drive's own stop made.

On shutdown the node logs its counts and writes ``<axis>_summary.json`` into ``output_dir``
(if set).
"""
from __future__ import annotations

import dataclasses
import time
from collections import Counter

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pmlsm_coordinator import reference_kernels
from pmlsm_coordinator.reference import reference_fields, reference_from
from pmlsm_msgs_py.runtime import intra
from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.runtime.lifecycle import GraphNode, MatchNeed
from pmlsm_msgs_py.runtime.callback_timing import callback_timing
from pmlsm_msgs_py.core.protocol import (FUTURE, REALTIME_WINDOW_SAMPLES, CouplingWatch, NewestInbox, SampleClock,
                                         SequentialInbox, StateStream, span_s, held_axis_setpoint, run_refusal)
from pmlsm_msgs_py.core.graph_params import GraphParams
from pmlsm_msgs_py.runtime.watching import FirstSampleGate, WriterWatch, wall_timer
from pmlsm_msgs_py.runtime.parameters import (config_from_parameters, declare, declare_config, declare_field,
                                              declare_fields, declare_run_id, keep_clock_fixed, validating_callback)
from pmlsm_msgs_py.runtime.main import run_nodes, write_summary
from pmlsm_msgs_py.core.spec import check_value, groups, specs
from pmlsm_msgs_py.core.supervision import Supervision
from pmlsm_msgs_py.contract.views import (DRIVE_STOP_CODES, ERROR, OK, WARN, AxisFault, ContractError, CurrentCommand,
                                          FaultReport, decode_setpoint, decode_state)

from .axis import AxisConfig, AxisController, AxisInputError
from .pid import PidGains
from .smc import SmcGains
from .stability import loop_problem
from pmlsm_axis.errors import AxisConfigError


def warm_up_axis(config: AxisConfig, dt: float) -> None:
    """Run the numba kernels once on a throwaway controller, so the first real sample is not
    late by their loading time (a cross-process real-time graph would see it as a fault)."""
    reference_kernels.warm_up()          # r(t) is sampled from the first sample on
    warm = AxisController([config])
    for k, y in enumerate((0.0, 0.0, 1e-3, 0.05)):
        warm.update(k * dt, dt, np.array([y]), 0.03, 0.0, 0.0, 0.0, 0.03)


class AxisNode(GraphNode):
    """One axis's position loop as a node (see the module docstring)."""

    def __init__(self, node_name: str = 'axis', **node_kwargs) -> None:
        super().__init__(node_name, **node_kwargs)

    def configure_node(self) -> None:           # GraphNode.configure_node: parameters, kernels, endpoints
        self._configure_parameters()
        self._create_endpoints()
        self._init_sample_state()
        if self.mode == 'lockstep':
            self.wait_timer = wall_timer(self, 0.02, self.timing.wrap('on_wait_check', self.on_wait_check))
        self.writers = WriterWatch(self, [topics.DRIVE_STATE, topics.SETPOINT], self.on_foreign_writer)

    def _configure_parameters(self) -> None:
        """Declare and check every parameter; build the controller from them and warm its kernels."""
        self.axis = declare(self, 'axis', self.get_name(), 'axis name as in the drive state', read_only=True)
        self.mode = declare_field(self, GraphParams, 'mode')
        self.run_id = declare_run_id(self)
        keep_clock_fixed(self)
        self.sample_time_s = declare_field(self, GraphParams, 'sample_time_s')
        self.output_dir = declare_field(self, GraphParams, 'output_dir')
        self.timing = callback_timing(declare_field(self, GraphParams, 'profile_callbacks'))
        self.coordinator_timeout_samples = declare_field(self, Supervision, 'coordinator_timeout_samples')
        self.coordinator_timeout_s = declare_field(self, Supervision, 'coordinator_timeout_s')
        self.own_reference = reference_from(declare_fields(
            self, 'reference', reference_fields('own copy of the reference (used uncoupled): '), read_only=True))
        base = AxisConfig()
        axis_groups = groups(AxisConfig)          # observer, smc, pid, soft_limits, ...: AxisConfig's own
        values = declare_config(self, '', base, skip=tuple(axis_groups))
        for group, cls in axis_groups.items():
            declare_config(self, group, cls())        # gains live, the rest read-only: their declarations say
        self.config = AxisConfig(**values, **{group: config_from_parameters(self, group, cls)
                                              for group, cls in axis_groups.items()})
        problem = loop_problem(self.config, self.sample_time_s)
        if problem:
            raise AxisConfigError(f'{self.axis}: the {self.config.controller} gains are refused: {problem}')
        self.controller = AxisController([self.config])
        self.controller.prepare(self.sample_time_s, REALTIME_WINDOW_SAMPLES)
        warm_up_axis(self.config, self.sample_time_s)
        validating_callback(self, self.apply_parameters)

    def _create_endpoints(self) -> None:
        """The publishers, subscriptions and services of the axis."""
        self.command_pub = intra.create_publisher(self, Vector3Stamped, topics.current_command_topic(self.axis),
                                                  topics.CONTROL_QOS)
        self.first_command = FirstSampleGate(self, lambda: self.command_pub.get_subscription_count(),
                                             topics.current_command_topic(self.axis))
        self.fault_pub = intra.create_publisher(self, DiagnosticArray, topics.FAULTS, topics.FAULTS_QOS)
        qos = topics.REALTIME_QOS if self.mode == 'realtime' else topics.CONTROL_QOS
        timed = self.timing.wrap
        self.state_sub = intra.create_subscription(self, JointState, topics.DRIVE_STATE,
                                                   timed('on_state', self.on_state), qos)
        self.setpoint_sub = intra.create_subscription(
            self, JointTrajectory, topics.SETPOINT, timed('on_setpoint', self.on_setpoint),
            topics.REALTIME_SETPOINT_QOS if self.mode == 'realtime' else qos)
        intra.create_subscription(self, DiagnosticArray, topics.FAULTS, timed('on_faults', self.on_faults),
                                  topics.FAULTS_QOS)
        self.create_run_service(Trigger, topics.axis_reset_faults_service(self.axis), self.on_reset_faults)
        self.create_run_service(Trigger, topics.axis_rearm_coupling_service(self.axis), self.on_rearm)

    def _init_sample_state(self) -> None:
        """The sample protocol's state: clock, inboxes, the coupling watch and the counts the summary reports."""
        self.period_ns = int(round(self.sample_time_s * 1e9))
        # The sample protocol: lockstep answers sample k once its state (the sim sends k + 1
        # only after our answer to k) and its setpoint (computed from state k - 1) are in;
        # real time answers each state at once, with the newest setpoint for it.
        self.clock = SampleClock(self.period_ns)
        self.state_stream = StateStream(self.clock)
        # (encoder position m, thrust N, our drive stopped on its own); one lost state is
        # skipped (SequentialInbox.skip_lost)
        self.states: SequentialInbox[tuple[float, float, bool]] = SequentialInbox(1)
        self.states_lost = 0
        # lockstep: rejoins at a later state after the sim went on without our stopped drive
        self.stopped_skips = {'rejoins': 0, 'samples': 0}
        self.setpoints: SequentialInbox[tuple] = SequentialInbox(2)
        self.newest_setpoints: NewestInbox[tuple] = NewestInbox(self.clock, lead=1)
        self.coupling = CouplingWatch(self.coordinator_timeout_samples, self.coordinator_timeout_s)
        self.latest_setpoint: tuple[float, float, float, float] | None = None   # (r + c, dr/dt, d2r/dt2, r)
        self.latest_setpoint_stamp = -1
        # Real time: the newest state, while it waits for a first setpoint that applies to it
        # (sample 0: its setpoint comes after it; the drives' clock starts once it is answered).
        self._waiting_state: tuple[int, tuple[float, float, bool]] | None = None
        # A stop of our drive by itself, handled (law reset, window disarmed) and not over yet,
        # and the sample it was first known at (its report's latch sample, or the first
        # stopped state): one handling per stop, whichever of state and report comes first.
        self._stop_open = False
        self._stop_sample = -1
        self.newest_setpoint_seen = -1                          # stale ones included (re-arm: in sync?)
        self._order: list[int] | None = None          # index of this axis in the drive state
        self.rejected = 0
        self.rejected_detail: Counter[str] = Counter()
        self.answered = 0
        self.answered_uncoupled = 0
        self._controlled_k: int | None = None   # the newest sample answered (a real-time gap spans more)
        self.lost_events: list[dict] = []
        self.rearms: list[dict] = []
        self.fault_events: list[dict] = []
        self.fault_table: dict[tuple[str, str], int] = {}      # (source, axis) -> level, from /pmlsm/faults
        self._reported_fault = False
        self._waiting_since: float | None = None                 # lockstep: state in, setpoint not yet
        self.finished = False
        self._msg = Vector3Stamped()
        self._one = np.zeros(1)
        self._axes = [self.axis]          # the names decode_state finds in a drive state
        self._applied = np.zeros(1)

    def match_needs(self) -> list[MatchNeed]:
        return [(f'{topics.current_command_topic(self.axis)} readers', self.command_pub.get_subscription_count, 1),
                (f'{topics.DRIVE_STATE} writers', lambda: intra.matched_writers(self, self.state_sub), 1),
                (f'{topics.SETPOINT} writers', lambda: intra.matched_writers(self, self.setpoint_sub), 1)]

    @property
    def coupled(self) -> bool:
        return self.coupling.coupled

    @property
    def next_stamp(self) -> int:
        """Stamp of the sample answered next (lockstep), ns."""
        return self.states.expected * self.period_ns

    @property
    def last_state_stamp(self) -> int:
        """Stamp of the newest state taken (real time; -1: none), ns."""
        return self.clock.newest * self.period_ns if self.clock.newest >= 0 else -1

    # -- parameters ------------------------------------------------------------------------

    def apply_parameters(self, changes: dict[str, object]) -> None:
        """Validate and apply gain changes; anything invalid raises and changes nothing."""
        smc = {k[4:]: v for k, v in changes.items() if k.startswith('smc.')}
        pid = {k[4:]: v for k, v in changes.items() if k.startswith('pid.')}
        if not smc and not pid:
            return
        declared = {**specs(SmcGains), **specs(PidGains)}
        for name, value in {**smc, **pid}.items():
            check_value(*declared[name], name, value, ValueError)
        config = dataclasses.replace(self.config, smc=dataclasses.replace(self.config.smc, **smc),
                                     pid=dataclasses.replace(self.config.pid, **pid))
        problem = loop_problem(config, self.sample_time_s) if (smc if config.controller == 'smc' else pid) else None
        if problem:
            given = ', '.join(f'{group}.{k} = {v!r}' for group, values in (('smc', smc), ('pid', pid))
                              for k, v in values.items())
            raise AxisConfigError(f'{given}: refused, the gains stay as they were: {problem}')
        self.controller.retune([config])          # keeps the estimators, integral states and supervision
        self.config = config
        self.get_logger().info(f'gains changed: {smc or pid}')

    # -- input -----------------------------------------------------------------------------

    def _refuse(self, kind: str) -> None:
        self.rejected += 1
        self.rejected_detail[kind] += 1

    def on_state(self, msg: JointState) -> None:
        if not self.active:             # deactivated (lifecycle): this node answers nothing
            self._refuse('inactive')
            return
        try:
            state, self._order = decode_state(msg, self._axes, self._order, self.period_ns)
        except ContractError as exc:
            self._refuse(exc.kind)
            return
        k = state.stamp_ns // self.period_ns
        i = self._order[0]
        sample = (float(state.position_m[i]), float(state.applied_thrust_N[i]), self.axis in state.stopped)
        why = run_refusal(state.run_id, self.run_id) or (
            self.state_stream.offer(k) if self.mode == 'realtime' else self.states.offer(k, sample))
        if why == FUTURE and sample[2] and self._stop_open and self.mode == 'lockstep':
            self._rejoin_stopped(k, sample)
            why = None
        if why is not None:
            self._refuse(why)
            return
        if self.mode == 'realtime':
            self.answer_realtime(k, sample)
        else:
            self.try_control()

    def on_setpoint(self, msg: JointTrajectory) -> None:
        try:
            sp = decode_setpoint(msg)
            i = sp.names.index(self.axis)
        except ContractError as exc:
            self._refuse(exc.kind)
            return
        except ValueError:
            self._refuse('unknown_axis')
            return
        k, rem = divmod(sp.stamp_ns, self.period_ns)
        if rem:
            self._refuse('stamp')
            return
        why = run_refusal(sp.run_id, self.run_id)
        if why is not None:
            self._refuse(why)
            return
        value = (float(sp.positions_m[i]), sp.rate_mps, sp.accel_mps2, sp.reference_m)
        self.newest_setpoint_seen = max(self.newest_setpoint_seen, sp.stamp_ns)
        why = (self.setpoints if self.mode == 'lockstep' else self.newest_setpoints).offer(k, value)
        if why is not None:
            self._refuse(why)
            return
        self.latest_setpoint, self.latest_setpoint_stamp = value, sp.stamp_ns
        if self.mode == 'lockstep':
            self.try_control()
        elif self._waiting_state is not None and self._waiting_state[0] >= k and self._waiting_state[0] == \
                self.clock.newest:
            self.answer_realtime(*self._waiting_state)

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
        for a in report.axes:
            before = self.fault_table.get((report.source, a.axis), OK)
            self.fault_table[(report.source, a.axis)] = a.level
            if report.source != 'sim' or a.axis != self.axis:
                continue
            if a.level >= ERROR > before and a.code in DRIVE_STOP_CODES and not self._stop_open:
                self.on_drive_stopped(a.sample, f'{a.code}, reported for sample {a.sample}')
            elif a.level < ERROR <= before:
                self._stop_open = False         # the drive was reset: its next stop is a new one

    def on_drive_stopped(self, sample: int, why: str) -> None:
        """Our drive quick-stops the axis on its own (known since ``sample``): the position
        law and the window start afresh from wherever that leaves it."""
        self._stop_open, self._stop_sample = True, int(sample)
        self.controller.law.reset()
        self.controller.monitor.disarm()
        self.get_logger().warning(f'drive fault on {self.axis} ({why}): position law reset, '
                                  'following-error window disarmed until settled')

    @property
    def system_fault(self) -> bool:
        """Some node reports an ERROR (an axis being stopped) somewhere in the graph."""
        return self.writers.foreign is not None or any(level >= ERROR for level in self.fault_table.values())

    # -- control ---------------------------------------------------------------------------

    def answer_realtime(self, k: int, sample: tuple[float, float, bool]) -> None:
        stamp = k * self.period_ns
        if self.coupled:
            newest = self.newest_setpoints.newest
            if self.coupling.lost_realtime(k, newest):
                self.lose_coordinator(k, newest)
            else:
                setpoint = self.newest_setpoints.for_sample(k)
                if setpoint is not None:
                    self._waiting_state = None
                    self.control(stamp, sample, setpoint[1])
                else:                          # start-up: answered when its setpoint comes
                    self._waiting_state = (k, sample)
                return
        self.control(stamp, sample, self.uncoupled_setpoint(stamp))

    def try_control(self) -> None:
        """Answer every sample whose state and setpoint are both in, in order (uncoupled: the
        state alone)."""
        while self.states.ready() or self._skip_lost_states():
            k = self.states.expected
            if self.coupled:
                if not self.setpoints.ready(k):
                    if self._waiting_since is None:
                        self._waiting_since = time.monotonic()
                    return
                if k == 0 and not self.first_command.open():
                    return                      # on_wait_check tries again every 20 ms
                self.setpoints.skip_to(k)
                setpoint = self.setpoints.take()
            else:
                setpoint = self.uncoupled_setpoint(k * self.period_ns)
                self.setpoints.skip_to(k + 1)
            self._waiting_since = None
            self.control(k * self.period_ns, self.states.take(), setpoint)

    def _rejoin_stopped(self, k: int, sample: tuple[float, float, bool]) -> None:
        """Lockstep: our drive has stopped and the sim went on without our commands, so the
        state of sample ``k`` is beyond our window: answer from ``k`` on
        (:meth:`SequentialInbox.rejoin`); setpoints of earlier samples are dropped. Taken only
        when the stop is known already (the sim's fault report, or an earlier state, opened
        it: ``_stop_open``), so one state alone that says so (a forged one, where writers are
        not judged) moves nothing."""
        skipped = self.states.rejoin(k, sample)
        self.setpoints.skip_to(k)
        if not self.stopped_skips['rejoins']:
            self.get_logger().warning(f'{self.axis}: the drive stopped and the sim went on without this axis: '
                                      f'{skipped} sample(s) skipped, answering from sample {k} on')
        self.stopped_skips['rejoins'] += 1
        self.stopped_skips['samples'] += skipped

    def _skip_lost_states(self) -> bool:
        """Lockstep: a later state came while the expected one did not (the sim went on
        without this axis: it timed it out, or the state was lost): answer from there on."""
        skipped = self.states.skip_lost()
        if skipped:
            self.states_lost += skipped
            self.get_logger().warning(f'{self.axis}: {skipped} drive state(s) lost before sample '
                                      f'{self.states.expected}: answering from there on')
        return bool(skipped)

    def on_wait_check(self) -> None:
        """Lockstep, wall clock: the coordinator is lost when the setpoint of the sample to
        answer is more than coordinator_timeout_s late."""
        if not self.active:             # deactivated (lifecycle): no answer, no time-out taken
            return
        if self.states.expected == 0 and self.states.ready() and self.setpoints.ready(0):
            self.try_control()                  # the first command waits for the sim's reader
            return
        if not self.coupled or self._waiting_since is None or not self.states.ready():
            return
        waited = time.monotonic() - self._waiting_since
        if self.coupling.lost_lockstep(waited, self.states.expected):
            newest = self.latest_setpoint_stamp // self.period_ns if self.latest_setpoint is not None else -1
            self.lose_coordinator(self.next_stamp // self.period_ns, newest, waited)
            self.try_control()

    def lose_coordinator(self, k: int, newest: int, waited_s: float | None = None) -> None:
        self.coupling.coupled = False
        self._waiting_since = None
        event = {'sample': int(k), 'newest_setpoint_sample': int(newest), 'detection_samples': int(k - newest - 1),
                 'mode': self.mode, 'holding_last_setpoint': self.system_fault}
        if waited_s is not None:
            event['waited_s'] = waited_s
        self.lost_events.append(event)
        what = 'keeping its last setpoint (a fault is active)' if self.system_fault else \
            'continuing uncoupled on its own reference'
        detail = f'{waited_s:.2f} s without the setpoint of sample {k}' if waited_s is not None else \
            f'newest setpoint for sample {newest} at state {k}'
        self.get_logger().warning(f'coordinator lost ({detail}): {what}; re-couple with '
                                  f'{topics.axis_rearm_coupling_service(self.axis)}')
        self.publish_faults(k)

    def uncoupled_setpoint(self, stamp: int) -> tuple[float, float, float, float]:
        """Without the coordinator: the plain reference r at this sample, or the last setpoint
        held still while a fault is active."""
        if self.system_fault and self.latest_setpoint is not None:
            return held_axis_setpoint(self.latest_setpoint)
        r, rate, accel = self.own_reference.sample(stamp * 1e-9)
        return r, rate, accel, r

    def control(self, stamp_ns: int, sample: tuple[float, float, bool],
                setpoint: tuple[float, float, float, float]) -> None:
        """Answer one drive sample (encoder position m, thrust the drive held since the last
        sample N, whether our drive has stopped on its own) with the current command for it."""
        coupled_reference, rate, accel, plain = setpoint
        position_m, self._applied[0], drive_stopped = sample
        self._one[0] = position_m
        t = stamp_ns * 1e-9
        k = stamp_ns // self.period_ns
        if drive_stopped:
            if not self._stop_open:
                self.on_drive_stopped(k, f'drive state of sample {k}')
        elif self._stop_open and k > self._stop_sample:
            self._stop_open = False             # a state after the stop's start says the drive follows again
        try:
            iq = self.controller.update(t, span_s(k, self._controlled_k, self.sample_time_s), self._one,
                                        coupled_reference, rate, accel, 0.0, plain, self._applied)
        except AxisInputError:
            self._refuse('non_finite')
            return
        self._controlled_k = k
        iq_A = float(iq[0])
        command = CurrentCommand(stamp_ns, self.axis, iq_A, float(self.controller.force_constant[0]) * iq_A,
                                 run_id=self.run_id)
        self.command_pub.publish_view(command, lambda: command.to_msg(intra.reusable(self.command_pub, self._msg)))
        self.answered += 1
        if not self.coupled:
            self.answered_uncoupled += 1
        if self.controller.faulted[0] != self._reported_fault:
            self._reported_fault = bool(self.controller.faulted[0])
            if self._reported_fault:
                mon = self.controller.monitor
                event = {'code': mon.code[0], 'sample': int(stamp_ns // self.period_ns),
                         'outside_window_samples': int(mon.outside_for[0]), 'peak_error_m': float(mon.peak_error_m[0]),
                         'error_m': float(abs(self.controller.target_m[0] - position_m)),
                         'velocity_mps': float(self.controller.velocity_mps[0])}
                self.fault_events.append(event)
                self.get_logger().error(f'{self.axis}: {event["code"]} at sample {event["sample"]} (|e| '
                                        f'{event["error_m"] * 1e3:.2f} mm, peak {event["peak_error_m"] * 1e3:.2f} mm): '
                                        f'quick stop, latched until {topics.axis_reset_faults_service(self.axis)}')
            self.publish_faults(stamp_ns // self.period_ns)

    # -- faults ----------------------------------------------------------------------------

    def on_foreign_writer(self, topic: str, endpoints: list[str]) -> None:
        """A second writer on a topic the axis reads: a latched ERROR (the coordinator holds
        every axis); the axis keeps refusing what is not of its run."""
        self.get_logger().error(f'{self.axis}: foreign writer on {topic}: {", ".join(endpoints)}; latched until '
                                f'{topics.axis_reset_faults_service(self.axis)}')
        self.publish_faults(max(self.clock.newest, self.states.expected))

    def publish_faults(self, k: int) -> None:
        if self.writers.foreign is not None:
            status = AxisFault(self.axis, ERROR, 'foreign_writer', int(max(k, 0)), self.writers.describe())
        elif self.controller.faulted[0]:
            code = self.controller.monitor.code[0]
            status = AxisFault(self.axis, ERROR, code, int(self.controller.monitor.fault_sample[0]),
                               f'{code}: quick stop, latched')
        elif not self.coupled:
            status = AxisFault(self.axis, WARN, 'coordinator_lost', self.lost_events[-1]['sample'],
                               'coordinator lost: uncoupled until re-armed')
        else:
            status = AxisFault(self.axis, OK)
        self.fault_pub.publish(FaultReport(max(k, 0) * self.period_ns, self.axis, [status], self.run_id).to_msg())

    def on_reset_faults(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.writers.reset():
            response.success = False
            response.message = f'{self.axis}: not reset: {self.writers.describe()}'
            return response
        was = bool(self.controller.faulted[0])
        self.controller.reset_faults()
        self._reported_fault = False
        response.success = True
        response.message = f'{self.axis}: following-error fault cleared' if was else f'{self.axis}: no fault latched'
        self.get_logger().info(response.message)
        self.publish_faults(self.next_stamp // self.period_ns)
        return response

    def on_rearm(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.coupled:
            response.success, response.message = True, f'{self.axis}: already coupled'
            return response
        if self.mode == 'lockstep':
            fresh = self.coupling.fresh_lockstep(self.newest_setpoint_seen // self.period_ns, self.states.expected)
            where = (f'newest setpoint for sample {self.newest_setpoint_seen // self.period_ns}, answering '
                     f'sample {self.next_stamp // self.period_ns}')
        else:
            newest = self.newest_setpoints.newest
            lag = self.clock.newest - newest
            fresh = self.coupling.fresh_realtime(newest, self.clock.newest)
            where = f'newest setpoint {lag} samples behind the drive state'
        if not fresh:
            response.success = False
            response.message = f'{self.axis}: not re-armed: no fresh setpoint from the coordinator ({where})'
            return response
        self.coupling.coupled = True
        k = max(self.next_stamp, self.last_state_stamp) // self.period_ns
        self.rearms.append({'sample': int(k)})
        response.success, response.message = True, f'{self.axis}: re-coupled at sample {k} ({where})'
        self.get_logger().info(response.message)
        self.publish_faults(k)
        if self.mode == 'lockstep':
            self.try_control()
        return response

    def summary(self) -> dict:
        mon, lim = self.controller.monitor, self.controller.limits
        doc = {'axis': self.axis, 'mode': self.mode, 'answered': self.answered,
               'answered_uncoupled': self.answered_uncoupled, 'rejected': self.rejected,
               'rejected_detail': dict(sorted(self.rejected_detail.items())), 'coupled_at_end': self.coupled,
               'coordinator_lost': self.lost_events, 'rearms': self.rearms, 'faults': self.fault_events,
               'states_lost': self.states_lost, 'skipped_while_drive_stopped': dict(self.stopped_skips),
               'faulted_at_end': bool(self.controller.faulted[0]), 'foreign_writers': self.writers.events,
               'peak_following_error_armed_m': float(mon.peak_error_m[0]),
               'soft_limit_braking_samples': lim.braking_samples, 'soft_limit_clamped_samples': lim.clamped_samples}
        timing = self.timing.report()
        if timing is not None:
            doc['callback_us'] = timing
        return doc

    def on_exit(self) -> None:
        doc = self.summary()
        write_summary(self.output_dir, self.axis, doc, self)
        print(f'[{self.axis}] answered {doc["answered"]} ({doc["answered_uncoupled"]} uncoupled), rejected '
              f'{doc["rejected"]} {doc["rejected_detail"]}, coordinator lost {len(doc["coordinator_lost"])}x, '
              f'faults {[f["code"] for f in doc["faults"]]}', flush=True)


def main(args: list[str] | None = None) -> int:
    return run_nodes([AxisNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
