"""The ROS 2 graph against the in-process engine, and the launcher with real processes.

Tier 1 spins the real node classes in their own rclpy Context and executor inside the test
process; tier 2 runs ``pmlsm launch`` as a subprocess, one OS process per node. In lockstep
both must reproduce the engine bit for bit (every sample, every axis).
"""
from __future__ import annotations

import json
import re
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from pmlsm_axis.axis_node import AxisNode
from pmlsm_coordinator.coordinator_node import CoordinatorNode
from pmlsm_identification.identifier_node import IdentifierNode
from pmlsm_msgs_py.runtime import intra, spinning
from pmlsm_msgs_py.contract import topics
from pmlsm_sim.bench.engine import Engine
from pmlsm_coordinator.metrics import axis_metrics
from pmlsm_coordinator.reference import plain_positions
from pmlsm_sim.bench.params import dump_yaml, node_parameters
from pmlsm_sim.commands.procs import leftovers, node_pid, wait_for_motion
from pmlsm_sim.bench.results import EXIT_STATUS
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.sim_node import SimNode

PMLSM = str(Path(sys.executable).with_name('pmlsm'))
SCENARIO = 'paper-noload-vgacc'


def write_params(tmp_path: Path, name: str, duration_s: float, mode: str = 'lockstep') -> Path:
    sc = load_scenario(name, {'duration_s': duration_s})
    params = tmp_path / 'params.yaml'
    params.write_text(dump_yaml(node_parameters(sc, tmp_path, mode)))
    return params


def engine_trace(name: str, duration_s: float):
    return Engine(load_scenario(name, {'duration_s': duration_s})).run()


def assert_same_as_engine(out: Path, name: str, duration_s: float) -> None:
    ref = engine_trace(name, duration_s).trace
    sim = np.load(out / 'sim_trace.npz')
    coord = np.load(out / 'coordinator_trace.npz')
    pairs = {'position': (ref.position, sim['position']), 'iq_ref': (ref.iq_ref, sim['iq_ref']),
             'reference': (ref.reference, coord['reference']),
             'compensation': (ref.compensation, coord['compensation']),
             'gain': (ref.gain, coord['gain']), 'mass_hat': (ref.mass_hat, coord['mass_hat']),
             'friction_hat': (ref.friction_hat, coord['friction_hat']),
             'converged': (ref.converged, coord['converged'] > 0.5)}
    for field, (expected, got) in pairs.items():
        assert expected.shape == got.shape, field
        bad = np.argwhere(expected != got)
        assert bad.size == 0, f'{field} differs from the engine first at sample {bad[0]}'


