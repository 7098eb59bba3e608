"""Quick stop of N axes: a deceleration ramp to v = 0, then zero current (not safety-rated).

Used by a simulated drive whose controller has gone silent (watchdog, lockstep time-out)
and by an axis whose position loop has faulted (following error): both bring the mover to
rest the same way, from its measured velocity, with the same pure code.

It lives in the contract package, not with the controllers or the plant: the quick stop is
part of the drive interface (CiA 402's quick stop: what a drive does on its own, and what
a position loop does to stop its axis the same way), so both sides take it from the one
package they both depend on, and the plant imports no controller package.

When an axis is engaged at velocity v_0 (sample k_0) its velocity reference ramps to zero
at the configured deceleration a (m/s^2),

    v_ref,k0 = v_0,   v_ref,k+1 = sign(v_0) * max(|v_ref,k| - a T_s, 0),

and the thrust held over [t_k, t_k+1) follows it on the nominal mover model
(M dv/dt = F - B v), with a velocity loop on the measured velocity v_m:

    F = M (v_ref,k+1 - v_ref,k) / T_s + B (v_ref,k + v_ref,k+1) / 2 + M k_v (v_ref(t_k - d) - v_m),

clipped to the drive's thrust limit, where d is the measurement's delay (a backward
difference of encoder positions is the velocity half a sample ago; a filtered one later
still), so the loop compares like with like and the ramp is not followed with a lag. Once
the ramp is at zero and |v| has stayed below ``rest_velocity_mps`` for ``rest_samples``
samples the axis is *at rest* and the command is zero current from then on (a real axis that
must hold against gravity or a spring needs a brake; that is outside this bench). The stop
is latched: only :meth:`QuickStop.release` ends it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.spec import check_fields, param


class QuickStopConfigError(PmlsmError, ValueError):
    """A quick-stop setting is outside its allowed range; the message names it."""


@dataclass(frozen=True)
class QuickStopConfig:
    """Settings of the quick-stop ramp.

    Attributes:
        decel_mps2: deceleration of the velocity ramp, m/s^2 (the bench's movers reach
            about 106-125 m/s^2 at peak current; 50 leaves room for the velocity loop).
        velocity_gain_per_s: k_v of the velocity loop that follows the ramp, 1/s.
        rest_velocity_mps: |v| below which the stopped axis counts as at rest, m/s.
        rest_samples: consecutive samples at rest before the current is switched off.
        measurement_delay_s: d, how old the velocity measurement is, s (a backward
            difference: half a sample, 0.5 ms at 1 kHz).
    """

    decel_mps2: float = param(50.0, 'm/s^2', 0.01, 1e5, 'deceleration of the quick-stop ramp of a faulted axis')
    velocity_gain_per_s: float = param(100.0, '1/s', 0.0, 1e5, 'k_v of the velocity loop that follows the ramp')
    rest_velocity_mps: float = param(2e-3, 'm/s', 1e-9, 10.0, '|v| below which a stopped axis counts as at rest')
    rest_samples: int = param(5, 'samples', 1, 100_000, 'consecutive samples at rest before the current is '
                              'switched off')
    measurement_delay_s: float = param(5e-4, 's', 0.0, 1.0, 'd, how old the velocity measurement is')

    def __post_init__(self) -> None:
        check_fields(self, 'quick_stop', QuickStopConfigError)


class QuickStop:
    """Quick-stop ramps of N axes (see the module docstring).

    Args:
        mass_kg: nominal mover mass per axis, kg.
        friction_Nspm: nominal viscous friction per axis, N*s/m.
        force_limit_N: largest thrust per axis, N.
        config: ramp settings (one for every axis).
    """

    def __init__(self, mass_kg: np.ndarray, friction_Nspm: np.ndarray, force_limit_N: np.ndarray,
                 config: QuickStopConfig | None = None) -> None:
        self.config = config or QuickStopConfig()
        self.mass = np.asarray(mass_kg, dtype=float).copy()
        self.friction = np.asarray(friction_Nspm, dtype=float).copy()
        self.force_limit = np.asarray(force_limit_N, dtype=float).copy()
        n = self.mass.size
        if self.friction.shape != (n,) or self.force_limit.shape != (n,):
            raise QuickStopConfigError(f'quick stop: need one mass, friction and force limit per axis ({n})')
        self.n_axes = n
        self.active = np.zeros(n, dtype=bool)       # engaged (latched until release)
        self.at_rest = np.zeros(n, dtype=bool)      # ramp done and mover still: zero current
        self.velocity_ref = np.zeros(n)             # m/s
        self.engaged_velocity = np.zeros(n)         # |v| when engaged, m/s
        self.samples = np.zeros(n, dtype=np.int64)  # samples since engaged
        self.engaged = False                        # some axis is stopping or stopped
        self._rest_count = np.zeros(n, dtype=np.int64)
        self._resting = False     # every engaged axis at rest: force() only counts the sample
        self._zeros = np.zeros(n)

    def engage(self, mask: np.ndarray, velocity_mps: np.ndarray) -> np.ndarray:
        """Start the ramp on the axes in ``mask`` that are not stopping yet; return those axes."""
        new = np.asarray(mask, dtype=bool) & ~self.active
        if new.any():
            v = np.asarray(velocity_mps, dtype=float)
            self.velocity_ref[new] = v[new]
            self.engaged_velocity[new] = np.abs(v[new])
            self.active[new] = True
            self.at_rest[new] = False
            self.samples[new] = 0
            self._rest_count[new] = 0
            self.engaged = True
            self._resting = False
        return new

    def release(self, mask: np.ndarray | None = None) -> None:
        """End the stop on ``mask`` (all axes by default): the axes take commands again."""
        m = np.ones(self.n_axes, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.active[m] = False
        self.at_rest[m] = False
        self.velocity_ref[m] = 0.0
        self._rest_count[m] = 0
        self.engaged = bool(self.active.any())
        self._resting = self.engaged and bool((self.at_rest | ~self.active).all())

    def force(self, dt: float, velocity_mps: np.ndarray) -> np.ndarray:
        """Thrust command of this sample for every axis, N (0 for axes not stopping or at rest).

        Args:
            dt: sample time, s.
            velocity_mps: measured mover velocity per axis, m/s.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise QuickStopConfigError(f'dt = {dt!r} must be a finite time > 0 s')
        if self._resting:
            # Every engaged axis is at rest (latched until release) with its ramp at 0: the
            # thrust is 0 everywhere and only the sample count moves. A held graph runs this
            # every sample on every stopped axis and drive: the full ramp costs about 25 us.
            self.samples += self.active
            return self._zeros.copy()
        cfg = self.config
        v = np.asarray(velocity_mps, dtype=float)
        now = self.velocity_ref
        magnitude = np.maximum(np.abs(now) - cfg.decel_mps2 * dt, 0.0)
        nxt = np.where(self.active, np.sign(now) * magnitude, 0.0)
        delayed = now + (now - nxt) * (cfg.measurement_delay_s / dt)
        f = self.mass * (nxt - now) / dt + self.friction * 0.5 * (now + nxt) + \
            self.mass * cfg.velocity_gain_per_s * (delayed - v)
        f = np.minimum(np.maximum(f, -self.force_limit), self.force_limit)
        self.velocity_ref = nxt
        still = self.active & (now == 0.0) & (np.abs(v) <= cfg.rest_velocity_mps)
        self._rest_count = np.where(still, self._rest_count + 1, 0)
        self.at_rest |= self.active & (self._rest_count >= cfg.rest_samples)
        self.samples += self.active
        self._resting = bool((self.at_rest | ~self.active).all())
        return np.where(self.active & ~self.at_rest, f, 0.0)


def stopping_distance_m(velocity_mps: float, decel_mps2: float) -> float:
    """Distance an axis needs to stop from ``velocity_mps`` on a ramp of ``decel_mps2``, m."""
    return velocity_mps * velocity_mps / (2.0 * decel_mps2)
