"""The whole position loop of N axes: encoder velocity, position law, current command.

This is what the axis node runs for its one motor and what the engine runs for all of them:

1. velocity from the encoder (:class:`~.estimation.EncoderVelocityEstimator`);
2. axis reference r_i = r + c_i, where c_i is the coordinator's compensation (m), so the
   position law drives the coupled error e_i + c_i to zero (Sun-style cross coupling),
   clamped to the soft limits (:mod:`.limits`);
3. thrust command from the sliding-mode law (or the PID baseline), within the drive's limit,
   capped by the soft limits' braking envelope;
4. following-error supervision (:mod:`.monitor`): an axis whose fault latches is brought to
   rest by the quick-stop ramp (:mod:`.quickstop`) instead of its position law;
5. q-axis current command i_q* = F* / k_t (i_d* = 0 is implicit), clipped to the peak current.

Steps 2-4 change nothing while an axis is far from its limits and within its window, so a
run without faults is bit for bit the run without them. None of this is safety-rated.

Speed: steps 1-5 of every axis run in one numba call (:func:`.kernels.axis_sample`) on one
state record the controller owns (:class:`AxisState`, with the constant
:class:`AxisParameters`), whose arrays are those of the classes above; only the quick stop of
a faulted axis (rare) runs in numpy after it. The classes' own ``update`` methods are not the
production path: they are the test references, and ``tests/unit/test_axis_fused.py`` checks
that the fused sample equals them chained, bit for bit.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from ._checks import check_dt, declared_per_axis, nominal_friction_field, nominal_mass_field
from .errors import AxisConfigError, AxisInputError
from .estimation import EncoderVelocityEstimator
from .kernels import CAPPED, CLAMPED, NEW_FAULT, AxisConstants, AxisParameters, AxisState, axis_sample, fields_of
from .observer import ExtendedStateObserver, ObserverConfig
from .limits import SoftLimitConfig, SoftLimits
from .monitor import FollowingErrorConfig, FollowingErrorMonitor
from .pid import PidController, PidGains
from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.quickstop import QuickStop, QuickStopConfig
from pmlsm_msgs_py.core.spec import check_fields, param
from .smc import SlidingModeController, SmcGains

GainsT = TypeVar('GainsT', SmcGains, PidGains)

CONTROLLERS = ('smc', 'pid')


@dataclass(frozen=True)
class AxisConfig:
    """Everything one position loop needs to know about its motor and its tuning.

    Attributes:
        controller: ``smc`` (the paper's) or ``pid`` (the baseline).
        nominal_mass_kg: mover mass the law assumes, kg.
        nominal_friction_Nspm: viscous friction the law assumes, N*s/m.
        force_constant_NpA: k_t of the motor, N/A.
        peak_current_A: largest |i_q*| sent to the drive, A.
        velocity_cutoff_hz: encoder velocity filter cut-off, Hz (used without the observer).
        observer: the extended state observer (velocity and load force).
        smc: sliding-mode tuning.
        pid: PID tuning.
        soft_limits: travel limits and braking.
        following_error: following-error window.
        quick_stop: the ramp that stops a faulted axis.
    """

    controller: str = param('smc', description='position law: smc (the paper\'s) or pid (the baseline)',
                            choices=CONTROLLERS)
    nominal_mass_kg: float = nominal_mass_field()
    nominal_friction_Nspm: float = nominal_friction_field()
    force_constant_NpA: float = param(50.0, 'N/A', 1e-3, 1e5, 'thrust constant k_t of the motor')
    peak_current_A: float = param(12.0, 'A', 1e-3, 1e5, 'largest |i_q*| sent to the drive')
    velocity_cutoff_hz: float = param(250.0, 'Hz', 1.0, 1e5, 'encoder velocity filter cut-off (used without the '
                                      'observer)')
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    smc: SmcGains = field(default_factory=SmcGains)
    pid: PidGains = field(default_factory=PidGains)
    soft_limits: SoftLimitConfig = field(default_factory=SoftLimitConfig)
    following_error: FollowingErrorConfig = field(default_factory=FollowingErrorConfig)
    quick_stop: QuickStopConfig = field(default_factory=QuickStopConfig)

    def __post_init__(self) -> None:
        check_fields(self, 'axis', AxisConfigError)


class AxisController:
    """Position loops of N axes with per-axis configurations (N = 1 in an axis node)."""

    def __init__(self, configs: list[AxisConfig]) -> None:
        if not configs:
            raise AxisConfigError('configs: at least one axis is needed')
        kinds = {c.controller for c in configs}
        if len(kinds) != 1:
            raise AxisConfigError(f'controller: all axes of one controller object must match, got {kinds}')
        cutoffs = {c.velocity_cutoff_hz for c in configs}
        if len(cutoffs) != 1:
            raise AxisConfigError(f'velocity_cutoff_hz: all axes of one controller object must match, got {cutoffs}')
        n = len(configs)
        self.n_axes = n
        self.configs = list(configs)
        # k_t (N/A) and I_peak (A) as the rows of one matrix for the sample kernel.
        self._drive = np.array([declared_per_axis(AxisConfig, name, [getattr(c, name) for c in configs], n)
                                for name in ('force_constant_NpA', 'peak_current_A')])
        self.force_constant, self.peak_current = self._drive
        mass = np.array([c.nominal_mass_kg for c in configs])
        friction = np.array([c.nominal_friction_Nspm for c in configs])
        limit = self.force_constant * self.peak_current
        self.velocity = EncoderVelocityEstimator(n, configs[0].velocity_cutoff_hz)
        observers = {c.observer for c in configs}
        if len(observers) != 1:
            raise AxisConfigError(f'observer: all axes of one controller object must match, got {observers}')
        self.observer_config = configs[0].observer
        self.observer = ExtendedStateObserver(mass, friction, self.observer_config.bandwidth_radps)
        self._load_feedforward = self.observer_config.enabled and self.observer_config.load_feedforward
        self.load_feedforward_N = np.zeros(n)     # low-passed observer load force, N
        if configs[0].controller == 'smc':
            smc_gains = _stack_gains([c.smc for c in configs], SmcGains)
            self.law: SlidingModeController | PidController = SlidingModeController(mass, friction, limit, smc_gains)
        else:
            pid_gains = _stack_gains([c.pid for c in configs], PidGains)
            self.law = PidController(mass, friction, limit, pid_gains)
        self.limits = SoftLimits([c.soft_limits for c in configs], mass, friction, limit)
        self.monitor = FollowingErrorMonitor([c.following_error for c in configs])
        # The stop follows the ramp on the estimated velocity: its delay is the backward
        # difference's plus the low-pass filter's time constant, or the observer's 1 / w_o.
        stop = configs[0].quick_stop
        lag = (1.0 / self.observer_config.bandwidth_radps if self.observer_config.enabled
               else 1.0 / (2.0 * math.pi * configs[0].velocity_cutoff_hz))
        # (the sum is no user setting: it may pass the 1 s that bounds measurement_delay_s)
        stop = dataclasses.replace(stop, measurement_delay_s=0.0)
        object.__setattr__(stop, 'measurement_delay_s', configs[0].quick_stop.measurement_delay_s + lag)
        self.quick_stop = QuickStop(mass, friction, limit, stop)
        self.force_N = np.zeros(n)
        self.iq_ref_A = np.zeros(n)
        self.target_m = np.zeros(n)
        self.velocity_mps = np.zeros(n)
        self._smc = isinstance(self.law, SlidingModeController)
        self._unused = np.zeros(n)        # the other law's state arrays, which the kernel does not touch
        self._vectors = [np.zeros(1) for _ in range(6)]     # update()'s inputs given as one number
        self._plain = np.zeros(1)
        self._held = np.zeros(n)          # k_t i_q* of the last command: the thrust held since, N
        self._ff_dt, self._ff_alpha = math.nan, 0.0
        self._constants_dt = math.nan     # sample_constants' last interval (s) and its constants
        self._constants: tuple[Any, ...] = ()
        self._constant_key: tuple[Any, ...] = ()    # _constant_fields' last (dt, flags) and its answer
        self._constant_values: tuple[Any, ...] = ()
        law, mon, obs = self.law, self.monitor, self.observer
        self.parameters = AxisParameters(self.limits.parameters, law.parameters, mon.parameters, mon.enabled,
                                         self._drive)
        self.state = AxisState(obs.state, obs.scratch, self.load_feedforward_N, self.velocity.velocity,
                               self.velocity.last_position_m, self.limits.clamped,
                               law.z if isinstance(law, SlidingModeController) else self._unused,
                               law.surface if isinstance(law, SlidingModeController) else self._unused,
                               law.integral if isinstance(law, PidController) else self._unused, law.saturated,
                               mon.state)
        # The records as the kernel takes them: their fields as plain tuples (kernels, "Records").
        self._parameter_fields, self._state_fields = fields_of(self.parameters), fields_of(self.state)

    def prepare(self, dt: float, spans: int = 1) -> None:
        """Compute now what the first sample of interval ``dt`` s would compute: the
        observer's discrete model (a matrix exponential per axis, a few ms; at the first
        sample of a 1 kHz real-time graph it made every axis miss 4-8 samples). ``spans``:
        also for the intervals of 2 .. ``spans`` samples, which a real-time sample spans after
        a stall (:func:`pmlsm_msgs_py.core.protocol.span_s`)."""
        check_dt(dt)
        for j in range(1, spans + 1):
            self.observer.model(j * dt)

    def retune(self, configs: list[AxisConfig]) -> None:
        """Take the position-law gains (``smc``, ``pid``) of ``configs`` from the next sample
        on, keeping every state (estimators, integral, supervision). Anything else in
        ``configs`` must be what the controller was built with. Out-of-range gains raise
        ValueError naming the field, and nothing changes."""
        if len(configs) != self.n_axes:
            raise AxisConfigError(f'configs: {len(configs)} given for {self.n_axes} axes')
        for old, new in zip(self.configs, configs):
            if dataclasses.replace(new, smc=old.smc, pid=old.pid) != old:
                raise AxisConfigError('retune: only the smc and pid gains can change while running')
        if isinstance(self.law, SlidingModeController):
            self.law.retune(_stack_gains([c.smc for c in configs], SmcGains))
        else:
            self.law.retune(_stack_gains([c.pid for c in configs], PidGains))
        self.configs = list(configs)

    @property
    def faulted(self) -> np.ndarray:
        """Axes whose following-error fault has latched (they are being stopped)."""
        return self.monitor.fault

    def reset(self) -> None:
        """Forget all history (velocity filter, integral states) and clear the faults."""
        self.velocity.reset()
        self.observer.reset()
        self.law.reset()
        self.force_N[:] = 0.0
        self.iq_ref_A[:] = 0.0
        self._held[:] = 0.0
        self.load_feedforward_N[:] = 0.0
        self.reset_faults()

    def reset_faults(self) -> None:
        """Clear latched faults; the position law restarts from where the axes are."""
        if self.monitor.fault.any() or self.quick_stop.active.any():
            self.law.reset()
        self.monitor.reset()
        self.quick_stop.release()

    def update(self, t: float, dt: float, position_m: np.ndarray, reference_m: np.ndarray,
               reference_rate_mps: np.ndarray, reference_accel_mps2: np.ndarray,
               compensation_m: np.ndarray, plain_reference_m: float | np.ndarray | None = None,
               applied_force_N: np.ndarray | None = None) -> np.ndarray:
        """q-axis current commands for this sample, A (the thrust command is in ``force_N``).

        Args:
            t: sample time, s.
            dt: time since the previous sample, s.
            position_m: encoder positions, m.
            reference_m: the reference r, m (a scalar broadcasts to every axis).
            reference_rate_mps: its derivative dr/dt, m/s (a scalar broadcasts to every axis).
            reference_accel_mps2: its second derivative d2r/dt2, m/s^2 (a scalar broadcasts to
                every axis).
            compensation_m: coordinator's per-axis compensation c_i, m.
            plain_reference_m: the plain reference r when ``reference_m`` already holds
                r + c_i (the axis node); its steps disarm the following-error window, m.
                Default: ``reference_m``.
            applied_force_N: thrust the drives held since the last sample, as they report it,
                N (the observer's input). Default: this controller's own last command.

        Raises:
            AxisInputError: an input is not finite or has the wrong shape; nothing is updated.
        """
        n = self.n_axes
        if applied_force_N is None:
            applied_force_N = self._held                # this controller's own last command, N
        values = (position_m, reference_m, reference_rate_mps, reference_accel_mps2, compensation_m, applied_force_N)
        try:
            vectors = _as_vectors(values, self._vectors, n)
        except _NotAVector:                       # lists, 0-d arrays, other dtypes, or bad shapes
            vectors = [np.ascontiguousarray(a).reshape(-1) for a in self._check_inputs(values)]
        if plain_reference_m is None:
            plain = vectors[1]
        else:
            try:
                plain = _as_vector(plain_reference_m, self._plain, n)
            except _NotAVector:
                plain = np.ascontiguousarray(plain_reference_m, dtype=np.float64).reshape(-1)
                if plain.shape[0] not in (1, n):
                    raise AxisInputError(f'plain_reference_m: expected {n} values, got shape {plain.shape}')
        force, target, iq = np.empty(n), np.empty(n), np.empty(n)
        status = axis_sample(dt, (*vectors, plain), self._constant_fields(dt), self._parameter_fields,
                             self._state_fields, (force, target, iq))
        if status < 0:                            # refused (NOT_FINITE or BAD_DT): nothing was updated
            self._check_inputs(values)            # raises AxisInputError naming a non-finite input
            check_dt(dt)                          # raises AxisConfigError
        return self.finish(status, dt, force, target, iq)

    @property
    def uses_load_feedforward(self) -> bool:
        """Whether the observer's load estimate is fed forward into the thrust command."""
        return self._load_feedforward

    def sample_constants(self, dt: float) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, float]:
        """What :func:`.kernels.axis_sample` takes for a sample of ``dt`` s beside the state:
        the velocity filter's coefficient, the observer's discrete model (phi, gamma, gain)
        and the load feed-forward's low-pass coefficient."""
        if dt == self._constants_dt:                 # the usual sample: the interval of the one before
            return self._constants
        alpha = self.velocity.coefficient(dt) if dt > 0.0 else math.nan
        # A bad dt is refused by the kernel before the model is used; it still needs arrays.
        phi, gamma, gain = self.observer.model(dt if dt > 0.0 and math.isfinite(dt) else 1.0)
        # None of these changes while the controller runs (retune changes the law's gains only).
        self._constants = (alpha, phi, gamma, gain, self._feedforward_coefficient(dt))
        self._constants_dt = dt
        return self._constants

    def _constant_fields(self, dt: float) -> tuple[Any, ...]:
        """:meth:`compiled_constants` as the kernel takes them from Python (kernels, "Records"),
        made again only when the interval or a flag of what has history changed."""
        key = (dt, self.observer.started, self.velocity.started,
               isinstance(self.law, SlidingModeController) and self.law.started)
        if key != self._constant_key:
            self._constant_key, self._constant_values = key, tuple(self.compiled_constants(dt))
        return self._constant_values

    def compiled_constants(self, dt: float) -> AxisConstants:
        """The constants of a sample of ``dt`` s (:meth:`sample_constants`) and the flags of
        what has history, as the engine's compiled loop takes them."""
        alpha, phi, gamma, gain_o, ff_alpha = self.sample_constants(dt)
        return AxisConstants(self.observer_config.enabled, self.observer.started, self._load_feedforward, ff_alpha,
                             self.velocity.started, alpha, self._smc,
                             isinstance(self.law, SlidingModeController) and self.law.started, phi, gamma,
                             gain_o, self.force_constant)

    def finish(self, status: int, dt: float, force: np.ndarray, target: np.ndarray, iq: np.ndarray) -> np.ndarray:
        """The rest of a sample after :func:`.kernels.axis_sample` returned ``status`` (>= 0)
        with the thrust (N), target (m) and current (A) commands: the counters, a new fault's
        quick stop (which replaces the commands of the stopping axes) and the outputs.
        Returns i_q*, A."""
        self.account(1, 1 if status & CLAMPED else 0, 1 if status & CAPPED else 0)
        mon = self.monitor
        if status & NEW_FAULT:
            mon.fault_sample[mon.new_fault] = mon.samples - 1
            self.quick_stop.engage(mon.new_fault.copy(), self._velocity())
        v_hat = self._velocity()
        if self.quick_stop.engaged:
            force = np.where(self.quick_stop.active, self.quick_stop.force(dt, v_hat), force)
            iq = np.minimum(np.maximum(force / self.force_constant, -self.peak_current), self.peak_current)
        self._keep_outputs(force, target, iq, v_hat)
        return iq

    def _keep_outputs(self, force: np.ndarray, target: np.ndarray, iq: np.ndarray, v_hat: np.ndarray) -> None:
        """The commands of the sample just run (N, m, A) and its velocity estimate (m/s); the
        thrust they hold until the next sample, N."""
        self.force_N = force
        self.target_m = target
        self.velocity_mps = v_hat
        self.iq_ref_A = iq
        np.multiply(self.force_constant, iq, out=self._held)

    def account(self, samples: int, clamped: int, capped: int) -> None:
        """Count ``samples`` samples run by :func:`.kernels.axis_sample`, ``clamped`` of them with
        a target clamped to the soft limits and ``capped`` with a braking-capped thrust; the
        estimators and the law have history from then on."""
        self.velocity.started = True
        self.observer.started = self.observer.started or self.observer_config.enabled
        if isinstance(self.law, SlidingModeController):
            self.law.started = True
        self.limits.clamped_samples += clamped
        self.limits.braking_samples += capped
        self.monitor.samples += samples

    def quiet_outputs(self, force: np.ndarray, target: np.ndarray, iq: np.ndarray) -> None:
        """Take the commands of the last of a run of samples in which no axis faulted or was
        being stopped (:meth:`account` counted them), as :meth:`finish` would have."""
        self._keep_outputs(force.copy(), target.copy(), iq.copy(), self._velocity())

    def _velocity(self) -> np.ndarray:
        """The velocity estimate the law used this sample, m/s."""
        return self.observer.velocity_mps.copy() if self.observer_config.enabled else self.velocity.velocity

    def _feedforward_coefficient(self, dt: float) -> float:
        """Coefficient of the first-order low-pass (``feedforward_cutoff_hz``) the observer's
        load force goes through before it is fed forward: the slow part of the load (a spring,
        a constant force) is fed forward, the part near the sampling rate is not (fed forward
        at once it closes a fast inner loop whose gain is the mass error, unstable for movers
        much lighter than their nominal model)."""
        if dt != self._ff_dt:
            self._ff_alpha = 1.0 - math.exp(-2.0 * math.pi * self.observer_config.feedforward_cutoff_hz * dt) \
                if math.isfinite(dt) and dt > 0 else 0.0
            self._ff_dt = dt
        return self._ff_alpha

    def _check_inputs(self, values: tuple[Any, ...]) -> list[np.ndarray]:
        """Raise naming the first input that is misshapen or not finite (nothing is updated)."""
        names = ('position_m', 'reference_m', 'reference_rate_mps', 'reference_accel_mps2', 'compensation_m',
                 'applied_force_N')
        arrays = []
        for name, value in zip(names, values):
            arr = np.asarray(value, dtype=float)
            if arr.shape not in ((), (self.n_axes,)):
                raise AxisInputError(f'{name}: expected {self.n_axes} values, got shape {arr.shape}')
            if not np.all(np.isfinite(arr)):
                raise AxisInputError(f'{name}: non-finite value {value!r}')
            arrays.append(arr)
        return arrays                 # well-shaped and finite (e.g. lists, numpy scalars)


