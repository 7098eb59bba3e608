"""Faults and bad input (issue 6; not safety-rated): the graph keeps the motors safe and loses
no data.

Two tiers, each test printing its figures:

* in-process: the real node classes in their own rclpy Context, driven sample by sample
  through their callbacks with hand-made messages, so the default thresholds (watchdog 5
  samples, coordinator lost after 3) are checked exactly, at speed;
* processes: every case of ``pmlsm faults`` (pmlsm_sim/faults/): ``pmlsm launch``
  with real processes, SIGSTOP / SIGKILL / SIGINT / SIGTERM, a probe node on the graph's
  domain, and the figures read from the run directory.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.node import Node
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pmlsm_axis.axis import AxisController
from pmlsm_coordinator.coupling import Coordinator
from pmlsm_msgs_py.contract.views import ERROR, AxisFault, CurrentCommand, DriveState, Estimates, FaultReport, Setpoint
from pmlsm_sim import faults
from pmlsm_sim.bench.engine import axis_configs, coordinator_config
from pmlsm_sim.bench.params import sim_parameters
from pmlsm_sim.bench.scenario import load_scenario, scenario_from_dict
from pmlsm_sim.commands.procs import leftovers

AXES = ['axis1', 'axis2', 'axis3']
PERIOD = 1_000_000
T = 1e-3


class Capture:
    """Stands in for a publisher: keeps what would have been published."""

    def __init__(self) -> None:
        self.messages = []

    def publish(self, msg) -> None:
        self.messages.append(msg)

    def publish_view(self, view, build) -> None:
        self.messages.append(build())     # as a publisher with an outside reader: the message

    def get_subscription_count(self) -> int:
        return 1_000                      # "matched": whatever reads it is there


PAPER_1S = scenario_from_dict(faults.derive('paper-noload-vgacc', duration_s=1.0))


def _sim_parameters(sc) -> list[Parameter]:
    """The sim's scenario parameters (sample time, run length, cabinet) of scenario ``sc``."""
    return [Parameter(k, value=v) for k, v in sim_parameters(sc).items()]


# -- the sim's drives --------------------------------------------------------------------

def _drive_sim(sim, controller, samples: int, silent: dict[int, int], wait_s: float = 0.0) -> None:
    """Answer each state of ``sim`` with the pure position loop's commands, except that axis
    i stays silent from sample ``silent[i]`` on; step real time by calling the tick."""
    for _ in range(samples):
        k = sim.sample
        y = sim.trace_y[k]
        iq = controller.update(k * T, T, y, 0.03, 0.0, 0.0, np.zeros(3))
        for i, name in enumerate(AXES):
            if k < silent.get(i, 10**9):
                sim.on_command(i, CurrentCommand(k * PERIOD, name, float(iq[i]), float(50 * iq[i])).to_msg())
        if sim.mode == 'realtime':
            sim.on_realtime_tick()
        elif sim.sample == k:                      # lockstep: somebody did not answer
            time.sleep(wait_s)
            sim.on_lockstep_check()
        if sim.finished:
            return


def _sim(context, tmp_path, mode: str, **params):
    from pmlsm_sim.sim_node import SimNode
    overrides = [*_sim_parameters(PAPER_1S),
                 Parameter('mode', value=mode), Parameter('output_dir', value=str(tmp_path)),
                 *[Parameter(k, value=v) for k, v in params.items()]]
    sim = SimNode('sim', context=context, parameter_overrides=overrides)
    sim.fault_pub = Capture()
    # Real time on a clock of the test's: every tick on time (the answers are computed here,
    # at whatever speed the machine has), unless a test moves the clock on.
    sim.wall_start_ns = 0
    sim.wall_clock_ns = lambda: (sim.sample + 1) * PERIOD + sim.clock_offset_ns
    sim.clock_offset_ns = 0
    sim.started, sim.wall_start = True, time.perf_counter()
    sim.clock_started = mode == 'realtime'       # the drives' clock runs from sample 0 (no start handshake here)
    sim.publish_state()
    return sim


