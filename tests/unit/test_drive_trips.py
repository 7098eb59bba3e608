"""Physical faults, not numerical ones: a drive whose motor leaves its physical range trips.

A current beyond 2 x the drive's peak (its overcurrent trip) or a motor state that is no
longer finite latches a drive fault with its sample; the drive switches its torque off and
the brake holds the mover where it was last finite, so the state stays finite. The engine
then holds every axis, as for any fault.

The drive's own limits (``DriveLimits``): a mover that could no longer stop inside the
position limits, or that passes the maximum velocity, latches ``position_limit`` or
``overspeed`` and the drive quick-stops it; whatever it is commanded, it ends inside them.
"""
from __future__ import annotations

import numpy as np
import pytest

from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import scenario_from_dict
from pmlsm_sim.drives import OVERCURRENT_RATIO, DriveLimits, SimulatedDrives
from pmlsm_sim.errors import SimConfigError
from pmlsm_sim.loads import StepLoad
from pmlsm_sim.motors import bench_motors
from pmlsm_sim.plant import I_Q, STATE_SIZE, V, X, trip_check

#: Position and velocity limits out of the way of the physical trips (tested on their own below).
FAR = DriveLimits(position_min_m=-1e3, position_max_m=1e3, max_velocity_mps=200.0)


def drives(loads=None, n_samples=50, limits=FAR):
    motors = bench_motors(3)
    return SimulatedDrives(motors, loads or [[], [], []], n_samples, 1e-3, None, 1e-6, None, motors, limits)


def test_normal_operation_never_trips():
    d = drives()
    for k in range(40):
        d.measure()
        d.apply(np.array([12.0, -12.0, 12.0]) * (1 if k < 20 else -1))     # peak current both ways
    assert d.trips == [] and not d.faulted.any()
    assert np.abs(d.plant.state[:, I_Q]).max() <= 12.0 * 1.01


def test_a_load_no_drive_can_hold_trips_overcurrent_and_the_brake_holds_the_mover():
    d = drives([[StepLoad(time_s=0.005, force_N=1e5)], [], []])
    for _ in range(15):
        d.measure()
        d.apply(np.zeros(3))
    assert [t['axis'] for t in d.trips] == [0] and d.trips[0]['code'] == 'overcurrent'
    # The motor is pushed from sample 5 on: the back-EMF of the runaway drives the current
    # past 2 x 12 A within a few samples, never before the load.
    assert 5 <= d.trips[0]['sample'] <= 8, d.trips
    assert f'> {OVERCURRENT_RATIO:g} x peak 12 A in sample {d.trips[0]["sample"]}' in d.trips[0]['message']
    held = d.plant.state[0, X]
    for _ in range(10):                                                      # stays held, finite, at rest
        y, _, thrust = d.measure()
        d.apply(np.array([12.0, 0.0, 0.0]))                                 # commands are ignored
        assert d.plant.state[0, X] == held and thrust[0] == 0.0 and d.applied_iq_A[0] == 0.0
    assert np.all(np.isfinite(d.plant.state)) and d.faulted[0] and not d.faulted[1:].any()
    assert d.reset_faults()[0] and not d.braked.any()                      # a reset releases it


def test_a_non_finite_state_trips_and_keeps_the_last_finite_position():
    d = drives()
    for _ in range(3):
        d.measure()
        d.apply(np.array([5.0, 0.0, 0.0]))
    before = d.plant.position_m.copy()
    d.measure()
    d.apply(np.array([np.nan, 0.0, 0.0]))
    assert d.trips and d.trips[0]['code'] == 'plant_nonfinite' and d.trips[0]['sample'] == 3
    assert d.plant.state[0, X] == before[0] and np.all(np.isfinite(d.plant.state))


def test_engine_names_the_trip_holds_the_axes_and_its_trace_is_finite():
    sc = scenario_from_dict({'name': 'trip', 'duration_s': 0.4,
                             'drive_limits': {'position_min_m': -1e3, 'position_max_m': 1e3, 'max_velocity_mps': 200.0},
                             'loads': {'axis2': [{'kind': 'step', 'time_s': 0.1, 'force_N': 1e5}]}})
    result = Engine(sc).run()
    drive = [f for f in result.extra['faults'] if f['source'] == 'drive']
    assert [(f['axis'], f['code']) for f in drive] == [('axis2', 'overcurrent')]
    assert 100 <= drive[0]['sample'] <= 104 and result.metrics['faults'] == result.extra['faults']
    assert np.all(np.isfinite(result.trace.position)) and np.all(np.isfinite(result.trace.iq))
    k = drive[0]['sample'] + 2
    assert np.all(result.trace.position[k:, 1] == result.trace.position[k, 1])      # the brake holds axis2
    assert np.ptp(result.trace.reference[k:]) == 0.0                               # every axis held


