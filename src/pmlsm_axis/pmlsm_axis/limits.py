"""Soft position limits of N axes: clamp the target, brake in time to stop inside the travel.

Not safety-rated: a real machine also needs hardware limit switches and end stops.

Two mechanisms, both exact no-ops while an axis is far from its limits (so a run that
never comes near them is bit-for-bit the run without limits):

1. The position target r + c is clamped to [min_m, max_m] (and its rate and acceleration
   feed-forward are dropped while clamped).
2. A braking envelope. With a braking deceleration a (a fraction of the nominal peak
   deceleration k_t I_peak / M, so that a heavier mover than nominal still stops), an axis
   at distance d from a limit may move towards it at most at

       v_allow = sign(d') sqrt(2 a |d'|),   d' = d - |v| t_lag

   where t_lag covers the measurement and command delays; within a / w^2 of the limit the
   envelope is linear instead, v_allow = w d' (the square root's slope is infinite at the
   limit, and an infinite loop gain behind the measurement and command delays makes the
   axis chatter against the limit). The thrust towards the limit is
   capped so that the velocity follows the envelope one sample ahead,

       F <= B v + M k (v_allow - v)     (k = ``envelope_gain_per_s``, 1/s)

   (and symmetrically for the lower limit), so an axis heading for a limit brakes on the
   envelope whatever its position law asks for, and one that is beyond a limit is driven
   back at a bounded speed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import AxisConfigError
from pmlsm_msgs_py.core.spec import check_fields, param
from .kernels import brake_step, clamp_in_place


@dataclass(frozen=True)
class SoftLimitConfig:
    """Soft travel limits of an axis.

    Attributes:
        min_m: lower soft limit, m.
        max_m: upper soft limit, m (> min_m).
        decel_fraction: braking deceleration as a fraction of the nominal peak deceleration
            k_t I_peak / M (margin for a heavier mover and for friction estimates).
        lag_s: measurement and command delay the braking distance allows for, s.
        envelope_gain_per_s: k, how hard the velocity is pulled onto the envelope, 1/s.
        position_gain_per_s: w, slope of the envelope's linear part next to the limit, 1/s.
    """

    min_m: float = param(-0.5, 'm', -100.0, 100.0, 'lower soft limit')
    max_m: float = param(0.5, 'm', -100.0, 100.0, 'upper soft limit (> min_m)')
    decel_fraction: float = param(0.7, '', 0.01, 1.0, 'braking deceleration as a fraction of k_t I_peak / M')
    lag_s: float = param(2e-3, 's', 0.0, 1.0, 'measurement and command delay the braking distance allows for')
    envelope_gain_per_s: float = param(500.0, '1/s', 1.0, 1e6, 'how hard the velocity is pulled onto the '
                                       'braking envelope')
    position_gain_per_s: float = param(100.0, '1/s', 1.0, 1e6, 'slope of the envelope next to the limit')

    def __post_init__(self) -> None:
        check_fields(self, 'soft_limits', AxisConfigError)
        if not self.min_m < self.max_m:
            raise AxisConfigError(f'soft_limits: min_m = {self.min_m!r} must be below max_m = {self.max_m!r}')


def clamp_target(target_m: np.ndarray, min_m: np.ndarray, max_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(target clamped into [min_m, max_m], which axes were clamped); exact when inside."""
    clamped = np.minimum(np.maximum(target_m, min_m), max_m)
    return clamped, clamped != target_m


def allowed_velocity(distance_m: np.ndarray, decel_mps2: np.ndarray, gain_per_s: np.ndarray) -> np.ndarray:
    """Signed speed at which an axis ``distance_m`` from a limit can still stop at it, m/s:
    w d within a / w^2 of the limit, sqrt(2 a (|d| - a / (2 w^2))) beyond (continuous, with a
    continuous slope; the linear part keeps the loop gain finite at the limit)."""
    x = np.abs(distance_m)
    x_lin = decel_mps2 / gain_per_s ** 2
    speed = np.where(x <= x_lin, gain_per_s * x, np.sqrt(2.0 * decel_mps2 * np.maximum(x - 0.5 * x_lin, 0.0)))
    return np.sign(distance_m) * speed