def test_drive_watchdog_quick_stops_a_silent_axis_at_speed(context, tmp_path):
    """Real time, default watchdog (5 samples): axis2's controller goes silent 15 ms into a
    30 mm move (about 1 m/s); its drive holds the last command for 5 samples,
    latches at the 6th and ramps the mover to rest; the other axes go on."""
    sim = _sim(context, tmp_path, 'realtime')
    controller = AxisController(axis_configs(PAPER_1S))
    _drive_sim(sim, controller, 400, {1: 15})
    event = sim.fault_log.events[0]
    v = sim.trace_true_v[:, 1]
    rest = next(k for k in range(event['sample'], 400) if np.all(np.abs(v[k:k + 20]) < 2e-3))
    distance = abs(sim.trace_true[rest, 1] - sim.trace_true[event['sample'], 1])
    print(f"watchdog (default {sim.watchdog_samples}): last command sample {event['last_valid_sample']}, fault at "
          f"sample {event['sample']} ({event['detection_samples']} samples), speed {event['velocity_mps']:.2f} m/s, "
          f"at rest after {rest - event['sample']} ms over {distance * 1e3:.1f} mm; axis1 at "
          f"{sim.trace_y[399, 0] * 1e3:.3f} mm")
    assert sim.watchdog_samples == 5
    assert (event['axis'], event['code'], event['detection_samples']) == ('axis2', 'watchdog', 6)
    assert event['sample'] == 14 + 6
    assert abs(event['velocity_mps']) > 0.8
    assert rest - event['sample'] < 120
    assert distance == pytest.approx(event['velocity_mps'] ** 2 / (2 * 50.0), rel=0.3)
    assert abs(sim.trace_y[399, 0] - 0.03) < 5e-6          # axis1 unaffected
    report = FaultReport.from_msg(sim.fault_pub.messages[-1])
    assert [(a.axis, a.level, a.code) for a in report.axes][1] == ('axis2', ERROR, 'watchdog')
    # latched: commands are ignored until the reset service
    before = sim.ignored_while_faulted
    _drive_sim(sim, controller, 5, {})
    assert sim.ignored_while_faulted == before + 5 and sim.drives.faulted[1]
    response = sim.on_reset_faults(Trigger.Request(), Trigger.Response())
    assert response.success and not sim.drives.faulted[1]
    sim.destroy_node()


def test_a_late_tick_steps_every_sample_whose_slot_passed_and_counts_each_as_missed(context, tmp_path):
    """The drives keep the wall clock: a tick 12 periods late (the process was starved)
    steps the 11 samples whose slots passed with the held commands, counts each as a missed
    deadline and publishes only the newest state; with the default 5-sample watchdog the
    silent axes then latch, as a real drive's would."""
    sim = _sim(context, tmp_path, 'realtime')
    controller = AxisController(axis_configs(PAPER_1S))
    _drive_sim(sim, controller, 30, {})
    before = (sim.sample, sim.deadlines.deadline_misses, sim.deadlines.timer_ticks)
    published = sim.state_pub.get_subscription_count() >= 0 and len(sim.fault_log.events)
    sim.clock_offset_ns = 11 * PERIOD                # the next tick comes 12 periods after the last
    k = sim.sample
    y = sim.trace_y[k]
    iq = controller.update(k * T, T, y, 0.03, 0.0, 0.0, np.zeros(3))
    for i, name in enumerate(AXES):
        sim.on_command(i, CurrentCommand(k * PERIOD, name, float(iq[i]), float(50 * iq[i])).to_msg())
    sim.on_realtime_tick()
    print(f'late tick: samples {before[0]} -> {sim.sample}, misses {before[1]} -> {sim.deadlines.deadline_misses}, '
          f'overrun periods {sim.deadlines.overrun_periods}, '
          f'faults {[(e["axis"], e["code"], e["sample"]) for e in sim.fault_log.events]}')
    assert sim.sample == before[0] + 12 and sim.deadlines.timer_ticks == before[2] + 1
    assert sim.deadlines.overrun_periods == 11 and sim.deadlines.deadline_misses == before[1] + 11
    assert np.all(sim.trace_y[k + 1:k + 13] != 0.0)          # every passed sample was measured
    assert [e['code'] for e in sim.fault_log.events[published:]] == ['watchdog'] * 3
    assert all(e['sample'] == k + 6 for e in sim.fault_log.events[published:])   # 6 samples after the command
    sim.destroy_node()


def test_lockstep_sim_does_not_hang_on_a_silent_axis(context, tmp_path):
    """Lockstep: axis2 stops answering at sample 15; after lockstep_timeout_s (0.2 s here)
    the sim quick-stops it and steps on with the other two."""
    sim = _sim(context, tmp_path, 'lockstep', lockstep_timeout_s=0.2)
    controller = AxisController(axis_configs(PAPER_1S))
    _drive_sim(sim, controller, 300, {1: 15}, wait_s=0.25)
    event = sim.fault_log.events[0]
    print(f"lockstep time-out {sim.lockstep_timeout_s} s: axis2 faulted at sample {event['sample']} after "
          f"{event['waited_s']:.2f} s, {abs(event['velocity_mps']):.2f} m/s; run at sample {sim.sample}")
    assert (event['axis'], event['code'], event['sample']) == ('axis2', 'lockstep_timeout', 15)
    assert event['waited_s'] >= 0.2
    assert sim.sample > 200 and abs(sim.trace_true_v[sim.sample - 1, 1]) < 2e-3
    sim.destroy_node()


