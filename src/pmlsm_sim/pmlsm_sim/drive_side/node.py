"""The drive side of the graph as a node: :class:`DriveSideNode`, the drive interface
(doc/graph.md) over any :class:`~pmlsm_sim.drive_side.interface.Drives`.

Publishes the drives' measurements on /pmlsm/drive/state (and /clock in lockstep), takes
one current command per axis on /pmlsm/<axis>/current_command.

* lockstep (default): sample k is published only after every axis has answered sample
  k-1; the run is deterministic.
* realtime: a wall-clock timer steps the drives at 1/T_s; each drive holds its newest valid
  command (a late one still replaces an older one) for at most ``hold_samples`` samples, then
  applies zero current. A command missing for the sample stepped is a deadline miss; the
  latency from a state to its command is recorded.

Nothing moves before every axis, the identifier and the coordinator are matched. Which
command a drive applies is the graph's sample protocol (its command arbiter,
:class:`pmlsm_msgs_py.core.protocol.CommandArbiter`). Commands that are malformed, non-finite,
above the peak current, for an unknown axis, of another run (``foreign``), stale (older
than the sample being stepped, in real time older than the watchdog), duplicates, from the
future or not multiples of the sample time are refused and counted (``rejected``, broken
down in ``rejected_detail``); they never reach a drive. A second writer on a command
topic is reported on /pmlsm/faults (ERROR ``foreign_writer`` on that axis: the coordinator
holds every axis), latched until /pmlsm/sim/reset_faults once it has gone.

Drive faults (not safety-rated). In real time a drive whose newest valid command is older
than ``watchdog_samples`` samples latches a ``watchdog`` fault (the watchdog arms with the
axis's first valid command; before it the drive holds zero current); in lockstep a sample whose
commands are not all in after ``lockstep_timeout_s`` of wall time latches a
``lockstep_timeout`` fault on the axes that did not answer (the others go on). A faulted
drive ignores its commands and quick-stops its mover on a ramp (``quick_stop.*``), then
holds zero current; the fault is published on /pmlsm/faults (the coordinator then holds the
other axes) and stays latched until the std_srvs/Trigger service /pmlsm/sim/reset_faults.
Faults the drives latch themselves (``Drives.trips``) are reported the same way.

On SIGINT/SIGTERM before the end of the run the drives quick-stop every axis to rest and the
node exits with status 0. At the end of the run (or when stopped) the node writes its trace
(``TRACE_FILE``) and summary (``<REPORTER>_summary.json``) into ``output_dir`` and exits.
"""
from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.contract.views import ContractError, CurrentCommand, DriveState, FaultReport, ns_to_stamp
from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.graph_params import GraphParams, GraphParamsError
from pmlsm_msgs_py.core.protocol import (DUPLICATE, FOREIGN, FUTURE, STALE, START_GRACE_SAMPLES, CommandArbiter,
                                         lockstep_wait, run_refusal)
from pmlsm_msgs_py.core.quickstop import QuickStopConfig
from pmlsm_msgs_py.core.spec import specs
from pmlsm_msgs_py.core.supervision import Supervision
from pmlsm_msgs_py.runtime import intra
from pmlsm_msgs_py.runtime.callback_timing import callback_timing, committed
from pmlsm_msgs_py.runtime.lifecycle import GraphNode, MatchNeed
from pmlsm_msgs_py.runtime.main import write_summary
from pmlsm_msgs_py.runtime.parameters import (config_from_parameters, declare_config, declare_field, declare_run_id,
                                              keep_clock_fixed)
from pmlsm_msgs_py.runtime.watching import WriterWatch, wall_timer
from pmlsm_sim.drive_side.deadlines import DeadlineRecord
from pmlsm_sim.drive_side.faults import FaultLog
from pmlsm_sim.drive_side.interface import Drives
from pmlsm_sim.sim_params import SimNodeParams

__all__ = ['LATCHED_REPORT_SAMPLES', 'DriveSideNode']