@pytest.mark.parametrize('load', [{'kind': 'spring', 'stiffness_Npm': 1e7}, {'kind': 'random', 'variance_N2': 1e8},
                                  {'kind': 'step', 'time_s': 0.0, 'force_N': -1e5}])
def test_the_largest_accepted_loads_end_in_a_fault_or_a_finite_run(load):
    sc = scenario_from_dict({'name': 'extreme', 'duration_s': 0.6, 'loads': {'all': [load]}})
    result = Engine(sc).run()
    assert np.all(np.isfinite(result.trace.position)) and np.all(np.isfinite(result.trace.true_position))
    assert np.all(np.isfinite(result.trace.iq))


# -- the drive's own limits ---------------------------------------------------------------

def _state(x, v, i_q=0.0):
    state = np.zeros((1, STATE_SIZE))
    state[0, X], state[0, V], state[0, I_Q] = x, v, i_q
    return state


@pytest.mark.parametrize('x, v, i_q, code', [
    # Hand-derived with limits [-0.55, 0.55] m, 4 m/s, decel 50 m/s^2, lag 3 ms: the stopping
    # point is x + v|v| / 100 + 0.003 v.
    (0.0, 0.0, 0.0, 0),
    (0.5, 1.0, 0.0, 0),        # stops at 0.5 + 0.01 + 0.003 = 0.513
    (0.53, 1.0, 0.0, 0),       # 0.543
    (0.54, 1.0, 0.0, 3),       # 0.553: past 0.55
    (-0.54, -1.0, 0.0, 3),     # -0.553, the lower limit
    (0.54, -1.0, 0.0, 0),      # heading back inside: -0.013 m on
    (0.56, 0.0, 0.0, 0),       # at rest outside: it may be brought back
    (0.56, -0.5, 0.0, 0),      # coming back
    (0.56, 0.01, 0.0, 3),      # pushed further out (faster than the rest velocity, 2 mm/s)
    (0.0, 4.5, 0.0, 4),        # stops at 0.216: inside, but faster than 4 m/s
    (0.0, -4.5, 0.0, 4),
    (0.0, 3.9, 0.0, 0),
    (0.0, 0.0, 24.5, 2),       # overcurrent (2 x 12 A) first
    (0.54, 5.0, 0.0, 3),       # position before velocity
    (np.nan, 0.0, 0.0, 1),
])
def test_trip_check_codes_by_hand(x, v, i_q, code):
    d = drives(limits=DriveLimits(position_min_m=-0.55, position_max_m=0.55, max_velocity_mps=4.0))
    out = np.zeros(1, dtype=np.int64)
    assert trip_check(_state(x, v, i_q), np.array([12.0]), d.trip_limits[:1], out) == (code != 0)
    assert out[0] == code


def test_the_drive_limits_are_checked():
    with pytest.raises(SimConfigError, match=r'drive_limits: position_min_m = 0.5 must be below position_max_m'):
        DriveLimits(position_min_m=0.5, position_max_m=0.5)
    with pytest.raises(SimConfigError, match=r'drive_limits.max_velocity_mps'):
        DriveLimits(max_velocity_mps=0.0)


def _run(d, iq, samples):
    """Command ``iq`` (A, per axis) every sample, as a hijacked command topic would; the
    largest position and |velocity| of each mover over the run."""
    top, fastest = np.full(3, -np.inf), np.zeros(3)
    for _ in range(samples):
        d.measure()
        d.apply(iq)
        top = np.maximum(top, d.plant.state[:, X])
        fastest = np.maximum(fastest, np.abs(d.plant.state[:, V]))
    return top, fastest