class HeldCapture(Capture):
    """A publisher whose write of one sample's state is held, as DDS held the sim's for 1.0 s
    on the shared-memory port of a reader whose process was killed (2026-12-25)."""

    def __init__(self, sample: int, hold_s: float) -> None:
        super().__init__()
        self.sample, self.hold_s = sample, hold_s

    def publish_view(self, view, build) -> None:
        if view.stamp_ns == self.sample * PERIOD:
            time.sleep(self.hold_s)
        super().publish_view(view, build)


def test_the_lockstep_wait_starts_once_the_state_is_out(context, tmp_path):
    """The sim's lockstep time-out counts from when a state went out, not from before its
    publish: a write held 0.3 s in DDS (the time-out is 0.2 s here) costs no axis its drive,
    and the slowest publish is in the summary. Before, the held time counted as the axes'
    (coordinator_killed beside two CPU hogs: the sim's 4 s time-out fired with the axes' 2 s
    one, on a state the axes had had for 2 s)."""
    sim = _sim(context, tmp_path, 'lockstep', lockstep_timeout_s=0.2)
    sim.state_pub = HeldCapture(15, 0.3)
    controller = AxisController(axis_configs(PAPER_1S))
    _drive_sim(sim, controller, 15, {})
    assert sim.sample == 15 and len(sim.state_pub.messages) == 15
    sim.on_lockstep_check()                 # the axes have not answered 15 yet: they just got it
    assert sim.fault_log.events == []
    _drive_sim(sim, controller, 50, {})
    slowest = sim.summary(1.0)['slowest_state_publish']
    print(f'slowest state publish: {slowest}; faults {sim.fault_log.events}')
    assert sim.sample == 65 and sim.fault_log.events == []
    assert slowest['sample'] == 15 and 300 <= slowest['ms'] < 1000
    sim.destroy_node()


def test_sim_brings_every_axis_to_rest_when_stopped(context, tmp_path):
    sim = _sim(context, tmp_path, 'lockstep')
    _drive_sim(sim, AxisController(axis_configs(PAPER_1S)), 20, {})
    speed = float(np.abs(sim.drives.plant.velocity_mps).max())
    sim.on_exit()
    stop = sim.shutdown_stop
    print(f'shutdown at {speed:.2f} m/s: at rest after {stop["time_to_rest_s"] * 1e3:.0f} ms, '
          f'{stop["max_stop_distance_m"] * 1e3:.1f} mm, {stop["max_speed_after_mps"] * 1e3:.2f} mm/s left')
    assert speed > 0.8 and stop['all_at_rest'] and stop['max_speed_after_mps'] < 2e-3
    assert (tmp_path / 'sim_summary.json').exists()
    sim.destroy_node()


# -- the axis: coordinator lost ------------------------------------------------------------

def _state(k: int, y: float) -> object:
    return DriveState(k * PERIOD, AXES, np.array([0.0, y, 0.0]), np.zeros(3), np.zeros(3)).to_msg()


def _setpoint(k: int, r: float, c: float = 1e-3) -> JointTrajectory:
    return Setpoint(k * PERIOD, AXES, r, 0.0, 0.0, np.full(3, c)).to_msg()


def _axis(context, mode: str, **params):
    from pmlsm_axis.axis_node import AxisNode
    node = AxisNode('axis2', context=context, parameter_overrides=[
        Parameter('mode', value=mode), *[Parameter(k, value=v) for k, v in params.items()]])
    node.command_pub, node.fault_pub = Capture(), Capture()
    return node


def test_axis_detects_a_lost_coordinator_within_3_samples_and_goes_on_uncoupled(context):
    """Real time, default (3 samples): setpoints stop after sample 50; at the state of sample
    54 the axis is uncoupled (the setpoint of sample 51 is 3 samples late) and tracks its own
    copy of the reference with no compensation, exactly as the pure position loop would."""
    node = _axis(context, 'realtime')
    twin = AxisController([node.config])
    y = 0.0
    expected = []
    for k in range(120):
        if k <= 50:
            node.on_setpoint(_setpoint(k, 0.03))
        node.on_state(_state(k, y))
        coupled = k < 54
        target = 0.03 + 1e-3 if coupled else 0.03          # own reference: r = 30 mm (square wave), c = 0
        expected.append(float(twin.update(k * T, T, np.array([y]), target, 0.0, 0.0, 0.0,
                                          0.03 if not coupled else 0.03)[0]))
        y += 1e-5
    event = node.lost_events[0]
    got = [CurrentCommand.from_msg(m).iq_ref_A for m in node.command_pub.messages]
    print(f"coordinator lost: setpoints up to sample 50, detected at state {event['sample']} "
          f"({event['detection_samples']} samples late); {node.answered_uncoupled} samples answered uncoupled")
    assert (event['sample'], event['detection_samples']) == (54, 3)
    assert not node.coupled and node.answered == 120 and node.answered_uncoupled == 120 - 54
    assert got == expected                                   # bit for bit the pure law on r
    report = FaultReport.from_msg(node.fault_pub.messages[-1])
    assert (report.axes[0].level, report.axes[0].code) == (1, 'coordinator_lost')
    refused = node.on_rearm(Trigger.Request(), Trigger.Response())
    assert not refused.success and 'fresh' in refused.message
    node.on_setpoint(_setpoint(120, 0.03))
    node.on_state(_state(120, y))
    accepted = node.on_rearm(Trigger.Request(), Trigger.Response())
    print('re-arm before fresh setpoints:', refused.message, '| after:', accepted.message)
    assert accepted.success and node.coupled
    node.destroy_node()