class InProcessGraph:
    """Every node of a scenario in one Context and executor of the test process
    (``intra_process``: the control topics handed over in-process, as ``composed`` does);
    ``drive_side`` the node in the sim's place (the CANopen bridge)."""

    def __init__(self, params: Path, axes: list[str], domain_id: int, intra_process: bool = False,
                 extra_args: list[str] | None = None, drive_side: type = SimNode) -> None:
        self.context = Context()
        rclpy.init(args=['--ros-args', '--params-file', str(params), *(extra_args or [])], context=self.context,
                   domain_id=domain_id)
        self.bus = intra.enable(self.context) if intra_process else None
        kw = {'context': self.context}
        self.sim = drive_side('sim', **kw)
        self.axes = [AxisNode(a, **kw) for a in axes]
        self.identifier = IdentifierNode('identifier', **kw)
        self.coordinator = CoordinatorNode('coordinator', **kw)
        self.nodes = [self.sim, *self.axes, self.identifier, self.coordinator]
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in self.nodes:
            self.executor.add_node(node)

    @property
    def finished(self) -> bool:
        return self.sim.finished and self.coordinator.finished

    def step(self, timeout_s: float = 0.05) -> None:
        """One turn of the loop: queued in-process deliveries first (as spinning.spin_until
        does in the composed process), then what the executor has ready."""
        if self.bus is not None and self.bus.pending:
            self.bus.drain(spinning.INTRA_SLICE_S)
            self.executor.spin_once(timeout_sec=0.0)
        else:
            self.executor.spin_once(timeout_sec=timeout_s)

    def run_to(self, k: int, deadline: float) -> None:
        """Until the coordinator has taken sample ``k`` (before ``deadline``, time.monotonic()),
        a sample's callbacks at a time (drain checks its clock every 16)."""
        while self.coordinator.last_sample < k:
            assert time.monotonic() < deadline, \
                f'the graph did not reach sample {k} (at {self.coordinator.last_sample})'
            pending = self.bus is not None and self.bus.pending
            if pending:
                self.bus.drain(0.0)
            self.executor.spin_once(timeout_sec=0.0 if self.bus is not None and self.bus.pending else 0.01)

    def spin_until_finished(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.finished:
            assert time.monotonic() < deadline, f'graph did not finish in {timeout_s} s (sample {self.sim.sample})'
            self.step()

    def close(self) -> None:
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        if self.bus is not None:
            intra.disable(self.context)
        rclpy.shutdown(context=self.context)
        # Its participant leaves the domain now: a lifecycle node's own references keep it
        # from being freed when the test ends, and a later test's domain look on the same
        # ROS_DOMAIN_ID found its nodes ("in use by 12 node(s): /sim ...").
        self.context.destroy()


@pytest.mark.timeout(240)
def test_in_process_graph_is_bit_identical_to_engine(tmp_path, ros_domain):
    """7.7 s of the spring case with axis 1's mover at 7.0 kg (catalogue 4.6 kg, so it is the
    axis that limits the synchronised moves): four steps; the identifier converges on axes 2
    and 3 during the second move (about 2.51 s) and on axis 1 during the third (about 5.01 s),
    so the estimates -> coordinator path (estimates of sample k-1) is exercised, and the move
    at 7.5 s is planned with the identified masses (about 66 instead of 84.6 m/s^2): the
    planning path."""
    duration = 7.7
    scenario = str(tmp_path / 'heavy-axis1.yaml')
    Path(scenario).write_text(dump_yaml(dict(load_scenario('paper-spring-vgacc').source,
                                         motors=[{'mass_kg': 7.0}, {}, {}])))
    graph = InProcessGraph(write_params(tmp_path, scenario, duration), ['axis1', 'axis2', 'axis3'], ros_domain)
    try:
        graph.spin_until_finished(200)
        assert graph.sim.rejected == {'malformed': 0, 'unknown_axis': 0, 'late': 0, 'wrong_sample': 0, 'foreign': 0}
        assert all(a.answered == 7700 for a in graph.axes)
        planned = list(graph.coordinator.reference.planned_accels)
    finally:
        graph.close()
    assert_same_as_engine(tmp_path, scenario, duration)
    coord = np.load(tmp_path / 'coordinator_trace.npz')
    assert coord['converged'][5100].all(), 'the identifier should have converged within 5.1 s'
    assert len(planned) == 4 and planned[3] < 0.9 * planned[0], f'the fourth move was not re-planned: {planned}'
    position = np.load(tmp_path / 'sim_trace.npz')['position']
    final_error_um = np.abs(-0.03 - position[-1]) * 1e6      # 200 ms after the step to -30 mm at 7.5 s
    print('in-process graph: final |e| per axis (um):', final_error_um, 'M_hat', coord['mass_hat'][-1],
          'move accelerations', planned)
    assert np.all(final_error_um <= 5.0)


@pytest.mark.timeout(120)
def test_in_process_delivery_is_bit_identical_and_yields_to_an_outside_reader(tmp_path, ros_domain):
    """The composed graph's intra-process path (1.2 s of the no-load case): bit for bit the
    engine, with (almost) nothing on DDS; then the same run with a drive-state reader in
    another context (another participant, like a recorder in another process): every state
    goes through DDS instead, the probe gets all of them in order, and the result is the
    same again."""
    duration, n = 1.2, 1200
    params = write_params(tmp_path, SCENARIO, duration)
    graph = InProcessGraph(params, ['axis1', 'axis2', 'axis3'], ros_domain, intra_process=True)
    try:
        graph.spin_until_finished(100)
        counts = graph.bus.counts()
        assert all(a.answered == n for a in graph.axes)
        fault_subs = graph.bus.subscriptions(topics.FAULTS)
        # The DDS copies of the fault reports come when DDS delivers them, which may be after
        # the run's last sample (a fast run: 2 of 3 pairs here failed the check below without
        # this wait, 2026-12-25): wait for them, bounded.
        deadline = time.monotonic() + 10.0
        while not all(s.echoes_dropped >= 1 for s in fault_subs) and time.monotonic() < deadline:
            graph.step()
    finally:
        graph.close()
    # The fault reports (durable: both paths): every node's subscription had each one
    # in-process and dropped its DDS echo; none reached a callback twice.
    assert len(fault_subs) == 4 and all(s.delivered >= 1 for s in fault_subs)     # 3 axes, coordinator
    assert len({s.delivered for s in fault_subs}) == 1, [s.delivered for s in fault_subs]
    assert all(s.from_dds_taken == 0 and s.echoes_dropped + len(s.echoes) == s.delivered for s in fault_subs), \
        [(s.delivered, s.echoes_dropped, len(s.echoes), s.from_dds_taken) for s in fault_subs]
    assert all(s.echoes_dropped >= 1 for s in fault_subs)      # the DDS copies did arrive, and were dropped
    assert_same_as_engine(tmp_path, SCENARIO, duration)
    # per sample: the state, 3 commands, the setpoint, the estimates (status: nobody listens)
    assert counts['local_messages'] >= 6 * n - 10 and counts['dds_messages'] == 0, counts
    assert counts['dropped'] == {}

    out2 = tmp_path / 'with_probe'
    out2.mkdir()
    params2 = write_params(out2, SCENARIO, duration)
    probe_context = Context()
    rclpy.init(context=probe_context, domain_id=ros_domain)
    stamps: list[int] = []
    probe = rclpy.create_node('probe', context=probe_context)
    probe.create_subscription(JointState, topics.DRIVE_STATE,
                              lambda m: stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                              topics.CONTROL_QOS)
    probe_executor = SingleThreadedExecutor(context=probe_context)
    probe_executor.add_node(probe)
    graph = InProcessGraph(params2, ['axis1', 'axis2', 'axis3'], ros_domain, intra_process=True,
                           extra_args=['-p', 'sim:extra_state_subscribers:=1'])
    try:
        deadline = time.monotonic() + 100
        while not graph.finished:
            assert time.monotonic() < deadline, f'graph with probe did not finish (sample {graph.sim.sample})'
            graph.step(timeout_s=0.01)
            probe_executor.spin_once(timeout_sec=0.0)
        end = time.monotonic() + 10
        while len(stamps) < n and time.monotonic() < end:
            probe_executor.spin_once(timeout_sec=0.05)
        counts = graph.bus.counts()
    finally:
        graph.close()
        probe_executor.shutdown()
        probe.destroy_node()
        rclpy.shutdown(context=probe_context)
    assert stamps == [k * 1_000_000 for k in range(n)]
    assert counts['dds_messages'] >= n, counts       # every drive state went through DDS
    assert counts['local_messages'] >= 5 * n - 10, counts   # commands, setpoints, estimates stayed local
    assert_same_as_engine(out2, SCENARIO, duration)


@pytest.mark.timeout(60)
def test_axis_node_parameters_are_validated_and_rejections_change_nothing(tmp_path, ros_domain):
    params = write_params(tmp_path, SCENARIO, 1.0)
    context = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=context, domain_id=ros_domain)
    try:
        node = AxisNode('axis2', context=context)
        assert node.get_parameter('nominal_mass_kg').value == pytest.approx(5.2)
        law_before = node.controller.law
        gains_before = law_before.parameters.copy()
        results = node.set_parameters([Parameter('smc.damping', value=50.0)])       # range [0.1, 10]
        assert not results[0].successful
        results += node.set_parameters([Parameter('nominal_mass_kg', value=9.0)])    # read-only
        assert not results[1].successful
        results += node.set_parameters([Parameter('smc.natural_frequency_radps', value=float('nan'))])
        assert not results[2].successful
        # In range, but w T_s = 10: the discrete loop is unstable at 1 ms (issue 27)
        results += node.set_parameters([Parameter('smc.natural_frequency_radps', value=1e4)])
        assert not results[3].successful and 'smc.natural_frequency_radps = 10000.0: refused' in results[3].reason \
            and 'the loop does not settle at T_s = 1 ms' in results[3].reason, results[3].reason
        print('rejection reasons:', [r.reason for r in results])
        assert node.controller.law is law_before and np.array_equal(law_before.parameters, gains_before)
        assert node.get_parameter('smc.damping').value == 1.0
        assert node.get_parameter('nominal_mass_kg').value == pytest.approx(5.2)
        ok = node.set_parameters([Parameter('smc.natural_frequency_radps', value=90.0)])
        assert ok[0].successful
        assert node.controller.law is law_before            # retuned in place: its integral state is kept
        assert node.controller.law.omega[0] == 90.0 and not np.array_equal(law_before.parameters, gains_before)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        context.destroy()     # its participant (nodes named like a graph's) leaves the domain now


@pytest.mark.timeout(120)
def test_a_forged_fault_report_is_cleared_by_the_documented_resets(tmp_path, ros_domain):
    """Issue 27: a forged ERROR on /pmlsm/faults latched a hold that no documented reset
    cleared (the sim republished nothing when it had nothing latched), and a report of a
    source that is no node of the graph would never be answered. Delivered as DDS would
    deliver it to a node process (straight to the coordinator's callback): a forged report
    of 'ghost' is refused, as is an axis's report about another axis; a forged ERROR of the
    sim's and of the identifier's are replaced
    by their own reports when their resets are called, and then the coordinator's reset ends
    the hold."""
    from std_srvs.srv import Trigger

    from pmlsm_msgs_py.contract.views import ERROR, AxisFault, FaultReport
    params = write_params(tmp_path, SCENARIO, 1.0)
    graph = InProcessGraph(params, ['axis1', 'axis2', 'axis3'], ros_domain, intra_process=True)
    try:
        coordinator, run_id = graph.coordinator, graph.sim.run_id
        axes = ['axis1', 'axis2', 'axis3']

        def forged(source: str, axis: str = 'axis2'):
            named = axes if axis in axes else [*axes, axis]
            return FaultReport(0, source, [AxisFault(a, ERROR, 'watchdog', 0, 'forged') if a == axis else AxisFault(a)
                                           for a in named], run_id).to_msg()
        before = coordinator.rejected
        coordinator.on_faults(forged('ghost'))
        coordinator.on_faults(forged('sim', axis='axis9'))
        # an axis node reports on its own axis only: axis1's report about axis2 (which
        # axis1's reset would never answer) is refused, as is one naming both
        coordinator.on_faults(FaultReport(0, 'axis1', [AxisFault('axis2', ERROR, 'watchdog', 0, 'forged')],
                                          run_id).to_msg())
        coordinator.on_faults(FaultReport(0, 'axis1', [AxisFault('axis1'), AxisFault('axis2', ERROR, 'watchdog', 0,
                                                                                      'forged')], run_id).to_msg())
        assert coordinator.rejected == before + 4 and coordinator.rejected_detail['names'] >= 4
        assert coordinator.active_errors() == []
        coordinator.on_faults(forged('sim'))
        coordinator.on_faults(forged('identifier', axis='axis1'))
        assert coordinator.active_errors() == ['identifier/axis1: watchdog', 'sim/axis2: watchdog']
        refused = coordinator.on_reset_faults(Trigger.Request(), Trigger.Response())
        assert not refused.success and 'faults still latched' in refused.message
        for node in (graph.sim, graph.identifier):
            assert node.on_reset_faults(Trigger.Request(), Trigger.Response()).success
        graph.bus.drain(1.0)                            # their reports reach the coordinator
        assert coordinator.active_errors() == []
        assert coordinator.on_reset_faults(Trigger.Request(), Trigger.Response()).success
    finally:
        graph.close()