def test_full_current_held_on_an_axis_ends_in_an_overspeed_stop_inside_the_limits():
    """Issue 27's hijack: +12 A on axis1 from rest (the controllers' soft limits are not in
    the way of a command that reaches the drive). The drive stops it at 3 m/s (the default)."""
    d = drives(n_samples=1500, limits=DriveLimits())
    top, fastest = _run(d, np.array([12.0, 0.0, 0.0]), 1500)
    assert [(t['axis'], t['code']) for t in d.trips] == [(0, 'overspeed')], d.trips
    assert 'past the maximum velocity 3 m/s' in d.trips[0]['message']
    # One sample at full thrust past 3 m/s at most (576 N / 4.6 kg: 0.13 m/s a sample).
    assert fastest[0] <= 3.0 + 0.13
    print(d.trips[0]['message'], f'top {top[0]:.3f} m')
    assert top[0] < 0.6 and d.faulted[0] and d.quick_stop.at_rest[0]
    assert abs(d.plant.state[0, V]) < 0.01 and d.applied_iq_A[0] == 0.0       # at rest, no current
    assert not d.faulted[1:].any()


@pytest.mark.parametrize('iq', [1.0, 3.0, 6.0, 12.0, -3.0, -12.0])
@pytest.mark.parametrize('limit', [0.05, 0.1, 0.3])
def test_a_mover_driven_at_a_position_limit_stops_inside_it(iq, limit):
    d = drives(n_samples=2000, limits=DriveLimits(position_min_m=-limit, position_max_m=limit, max_velocity_mps=100))
    command = np.array([iq, 0.0, 0.0])
    peak = []
    for _ in range(2000):
        d.measure()
        d.apply(command)
        peak.append(d.plant.state[0, X])
    reach = max(peak) if iq > 0 else -min(peak)
    assert [(t['axis'], t['code']) for t in d.trips] == [(0, 'position_limit')], d.trips
    assert reach <= limit, f'the mover reached {reach:.5f} m past the limit {limit} m'
    assert d.quick_stop.at_rest[0] and abs(d.plant.state[0, X]) <= limit


def test_the_engine_names_an_overspeed_stop_and_holds_the_axes():
    """A drive limit below what the paper's moves need (about 2 m/s): the drives stop
    their axes at the first move, and the engine holds every axis as for any drive fault."""
    sc = scenario_from_dict({'name': 'slow-drives', 'duration_s': 0.6, 'drive_limits': {'max_velocity_mps': 1.0}})
    result = Engine(sc).run()
    drive = [f for f in result.extra['faults'] if f['source'] == 'drive']
    assert drive and {f['code'] for f in drive} == {'overspeed'}, drive
    v = np.abs(np.diff(result.trace.position, axis=0)) / sc.sample_time_s
    assert v.max() <= 1.0 + 0.2        # encoder differences: one sample of full thrust past the limit


@pytest.mark.parametrize('decel', [50.0, 1000.0])
def test_the_look_ahead_counts_only_on_the_thrust_the_drive_has(decel):
    """A quick-stop ramp set steeper than the drive can follow (1000 m/s^2; axis1's peak
    thrust gives its 4.6 kg mover about 125): the look-ahead counts on 80 % of the peak
    thrust instead, and the mover still stops inside (found by a review: at 1000 m/s^2 it
    stopped 73 mm past a 0.3 m limit)."""
    from pmlsm_msgs_py.core.quickstop import QuickStopConfig
    motors = bench_motors(3)
    d = SimulatedDrives(motors, [[], [], []], 2000, 1e-3, None, 1e-6, QuickStopConfig(decel_mps2=decel), motors,
                        DriveLimits(position_min_m=-0.3, position_max_m=0.3, max_velocity_mps=100))
    top, _ = _run(d, np.array([12.0, 0.0, 0.0]), 2000)
    assert [(t['axis'], t['code']) for t in d.trips] == [(0, 'position_limit')] and top[0] <= 0.3, (top, d.trips)


def test_after_a_position_limit_stop_the_axis_may_be_brought_back():
    """The stop latches the fault; once reset, a command back into the range is followed
    and trips nothing, while one further out trips again at once."""
    d = drives(n_samples=3000, limits=DriveLimits(position_min_m=-0.1, position_max_m=0.1, max_velocity_mps=100))
    _run(d, np.array([6.0, 0.0, 0.0]), 1000)
    assert [t['code'] for t in d.trips] == ['position_limit'] and d.quick_stop.at_rest[0]
    stopped = d.plant.state[0, X]
    assert d.reset_faults()[0]
    _run(d, np.array([-1.0, 0.0, 0.0]), 100)                    # back towards the range
    assert len(d.trips) == 1 and not d.faulted[0] and d.plant.state[0, X] < stopped
    _run(d, np.array([12.0, 0.0, 0.0]), 400)                    # out again
    assert [t['code'] for t in d.trips] == ['position_limit'] * 2 and d.plant.state[0, X] <= 0.1