def _stopped_far_state(k: int) -> object:
    """Sample ``k``'s state with axis2's drive marked stopped (frame_id), as the sim sends it
    once axis2's drive has latched a fault."""
    return DriveState(k * PERIOD, AXES, np.zeros(3), np.zeros(3), np.zeros(3), '', ('axis2',)).to_msg()


def test_a_lockstep_axis_rejoins_a_later_state_only_once_it_knows_its_drive_stopped(context):
    """Lockstep, axis2 answered up to sample 9 and waits at 10: a state for sample 40 that
    marks axis2's drive stopped is refused as future while axis2 knows of no stop (one such
    state alone, a forged one where writers are not judged, moves nothing); after the sim's
    report of axis2's lockstep time-out, the next such state takes axis2 there, and it
    answers from there on (uncoupled, the coordinator lost by then)."""
    node = _axis(context, 'lockstep', coordinator_timeout_s=0.2)
    for k in range(10):
        node.on_setpoint(_setpoint(k, 0.03))
        node.on_state(_state(k, 0.0))
    assert node.answered == 10 and node.states.expected == 10
    node.on_state(_stopped_far_state(40))
    assert node.rejected_detail['future'] == 1 and node.states.expected == 10
    assert node.stopped_skips == {'rejoins': 0, 'samples': 0}
    timed_out = AxisFault('axis2', ERROR, 'lockstep_timeout', 10)
    node.on_faults(FaultReport(10 * PERIOD, 'sim', [AxisFault('axis1'), timed_out, AxisFault('axis3')]).to_msg())
    node.on_state(_stopped_far_state(41))
    assert node.stopped_skips == {'rejoins': 1, 'samples': 31} and node.states.expected == 41
    time.sleep(0.25)
    node.on_wait_check()                    # no setpoint for 41: the coordinator is lost, 41 answered
    for k in range(42, 50):
        node.on_state(_stopped_far_state(k))
    print(f'rejoin: {node.stopped_skips}; answered {node.answered}; refused {dict(node.rejected_detail)}')
    assert node.answered == 10 + 9 and node.states.expected == 50 and node.rejected_detail['future'] == 1
    node.destroy_node()

TARGET = 0.03 + 1e-3          # the setpoints' r + c, m


def _settled_axis(context) -> tuple[object, list[int]]:
    """A real-time axis (the wall clock the test's own, ns) settled at its setpoint, its
    window armed, after 600 samples."""
    node = _axis(context, 'realtime')
    wall = [0]
    node.clock.wall_ns = lambda: wall[0]
    for k in range(600):
        wall[0] = k * PERIOD
        node.on_setpoint(_setpoint(k, 0.03))
        node.on_state(_state(k, TARGET))
    return node, wall


def _stopped_state(node, wall: list[int], k: int, stopped: tuple[str, ...]) -> None:
    """Sample ``k``: its setpoint, then the state of a drive stopped 20 mm short."""
    wall[0] = k * PERIOD
    node.on_setpoint(_setpoint(k, 0.03))
    node.on_state(DriveState(k * PERIOD, AXES, np.array([0.0, TARGET - 0.02, 0.0]), np.zeros(3), np.zeros(3),
                             stopped=stopped).to_msg())


def _sim_report(node, k: int, level: int) -> None:
    axes = [AxisFault(a, level, 'watchdog' if level else '', k, 'test') if a == 'axis2' else AxisFault(a) for a in AXES]
    node.on_faults(FaultReport(k * PERIOD, 'sim', axes).to_msg())


def _after_a_drive_stop(context, stopped: tuple[str, ...]) -> object:
    """A real-time axis settled at its setpoint (window armed) reads, as its first state
    after a stall, its drive quick-stopped 20 mm short (``stopped`` in the state or not),
    with no fault report read yet: the CI run of stop 40 (watchdog case, 2026-12-24)."""
    node, wall = _settled_axis(context)
    armed = bool(node.controller.monitor.armed[0])
    for k in range(1000, 1080):                 # 0.4 s stalled: the first state spans them
        _stopped_state(node, wall, k, stopped)
    return node, armed