_FLOAT64 = np.dtype(np.float64)     # numpy's one float64 descriptor (other byte orders take the slow path)


class _NotAVector(PmlsmError):
    """An input that :func:`_as_vector` leaves to the slow, checking conversion."""


def _as_vector(value: object, buffer: np.ndarray, n_axes: int) -> np.ndarray:
    """``value`` as a float64 vector of 1 or ``n_axes`` entries without a copy: a Python
    number goes into ``buffer`` (one entry), a contiguous float64 array of ``n_axes`` values
    as it is (one layout, so the sample kernels are compiled for one signature only).

    Raises:
        _NotAVector: anything else (lists, 0-d arrays, views, other dtypes or shapes).
    """
    if isinstance(value, float) or type(value) is int:
        buffer[0] = value
        return buffer
    if type(value) is np.ndarray and value.dtype is _FLOAT64 and value.shape == (n_axes,) and \
            value.flags.c_contiguous:
        return value
    raise _NotAVector


def _as_vectors(values: tuple[Any, ...], buffers: list[np.ndarray], n_axes: int) -> list[np.ndarray]:
    """:func:`_as_vector` of each of ``values`` into its buffer of ``buffers``."""
    return [_as_vector(value, buffer, n_axes) for value, buffer in zip(values, buffers)]


def _stack_gains(items: Sequence[GainsT], cls: type[GainsT]) -> GainsT:
    """One gains object whose fields are per-axis arrays (or the common scalar)."""
    values: dict[str, Any] = {}
    for name in (f.name for f in dataclasses.fields(cls)):
        column = [getattr(g, name) for g in items]
        values[name] = column[0] if all(v == column[0] for v in column) else np.array(column)
    return cls(**values)
