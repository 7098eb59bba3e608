"""PID position controller, the baseline the paper compares the SMC against (its Fig. 11).

F = K_p e + K_i int(e) + K_d de/dt with e = r - y, the derivative taken on the estimated
velocity error (no kick at reference steps), conditional-integration anti-windup at the
thrust limit. Default gains place the three closed-loop poles of the nominal mover
1/(M s^2 + B s) at s = -w: K_p = 3 M w^2, K_i = M w^3, K_d = 3 M w - B.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param

from ._checks import check_dt, declared_per_axis, nominal_model
from .errors import AxisConfigError
from .kernels import PID_ROWS, pid_step


@dataclass(frozen=True)
class PidGains:
    """PID tuning by pole placement: all three poles at -pole_radps (rad/s)."""

    pole_radps: float = param(70.0, 'rad/s', 0.1, 1e4, 'all three closed-loop poles at -pole_radps',
                              per_axis=True, live=True)

    def __post_init__(self) -> None:
        check_fields(self, 'pid', AxisConfigError)


class PidController:
    """PID for N axes, with the same interface as the sliding-mode controller.

    Args:
        nominal_mass_kg: per-axis nominal mover mass for the pole placement, kg.
        nominal_friction_Nspm: per-axis nominal viscous friction, N*s/m.
        force_limit_N: per-axis thrust limit, N.
        gains: pole placement.
    """

    def __init__(self, nominal_mass_kg: np.ndarray, nominal_friction_Nspm: np.ndarray,
                 force_limit_N: np.ndarray, gains: PidGains | None = None) -> None:
        g = gains or PidGains()
        n = int(np.size(nominal_mass_kg))
        self.n_axes = n
        self.mass, self.friction, self.force_limit = nominal_model(nominal_mass_kg, nominal_friction_Nspm,
                                                                   force_limit_N, n)
        mass, friction = self.mass, self.friction
        w = declared_per_axis(PidGains, 'pole_radps', g.pole_radps, n)
        self.kp = 3.0 * mass * w * w
        self.ki = mass * w ** 3
        self.kd = np.maximum(3.0 * mass * w - friction, 0.0)
        # One matrix of the constant parameters (rows: kernels.PID_ROWS); the attributes are its rows.
        self.parameters = np.array([getattr(self, name) for name in PID_ROWS])
        for name, row in zip(PID_ROWS, self.parameters):
            setattr(self, name, row)
        self.integral = np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)
        self._no_feedforward = np.zeros(1)

    def retune(self, gains: PidGains) -> None:
        """New poles from the next sample on; the integral state is kept. Out-of-range gains
        raise ValueError naming the field, and nothing changes."""
        fresh = PidController(self.mass, self.friction, self.force_limit.copy(), gains)
        self.parameters[:] = fresh.parameters       # kp, ki, kd, force_limit are rows of it

    def reset(self) -> None:
        """Forget the integral state."""
        self.integral[:] = 0.0
        self.saturated[:] = False

    def update(self, t: float, dt: float, position_error_m: np.ndarray, velocity_error_mps: np.ndarray,
               velocity_mps: np.ndarray, reference_accel_mps2: np.ndarray,
               load_feedforward_N: np.ndarray | None = None) -> np.ndarray:
        """Thrust command, N (same arguments as :meth:`SlidingModeController.update`).

        Test reference: production runs this step fused in :func:`pmlsm_axis.kernels.axis_sample`
        (``tests/unit/test_axis_fused.py`` checks the two agree bit for bit).
        """
        check_dt(dt)
        force = np.empty(self.n_axes)
        feedforward = self._no_feedforward if load_feedforward_N is None else \
            np.asarray(load_feedforward_N, dtype=np.float64).reshape(-1)
        pid_step(dt, np.asarray(position_error_m, dtype=np.float64).reshape(-1),
                 np.asarray(velocity_error_mps, dtype=np.float64).reshape(-1), feedforward, self.parameters,
                 self.integral, self.saturated, force)
        return force
