"""Integral sliding-mode position controller of the paper (Eqs. 6-10), vectorised over axes.

Error state of axis i (positions from the encoder): x1 = y - r, x2 = v - dr/dt, with the
nominal mover model M dv/dt = F - B v - F_L (Eq. 4). The target error dynamics are
A + B K = [[0, 1], [-w^2, -2 zeta w]] (critically damped for zeta = 1). With C = [lambda, 1],
the integral switching function of Eq. 7 is

    s = C x(t) - z(t),   dz/dt = C (A + B K) x,   z(0) = C x(0)      (so s(0) = 0)

and enforcing the variable exponential reaching law with boundary layer (Eqs. 8-10)

    ds/dt = -eta s - (epsilon |X| + k / M) sat(s / sigma),   |X| = sqrt((lambda x1)^2 + x2^2)

on the nominal model gives the thrust command

    F = B v + M d2r/dt2 - M (w^2 x1 + 2 zeta w x2) - M eta s - (M epsilon |X| + k) sat(s / sigma).

On the sliding surface the error obeys the target dynamics whatever the matched load; the
integral state gives zero steady-state error to a constant load. It integrates only while
the reference does not accelerate (d2r/dt2 = 0): during a synchronised move the axis lags its
moving target by tens of um, and integrating that lag released it as an overshoot after the
move (37 um with the spring; 3 um once the integral holds during moves). Anti-windup: while the
command exceeds the thrust limit, z is re-based so that |s| <= sigma, i.e. the controller
restarts its reaching phase from where the saturated axis really is instead of accumulating
an error it cannot act on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param

from ._checks import check_dt, declared_per_axis, nominal_model
from .errors import AxisConfigError
from .kernels import SMC_ROWS, smc_step


@dataclass(frozen=True)
class SmcGains:
    """Tuning of the sliding-mode controller (scalars apply to every axis).

    Attributes:
        natural_frequency_radps: w of the target error dynamics, rad/s.
        damping: zeta of the target error dynamics (1 = critically damped).
        surface_slope_per_s: lambda in C = [lambda, 1], 1/s.
        reaching_rate_per_s: eta of the exponential reaching term, 1/s (eta > epsilon).
        reaching_state_gain_per_s: epsilon of the state-dependent switching term, 1/s.
        switching_force_N: k of the boundary-layer switching term (Eq. 9), N.
        boundary_layer_mps: sigma, thickness of the boundary layer around s = 0, m/s.
    """

    natural_frequency_radps: float = param(130.0, 'rad/s', 0.1, 1e4, 'w of the target error dynamics',
                                           per_axis=True, live=True)
    damping: float = param(1.0, '', 0.1, 10.0, 'zeta of the target error dynamics (1: critically damped)',
                           per_axis=True, live=True)
    surface_slope_per_s: float = param(60.0, '1/s', 0.0, 1e5, 'lambda in C = [lambda, 1]', per_axis=True,
                                       live=True)
    reaching_rate_per_s: float = param(300.0, '1/s', 0.0, 1e5, 'eta of the exponential reaching term',
                                       per_axis=True, live=True)
    reaching_state_gain_per_s: float = param(20.0, '1/s', 0.0, 1e5, 'epsilon of the state-dependent '
                                             'switching term', per_axis=True, live=True)
    switching_force_N: float = param(20.0, 'N', 0.0, 1e6, 'k of the boundary-layer switching term (Eq. 9)',
                                     per_axis=True, live=True)
    boundary_layer_mps: float = param(0.01, 'm/s', 1e-9, 1e3, 'sigma, thickness of the boundary layer '
                                      'around s = 0', per_axis=True, live=True)

    def __post_init__(self) -> None:
        check_fields(self, 'smc', AxisConfigError)


class SlidingModeController:
    """Integral SMC for N axes with nominal models (M_i, B_i) and thrust limits.

    Args:
        nominal_mass_kg: per-axis nominal mover mass used by the law, kg.
        nominal_friction_Nspm: per-axis nominal viscous friction, N*s/m.
        force_limit_N: per-axis largest thrust the drive can deliver, N.
        gains: tuning; scalars or per-axis arrays are accepted field by field.
    """

    # Per-axis gains (set from SmcGains in __init__, then rows of ``parameters``):
    omega: np.ndarray
    zeta: np.ndarray
    lam: np.ndarray
    eta: np.ndarray
    eps: np.ndarray
    k_sw: np.ndarray
    sigma: np.ndarray

    def __init__(self, nominal_mass_kg: np.ndarray, nominal_friction_Nspm: np.ndarray,
                 force_limit_N: np.ndarray, gains: SmcGains | None = None) -> None:
        g = gains or SmcGains()
        n = int(np.size(nominal_mass_kg))
        self.n_axes = n
        self.mass, self.friction, self.force_limit = nominal_model(nominal_mass_kg, nominal_friction_Nspm,
                                                                   force_limit_N, n)
        for attribute, name in (('omega', 'natural_frequency_radps'), ('zeta', 'damping'),
                                ('lam', 'surface_slope_per_s'), ('eta', 'reaching_rate_per_s'),
                                ('eps', 'reaching_state_gain_per_s'), ('k_sw', 'switching_force_N'),
                                ('sigma', 'boundary_layer_mps')):
            setattr(self, attribute, declared_per_axis(SmcGains, name, getattr(g, name), n))
        # One matrix of the constant parameters (rows: kernels.SMC_ROWS); the attributes are its rows.
        self.parameters = np.array([getattr(self, name) for name in SMC_ROWS])
        for name, row in zip(SMC_ROWS, self.parameters):
            setattr(self, name, row)
        self.z = np.zeros(n)
        self._no_feedforward = np.zeros(1)
        self.surface = np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)
        self.started = False

    def retune(self, gains: SmcGains) -> None:
        """New gains from the next sample on; the nominal model, the integral state and the
        surface are kept (a live change of gains does not restart the law). Out-of-range
        gains raise ValueError naming the field, and nothing changes."""
        fresh = SlidingModeController(self.mass.copy(), self.friction.copy(), self.force_limit.copy(), gains)
        self.parameters[:] = fresh.parameters       # the named attributes are rows of it

    def reset(self) -> None:
        """Forget the integral state; the next update starts on the surface (s = 0)."""
        self.z[:] = 0.0
        self.surface[:] = 0.0
        self.saturated[:] = False
        self.started = False

    def update(self, t: float, dt: float, position_error_m: np.ndarray, velocity_error_mps: np.ndarray,
               velocity_mps: np.ndarray, reference_accel_mps2: np.ndarray,
               load_feedforward_N: np.ndarray | None = None) -> np.ndarray:
        """Thrust command for this sample, N.

        Test reference: production runs this step fused in :func:`pmlsm_axis.kernels.axis_sample`
        (``tests/unit/test_axis_fused.py`` checks the two agree bit for bit).

        Args:
            t: sample time, s (unused by the law; kept for the common controller interface).
            dt: time since the previous sample, s.
            position_error_m: x1 = y - r per axis, m.
            velocity_error_mps: x2 = v - dr/dt per axis, m/s.
            velocity_mps: estimated mover velocity per axis (friction feed-forward), m/s.
            reference_accel_mps2: d2r/dt2 per axis (inertia feed-forward), m/s^2.
            load_feedforward_N: estimated load force to add to the command, N (none: 0).
        """
        check_dt(dt)
        if not self.started:
            self.z[:] = self.lam * position_error_m + velocity_error_mps
            self.started = True
        accel = np.asarray(reference_accel_mps2, dtype=np.float64).reshape(-1)
        force = np.empty(self.n_axes)
        feedforward = self._no_feedforward if load_feedforward_N is None else \
            np.asarray(load_feedforward_N, dtype=np.float64).reshape(-1)
        smc_step(dt, np.asarray(position_error_m, dtype=np.float64), np.asarray(velocity_error_mps, dtype=np.float64),
                 np.asarray(velocity_mps, dtype=np.float64), accel, feedforward, self.parameters, self.z,
                 self.surface, self.saturated, force)
        return force