@pytest.mark.timeout(180)
def test_a_forged_ok_in_the_drives_name_is_replaced_by_their_own_report_within_a_tenth_of_a_second(tmp_path,
                                                                                                   ros_domain):
    """Issue 27: a forged OK of the sim's, while axis2's drive fault was latched, cleared it in
    the coordinator's table (a node process cannot tell writers apart), so a reset released
    the hold. The sim reports a latched fault again every LATCHED_REPORT_SAMPLES: the forged
    OK lasts at most that long, and the coordinator refuses the reset again after it."""
    from std_srvs.srv import Trigger

    from pmlsm_msgs_py.contract.views import AxisFault, FaultReport
    from pmlsm_sim.drive_side.node import LATCHED_REPORT_SAMPLES
    axes = ['axis1', 'axis2', 'axis3']
    graph = InProcessGraph(write_params(tmp_path, SCENARIO, 1.0), axes, ros_domain, intra_process=True)
    try:
        coordinator, sim = graph.coordinator, graph.sim
        deadline = time.monotonic() + 120
        graph.run_to(200, deadline)
        sim.latch(np.array([False, True, False]), 'watchdog', {1: 'forced by the test'})
        graph.run_to(210, deadline)
        assert coordinator.active_errors() == ['sim/axis2: watchdog']
        k = coordinator.last_sample
        coordinator.on_faults(FaultReport(k * sim.period_ns, 'sim', [AxisFault(a) for a in axes],
                                          sim.run_id).to_msg())      # as DDS hands it to a node process
        assert coordinator.active_errors() == []
        graph.run_to(k + LATCHED_REPORT_SAMPLES + 2, deadline)
        assert coordinator.active_errors() == ['sim/axis2: watchdog']
        refused = coordinator.on_reset_faults(Trigger.Request(), Trigger.Response())
        assert not refused.success and 'faults still latched' in refused.message
    finally:
        graph.close()


@pytest.mark.timeout(180)
def test_a_hold_released_during_a_move_rejoins_without_overshoot(tmp_path, ros_domain):
    """A CI run of 2026-12-23: every axis held at +30 mm across two steps of a 1 Hz square wave
    and released 21 ms after the second, while the planned move stood at -14 mm and came at
    1.8 m/s; the axes were sent to that move and axis1 overshot to 38.1 mm. Here (lockstep, in
    process, the paper's controller) a forged ERROR of the sim's holds every axis at sample
    300 and the resets release it between samples 1010 and 1040 (the move of the step at
    1000 takes 63 ms): the reference rejoins from the held position, and no axis passes
    +-30 mm by more than the 30 um of an ordinary step."""
    from std_srvs.srv import Trigger

    from pmlsm_msgs_py.contract.views import ERROR, AxisFault, FaultReport
    sc = load_scenario(SCENARIO, {'duration_s': 1.5, 'reference': {'kind': 'square', 'amplitude_m': 0.03,
                                                                   'frequency_hz': 1.0}})
    params = tmp_path / 'params.yaml'
    params.write_text(dump_yaml(node_parameters(sc, tmp_path, 'lockstep')))
    axes = ['axis1', 'axis2', 'axis3']
    graph = InProcessGraph(params, axes, ros_domain, intra_process=True)
    try:
        coordinator, run_id = graph.coordinator, graph.sim.run_id
        deadline = time.monotonic() + 120

        def run_to(k: int) -> None:
            graph.run_to(k, deadline)
        run_to(300)
        coordinator.on_faults(FaultReport(0, 'sim', [AxisFault(a, ERROR, 'watchdog', 0, 'forged') if a == 'axis2'
                                                     else AxisFault(a) for a in axes], run_id).to_msg())
        run_to(1010)
        assert graph.sim.on_reset_faults(Trigger.Request(), Trigger.Response()).success
        while coordinator.active_errors():              # until its report reaches the coordinator
            assert time.monotonic() < deadline, coordinator.active_errors()
            graph.bus.drain(0.0)
        released = coordinator.on_reset_faults(Trigger.Request(), Trigger.Response())
        assert released.success, released.message
        hold = coordinator.holds[-1]
        assert 300 <= hold['sample'] <= 310 and 1010 <= hold['released_at_sample'] <= 1040, hold
        assert hold['rejoined_by_move'] and all(abs(p - 0.03) < 1e-4 for p in hold['positions_m']), hold
        graph.spin_until_finished(120.0)
    finally:
        graph.close()
    position = np.load(tmp_path / 'sim_trace.npz')['true_position']
    print(f"held {hold['sample']}-{hold['released_at_sample']}: peak |x| {np.abs(position).max() * 1e3:.4f} mm "
          f"(after the release {np.abs(position[hold['released_at_sample']:]).max() * 1e3:.4f} mm)")
    assert np.abs(position).max() < 0.03003
    assert np.abs(position[1100:] - 0.03).max() < 1e-4        # at rest on the target, where it was held


def test_an_axis_its_drive_stopped_off_the_others_is_held_where_it_stops_and_rejoins_by_a_move(tmp_path,
                                                                                              ros_domain):
    """A fault case beside two CPU hogs (2026-12-24): axis2's drive stopped it 230 mm off the
    others (its watchdog); the hold kept the setpoint it had when the hold began, and the
    release sent the axis back to the others by a step, at full thrust, until its drive
    tripped on overspeed. Here (lockstep, in process) axis2's drive is faulted in the middle
    of the 60 mm move at 0.5 s and stops it short of the others; after the drive's reset and
    the release the axis comes back at most at the rejoin speed, and nothing faults again."""
    from std_srvs.srv import Trigger

    from pmlsm_coordinator.profile import REJOIN_SPEED_MPS
    sc = load_scenario(SCENARIO, {'duration_s': 1.5, 'reference': {'kind': 'square', 'amplitude_m': 0.03,
                                                                   'frequency_hz': 1.0}})
    params = tmp_path / 'params.yaml'
    params.write_text(dump_yaml(node_parameters(sc, tmp_path, 'lockstep')))
    graph = InProcessGraph(params, ['axis1', 'axis2', 'axis3'], ros_domain, intra_process=True)
    try:
        coordinator, sim = graph.coordinator, graph.sim
        deadline = time.monotonic() + 120

        def run_to(k: int) -> None:
            graph.run_to(k, deadline)
        run_to(515)
        sim.latch(np.array([False, True, False]), 'watchdog', {1: 'forced by the test'})
        run_to(700)
        assert sim.on_reset_faults(Trigger.Request(), Trigger.Response()).success
        while coordinator.active_errors():
            assert time.monotonic() < deadline, coordinator.active_errors()
            graph.bus.drain(0.0)
        run_to(760)
        released = coordinator.on_reset_faults(Trigger.Request(), Trigger.Response())
        assert released.success, released.message
        hold = coordinator.holds[-1]
        graph.spin_until_finished(120.0)
    finally:
        graph.close()
    trace = np.load(tmp_path / 'sim_trace.npz')
    x = trace['true_position']
    off = x[:, 1] - 0.5 * (x[:, 0] + x[:, 2])           # axis2 against the others, m
    reset, release = 700, hold['released_at_sample']
    rate = np.abs(np.diff(off)) / sc.sample_time_s
    print(f"hold {hold}: axis2 {off[release] * 1e3:.2f} mm off at the release; |d off/dt| max "
          f"{rate[reset:release].max():.3f} m/s between the reset and the release, {rate[release:].max():.3f} m/s "
          f"after it; faults {[e['code'] for e in sim.fault_log.events]}")
    assert [e['code'] for e in sim.fault_log.events] == ['watchdog']           # nothing faulted again
    assert abs(off[release]) > 0.005, 'the test needs axis2 stopped off the others'
    assert abs(hold['rejoin_offsets_m'][1]) == pytest.approx(abs(off[release]), abs=2e-3)
    # the reset did not send it back to where the hold began (that step was 0.32 m/s here;
    # what is left is the position law's restart, 0.08 m/s for a few samples)
    assert rate[reset:release].max() < 0.15
    assert rate[release:].max() < REJOIN_SPEED_MPS * 1.5     # back at the rejoin speed, not by a step
    assert np.abs(x[-100:] - 0.03).max() < 2e-4  # at rest on the target at the end


