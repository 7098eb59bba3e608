"""Pure fault logic (no ROS): quick-stop ramp, soft limits, following-error window, estimate
guard, drive faults, and the engine running them (the same code as the nodes).

Each test prints the figure it checks.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmlsm_axis.axis import AxisConfig, AxisController
from pmlsm_axis.errors import AxisConfigError
from pmlsm_axis.limits import SoftLimitConfig, SoftLimits, allowed_velocity, braking_force_bounds
from pmlsm_axis.monitor import FollowingErrorConfig, FollowingErrorMonitor
from pmlsm_msgs_py.core.quickstop import QuickStop, QuickStopConfig, QuickStopConfigError, stopping_distance_m
from pmlsm_coordinator.coupling import Coordinator, CoordinatorConfig, EstimateBounds
from pmlsm_msgs_py.core.supervision import Supervision, SupervisionError
from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import ScenarioError, load_scenario, scenario_from_dict
from pmlsm_sim.drives import DriveLimits, SimulatedDrives
from pmlsm_sim.encoder import IncrementalEncoder
from pmlsm_sim.motors import PAPER_BENCH_MOTORS
from pmlsm_sim.plant import DrivePlant

T = 1e-3
MOTOR = PAPER_BENCH_MOTORS[1]          # axis2: 5.2 kg, 15 N*s/m, 50 N/A, 12 A
M, B, FMAX = MOTOR.mass_kg, MOTOR.viscous_friction_Nspm, MOTOR.peak_force_N


# -- quick stop ------------------------------------------------------------------------------

def test_quick_stop_ramp_by_hand():
    """v_0 = 1 m/s, a = 50 m/s^2, T = 1 ms, k_v = 100 /s, d = 0.5 ms: v_ref goes 1 -> 0.95,
    the delayed reference is 1 + 0.05 * 0.5 = 1.025 and
    F = M (-50) + B (1 + 0.95) / 2 + M k_v (1.025 - 1.0) = -260 + 14.625 + 13 = -232.375 N."""
    qs = QuickStop(np.array([M]), np.array([B]), np.array([FMAX]), QuickStopConfig(decel_mps2=50.0))
    assert qs.engage(np.array([True]), np.array([1.0]))[0]
    f = qs.force(T, np.array([1.0]))
    assert qs.velocity_ref[0] == pytest.approx(0.95)
    assert f[0] == pytest.approx(-232.375, abs=1e-9)
    # engaging again does not restart the ramp
    assert not qs.engage(np.array([True]), np.array([2.0]))[0]
    assert qs.velocity_ref[0] == pytest.approx(0.95)


def test_quick_stop_brings_the_plant_to_rest_then_zero_current():
    plant = DrivePlant([MOTOR], T)
    encoder = IncrementalEncoder(1, 1e-6)
    plant.state[0, 3] = 2.0                  # v = 2 m/s
    qs = QuickStop(np.array([M]), np.array([B]), np.array([FMAX]))
    last = encoder.read(plant.position_m)
    x0 = plant.position_m[0]
    v_meas = np.array([2.0])
    qs.engage(np.array([True]), v_meas)
    samples = 0
    while not qs.at_rest[0] and samples < 1000:
        iq = qs.force(T, v_meas) / MOTOR.force_constant_NpA
        plant.step(iq, np.zeros(1))
        y = encoder.read(plant.position_m)
        v_meas = (y - last) / T
        last = y
        samples += 1
    distance = plant.position_m[0] - x0
    print(f'quick stop from 2 m/s at 50 m/s^2: at rest after {samples} samples, {distance * 1e3:.1f} mm '
          f'(ramp alone {stopping_distance_m(2.0, 50.0) * 1e3:.1f} mm)')
    assert qs.at_rest[0]
    assert 40 <= samples <= 80                        # ramp 40 ms plus settling
    assert distance == pytest.approx(stopping_distance_m(2.0, 50.0), rel=0.1)
    assert qs.force(T, v_meas)[0] == 0.0              # zero current once at rest
    qs.release()
    assert not qs.active[0] and not qs.engaged


def _ramp_oracle(cfg, mass, friction, limit, state, dt, v):
    """The quick-stop ramp of the module docstring written out again, without any shortcut:
    one sample of (velocity_ref, rest count, at_rest, samples) for engaged mask ``active``."""
    now, rest, at_rest, samples, active = state
    nxt = np.where(active, np.sign(now) * np.maximum(np.abs(now) - cfg.decel_mps2 * dt, 0.0), 0.0)
    delayed = now + (now - nxt) * (cfg.measurement_delay_s / dt)
    f = np.clip(mass * (nxt - now) / dt + friction * 0.5 * (now + nxt) + mass * cfg.velocity_gain_per_s * (delayed - v),
                -limit, limit)
    still = active & (now == 0.0) & (np.abs(v) <= cfg.rest_velocity_mps)
    rest = np.where(still, rest + 1, 0)
    at_rest = at_rest | (active & (rest >= cfg.rest_samples))
    return (nxt, rest, at_rest, samples + active, active), np.where(active & ~at_rest, f, 0.0)


@settings(max_examples=60, deadline=None)
@given(events=st.lists(st.tuples(st.sampled_from(['force', 'force', 'force', 'engage', 'release']),
                                 st.integers(0, 2), st.floats(-2.0, 2.0)), min_size=1, max_size=400))
def test_quick_stop_once_at_rest_matches_the_full_ramp_bit_for_bit(events):
    """Once every engaged axis is at rest, force() only counts the sample (a held graph calls
    it every sample on every stopped axis and drive): its thrust and every public state stay
    what the full ramp gives, bit for bit, through any order of engage, force and release."""
    masses, frictions, limits = np.array([4.6, 5.2, 5.9]), np.array([12.0, 15.0, 18.5]), np.full(3, 600.0)
    cfg = QuickStopConfig(decel_mps2=50.0, rest_samples=3)
    qs = QuickStop(masses, frictions, limits, cfg)
    state = (np.zeros(3), np.zeros(3, dtype=np.int64), np.zeros(3, dtype=bool), np.zeros(3, dtype=np.int64),
             np.zeros(3, dtype=bool))
    v = np.zeros(3)
    for kind, axis, value in events:
        mask = np.arange(3) == axis
        if kind == 'engage':
            new = qs.engage(mask, np.full(3, value))
            now, rest, at_rest, samples, active = state
            now, rest, at_rest, samples = now.copy(), rest.copy(), at_rest.copy(), samples.copy()
            now[new], rest[new], at_rest[new], samples[new] = value, 0, False, 0
            state = (now, rest, at_rest, samples, active | new)
        elif kind == 'release':
            qs.release(mask)
            now, rest, at_rest, samples, active = (x.copy() for x in state)
            now[mask], rest[mask], at_rest[mask], active[mask] = 0.0, 0, False, False
            state = (now, rest, at_rest, samples, active)
        else:
            v = np.where(np.abs(v) < 1e-3, 0.0, 0.5 * v) if value > 0 else np.full(3, value * 1e-3)
            state, expected = _ramp_oracle(cfg, masses, frictions, limits, state, T, v)
            got = qs.force(T, v)
            assert np.array_equal(got, expected)
        assert np.array_equal(qs.velocity_ref, state[0]) and np.array_equal(qs.at_rest, state[2])
        assert np.array_equal(qs.samples, state[3]) and np.array_equal(qs.active, state[4])
        assert qs.engaged == bool(state[4].any())


def test_quick_stop_config_is_validated():
    with pytest.raises(QuickStopConfigError, match='quick_stop.decel_mps2'):
        QuickStopConfig(decel_mps2=math.nan)
    with pytest.raises(QuickStopConfigError, match='quick_stop.rest_samples'):
        QuickStopConfig(rest_samples=0)


# -- soft limits -----------------------------------------------------------------------------

def test_envelope_is_continuous_with_its_slope():
    a, w = np.array([80.0]), np.array([100.0])
    x_lin = a[0] / w[0] ** 2
    eps = 1e-9
    below = allowed_velocity(np.array([x_lin - eps]), a, w)[0]
    above = allowed_velocity(np.array([x_lin + eps]), a, w)[0]
    assert below == pytest.approx(above, abs=1e-6)
    far = allowed_velocity(np.array([0.1]), a, w)[0]
    assert far == pytest.approx(math.sqrt(2 * 80 * (0.1 - x_lin / 2)))
    assert allowed_velocity(np.array([-0.001]), a, w)[0] == pytest.approx(-0.1)


def test_soft_limits_are_exact_no_ops_far_from_the_limits():
    lim = SoftLimits([SoftLimitConfig()], np.array([M]), np.array([B]), np.array([FMAX]))
    target = np.array([0.03])
    assert not lim.clamp(target) and target[0] == 0.03
    force = np.array([600.0])
    assert lim.brake(np.array([0.0]), np.array([2.5]), force) is force


def test_numba_brake_matches_the_numpy_formula():
    rng = np.random.default_rng(3)
    cfg = SoftLimitConfig(min_m=-0.05, max_m=0.05)
    lim = SoftLimits([cfg] * 200, np.full(200, M), np.full(200, B), np.full(200, FMAX))
    y, v = rng.uniform(-0.07, 0.07, 200), rng.uniform(-3, 3, 200)
    f = rng.uniform(-FMAX, FMAX, 200)
    low, high = braking_force_bounds(y, v, lim.min_m, lim.max_m, lim.decel, lim.mass, lim.friction, lim.lag_s,
                                     lim.gain, lim.position_gain)
    np.testing.assert_allclose(lim.brake(y, v, f), np.clip(f, low, high), rtol=1e-12, atol=1e-9)


def test_runaway_thrust_still_stops_inside_the_travel():
    """The position law asks for full thrust towards the upper limit all the time; the
    braking envelope must stop the mover before it (0.1 m), from 2.5 m/s."""
    plant = DrivePlant([MOTOR], T)
    encoder = IncrementalEncoder(1, 1e-6)
    axis = AxisController([AxisConfig(nominal_mass_kg=M, nominal_friction_Nspm=B, force_constant_NpA=50.0,
                                      soft_limits=SoftLimitConfig(min_m=-0.1, max_m=0.1))])
    plant.state[0, 2], plant.state[0, 3] = -0.05, 2.5
    peak = -1.0
    for k in range(1500):
        y = encoder.read(plant.position_m)
        axis.update(k * T, T, y, 0.0, 0.0, 0.0, np.zeros(1))            # keeps the estimator honest
        force = axis.limits.brake(y, axis.velocity_mps, np.array([FMAX]))  # then: the runaway law
        plant.step(force / 50.0, np.zeros(1))
        peak = max(peak, plant.position_m[0])
    print(f'runaway towards the 100 mm limit from 2.5 m/s: peak position {peak * 1e3:.4f} mm, '
          f'final v {plant.velocity_mps[0]:.4f} m/s')
    assert peak <= 0.1 + 1e-6
    assert abs(plant.velocity_mps[0]) < 0.01


@pytest.mark.parametrize('name,limit_m', [('pid-vs-smc', 0.031), ('paper-noload-parallel', 0.02)])
def test_engine_stays_inside_soft_limits(name, limit_m):
    """PID overshoots a 60 mm step by 6.5 mm without limits; SMC heads for 30 mm with the
    limit at 20 mm. Both stay inside (to the encoder's 1 um), same code as the axis node."""
    # Without the random load: an axis parked on its limit would jitter by the load's few um.
    d = dict(load_scenario(name).source, duration_s=5.5, soft_limits={'min_m': -limit_m, 'max_m': limit_m},
             loads={})
    result = Engine(scenario_from_dict(d)).run()
    over_um = (np.abs(result.trace.true_position).max() - limit_m) * 1e6
    print(f'{name} with soft limits +-{limit_m * 1e3:.0f} mm: largest excursion past them {over_um:.2f} um, '
          f'braking samples {result.extra["soft_limit_braking_samples"]}, faults {result.extra["faults"]}')
    assert over_um <= 1.0
    assert result.extra['soft_limit_braking_samples'] > 0
    assert result.extra['faults'] == []


def test_soft_limit_config_names_the_field():
    with pytest.raises(AxisConfigError, match='min_m'):
        SoftLimitConfig(min_m=0.2, max_m=0.1)
    with pytest.raises(ScenarioError, match='soft_limits'):
        scenario_from_dict({'name': 'x', 'soft_limits': {'max_m': 'far'}})


# -- following error -------------------------------------------------------------------------

def _monitor(**kw) -> FollowingErrorMonitor:
    return FollowingErrorMonitor([FollowingErrorConfig(**kw)])


def test_window_is_disarmed_by_a_step_and_arms_after_settling():
    mon = _monitor(window_m=5e-3, timeout_s=0.05, settle_s=0.02, move_timeout_s=0.5)
    r = np.array([0.03])
    # a 30 mm step: far outside the window for 100 ms, no fault (disarmed)
    for _ in range(100):
        assert not mon.update(T, 0.03, r, np.array([0.0])).any()
    assert not mon.armed[0]
    for _ in range(20):                               # inside for settle_s: armed
        mon.update(T, 0.03, r, np.array([0.0299]))
    assert mon.armed[0]
    # then pushed out: fault after timeout_s (50 samples above the window, the 51st latches)
    latched = [mon.update(T, 0.03, r, np.array([0.02]))[0] for _ in range(60)]
    print('following error: window exceeded, fault latched after', latched.index(True) + 1, 'samples')
    assert latched.index(True) == 50
    assert mon.code == ['following_error'] and mon.fault[0]
    assert mon.peak_error_m[0] == pytest.approx(0.01)
    mon.reset()
    assert not mon.fault[0] and mon.code == ['']


def test_axis_that_never_settles_faults_with_move_timeout():
    mon = _monitor(move_timeout_s=0.3)
    new = [mon.update(T, 0.03, np.array([0.03]), np.array([0.0]))[0] for _ in range(400)]
    assert new.index(True) == 300                     # the 301st sample after the step
    assert mon.code == ['move_timeout']


def test_disabled_window_never_faults():
    mon = _monitor(enabled=False)
    assert not any(mon.update(T, 0.03, np.array([0.03]), np.array([0.0]))[0] for _ in range(2000))


@pytest.mark.parametrize('name', ['paper-noload-vgacc', 'paper-noload-master-slave', 'pid-vs-smc', 'payload-vgacc',
                                  'paper-random-vgacc', 'paper-spring-acc'])
def test_healthy_runs_never_trip_the_window(name):
    result = Engine(load_scenario(name, {'duration_s': 14.0 if name == 'payload-vgacc' else 5.5})).run()
    print(name, 'faults:', result.extra['faults'])
    assert result.extra['faults'] == []


def test_collision_pulse_trips_the_window_and_the_others_are_held():
    """650 N for 0.1 s on axis2 (above its 600 N peak thrust) while standing at 30 mm: the
    window trips 50 ms after |e| leaves it, axis2 quick-stops, the others hold."""
    sc = scenario_from_dict({'name': 'collision', 'duration_s': 1.0, 'strategy': 'vgacc',
                             'loads': {'axis2': [{'kind': 'step', 'time_s': 0.4, 'force_N': 650.0,
                                                  'duration_s': 0.1}]}})
    result = Engine(sc).run()
    tr = result.trace
    faults = result.extra['faults']
    e = np.abs(tr.reference + tr.compensation[:, 1] - tr.position[:, 1])
    left = int(np.flatnonzero((e > 5e-3) & (np.arange(len(e)) >= 400))[0])
    v_end = np.abs(np.diff(tr.true_position[-3:], axis=0) / T).max()
    drift_others = np.abs(tr.position[-1, [0, 2]] - tr.position[faults[0]['sample'], [0, 2]]).max()
    print(f'collision: |e| left the window at sample {left}, fault {faults[0]["code"]} at sample '
          f'{faults[0]["sample"]} ({faults[0]["sample"] - left} samples later), peak |e| '
          f'{faults[0]["peak_error_m"] * 1e3:.1f} mm; final |v| {v_end * 1e3:.2f} mm/s; other axes moved '
          f'{drift_others * 1e6:.0f} um after the hold')
    assert [f['axis'] for f in faults] == ['axis2'] and faults[0]['code'] == 'following_error'
    assert faults[0]['sample'] - left == 50            # the 51st sample outside: more than 50 ms
    assert v_end < 5e-3
    assert drift_others < 2e-3


# -- estimates -------------------------------------------------------------------------------

def test_estimate_guard_keeps_the_last_good_values():
    nominal_m, nominal_b = np.array([4.6, 5.2, 5.9]), np.array([12.0, 15.0, 18.5])
    coord = Coordinator(CoordinatorConfig(estimate_bounds=EstimateBounds()), nominal_m, nominal_b)
    good_m, good_b = np.array([4.7, 5.1, 6.0]), np.array([13.0, 14.0, 19.0])
    conv = np.ones(3, dtype=bool)
    m, b, use = coord.accept_estimates(good_m, good_b, conv)
    assert np.array_equal(m, good_m) and use.all()
    for bad_m, bad_b in ((np.array([np.nan, 5.1, 6.0]), good_b), (np.array([4.7, -1.0, 6.0]), good_b),
                         (good_m, np.array([13.0, 14.0, 1e6])), (np.array([1e3, 5.1, 6.0]), good_b)):
        m, b, use = coord.accept_estimates(bad_m, bad_b, conv)
        assert np.array_equal(m, good_m) and np.array_equal(b, good_b) and use.all()
    print('estimate guard: refused', coord.rejected_estimates, 'of 4 bad estimates, kept the last good')
    assert coord.rejected_estimates == 4
    # an axis that never had a good estimate falls back to nominal (not usable)
    fresh = Coordinator(CoordinatorConfig(), nominal_m, nominal_b)
    _, _, use = fresh.accept_estimates(np.array([np.inf, 5.0, 5.0]), good_b, conv)
    assert list(use) == [False, True, True]


# -- drives ----------------------------------------------------------------------------------

def test_faulted_drive_ignores_commands_and_stops():
    sc = load_scenario('paper-noload-vgacc', {'duration_s': 1.0})
    # Full current for 0.22 s would pass the drives' 4 m/s: their limits are out of the way here.
    far = DriveLimits(position_min_m=-1e3, position_max_m=1e3, max_velocity_mps=200.0)
    drives = SimulatedDrives(sc.motors, sc.loads, 1000, T, sc.current_loop, 1e-6, sc.quick_stop, sc.nominal_motors,
                             far)
    for _ in range(20):                                 # accelerate every axis
        drives.measure()
        drives.apply(np.full(3, 12.0))
    drives.measure()
    v0 = drives.plant.velocity_mps.copy()
    assert list(drives.fault(np.array([False, True, False]))) == [False, True, False]
    for _ in range(200):
        drives.measure()
        drives.apply(np.full(3, 12.0))                  # axis2's command is ignored
    print(f'drive fault at {v0[1]:.2f} m/s: axis2 |v| {abs(drives.plant.velocity_mps[1]) * 1e3:.2f} mm/s after 200 '
          f'samples, at rest {bool(drives.quick_stop.at_rest[1])}')
    assert drives.quick_stop.at_rest[1] and abs(drives.plant.velocity_mps[1]) < 3e-3
    assert drives.plant.velocity_mps[0] > v0[0]
    assert drives.reset_faults()[1] and not drives.faulted.any()


def test_bring_to_rest_stops_every_axis():
    sc = load_scenario('paper-noload-vgacc', {'duration_s': 1.0})
    drives = SimulatedDrives(sc.motors, sc.loads, 1000, T, sc.current_loop, 1e-6, sc.quick_stop, sc.nominal_motors)
    for _ in range(15):
        drives.measure()
        drives.apply(np.full(3, 12.0))
    figures = drives.bring_to_rest()
    print('bring to rest:', figures)
    assert figures['all_at_rest'] and figures['max_speed_after_mps'] < 3e-3 and figures['time_to_rest_s'] < 0.2


# -- supervision settings --------------------------------------------------------------------

def test_supervision_timeouts_nest_and_name_the_field():
    Supervision()
    with pytest.raises(SupervisionError, match='nest'):
        Supervision(coordinator_timeout_s=5.0)
    with pytest.raises(SupervisionError, match='watchdog_samples'):
        Supervision(watchdog_samples=0)
    with pytest.raises(ScenarioError, match='supervision.watchdog_samples'):
        scenario_from_dict({'name': 'x', 'supervision': {'watchdog_samples': 2.5}})


def test_the_axis_stop_codes_are_the_following_error_monitors():
    """The contract (pmlsm_msgs_py, which imports no control package) names the codes with
    which an axis's controller quick-stops its mover; they are the monitor's, written twice."""
    from pmlsm_axis.monitor import CODES
    from pmlsm_msgs_py.contract.views import AXIS_STOP_CODES, FAULT_CODES
    assert set(AXIS_STOP_CODES) == set(CODES) - {''}
    assert set(AXIS_STOP_CODES) <= set(FAULT_CODES)
