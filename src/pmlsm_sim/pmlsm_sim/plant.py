"""Drives and PMLSMs of N axes: dq electrical model, PI current loop, mechanics.

Per axis, in SI units (the paper's Eqs. 1-4 with a non-salient mover, L_d = L_q = L):

    L di_d/dt = u_d - R i_d + (pi/tau) v L i_q               (Eq. 1, d axis)
    L di_q/dt = u_q - R i_q - (pi/tau) v (L i_d + psi_f)     (Eq. 1, q axis)
    F_e = k_t i_q,  k_t = 3/2 (pi/tau) psi_f                 (Eqs. 2-3)
    M dv/dt = F_e - F_L - B v,  F_L = k_s (x - x_0) + f_ext   (Eq. 4, spring and other loads)

The drive closes a PI current loop with i_d* = 0 at ``rate_hz`` (20 kHz) under the 1 kHz
position sample: at each 50 us sub-step it samples i_d, i_q and v, computes
u = PI(i* - i) + decoupling, limits |u| to U_dc/sqrt(3) (conditional-integration
anti-windup), and holds u over the sub-step (zero-order hold, like the PWM average).
The motional terms of Eq. 1 are evaluated with the state at the start of each sub-step,
the same sample the drive's decoupling uses (v changes by at most a few mm/s in 50 us).

Speed: while the voltage limit is not reached, decoupling cancels the motional terms and
the whole sub-stepped loop is linear, so the 20 sub-steps of one position sample collapse
into one exact matrix map (computed once with the matrix exponential). Each sample first
evaluates the voltage that map implies at every sub-step; only the axes whose voltage
would exceed the limit are stepped sub-step by sub-step with saturation. Both paths give
the same result to rounding when no limit is active (tested).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numba
import numpy as np
import scipy.linalg

from pmlsm_sim.errors import SimConfigError
from pmlsm_sim.motors import CurrentLoopParams, MotorParams

# State columns of one axis.
I_D, I_Q, X, V, Z_D, Z_Q = range(6)
STATE_SIZE = 6
INPUT_SIZE = 2  # [i_q* (A), load force not proportional to x (N)]
#: Where every mover starts, m: at rest, with no current, at this position.
START_POSITION_M = 0.0


class PlantKernel(NamedTuple):
    """The plant's arrays and constants as :func:`step_in_place` reads them
    (:meth:`DrivePlant.kernel_record`): the plant's own arrays, no copies, so what the kernel
    writes is the plant's state. Python hands it to the kernel as the plain tuple of its
    fields, which the kernel names again (as :mod:`pmlsm_axis.kernels` explains)."""

    state: np.ndarray              # per axis: x m, v m/s, i_q A, the current loop's integral V
    peak_current: np.ndarray       # I_peak, A
    lifted: np.ndarray             # the exact sub-step map per axis
    spring_force_at_zero: np.ndarray   # k_s x_0, N
    kp_current: np.ndarray         # the current loop's K_p, V/A
    ki_substep: np.ndarray         # its K_i over one sub-step, V/A
    inductance: np.ndarray         # L, H
    flux: np.ndarray               # flux linkage, Wb
    pi_over_tau: np.ndarray        # pi / tau_p, rad/m
    voltage_limit: np.ndarray      # V
    sub_ad: np.ndarray             # one sub-step's A_d (the voltage-limited path)
    sub_bd: np.ndarray             # its B_d
    substeps: int                  # sub-steps per position sample
    sw: np.ndarray                 # scratch: a sub-step's state and input
    over: np.ndarray               # scratch: axes at their voltage limit (bool)


@numba.njit(cache=True)
def _lifted_step(iq_ref: np.ndarray, load: np.ndarray, p: PlantKernel) -> bool:
    """Apply the lifted linear map of every axis to [state, i_q* clipped to +-peak, load -
    the spring's constant force] (that input row is left in ``p.sw``); flag the axes whose PI
    + decoupling voltage would exceed the limit at some sub-step (``p.over``: their new state
    is then not valid). Returns True if some axis is flagged."""
    lifted, state, sw, over, peak = p.lifted, p.state, p.sw, p.over, p.peak_current
    spring_force_at_zero, kp, ell, flux = p.spring_force_at_zero, p.kp_current, p.inductance, p.flux
    pi_over_tau, u_max = p.pi_over_tau, p.voltage_limit
    n_axes, n_points, n_state, n_in = lifted.shape
    sub = np.empty(n_state)
    any_over = False
    for n in range(n_axes):
        sw[n, :STATE_SIZE] = state[n, :]
        iq = iq_ref[n]                      # clipped to +-peak (NaN stays NaN, as with numpy)
        if iq < -peak[n]:
            iq = -peak[n]
        elif iq > peak[n]:
            iq = peak[n]
        sw[n, STATE_SIZE] = iq
        sw[n, STATE_SIZE + 1] = load[n] - spring_force_at_zero[n]
        limit2 = u_max[n] * u_max[n]
        over[n] = False
        for j in range(n_points):
            for a in range(n_state):
                if a == X and j < n_points - 1:      # the voltage check does not need the position
                    continue
                acc = 0.0
                for b in range(n_in):
                    acc += lifted[n, j, a, b] * sw[n, b]
                sub[a] = acc
            if j == n_points - 1:
                state[n, :] = sub
            elif not over[n]:
                omega = pi_over_tau[n] * sub[V]
                u_d = sub[Z_D] - kp[n] * sub[I_D] - omega * ell[n] * sub[I_Q]
                u_q = sub[Z_Q] + kp[n] * (sw[n, STATE_SIZE] - sub[I_Q]) + omega * (ell[n] * sub[I_D] + flux[n])
                if u_d * u_d + u_q * u_q > limit2:
                    over[n] = True
        any_over |= over[n]
    return any_over


@numba.njit(cache=True)
def _saturating_substeps(state: np.ndarray, iq_ref: np.ndarray, w_f: np.ndarray, ad: np.ndarray, bd: np.ndarray,
                         kp: np.ndarray, ki_t: np.ndarray, ell: np.ndarray, flux: np.ndarray,
                         pi_over_tau: np.ndarray, u_max: np.ndarray, substeps: int) -> None:
    """The drive's 20 kHz loop sub-step by sub-step: PI + decoupling, |u| limited to u_max
    (scaled along its direction), integrators frozen while limited; exact ZOH of the rest."""
    q = np.empty(4)
    u = np.empty(3)
    for n in range(state.shape[0]):
        u[2] = w_f[n]
        for _ in range(substeps):
            e_d = -state[n, I_D]
            e_q = iq_ref[n] - state[n, I_Q]
            omega = pi_over_tau[n] * state[n, V]
            emf_d = -omega * ell[n] * state[n, I_Q]
            emf_q = omega * (ell[n] * state[n, I_D] + flux[n])
            u_d = kp[n] * e_d + state[n, Z_D] + emf_d
            u_q = kp[n] * e_q + state[n, Z_Q] + emf_q
            mag = math.hypot(u_d, u_q)
            free = mag <= u_max[n]
            scale = 1.0 if free else u_max[n] / max(mag, 1e-300)
            u[0] = u_d * scale - emf_d
            u[1] = u_q * scale - emf_q
            for a in range(4):
                acc = 0.0
                for b in range(4):
                    acc += ad[n, a, b] * state[n, b]
                for b in range(3):
                    acc += bd[n, a, b] * u[b]
                q[a] = acc
            state[n, :4] = q
            if free:
                state[n, Z_D] += ki_t[n] * e_d
                state[n, Z_Q] += ki_t[n] * e_q


@numba.njit(cache=True)
def step_in_place(iq_ref: np.ndarray, load: np.ndarray, plant: tuple[Any, ...]) -> bool:
    """:func:`step_plant` called from Python (``plant``: the fields of a :class:`PlantKernel`)."""
    return step_plant(iq_ref, load, PlantKernel(*plant))


@numba.njit(cache=True)
def step_plant(iq_ref: np.ndarray, load: np.ndarray, p: PlantKernel) -> bool:
    """One position sample of every axis of the plant ``p`` in place: the lifted linear map
    (:func:`_lifted_step`), then, for the axes whose voltage it would have limited, the
    sub-stepped loop (:func:`_saturating_substeps`) from the sample's start (``sw``;
    ``ki_substep`` is K_i times the sub-step, V/A). Returns True if some axis was
    voltage-limited."""
    if not _lifted_step(iq_ref, load, p):
        return False
    sw, state = p.sw, p.state
    idx = np.flatnonzero(p.over)
    m = idx.shape[0]
    start = np.empty((m, STATE_SIZE))
    iq, w_f = np.empty(m), np.empty(m)
    for j in range(m):
        start[j, :] = sw[idx[j], :STATE_SIZE]
        iq[j] = sw[idx[j], STATE_SIZE]
        w_f[j] = sw[idx[j], STATE_SIZE + 1]
    _saturating_substeps(start, iq, w_f, p.sub_ad[idx], p.sub_bd[idx], p.kp_current[idx], p.ki_substep[idx],
                         p.inductance[idx], p.flux[idx], p.pi_over_tau[idx], p.voltage_limit[idx], p.substeps)
    for j in range(m):
        state[idx[j], :] = start[j, :]
    return True


@numba.njit(cache=True)
def brake_in_place(state: np.ndarray, mask: np.ndarray, position: np.ndarray) -> None:
    """Torque off and holding brake on the axes of ``mask``: each mover's state is zero but
    its position, which is ``position`` (m)."""
    for n in range(state.shape[0]):
        if mask[n]:
            state[n, :] = 0.0
            state[n, X] = position[n]


#: :func:`apply_in_place`'s answer: some axis was voltage-limited; some drive tripped.
SATURATED, TRIPPED = 1, 2


@numba.njit(cache=True)
def apply_in_place(iq_ref: np.ndarray, load: np.ndarray, braked: np.ndarray, brake_position: np.ndarray,
                   applied: np.ndarray, last_position: np.ndarray, trip_limits: np.ndarray, trip_code: np.ndarray,
                   plant: tuple[Any, ...]) -> int:
    """:func:`apply_drives` called from Python (``plant``: the fields of a :class:`PlantKernel`)."""
    return apply_drives(iq_ref, load, braked, brake_position, applied, last_position, trip_limits, trip_code,
                        PlantKernel(*plant))


@numba.njit(cache=True)
def apply_drives(iq_ref: np.ndarray, load: np.ndarray, braked: np.ndarray, brake_position: np.ndarray,
                 applied: np.ndarray, last_position: np.ndarray, trip_limits: np.ndarray, trip_code: np.ndarray,
                 p: PlantKernel) -> int:
    """One sample of the drives after their commands (:meth:`pmlsm_sim.drives.SimulatedDrives.apply`
    and the engine's compiled loop): each holds its command within its own current limit
    (``applied``, A; 0 where ``braked``), the positions before the step go to
    ``last_position`` (m), the motors ``p`` step (:func:`step_plant`), the brakes hold the
    braked movers at ``brake_position`` and :func:`trip_check` judges the new state
    (``trip_limits``, into ``trip_code``). Returns the OR of :data:`SATURATED` and
    :data:`TRIPPED`."""
    state, peak = p.state, p.peak_current
    any_braked = False
    for n in range(state.shape[0]):
        applied[n] = 0.0 if braked[n] else min(max(iq_ref[n], -peak[n]), peak[n])
        last_position[n] = state[n, X]            # where each mover was last finite
        any_braked |= braked[n]
    flags = SATURATED if step_plant(applied, load, p) else 0
    if any_braked:
        brake_in_place(state, braked, brake_position)
    if trip_check(state, peak, trip_limits, trip_code):
        flags |= TRIPPED
    return flags


#: ``trip_check``'s ``limits`` array, one row per axis: what each column holds.
(TRIP_OVERCURRENT_RATIO, TRIP_POSITION_MIN, TRIP_POSITION_MAX, TRIP_VELOCITY_MAX, TRIP_STOP_DECEL,
 TRIP_STOP_LAG, TRIP_REST_VELOCITY) = range(7)


@numba.njit(cache=True)
def trip_check(state: np.ndarray, peak_current: np.ndarray, limits: np.ndarray, out: np.ndarray) -> bool:
    """Per axis n into ``out``, with that axis's row of ``limits``: 1 where the state is no
    longer finite, 2 where |i_d| or |i_q| exceeds ``TRIP_OVERCURRENT_RATIO`` times the drive's
    peak current (its overcurrent trip), 3 where the mover, moving outward faster than
    ``TRIP_REST_VELOCITY`` (m/s), could no longer stop inside the position limits (its
    stopping point x + v|v| / (2 a) + v t_lag, with the deceleration a = ``TRIP_STOP_DECEL``
    the drive can count on and the lag t_lag = ``TRIP_STOP_LAG`` of the stop's start, lies
    beyond [``TRIP_POSITION_MIN``, ``TRIP_POSITION_MAX``], m, on the side it heads for: a
    mover outside may always be brought back), 4 where |v| exceeds ``TRIP_VELOCITY_MAX``
    (m/s), 0 otherwise. Returns True if some axis tripped."""
    tripped = False
    for n in range(state.shape[0]):
        row = limits[n]
        code = 0
        limit = row[TRIP_OVERCURRENT_RATIO] * peak_current[n]
        for j in range(state.shape[1]):
            if not np.isfinite(state[n, j]):
                code = 1
                break
        if code == 0 and (abs(state[n, I_D]) > limit or abs(state[n, I_Q]) > limit):
            code = 2
        if code == 0:
            v = state[n, V]
            stop_at = state[n, X] + v * abs(v) / (2.0 * row[TRIP_STOP_DECEL]) + v * row[TRIP_STOP_LAG]
            rest = row[TRIP_REST_VELOCITY]
            if (stop_at > row[TRIP_POSITION_MAX] and v > rest) or (stop_at < row[TRIP_POSITION_MIN] and v < -rest):
                code = 3
            elif abs(v) > row[TRIP_VELOCITY_MAX]:
                code = 4
        out[n] = code
        tripped = tripped or code != 0
    return tripped


class DrivePlant:
    """N drives with their PMLSMs, stepped one position sample at a time.

    Args:
        motors: one :class:`MotorParams` per axis.
        sample_time_s: position loop sample time T_s, s (the paper: 1 ms).
        current_loop: the drive's current regulator settings.
        spring_stiffness_Npm: per-axis spring stiffness k_s, N/m (0: no spring).
        spring_zero_m: per-axis spring zero point x_0, m.
    """

    def __init__(self, motors: Sequence[MotorParams], sample_time_s: float = 1e-3,
                 current_loop: CurrentLoopParams | None = None,
                 spring_stiffness_Npm: Sequence[float] | np.ndarray | None = None,
                 spring_zero_m: Sequence[float] | np.ndarray | None = None) -> None:
        if len(motors) < 1:
            raise SimConfigError('motors: at least one motor is needed')
        if not (1e-5 <= sample_time_s <= 0.1):
            raise SimConfigError(f'sample_time_s = {sample_time_s!r} is outside [1e-05, 0.1]')
        self.motors = list(motors)
        self.n_axes = len(self.motors)
        self.sample_time_s = float(sample_time_s)
        self.current_loop = current_loop or CurrentLoopParams()
        substeps = self.current_loop.rate_hz * self.sample_time_s
        if abs(substeps - round(substeps)) > 1e-9 or round(substeps) < 1:
            raise SimConfigError(
                f'current_loop.rate_hz = {self.current_loop.rate_hz} must be an integer '
                f'multiple of the position rate {1.0 / self.sample_time_s} Hz')
        self.substeps = int(round(substeps))
        self.substep_s = self.sample_time_s / self.substeps
        n = self.n_axes
        self.spring_stiffness_Npm = self._per_axis(spring_stiffness_Npm, 0.0, 'spring_stiffness_Npm')
        self.spring_zero_m = self._per_axis(spring_zero_m, 0.0, 'spring_zero_m')
        if np.any(self.spring_stiffness_Npm < 0):
            raise SimConfigError('spring_stiffness_Npm must be >= 0')
        # F_L = k_s x - k_s x0 + f_ext: the constant part joins the load input, N.
        self._spring_force_at_zero = self.spring_stiffness_Npm * self.spring_zero_m

        self.resistance = np.array([m.resistance_ohm for m in self.motors])
        self.inductance = np.array([m.inductance_H for m in self.motors])
        self.force_constant = np.array([m.force_constant_NpA for m in self.motors])
        self.flux = np.array([m.flux_linkage_Wb for m in self.motors])
        self.pi_over_tau = np.array([m.electrical_rate_radpm for m in self.motors])
        self.voltage_limit = np.array([m.voltage_limit_V for m in self.motors])
        self.peak_current = np.array([m.peak_current_A for m in self.motors])
        wc = 2.0 * np.pi * self.current_loop.bandwidth_hz
        self.kp_current = self.inductance * wc          # V/A
        self.ki_current = self.resistance * wc          # V/(A*s)
        self.ki_substep = self.ki_current * self.substep_s   # K_i over one sub-step, V/A
        self.mass = np.array([m.mass_kg for m in self.motors])
        self.friction = np.array([m.viscous_friction_Nspm for m in self.motors])

        self.state = np.zeros((n, STATE_SIZE))
        self.state[:, X] = START_POSITION_M
        self._lifted = np.zeros((n, self.substeps + 1, STATE_SIZE, STATE_SIZE + INPUT_SIZE))
        self._sub_ad = np.zeros((n, 4, 4))
        self._sub_bd = np.zeros((n, 4, 3))
        for axis in range(n):
            self._build_axis(axis)
        self._sw = np.zeros((n, STATE_SIZE + INPUT_SIZE))
        self._over = np.zeros(n, dtype=np.bool_)
        self.saturated_samples = 0  # position samples in which some axis hit the voltage limit
        self.kernel_fields = tuple(self.kernel_record())      # as step_in_place takes them

    def _per_axis(self, values: Sequence[float] | np.ndarray | None, default: float, name: str) -> np.ndarray:
        if values is None:
            return np.full(self.n_axes, default)
        arr = np.asarray(values, dtype=float)
        if arr.shape != (self.n_axes,) or not np.all(np.isfinite(arr)):
            raise SimConfigError(f'{name}: need {self.n_axes} finite values, got {values!r}')
        return arr.copy()

    # -- model construction -------------------------------------------------------------

    def _build_axis(self, axis: int) -> None:
        """Exact ZOH sub-step matrices and the lifted linear map of one axis."""
        r, ell = self.resistance[axis], self.inductance[axis]
        kt, mass, fric = self.force_constant[axis], self.mass[axis], self.friction[axis]
        ks = self.spring_stiffness_Npm[axis]
        a_c = np.array([[-r / ell, 0, 0, 0],
                        [0, -r / ell, 0, 0],
                        [0, 0, 0, 1.0],
                        [0, kt / mass, -ks / mass, -fric / mass]])
        b_c = np.array([[1 / ell, 0, 0],
                        [0, 1 / ell, 0],
                        [0, 0, 0],
                        [0, 0, -1 / mass]])
        aug = np.zeros((7, 7))
        aug[:4, :4] = a_c
        aug[:4, 4:] = b_c
        phi = scipy.linalg.expm(aug * self.substep_s)
        ad, bd = phi[:4, :4], phi[:4, 4:]
        self._sub_ad[axis], self._sub_bd[axis] = ad, bd

        kp, ki_t = self.kp_current[axis], self.ki_current[axis] * self.substep_s
        # Linear regime: u = PI output (decoupling cancels the motional EMF exactly).
        c_u = np.zeros((2, STATE_SIZE))
        c_u[0, I_D], c_u[0, Z_D] = -kp, 1.0
        c_u[1, I_Q], c_u[1, Z_Q] = -kp, 1.0
        d_u = np.array([[0.0, 0.0], [kp, 0.0]])
        f = np.zeros((STATE_SIZE, STATE_SIZE))
        g = np.zeros((STATE_SIZE, INPUT_SIZE))
        f[:4, :4] = ad + bd[:, :2] @ c_u[:, :4]
        f[:4, 4:] = bd[:, :2] @ c_u[:, 4:]
        g[:4, :] = bd[:, :2] @ d_u
        g[:4, 1] += bd[:, 2]
        f[Z_D, I_D] = -ki_t
        f[Z_Q, I_Q] = -ki_t
        f[Z_D, Z_D] = f[Z_Q, Z_Q] = 1.0
        g[Z_Q, 0] = ki_t
        lifted = np.zeros((self.substeps + 1, STATE_SIZE, STATE_SIZE + INPUT_SIZE))
        lifted[0, :, :STATE_SIZE] = np.eye(STATE_SIZE)
        for j in range(self.substeps):
            lifted[j + 1, :, :STATE_SIZE] = f @ lifted[j, :, :STATE_SIZE]
            lifted[j + 1, :, STATE_SIZE:] = f @ lifted[j, :, STATE_SIZE:] + g
        self._lifted[axis] = lifted

    def set_mass(self, axis: int, mass_kg: float) -> None:
        """Change one mover's mass (a payload picked up), effective from the next sample."""
        if not (np.isfinite(mass_kg) and 0.05 <= mass_kg <= 1000.0):
            raise SimConfigError(f'mass_kg = {mass_kg!r} is outside the allowed range [0.05, 1000]')
        self.mass[axis] = mass_kg
        self._build_axis(axis)

    # -- stepping -----------------------------------------------------------------------

    def step(self, iq_ref_A: np.ndarray, load_force_N: np.ndarray) -> None:
        """Advance every axis by one position sample.

        Args:
            iq_ref_A: q-axis current command per axis, A; the drive clips it to its peak.
            load_force_N: load force per axis not proportional to position (random, step
                loads), N, held over the sample; the spring is part of the model.
        """
        n = self.n_axes
        iq_ref = np.ascontiguousarray(iq_ref_A, dtype=np.float64)
        load = np.ascontiguousarray(load_force_N, dtype=np.float64)
        if iq_ref.shape != (n,) or load.shape != (n,):
            iq_ref, load = (np.ascontiguousarray(np.broadcast_to(a, (n,))) for a in (iq_ref, load))
        if step_in_place(iq_ref, load, self.kernel_fields):
            self.saturated_samples += 1

    def kernel_record(self) -> PlantKernel:
        """The plant's arrays as the compiled loop steps them, taken at each stretch (a mass
        change rebuilds an axis's map inside the same arrays, and a stretch ends before one)."""
        return PlantKernel(self.state, self.peak_current, self._lifted, self._spring_force_at_zero, self.kp_current,
                           self.ki_substep, self.inductance, self.flux, self.pi_over_tau, self.voltage_limit,
                           self._sub_ad, self._sub_bd, self.substeps, self._sw, self._over)

    def compile_kernels(self) -> None:
        """Load the compiled steps (linear and voltage-limited) now, on a copy of one axis's
        state: the first samples are then not late by their loading time. The plant's own
        state does not change."""
        one = slice(0, 1)
        state = np.zeros((1, STATE_SIZE))
        over = np.ones(1, dtype=np.bool_)
        _saturating_substeps(state, np.zeros(1), np.zeros(1), self._sub_ad[one], self._sub_bd[one],
                             self.kp_current[one], self.ki_substep[one], self.inductance[one], self.flux[one],
                             self.pi_over_tau[one], self.voltage_limit[one], self.substeps)
        first = PlantKernel._make(f[one] if isinstance(f, np.ndarray) else f for f in self.kernel_record())
        step_in_place(np.zeros(1), np.zeros(1), tuple(first._replace(state=state, sw=np.zeros((1, self._sw.shape[1])),
                                                                     over=over)))

    def _step_saturating(self, idx: np.ndarray, sw: np.ndarray) -> np.ndarray:
        """Sub-step the axes ``idx`` one by one with voltage limit and anti-windup, from
        ``sw`` (their rows of the lifted step's input); returns their new states."""
        state = sw[:, :STATE_SIZE].copy()
        _saturating_substeps(state, sw[:, STATE_SIZE].copy(), sw[:, STATE_SIZE + 1].copy(),
                             self._sub_ad[idx], self._sub_bd[idx], self.kp_current[idx], self.ki_substep[idx],
                             self.inductance[idx], self.flux[idx], self.pi_over_tau[idx], self.voltage_limit[idx],
                             self.substeps)
        return state

    def brake(self, mask: np.ndarray, position_m: np.ndarray) -> None:
        """Torque off and holding brake on the axes of ``mask``: each mover stands at
        ``position_m`` with zero current, velocity and current-loop state (what a tripped
        drive's safe torque off and the carriage's brake do; the run's state stays finite)."""
        brake_in_place(self.state, np.asarray(mask, dtype=np.bool_), np.asarray(position_m, dtype=np.float64))

    # -- measurements -------------------------------------------------------------------

    @property
    def position_m(self) -> np.ndarray:
        """True mover positions, m (what the encoder quantizes)."""
        return self.state[:, X]

    @property
    def velocity_mps(self) -> np.ndarray:
        """True mover velocities, m/s."""
        return self.state[:, V]

    @property
    def current_dq_A(self) -> np.ndarray:
        """Sampled d and q currents, shape (N, 2), A."""
        return self.state[:, I_D:I_Q + 1]

    @property
    def thrust_N(self) -> np.ndarray:
        """Electromagnetic thrust k_t * i_q (Eq. 3), N."""
        return self.force_constant * self.state[:, I_Q]

    def reset(self, position_m: Sequence[float] | None = None) -> None:
        """Stop every axis with zero current, at the given positions (default the start
        position START_POSITION_M), m."""
        self.state[:] = 0.0
        self.state[:, X] = START_POSITION_M
        if position_m is not None:
            self.state[:, X] = self._per_axis(position_m, 0.0, 'position_m')