RECORDER_SLACK_SAMPLES = 250   # lockstep with a recorder: the most samples it may fall behind
#: While a drive fault is latched its report goes out again every this many samples (0.1 s
#: at 1 kHz): a report said in the drives' name by another process (an OK while a drive is
#: faulted) is replaced by the drives' own within it. Where writers cannot be told apart
#: (one process per node: rclpy gives a callback no publisher gid) that is what limits a
#: forged report.
LATCHED_REPORT_SAMPLES = 100
RECORDER_WAIT_S = 5.0          # the longest the drive side waits for it to catch up, s
SLOW_PUBLISH_S = 0.1           # a state publish slower than this is said in the log, s


class DriveSideNode(GraphNode):
    """The drive side of the graph as a node (see the module docstring). A subclass supplies
    the drives (:meth:`build_drives`) and what it records of them beyond the contract
    (:meth:`record_measurement`, :meth:`trace_arrays`, :meth:`drive_figures`)."""

    #: The name the drive side reports under on /pmlsm/faults (the coordinator knows it) and
    #: gives its summary (``<REPORTER>_summary.json``).
    REPORTER = 'sim'
    #: The file of its per-sample record in ``output_dir``.
    TRACE_FILE = 'sim_trace.npz'

    # -- what a drive side supplies ------------------------------------------------------------

    def build_drives(self, quick_stop: QuickStopConfig) -> tuple[list[str], Drives, np.ndarray]:
        """Declare the drives' own parameters and build them: the axes' names, the drives
        (warmed, so the first samples are not late by loading), each axis's peak current, A."""
        raise NotImplementedError(f'{type(self).__name__} must build its drives')

    def allocate_trace(self, n: int) -> None:
        """Allocate the per-sample record of ``n`` axes; every page is written once here, so a
        long run neither grows nor takes page faults on its 1 kHz path (``committed``)."""
        self.trace_y = committed((self.n_samples, n))
        self.trace_iq_ref = committed((self.n_samples, n))
        self.trace_fault = committed((self.n_samples, n), dtype=bool)

    def record_measurement(self, k: int) -> None:
        """Record what this drive side knows of sample ``k`` beyond its encoder reading."""

    def trace_arrays(self) -> dict[str, np.ndarray]:
        """The per-sample record written to :attr:`TRACE_FILE` at the end of the run."""
        return {'position': self.trace_y, 'iq_ref': self.trace_iq_ref, 'drive_fault': self.trace_fault}

    def drive_figures(self) -> dict[str, object]:
        """Figures of the drives themselves for the summary."""
        return {}

    def configure_node(self) -> None:           # GraphNode.configure_node: parameters, kernels, endpoints
        self._configure_parameters()
        self._create_endpoints()
        self._init_sample_state()

    def _configure_parameters(self) -> None:
        """Declare and check every parameter; build the drives (:meth:`build_drives`)."""
        self.mode = declare_field(self, GraphParams, 'mode')
        self.run_id = declare_run_id(self)
        keep_clock_fixed(self)
        self.sample_time_s = declare_field(self, GraphParams, 'sample_time_s')
        self.n_samples = declare_field(self, GraphParams, 'run_samples')
        if self.n_samples < 1:
            raise GraphParamsError(f'run_samples = {self.n_samples}: the drives need at least 1 sample')
        self.output_dir = Path(declare_field(self, GraphParams, 'output_dir') or '.')
        self.timing = callback_timing(declare_field(self, GraphParams, 'profile_callbacks'))
        own = {name: declare_field(self, SimNodeParams, name) for name in specs(SimNodeParams)}
        self.extra_subscribers, self.monitors = own['extra_subscribers'], own['extra_state_subscribers']
        self.clock_every, self.start_timeout_s = own['clock_period_samples'], own['start_timeout_s']
        self.hold_samples, self.realtime_clock = own['hold_samples'], own['realtime_clock']
        self.watchdog_samples = declare_field(self, Supervision, 'watchdog_samples')
        self.lockstep_timeout_s = declare_field(self, Supervision, 'lockstep_timeout_s')
        declare_config(self, 'quick_stop', QuickStopConfig())
        quick_stop = config_from_parameters(self, 'quick_stop', QuickStopConfig)
        self.period_ns = int(round(self.sample_time_s * 1e9))
        self.names, self.drives, self.peak_current = self.build_drives(quick_stop)
        self._peak_current_A = self.peak_current.tolist()      # per axis, as every command is checked

    def _create_endpoints(self) -> None:
        """Who must listen before anything moves; the publishers, subscriptions and service of the drives."""
        n, extra = len(self.names), self.extra_subscribers
        # Who must listen before anything moves: the graph's own nodes, plus any recorder.
        self.expected = {topics.DRIVE_STATE: n + 2 + extra + self.monitors, topics.SETPOINT: n + extra,
                         topics.ESTIMATES: 1 + extra, topics.COORDINATOR_STATUS: extra, topics.FAULTS: n + 1,
                         **{topics.current_command_topic(a): 1 + extra for a in self.names}}
        self.state_pub = intra.create_publisher(self, JointState, topics.DRIVE_STATE, topics.CONTROL_QOS)
        self.clock_pub = (intra.create_publisher(self, Clock, topics.CLOCK, topics.CLOCK_QOS)
                          if self.mode == 'lockstep' else None)
        self.fault_pub = intra.create_publisher(self, DiagnosticArray, topics.FAULTS, topics.FAULTS_QOS)
        self.command_subs = [
            intra.create_subscription(self, Vector3Stamped, topics.current_command_topic(name),
                                      self.timing.wrap('on_command', lambda msg, i=i: self.on_command(i, msg)),
                                      topics.CONTROL_QOS, urgent=self.mode == 'realtime')
            for i, name in enumerate(self.names)]
        self.create_run_service(Trigger, topics.SIM_RESET_FAULTS, self.on_reset_faults)

    def _init_sample_state(self) -> None:
        """The drives' command arbiter, the counts the summary reports and the preallocated trace and timing records."""
        n = len(self.names)
        self.applied_thrust = np.zeros(n)           # F* held over the previous sample, N
        self.commands = CommandArbiter(n, self.mode == 'realtime', self.watchdog_samples, self.hold_samples)
        self.writers = WriterWatch(self, [topics.current_command_topic(a) for a in self.names], self.on_foreign_writer)
        self.rejected = {'malformed': 0, 'unknown_axis': 0, 'late': 0, 'wrong_sample': 0, 'foreign': 0}
        self.rejected_detail: Counter[str] = Counter()
        self.ignored_while_faulted = 0
        self.fault_log = FaultLog(self.names, self.sample_time_s)
        self.allocate_trace(n)
        self.deadlines = DeadlineRecord(self.n_samples, n, self.mode == 'realtime')
        self.wall_start_ns = 0
        self.wall_clock_ns = time.perf_counter_ns    # the drives' clock (a test may step it by hand)
        self._published_at = 0
        self._waiting_since = 0.0
        self.slowest_publish: tuple[int, float] = (-1, 0.0)   # (sample, s) of the slowest state publish
        self.sample = 0
        self.started = False
        self.finished = False
        self.shutdown_stop: dict | None = None
        self.exit_status = 0
        self._state_msg = JointState()
        self._clock_msg = Clock()
        self._wait_started = time.monotonic()
        self.wall_start = 0.0
        self.start_timer = None         # activate_node: waits for the graph to match
        self.step_timer = None
        # Real time: what steps the drives at 1/T_s. None: an rclpy timer of this node; the
        # composed graph's control loop sets itself here (pmlsm_msgs_py.runtime.realtime.RealtimeLoop).
        self.tick_source = None
        self.scheduling = None          # real time: what the control thread obtained (runtime sets it)
        self._start_wait = 0.0          # real time: when sample 0 went out (monotonic), s
        self.clock_started = False      # real time: the drives' clock runs (sample 0 was answered)
        self.first_answer_ms: float | None = None   # real time: sample 0 published -> its last command, ms
        self.free_timer = None
        self.lockstep_timer = (wall_timer(self, 0.02, self.timing.wrap('on_lockstep_check', self.on_lockstep_check))
                               if self.mode == 'lockstep' else None)
        self.get_logger().info(f'{n} axes, {self.n_samples} samples, mode {self.mode}, watchdog '
                               f'{self.watchdog_samples} samples, lockstep time-out {self.lockstep_timeout_s} s')

    # -- start-up --------------------------------------------------------------------------

    STARTS_MOTION = True                # activated after every other node of the graph

    def activate_node(self) -> None:
        """The lifecycle's activate: wait for the graph to match (at most start_timeout_s),
        then publish sample 0 (:meth:`on_start_check`)."""
        self._wait_started = time.monotonic()        # start_timeout_s counts from each activation
        if self.start_timer is None:
            self.start_timer = self.create_timer(0.01, self.on_start_check)

    def deactivate_refusal(self) -> str:
        return ('motion has started: stop the run by SIGINT (the drives quick-stop every axis) or let it end'
                if self.started and not self.finished else '')

    def on_start_check(self) -> None:
        """Start once every node is matched; give up after start_timeout_s."""
        if self.finished:
            self.start_timer.cancel()
            return
        if not self.active:             # deactivated before motion: wait for the next activate
            return
        subscribers = {t: self.count_subscribers(t) for t in self.expected}
        # The state is this node's own writer: count the readers it has matched, not only
        # those discovered, so that the state of sample 0 reaches every one of them.
        subscribers[topics.DRIVE_STATE] = min(subscribers[topics.DRIVE_STATE], self.state_pub.get_subscription_count())
        commanders = [self.count_publishers(topics.current_command_topic(n)) for n in self.names]
        if all(subscribers[t] >= need for t, need in self.expected.items()) and all(c >= 1 for c in commanders):
            self.start_timer.cancel()
            self.started = True
            self.wall_start_ns = self.wall_clock_ns()
            self.wall_start = self.wall_start_ns / 1e9
            self.get_logger().info('graph matched: starting motion')
            # Tells the launcher that motion started (a node that exits before it stops the run).
            self.output_dir.mkdir(parents=True, exist_ok=True)
            (self.output_dir / 'motion_started').write_text(f'{self.wall_start:.6f}\n')
            self.publish_faults()
            self.publish_state()
            if self.mode == 'realtime':
                self._start_wait = time.monotonic()
                self.start_timer = self.create_timer(0.01, self.on_clock_check)
        elif time.monotonic() - self._wait_started > self.start_timeout_s:
            self.get_logger().error(f'graph not matched after {self.start_timeout_s} s: subscribers {subscribers} '
                                    f'(needed {self.expected}), command publishers {commanders}')
            self.exit_status = 3
            self.finished = True

    def on_clock_check(self) -> None:
        """Real time: start the drives' clock without every answer to sample 0 once the
        start-up grace has passed (the drives then wait START_GRACE_SAMPLES for a first
        command, as before; a node that never answers faults its drive by the watchdog)."""
        if self.clock_started or self.finished:
            self.start_timer.cancel()
            return
        if time.monotonic() - self._start_wait > START_GRACE_SAMPLES * self.sample_time_s:
            missing = [a for a, done in zip(self.names, self.commands.answered) if not done]
            self.get_logger().warning(f'sample 0 not answered by {", ".join(missing)} after '
                                      f'{START_GRACE_SAMPLES * self.sample_time_s:.1f} s: starting the clock anyway')
            self.start_clock()

    def start_clock(self) -> None:
        """Real time: the drives' 1 kHz clock starts now, its sample 0 slot beginning now:
        once every axis has answered sample 0 (:meth:`on_command`), so every node has run its
        whole first sample (kernels, first publishes, the taps' first messages) before the
        first deadline; the next tick is one period later."""
        if self.clock_started:
            return
        self.clock_started = True
        self.start_timer.cancel()
        now = self.wall_clock_ns()
        self.first_answer_ms = (time.perf_counter_ns() - self._published_at) / 1e6
        self.wall_start_ns = now
        self.wall_start = now / 1e9
        tick = self.timing.wrap('on_realtime_tick', self.on_realtime_tick)
        if self.tick_source is not None and self.realtime_clock == 'wall':
            # The slot of sample 0 begins once the loop has control again (the rest of sample
            # 0 delivered, RealtimeLoop.start): the drives' clock takes that origin.
            self.tick_source.start(self.period_ns, None, tick, origin=self._clock_origin)
        else:
            # The paced clock keeps an rclpy timer: its tick waits in the executor behind the
            # messages already there, which is what it is for (the plant waits for the graph).
            self.tick_source = None
            self.step_timer = self.create_timer(self.sample_time_s, tick)

    def _clock_origin(self, ns: int) -> None:
        """Real time: the wall time (``wall_clock_ns``'s, ns) sample 0's slot began."""
        self.wall_start_ns = ns
        self.wall_start = ns / 1e9

    # -- the sample loop ---------------------------------------------------------------------

    def measure_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Measure sample k into the trace: encoder positions (m) and velocities (m/s)."""
        k = self.sample
        y, velocity, _ = self.drives.measure()
        self.trace_y[k] = y
        self.record_measurement(k)
        self.commands.new_sample()
        return y, velocity

    def publish_state(self) -> None:
        """Measure sample k and publish it (with /clock in lockstep)."""
        k = self.sample
        y, velocity = self.measure_state()
        stamp_ns = k * self.period_ns
        if self.clock_pub is not None and k % self.clock_every == 0:
            clock = intra.reusable(self.clock_pub, self._clock_msg) or Clock()
            clock.clock = ns_to_stamp(stamp_ns)
            self.clock_pub.publish(clock)
        self._published_at = time.perf_counter_ns()
        if self.mode == 'lockstep' and self.extra_subscribers and k and k % RECORDER_SLACK_SAMPLES == 0:
            # A recorder is not in the lockstep loop: if it fell more than the topics' history
            # (1000 samples) behind, reliable keep-last writers would drop what it has not read
            # yet. Every few hundred samples the drive side waits (bounded) until it has caught up.
            self.state_pub.wait_for_all_acked(Duration(seconds=RECORDER_WAIT_S))
        faulted = self.drives.faulted        # said in the sample itself, as a drive's status word
        stopped = tuple(a for a, f in zip(self.names, faulted) if f) if faulted.any() else ()
        state = DriveState(stamp_ns, self.names, y, velocity, self.applied_thrust, self.run_id, stopped)
        publish_start = time.perf_counter_ns()
        self.state_pub.publish_view(state, lambda: state.to_msg(intra.reusable(self.state_pub, self._state_msg)))
        # The lockstep wait for the commands starts once the state is out: a publish can block
        # (1.000 s once, and for good in a CI run, after a reader's process was killed, both
        # through Fast DDS shared memory, which the graph no longer uses: dds_profiles; a
        # reader outside the graph may still offer it), and that time is not the nodes' to
        # answer in.
        self._waiting_since = time.monotonic()
        self._slowest_publish(k, (time.perf_counter_ns() - publish_start) * 1e-9)

    def _slowest_publish(self, k: int, took_s: float) -> None:
        """Keep the slowest publish of a state (and its sample); say one that took longer than
        SLOW_PUBLISH_S, since the nodes got that sample so much later."""
        if took_s <= self.slowest_publish[1]:
            return
        self.slowest_publish = (k, took_s)
        if took_s > SLOW_PUBLISH_S:
            self.get_logger().warning(f'publishing the drive state of sample {k} took {took_s:.3f} s (held in DDS: '
                                      'a dead reader through shared memory can; pmlsm_msgs_py.core.dds_profiles)')

    def match_needs(self) -> list[MatchNeed]:
        n = len(self.names)     # the state's readers: every axis, the identifier, the coordinator
        return [(f'{topics.DRIVE_STATE} readers', self.state_pub.get_subscription_count, n + 2),
                *((f'{topics.current_command_topic(a)} writers', (lambda sub=sub: intra.matched_writers(self, sub)), 1)
                  for a, sub in zip(self.names, self.command_subs))]

    def _refuse(self, key: str, detail: str) -> None:
        self.rejected[key] += 1
        self.rejected_detail[detail] += 1

    def on_command(self, axis: int, msg: Vector3Stamped) -> None:
        """Store a valid command for the sample being stepped; refuse anything else."""
        try:
            cmd = CurrentCommand.from_msg(msg, self._peak_current_A[axis])
        except ContractError as exc:
            self._refuse('malformed', exc.kind)
            return
        if cmd.axis != self.names[axis]:
            self._refuse('unknown_axis', 'unknown_axis')
            return
        j, rem = divmod(cmd.stamp_ns, self.period_ns)
        if rem:
            self._refuse('malformed', 'stamp')
            return
        if run_refusal(cmd.run_id, self.run_id):
            self._refuse('foreign', FOREIGN)
            return
        if not self.started or self.finished:
            self._refuse('wrong_sample', 'not_running')
            return
        k = self.sample
        why = self.commands.refusal(axis, j, k)
        if why is not None:
            self._refuse({FUTURE: 'wrong_sample', STALE: 'late', DUPLICATE: 'late'}[why], why)
            return
        if self.drives.faulted[axis]:
            self.ignored_while_faulted += 1
            return
        if j == k and not self.commands.answered[axis] and (self.clock_started or self.mode == 'lockstep'):
            self.deadlines.latency(time.perf_counter_ns() - self._published_at)
        self.commands.take(axis, j, cmd.iq_ref_A, k)
        if self.mode == 'lockstep' and self.commands.complete(self.drives.faulted):
            self.step(self.commands.pending)
        elif self.mode == 'realtime' and not self.clock_started and self.commands.complete(self.drives.faulted):
            self.start_clock()

    def on_realtime_tick(self) -> None:
        """Wall-clock sample: step with the newest valid commands; the watchdog quick-stops
        the axes whose newest command is too old.

        The drives keep the wall clock, as real drives do: when the timer fires late (the
        process was starved), every sample whose slot passed is stepped too, holding the last
        valid commands (within ``hold_samples``, under the watchdog), and each such period
        counts as a missed deadline; only the newest state is published."""
        if self.finished:
            return
        now = self.wall_clock_ns()
        self.deadlines.tick(now)
        # Sample j is due at wall_start + j T: the newest due one, at least the next; a catch-up
        # stops at the last sample, whose state must go out (the coordinator ends on it).
        due = max(min((now - self.wall_start_ns) // self.period_ns, self.n_samples - 1), self.sample + 1) \
            if self.realtime_clock == 'wall' else self.sample + 1
        self.deadlines.deadline(bool((~self.commands.answered & ~self.drives.faulted).any()))
        self.drive_sample(publish=self.sample + 1 >= due)
        while not self.finished and self.sample < due:
            self.deadlines.overrun()
            self.drive_sample(publish=self.sample + 1 >= due)

    def drive_sample(self, publish: bool = True) -> None:
        """Real time: the drives' own sample k (watchdog, held commands), then the step to k + 1."""
        k = self.sample
        commands = self.commands
        age = commands.command_age(k, self.drives.faulted)
        stale = commands.overdue(k, self.drives.faulted)
        if stale.any():
            last = commands.last_valid
            self.latch(stale, 'watchdog', {i: f'no valid command since sample {last[i]} ({k - last[i]} samples)'
                                           for i in np.flatnonzero(stale)})
        iq, all_fresh = commands.applied(k)
        self.deadlines.held(age, all_fresh)
        self.step(iq, publish)

    def on_lockstep_check(self) -> None:
        """Wall-clock check in lockstep: quick-stop the axes that have not answered the current
        sample within lockstep_timeout_s, and go on without them."""
        if not self.started or self.finished:
            return
        waiting = ~self.commands.answered & ~self.drives.faulted
        if waiting.any():
            waited = time.monotonic() - self._waiting_since
            if waited > lockstep_wait(self.lockstep_timeout_s, self.sample == 0, 2):   # sample 0: two gates
                self.latch(waiting, 'lockstep_timeout',
                           {i: f'no command for sample {self.sample} after {waited:.2f} s'
                            for i in np.flatnonzero(waiting)},
                           waited_s=waited)
                self.step(self.commands.pending)
        if self.drives.faulted.all() and self.free_timer is None and not self.finished:
            # Nobody to wait for: step at the sample rate so the other nodes can keep up.
            self.free_timer = self.create_timer(self.sample_time_s, self.on_free_tick)

    def on_free_tick(self) -> None:
        if self.finished or not self.drives.faulted.all():
            self.free_timer.cancel()
            self.free_timer = None
            return
        self.step(self.commands.pending)

    def latch(self, mask: np.ndarray, code: str, messages: dict[int, str], waited_s: float | None = None) -> None:
        """Fault the drives in ``mask``: they quick-stop; report it."""
        new = self.drives.fault(mask)
        for i in np.flatnonzero(new):
            last = int(self.commands.last_valid[i])
            event = self.fault_log.record(i, code, int(self.sample), messages.get(i, ''), last, int(self.sample) - last,
                                          float(self.drives.velocity_mps[i]))
            if waited_s is not None:
                event['waited_s'] = waited_s
            self.get_logger().error(f'drive {self.names[i]}: {code}: {event["message"]}; quick stop from '
                                    f'{event["velocity_mps"]:.3f} m/s (latched until {topics.SIM_RESET_FAULTS})')
        if new.any():
            self.publish_faults()

    def report_trips(self, trips: list[dict]) -> None:
        """Report drive trips (overcurrent, a motor state no longer finite), which the drives
        have latched themselves, like any other drive fault."""
        for trip in trips:
            i = trip['axis']
            self.fault_log.record(i, trip['code'], trip['sample'], trip['message'], int(self.commands.last_valid[i]),
                                  0, 0.0, **trip.get('detail', {}))
            self.get_logger().error(f'drive {self.names[i]}: {trip["code"]}: {trip["message"]} '
                                    f'(latched until {topics.SIM_RESET_FAULTS})')
        self.publish_faults()

    def on_foreign_writer(self, topic: str, endpoints: list[str]) -> None:
        """A second writer on an axis's command topic: reported (ERROR ``foreign_writer``; the
        coordinator holds every axis); the drive keeps taking only its run's commands."""
        i = next(i for i, a in enumerate(self.names) if topics.current_command_topic(a) == topic)
        self.fault_log.foreign[i] = True
        self.get_logger().error(f'drive {self.names[i]}: foreign writer on {topic}: {", ".join(endpoints)} '
                                f'(latched until {topics.SIM_RESET_FAULTS})')
        self.publish_faults()

    def publish_faults(self) -> None:
        axes = self.fault_log.axis_faults(self.drives.faulted, self.sample, self.writers.describe)
        self.fault_pub.publish(FaultReport(self.sample * self.period_ns, self.REPORTER, axes, self.run_id).to_msg())

    def on_reset_faults(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.writers.reset():
            response.success = False
            response.message = f'not reset: {self.writers.describe()} (still there)'
            return response
        try:
            cleared = self.drives.reset_faults()
        except PmlsmError as exc:          # a drive that will not be enabled again: said, the run goes on
            response.success, response.message = False, f'not reset: {exc}'
            return response
        names = self.fault_log.clear(cleared)
        self.commands.reset(cleared, self.sample)     # the watchdog starts afresh
        response.success = True
        response.message = f'cleared: {", ".join(names)}' if names else 'no drive fault was latched'
        self.get_logger().info(f'reset_faults: {response.message}')
        self.publish_faults()        # always: the drives' own report replaces any other said in their name
        return response

    def step(self, iq_ref: np.ndarray, publish: bool = True) -> None:
        """Hold ``iq_ref`` over sample k; measure k + 1 and publish its state (``publish``
        False: a sample whose slot passed without a tick is only measured)."""
        trips = len(self.drives.trips)
        self.drives.apply(iq_ref)
        if len(self.drives.trips) > trips:
            self.report_trips(self.drives.trips[trips:])
        applied = self.drives.applied_iq_A
        self.trace_iq_ref[self.sample] = applied
        self.trace_fault[self.sample] = self.drives.faulted
        # What the drive held (its current limit, a quick stop), not what it was sent.
        self.applied_thrust = self.drives.force_constant * applied
        self.sample += 1
        if not self.sample % LATCHED_REPORT_SAMPLES and (self.drives.faulted.any() or self.fault_log.foreign.any()):
            self.publish_faults()
        if self.sample >= self.n_samples:
            self.finish()
        elif publish:
            self.publish_state()
        else:
            self.measure_state()

    # -- the end ---------------------------------------------------------------------------

    def summary(self, wall: float) -> dict:
        doc = {'samples': self.n_samples, 'samples_run': int(self.sample), 'wall_s': wall, 'mode': self.mode,
               'rejected': self.rejected, 'rejected_detail': dict(sorted(self.rejected_detail.items())),
               'ignored_while_faulted': self.ignored_while_faulted,
               **self.drive_figures(),
               'watchdog_samples': self.watchdog_samples, 'lockstep_timeout_s': self.lockstep_timeout_s,
               'faults': self.fault_log.events,
               'faulted_at_end': [a for a, f in zip(self.names, self.drives.faulted) if f],
               'foreign_writers': self.writers.events,
               # the slowest publish of a drive state: the nodes got that sample so much later
               'slowest_state_publish': {'sample': self.slowest_publish[0],
                                         'ms': round(self.slowest_publish[1] * 1e3, 3)}}
        if self.shutdown_stop is not None:
            doc['stopped_by_signal'] = True
            doc['shutdown_stop'] = self.shutdown_stop
        if self.mode == 'realtime':
            doc['realtime'] = {
                'clock': self.realtime_clock, 'ticks': int(self.sample),
                # sample 0's slot began here (CLOCK_MONOTONIC, ns): sample k's at + k T, to line
                # the run up with a system trace (perf record -k CLOCK_MONOTONIC)
                'clock_origin_ns': int(self.wall_start_ns),
                'realtime_factor': int(self.sample) * self.sample_time_s / wall if wall > 0 else None,
                'late_commands_applied': self.commands.late_applied,
                **self.deadlines.figures(int(self.sample), self.period_ns),
                'tick_source': 'control loop' if self.tick_source is not None else 'rclpy timer',
                'control_loop': self.tick_source.figures() if self.tick_source is not None else None,
                'first_answer_ms': self.first_answer_ms,
                'scheduling': self.scheduling.as_dict() if self.scheduling is not None else None}
        timing = self.timing.report()
        if timing is not None:
            doc['callback_us'] = timing
        return doc

    def write_outputs(self, wall: float) -> None:
        self.output_dir.mkdir(parents=True, exist_ok=True)
        np.savez(self.output_dir / self.TRACE_FILE, **self.trace_arrays())
        write_summary(self.output_dir, self.REPORTER, self.summary(wall), self)

    def finish(self) -> None:
        wall = time.perf_counter() - self.wall_start
        self.write_outputs(wall)
        self.get_logger().info(f'run finished: {self.n_samples} samples in {wall:.2f} s wall, rejected {self.rejected} '
                               f'{dict(self.rejected_detail)}, drive faults {len(self.fault_log.events)}')
        for timer in (self.step_timer, self.free_timer):
            if timer is not None:
                timer.cancel()
        if self.tick_source is not None:
            self.tick_source.cancel()
        self.finished = True

    def on_exit(self) -> None:
        """SIGINT/SIGTERM before the end: bring every axis to rest (quick stop, in simulated
        time), then write the trace and the summary with the stop's figures."""
        if self.finished or not self.started:
            return
        self.finished = True
        wall = time.perf_counter() - self.wall_start
        self.shutdown_stop = self.drives.bring_to_rest()
        self.write_outputs(wall)
        text = (f'stopped at sample {self.sample}: every axis brought to rest in '
                f'{self.shutdown_stop["time_to_rest_s"]:.3f} s '
                f'(largest stop distance {self.shutdown_stop["max_stop_distance_m"] * 1e3:.1f} mm, |v| '
                f'{self.shutdown_stop["max_speed_before_mps"]:.3f} -> '
                f'{self.shutdown_stop["max_speed_after_mps"]:.4f} m/s); '
                f'rejected {self.rejected} {dict(self.rejected_detail)}')
        print(f'[{self.REPORTER}] {text}', flush=True)