def test_an_axis_whose_drive_state_says_stopped_does_not_latch_a_following_error(context):
    """The drive's own stop rides on the state (DriveState.stopped, a status word): the axis
    resets its law and disarms its window at that very sample, whatever order the sim's fault
    report comes in; without it the same samples latch following_error (the check can fail)."""
    told, armed_told = _after_a_drive_stop(context, ('axis2',))
    untold, armed_untold = _after_a_drive_stop(context, ())
    print(f'armed before the stop: {armed_told}/{armed_untold}; faults with the status: {told.fault_events}, '
          f'without: {[e["code"] for e in untold.fault_events]}')
    assert armed_told and armed_untold
    assert told.fault_events == [] and told.answered == 680
    assert [e['code'] for e in untold.fault_events] == ['following_error']
    told.destroy_node()
    untold.destroy_node()


def test_a_drive_stop_is_handled_once_whichever_comes_first_and_again_after_a_reset(context):
    """One handling (law reset, window disarmed) per stop of the drive: the report first, then
    stopped states: once; the drive reset (OK) and stopped again with no following state in
    between (a trip that latches again at once): handled again; the new ERROR report after
    that: nothing more; a following state ends the stop, and the next stopped state is a new one."""
    node, wall = _settled_axis(context)
    handled: list[int] = []
    handle = node.on_drive_stopped
    node.on_drive_stopped = lambda sample, why: (handled.append(sample), handle(sample, why))
    _sim_report(node, 600, ERROR)                      # the report before the states
    for k in range(601, 611):
        _stopped_state(node, wall, k, ('axis2',))
    assert handled == [600]
    _sim_report(node, 611, 0)                          # reset: OK
    _stopped_state(node, wall, 612, ('axis2',))        # latched again at once
    _sim_report(node, 612, ERROR)
    _stopped_state(node, wall, 613, ('axis2',))
    assert handled == [600, 612]
    _stopped_state(node, wall, 614, ())                # the drive follows again
    _stopped_state(node, wall, 615, ('axis2',))        # a new stop, known from its state first
    _sim_report(node, 615, 0)
    _sim_report(node, 615, ERROR)                      # (its report, after a reset in between)
    print(f'stops handled at samples {handled}')
    assert handled == [600, 612, 615, 615]
    node.destroy_node()


def test_lockstep_axis_does_not_freeze_without_a_coordinator(context):
    """Lockstep: the setpoint of sample 10 never comes; after coordinator_timeout_s (0.2 s)
    the axis answers sample 10 and every later one on its own reference."""
    node = _axis(context, 'lockstep', coordinator_timeout_s=0.2)
    for k in range(10):
        node.on_setpoint(_setpoint(k, 0.03))
        node.on_state(_state(k, 0.0))
    node.on_state(_state(10, 0.0))
    assert node.answered == 10
    time.sleep(0.25)
    node.on_wait_check()
    for k in range(11, 30):
        node.on_state(_state(k, 0.0))
    event = node.lost_events[0]
    print(f"lockstep: coordinator lost at sample {event['sample']} after {event['waited_s']:.2f} s; answered "
          f"{node.answered} samples ({node.answered_uncoupled} uncoupled)")
    assert event['sample'] == 10 and event['waited_s'] >= 0.2
    assert node.answered == 30 and node.answered_uncoupled == 20
    assert not node.on_rearm(Trigger.Request(), Trigger.Response()).success      # the coordinator is still away
    node.on_setpoint(_setpoint(30, 0.03))                                          # ... and back
    assert node.on_rearm(Trigger.Request(), Trigger.Response()).success
    node.on_state(_state(30, 0.0))
    assert node.coupled and node.answered == 31 and node.answered_uncoupled == 20
    node.destroy_node()


def test_axis_refuses_bad_input_and_keeps_its_state(context):
    node = _axis(context, 'lockstep')
    for k in range(5):
        node.on_setpoint(_setpoint(k, 0.03))
        node.on_state(_state(k, 0.0))
    before = (node.answered, node.controller.velocity.velocity.copy(), node.controller.law.z.copy())
    bad = faults.bad_messages(PERIOD, 200, AXES)
    for m in bad['state']:
        node.on_state(m)
    for m in bad['setpoint']:
        node.on_setpoint(m)
    injected = len(bad['state']) + len(bad['setpoint'])
    print(f'axis: {injected} bad messages, {node.rejected} refused: {dict(node.rejected_detail)}')
    assert node.rejected == injected
    assert node.answered == before[0] and np.array_equal(node.controller.law.z, before[2])
    node.destroy_node()