@pytest.mark.timeout(120)
def test_pmlsm_reset_clears_every_latched_fault_and_ends_the_hold(tmp_path, ros_domain):
    """Issue 26, item 4: one command resets a held graph. A forged ERROR of the sim's (axis2)
    and of the identifier's (axis1) hold every axis; ``pmlsm reset``, a process of its own
    on the graph's domain, calls the sim's, every axis's and the identifier's resets (their
    reports replace the forged ones) and then the coordinator's, which releases the hold."""
    from pmlsm_msgs_py.contract.views import ERROR, AxisFault, FaultReport
    params = write_params(tmp_path, SCENARIO, 0.5)
    graph = InProcessGraph(params, ['axis1', 'axis2', 'axis3'], ros_domain, intra_process=True)
    child = None
    try:
        coordinator, run_id, axes = graph.coordinator, graph.sim.run_id, ['axis1', 'axis2', 'axis3']
        for source, axis in (('sim', 'axis2'), ('identifier', 'axis1')):
            coordinator.on_faults(FaultReport(0, source, [AxisFault(a, ERROR, 'watchdog', 0, 'forged') if a == axis
                                                          else AxisFault(a) for a in axes], run_id).to_msg())
        graph.spin_until_finished(60.0)
        assert coordinator.hold is not None and 'released_at_sample' not in coordinator.holds[-1]
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(ros_domain))
        child = subprocess.Popen([sys.executable, '-m', 'pmlsm_sim.commands.entry', 'reset'], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while child.poll() is None:
            assert time.monotonic() < deadline, 'pmlsm reset did not end within 60 s'
            graph.step(0.01)
        out, err = child.communicate(timeout=10)
        assert child.returncode == 0, out + err
        lines = out.strip().splitlines()
        assert [line.split(':', 1)[0] for line in lines[:-1]] == [
            topics.SIM_RESET_FAULTS, *(topics.axis_reset_faults_service(a) for a in axes),
            topics.IDENTIFIER_RESET_FAULTS, topics.COORDINATOR_RESET_FAULTS]
        assert all(': ok' in line for line in lines[:-1]) and 'hold released' in lines[-2]
        assert lines[-1] == 'pmlsm reset: all 6 resets succeeded'
        assert coordinator.hold is None and 'released_at_sample' in coordinator.holds[-1]
        assert coordinator.active_errors() == []
    finally:
        if child is not None and child.poll() is None:
            child.kill()
            child.wait()
        graph.close()


@pytest.mark.timeout(60)
def test_pmlsm_reset_without_a_graph_says_so_and_fails(ros_domain):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(ros_domain))
    done = subprocess.run([sys.executable, '-m', 'pmlsm_sim.commands.entry', 'reset', '--wait-s', '0.5'], env=env,
                          capture_output=True, text=True, timeout=50)
    assert done.returncode == 1
    assert done.stdout.strip() == (f'pmlsm reset: no graph on ROS_DOMAIN_ID={ros_domain}: no '
                                   f'{topics.COORDINATOR_RESET_FAULTS} within 0.5 s')


@pytest.mark.timeout(60)
def test_coordinator_coupling_gains_set_live_reach_the_kernel(tmp_path, ros_domain):
    """coupling.kp / ki / kd set on a running coordinator change what its kernel reads (they
    changed only the config, which the kernel never reads, from 5e39eed to 2026-12-21); a
    refused value changes nothing."""
    from pmlsm_coordinator import kernels
    params = write_params(tmp_path, SCENARIO, 1.0)
    context = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=context, domain_id=ros_domain)
    try:
        node = CoordinatorNode(context=context)
        settings = node.coordinator.settings
        before = settings.copy()
        refused = node.set_parameters([Parameter('coupling.kp', value=-1.0)])
        assert not refused[0].successful and 'kp' in refused[0].reason
        np.testing.assert_array_equal(settings, before)
        for name, index, value in (('coupling.kp', kernels.KP, 0.9), ('coupling.ki', kernels.KI, 7.5),
                                   ('coupling.kd', kernels.KD, 0.02)):
            assert node.set_parameters([Parameter(name, value=value)])[0].successful
            assert node.coordinator.settings is settings and settings[index] == value
        assert node.coordinator.config.coupling.kp == 0.9
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        context.destroy()     # its participant (nodes named like a graph's) leaves the domain now


@pytest.mark.timeout(60)
def test_no_node_takes_a_change_of_use_sim_time_while_it_runs(tmp_path, ros_domain):
    """`ros2 param set /sim use_sim_time true` during a real-time run froze the drives: every
    node now refuses a change of its clock source with a reason (the same value is fine)."""
    params = write_params(tmp_path, SCENARIO, 1.0, mode='realtime')
    context = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=context, domain_id=ros_domain)
    try:
        nodes = [SimNode(context=context), IdentifierNode(context=context), CoordinatorNode(context=context),
                 AxisNode('axis1', context=context)]
        for node in nodes:
            result = node.set_parameters([Parameter('use_sim_time', value=True)])[0]
            assert not result.successful and result.reason.startswith('use_sim_time: fixed'), node.get_name()
            assert node.get_parameter('use_sim_time').value is False
            assert node.set_parameters([Parameter('use_sim_time', value=False)])[0].successful
        for node in nodes:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        context.destroy()     # its participant (nodes named like a graph's) leaves the domain now


