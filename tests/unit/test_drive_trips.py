"""Physical faults, not numerical ones: a drive whose motor leaves its physical range trips.

A current beyond 2 x the drive's peak (its overcurrent trip) or a motor state that is no
longer finite latches a drive fault with its sample; the drive switches its torque off and
the brake holds the mover where it was last finite, so the state stays finite. The engine
then holds every axis, as for any fault.
"""
from __future__ import annotations

import numpy as np
import pytest

from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import scenario_from_dict
from pmlsm_sim.drives import OVERCURRENT_RATIO, SimulatedDrives
from pmlsm_sim.loads import StepLoad
from pmlsm_sim.motors import bench_motors
from pmlsm_sim.plant import I_Q, X


def drives(loads=None, n_samples=50):
    motors = bench_motors(3)
    return SimulatedDrives(motors, loads or [[], [], []], n_samples, 1e-3, None, 1e-6, None, motors)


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