def test_realtime_axis_refuses_what_is_ahead_of_its_own_clock_or_of_another_run(context):
    """Real time, fed faster than the wall clock (so the axis's clock stands at its newest
    state): a setpoint 50 samples ahead (every axis to 0.2 m), a state 30 ahead, and a state
    and a setpoint of another run are refused by kind, change neither the answers nor the
    position law, and the run goes on with the next real sample; a setpoint that came one
    sample early is applied to its own sample, not the one before."""
    node = _axis(context, 'realtime')
    twin = AxisController([node.config])
    for k in range(20):
        node.on_setpoint(_setpoint(k, 0.03))
        node.on_state(_state(k, 0.0))
        twin.update(k * T, T, np.array([0.0]), 0.031, 0.0, 0.0, 0.0, 0.03)
    answered, z = node.answered, node.controller.law.z.copy()
    node.on_setpoint(Setpoint((19 + 50) * PERIOD, AXES, 0.2, 0.0, 0.0, np.zeros(3)).to_msg())
    node.on_state(_state(19 + 30, 0.05))
    node.on_state(DriveState(20 * PERIOD, AXES, np.full(3, 0.05), np.zeros(3), np.zeros(3), 'another-run').to_msg())
    node.on_setpoint(Setpoint(20 * PERIOD, AXES, 0.2, 0.0, 0.0, np.zeros(3), 'another-run').to_msg())
    print('refused:', dict(node.rejected_detail))
    assert node.rejected_detail == {'future': 2, 'foreign': 2}
    assert node.answered == answered and np.array_equal(node.controller.law.z, z)
    node.on_setpoint(_setpoint(20, 0.03))
    node.on_setpoint(_setpoint(21, 0.03, c=5e-4))           # early: for sample 21, not 20
    node.on_state(_state(20, 0.0))
    expected = twin.update(20 * T, T, np.array([0.0]), 0.031, 0.0, 0.0, 0.0, 0.03)[0]
    assert node.answered == answered + 1
    assert CurrentCommand.from_msg(node.command_pub.messages[-1]).iq_ref_A == float(expected)
    node.destroy_node()


def test_writer_watch_latches_a_second_writer_names_it_and_resets_once_it_left(context):
    """One writer per control topic: a second one is latched and named (after the first,
    which is not); reset is refused while it is there and accepted once it has gone."""
    from pmlsm_msgs_py.runtime.watching import WriterWatch
    reader = rclpy.create_node('watcher', context=context)
    first = rclpy.create_node('first_writer', context=context)
    second = rclpy.create_node('second_writer', context=context)
    seen: list[tuple[str, list[str]]] = []
    try:
        watch = WriterWatch(reader, ['/watch_probe/setpoint'], lambda t, e: seen.append((t, e)))
        first.create_publisher(JointTrajectory, '/watch_probe/setpoint', 10)
        deadline = time.monotonic() + 5
        while '/watch_probe/setpoint' not in watch._first and time.monotonic() < deadline:
            watch.check()
            time.sleep(0.02)
        assert watch.foreign is None and not seen
        pub = second.create_publisher(JointTrajectory, '/watch_probe/setpoint', 10)
        while not seen and time.monotonic() < deadline:
            watch.check()
            time.sleep(0.02)
        print('named:', seen, '|', watch.describe())
        assert seen and seen[0][0] == '/watch_probe/setpoint' and len(watch.events) == 1
        assert 'first_writer' not in ' '.join(seen[-1][1])
        assert not watch.reset()                      # still there
        second.destroy_publisher(pub)
        while reader.count_publishers('/watch_probe/setpoint') > 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert watch.reset() and watch.foreign is None
    finally:
        for n in (reader, first, second):
            n.destroy_node()


# -- the coordinator -----------------------------------------------------------------------

def _estimates(k: int, mass: np.ndarray, friction: np.ndarray, converged: bool = True):
    return Estimates(k * PERIOD, AXES, np.zeros((3, 4)), mass, friction, np.zeros(3),
                     np.full(3, converged)).to_msg()


