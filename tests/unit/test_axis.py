"""Position loop of one axis (pmlsm_axis: smc, pid, estimation, axis) against hand values.

* SMC: the first sample (s = 0, so only the feed-forward and target-dynamics terms act) and
  the second (integral state z integrated once by hand, boundary-layer term inside sigma;
  z holds while the reference accelerates),
  computed by hand from the law in smc.py's docstring; saturation clips to the force limit
  and re-bases z so that |s| <= sigma.
* SMC on the nominal plant (DrivePlant with the same motor, 1 um encoder): a 30 mm step
  settles within 2 um and overshoots by less than 2 um within 200 ms.
* PID: pole-placement gains K_p = 3 M w^2, K_i = M w^3, K_d = 3 M w - B by hand; converges.
* Velocity estimator: backward difference through a first-order low-pass, by hand.
* AxisController rejects NaN/inf/wrong-shape inputs with AxisInputError naming the field and
  leaves every state (velocity filter, integral states, outputs) unchanged.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pmlsm_axis.axis import AxisConfig, AxisController, AxisInputError
from pmlsm_axis.errors import AxisConfigError
from pmlsm_axis.estimation import EncoderVelocityEstimator
from pmlsm_axis.observer import ObserverConfig
from pmlsm_axis.pid import PidController, PidGains
from pmlsm_axis.smc import SlidingModeController, SmcGains
from pmlsm_sim.encoder import IncrementalEncoder
from pmlsm_sim.motors import PAPER_BENCH_MOTORS
from pmlsm_sim.plant import DrivePlant

T = 1e-3
M, B, LIMIT = 5.2, 15.0, 600.0
# The hand-worked SMC tests use w = 110, zeta = 1, lambda = 60, eta = 120, epsilon = 20, k = 10,
# sigma = 0.01 (the defaults before the observer; now w = 130, eta = 300, k = 20, see the README).


def _smc(limit: float = LIMIT) -> SlidingModeController:
    """The law with the hand-worked gains of these tests (eta = 120 /s)."""
    return SlidingModeController(np.array([M]), np.array([B]), np.array([limit]),
                                 SmcGains(natural_frequency_radps=110.0, reaching_rate_per_s=120.0,
                                          switching_force_N=10.0))


def _a(x: float) -> np.ndarray:
    return np.array([x])


def test_smc_first_sample_by_hand():
    """s(0) = 0: F = B v + M a - M (w^2 x1 + 2 zeta w x2)
    = 15 * 0.05 + 5.2 * 0.3 - 5.2 (12100 * 2e-4 + 220 * (-0.01)) = 0.75 + 1.56 - 5.2 * 0.22 = 1.166 N."""
    smc = _smc()
    force = smc.update(0.0, T, _a(2e-4), _a(-0.01), _a(0.05), _a(0.3))
    assert force[0] == pytest.approx(1.166, abs=1e-12)
    assert smc.surface[0] == 0.0
    # z(0) = lambda x1 + x2 = 0.002, not integrated while the reference accelerates (a = 0.3).
    assert smc.z[0] == pytest.approx(0.002, abs=1e-15)
    # At rest (a = 0) it integrates: z += T (lambda x2 - (w^2 x1 + 2 zeta w x2))
    #      = 0.002 + 1e-3 (-0.6 - 0.22) = 0.00118.
    rest = _smc()
    rest.update(0.0, T, _a(2e-4), _a(-0.01), _a(0.05), _a(0.0))
    assert rest.z[0] == pytest.approx(0.00118, abs=1e-15)


def test_smc_second_sample_by_hand():
    """x1 = 1.9e-4, x2 = -0.012, v = 0.04, a = 0:
    C x = 60 * 1.9e-4 - 0.012 = -0.0006; s = -0.0006 - 0.00118 = -0.00178 (inside sigma = 0.01);
    w^2 x1 + 2 w x2 = 2.299 - 2.64 = -0.341; |X| = hypot(0.0114, 0.012) = 0.0165517;
    F = 0.6 + 0 + 5.2 * 0.341 + 5.2 * 120 * 0.00178 + (5.2 * 20 * 0.0165517 + 10) * 0.178
      = 0.6 + 1.7732 + 1.11072 + 2.086406 = 5.570326 N."""
    smc = _smc()
    smc.update(0.0, T, _a(2e-4), _a(-0.01), _a(0.05), _a(0.0))      # a = 0: z integrates
    force = smc.update(T, T, _a(1.9e-4), _a(-0.012), _a(0.04), _a(0.0))
    norm_x = math.hypot(60 * 1.9e-4, 0.012)
    expected = 0.6 + 5.2 * 0.341 + 5.2 * 120 * 0.00178 + (5.2 * 20 * norm_x + 10) * 0.178
    assert expected == pytest.approx(5.570326, abs=1e-6)
    assert force[0] == pytest.approx(expected, rel=1e-12)
    assert smc.surface[0] == pytest.approx(-0.00178, abs=1e-15)
    # z += T (60 * -0.012 + 0.341) = 0.00118 - 0.000379 = 0.000801
    assert smc.z[0] == pytest.approx(0.000801, abs=1e-15)


def test_smc_switching_term_saturates_outside_boundary_layer():
    smc = _smc(limit=1e6)
    smc.update(0.0, T, _a(0.0), _a(0.0), _a(0.0), _a(0.0))       # z = 0
    force = smc.update(T, T, _a(0.0), _a(0.05), _a(0.0), _a(0.0))  # s = 0.05 = 5 sigma
    # F = -M (2 w x2) - M eta s - (M eps |X| + k) * 1 = -57.2 - 31.2 - (5.2 + 10) = -103.6 N
    assert force[0] == pytest.approx(-5.2 * 220 * 0.05 - 5.2 * 120 * 0.05 - (5.2 * 20 * 0.05 + 10), rel=1e-12)
    assert force[0] == pytest.approx(-103.6, abs=1e-9)


def test_smc_saturation_clips_and_rebases_integral():
    smc = _smc()
    x1 = -0.03                                   # 30 mm behind the reference
    force = smc.update(0.0, T, _a(x1), _a(0.0), _a(0.0), _a(0.0))
    # Unlimited: -M w^2 x1 = 5.2 * 12100 * 0.03 = 1887.6 N > 600 N.
    assert force[0] == LIMIT and smc.saturated[0]
    cx = 60 * x1
    assert abs(cx - smc.z[0]) <= 0.01 + 1e-15     # |s| <= sigma after re-basing
    assert cx - smc.z[0] == pytest.approx(-0.01, abs=1e-15)   # unclipped it would be -0.363
    free = _smc(limit=1e6)
    assert free.update(0.0, T, _a(x1), _a(0.0), _a(0.0), _a(0.0))[0] == pytest.approx(1887.6, rel=1e-12)
    assert cx - free.z[0] == pytest.approx(1e-3 * 12100 * x1, rel=1e-12)   # -0.363: not re-based
    # The next saturated sample starts from |s| = sigma, not from the accumulated -0.363.
    force = smc.update(T, T, _a(x1), _a(0.0), _a(0.0), _a(0.0))
    assert smc.surface[0] == pytest.approx(-0.01, abs=1e-15)
    assert force[0] == LIMIT


def test_smc_vectorised_axes_are_independent():
    smc = SlidingModeController(np.array([5.2, 4.6]), np.array([15.0, 12.0]), np.array([600.0, 576.0]),
                                SmcGains(natural_frequency_radps=110.0, reaching_rate_per_s=120.0,
                                         switching_force_N=10.0))
    f = smc.update(0.0, T, np.array([2e-4, -0.03]), np.array([-0.01, 0.0]), np.array([0.05, 0.0]), np.array([0.3, 0.0]))
    assert f[0] == pytest.approx(1.166, abs=1e-12)
    assert f[1] == 576.0


def test_smc_rejects_bad_gains_and_dt():
    with pytest.raises(AxisConfigError, match='boundary_layer_mps'):
        SlidingModeController(np.array([M]), np.array([B]), np.array([LIMIT]), SmcGains(boundary_layer_mps=0.0))
    with pytest.raises(AxisConfigError, match='nominal_mass_kg'):
        SlidingModeController(np.array([-1.0]), np.array([B]), np.array([LIMIT]))
    with pytest.raises(AxisConfigError, match='dt'):
        _smc().update(0.0, 0.0, _a(0.0), _a(0.0), _a(0.0), _a(0.0))


def _step_response(controller: str, motor, n: int, target: float = 0.03):
    plant = DrivePlant([motor], T)
    encoder = IncrementalEncoder(1)
    axes = AxisController([AxisConfig(controller=controller, nominal_mass_kg=motor.mass_kg,
                                      nominal_friction_Nspm=motor.viscous_friction_Nspm,
                                      force_constant_NpA=motor.force_constant_NpA,
                                      peak_current_A=motor.peak_current_A)])
    x = np.zeros(n)
    for k in range(n):
        y = encoder.read(plant.position_m)
        iq = axes.update(k * T, T, y, target, 0.0, 0.0, np.zeros(1))
        plant.step(iq, np.zeros(1))
        x[k] = plant.position_m[0]                 # true position at t = (k + 1) T
    return x, plant


@pytest.mark.parametrize('motor', PAPER_BENCH_MOTORS, ids=lambda m: m.name)
def test_smc_settles_30mm_step_on_nominal_plant(motor):
    x, plant = _step_response('smc', motor, 400)
    err_um = (x - 0.03) * 1e6
    outside = np.flatnonzero(np.abs(err_um) > 2.0)
    settle_ms = (outside[-1] + 2) if outside.size else 0      # x[k] is at (k + 1) ms
    overshoot_um = err_um.max()
    # Measured: settles in 119-122 ms, overshoot 1.03-1.06 um (the 1 um encoder's limit cycle).
    assert settle_ms <= 200, f'{motor.name}: settled after {settle_ms} ms'
    assert overshoot_um < 2.0, f'{motor.name}: overshoot {overshoot_um:.2f} um'
    assert np.abs(err_um[200:]).max() < 2.0
    assert plant.saturated_samples > 0                 # a 30 mm step does hit the drive's limits


def test_pid_gains_by_pole_placement():
    pid = PidController(np.array([5.2, 4.6]), np.array([15.0, 12.0]), np.array([600.0, 576.0]), PidGains(70.0))
    # (s + w)^3 = s^3 + 3 w s^2 + 3 w^2 s + w^3 against M s^3 + (B + K_d) s^2 + K_p s + K_i.
    np.testing.assert_allclose(pid.kp, [3 * 5.2 * 4900, 3 * 4.6 * 4900])            # 76440, 67620
    np.testing.assert_allclose(pid.ki, [5.2 * 343000, 4.6 * 343000])                 # 1.7836e6
    np.testing.assert_allclose(pid.kd, [3 * 5.2 * 70 - 15, 3 * 4.6 * 70 - 12])       # 1077, 954
    closed = np.roots([5.2, 15.0 + pid.kd[0], pid.kp[0], pid.ki[0]])
    np.testing.assert_allclose(closed, [-70.0] * 3, atol=0.1)    # triple root (numerically split)


def test_pid_first_samples_and_anti_windup():
    pid = PidController(np.array([5.2]), np.array([15.0]), np.array([600.0]))
    kp, kd = 3 * 5.2 * 4900, 3 * 5.2 * 70 - 15
    # Small error: F = K_p e + K_d de with e = -x1 = 1e-4, de = -x2 = 0.01.
    f = pid.update(0.0, T, _a(-1e-4), _a(-0.01), _a(0.0), _a(0.0))
    assert f[0] == pytest.approx(kp * 1e-4 + kd * 0.01, rel=1e-12)
    assert pid.integral[0] == pytest.approx(1e-7)
    # Large error, saturated, same sign: the integral holds.
    f = pid.update(T, T, _a(-0.03), _a(0.0), _a(0.0), _a(0.0))
    assert f[0] == 600.0 and pid.saturated[0]
    assert pid.integral[0] == pytest.approx(1e-7)


def test_pid_converges_on_nominal_plant():
    motor = PAPER_BENCH_MOTORS[1]
    x, _ = _step_response('pid', motor, 1500)
    err_um = (x - 0.03) * 1e6
    # Measured: 4.1 mm overshoot (the integral's zero), within 2 um from 225 ms on.
    assert np.abs(err_um[500:]).max() < 2.0, f'max |e| after 0.5 s = {np.abs(err_um[500:]).max():.2f} um'
    assert err_um.max() > 1000.0        # the baseline does overshoot, unlike the SMC


def test_velocity_estimator_by_hand():
    est = EncoderVelocityEstimator(1, cutoff_hz=250.0)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 250.0 * T)      # 0.792120
    assert alpha == pytest.approx(0.792120, abs=1e-6)
    assert est.update(0.0, T, _a(5e-3))[0] == 0.0           # first sample: no history
    v = est.update(T, T, _a(5e-3 + 1e-6))[0]                 # raw 1 mm/s
    assert v == pytest.approx(alpha * 1e-3, rel=1e-12)
    v2 = est.update(2 * T, T, _a(5e-3 + 3e-6))[0]            # raw 2 mm/s
    assert v2 == pytest.approx(v + alpha * (2e-3 - v), rel=1e-12)
    v3 = est.update(3 * T, T, _a(5e-3 + 3e-6))[0]            # standing: raw 0
    assert v3 == pytest.approx(v2 * (1 - alpha), rel=1e-12)
    est.reset()
    assert est.update(4 * T, T, _a(1.0))[0] == 0.0           # no jump from the old position


def test_velocity_estimator_bad_cutoff():
    with pytest.raises(AxisConfigError, match='cutoff_hz'):
        EncoderVelocityEstimator(1, cutoff_hz=0.5)


def test_axis_controller_current_command():
    axes = AxisController([AxisConfig(nominal_mass_kg=5.2, nominal_friction_Nspm=15.0, force_constant_NpA=50.0)] * 2)
    iq = axes.update(0.0, T, np.array([0.0, 0.0]), 1e-5, 0.0, 0.0, np.array([0.0, -1e-5]))
    # Axis 1: x1 = -1e-5, s = 0 on the first sample, F = M w^2 |x1| = 5.2 * 130^2 * 1e-5 = 0.87880 N
    # -> 0.017576 A (the observer starts at rest with no load). Axis 2 tracks r + c = 0.
    np.testing.assert_allclose(axes.force_N, [5.2 * 16900 * 1e-5, 0.0], atol=1e-12)
    np.testing.assert_allclose(iq, axes.force_N / 50.0)
    iq = axes.update(T, T, np.array([0.0, 0.0]), 1.0, 0.0, 0.0, np.zeros(2))
    np.testing.assert_array_equal(iq, [12.0, 12.0])        # clipped to the peak current


def _state(axes: AxisController) -> dict:
    law = axes.law
    out = {'v': axes.velocity.velocity.copy(), 'last': axes.velocity.last_position_m.copy(),
           'started': axes.velocity.started, 'force': axes.force_N.copy(), 'iq': axes.iq_ref_A.copy(),
           'observer': axes.observer.state.copy(), 'observer_started': axes.observer.started}
    if isinstance(law, SlidingModeController):
        out.update(z=law.z.copy(), surface=law.surface.copy(), law_started=law.started)
    else:
        out.update(integral=law.integral.copy())
    return out


GOOD = {'position_m': np.array([1e-3, 2e-3]), 'reference_m': 0.03, 'reference_rate_mps': 0.0,
        'reference_accel_mps2': 0.0, 'compensation_m': np.zeros(2)}


@pytest.mark.parametrize('controller', ['smc', 'pid'])
@pytest.mark.parametrize('field,bad', [
    ('position_m', np.array([np.nan, 0.0])),
    ('position_m', np.array([0.0, np.inf])),
    ('position_m', np.zeros(3)),
    ('reference_m', np.inf),
    ('reference_rate_mps', np.array([0.0, np.nan])),
    ('reference_accel_mps2', np.zeros((2, 1))),
    ('compensation_m', np.array([0.0, -np.inf])),
    ('compensation_m', np.zeros(1)),
    ('applied_force_N', np.array([np.nan, 0.0])),
])
def test_axis_controller_rejects_bad_input_and_keeps_state(controller, field, bad):
    axes = AxisController([AxisConfig(controller=controller)] * 2)
    for k in range(3):                                     # some history in every state
        axes.update(k * T, T, np.array([1e-3, 2e-3]) * k, 0.03, 0.0, 0.0, np.zeros(2))
    before = _state(axes)
    args = dict(GOOD, **{field: bad})
    with pytest.raises(AxisInputError, match=field):
        axes.update(3 * T, T, **args)
    after = _state(axes)
    for key, value in before.items():
        np.testing.assert_array_equal(after[key], value, err_msg=key)
    # And the next good sample gives what it would have given without the rejected one.
    twin = AxisController([AxisConfig(controller=controller)] * 2)
    for k in range(3):
        twin.update(k * T, T, np.array([1e-3, 2e-3]) * k, 0.03, 0.0, 0.0, np.zeros(2))
    np.testing.assert_array_equal(axes.update(3 * T, T, **GOOD), twin.update(3 * T, T, **GOOD))


def test_axis_config_validation():
    with pytest.raises(AxisConfigError, match='controller'):
        AxisConfig(controller='lqr')
    with pytest.raises(AxisConfigError, match='controller'):
        AxisController([AxisConfig(controller='smc'), AxisConfig(controller='pid')])
    with pytest.raises(AxisConfigError, match='configs'):
        AxisController([])
    with pytest.raises(AxisConfigError, match='force_constant_NpA'):
        AxisController([AxisConfig(force_constant_NpA=0.0)])


def test_axis_controller_feeds_the_observers_load_estimate_forward():
    """A mover pushed by a constant 30 N load: the observer (fed with the thrust the drive held)
    finds the load, the command carries it, and the axis holds its target to the encoder's
    1 um; with the load feed-forward off the same run needs the sliding variable to carry it."""
    motor = PAPER_BENCH_MOTORS[1]

    def hold(observer: ObserverConfig) -> tuple[float, float]:
        plant = DrivePlant([motor], T)
        encoder = IncrementalEncoder(1)
        axes = AxisController([AxisConfig(nominal_mass_kg=motor.mass_kg,
                                          nominal_friction_Nspm=motor.viscous_friction_Nspm,
                                          force_constant_NpA=motor.force_constant_NpA, observer=observer)])
        held = np.zeros(1)
        loads, errors = [], []
        for k in range(1500):
            y = encoder.read(plant.position_m)
            iq = axes.update(k * T, T, y, 0.0, 0.0, 0.0, np.zeros(1), None, held)
            held = axes.force_constant * iq
            plant.step(iq, np.array([30.0]))
            if k >= 1000:
                loads.append(axes.observer.load_force_N[0])
                errors.append(abs(plant.position_m[0]))
        return float(np.mean(loads)), float(np.max(errors))

    # The 1 um encoder makes the estimate toggle by a few N from sample to sample (the
    # observer's gain on a one-increment innovation); its mean is the load.
    load, error = hold(ObserverConfig())
    assert load == pytest.approx(30.0, abs=0.5)
    assert error < 2e-6
    load_off, _ = hold(ObserverConfig(load_feedforward=False))
    assert load_off == pytest.approx(30.0, abs=0.5)           # still estimated, just not used


@pytest.mark.parametrize('law', ['smc', 'pid'])
def test_retune_keeps_the_state_and_refuses_bad_gains(law):
    """A live change of gains (axis_node's smc.* / pid.* parameters): the same gains again
    change nothing, bit for bit; new gains act from the next sample without restarting the
    law; a gain out of range raises naming it and leaves the controller as it was."""
    base = AxisConfig(controller=law)
    twin, retuned = AxisController([base]), AxisController([base])

    def step(c, k):
        return c.update(k * 1e-3, 1e-3, np.array([1e-7 * k]), np.array([2e-5 if k > 5 else 0.0]),
                        np.zeros(1), np.zeros(1), np.zeros(1)).copy()
    for k in range(40):
        for c in (twin, retuned):
            step(c, k)
    retuned.retune([base])
    assert all(np.array_equal(step(twin, k), step(retuned, k)) for k in range(40, 60))
    if law == 'smc':
        stiffer = dataclasses.replace(base, smc=dataclasses.replace(base.smc, natural_frequency_radps=200.0))
    else:
        stiffer = dataclasses.replace(base, pid=dataclasses.replace(base.pid, pole_radps=120.0))
    before = twin.law.parameters.copy()
    law_state = [getattr(twin.law, a).copy() for a in ('z', 'surface', 'integral') if hasattr(twin.law, a)]
    estimators = (twin.observer.state.copy(), twin.load_feedforward_N.copy(), twin.force_N.copy())
    twin.retune([stiffer])
    assert not np.array_equal(twin.law.parameters, before)
    kept = [getattr(twin.law, a) for a in ('z', 'surface', 'integral') if hasattr(twin.law, a)]
    assert law_state and all(np.array_equal(a, b) for a, b in zip(law_state, kept))     # the state was kept
    assert all(np.array_equal(a, b) for a, b in zip(estimators, (twin.observer.state, twin.load_feedforward_N,
                                                                  twin.force_N)))
    assert np.any(law_state[0] != 0.0)                # (a state worth keeping: 40 samples of history)
    assert not np.array_equal(step(twin, 60), step(retuned, 60))       # the new gains act
    with pytest.raises(AxisConfigError, match='natural_frequency_radps|pole_radps'):   # refused when built
        SmcGains(natural_frequency_radps=0.0) if law == 'smc' else PidGains(pole_radps=0.0)
    # ... and by retune, for gains that got past the dataclass's own check
    gains = dataclasses.replace(base.smc) if law == 'smc' else dataclasses.replace(base.pid)
    object.__setattr__(gains, 'natural_frequency_radps' if law == 'smc' else 'pole_radps', 0.0)
    bad = dataclasses.replace(base, smc=gains) if law == 'smc' else dataclasses.replace(base, pid=gains)
    kept = twin.law.parameters.copy()
    with pytest.raises(ValueError, match='natural_frequency_radps|pole_radps'):
        twin.retune([bad])
    assert np.array_equal(twin.law.parameters, kept)
    with pytest.raises(AxisConfigError, match='only the smc and pid gains'):
        twin.retune([dataclasses.replace(stiffer, nominal_mass_kg=9.0)])


def test_the_nominal_model_ranges_are_declared_once_and_named_when_broken():
    """Both position laws check their mover model against one declaration (NominalModel),
    which AxisConfig shares: the error names the field and its range."""
    from pmlsm_axis._checks import NominalModel
    from pmlsm_axis.smc import SlidingModeController
    from pmlsm_msgs_py.core.spec import specs
    for name in ('nominal_mass_kg', 'nominal_friction_Nspm'):
        assert specs(AxisConfig)[name] == specs(NominalModel)[name]
    for law in (SlidingModeController, PidController):
        broken = r' = .* outside the allowed range '
        with pytest.raises(AxisConfigError, match=r'nominal_mass_kg' + broken + r'\[0.001, 10000.0\]'):
            law(np.array([5.0, 0.0]), np.array([15.0, 15.0]), np.array([600.0, 600.0]))
        with pytest.raises(AxisConfigError, match=r'nominal_friction_Nspm' + broken + r'\[0.0, 100000.0\]'):
            law(np.array([5.0]), np.array([-1.0]), np.array([600.0]))
        with pytest.raises(AxisConfigError, match=r'force_limit_N' + broken + r'\[0.001, 1000000.0\]'):
            law(np.array([5.0]), np.array([15.0]), np.array([np.nan]))
