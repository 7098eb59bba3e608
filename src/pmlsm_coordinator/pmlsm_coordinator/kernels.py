"""Per-sample numba kernels of the coordinator (SI units throughout).

The Mamdani schedule's inference (:mod:`.fuzzy`), the estimate guard and the cross-coupling
PID (:mod:`.coupling`), and :func:`coordinate`, which runs a whole sample of the ``acc`` /
``vgacc`` coordinator in one call: errors, estimate guard, schedule, coupling PID (numpy
costs about 1 us per call on 3-element arrays, and a sample needed some 25 calls). The
formulas are documented in those modules; :func:`coordinate` chains the same kernels the
classes run on their own, so both give the same bits.

All the kernels live in this one file on purpose: numba's on-disk cache (``cache=True``)
notices a change only in the file that defines the cached function, not in the files of
the kernels it calls.

Records. What a sample of the coordinator reads and updates comes in a named record
(:class:`CoordinatorKernel`) whose arrays are the owning objects' own. Python calls
:func:`coordinate` with the plain tuple of its fields, which it names again for
:func:`coordinate_records` (numba types a plain tuple in C, a NamedTuple field by field in
Python; see :mod:`pmlsm_axis.kernels`), which the engine's compiled loop calls with the
record itself.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np

#: Rows of :attr:`pmlsm_coordinator.coupling.Coordinator.axis_parameters`: nominal mass (kg)
#: and friction (N*s/m), the schedule's reference mass and friction, and the plausible
#: estimate ranges (kg, N*s/m).
AXIS_ROWS = ('nominal_mass', 'nominal_friction', 'mass_ref', 'friction_ref', 'mass_low', 'mass_high',
             'friction_low', 'friction_high')
NOMINAL_MASS, NOMINAL_FRICTION, MASS_REF, FRICTION_REF, MASS_LOW, MASS_HIGH, FRICTION_LOW, FRICTION_HIGH = range(8)
#: Entries of :attr:`pmlsm_coordinator.coupling.Coordinator.settings`: the schedule's
#: scaling (error scale m, mass and friction spans, the crisp output range, the gain
#: range) and the coupling PID (K_p, K_i 1/s, K_d s, bound on |c_i| m).
SETTINGS = ('error_scale', 'mass_span', 'friction_span', 'out_lo', 'out_hi', 'gain_min', 'gain_max', 'kp', 'ki',
            'kd', 'max_compensation')
ERROR_SCALE, MASS_SPAN, FRICTION_SPAN, OUT_LO, OUT_HI, GAIN_MIN, GAIN_MAX, KP, KI, KD, MAX_COMPENSATION = range(11)
#: The strategies' numbers in the kernels (the compiled loop's ``strategy``): below 2 the
#: plain references, from 2 on the cross-coupling.
PARALLEL, MASTER_SLAVE, ACC, VGACC = range(4)
STRATEGY_CODES = {'parallel': PARALLEL, 'master-slave': MASTER_SLAVE, 'acc': ACC, 'vgacc': VGACC}


class CoordinatorKernel(NamedTuple):
    """What :func:`coordinate` reads and writes of the coordinator
    (:meth:`pmlsm_coordinator.coupling.Coordinator.kernel_record`): the coordinator's own
    arrays, updated in place, and the outputs of the sample (or of the engine's compiled
    stretch)."""

    strategy: int                 # 0 parallel, 1 master-slave, 2 acc, 3 vgacc
    derivative_alpha: float       # the derivative low-pass's coefficient at the sample time
    started: bool                 # the coupling PID has history
    settings: np.ndarray          # kernels.SETTINGS
    axis_parameters: np.ndarray
    good_mass: np.ndarray         # last good estimates per axis
    good_friction: np.ndarray
    good: np.ndarray
    conclusion: np.ndarray        # the fuzzy schedule's tables
    output_sets: np.ndarray
    area_weights: np.ndarray
    moment_weights: np.ndarray
    integral: np.ndarray          # int E_i dt, m*s
    derivative: np.ndarray        # filtered dE_i/dt, m/s
    last_sync: np.ndarray         # E_i of the sample before
    errors: np.ndarray            # the stretch's outputs: e_i, E_i, gains, compensation
    synergistic: np.ndarray
    gains: np.ndarray
    compensation: np.ndarray


# -- fuzzy schedule (fuzzy.py) ----------------------------------------------------------------

@numba.njit(cache=True)
def mamdani_centroid(inputs: np.ndarray, conclusion: np.ndarray, output_sets: np.ndarray, area_w: np.ndarray,
                     moment_w: np.ndarray, out: np.ndarray) -> None:
    """Per row of ``inputs``: fire the rules (degree of each input's NB, Z0, PB), clip each
    output set at the max degree of the rules concluding it, aggregate by max, centroid.
    ``conclusion[input, input set]``: the output set concluded, or -1 for no rule."""
    n_points = output_sets.shape[1]
    levels = np.empty(3)
    for n in range(inputs.shape[0]):
        levels[:] = 0.0
        for k in range(3):
            x = min(max(inputs[n, k], -1.0), 1.0)
            degrees = (max(-x, 0.0), 1.0 - abs(x), max(x, 0.0))
            for j in range(3):
                o = conclusion[k, j]
                if o >= 0 and degrees[j] > levels[o]:         # o < 0: no rule for this input set
                    levels[o] = degrees[j]
        area = 0.0
        moment = 0.0
        for r in range(n_points):
            mu = 0.0
            for o in range(3):
                clipped = min(levels[o], output_sets[o, r])
                if clipped > mu:
                    mu = clipped
            area += mu * area_w[r]
            moment += mu * moment_w[r]
        out[n] = moment / area


@numba.njit(cache=True)
def normalise(error_m: np.ndarray, mass_kg: np.ndarray, friction_Nspm: np.ndarray, mass_ref: np.ndarray,
              friction_ref: np.ndarray, error_scale: float, mass_span: float, friction_span: float,
              out: np.ndarray) -> None:
    """The three normalised inputs of every axis (:mod:`.fuzzy`), each in [-1, 1]."""
    for i in range(error_m.shape[0]):
        out[i, 0] = 2.0 * min(abs(error_m[i]) / error_scale, 1.0) - 1.0
        out[i, 1] = min(max((mass_kg[i] - mass_ref[i]) / (mass_span * mass_ref[i]), -1.0), 1.0)
        out[i, 2] = min(max((friction_Nspm[i] - friction_ref[i]) / (friction_span * friction_ref[i]), -1.0), 1.0)


@numba.njit(cache=True)
def to_gain(v0: np.ndarray, out_lo: float, out_hi: float, gain_min: float, gain_max: float) -> None:
    """The crisp outputs, in place, mapped linearly from [out_lo, out_hi] onto the gains."""
    for i in range(v0.shape[0]):
        frac = min(max((v0[i] - out_lo) / (out_hi - out_lo), 0.0), 1.0)
        v0[i] = gain_min + frac * (gain_max - gain_min)


@numba.njit(cache=True)
def scheduled_gains(error_m: np.ndarray, mass_kg: np.ndarray, friction_Nspm: np.ndarray, mass_ref: np.ndarray,
                    friction_ref: np.ndarray, scaling: np.ndarray, conclusion: np.ndarray, output_sets: np.ndarray,
                    area_w: np.ndarray, moment_w: np.ndarray, out: np.ndarray) -> None:
    """normalise + infer (the schedule's tables: :func:`mamdani_centroid`) + the linear map
    onto [gain_min, gain_max], for every axis. ``scaling``: the schedule's entries of
    :data:`SETTINGS` (``error_scale`` to ``gain_max``, the first seven, at their indices)."""
    inputs = np.empty((error_m.shape[0], 3))
    normalise(error_m, mass_kg, friction_Nspm, mass_ref, friction_ref, scaling[ERROR_SCALE], scaling[MASS_SPAN],
              scaling[FRICTION_SPAN], inputs)
    mamdani_centroid(inputs, conclusion, output_sets, area_w, moment_w, out)
    to_gain(out, scaling[OUT_LO], scaling[OUT_HI], scaling[GAIN_MIN], scaling[GAIN_MAX])


# -- coupling (coupling.py) -------------------------------------------------------------------

@numba.njit(cache=True)
def cross_coupling(sync: np.ndarray, dt: float, settings: np.ndarray, alpha: float, integrate: bool,
                   gains: np.ndarray, integral: np.ndarray, derivative: np.ndarray, last_sync: np.ndarray,
                   out: np.ndarray) -> None:
    """c_i = g_i (P(E_i) - P(E_(i-1))), |c_i| <= limit; updates the PID states (int E_i dt,
    the filtered dE_i/dt, the last E_i) in place.

    P(E) = kp E + ki int(E) dt + kd dE/dt (derivative low-pass filtered with ``alpha``);
    kp, ki, kd and the limit (``max_compensation``) are entries of ``settings``
    (:data:`SETTINGS`).
    The integral only moves while ``integrate`` (the reference is not accelerating, see
    :mod:`.coupling`). Anti-windup: E_i stops integrating while a compensation it feeds (c_i
    or c_(i+1)) is at its bound.
    """
    kp, ki, kd, limit = settings[KP], settings[KI], settings[KD], settings[MAX_COMPENSATION]
    n = sync.shape[0]
    per_error = np.empty(n)
    for i in range(n):
        derivative[i] += alpha * ((sync[i] - last_sync[i]) / dt - derivative[i])
        last_sync[i] = sync[i]
        if integrate:
            integral[i] += dt * sync[i]
        per_error[i] = kp * sync[i] + ki * integral[i] + kd * derivative[i]
    at_bound = np.empty(n, dtype=np.bool_)
    for i in range(n):
        raw = gains[i] * (per_error[i] - per_error[i - 1])      # i - 1 = -1 wraps to the last axis
        at_bound[i] = abs(raw) > limit
        out[i] = min(max(raw, -limit), limit)
    for i in range(n):
        if integrate and (at_bound[i] or at_bound[(i + 1) % n]):
            integral[i] -= dt * sync[i]


@numba.njit(cache=True)
def accept_estimates(mass: np.ndarray, friction: np.ndarray, converged: np.ndarray, axis: np.ndarray,
                     good_m: np.ndarray, good_b: np.ndarray, good: np.ndarray, out_m: np.ndarray, out_b: np.ndarray,
                     use: np.ndarray) -> int:
    """:meth:`Coordinator.accept_estimates` per axis (NaN fails every bound; ``axis``: the
    ranges of :data:`AXIS_ROWS`); updates the last good values in place; returns how many
    converged estimates were refused."""
    refused = 0
    for i in range(mass.shape[0]):
        ok = (converged[i] and axis[MASS_LOW, i] <= mass[i] <= axis[MASS_HIGH, i]
              and axis[FRICTION_LOW, i] <= friction[i] <= axis[FRICTION_HIGH, i])
        if ok:
            good_m[i], good_b[i], good[i] = mass[i], friction[i], True
            out_m[i], out_b[i], use[i] = mass[i], friction[i], True
        else:
            out_m[i], out_b[i] = good_m[i], good_b[i]
            use[i] = converged[i] and good[i]
            if converged[i]:
                refused += 1
    return refused


@numba.njit(cache=True, inline='always')
def ring_errors(reference: float, position: np.ndarray, errors: np.ndarray, sync: np.ndarray) -> None:
    """e_i = r - y_i and E_i = e_i - e_(i+1) around the ring (Eq. 19), m, into ``errors``, ``sync``."""
    n = position.shape[0]
    for i in range(n):
        errors[i] = reference - position[i]
    for i in range(n - 1):
        sync[i] = errors[i] - errors[i + 1]
    sync[n - 1] = errors[n - 1] - errors[0]


@numba.njit(cache=True)
def coordinate(reference: float, target: float, integrate: bool, position: np.ndarray, dt: float, started: bool,
               estimates: bool, mass_kg: np.ndarray, friction_Nspm: np.ndarray, converged: np.ndarray,
               record: tuple[Any, ...]) -> int:
    """:func:`coordinate_records` called from Python: ``record`` the fields of a
    :class:`CoordinatorKernel` (module docstring, "Records")."""
    return coordinate_records(reference, target, integrate, position, dt, started, estimates, mass_kg, friction_Nspm,
                              converged, CoordinatorKernel(*record))


@numba.njit(cache=True)
def coordinate_records(reference: float, target: float, integrate: bool, position: np.ndarray, dt: float,
                       started: bool, estimates: bool, mass_kg: np.ndarray, friction_Nspm: np.ndarray,
                       converged: np.ndarray, c: CoordinatorKernel) -> int:
    """One sample of the ``acc`` or ``vgacc`` coordinator ``c`` (whose ``strategy`` says which;
    under ``acc`` every gain is 1).

    e_i = r - y_i and E_i = e_i - e_(i+1) around the ring into ``errors`` and ``synergistic``
    (m); the schedule's error input is the distance to the ``target`` (m), the position the
    axes are to come to rest at (where the step or move under way ends); the coupling
    integral moves only while ``integrate``; with ``estimates`` the identified M_i, B_i pass
    :func:`accept_estimates`, others (and all without ``estimates``) take the nominal values
    of ``axis_parameters`` (:data:`AXIS_ROWS`); the schedule's gains into ``gains``; the
    coupling PID (derivative filter coefficient ``derivative_alpha``) gives ``compensation``
    (m); ``settings``: :data:`SETTINGS`. Before the first sample (not ``started``) the last
    synergistic errors are this sample's. Returns how many converged estimates were refused."""
    axis, sync, gains = c.axis_parameters, c.synergistic, c.gains
    n = position.shape[0]
    ring_errors(reference, position, c.errors, sync)
    if not started:
        c.last_sync[:] = sync
    refused = 0
    if c.strategy == VGACC:
        mass = axis[NOMINAL_MASS].copy()
        friction = axis[NOMINAL_FRICTION].copy()
        if estimates:
            good_mass, good_friction, use = np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_)
            refused = accept_estimates(mass_kg, friction_Nspm, converged, axis, c.good_mass, c.good_friction, c.good,
                                       good_mass, good_friction, use)
            for i in range(n):
                if use[i]:
                    mass[i], friction[i] = good_mass[i], good_friction[i]
        distance = np.empty(n)
        for i in range(n):
            distance[i] = target - position[i]
        scheduled_gains(distance, mass, friction, axis[MASS_REF], axis[FRICTION_REF], c.settings, c.conclusion,
                        c.output_sets, c.area_weights, c.moment_weights, gains)
    else:
        gains[:] = 1.0
    cross_coupling(sync, dt, c.settings, c.derivative_alpha, integrate, gains, c.integral, c.derivative, c.last_sync,
                   c.compensation)
    return refused


@numba.njit(cache=True)
def compensate_plain(master_slave: bool, reference: float, position: np.ndarray, errors: np.ndarray,
                     sync: np.ndarray, compensation: np.ndarray) -> None:
    """One sample of the ``parallel`` (c_i = 0) or ``master-slave`` (c_1 = 0, c_i = -e_1)
    coordinator: e_i = r - y_i (m), E_i = e_i - e_(i+1) around the ring (m), c_i (m)."""
    n = position.shape[0]
    ring_errors(reference, position, errors, sync)
    for i in range(n):
        compensation[i] = -errors[0] if master_slave and i > 0 else 0.0