def test_coordinator_keeps_the_last_good_estimates_and_holds_on_a_fault(context, tmp_path):
    """Bad estimates (non-finite: refused by the contract; out of bounds: refused by the
    guard) leave the gains as with the last good ones; an ERROR report holds every axis."""
    from pmlsm_coordinator.coordinator_node import CoordinatorNode
    sc = load_scenario('paper-noload-vgacc')
    nominal_m = [m.mass_kg for m in sc.nominal_motors]
    nominal_b = [m.viscous_friction_Nspm for m in sc.nominal_motors]
    node = CoordinatorNode('coordinator', context=context, parameter_overrides=[
        Parameter('nominal_mass_kg', value=nominal_m), Parameter('nominal_friction_Nspm', value=nominal_b),
        Parameter('output_dir', value=str(tmp_path))])
    node.setpoint_pub, node.fault_pub = Capture(), Capture()
    twin = Coordinator(coordinator_config(sc), np.array(nominal_m), np.array(nominal_b))
    good_m, good_b = np.array(nominal_m) * 1.05, np.array(nominal_b) * 0.9
    y = np.array([0.01, 0.012, 0.011])
    node.on_state(_state_all(0, y))
    node.on_estimates(_estimates(0, good_m, good_b))
    twin.update(0.0, T, 0.03, y, None, None, None)
    nan_msg = _estimates(1, good_m, good_b)
    nan_msg.position[4] = math.nan                          # axis1/M_kg: refused by the contract
    inputs = {1: [nan_msg, _estimates(1, good_m * 100, good_b)],      # then out of bounds: refused by the guard
              2: [_estimates(2, good_m, -good_b)], 3: [_estimates(3, good_m * 1e3, good_b)]}
    gains = []
    for k in (1, 2, 3):
        for msg in inputs[k]:
            node.on_estimates(msg)
        node.on_state(_state_all(k, y))                     # uses the estimates of sample k - 1
        twin.update(k * T, T, 0.03, y, good_m, good_b, np.ones(3, dtype=bool))
        gains.append((node.coordinator.gains.copy(), twin.gains.copy()))
    print('coordinator: refused', node.rejected, dict(node.rejected_detail), 'by the contract,',
          node.coordinator.rejected_estimates, 'by the guard; gains', gains[-1][0])
    assert node.rejected_detail == {'non_finite': 1} and node.coordinator.rejected_estimates == 6  # 2 x 3 axes
    assert all(np.array_equal(a, b) for a, b in gains)
    # a drive fault reported by the sim: every axis held where it is
    node.on_faults(FaultReport(4 * PERIOD, 'sim', [AxisFault('axis1'), AxisFault('axis2', ERROR, 'watchdog', 4),
                                                   AxisFault('axis3')]).to_msg())
    node.on_estimates(_estimates(4, good_m, good_b))
    node.on_state(_state_all(4, y))
    held = Setpoint.from_msg(node.setpoint_pub.messages[-1])
    assert np.allclose(held.reference_m + held.compensation_m, y) and held.rate_mps == 0.0
    refused = node.on_reset_faults(Trigger.Request(), Trigger.Response())
    node.on_faults(FaultReport(5 * PERIOD, 'sim', [AxisFault(a) for a in AXES]).to_msg())
    released = node.on_reset_faults(Trigger.Request(), Trigger.Response())
    print('hold:', node.holds[0]['because'], '| reset while latched:', refused.message, '| after:', released.message)
    assert not refused.success and released.success and node.hold is None
    assert node.coordinator.rejected_estimates == 9
    node.destroy_node()


def _state_all(k: int, y: np.ndarray) -> object:
    return DriveState(k * PERIOD, AXES, y, np.zeros(3), np.zeros(3)).to_msg()


# -- the graph, one process per case (pmlsm faults) ----------------------------------------

def test_first_sample_gate_does_not_wait_for_a_reader_discovered_after_its_first_look():
    """A late joiner (a viewer, ``ros2 topic echo``) discovered while the gate waits for the
    graph's readers does not keep the first sample back: the gate counts the readers it
    discovered at its first look."""
    from types import SimpleNamespace
    from pmlsm_msgs_py.runtime.watching import FirstSampleGate
    seen = {'discovered': 2, 'matched': 0}
    node = SimpleNamespace(count_subscribers=lambda topic: seen['discovered'], get_logger=lambda: None)
    gate = FirstSampleGate(node, lambda: seen['matched'], '/pmlsm/setpoint', at_least=1, wait_s=60.0)
    assert not gate.open()                      # the two readers of the graph, not matched yet
    seen.update(discovered=3, matched=2)        # a viewer comes: discovered, not matched
    assert gate.open() and gate.passed


def test_first_sample_gate_waits_for_the_readers_then_gives_up(context):
    """FirstSampleGate (lockstep start-up): closed while the writer has matched fewer readers
    than it needs, open once a reader in the same participant is matched; without any reader
    it opens after wait_s (and logs it) rather than holding the run for ever."""
    from rclpy.node import Node
    from pmlsm_msgs_py.runtime.watching import FirstSampleGate
    node = Node('gate_probe', context=context)
    try:
        pub = node.create_publisher(JointTrajectory, '/gate_probe/setpoint', 10)
        gate = FirstSampleGate(node, pub.get_subscription_count, '/gate_probe/setpoint', at_least=1, wait_s=5.0)
        assert not gate.open()
        node.create_subscription(JointTrajectory, '/gate_probe/setpoint', lambda msg: None, 10)
        deadline = time.monotonic() + 3.0
        while not gate.open() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert gate.passed and time.monotonic() < deadline
        lonely = node.create_publisher(JointTrajectory, '/gate_probe/nobody', 10)
        give_up = FirstSampleGate(node, lonely.get_subscription_count, '/gate_probe/nobody', at_least=2, wait_s=0.2)
        start = time.monotonic()
        assert not give_up.open()
        while not give_up.open():
            assert time.monotonic() - start < 2.0
            time.sleep(0.01)
        assert 0.2 <= time.monotonic() - start < 2.0
    finally:
        node.destroy_node()


