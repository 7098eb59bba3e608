"""Property tests of the contract: random (mostly bad) messages to every ``views.*.from_msg``
and random parameter sets to the nodes' parameter callbacks.

Each message test states the contract as an independent oracle (what a valid message is)
and checks that ``from_msg`` refuses exactly the invalid ones with ContractError and returns
exactly the values of the valid ones. Each parameter test sets random values on random
parameters of a real node (in its own rclpy Context) and checks that every refused set
gives a reason and leaves the node as it was (every parameter value, the controller object),
and that what the descriptors allow is accepted.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from hypothesis import HealthCheck, given, settings, strategies as st
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pmlsm_sim.bench.params import sim_parameters
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_msgs_py.contract.views import (ESTIMATE_FIELDS, FAULT_CODES, ContractError, CurrentCommand, DriveState,
                                          Estimates, FaultReport, Setpoint)

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                   st.floats(min_value=-20.0, max_value=20.0),
                   st.sampled_from([0.0, 1e-3, -1e-3, 9.99, 10.0, 10.01, 99.0, 101.0, 1e5, 1.0001e5]))
names = st.lists(st.sampled_from(['axis1', 'axis2', 'axis3', '', 'x']), min_size=0, max_size=4)
sizes = st.integers(min_value=0, max_value=5)
stamps = st.tuples(st.integers(min_value=-3, max_value=2**31 - 1),
                   st.one_of(st.integers(min_value=0, max_value=999_999_999),
                             st.integers(min_value=1_000_000_000, max_value=2**32 - 1)))


def stamp(sec_nanosec: tuple[int, int]) -> Time:
    return Time(sec=sec_nanosec[0], nanosec=sec_nanosec[1])


def stamp_ok(sec_nanosec: tuple[int, int]) -> bool:
    return sec_nanosec[0] >= 0 and 0 <= sec_nanosec[1] < 1_000_000_000


def names_ok(values: list[str]) -> bool:
    return bool(values) and all(values) and len(set(values)) == len(values)


def values_ok(values: list[float], n: int, limit: float) -> bool:
    return len(values) == n and all(math.isfinite(v) and abs(v) <= limit for v in values)


def stopped_ok(name: str, names: list[str]) -> bool:
    """The drive state's frame name: anything without 'stopped=' in front, or 'stopped=' and
    unique names of the state."""
    if not name.startswith('stopped='):
        return True
    listed = name[len('stopped='):].split(',')
    return all(a in names for a in listed) and len(set(listed)) == len(listed)


@SETTINGS
@given(names=names, data=st.data(), ts=stamps)
def test_drive_state_refuses_exactly_the_bad_ones(names, data, ts):
    arrays = [data.draw(st.lists(floats, min_size=0, max_size=5)) for _ in range(3)]
    listed = data.draw(st.lists(st.sampled_from([*names, 'axis9', '']), max_size=3))
    name = data.draw(st.sampled_from(['', 'stopped=' + ','.join(listed), ','.join(listed), 'stopped']))
    msg = JointState()
    msg.header.stamp = stamp(ts)
    msg.header.frame_id = f'{name}@run7'
    msg.name, msg.position, msg.velocity, msg.effort = names, *arrays
    n = len(names)
    valid = names_ok(names) and stamp_ok(ts) and values_ok(arrays[0], n, 10.0) and \
        values_ok(arrays[1], n, 100.0) and values_ok(arrays[2], n, 1e5) and stopped_ok(name, names)
    if not valid:
        with pytest.raises(ContractError):
            DriveState.from_msg(msg)
        return
    view = DriveState.from_msg(msg)
    assert view.names == names and view.stamp_ns == ts[0] * 10**9 + ts[1] and view.run_id == 'run7'
    listed = name.startswith('stopped=')
    assert view.stopped == (tuple(name[len('stopped='):].split(',')) if listed else ())
    if listed or not name:
        assert DriveState.from_msg(view).to_msg().header.frame_id == msg.header.frame_id
    assert np.array_equal(view.position_m, arrays[0]) and np.array_equal(view.applied_thrust_N, arrays[2])


@SETTINGS
@given(x=floats, y=floats, z=floats, frame=st.sampled_from(['axis2', '', 'x']), ts=stamps,
       peak=st.sampled_from([12.0, 1e4]))
def test_current_command_refuses_exactly_the_bad_ones(x, y, z, frame, ts, peak):
    msg = Vector3Stamped()
    msg.header.stamp, msg.header.frame_id = stamp(ts), frame
    msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
    valid = all(math.isfinite(v) and abs(v) <= 1e6 for v in (x, y, z)) and abs(x) <= peak and abs(y) <= peak \
        and bool(frame) and stamp_ok(ts)
    if not valid:
        with pytest.raises(ContractError):
            CurrentCommand.from_msg(msg, peak)
        return
    cmd = CurrentCommand.from_msg(msg, peak)
    assert (cmd.axis, cmd.iq_ref_A, cmd.thrust_N, cmd.id_ref_A) == (frame, y, z, x)


@SETTINGS
@given(names=names, n_points=st.integers(min_value=0, max_value=2), data=st.data(), ts=stamps)
def test_setpoint_refuses_exactly_the_bad_ones(names, n_points, data, ts):
    msg = JointTrajectory()
    msg.header.stamp = stamp(ts)
    msg.joint_names = names
    points = []
    for _ in range(n_points):
        p = JointTrajectoryPoint()
        p.positions, p.velocities, p.accelerations, p.effort = (data.draw(st.lists(floats, max_size=4))
                                                                for _ in range(4))
        points.append(p)
    msg.points = points
    n = len(names)
    valid = names_ok(names) and n_points == 1 and stamp_ok(ts)
    if valid:
        p = points[0]
        valid = values_ok(list(p.positions), n, 10.0) and values_ok(list(p.effort), n, 1.0) and \
            values_ok(list(p.velocities), n, 100.0) and values_ok(list(p.accelerations), n, 1e5)
    if not valid:
        with pytest.raises(ContractError):
            Setpoint.from_msg(msg)
        return
    sp = Setpoint.from_msg(msg)
    assert sp.names == names and np.array_equal(sp.compensation_m, list(points[0].effort))


@SETTINGS
@given(axes=st.lists(st.sampled_from(['axis1', 'axis2', 'axis3', '']), min_size=0, max_size=3),
       corrupt=st.one_of(st.none(), st.integers(min_value=0, max_value=23)), data=st.data(), ts=stamps)
def test_estimates_refuse_exactly_the_bad_ones(axes, corrupt, data, ts):
    msg = JointState()
    msg.header.stamp = stamp(ts)
    labels = [f'{a}/{f}' for a in axes for f in ESTIMATE_FIELDS]
    if corrupt is not None and corrupt < len(labels):
        labels[corrupt] = labels[corrupt] + 'x'
    msg.name = labels
    msg.position = data.draw(st.lists(st.one_of(floats, st.just(1e10)), min_size=len(labels), max_size=len(labels)))
    valid = bool(axes) and (corrupt is None or corrupt >= len(labels)) and names_ok(axes) and stamp_ok(ts) and \
        all(math.isfinite(v) and abs(v) <= 1e9 for v in msg.position)
    if not valid:
        with pytest.raises(ContractError):
            Estimates.from_msg(msg)
        return
    est = Estimates.from_msg(msg)
    assert est.names == axes and est.mass_kg.shape == (len(axes),)


@SETTINGS
@given(source=st.sampled_from(['sim', '', 'axis2']),
       statuses=st.lists(st.tuples(st.sampled_from(['axis1', 'axis2', '']), st.integers(min_value=0, max_value=4),
                                   st.sampled_from([*FAULT_CODES, 'bogus']), st.sampled_from(['12', '-1', 'x']),
                                   st.booleans()), max_size=3), ts=stamps)
def test_fault_reports_refuse_exactly_the_bad_ones(source, statuses, ts):
    msg = DiagnosticArray()
    msg.header.stamp, msg.header.frame_id = stamp(ts), source
    for axis, level, code, sample, good_name in statuses:
        msg.status.append(DiagnosticStatus(level=bytes([level]), name=f'{source}/{axis}' if good_name else axis,
                                           hardware_id=axis, values=[KeyValue(key='code', value=code),
                                                                     KeyValue(key='sample', value=sample)]))
    valid = bool(source) and stamp_ok(ts) and names_ok([s[0] for s in statuses]) and all(
        level <= 2 and good and code in FAULT_CODES and (level == 0) == (code == '') and sample != 'x'
        for _, level, code, sample, good in statuses)
    if not valid:
        with pytest.raises(ContractError):
            FaultReport.from_msg(msg)
        return
    report = FaultReport.from_msg(msg)
    assert [a.axis for a in report.axes] == [s[0] for s in statuses]


# -- parameters --------------------------------------------------------------------------

values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**6, max_value=10**6),
                   st.booleans(), st.sampled_from(['', 'smc', 'lockstep', 'realtime']),
                   st.lists(st.floats(min_value=-1, max_value=1), max_size=2),
                   st.sampled_from([0.5, 1.0, 2.0, 50.0, 90.0, 1e-3, 0.0, -1.0, 1e9]))
_PY_TYPES = {1: bool, 2: int, 3: float, 4: str}


def _expected_refusal(node, name: str, value: object) -> str | None:
    """Why the descriptors must refuse ``value`` for ``name`` (None: it is allowed)."""
    if not node.has_parameter(name):
        return 'undeclared'
    desc = node.describe_parameter(name)
    if desc.read_only:
        return 'read-only'
    wanted = _PY_TYPES.get(desc.type)
    if wanted is None or type(value) is not wanted:
        return 'type'
    if isinstance(value, float) and not math.isfinite(value):
        return 'non-finite'
    for r in desc.floating_point_range:
        if not (r.from_value <= value <= r.to_value):
            return 'range'
    for r in desc.integer_range:
        if not (r.from_value <= value <= r.to_value):
            return 'range'
    return None


def _snapshot(node) -> dict:
    return {name: node.get_parameter(name).value for name in node._parameters}


def _check_parameter_sets(node, state_of, data, n_sets: int) -> dict:
    """Draw ``n_sets`` random (name, value) sets; return counts of refusals by reason."""
    names = sorted(node._parameters) + ['no.such.parameter']
    writable = [n for n in names[:-1] if not node.describe_parameter(n).read_only]
    counts: dict[str, int] = {}
    for _ in range(n_sets):
        name = data.draw(st.one_of(st.sampled_from(names), st.sampled_from(writable)))
        value = data.draw(values)
        before, state = _snapshot(node), state_of(node)
        why = _expected_refusal(node, name, value)
        if why == 'undeclared':
            with pytest.raises(ParameterNotDeclaredException):
                node.set_parameters([Parameter(name, value=value)])
            ok, reason = False, 'undeclared'
        else:
            result = node.set_parameters([Parameter(name, value=value)])[0]
            ok, reason = result.successful, result.reason
        if why is not None:
            assert not ok, f'{name} = {value!r} should be refused ({why})'
        if not ok:
            assert reason, f'{name} = {value!r} refused without a reason'
            assert _snapshot(node) == before or _nan_equal(_snapshot(node), before), f'{name} refused but changed'
            assert state_of(node) is state or state_of(node) == state, f'{name} refused but the node changed'
            counts[why or 'node'] = counts.get(why or 'node', 0) + 1
        else:
            assert node.get_parameter(name).value == value
            counts['accepted'] = counts.get('accepted', 0) + 1
    return counts


def _nan_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
                                        for x, y in ((a[k], b[k]) for k in a))


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_axis_node_refuses_every_bad_parameter_and_stays_unchanged(context, data):
    from pmlsm_axis.axis_node import AxisNode
    node = AxisNode('axis2', context=context)
    try:
        counts = _check_parameter_sets(node, lambda n: n.controller, data, 20)
    finally:
        node.destroy_node()
    print('axis node parameter sets:', counts)


@settings(max_examples=10, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_coordinator_node_refuses_every_bad_parameter_and_stays_unchanged(context, data):
    from pmlsm_coordinator.coordinator_node import CoordinatorNode
    node = CoordinatorNode('coordinator', context=context)
    try:
        counts = _check_parameter_sets(node, lambda n: n.coordinator.config, data, 20)
    finally:
        node.destroy_node()
    print('coordinator node parameter sets:', counts)


@settings(max_examples=5, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_sim_node_refuses_every_bad_parameter_and_stays_unchanged(context, data, tmp_path_factory):
    from pmlsm_sim.sim_node import SimNode
    out = tmp_path_factory.mktemp('sim')
    node = SimNode('sim', context=context, parameter_overrides=[
        *[Parameter(k, value=v) for k, v in sim_parameters(load_scenario('paper-noload-vgacc')).items()],
        Parameter('output_dir', value=str(out))])
    try:
        counts = _check_parameter_sets(node, lambda n: (n.watchdog_samples, n.drives.quick_stop.config), data, 20)
    finally:
        node.destroy_node()
    print('sim node parameter sets:', counts)