def braking_force_bounds(position_m: np.ndarray, velocity_mps: np.ndarray, min_m: np.ndarray, max_m: np.ndarray,
                         decel_mps2: np.ndarray, mass_kg: np.ndarray, friction_Nspm: np.ndarray,
                         lag_s: np.ndarray, gain_per_s: np.ndarray,
                         position_gain_per_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) thrust per axis that keeps it on the braking envelope, N.

    Args:
        position_m: measured position per axis, m.
        velocity_mps: measured velocity per axis, m/s.
        min_m: lower soft limit, m.
        max_m: upper soft limit, m.
        decel_mps2: braking deceleration a, m/s^2.
        mass_kg: nominal mover mass M, kg.
        friction_Nspm: nominal viscous friction B, N*s/m.
        lag_s: delay allowance t_lag, s.
        gain_per_s: envelope gain k, 1/s.
        position_gain_per_s: slope w of the envelope next to the limit, 1/s.
    """
    v = velocity_mps
    to_max = max_m - position_m - np.maximum(v, 0.0) * lag_s
    to_min = position_m - min_m - np.maximum(-v, 0.0) * lag_s
    v_up = allowed_velocity(to_max, decel_mps2, position_gain_per_s)       # largest allowed velocity
    v_down = -allowed_velocity(to_min, decel_mps2, position_gain_per_s)    # smallest allowed velocity
    high = friction_Nspm * v + mass_kg * gain_per_s * (v_up - v)
    low = friction_Nspm * v + mass_kg * gain_per_s * (v_down - v)
    return low, high


class SoftLimits:
    """Soft limits of N axes with their nominal models (see the module docstring).

    Args:
        configs: one :class:`SoftLimitConfig` per axis.
        mass_kg, friction_Nspm: nominal mover models, kg and N*s/m.
        force_limit_N: peak thrust per axis (k_t I_peak), N.
    """

    def __init__(self, configs: list[SoftLimitConfig], mass_kg: np.ndarray, friction_Nspm: np.ndarray,
                 force_limit_N: np.ndarray) -> None:
        mass = np.asarray(mass_kg, dtype=float)
        # One matrix of the constant parameters (rows: kernels.LIMIT_ROWS); the attributes are its rows.
        self.parameters = np.array([[c.min_m for c in configs], [c.max_m for c in configs],
                                    np.array([c.decel_fraction for c in configs]) * np.asarray(force_limit_N,
                                                                                               dtype=float) / mass,
                                    mass, np.asarray(friction_Nspm, dtype=float), [c.lag_s for c in configs],
                                    [c.envelope_gain_per_s for c in configs], [c.position_gain_per_s for c in configs]],
                                   dtype=float)
        (self.min_m, self.max_m, self.decel, self.mass, self.friction, self.lag_s, self.gain,
         self.position_gain) = self.parameters
        self.braking_samples = 0            # samples in which the envelope capped some axis
        self.clamped_samples = 0            # samples in which some target was clamped
        self.clamped = np.zeros(self.min_m.size, dtype=bool)

    def clamp(self, target_m: np.ndarray) -> bool:
        """Clamp ``target_m`` (float64, one per axis) in place; whether some axis was clamped
        (which ones: :attr:`clamped`).

        Test reference: production runs this step fused in :func:`pmlsm_axis.kernels.axis_sample`
        (``tests/unit/test_axis_fused.py`` checks the two agree bit for bit).
        """
        if clamp_in_place(target_m, self.parameters, self.clamped):
            self.clamped_samples += 1
            return True
        return False

    def brake(self, position_m: np.ndarray, velocity_mps: np.ndarray, force_N: np.ndarray) -> np.ndarray:
        """The thrust command limited by the braking envelope, N (``force_N`` itself when far).

        Test reference: production runs this step fused in :func:`pmlsm_axis.kernels.axis_sample`
        (``tests/unit/test_axis_fused.py`` checks the two agree bit for bit).
        """
        out = np.empty_like(force_N)
        if brake_step(np.asarray(position_m, dtype=np.float64), np.asarray(velocity_mps, dtype=np.float64),
                      np.asarray(force_N, dtype=np.float64), self.parameters, out):
            self.braking_samples += 1
            return out
        return force_N