@pytest.mark.timeout(300)
@pytest.mark.parametrize('case', list(faults.CASES))
def test_fault_case_through_the_graph(case, tmp_path, ros_domain, ros_domain_factory, reap):
    """Every case of the fault suite through the real graph, once (no retry): each case
    waits for what it checks by the graph's own state (a sample, a fault, an exit), within
    bounds far above what a quiet machine needs (doc/known-gaps.md says which remain)."""
    row = faults.run_case(case, tmp_path / case, ros_domain, ros_domain_factory())
    print(f"{case}: {row['summary']}\n  figures: {row['figures']}")
    failed = [name for name, ok in row['checks'].items() if not ok]
    assert row['passed'], f'{case}: failed checks {failed}; figures {row["figures"]}'
    assert not leftovers(tmp_path)


@pytest.mark.parametrize('axes', [['axis1'], ['axis1', 'axis1'], ['axis1', 'axis1.random'], ['1st', 'axis2']])
def test_axis_names_that_cannot_name_topics_and_parameters_are_refused(context, axes):
    """Axis names become topic and parameter names (``loads.axis1.random.seed``): a dotted
    one would collide, a leading digit is no ROS name token."""
    from pmlsm_sim.sim_node import SimNode
    with pytest.raises(ValueError, match=r'axes = .*at least two distinct names'):
        SimNode('sim', context=context, parameter_overrides=[Parameter('axes', value=axes)])
    # The refused node destroyed itself: its name is gone from the domain at once, not when
    # the garbage collector finds it (a later run's domain look on this domain found it).
    probe = Node('probe', context=context)
    try:
        assert ('sim', '/') not in probe.get_node_names_and_namespaces()
    finally:
        probe.destroy_node()


def test_matched_readers_needs_a_reader_of_every_named_node_and_every_reader_discovered():
    """The harness's match rule (faults.harness.matched_readers), on a fake node: a count
    alone is not enough (the probe's own reader counts too)."""
    from types import SimpleNamespace
    from pmlsm_sim.faults.harness import matched_readers
    infos = [SimpleNamespace(node_name=n) for n in ('fault_probe', 'identifier', 'coordinator', 'axis1', 'axis2')]
    node = SimpleNamespace(get_subscriptions_info_by_topic=lambda topic: infos)
    pub = SimpleNamespace(topic_name='/pmlsm/drive/state', get_subscription_count=lambda: 5)
    state_readers = ('identifier', 'coordinator', 'axis1', 'axis2', 'axis3')
    assert not matched_readers(node, pub, state_readers)          # 5 matched, but axis3 not among them
    infos.append(SimpleNamespace(node_name='axis3'))
    assert not matched_readers(node, pub, state_readers)          # axis3 discovered, 5 of 6 matched
    pub.get_subscription_count = lambda: 6
    assert matched_readers(node, pub, state_readers)


@pytest.mark.timeout(60)
def test_the_probe_keeps_the_graph_clock_and_ignores_a_far_future_state(ros_domain):
    """Probe.graph_sample: the newest state's sample plus the periods since it was sent
    (its DDS source timestamp); a state 10^9 samples ahead (far_future_state injects such)
    moves neither the probe's sample nor its clock."""
    from pmlsm_sim.faults.harness import AXES, Probe
    probe = Probe(ros_domain, 'clock_probe')
    try:
        with pytest.raises(RuntimeError, match='no drive state yet'):
            probe.graph_sample()

        def state(k: int):
            return DriveState(k * 1_000_000, list(AXES), np.zeros(3), np.zeros(3), np.zeros(3)).to_msg()
        sent = time.time_ns() - 250_000_000                   # published 250 ms ago
        probe._on_state(state(1000), {'source_timestamp': sent})
        assert probe.sample == 1000
        assert 1250 <= probe.graph_sample() <= 1250 + 1000      # 250 periods since, and the test's own time
        probe._on_state(state(1000 + 10 ** 9), {'source_timestamp': time.time_ns()})
        assert probe.sample == 1000 and 1250 <= probe.graph_sample() <= 2250
        probe._on_state(state(1300), {'source_timestamp': time.time_ns()})
        assert probe.sample == 1300 and 1300 <= probe.graph_sample() <= 2300
    finally:
        probe.close()
