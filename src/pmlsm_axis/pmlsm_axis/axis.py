"""The whole position loop of N axes: encoder velocity, position law, current command.

This is what the axis node runs for its one motor and what the engine runs for all of them:

1. velocity from the encoder (:class:`~.estimation.EncoderVelocityEstimator`);
2. axis reference r_i = r + c_i, where c_i is the coordinator's compensation (m), so the
   position law drives the coupled error e_i + c_i to zero (Sun-style cross coupling);
3. thrust command from the sliding-mode law (or the PID baseline), within the drive's limit;
4. q-axis current command i_q* = F* / k_t (i_d* = 0 is implicit), clipped to the peak current.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._checks import per_axis
from .errors import AxisConfigError
from .estimation import EncoderVelocityEstimator
from .pid import PidController, PidGains
from .smc import SlidingModeController, SmcGains

CONTROLLERS = ('smc', 'pid')


class AxisInputError(ValueError):
    """A sample given to the position loop is not finite or has the wrong shape."""


@dataclass(frozen=True)
class AxisConfig:
    """Everything one position loop needs to know about its motor and its tuning.

    Attributes:
        controller: ``smc`` (the paper's) or ``pid`` (the baseline).
        nominal_mass_kg: mover mass the law assumes, kg.
        nominal_friction_Nspm: viscous friction the law assumes, N*s/m.
        force_constant_NpA: k_t of the motor, N/A.
        peak_current_A: largest |i_q*| sent to the drive, A.
        velocity_cutoff_hz: encoder velocity filter cut-off, Hz.
        smc: sliding-mode tuning.
        pid: PID tuning.
    """

    controller: str = 'smc'
    nominal_mass_kg: float = 5.0
    nominal_friction_Nspm: float = 15.0
    force_constant_NpA: float = 50.0
    peak_current_A: float = 12.0
    velocity_cutoff_hz: float = 250.0
    smc: SmcGains = field(default_factory=SmcGains)
    pid: PidGains = field(default_factory=PidGains)

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise AxisConfigError(f'controller = {self.controller!r}; allowed: {", ".join(CONTROLLERS)}')


class AxisController:
    """Position loops of N axes with per-axis configurations (N = 1 in an axis node)."""

    def __init__(self, configs: list[AxisConfig]) -> None:
        if not configs:
            raise AxisConfigError('configs: at least one axis is needed')
        kinds = {c.controller for c in configs}
        if len(kinds) != 1:
            raise AxisConfigError(f'controller: all axes of one controller object must match, got {kinds}')
        n = len(configs)
        self.n_axes = n
        self.configs = list(configs)
        self.force_constant = per_axis('force_constant_NpA', [c.force_constant_NpA for c in configs], n, 1e-3, 1e5)
        self.peak_current = per_axis('peak_current_A', [c.peak_current_A for c in configs], n, 1e-3, 1e5)
        mass = np.array([c.nominal_mass_kg for c in configs])
        friction = np.array([c.nominal_friction_Nspm for c in configs])
        limit = self.force_constant * self.peak_current
        self.velocity = EncoderVelocityEstimator(n, configs[0].velocity_cutoff_hz)
        if configs[0].controller == 'smc':
            gains = _stack_gains([c.smc for c in configs], SmcGains)
            self.law: SlidingModeController | PidController = SlidingModeController(mass, friction, limit, gains)
        else:
            gains = _stack_gains([c.pid for c in configs], PidGains)
            self.law = PidController(mass, friction, limit, gains)
        self.force_N = np.zeros(n)
        self.iq_ref_A = np.zeros(n)

    def reset(self) -> None:
        """Forget all history (velocity filter, integral states)."""
        self.velocity.reset()
        self.law.reset()
        self.force_N[:] = 0.0
        self.iq_ref_A[:] = 0.0

    def update(self, t: float, dt: float, position_m: np.ndarray, reference_m: np.ndarray,
               reference_rate_mps: np.ndarray, reference_accel_mps2: np.ndarray,
               compensation_m: np.ndarray) -> np.ndarray:
        """q-axis current commands for this sample, A (the thrust command is in ``force_N``).

        Args:
            t: sample time, s.
            dt: time since the previous sample, s.
            position_m: encoder positions, m.
            reference_m, reference_rate_mps, reference_accel_mps2: reference r and its
                derivatives, m, m/s, m/s^2 (scalars broadcast to every axis).
            compensation_m: coordinator's per-axis compensation c_i, m.

        Raises:
            AxisInputError: an input is not finite or has the wrong shape; nothing is updated.
        """
        n = self.n_axes
        values = (position_m, reference_m, reference_rate_mps, reference_accel_mps2, compensation_m)
        # Fast path: one finite sum of well-shaped inputs proves them all finite.
        total = 0.0
        for value in values:
            if type(value) is float or type(value) is int:
                total += value
            elif isinstance(value, np.ndarray) and value.shape in ((n,), ()):
                total += float(value.sum())
            else:
                total = math.nan
                break
        if not math.isfinite(total):
            position_m, reference_m, reference_rate_mps, reference_accel_mps2, compensation_m = \
                self._check_inputs(values)
        v_hat = self.velocity.update(t, dt, position_m)
        x1 = position_m - (reference_m + compensation_m)
        x2 = v_hat - reference_rate_mps
        self.force_N = self.law.update(t, dt, x1, x2, v_hat, reference_accel_mps2)
        self.iq_ref_A = np.minimum(np.maximum(self.force_N / self.force_constant, -self.peak_current),
                                   self.peak_current)
        return self.iq_ref_A

    def _check_inputs(self, values: tuple) -> list[np.ndarray]:
        """Raise naming the first input that is misshapen or not finite (nothing is updated)."""
        names = ('position_m', 'reference_m', 'reference_rate_mps', 'reference_accel_mps2', 'compensation_m')
        arrays = []
        for name, value in zip(names, values):
            arr = np.asarray(value, dtype=float)
            if arr.shape not in ((), (self.n_axes,)):
                raise AxisInputError(f'{name}: expected {self.n_axes} values, got shape {arr.shape}')
            if not np.all(np.isfinite(arr)):
                raise AxisInputError(f'{name}: non-finite value {value!r}')
            arrays.append(arr)
        return arrays                 # well-shaped and finite (e.g. lists, numpy scalars)


def _stack_gains(items: list, cls: type) -> object:
    """One gains object whose fields are per-axis arrays (or the common scalar)."""
    values = {}
    for name in cls.__dataclass_fields__:
        column = [getattr(g, name) for g in items]
        values[name] = column[0] if all(v == column[0] for v in column) else np.array(column)
    return cls(**values)
