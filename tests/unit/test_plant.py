"""DrivePlant (pmlsm_sim.plant): dq model, 20 kHz PI current loop, mechanics.

Checked against:
* its own sub-stepped saturating path (_step_saturating), which with no limit active must
  give the lifted one-matrix-per-sample path's result to rounding;
* a hand-written 20 kHz recursion of the discrete current loop (ZOH R-L plant + PI with
  K_p = L w_c, K_i = R w_c), and the 1 kHz bandwidth it is tuned for;
* the closed-form response of M dv/dt = F - B v to a constant thrust, up to the current
  loop's lag;
* the voltage limit |u| <= U_dc / sqrt(3), recovered from the current's sub-step increments;
* the spring's static deflection F / k_s; set_mass; parameter validation.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pmlsm_sim.errors import SimConfigError
from pmlsm_sim.motors import PAPER_BENCH_MOTORS, CurrentLoopParams, MotorParams, bench_motors
from pmlsm_sim.plant import I_D, I_Q, STATE_SIZE, V, X, Z_D, Z_Q, DrivePlant

T = 1e-3
WC = 2 * math.pi * 1000.0
MOTOR = PAPER_BENCH_MOTORS[1]      # M 5.2 kg, B 15 N*s/m, k_t 50 N/A, R 3 Ohm, L 15 mH


def _augmented(plant: DrivePlant, iq_ref: np.ndarray, load: np.ndarray) -> np.ndarray:
    sw = np.zeros((plant.n_axes, STATE_SIZE + 2))
    sw[:, :STATE_SIZE] = plant.state
    sw[:, STATE_SIZE] = iq_ref
    sw[:, STATE_SIZE + 1] = load - plant.spring_stiffness_Npm * plant.spring_zero_m
    return sw


def test_lifted_path_equals_substepped_path_without_limits():
    plant = DrivePlant(list(PAPER_BENCH_MOTORS), T, spring_stiffness_Npm=[0.0, 1e4, 0.0],
                       spring_zero_m=[0.0, 1e-3, 0.0])
    shadow = DrivePlant(list(PAPER_BENCH_MOTORS), T, spring_stiffness_Npm=[0.0, 1e4, 0.0],
                        spring_zero_m=[0.0, 1e-3, 0.0])
    rng = np.random.default_rng(4)
    all_axes = np.arange(3)
    lifted, stepped, shadowed = [], [], []
    for _ in range(200):
        iq = rng.uniform(-0.5, 0.5, 3)            # |delta i| <= 1 A: u ~ 94 V/A * 1 A < 185 V
        load = rng.normal(0.0, 1.4, 3)
        stepped.append(plant._step_saturating(all_axes, _augmented(plant, iq, load)))
        shadowed.append(shadow._step_saturating(all_axes, _augmented(shadow, iq, load)))
        shadow.state[:] = shadowed[-1]             # a plant run on the sub-stepped path only
        plant.step(iq, load)
        lifted.append(plant.state.copy())
    assert plant.saturated_samples == 0
    lifted, stepped, shadowed = map(np.array, (lifted, stepped, shadowed))
    scale = np.abs(lifted).max(axis=(0, 1))       # per state column: A, m, m/s, V
    scale[scale == 0] = 1.0
    assert np.abs(stepped - lifted).max(axis=(0, 1)).max() <= 1e-10 * scale.max()
    np.testing.assert_array_less(np.abs(stepped - lifted).max(axis=(0, 1)), 1e-10 * scale)
    np.testing.assert_array_less(np.abs(shadowed - lifted).max(axis=(0, 1)), 1e-10 * scale)
    assert np.abs(lifted[:, :, X]).max() > 1e-3    # it did move


def _current_loop_recursion(motor: MotorParams, iq_ref: float, substeps: int) -> np.ndarray:
    """i_q after each 50 us sub-step, written out by hand (no motion terms: decoupled)."""
    h = 1.0 / 20_000.0
    r, ell = motor.resistance_ohm, motor.inductance_H
    a = math.exp(-r * h / ell)
    g = (1.0 - a) / r                  # ZOH of L di/dt = u - R i
    kp, ki = ell * WC, r * WC
    i, z, out = 0.0, 0.0, []
    for _ in range(substeps):
        e = iq_ref - i
        u = kp * e + z
        i = a * i + g * u
        z += ki * h * e
        out.append(i)
    return np.array(out)


def test_current_step_matches_hand_recursion_and_1khz_bandwidth():
    plant = DrivePlant([MOTOR], sample_time_s=5e-5)       # one 20 kHz sub-step per sample
    assert plant.substeps == 1
    step = 0.5
    iq = []
    for _ in range(40):
        plant.step(np.array([step]), np.zeros(1))
        iq.append(plant.current_dq_A[0, 1])
    iq = np.array(iq) / step
    np.testing.assert_allclose(iq, _current_loop_recursion(MOTOR, 1.0, 40), rtol=0, atol=1e-12)
    assert np.all(plant.current_dq_A[:, 0] == 0.0)       # i_d stays 0
    # First order by pole-zero cancellation: discrete pole 1 - w_c h (1 - R h / 2L) = 0.687,
    # so 63 % is reached after 132 us (the continuous 1 kHz loop: 1/w_c = 159 us).
    t = np.arange(1, 41) * 5e-5
    t63 = np.interp(1 - math.exp(-1), iq, t)
    assert 110e-6 < t63 < 170e-6, f'63 % after {t63 * 1e6:.0f} us'
    np.testing.assert_allclose(iq, 1 - 0.6874 ** np.arange(1, 41), atol=2e-3)


def test_current_after_one_position_sample():
    """At the 1 ms sample: 1 - exp(-2 pi 1000 * 1e-3) = 0.99813 for the continuous 1 kHz loop;
    the 20 kHz loop (pole 0.687 per sub-step, 20 sub-steps) gives 0.99958."""
    plant = DrivePlant([MOTOR], T)
    plant.step(np.array([0.5]), np.zeros(1))
    ratio = plant.current_dq_A[0, 1] / 0.5
    assert abs(ratio - (1 - math.exp(-2 * math.pi))) < 2e-3
    assert ratio == pytest.approx(_current_loop_recursion(MOTOR, 1.0, 20)[-1], abs=1e-12)


def test_constant_current_from_rest_follows_first_order_mechanics():
    """x(t) = (F/B)(t - (M/B)(1 - exp(-B t/M))), F = k_t i_q, delayed by the current loop.

    The thrust lags F by a first-order loop of time constant <= 1/w_c = 159 us (the discrete
    loop is a bit faster, ~134 us), so once it has settled x_ideal - x = v_ideal * lag,
    i.e. between 0.75 and 1.0 times v_ideal / w_c (measured 0.84)."""
    plant = DrivePlant([MOTOR], T)
    i_q = 0.2
    force = MOTOR.force_constant_NpA * i_q
    m, b = MOTOR.mass_kg, MOTOR.viscous_friction_Nspm
    ratios = []
    for k in range(1, 1001):
        plant.step(np.array([i_q]), np.zeros(1))
        t = k * T
        x_ideal = force / b * (t - m / b * (1.0 - math.exp(-b * t / m)))
        v_ideal = force / b * (1.0 - math.exp(-b * t / m))
        if k >= 10:                                  # current settled (10 ms >> 159 us)
            ratios.append((x_ideal - plant.position_m[0]) / (v_ideal / WC))
            assert plant.velocity_mps[0] == pytest.approx(v_ideal, abs=1.1 * force / m / WC)
    ratios = np.array(ratios)
    assert ratios.min() > 0.75 and ratios.max() < 1.0, (ratios.min(), ratios.max())
    assert plant.position_m[0] == pytest.approx(0.448469, rel=1e-3)        # x_ideal(1 s) = 0.44847 m
    assert plant.thrust_N[0] == pytest.approx(force, rel=1e-9)


def _applied_voltage(plant: DrivePlant, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """The dq voltage the drive applied over one sub-step, from the current increments.

    The electrical state obeys L di/dt = u_eff - R i with u_eff = u - emf (emf held over the
    sub-step), so u_eff = (i_next - a i) / g exactly; adding the emf back gives u."""
    h = plant.substep_s
    r, ell = plant.resistance[0], plant.inductance[0]
    a = math.exp(-r * h / ell)
    g = (1 - a) / r
    omega = plant.pi_over_tau[0] * before[V]
    emf_d = -omega * ell * before[I_Q]
    emf_q = omega * (ell * before[I_D] + plant.flux[0])
    u_d = (after[I_D] - a * before[I_D]) / g + emf_d
    u_q = (after[I_Q] - a * before[I_Q]) / g + emf_q
    return np.array([u_d, u_q])


def test_voltage_limit_bounds_the_current_slew():
    plant = DrivePlant([MOTOR], sample_time_s=5e-5)
    u_max = MOTOR.voltage_limit_V                      # 320 / sqrt(3) = 184.75 V
    assert u_max == pytest.approx(184.752, rel=1e-5)
    magnitudes = []
    for _ in range(60):                                # 3 ms of a 12 A (peak) step
        before = plant.state[0].copy()
        plant.step(np.array([12.0]), np.zeros(1))
        magnitudes.append(np.hypot(*_applied_voltage(plant, before, plant.state[0])))
        # di/dt bounded by (U_max - R i - emf) / L in its exact sub-step form.
        omega = plant.pi_over_tau[0] * before[V]
        emf_q = omega * (MOTOR.inductance_H * before[I_D] + plant.flux[0])
        a = math.exp(-MOTOR.resistance_ohm * 5e-5 / MOTOR.inductance_H)
        bound = a * before[I_Q] + (1 - a) * (u_max - emf_q) / MOTOR.resistance_ohm
        assert plant.state[0, I_Q] <= bound + 1e-9
    magnitudes = np.array(magnitudes)
    assert plant.saturated_samples > 0
    assert magnitudes.max() <= u_max * (1 + 1e-9)
    saturated = magnitudes > u_max * (1 - 1e-9)
    assert saturated[:10].all(), 'the first sub-steps of a 12 A step must run at the limit'
    # Limited, the current slews at about (U_max - R i - emf) / L <= 12.3 kA/s (0.62 A per
    # sub-step) instead of reaching 63 % (7.6 A) after 132 us.
    assert plant.current_dq_A[0, 1] > 11.5


def test_saturated_step_leaves_an_L_over_R_tail():
    """Conditional integration keeps the PI integrator near 0 while the voltage is limited, so
    after the limit releases, the integrator still has to build up R i + emf: the error then
    decays with the plant's own (cancelled) time constant L/R = 5 ms, not 1/w_c. Measured:
    11.69 A at 1.5 ms, 11.85 A at 5 ms, 11.95 A at 10 ms for a 12 A command."""
    plant = DrivePlant([MOTOR], sample_time_s=5e-5)
    iq = []
    for _ in range(200):
        plant.step(np.array([12.0]), np.zeros(1))
        iq.append(plant.current_dq_A[0, 1])
    iq = np.array(iq)
    err_5ms, err_10ms = 12.0 - iq[99], 12.0 - iq[199]
    assert 11.5 < iq[29] < 11.9                        # 1.5 ms: most of the way, not all
    assert 0.05 < err_5ms < 0.3
    tail = math.exp(-MOTOR.resistance_ohm * 5e-3 / MOTOR.inductance_H)
    assert err_10ms / err_5ms == pytest.approx(tail, rel=0.05)


def test_voltage_limit_at_the_position_rate():
    """1 ms plant, 12 A step: the sample enters the saturating path; i_q after 1 ms is below
    the largest reachable (U_max / R)(1 - exp(-R T / L)) = 11.3 A, unlike the unlimited 11.995 A."""
    plant = DrivePlant([MOTOR], T)
    plant.step(np.array([12.0]), np.zeros(1))
    assert plant.saturated_samples == 1
    reachable = (MOTOR.voltage_limit_V / MOTOR.resistance_ohm
                 * (1 - math.exp(-MOTOR.resistance_ohm * T / MOTOR.inductance_H)))
    assert plant.current_dq_A[0, 1] < reachable
    assert plant.current_dq_A[0, 1] < 0.99 * 12.0 * _current_loop_recursion(MOTOR, 1.0, 20)[-1]
    # The integrator did not wind up during the limited sub-steps (conditional integration):
    # after the current has arrived, there is no overshoot worth mentioning.
    peak = 0.0
    for _ in range(20):
        plant.step(np.array([12.0]), np.zeros(1))
        peak = max(peak, plant.current_dq_A[0, 1])
    assert peak < 12.0 * 1.01


def test_command_is_clipped_to_peak_current():
    plant = DrivePlant([MOTOR], T)
    for _ in range(30):
        plant.step(np.array([1e3]), np.zeros(1))
    assert plant.current_dq_A[0, 1] == pytest.approx(MOTOR.peak_current_A, rel=1e-3)


@pytest.mark.parametrize('zero_m', [0.0, 2e-3])
def test_spring_static_deflection(zero_m):
    motor = MOTOR.replace(viscous_friction_Nspm=300.0)    # zeta = 300 / (2 sqrt(1e4 * 5.2)) = 0.66
    ks = 1e4
    plant = DrivePlant([motor], T, spring_stiffness_Npm=[ks], spring_zero_m=[zero_m])
    plant.reset([zero_m])
    i_q, f_ext = 0.2, 4.0                                 # thrust 10 N against an external 4 N
    for _ in range(1500):
        plant.step(np.array([i_q]), np.array([f_ext]))
    expected = zero_m + (motor.force_constant_NpA * i_q - f_ext) / ks     # 0.6 mm from the zero
    assert plant.position_m[0] == pytest.approx(expected, abs=1e-12)
    assert abs(plant.velocity_mps[0]) < 1e-12


def test_spring_free_oscillation_frequency():
    """Undamped-ish spring mass: w_d = sqrt(k/M - (B/2M)^2); the zero crossings prove it."""
    ks = 1e4
    plant = DrivePlant([MOTOR], T, spring_stiffness_Npm=[ks])
    plant.reset([1e-3])
    xs = []
    for _ in range(1000):
        plant.step(np.zeros(1), np.zeros(1))
        xs.append(plant.position_m[0])
    xs = np.array(xs)
    crossings = np.flatnonzero(np.diff(np.sign(xs)) != 0)
    period = 2 * np.mean(np.diff(crossings)) * T
    m, b = MOTOR.mass_kg, MOTOR.viscous_friction_Nspm
    w_d = math.sqrt(ks / m - (b / (2 * m)) ** 2)
    assert period == pytest.approx(2 * math.pi / w_d, rel=5e-3)


def test_set_mass_equals_a_plant_built_with_that_mass():
    heavy = MOTOR.replace(mass_kg=9.0)
    changed = DrivePlant([MOTOR], T)
    built = DrivePlant([heavy], T)
    rng = np.random.default_rng(1)
    for _ in range(50):
        iq = rng.uniform(-0.5, 0.5, 1)
        changed.step(iq, np.zeros(1))
        built.step(iq, np.zeros(1))
    assert not np.allclose(changed.state, built.state)       # the masses did differ
    built.state[:] = changed.state
    changed.set_mass(0, 9.0)
    for _ in range(100):
        iq = rng.uniform(-0.5, 0.5, 1)
        changed.step(iq, np.zeros(1))
        built.step(iq, np.zeros(1))
    np.testing.assert_allclose(changed.state, built.state, rtol=1e-12, atol=1e-15)
    assert changed.mass[0] == 9.0


def test_set_mass_changes_the_acceleration():
    plant = DrivePlant(bench_motors(2), T)
    plant.set_mass(1, 2 * plant.mass[0])
    plant.step(np.full(2, 0.3), np.zeros(2))
    plant.step(np.full(2, 0.3), np.zeros(2))
    v0, v1 = plant.velocity_mps
    kt = plant.force_constant
    # Same thrust per kg ratio scaled: v ~ k_t i t / M for t << M/B.
    assert v1 / v0 == pytest.approx((kt[1] / plant.mass[1]) / (kt[0] / plant.mass[0]), rel=0.02)


@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan'), 2000.0])
def test_set_mass_rejects_bad_mass(bad):
    plant = DrivePlant([MOTOR], T)
    with pytest.raises(SimConfigError, match='mass_kg'):
        plant.set_mass(0, bad)
    assert plant.mass[0] == MOTOR.mass_kg


def test_reset():
    plant = DrivePlant(bench_motors(2), T)
    for _ in range(5):
        plant.step(np.full(2, 1.0), np.zeros(2))
    plant.reset([0.01, -0.02])
    np.testing.assert_array_equal(plant.position_m, [0.01, -0.02])
    assert np.all(plant.state[:, [I_D, I_Q, V, Z_D, Z_Q]] == 0)


@pytest.mark.parametrize('field,kwargs', [
    ('mass_kg', {'mass_kg': -1.0}),
    ('mass_kg', {'mass_kg': float('nan')}),
    ('viscous_friction_Nspm', {'viscous_friction_Nspm': -0.1}),
    ('force_constant_NpA', {'force_constant_NpA': 0.0}),
    ('resistance_ohm', {'resistance_ohm': 0.0}),
    ('inductance_H', {'inductance_H': 100.0}),
    ('pole_pitch_m', {'pole_pitch_m': 0.0}),
    ('peak_current_A', {'peak_current_A': -5.0}),
    ('bus_voltage_V', {'bus_voltage_V': float('inf')}),
])
def test_bad_motor_parameters_name_the_field(field, kwargs):
    with pytest.raises(SimConfigError, match=field):
        MOTOR.replace(**kwargs)


@pytest.mark.parametrize('field,kwargs', [
    ('rate_hz', {'rate_hz': 100.0}),
    ('bandwidth_hz', {'bandwidth_hz': 6000.0}),        # > rate / 4
])
def test_bad_current_loop_names_the_field(field, kwargs):
    with pytest.raises(SimConfigError, match=field):
        CurrentLoopParams(**kwargs)


def test_bad_plant_arguments_name_the_field():
    with pytest.raises(SimConfigError, match='sample_time_s'):
        DrivePlant([MOTOR], sample_time_s=0.0)
    with pytest.raises(SimConfigError, match='rate_hz'):
        DrivePlant([MOTOR], sample_time_s=1.03e-3)       # 20.6 sub-steps
    with pytest.raises(SimConfigError, match='spring_stiffness_Npm'):
        DrivePlant([MOTOR], T, spring_stiffness_Npm=[-1.0])
    with pytest.raises(SimConfigError, match='spring_stiffness_Npm'):
        DrivePlant([MOTOR], T, spring_stiffness_Npm=[1.0, 2.0])
    with pytest.raises(SimConfigError, match='spring_zero_m'):
        DrivePlant([MOTOR], T, spring_zero_m=[float('nan')])
    with pytest.raises(SimConfigError, match='motors'):
        DrivePlant([], T)
    with pytest.raises(SimConfigError, match='axes'):
        bench_motors(1)


def test_derived_motor_quantities():
    m = MOTOR
    assert m.flux_linkage_Wb == pytest.approx(50.0 * 0.016 / (1.5 * math.pi))
    assert m.electrical_rate_radpm == pytest.approx(math.pi / 0.016)
    assert m.peak_force_N == pytest.approx(600.0)
    # k_t = 3/2 (pi / tau) psi_f (Eq. 3)
    assert 1.5 * m.electrical_rate_radpm * m.flux_linkage_Wb == pytest.approx(m.force_constant_NpA)
