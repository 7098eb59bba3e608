"""The fused sample of the position loop against the chain of its per-step classes, bit for bit.

:meth:`pmlsm_axis.axis.AxisController.update` runs one sample of every axis through one numba
kernel, :func:`pmlsm_axis.kernels.axis_sample`. Production never calls the per-step classes'
own methods; this file calls them, in the order the kernel runs its steps, and checks that
every output and every state is *identical* (same bits, not approximately equal) after every
sample:

1. velocity: :meth:`ExtendedStateObserver.update` (fed with the thrust held since the last
   sample), then the low-pass of its load force F_L (coefficient 1 - exp(-2 pi f_c dt); no
   class has a method for it, so the test writes out the kernel's one line), or, with the
   observer disabled, :meth:`EncoderVelocityEstimator.update`;
2. target r + c clamped by :meth:`SoftLimits.clamp` (its rate and acceleration feed-forward
   dropped on the clamped axes);
3. thrust from :meth:`SlidingModeController.update` or :meth:`PidController.update` with
   x1 = y - target, x2 = v - dr/dt (plus the load feed-forward), then
   :meth:`SoftLimits.brake`;
4. :meth:`FollowingErrorMonitor.update` on the plain reference;
5. i_q* = F / k_t within +-I_peak (numpy, as AxisController writes it); an axis whose fault
   latched is handed to :meth:`QuickStop.engage` and from then on takes
   :meth:`QuickStop.force`. The thrust held for the next sample is k_t i_q*.

Compared after each sample: i_q*, F, target, velocity, held thrust; the observer state, load
feed-forward, velocity filter; the law's z / surface / integral / saturated; the soft limits'
clamped flags and counters; every array of the monitor (armed, counters, fault, code, peak,
fault sample, last reference); the quick stop's arrays. Float arrays are compared as bytes
(so -0.0 != 0.0 and NaN == the same NaN), the others with np.array_equal.

Cases: SMC and PID, observer on and off, the thrust fed back either by default (the
controller's own last k_t i_q*) or given as its last thrust command, three axes with
different masses, motors, gains, soft limits and windows; 450 samples of a simulated motion
(1 um encoder) under a minimum-jerk move and then a +-30 mm square wave, non-zero
compensation, one lost sample (dt = 2 T), faults and a reset of the faults. The run must
clamp, brake, saturate, disarm and re-arm windows and latch a fault (checked, so a change of
tuning cannot make the comparison vacuous). A hypothesis property then draws random finite
inputs and settings: 1-4 axes, either law, observer and load feed-forward on or off, a random
walk of positions that may pass the soft limits, piecewise constant references with steps
(one value for all axes, or r + c_i per axis with the plain r given), rates, accelerations
(often exactly 0), compensations, fed-back thrusts, sample times of 0.5, 1 and 2 ms, random
gains, limits and windows, and sometimes a reset of the faults.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

# QuickStop as AxisController imports it (the module has moved between packages).
from pmlsm_axis.axis import AxisConfig, AxisController, QuickStop
from pmlsm_axis.estimation import EncoderVelocityEstimator
from pmlsm_axis.limits import SoftLimitConfig, SoftLimits
from pmlsm_axis.monitor import FollowingErrorConfig, FollowingErrorMonitor
from pmlsm_axis.observer import ExtendedStateObserver, ObserverConfig
from pmlsm_axis.pid import PidController, PidGains
from pmlsm_axis.smc import SlidingModeController, SmcGains

T = 1e-3
ENCODER_M = 1e-6


def _gains(configs: list[AxisConfig], attribute: str, cls: type) -> object:
    """The per-axis gains of ``configs`` (``smc`` or ``pid``) as one object of arrays."""
    return cls(**{name: np.array([getattr(getattr(c, attribute), name) for c in configs])
                  for name in cls.__dataclass_fields__})


class ChainedAxes:
    """The per-step classes of the position loop of ``configs``, each called with its own
    update method, in the order of :func:`pmlsm_axis.kernels.axis_sample`."""

    def __init__(self, configs: list[AxisConfig]) -> None:
        first = configs[0]
        self.n_axes = n = len(configs)
        mass = np.array([c.nominal_mass_kg for c in configs])
        friction = np.array([c.nominal_friction_Nspm for c in configs])
        self.force_constant = np.array([c.force_constant_NpA for c in configs], dtype=float)
        self.peak_current = np.array([c.peak_current_A for c in configs], dtype=float)
        limit = self.force_constant * self.peak_current
        self.observer_config = obs = first.observer
        self.velocity = EncoderVelocityEstimator(n, first.velocity_cutoff_hz)
        self.observer = ExtendedStateObserver(mass, friction, obs.bandwidth_radps)
        self.use_feedforward = obs.enabled and obs.load_feedforward
        self.load_feedforward_N = np.zeros(n)
        if first.controller == 'smc':
            self.law = SlidingModeController(mass, friction, limit, _gains(configs, 'smc', SmcGains))
        else:
            self.law = PidController(mass, friction, limit, _gains(configs, 'pid', PidGains))
        self.limits = SoftLimits([c.soft_limits for c in configs], mass, friction, limit)
        self.monitor = FollowingErrorMonitor([c.following_error for c in configs])
        # The quick stop's measurement delay allows for the estimator's lag (axis.py).
        lag = 1.0 / obs.bandwidth_radps if obs.enabled else 1.0 / (2.0 * math.pi * first.velocity_cutoff_hz)
        stop = dataclasses.replace(first.quick_stop)
        object.__setattr__(stop, 'measurement_delay_s', first.quick_stop.measurement_delay_s + lag)
        self.quick_stop = QuickStop(mass, friction, limit, stop)
        self.held = np.zeros(n)
        self.force_N = self.target_m = self.velocity_mps = self.iq_ref_A = np.zeros(n)

    def _current(self, force: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(force / self.force_constant, -self.peak_current), self.peak_current)

    def update(self, t: float, dt: float, position_m: np.ndarray, reference_m: float | np.ndarray,
               reference_rate_mps: float | np.ndarray, reference_accel_mps2: float | np.ndarray,
               compensation_m: np.ndarray, plain_reference_m: float | np.ndarray | None = None,
               applied_force_N: np.ndarray | None = None) -> np.ndarray:
        """The arguments of :meth:`AxisController.update`."""
        n = self.n_axes
        y = np.asarray(position_m, dtype=float)
        held = self.held if applied_force_N is None else \
            np.broadcast_to(np.asarray(applied_force_N, dtype=float), (n,)).copy()
        # 1. velocity (and the observer's load force, low-passed)
        if self.observer_config.enabled:
            v = self.observer.update(dt, y, held).copy()
            ff_alpha = 1.0 - math.exp(-2.0 * math.pi * self.observer_config.feedforward_cutoff_hz * dt)
            self.load_feedforward_N += ff_alpha * (self.observer.load_force_N - self.load_feedforward_N)
        else:
            v = self.velocity.update(t, dt, y).copy()
        # 2. clamped target; no rate or acceleration feed-forward while clamped
        target = np.broadcast_to(np.add(reference_m, compensation_m), (n,)).astype(float)
        self.limits.clamp(target)
        clamped = self.limits.clamped
        rate = np.where(clamped, 0.0, np.broadcast_to(np.asarray(reference_rate_mps, dtype=float), (n,)))
        accel = np.where(clamped, 0.0, np.broadcast_to(np.asarray(reference_accel_mps2, dtype=float), (n,)))
        # 3. position law, braking envelope
        x1 = y - target
        x2 = v - rate
        force = self.law.update(t, dt, x1, x2, v, accel, self.load_feedforward_N if self.use_feedforward else None)
        force = self.limits.brake(y, v, force)
        # 4. following-error window
        new = self.monitor.update(dt, reference_m if plain_reference_m is None else plain_reference_m, target, y)
        # 5. current command; the quick stop of a faulted axis
        iq = self._current(force)
        if new.any():
            self.quick_stop.engage(new, v)
        if self.quick_stop.engaged:
            force = np.where(self.quick_stop.active, self.quick_stop.force(dt, v), force)
            iq = self._current(force)
        self.force_N, self.target_m, self.velocity_mps, self.iq_ref_A = force, target, v, iq
        self.held = self.force_constant * iq
        return iq

    def reset_faults(self) -> None:
        """:meth:`AxisController.reset_faults` on the per-step classes."""
        if self.monitor.fault.any() or self.quick_stop.active.any():
            self.law.reset()
        self.monitor.reset()
        self.quick_stop.release()


def _states(axes: AxisController | ChainedAxes, held: np.ndarray) -> dict[str, object]:
    """Every output and state the two paths must agree on, by step."""
    law, limits, mon, stop = axes.law, axes.limits, axes.monitor, axes.quick_stop
    states = {
        'output.iq_ref_A': axes.iq_ref_A, 'output.force_N': axes.force_N, 'output.target_m': axes.target_m,
        'output.velocity_mps': axes.velocity_mps, 'output.held_force_N': held,
        'velocity.velocity': axes.velocity.velocity, 'velocity.last': axes.velocity.last_position_m,
        'observer.state': axes.observer.state, 'observer.load_feedforward_N': axes.load_feedforward_N,
        'law.saturated': law.saturated,
        'limits.clamped': limits.clamped, 'limits.clamped_samples': limits.clamped_samples,
        'limits.braking_samples': limits.braking_samples,
        'monitor.fault': mon.fault, 'monitor.code': mon.code_index, 'monitor.fault_sample': mon.fault_sample,
        'monitor.peak_error_m': mon.peak_error_m, 'monitor.armed': mon.armed, 'monitor.since_step': mon.since_step,
        'monitor.inside_for': mon.inside_for, 'monitor.outside_for': mon.outside_for,
        'monitor.last_reference': mon.last_reference, 'monitor.samples': mon.samples,
        'quick_stop.active': stop.active, 'quick_stop.at_rest': stop.at_rest,
        'quick_stop.velocity_ref': stop.velocity_ref, 'quick_stop.engaged_velocity': stop.engaged_velocity,
        'quick_stop.samples': stop.samples, 'quick_stop.rest_count': stop._rest_count,
        'quick_stop.engaged': stop.engaged,
    }
    if isinstance(law, SlidingModeController):
        states.update({'law.z': law.z, 'law.surface': law.surface, 'law.started': law.started})
    else:
        states['law.integral'] = law.integral
    return states


def _identical(a: object, b: object) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return False
    if a.dtype.kind == 'f' and b.dtype.kind == 'f':
        return a.astype(np.float64).tobytes() == b.astype(np.float64).tobytes()
    return np.array_equal(a, b)


def _differences(fused: AxisController, chained: ChainedAxes) -> list[str]:
    """What differs after a sample, as 'step.state: fused ... chained ...' lines."""
    ours = _states(fused, fused._held)
    theirs = _states(chained, chained.held)
    lines = []
    for name in ours:
        if not _identical(ours[name], theirs[name]):
            a, b = np.asarray(ours[name]), np.asarray(theirs[name])
            line = f'{name}: fused {a.tolist()!r} chained {b.tolist()!r}'      # shortest exact reprs
            if a.shape == b.shape and a.dtype.kind == 'f':
                line += f' (fused - chained {(a - b).tolist()!r})'
            lines.append(line)
    return lines


def _assert_same(fused: AxisController, chained: ChainedAxes, sample: int) -> None:
    differences = _differences(fused, chained)
    assert not differences, f'fused and chained paths differ after sample {sample}:\n' + '\n'.join(differences)


# -- a realistic run ---------------------------------------------------------------------------

MASSES = (3.2, 5.2, 8.0)                 # nominal movers, kg
TRUE_MASS_FACTOR = np.array([1.15, 0.9, 1.0])
FRICTIONS = (10.0, 15.0, 20.0)           # N*s/m
N_SAMPLES = 450
LOST_SAMPLE = 260                        # dt = 2 T at this sample
RESET_SAMPLE = 330                       # reset_faults() before this sample


def _configs(controller: str, observer: bool) -> list[AxisConfig]:
    """Three different axes: the second has its upper soft limit inside the square wave
    (clamped target, braking), the third a tight following-error window (its move times out)."""
    motors = ((50.0, 12.0), (45.0, 12.0), (60.0, 12.0))          # k_t N/A, I_peak A
    omegas, poles = (130.0, 110.0, 150.0), (70.0, 60.0, 80.0)
    limits = (SoftLimitConfig(), SoftLimitConfig(max_m=0.025), SoftLimitConfig())
    windows = (FollowingErrorConfig(), FollowingErrorConfig(),
               FollowingErrorConfig(window_m=5e-4, timeout_s=5e-3, settle_s=5e-3, move_timeout_s=0.03))
    return [AxisConfig(controller=controller, nominal_mass_kg=m, nominal_friction_Nspm=b, force_constant_NpA=kt,
                       peak_current_A=ip, observer=ObserverConfig(enabled=observer),
                       smc=SmcGains(natural_frequency_radps=w), pid=PidGains(pole_radps=p), soft_limits=lim,
                       following_error=fe)
            for m, b, (kt, ip), w, p, lim, fe in zip(MASSES, FRICTIONS, motors, omegas, poles, limits, windows)]


def _reference(k: int) -> tuple[float, float, float]:
    """(r m, dr/dt m/s, d2r/dt2 m/s^2) at sample k: a 10 mm minimum-jerk move over 60 ms from
    10 ms on, then from sample 100 a +-30 mm square wave of period 200 samples."""
    if k >= 100:
        return (0.03 if (k // 100) % 2 == 1 else -0.03), 0.0, 0.0
    t0, duration, distance = 0.01, 0.06, 0.01
    tau = min(max((k * T - t0) / duration, 0.0), 1.0)
    if tau in (0.0, 1.0):
        return distance * tau, 0.0, 0.0
    r = distance * (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5)
    rate = distance / duration * (30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4)
    accel = distance / duration ** 2 * (60 * tau - 180 * tau ** 2 + 120 * tau ** 3)
    return r, rate, accel


class _Plant:
    """Three movers (true mass off the nominal one, a spring and a constant load) under the
    thrust k_t i_q* held over each sample, integrated in 10 sub-steps; 1 um encoder."""

    def __init__(self, force_constant: np.ndarray) -> None:
        self.mass = np.array(MASSES) * TRUE_MASS_FACTOR
        self.friction = np.array(FRICTIONS)
        self.force_constant = force_constant
        self.x = np.zeros(3)
        self.v = np.zeros(3)

    def step(self, iq: np.ndarray, dt: float) -> None:
        h = dt / 10
        for _ in range(10):
            load = 4.0 + 150.0 * self.x
            self.v += h * (self.force_constant * iq - self.friction * self.v - load) / self.mass
            self.x += h * self.v

    def encoder(self) -> np.ndarray:
        return np.round(self.x / ENCODER_M) * ENCODER_M


@pytest.mark.parametrize('feedback', ['default', 'last_command'])
@pytest.mark.parametrize('observer', [True, False], ids=['observer', 'no_observer'])
@pytest.mark.parametrize('controller', ['smc', 'pid'])
def test_fused_sample_equals_chained_steps_on_a_simulated_run(controller, observer, feedback):
    configs = _configs(controller, observer)
    fused = AxisController(configs)
    chained = ChainedAxes(configs)
    plant = _Plant(fused.force_constant)
    phases = np.array([0.0, 2.0, 4.0])
    seen = {'clamped': 0, 'braked': 0, 'saturated': 0, 'accel': 0, 'disarmed': 0, 'rearmed': 0, 'fault': 0,
            'stopping': 0}
    armed_before = fused.monitor.armed.copy()
    t = 0.0
    for k in range(N_SAMPLES):
        dt = 2 * T if k == LOST_SAMPLE else T
        if k > 0:
            plant.step(fused.iq_ref_A, dt)
            t += dt
        if k == RESET_SAMPLE:
            fused.reset_faults()
            chained.reset_faults()
        y = plant.encoder()
        r, rate, accel = _reference(k)
        compensation = 3e-5 * np.sin(2 * np.pi * 7.0 * t + phases)
        applied_fused = None if feedback == 'default' else fused.force_N.copy()
        applied_chained = None if feedback == 'default' else chained.force_N.copy()
        fused.update(t, dt, y, r, rate, accel, compensation, applied_force_N=applied_fused)
        chained.update(t, dt, y, r, rate, accel, compensation, applied_force_N=applied_chained)
        _assert_same(fused, chained, k)
        seen['clamped'] += bool(fused.limits.clamped.any())
        seen['saturated'] += bool(fused.law.saturated.any())
        seen['accel'] += accel != 0.0
        seen['disarmed'] += bool((armed_before & ~fused.monitor.armed).any())
        seen['rearmed'] += bool((~armed_before & fused.monitor.armed).any())
        seen['fault'] += bool(fused.monitor.fault.any())
        seen['stopping'] += bool(fused.quick_stop.active.any())
        armed_before = fused.monitor.armed.copy()
    seen['braked'] = fused.limits.braking_samples
    # The run exercised every step (otherwise the comparison above proves little).
    assert all(count > 0 for count in seen.values()), f'some step was never exercised: {seen}'


# -- random inputs ---------------------------------------------------------------------------

def _finite(low: float, high: float) -> st.SearchStrategy[float]:
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


@st.composite
def _axis_settings(draw, controller: str, observer: ObserverConfig, cutoff: float) -> AxisConfig:
    low = draw(_finite(-0.5, -0.005))
    return AxisConfig(
        controller=controller, nominal_mass_kg=draw(_finite(0.5, 50.0)),
        nominal_friction_Nspm=draw(_finite(0.0, 200.0)),
        force_constant_NpA=draw(_finite(5.0, 200.0)), peak_current_A=draw(_finite(0.5, 30.0)),
        velocity_cutoff_hz=cutoff, observer=observer,
        smc=SmcGains(natural_frequency_radps=draw(_finite(10.0, 500.0)), damping=draw(_finite(0.3, 3.0)),
                     surface_slope_per_s=draw(_finite(0.0, 300.0)), reaching_rate_per_s=draw(_finite(0.0, 1000.0)),
                     reaching_state_gain_per_s=draw(_finite(0.0, 100.0)), switching_force_N=draw(_finite(0.0, 100.0)),
                     boundary_layer_mps=draw(_finite(1e-4, 0.1))),
        pid=PidGains(pole_radps=draw(_finite(5.0, 300.0))),
        soft_limits=SoftLimitConfig(min_m=low, max_m=draw(_finite(low + 0.01, 0.5)),
                                    decel_fraction=draw(_finite(0.05, 1.0)), lag_s=draw(_finite(0.0, 0.01))),
        following_error=FollowingErrorConfig(enabled=draw(st.booleans()), window_m=draw(_finite(1e-5, 0.01)),
                                             timeout_s=draw(_finite(0.0, 0.005)), settle_s=draw(_finite(0.0, 0.005)),
                                             move_timeout_s=draw(_finite(1e-3, 0.006))))


@settings(deadline=None, derandomize=True, database=None, max_examples=50)
@given(data=st.data())
def test_fused_sample_equals_chained_steps_on_random_inputs(data):
    """Random finite positions (a random walk that may pass the soft limits), references with
    steps, rates, accelerations (often exactly 0, where z integrates), compensations, fed-back
    thrusts, sample times and settings, and sometimes a reset of the faults."""
    controller = data.draw(st.sampled_from(['smc', 'pid']), label='controller')
    observer = ObserverConfig(enabled=data.draw(st.booleans(), label='observer'),
                              bandwidth_radps=data.draw(_finite(100.0, 5000.0), label='bandwidth'),
                              load_feedforward=data.draw(st.booleans(), label='load_feedforward'),
                              feedforward_cutoff_hz=data.draw(_finite(1.0, 1000.0), label='ff_cutoff'))
    cutoff = data.draw(_finite(10.0, 1000.0), label='cutoff')
    n = data.draw(st.integers(1, 4), label='n_axes')
    configs = [data.draw(_axis_settings(controller, observer, cutoff), label=f'axis {i}') for i in range(n)]
    k = data.draw(st.integers(1, 40), label='n_samples')
    steps = data.draw(arrays(np.float64, (k, n), elements=st.one_of(st.just(0.0), _finite(-0.05, 0.05))))
    positions = data.draw(arrays(np.float64, n, elements=_finite(-0.3, 0.3))) + np.cumsum(steps, axis=0)
    levels = st.one_of(st.sampled_from([0.0, 0.03, -0.03]), _finite(-0.7, 0.7))
    references = data.draw(st.lists(levels, min_size=k, max_size=k), label='references')
    held = data.draw(st.lists(st.integers(0, 4), min_size=k, max_size=k), label='reference held (not 0)')
    for j in range(1, k):                     # piecewise constant: steps now and then, not every sample
        if held[j]:
            references[j] = references[j - 1]
    per_axis_reference = data.draw(st.booleans(), label='per-axis reference')
    offsets = data.draw(arrays(np.float64, (k, n), elements=_finite(-1e-3, 1e-3)), label='per-axis offsets')
    rates = data.draw(arrays(np.float64, (k, n), elements=st.one_of(st.just(0.0), _finite(-2.0, 2.0))))
    accels = data.draw(arrays(np.float64, (k, n), elements=st.one_of(st.just(0.0), _finite(-200.0, 200.0))))
    compensations = data.draw(arrays(np.float64, (k, n), elements=_finite(-2e-3, 2e-3)), label='compensation')
    applied = data.draw(st.one_of(st.none(), arrays(np.float64, (k, n), elements=_finite(-2000.0, 2000.0))),
                        label='applied force')
    plain = data.draw(st.sampled_from(['default', 'given']), label='plain reference')
    dts = data.draw(st.lists(st.sampled_from([T, 2 * T, 5e-4]), min_size=k, max_size=k), label='dt')
    reset_at = data.draw(st.one_of(st.none(), st.integers(1, k)), label='reset_faults before sample')
    fused = AxisController(configs)
    chained = ChainedAxes(configs)
    t = 0.0
    for j in range(k):
        if j == reset_at:
            fused.reset_faults()
            chained.reset_faults()
        t += dts[j]
        if per_axis_reference:
            # r + c_i given whole, with the plain r for the window (as the axis node calls it)
            reference = references[j] + offsets[j]
            rate, accel = rates[j].copy(), accels[j].copy()
        else:
            reference, rate, accel = references[j], float(rates[j, 0]), float(accels[j, 0])
        plain_reference = None if plain == 'default' else references[j]
        force = None if applied is None else applied[j].copy()
        args = (t, dts[j], positions[j].copy(), reference, rate, accel, compensations[j].copy(), plain_reference)
        fused.update(*args, applied_force_N=force)
        chained.update(*args, applied_force_N=force)
        _assert_same(fused, chained, j)
        for what, happened in (('clamped', fused.limits.clamped.any()), ('capped', fused.limits.braking_samples),
                               ('saturated', fused.law.saturated.any()), ('fault', fused.monitor.fault.any()),
                               ('stopping', fused.quick_stop.active.any()),
                               ('armed', fused.monitor.armed.any())):
            if happened:
                event(what)
