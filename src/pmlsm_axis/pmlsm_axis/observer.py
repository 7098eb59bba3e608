"""Extended state observer: mover position, velocity and load force from the encoder.

Why: a 1 um encoder sampled at 1 kHz gives velocity in steps of 1 mm/s; a backward
difference must be filtered, and the filter's lag limits the gains of the position law.
The mover's model is known (the nominal M, B), and so is the thrust it was given, so a
model-based observer predicts the motion and only corrects it with the encoder: low lag,
low noise, and, as a third state, the load force F_L that pushes the mover off its model
(spring, random load, unmodelled friction). The position law feeds F_L forward, so a
constant or slowly varying load no longer has to be carried by the sliding variable.

Model per axis (Eq. 4 with the load as a state that is constant over one sample)::

    dx/dt = v,   M dv/dt = F - B v - F_L,   dF_L/dt = 0

discretised exactly for a thrust F held over each sample (zero-order hold):
xi_k^- = Phi xi_(k-1) + Gamma F_(k-1), then the encoder sample y_k corrects it,
xi_k = xi_k^- + L (y_k - x_k^-) (current estimator: the estimate of sample k uses y_k).
The estimation error obeys e_k = (I - L C) Phi e_(k-1); L places its three eigenvalues at
z = exp(-w_o T) (w_o = ``bandwidth_radps``) by Ackermann's formula.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from pmlsm_msgs_py.core.spec import check_fields, param

from .errors import AxisConfigError
from .kernels import observe_step


N_STATES = 3          # x, v, F_L


@dataclass(frozen=True)
class ObserverConfig:
    """Settings of the extended state observer of every axis.

    Attributes:
        enabled: use the observer's velocity (and load force); False falls back to the
            filtered backward difference of the encoder (:mod:`.estimation`).
        bandwidth_radps: w_o, where the three poles of the estimation error sit, rad/s.
        load_feedforward: add the estimated load force F_L to the thrust command.
        feedforward_cutoff_hz: the load force goes through a first-order low-pass of this
            cut-off before it is fed forward, Hz (the disturbance-observer bandwidth; see
            :meth:`pmlsm_axis.axis.AxisController._feedforward`).
    """

    enabled: bool = param(True, '', description='estimate velocity and load force with the extended '
                          'state observer (false: filtered encoder difference)')
    bandwidth_radps: float = param(2400.0, 'rad/s', 1.0, 5000.0, 'w_o, where the three poles of the '
                                   'estimation error sit')
    load_feedforward: bool = param(True, '', description='add the estimated load force to the thrust command')
    feedforward_cutoff_hz: float = param(80.0, 'Hz', 0.1, 1e4, 'low-pass cut-off of the fed-forward load force')

    def __post_init__(self) -> None:
        check_fields(self, 'observer', AxisConfigError)


def discrete_model(mass_kg: float, friction_Nspm: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of the state [x (m), v (m/s), F_L (N)] for a thrust held over ``dt`` s:
    the exact zero-order-hold discretisation, exp([[A, B], [0, 0]] dt)."""
    m, b = mass_kg, friction_Nspm
    a = np.zeros((N_STATES + 1, N_STATES + 1))
    a[0, 1] = 1.0
    a[1, 1], a[1, 2], a[1, 3] = -b / m, -1.0 / m, 1.0 / m      # friction, load, thrust
    lifted = scipy.linalg.expm(a * dt)
    return lifted[:N_STATES, :N_STATES].copy(), lifted[:N_STATES, N_STATES].copy()


def observer_gain(phi: np.ndarray, pole: float) -> np.ndarray:
    """L such that (I - L C) Phi has every eigenvalue at ``pole`` (C = [1, 0, ...]).

    Ackermann's formula for the current estimator: L = p(Phi) O^-1 [0, ..., 0, 1]^T with
    O = [C Phi; C Phi^2; ...; C Phi^n] and p(z) = (z - pole)^n.
    """
    n = phi.shape[0]
    c = np.zeros(n)
    c[0] = 1.0
    obs = np.vstack([c @ np.linalg.matrix_power(phi, j) for j in range(1, n + 1)])
    p_phi = np.linalg.matrix_power(phi - pole * np.eye(n), n)
    unit = np.zeros(n)
    unit[-1] = 1.0
    return p_phi @ np.linalg.solve(obs, unit)