def launch(args: list[str], out: Path, domain: int, timeout: float = 150.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.run([PMLSM, 'launch', *args, '--out', str(out), '--domain-id', str(domain)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def comparable(metrics: dict) -> list[dict]:
    return [{k: v for k, v in axis.items()} for axis in metrics['axes']]


@pytest.mark.timeout(240)
@pytest.mark.parametrize('composed', [False, True], ids=['process-per-node', 'composed'])
def test_launcher_runs_the_graph_and_matches_the_engine(tmp_path, ros_domain, reap, composed):
    duration = 1.0
    result = launch([SCENARIO, '--duration', str(duration)] + (['--composed'] if composed else []),
                    tmp_path, ros_domain)
    assert result.returncode == 0, result.stderr + result.stdout
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert metrics['engine'] == ('ros-composed' if composed else 'ros')
    engine = engine_trace(SCENARIO, duration).metrics
    assert comparable(metrics) == comparable(engine)
    assert_same_as_engine(tmp_path, SCENARIO, duration)
    logs = sorted(p.name for p in (tmp_path / 'logs').iterdir())
    print('launcher', 'composed' if composed else 'processes', 'real-time factor', metrics['realtime_factor'],
          'logs', logs)
    assert (tmp_path / 'tracking.png').stat().st_size > 10_000
    assert not leftovers(tmp_path)


@pytest.mark.timeout(240)
def test_outside_readers_joining_a_composed_lockstep_run_change_nothing(tmp_path, ros_domain, reap):
    """Readers in other processes that come and go while a composed lockstep run moves (a
    `pmlsm topic echo --once` of the drive state, then one of the estimates) cost the graph
    no message: the run stays bit-identical to the engine and nobody refuses a state. (Before
    the composed profile, such a reader switched the topic from in-process to DDS, and the
    identifier refused 3597 states as future and was lost.)"""
    from pmlsm_sim.commands.procs import wait_for_motion
    duration = 40.0                     # long enough for two readers to start while it moves
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(ros_domain))
    graph = subprocess.Popen([PMLSM, 'launch', SCENARIO, '--composed', '--duration', str(duration),
                              '--out', str(tmp_path), '--domain-id', str(ros_domain)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                             start_new_session=True)
    echoes = []
    try:
        wait_for_motion(tmp_path, 120, alive=lambda: graph.poll() is None)
        echoes = [subprocess.Popen([PMLSM, 'topic', 'echo', topic, '--once', '--timeout', '30'],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
                  for topic in (topics.DRIVE_STATE, topics.ESTIMATES)]
        answers = [e.communicate(timeout=60) for e in echoes]
        out, err = graph.communicate(timeout=180)
    finally:
        for p in [graph, *echoes]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL) if p is graph else p.kill()
                p.wait()
    assert all(e.returncode == 0 and 'stamp' in a[0] for e, a in zip(echoes, answers)), answers
    assert graph.returncode == 0, err[-3000:]
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert metrics['status'] == 'ok', metrics.get('status_reasons')
    assert not any(metrics['rejected'].values()), metrics['rejected_detail']
    assert_same_as_engine(tmp_path, SCENARIO, duration)


def _start_long_launch(out: Path, domain: int) -> subprocess.Popen:
    """``pmlsm launch`` of a 60 s run in its own process group (the test stops it early)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.Popen([PMLSM, 'launch', SCENARIO, '--duration', '60', '--out', str(out),
                             '--domain-id', str(domain)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)


@pytest.mark.timeout(120)
def test_launcher_names_a_node_that_dies_and_stops_the_graph(tmp_path, ros_domain, reap):
    proc = _start_long_launch(tmp_path, ros_domain)
    try:
        wait_for_motion(tmp_path, 60)
        os.kill(node_pid(tmp_path, 'axis2', 10), signal.SIGKILL)
        _, err = proc.communicate(timeout=30)
        print('launcher said:', err.strip().splitlines()[-1])
        assert proc.returncode == 1
        assert "'axis2'" in err
        assert not leftovers(tmp_path)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.timeout(120)
def test_ctrl_c_stops_every_node_and_exits_zero(tmp_path, ros_domain, reap):
    proc = _start_long_launch(tmp_path, ros_domain)
    try:
        wait_for_motion(tmp_path, 60)
        start = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        proc.communicate(timeout=30)
        elapsed = time.monotonic() - start
        print(f'stopped in {elapsed:.2f} s')
        assert proc.returncode == 0
        assert elapsed < 10.0
        assert not leftovers(tmp_path)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.timeout(180)
def test_realtime_mode_reports_deadlines_and_latency(tmp_path, ros_domain, reap):
    nodes = ['sim', 'axis1', 'axis2', 'axis3', 'identifier', 'coordinator']
    profile = tmp_path / 'profile.yaml'
    # The drives keep the wall clock: on a loaded machine more than 5 samples can pass without
    # a command, so this test (about the figures, not the watchdog) gives them 100.
    params = {n: {'ros__parameters': {'profile_callbacks': True}} for n in nodes}
    params['sim']['ros__parameters'].update(watchdog_samples=100, hold_samples=100)
    # Nor the following-error supervision: in a quiet fresh clone of 2026-12-25 the host took
    # 680 ms of the control CPU in this 2 s run (cpu_steal_ms), 40 % of the slots passed, and
    # axis3's |e| reached 8.7 mm during a stall: a following_error fault held the run.
    for axis in nodes[1:4]:
        params[axis]['ros__parameters']['following_error'] = {'enabled': False}
    profile.write_text(dump_yaml(params))
    result = launch([SCENARIO, '--duration', '2', '--mode', 'realtime', '--composed', '--params-file', str(profile)],
                    tmp_path, ros_domain)
    # About the figures, not the run's health: on a loaded machine an axis may go on uncoupled
    # for a while (degraded, exit 3); every axis must still reach its target (below).
    assert result.returncode in (EXIT_STATUS['ok'], EXIT_STATUS['degraded']), result.stderr + result.stdout
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    rt = metrics['realtime']
    print('realtime:', rt)
    assert rt['ticks'] == 2000
    assert 0 <= rt['deadline_misses'] <= rt['ticks']
    assert rt['latency_us']['p50'] > 0 and rt['latency_us']['max'] >= rt['latency_us']['p99']
    # The control period: the sim's tick-to-tick wall time and its deviation from 1 ms.
    assert 0 < rt['period_us']['min'] <= rt['period_us']['p50'] <= rt['period_us']['p99'] <= rt['period_us']['max']
    assert 0 <= rt['period_jitter_us']['p50'] <= rt['period_jitter_us']['p99'] <= rt['period_jitter_us']['max']
    # profile_callbacks: every node's summary has the per-callback figures of its 1 kHz callbacks.
    cost = {n: json.loads((tmp_path / f'{n}_summary.json').read_text())['callback_us'] for n in nodes}
    print('callback_us:', cost)
    # The drives keep the wall clock: a late timer tick steps every sample whose slot passed
    # (each such period a missed deadline), so ticks + overrun periods = samples.
    assert rt['timer_ticks'] + rt['overrun_periods'] == 2000 and rt['deadline_misses'] >= rt['overrun_periods']
    assert 0.9 < rt['realtime_factor'] <= 1.01
    assert cost['sim']['on_realtime_tick']['calls'] == rt['timer_ticks'] - 1     # the last tick writes the summary
    assert cost['sim']['on_command']['calls'] > 0
    for n in nodes[1:]:
        assert cost[n]['on_state']['calls'] > 0 and cost[n]['on_state']['p99'] >= cost[n]['on_state']['p50'] > 0
    # Whatever the misses, a held command is still a valid one: every axis reached the target.
    for axis in metrics['axes']:
        assert axis['settling_ms'] is not None, axis


@pytest.mark.timeout(180)
@pytest.mark.parametrize('code, scenario_text', [
    # A load no drive can hold (1e5 N on axis2), with the drives' limits out of its way.
    ('overcurrent', 'name: trip\nduration_s: 0.4\nloads: {axis2: [{kind: step, time_s: 0.1, force_N: 1e5}]}\n'
                    'drive_limits: {position_min_m: -1000, position_max_m: 1000, max_velocity_mps: 200}\n'),
    # Drives that allow 1 m/s, where the paper's first move needs about 2 (issue 27: the
    # drive keeps its own limits whatever reaches it).
    ('overspeed', 'name: slow-drives\nduration_s: 0.4\ndrive_limits: {max_velocity_mps: 1.0}\n'),
], ids=['overcurrent', 'overspeed'])
def test_a_drive_trip_is_a_named_fault_in_the_graph_at_the_engine_sample(tmp_path, ros_domain, reap, code,
                                                                          scenario_text):
    """The sim latches a drive trip (overcurrent; a drive limit) at the same sample as the
    engine, reports it, and the launcher names it (no NaN, no hang)."""
    scenario = tmp_path / 'trip.yaml'
    scenario.write_text(scenario_text)
    result = launch([str(scenario), '--composed'], tmp_path / 'run', ros_domain)
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    # The run did not do what was asked: held to the end, exit 4, and it says why.
    assert result.returncode == EXIT_STATUS['held'] and metrics['status'] == 'held', result.stderr + result.stdout
    assert 'the run is held: every axis held from sample' in result.stderr
    assert any(re.search(rf'sim: axis\d {code} at sample', r) for r in metrics['status_reasons']), \
        metrics['status_reasons']
    engine = Engine(load_scenario(str(scenario))).run()
    expected = [(f['axis'], f['code'], f['sample']) for f in engine.extra['faults'] if f['source'] == 'drive']
    graph = [(f['axis'], f['code'], f['sample']) for f in metrics['faults'] if f['source'] == 'sim']
    assert expected and graph == expected and {c for _, c, _ in graph} == {code}, (graph, expected)
    assert re.search(rf'sim: axis\d {code} at sample \d+', result.stdout), result.stdout
    # ... and every other node takes the report (its code is part of the contract): the
    # coordinator holds every axis for it, nobody refuses it.
    assert any(re.search(rf'sim/axis\d: {code}', ' '.join(h['because'])) for h in metrics['holds']), metrics['holds']
    assert not any((d or {}).get('value') for d in metrics['rejected_detail'].values()), metrics['rejected_detail']


@pytest.mark.timeout(150)
def test_sigint_while_a_service_call_is_handled_exits_zero_with_the_axes_at_rest(tmp_path, ros_domain, reap):
    """What ``ros2 launch``'s Ctrl-C does: SIGINT reaches the nodes while one of them is
    inside a service callback. rclpy's own handler raised KeyboardInterrupt there, inside a
    call from C++, and axis_node aborted (std::terminate, exit -6); the nodes now only note
    the signal and stop in order. A client hammers axis1's parameter service the whole time."""
    from rcl_interfaces.srv import GetParameters
    params = tmp_path / 'watchdog.yaml'
    params.write_text(dump_yaml({'sim': {'ros__parameters': {'watchdog_samples': 100, 'hold_samples': 100}}}))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([PMLSM, 'launch', SCENARIO, '--mode', 'realtime', '--duration', '60', '--out',
                             str(tmp_path), '--domain-id', str(ros_domain), '--params-file', str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node('hammer', context=context, enable_rosout=False, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        wait_for_motion(tmp_path, 60)
        client = node.create_client(GetParameters, '/axis1/get_parameters')
        assert client.wait_for_service(timeout_sec=20.0)
        answered = 0
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:        # calls in flight, back to back
            future = client.call_async(GetParameters.Request(names=['smc.damping']))
            executor.spin_until_future_complete(future, timeout_sec=2.0)
            answered += future.done()
        for _ in range(20):                      # more in flight while the SIGINT lands
            client.call_async(GetParameters.Request(names=['smc.damping']))
        # The terminal's SIGINT reaches every process of the group, and ros2 launch sends its
        # own right after: two SIGINTs, 20 ms apart, to every node.
        pids = [node_pid(tmp_path, n) for n in ('sim', 'axis1', 'axis2', 'axis3', 'identifier', 'coordinator')]
        for _ in range(2):
            for pid in pids:
                os.killpg(pid, signal.SIGINT)
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGINT)
        proc.communicate(timeout=60)
        print(f'{answered} calls answered before the SIGINT; launcher exit {proc.returncode}')
        codes = json.loads((tmp_path / 'launch.json').read_text())['exit_codes']
        assert answered > 10 and codes and all(c == 0 for c in codes.values()), codes
        stop = json.loads((tmp_path / 'sim_summary.json').read_text())['shutdown_stop']
        assert stop['all_at_rest'], stop
        assert not leftovers(tmp_path)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.timeout(180)
def test_composed_record_is_in_process_and_holds_exactly_what_was_published(tmp_path, ros_domain, reap):
    """``--composed --record``: no recorder process (no topic leaves the in-process path), the
    bag's counts equal what every node counted as published, rosbags decodes every message,
    and ``pmlsm report`` gives the live run's figures back."""
    from rosbags.highlevel import AnyReader
    result = launch([SCENARIO, '--composed', '--record', '--duration', '1'], tmp_path / 'run', ros_domain)
    assert result.returncode == 0, result.stderr + result.stdout
    assert not (tmp_path / 'run' / 'logs' / 'recorder.log').exists()
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    recording = metrics['recording']
    print('recording:', recording)
    assert recording['in_process'] and recording['complete']
    topics_ = recording['topics']
    assert (topics_['/pmlsm/drive/state']['recorded'] == 1000
            and topics_['/pmlsm/coordinator/setpoint']['recorded'] == 1001)
    assert all(topics_[f'/pmlsm/{a}/current_command']['recorded'] == 1000 for a in ('axis1', 'axis2', 'axis3'))
    with AnyReader([tmp_path / 'run' / 'bag']) as reader:
        decoded = sum(1 for c, _, raw in reader.messages() if reader.deserialize(raw, c.msgtype) is not None)
    assert decoded == sum(v['recorded'] for v in topics_.values())
    done = subprocess.run([PMLSM, 'report', str(tmp_path / 'run' / 'bag'), '--out', str(tmp_path / 'report')],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    replayed = json.loads((tmp_path / 'report' / 'metrics.json').read_text())
    assert comparable(replayed) == comparable(metrics)


@pytest.mark.timeout(180)
def test_a_killed_composed_graph_leaves_a_complete_bag_up_to_its_last_quarter_second(tmp_path, ros_domain, reap):
    """SIGKILL of the composed process in a recorded real-time run: its bag writer (a process
    of its own) sees the pipe end and finishes the bag, so it opens without ``pmlsm recover``.
    It holds the run up to 4-7 ms before the kill on a quiet machine; on a loaded one the
    graph's process falls behind its sender (321 ms once in a fresh-clone run), so the bound
    asserted here is 1 s."""
    from rosbags.highlevel import AnyReader
    params = tmp_path / 'watchdog.yaml'
    params.write_text(dump_yaml({'sim': {'ros__parameters': {'watchdog_samples': 100, 'hold_samples': 100}}}))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    run = tmp_path / 'run'
    proc = subprocess.Popen([PMLSM, 'launch', SCENARIO, '--composed', '--record', '--mode', 'realtime', '--duration',
                             '60', '--out', str(run), '--domain-id', str(ros_domain), '--params-file', str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        wait_for_motion(run, 60)
        time.sleep(2.0)
        composed = next(pid for pid in leftovers(run)
                        if any(arg.endswith(b'/composed')
                               for arg in Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')))
        killed_ns = time.time_ns()
        os.kill(composed, signal.SIGKILL)
        proc.communicate(timeout=60)
        assert (run / 'bag' / 'metadata.yaml').is_file()
        with AnyReader([run / 'bag']) as reader:
            newest = max(t for _, t, _ in reader.messages())
        lost_s = (killed_ns - newest) * 1e-9
        print(f'newest message {lost_s * 1e3:.1f} ms before the SIGKILL')
        assert -0.01 < lost_s < 1.0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


# -- every live parameter takes effect (issue 28, item 1) ---------------------------------------

def _live_fields() -> list[tuple[str, str, str, object]]:
    """(scenario controller, node, parameter, new value) for every field declared live that
    the graph's nodes take as a parameter: the axes' position laws (smc.*, pid.*, each with
    the controller that uses it) and the coordinator's coupling PID. The new value is the
    default x 1.25 (kd, 0 by default: 2 ms), inside every declared range."""
    from pmlsm_axis.pid import PidGains
    from pmlsm_axis.smc import SmcGains
    from pmlsm_coordinator.coupling import CouplingPid
    from pmlsm_msgs_py.core.spec import specs
    out = []
    for controller, node, prefix, cls in (('smc', 'axis2', 'smc', SmcGains), ('pid', 'axis2', 'pid', PidGains),
                                          ('smc', 'coordinator', 'coupling', CouplingPid)):
        for name, (declared, _) in specs(cls).items():
            if declared.live:
                default = getattr(cls(), name)
                out.append((controller, node, f'{prefix}.{name}', default * 1.25 if default else 0.002))
    return out


LIVE_FIELDS = _live_fields()
LIVE_SCENARIO_S = 0.3           # the first move: every gain of the position law and the coupling acts in it


def _run_graph(out: Path, controller: str, domain: int, built: dict | None = None,
               live: tuple[str, str, object] | None = None) -> dict[str, np.ndarray]:
    """One lockstep run in process: ``built`` {node: {parameter: value}} in its parameter file,
    ``live`` (node, parameter, value) set through the node's parameter service once it is
    built and before sample 0. Returns the sim's trace."""
    out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario(SCENARIO, {'duration_s': LIVE_SCENARIO_S, 'controller': controller})
    params = node_parameters(sc, out, 'lockstep')
    for node, values in (built or {}).items():
        for name, value in values.items():
            group, field = name.split('.')
            params[node]['ros__parameters'][group][field] = value
    path = out / 'params.yaml'
    path.write_text(dump_yaml(params))
    graph = InProcessGraph(path, ['axis1', 'axis2', 'axis3'], domain, intra_process=True)
    try:
        if live is not None:
            node = next(n for n in graph.nodes if n.get_name() == live[0])
            result = node.set_parameters([Parameter(live[1], value=live[2])])[0]
            assert result.successful, result.reason
            assert graph.sim.sample <= 0, 'the change came after the run had started'
        graph.spin_until_finished(60.0)
    finally:
        graph.close()
    trace = np.load(out / 'sim_trace.npz')
    return {'true_position': trace['true_position'], 'iq_ref': trace['iq_ref']}


_DEFAULT_TRACES: dict[str, dict[str, np.ndarray]] = {}     # per controller, run once per session


def _default_trace(controller: str, out: Path, domain: int) -> dict[str, np.ndarray]:
    """The run with every default (what each change must differ from)."""
    if controller not in _DEFAULT_TRACES:
        _DEFAULT_TRACES[controller] = _run_graph(out, controller, domain)
    return _DEFAULT_TRACES[controller]


@pytest.mark.timeout(180)
@pytest.mark.parametrize('controller,node,name,value', LIVE_FIELDS, ids=[f'{n}.{p}' for _, n, p, _ in LIVE_FIELDS])
def test_every_live_parameter_set_through_the_node_acts_as_if_built_with_it(controller, node, name, value, tmp_path,
                                                                             ros_domain):
    """Issue 28: a live field set through the node's parameter service must change what its
    kernel reads (coupling.kp/ki/kd changed only a config the kernel never read, 5e39eed to
    2026-12-21). Each live field of every node, set on a built graph before its first sample,
    gives a run bit-identical to one whose node was built with the value, and different from
    the defaults' run."""
    live = _run_graph(tmp_path / 'live', controller, ros_domain, live=(node, name, value))
    built = _run_graph(tmp_path / 'built', controller, ros_domain, built={node: {name: value}})
    for key in ('true_position', 'iq_ref'):
        bad = np.argwhere(live[key] != built[key])
        assert bad.size == 0, f'{name} set live differs from built with it: {key} first at sample {bad[0]}'
    default = _default_trace(controller, tmp_path / 'default', ros_domain)
    moved = np.abs(live['true_position'] - default['true_position']).max()
    print(f'{node} {name} = {value}: bit-identical to built with it; max |x - x_default| {moved * 1e6:.3f} um')
    assert moved > 0.0, f'{name} = {value} changed nothing in {LIVE_SCENARIO_S} s'


@pytest.mark.timeout(60)
def test_the_live_fields_tested_are_every_writable_parameter_of_the_graph(tmp_path, ros_domain):
    """The parametrised test above covers every parameter a graph node lets change while it
    runs (read_only false in its descriptor, as the viewer's Parameters panel lists them),
    except rclpy's own use_sim_time, which every node refuses to change (the test below)."""
    params = write_params(tmp_path, SCENARIO, 0.1)
    graph = InProcessGraph(params, ['axis1', 'axis2', 'axis3'], ros_domain, intra_process=True)
    try:
        writable = {}
        for node in graph.nodes:
            names = sorted(node._parameters)
            writable[node.get_name()] = {n for n, d in zip(names, node.describe_parameters(names))
                                         if not d.read_only and n != 'use_sim_time'}
    finally:
        graph.close()
    tested = {(node, name) for _, node, name, _ in LIVE_FIELDS}
    for node in ('axis1', 'axis3'):                  # the axes alike: axis2 stands for them
        assert writable[node] == writable['axis2'], (node, writable[node] ^ writable['axis2'])
    assert {(n, p) for n in ('axis2', 'coordinator') for p in writable[n]} == tested
    assert not writable['sim'] and not writable['identifier'] and not writable['axis1'] - writable['axis2']


@pytest.mark.timeout(180)
def test_a_lockstep_axis_left_behind_by_the_sim_rejoins_once_its_drive_stopped(tmp_path, ros_domain):
    """An axis that fell more than one sample behind the sim used to refuse every later state
    as future to the end of the run (coordinator_killed beside two CPU hogs, 2026-12-25:
    axis2 refused 1196). Here the in-process bus loses states 100-110 on their way to axis2:
    the sim times axis2 out at sample 100 (its drive quick-stops) and goes on without it;
    the states after that mark axis2's drive stopped, and axis2 answers from the first that
    reaches it (111) on: every later sample is answered or skipped by a rejoin. The other
    axes and the sim's count of its samples are untouched."""
    sc = load_scenario(SCENARIO, {'duration_s': 0.5, 'supervision': {'lockstep_timeout_s': 2.5}})
    params = tmp_path / 'params.yaml'
    params.write_text(dump_yaml(node_parameters(sc, tmp_path, 'lockstep')))
    graph = InProcessGraph(params, ['axis1', 'axis2', 'axis3'], ros_domain, intra_process=True)
    axis2 = graph.axes[1]
    lost: list[int] = []
    try:
        for sub in graph.bus.subscriptions(topics.DRIVE_STATE):
            if getattr(sub.callback, '__self__', None) is axis2:
                def losing(msg, callback=sub.callback):
                    stamp = getattr(msg, 'stamp_ns', None)
                    if stamp is None:
                        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    if 100 <= stamp // 1_000_000 <= 110:
                        lost.append(stamp // 1_000_000)
                        return
                    callback(msg)
                sub.callback = losing
        graph.spin_until_finished(60.0)
        assert lost == list(range(100, 111))
        assert [(e['axis'], e['code'], e['sample']) for e in graph.sim.fault_log.events] == [
            ('axis2', 'lockstep_timeout', 100)]
        # Every sample axis2 did not answer was skipped by a rejoin: the first at 111 (11
        # skipped); a coupled axis2 may wait for a setpoint the coordinator sent while axis2
        # was behind (refused as future then) and rejoin again a sample or two on.
        skips = axis2.stopped_skips
        print(f'axis2: {skips}, answered {axis2.answered}, refused {dict(axis2.rejected_detail)}')
        assert skips['rejoins'] >= 1 and 11 <= skips['samples'] <= 30, skips
        assert axis2.answered == 500 - skips['samples']
        assert all(a.answered == 500 for a in graph.axes if a is not axis2)
        assert graph.sim.sample == 500
    finally:
        graph.close()


def test_a_lost_drive_state_is_skipped_by_every_lockstep_receiver(tmp_path, ros_domain):
    """Issue 26: a lockstep receiver that lost one drive state used to refuse every later one
    as future (SequentialInbox(0)): the identifier was lost for the rest of a run beside
    ``pmlsm topic echo``. Here the in-process bus loses state 100 on its way to axis2, 200 to
    the identifier and 300 to the coordinator. Each skips it once the next comes: the sim
    times axis2 out at sample 100 (its drive quick-stops: a lockstep answer cannot be made
    up) and axis2 answers every later sample; the coordinator sends the setpoint the lost
    sample would have given and goes on coupled, the identifier the estimates of the lost
    sample as they stand (the coordinator does not lose it); nothing is refused as future."""
    # The default waits but the sim's (4 s): it times axis2 out at sample 100 after 2.5 s, and
    # nobody else waits on a lost state (the identifier's is replaced by its estimates as
    # they stand), so no wall-clock wait of a slow machine can lose the coordinator.
    sc = load_scenario(SCENARIO, {'duration_s': 0.5, 'supervision': {'lockstep_timeout_s': 2.5}})
    params = tmp_path / 'params.yaml'
    params.write_text(dump_yaml(node_parameters(sc, tmp_path, 'lockstep')))
    graph = InProcessGraph(params, ['axis1', 'axis2', 'axis3'], ros_domain, intra_process=True)
    axis2 = graph.axes[1]
    losses = {axis2: 100, graph.identifier: 200, graph.coordinator: 300}
    lost: list[tuple[str, int]] = []
    try:
        for sub in graph.bus.subscriptions(topics.DRIVE_STATE):
            node = getattr(sub.callback, '__self__', None)
            if node in losses:
                def losing(msg, callback=sub.callback, node=node, sample=losses[node]):
                    stamp = getattr(msg, 'stamp_ns', None)
                    if stamp is None:
                        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    if stamp == sample * 1_000_000:
                        lost.append((node.get_name(), sample))
                        return
                    callback(msg)
                sub.callback = losing
        graph.spin_until_finished(60.0)
        summaries = {n.get_name(): n for n in graph.nodes}
        assert sorted(lost) == [('axis2', 100), ('coordinator', 300), ('identifier', 200)]
        assert axis2.states_lost == 1 and graph.identifier.states_lost == 1 and graph.coordinator.states_lost == 1
        assert axis2.answered == 500 - 1 and all(a.answered == 500 for a in graph.axes if a is not axis2)
        for node in summaries.values():
            assert node.rejected_detail.get('future', 0) == 0, (node.get_name(), dict(node.rejected_detail))
        assert [(e['axis'], e['code'], e['sample']) for e in graph.sim.fault_log.events] == [
            ('axis2', 'lockstep_timeout', 100)]
        assert all(a.coupled and not a.lost_events for a in graph.axes), [a.lost_events for a in graph.axes]
        assert graph.coordinator.identifier_events == [], graph.coordinator.identifier_events
        assert graph.coordinator.last_sample == 499
    finally:
        graph.close()


@pytest.mark.timeout(240)
def test_the_graph_on_simulated_canopen_drives_tracks_like_the_sim(tmp_path, ros_domain):
    """Issue 30: the CANopen bridge in the sim's place, on simulated CiA 402 drives of the
    same cabinet (python-can's virtual bus in the test process), lockstep, 3 s of the no-load
    case: every sample is one SYNC; the only difference from the sim node is the torque's
    quantization to per mille of rated force, so the steady-state error stays within 2 um of
    the engine's and no drive faults."""
    from pmlsm_sim.canopen.bridge_node import DriveBridgeNode
    duration, n = 3.0, 3000
    graph = InProcessGraph(write_params(tmp_path, SCENARIO, duration), ['axis1', 'axis2', 'axis3'], ros_domain,
                           drive_side=DriveBridgeNode)
    try:
        graph.spin_until_finished(200)
        rejected, faults = dict(graph.sim.rejected), list(graph.sim.fault_log.events)
        syncs = graph.sim.bridge.syncs
    finally:
        graph.close()
    sc = load_scenario(SCENARIO, {'duration_s': duration})
    ref = Engine(sc).run()
    got = np.load(tmp_path / 'sim_trace.npz')
    reference = sc.make_reference()          # the errors are judged against the plain reference
    bridge = axis_metrics(ref.trace.t, plain_positions(reference, ref.trace.t), got['position'],
                          reference.segments(duration), sc.metrics)
    ss_bridge = np.array([row['ss_max_abs_e_um'] for row in bridge])
    ss_engine = np.array([row['ss_max_abs_e_um'] for row in ref.metrics['axes']])
    print(f'canopen-sim: {syncs} SYNCs; ss max |e| bridge {ss_bridge} um, engine {ss_engine} um; largest |iq| '
          f'difference {np.abs(got["iq_ref"] - ref.trace.iq_ref).max():.4f} A')
    assert faults == [] and sum(rejected.values()) == 0, (faults, rejected)
    assert syncs == n
    assert np.all(np.abs(ss_bridge - ss_engine) <= 2.0), (ss_bridge, ss_engine)


@pytest.mark.timeout(240)
def test_launcher_on_simulated_canopen_drives_and_its_refused_flags(tmp_path, ros_domain, reap):
    """Issue 30: ``pmlsm launch SCENARIO --drives canopen-sim`` (one process per node, the
    drive bridge in the sim's place with simulated CiA 402 drives on the virtual bus): the
    run is "ok" and its steady-state errors within 2 um of the engine's; a bus flag without
    ``--drives canopen``, and node ids that do not fit the axes, are refused before anything
    starts."""
    duration = 3.0
    result = launch([SCENARIO, '--duration', str(duration), '--drives', 'canopen-sim', '--node-ids', '5', '6', '7'],
                    tmp_path / 'run', ros_domain)
    assert result.returncode == 0, result.stderr + result.stdout
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    sim = json.loads((tmp_path / 'run' / 'sim_summary.json').read_text())
    engine = engine_trace(SCENARIO, duration).metrics
    ss = [a['ss_max_abs_e_um'] for a in metrics['axes']]
    print('launcher on canopen-sim:', ss, 'engine', [a['ss_max_abs_e_um'] for a in engine['axes']],
          'bus', sim['bus'], 'drives', sim['simulated_drives']['states'])
    assert metrics['status'] == 'ok' and sim['faults'] == []
    assert sim['bus'] == {'syncs': 3000, 'node_ids': [5, 6, 7], 'malformed_frames': 0, 'undecodable_frames': 0}
    assert all(abs(a - b['ss_max_abs_e_um']) <= 2.0 for a, b in zip(ss, engine['axes']))
    refused = launch([SCENARIO, '--drives', 'canopen-sim', '--can-interface', 'socketcan'], tmp_path / 'r1',
                     ros_domain)
    assert refused.returncode == 2 and '--can-interface and --can-channel are for --drives canopen' in refused.stderr
    refused = launch([SCENARIO, '--drives', 'canopen'], tmp_path / 'r2', ros_domain)
    assert refused.returncode == 2 and 'needs --can-interface and --can-channel' in refused.stderr
    refused = launch([SCENARIO, '--drives', 'canopen', '--can-interface', 'socketcan', '--can-channel', 'can0'],
                     tmp_path / 'r2', ros_domain)            # lockstep: real drives would hold torque between SYNCs
    assert refused.returncode == 2 and '--drives canopen needs --mode realtime' in refused.stderr
    refused = launch([SCENARIO, '--drives', 'canopen-sim', '--node-ids', '1', '1', '2'], tmp_path / 'r3', ros_domain)
    assert refused.returncode == 1 and 'node_ids = [1, 1, 2]: need 3 different CANopen node ids' in refused.stderr
    assert not (tmp_path / 'r3').exists() or not (tmp_path / 'r3' / 'params.yaml').exists()