class ExtendedStateObserver:
    """Position, velocity and load force of N axes from encoder samples and held thrusts.

    Args:
        nominal_mass_kg: per-axis mover mass of the model, kg.
        nominal_friction_Nspm: per-axis viscous friction of the model, N*s/m.
        bandwidth_radps: w_o, estimation-error poles at z = exp(-w_o T), rad/s.

    The model and the gain are computed for each sample interval T the observer meets (one,
    normally; two if a sample was lost and the thrust was held twice as long) and kept.
    """

    def __init__(self, nominal_mass_kg: np.ndarray, nominal_friction_Nspm: np.ndarray,
                 bandwidth_radps: float = 2400.0) -> None:
        self.mass = np.asarray(nominal_mass_kg, dtype=float).reshape(-1).copy()
        self.friction = np.asarray(nominal_friction_Nspm, dtype=float).reshape(-1).copy()
        if not (math.isfinite(bandwidth_radps) and bandwidth_radps > 0):
            raise AxisConfigError(f'observer.bandwidth_radps = {bandwidth_radps!r} must be > 0')
        self.bandwidth_radps = float(bandwidth_radps)
        self.n_axes = self.mass.size
        self.n_states = N_STATES
        self.state = np.zeros((self.n_axes, self.n_states))
        self.scratch = np.zeros(self.n_states)     # the kernel's prediction buffer
        self._models: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.started = False                       # has it taken a first sample

    def model(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi (N, n, n), Gamma (N, n), L (N, n)) for a sample interval of ``dt`` s."""
        key = round(dt * 1e9)                       # ns: equal stamps give equal keys
        if key not in self._models:
            n, k = self.n_axes, self.n_states
            phi, gamma, gain = np.empty((n, k, k)), np.empty((n, k)), np.empty((n, k))
            pole = math.exp(-self.bandwidth_radps * dt)
            for i in range(n):
                phi[i], gamma[i] = discrete_model(self.mass[i], self.friction[i], dt)
                gain[i] = observer_gain(phi[i], pole)
            self._models[key] = (phi, gamma, gain)
        return self._models[key]

    @property
    def position_m(self) -> np.ndarray:
        return self.state[:, 0]

    @property
    def velocity_mps(self) -> np.ndarray:
        return self.state[:, 1]

    @property
    def load_force_N(self) -> np.ndarray:
        """Estimated F_L (acting against positive thrust), N."""
        return self.state[:, 2]

    def reset(self) -> None:
        """Forget the estimate; the next sample starts from the encoder at rest, no load."""
        self.state[:] = 0.0
        self.started = False

    def update(self, dt: float, position_m: np.ndarray, applied_force_N: np.ndarray) -> np.ndarray:
        """Estimate after encoder sample y_k, given the thrust held since the last sample.

        Test reference: production runs this step fused in :func:`pmlsm_axis.kernels.axis_sample`
        (``tests/unit/test_axis_fused.py`` checks the two agree bit for bit).

        Args:
            dt: time since the previous sample, s (> 0).
            position_m: encoder positions y_k, m.
            applied_force_N: thrust held over [t_(k-1), t_k) per axis, N.

        Returns:
            The velocity estimate per axis, m/s (a view of the state).
        """
        if not self.started:
            self.state[:, 0] = position_m
            self.state[:, 1:] = 0.0
            self.started = True
            return self.state[:, 1]
        if not (math.isfinite(dt) and dt > 0):
            raise AxisConfigError(f'observer: dt = {dt!r} must be a finite time > 0 s')
        phi, gamma, gain = self.model(dt)
        observe_step(phi, gamma, gain, self.state, np.asarray(position_m, dtype=np.float64).reshape(-1),
                     np.asarray(applied_force_N, dtype=np.float64).reshape(-1), self.scratch)
        return self.state[:, 1]
