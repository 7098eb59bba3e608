"""The identifier's kernels (numba), in one file: numba's on-disk cache checks only the file
that defines a kernel, so kernels that call each other live together (a change in a callee
in another file would leave its caller's cached code stale).

* the exact zero-order-hold map (:mod:`.zoh` has the maths and the array wrappers):
  :func:`arx_rows`, :func:`physical_rows`;
* recursive least squares, Eq. 14 (:mod:`.rls`): :func:`rls_step`;
* one sample of the identifier (:mod:`.identifier`): :func:`take_sample`, which runs
  :func:`sample_step` (every sample) and :func:`learn` (the samples that inform some axis),
  on the named records :class:`IdentifierConstants` and :class:`IdentifierState`.

Records. The records' arrays are the identifier's own. Python hands :func:`take_sample`
each record as the plain tuple of its fields, which the kernel names again on entry
(numba types a plain tuple in C, a NamedTuple field by field in Python; see
:mod:`pmlsm_axis.kernels`); kernels called from kernels take the records.
"""
from __future__ import annotations

import cmath
import math
from typing import Any, NamedTuple

import numba
import numpy as np

__all__ = ['FROZEN_MOVING', 'LEARNING', 'NOT_FINITE', 'IdentifierBlocks', 'IdentifierConstants', 'IdentifierState',
           'arx_of', 'arx_rows', 'learn', 'physical_rows', 'restart_covariance', 'rls_step', 'sample_step', 'state_of',
           'take_sample', 'take_sample_records']

# -- the zero-order-hold map ---------------------------------------------------------------------

_DEGENERATE = 1e-7  # |s1 - s2| * T below which the divided differences use the limit form

# Scalar kernels, one mover at a time (numba, complex arithmetic). The identifier maps its
# coefficients back to M, B, K on every learning sample; written with numpy arrays this cost
# 150-380 us a call (3 axes, 2026-12-24), most of a real-time sample. error_model='numpy': a
# division by zero gives inf or NaN, as numpy's did, instead of raising.


@numba.njit(cache=True, error_model='numpy')
def _expm1(z: complex) -> complex:
    """exp(z) - 1 without cancellation for small z (numpy's complex expm1 formula)."""
    a = math.sin(z.imag / 2.0)
    return complex(math.expm1(z.real) * math.cos(z.imag) - 2.0 * a * a, math.exp(z.real) * math.sin(z.imag))


@numba.njit(cache=True, error_model='numpy')
def _g(s: complex, ts: float) -> complex:
    """(e^(s ts) - 1) / s, and its limit ts + s ts^2 / 2 where |s ts| < 1e-12."""
    if abs(s * ts) < 1e-12:
        return ts + 0.5 * s * ts * ts
    return _expm1(s * ts) / s


@numba.njit(cache=True, error_model='numpy')
def _dg(s: complex, ts: float) -> complex:
    """d/ds of :func:`_g` (its series where |s ts| < 1e-5)."""
    if abs(s * ts) < 1e-5:
        return ts * ts / 2.0 + s * ts ** 3 / 3.0
    return (ts * cmath.exp(s * ts) * s - _expm1(s * ts)) / (s * s)


@numba.njit(cache=True, error_model='numpy')
def _unit_mass_zoh(rate_b: float, rate_k: float, ts: float) -> tuple[float, float, float, float]:
    """(a1, a2, b0*M, b1*M) of 1/(s^2 + rate_b s + rate_k) sampled with period ts (see the
    module docstring: f(A) = c0 I + c1 A by divided differences over the roots s1, s2)."""
    b = complex(rate_b, 0.0)
    root = cmath.sqrt(b * b - 4.0 * complex(rate_k, 0.0))
    s1, s2 = (-b + root) / 2.0, (-b - root) / 2.0
    diff = s1 - s2
    e1, e2 = cmath.exp(s1 * ts), cmath.exp(s2 * ts)
    g1, g2 = _g(s1, ts), _g(s2, ts)
    if abs(diff) < _DEGENERATE:
        mid = 0.5 * (s1 + s2)
        c1 = ts * cmath.exp(mid * ts)
        c0 = e1 - s1 * c1
        d1 = _dg(mid, ts)
        d0 = g1 - s1 * d1
    else:
        c1 = (e1 - e2) / diff
        c0 = (s1 * e2 - s2 * e1) / diff
        d1 = (g1 - g2) / diff
        d0 = (s1 * g2 - s2 * g1) / diff
    a1 = -(2.0 * c0 - b * c1)
    a2 = cmath.exp(-b * ts)
    return a1.real, a2.real, d1.real, (c1 * d0 - c0 * d1).real


@numba.njit(cache=True, error_model='numpy')
def arx_rows(mass: np.ndarray, friction: np.ndarray, stiffness: np.ndarray, ts: float, out: np.ndarray) -> None:
    for i in range(mass.size):
        a1, a2, b0m, b1m = _unit_mass_zoh(friction[i] / mass[i], stiffness[i] / mass[i], ts)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = a1, a2, b0m / mass[i], b1m / mass[i]


@numba.njit(cache=True, error_model='numpy')
def physical_rows(theta: np.ndarray, ts: float, on_circle: float, mass: np.ndarray, friction: np.ndarray,
                  stiffness: np.ndarray, valid: np.ndarray) -> None:
    """:func:`physical_from_arx` of the rows of ``theta`` (N, 4) into ``mass``, ``friction``,
    ``stiffness`` and ``valid``, in place; ``on_circle`` = exp(max_unstable_rate_per_s ts)."""
    nan = math.nan
    for i in range(theta.shape[0]):
        a1, a2, b0, b1 = theta[i, 0], theta[i, 1], theta[i, 2], theta[i, 3]
        root = cmath.sqrt(complex(a1 * a1 - 4.0 * a2, 0.0))
        p1, p2 = (-a1 + root) / 2.0, (-a1 - root) / 2.0
        real_negative = (abs(p1.imag) < 1e-15 and p1.real <= 0.0) or (abs(p2.imag) < 1e-15 and p2.real <= 0.0)
        ok = not real_negative and b0 + b1 > 0.0 and abs(p1) <= on_circle and abs(p2) <= on_circle
        m = rate_b = rate_k = nan
        if ok:
            s1, s2 = cmath.log(p1) / ts, cmath.log(p2) / ts
            rate_b, rate_k = -(s1 + s2).real, (s1 * s2).real
            _, _, b0m, b1m = _unit_mass_zoh(rate_b, rate_k, ts)
            m = (b0m + b1m) / (b0 + b1)
            ok = math.isfinite(m) and m > 0.0 and rate_b > 0.0
        valid[i] = ok
        mass[i] = m if ok else nan
        friction[i] = rate_b * m if ok else nan
        stiffness[i] = rate_k * m if ok else nan


# -- recursive least squares -------------------------------------------------------------------

@numba.njit(cache=True)
def rls_step(phi: np.ndarray, y: np.ndarray, rows: np.ndarray, lam: float, max_trace: float, theta: np.ndarray,
             covariance: np.ndarray, error: np.ndarray) -> None:
    """Eq. 14 in place for the problems in ``rows``; a-priori errors of all problems."""
    n, m = phi.shape
    p_phi = np.empty(m)
    for k in range(n):
        pred = 0.0
        for i in range(m):
            pred += phi[k, i] * theta[k, i]
        error[k] = y[k] - pred
        if not rows[k]:
            continue
        denom = lam
        for i in range(m):
            acc = 0.0
            for j in range(m):
                acc += covariance[k, i, j] * phi[k, j]
            p_phi[i] = acc
            denom += phi[k, i] * acc
        for i in range(m):
            theta[k, i] += p_phi[i] / denom * error[k]
        trace = 0.0
        for i in range(m):
            for j in range(i, m):
                # P - K phi^T P with K = P phi / denom, symmetrised, divided by lambda
                value = (covariance[k, i, j] - p_phi[i] * p_phi[j] / denom) / lam
                covariance[k, i, j] = value
                covariance[k, j, i] = value
            trace += covariance[k, i, i]
        if trace > max_trace:
            scale = max_trace / trace
            for i in range(m):
                for j in range(m):
                    covariance[k, i, j] *= scale


# -- one sample of the identifier ---------------------------------------------------------------

class IdentifierConstants(NamedTuple):
    """The identifier's settings as its kernels read them, made once from
    :class:`IdentifierConfig` (:attr:`MoverIdentifier.constants`)."""

    position_scale_m: float       # Y, m
    force_scale_N: float          # F, N
    min_step_m: float             # smallest |y_(k-1) - y_(k-2)| of a used sample, m
    max_force_step_N: float       # largest thrust step in a used sample's regressor, N
    forgetting: float             # RLS lambda
    max_covariance_trace: float   # bound on trace(P)
    initial_covariance: float     # r in P = r I (a re-arm restarts P there)
    sample_time_s: float          # T, s
    on_circle: float              # exp(max_unstable_rate_per_s T): the largest |pole| taken as the integrator
    to_arx: float                 # Y / F: scaled b0, b1 -> b0, b1
    mass_low_kg: float            # mass_bounds_kg
    mass_high_kg: float
    friction_low_Nspm: float      # friction_bounds_Nspm
    friction_high_Nspm: float
    termination_tolerance: float  # xi of Eq. 16 for M
    friction_termination_tolerance: float   # xi for B
    termination_samples: int      # calm updates in a row that freeze an axis
    rearm_error_m: float          # a-priori error that re-arms a frozen axis, m
    rearm_samples: int            # moving samples in a row above it before re-arming


#: Rows of :attr:`IdentifierBlocks.vectors` (per axis, float): F_(k-2), F_(k-3) (N), the
#: sample's target, M (kg), B (N*s/m), K (N/m) published, the a-priori error, M and B before
#: the learning sample.
(VEC_FORCE_PREV, VEC_FORCE_PREV2, VEC_TARGET, VEC_MASS, VEC_FRICTION, VEC_STIFFNESS, VEC_ERROR, VEC_MASS_BEFORE,
 VEC_FRICTION_BEFORE) = range(9)
#: Rows of :attr:`IdentifierBlocks.flags` (per axis, bool).
(FLAG_HAS_ESTIMATE, FLAG_CONVERGED, FLAG_MOVING, FLAG_LEARNING, FLAG_FROZEN_MOVING, FLAG_REARM, FLAG_VALID,
 FLAG_PHYSICAL) = range(8)
#: Rows of :attr:`IdentifierBlocks.counts` (per axis, int64).
COUNT_UPDATES, COUNT_REARMS, COUNT_QUIET, COUNT_SURPRISE = range(4)


class IdentifierBlocks(NamedTuple):
    """The identifier's arrays as they are stored: the per-axis vectors of one kind as the
    rows of one matrix, so that a call from Python hands numba 10 arrays, not 28 (about
    2.5 us a sample less, 2026-12-24). :func:`state_of` names their rows."""

    samples: np.ndarray           # [samples taken since the history (re)started] (int64)
    history: np.ndarray           # y_(k-1), y_(k-2), m, (2, N)
    theta: np.ndarray             # RLS estimates, scaled coordinates, (N, 4)
    covariance: np.ndarray        # RLS P, (N, 4, 4)
    phi: np.ndarray               # the sample's regression rows, (N, 4)
    arx: np.ndarray               # (a1, a2, b0, b1) of the last sample some axis learned from, (N, 4)
    mapped: np.ndarray            # M, B, K the coefficients map to (NaN where not physical), (3, N)
    vectors: np.ndarray           # VEC_* x N, float
    flags: np.ndarray             # FLAG_* x N, bool
    counts: np.ndarray            # COUNT_* x N, int64


class IdentifierState(NamedTuple):
    """Every array a sample of the identifier reads or updates in place, in one record the
    identifier owns and hands to its kernels (:attr:`MoverIdentifier.state`): the engine's
    compiled loop runs the same kernels on the same arrays. They are the identifier's own
    arrays (no copies): its public attributes (``mass_kg``, ``converged``, ...) and the RLS
    object's ``theta`` and ``covariance`` are these."""

    samples: np.ndarray           # [samples taken since the history (re)started] (int64)
    history: np.ndarray           # y_(k-1), y_(k-2), m, shape (2, N)
    force_prev: np.ndarray        # F_(k-2), N
    force_prev2: np.ndarray       # F_(k-3), N
    theta: np.ndarray             # RLS estimates, scaled coordinates, (N, 4)
    covariance: np.ndarray        # RLS P, (N, 4, 4)
    mass_kg: np.ndarray           # the published estimates
    friction_Nspm: np.ndarray
    stiffness_Npm: np.ndarray
    has_estimate: np.ndarray      # (bool)
    converged: np.ndarray         # frozen by Eq. 16 (bool)
    updates: np.ndarray           # RLS updates per axis
    rearms: np.ndarray            # re-arms per axis
    quiet: np.ndarray             # consecutive calm updates
    surprise: np.ndarray          # consecutive large errors while frozen
    phi: np.ndarray               # the sample's regression rows, (N, 4)
    target: np.ndarray            # its targets
    moving: np.ndarray            # axes with information (bool)
    learning: np.ndarray          # moving and not converged (bool): the axes updated
    frozen_moving: np.ndarray     # moving and converged (bool): the axes watched
    rearm: np.ndarray             # re-armed at this sample (bool)
    error: np.ndarray             # a-priori errors: scaled from rls_step, in m once learn has run
    arx: np.ndarray               # (a1, a2, b0, b1) of the last sample some axis learned from, (N, 4)
    mass_before: np.ndarray       # M, B before the learning sample
    friction_before: np.ndarray
    mapped: np.ndarray            # M, B, K the coefficients map to (NaN where not physical), (3, N)
    valid: np.ndarray             # the map's validity (bool)
    physical: np.ndarray          # updated and mapped to a plausible mover (bool)


@numba.njit(cache=True)
def state_of(samples: np.ndarray, history: np.ndarray, theta: np.ndarray, covariance: np.ndarray, phi: np.ndarray,
             arx: np.ndarray, mapped: np.ndarray, vectors: np.ndarray, flags: np.ndarray,
             counts: np.ndarray) -> IdentifierState:
    """The :class:`IdentifierState` of the fields of an :class:`IdentifierBlocks`: its matrices'
    rows by name (views: what a kernel writes is the blocks')."""
    return IdentifierState(
        samples, history, vectors[VEC_FORCE_PREV], vectors[VEC_FORCE_PREV2], theta, covariance, vectors[VEC_MASS],
        vectors[VEC_FRICTION], vectors[VEC_STIFFNESS], flags[FLAG_HAS_ESTIMATE], flags[FLAG_CONVERGED],
        counts[COUNT_UPDATES], counts[COUNT_REARMS], counts[COUNT_QUIET], counts[COUNT_SURPRISE], phi,
        vectors[VEC_TARGET], flags[FLAG_MOVING], flags[FLAG_LEARNING], flags[FLAG_FROZEN_MOVING], flags[FLAG_REARM],
        vectors[VEC_ERROR], arx, vectors[VEC_MASS_BEFORE], vectors[VEC_FRICTION_BEFORE], mapped, flags[FLAG_VALID],
        flags[FLAG_PHYSICAL])


@numba.njit(cache=True, inline='always')
def _informative(i: int, y1: np.ndarray, y2: np.ndarray, force: np.ndarray, f1: np.ndarray, f2: np.ndarray,
                 min_step: float, max_force_step: float) -> bool:
    """Whether axis ``i``'s regression row carries information: it moved by >= min_step (m)
    between y_(k-2) and y_(k-1), and no thrust step in F_(k-3..k-1) exceeds max_force_step (N)."""
    return (abs(y1[i] - y2[i]) >= min_step and abs(force[i] - f1[i]) <= max_force_step
            and abs(f1[i] - f2[i]) <= max_force_step)


@numba.njit(cache=True)
def _regression_row(y: np.ndarray, force: np.ndarray, c: IdentifierConstants, s: IdentifierState) -> None:
    """The scaled increment-form regression of every axis (module docstring) into ``s.phi``
    and ``s.target``, and which axes carry information (``s.moving``): moving by >=
    ``c.min_step_m`` with no command step > ``c.max_force_step_N``. ``force`` is F_(k-1),
    ``s.force_prev`` F_(k-2), ``s.force_prev2`` F_(k-3)."""
    y1, y2, f1, f2 = s.history[0], s.history[1], s.force_prev, s.force_prev2
    ys, fs, phi = c.position_scale_m, c.force_scale_N, s.phi
    for i in range(y.shape[0]):
        phi[i, 0] = -y1[i] / ys
        phi[i, 1] = (y1[i] - y2[i]) / ys
        phi[i, 2] = force[i] / fs
        phi[i, 3] = f1[i] / fs
        s.target[i] = (y[i] - y1[i]) / ys
        s.moving[i] = _informative(i, y1, y2, force, f1, f2, c.min_step_m, c.max_force_step_N)


NOT_FINITE = -1     # _take_sample: an input is NaN or infinite (nothing was updated)
LEARNING = 1        # _take_sample: some axis takes this sample into its estimate
FROZEN_MOVING = 2   # _take_sample: some converged axis moves (its prediction is watched)


@numba.njit(cache=True)
def sample_step(y: np.ndarray, force: np.ndarray, c: IdentifierConstants, s: IdentifierState) -> int:
    """The per-sample part of :meth:`MoverIdentifier.update` that every sample runs: check
    y_k (m) and F_(k-1) (N) are finite; once two earlier samples exist, the regression row
    and the masks of the axes that learn from it (``s.learning``: moving, not converged) and
    of the converged axes that move (``s.frozen_moving``); then shift the history
    (``s.history`` = [y_(k-1), y_(k-2)], ``s.force_prev`` = F_(k-2), ``s.force_prev2`` =
    F_(k-3)) by one sample. Returns :data:`NOT_FINITE` (nothing updated) or the OR of
    :data:`LEARNING`, :data:`FROZEN_MOVING`."""
    n = y.shape[0]
    for i in range(n):
        if not (math.isfinite(y[i]) and math.isfinite(force[i])):
            return NOT_FINITE
    flags = 0
    learning, frozen_moving, moving, converged = s.learning, s.frozen_moving, s.moving, s.converged
    if s.samples[0] >= 2:
        _regression_row(y, force, c, s)
        for i in range(n):
            learning[i] = moving[i] and not converged[i]
            frozen_moving[i] = moving[i] and converged[i]
            flags |= (LEARNING if learning[i] else 0) | (FROZEN_MOVING if frozen_moving[i] else 0)
    else:
        learning[:] = False
        frozen_moving[:] = False
    history, f1, f2 = s.history, s.force_prev, s.force_prev2
    for i in range(n):
        history[1, i] = history[0, i]
        history[0, i] = y[i]
        f2[i] = f1[i]
        f1[i] = force[i]
    return flags


@numba.njit(cache=True)
def _take_physical(c: IdentifierConstants, s: IdentifierState) -> None:
    """``s.physical``: the ``s.learning`` axes whose coefficients map (``s.mapped``,
    ``s.valid``) to a plausible mover (M kg and B N*s/m within ``c``'s bounds; NaN is not
    plausible); they take these physical values in place."""
    mass, friction, stiffness = s.mapped[0], s.mapped[1], s.mapped[2]
    rows, valid, ok = s.learning, s.valid, s.physical
    for i in range(rows.shape[0]):
        ok[i] = (rows[i] and valid[i] and mass[i] >= c.mass_low_kg and mass[i] <= c.mass_high_kg
                 and friction[i] >= c.friction_low_Nspm and friction[i] <= c.friction_high_Nspm)
        if ok[i]:
            s.mass_kg[i], s.friction_Nspm[i], s.stiffness_Npm[i] = mass[i], friction[i], stiffness[i]
            s.has_estimate[i] = True


@numba.njit(cache=True)
def _terminate_step(mass_before: np.ndarray, friction_before: np.ndarray, mass: np.ndarray,
                    friction: np.ndarray, learning: np.ndarray, physical: np.ndarray, mass_tolerance: float,
                    friction_tolerance: float, termination_samples: int, updates: np.ndarray, quiet: np.ndarray,
                    converged: np.ndarray) -> None:
    """Eq. 16 per axis, in place: an axis that learned this sample (``learning``) and whose
    M and B changed by less than ``mass_tolerance`` and ``friction_tolerance`` relative to
    their values before it, with a ``physical`` mapping, counts a calm update;
    ``termination_samples`` calm updates in a row freeze it (``converged``)."""
    for i in range(mass.shape[0]):
        if not learning[i]:
            continue
        calm = abs(mass[i] - mass_before[i]) < mass_tolerance * abs(mass_before[i])
        calm = calm and abs(friction[i] - friction_before[i]) < friction_tolerance * abs(friction_before[i])
        updates[i] += 1
        quiet[i] = quiet[i] + 1 if (calm and physical[i]) else 0
        if physical[i] and quiet[i] >= termination_samples:
            converged[i] = True


@numba.njit(cache=True)
def _watch_step(error_m: np.ndarray, frozen_moving: np.ndarray, rearm_error: float, rearm_samples: int,
                surprise: np.ndarray, quiet: np.ndarray, converged: np.ndarray, rearms: np.ndarray,
                rearm: np.ndarray) -> bool:
    """The re-arm watch per axis, in place: a converged axis that moves (``frozen_moving``)
    with an a-priori prediction error above ``rearm_error`` (m) for ``rearm_samples``
    samples in a row is un-frozen and marked in ``rearm`` (its covariance is the caller's to
    restart). Returns whether some axis re-armed."""
    any_rearm = False
    for i in range(error_m.shape[0]):
        rearm[i] = False
        if frozen_moving[i]:
            surprise[i] = surprise[i] + 1 if abs(error_m[i]) > rearm_error else 0
            if surprise[i] >= rearm_samples:
                rearm[i] = True
                any_rearm = True
                converged[i] = False
                rearms[i] += 1
                quiet[i] = 0
                surprise[i] = 0
    return any_rearm


@numba.njit(cache=True)
def arx_of(theta: np.ndarray, to_arx: float, out: np.ndarray) -> None:
    """(a1, a2, b0, b1) per axis into ``out`` from the RLS estimates ``theta`` in the scaled
    coordinates (:mod:`.identifier`'s docstring; ``to_arx`` = Y / F)."""
    for i in range(theta.shape[0]):
        out[i, 1] = theta[i, 1]
        out[i, 0] = theta[i, 0] - 1.0 - theta[i, 1]
        out[i, 2] = theta[i, 2] * to_arx
        out[i, 3] = theta[i, 3] * to_arx


@numba.njit(cache=True)
def learn(flags: int, c: IdentifierConstants, s: IdentifierState) -> None:
    """The part of a sample that only learning samples run, after :func:`sample_step`
    answered ``flags`` (> 0): the RLS update of the ``learning`` axes (Eq. 14), the map of
    their coefficients to a plausible mover if some axis learned, Eq. 16, and the re-arm
    watch of the frozen axes that move (a re-armed axis restarts at P = r I)."""
    n = s.mass_kg.shape[0]
    for i in range(n):
        s.mass_before[i] = s.mass_kg[i]
        s.friction_before[i] = s.friction_Nspm[i]
    rls_step(s.phi, s.target, s.learning, c.forgetting, c.max_covariance_trace, s.theta, s.covariance, s.error)
    if flags & LEARNING:
        arx_of(s.theta, c.to_arx, s.arx)
        physical_rows(s.arx, c.sample_time_s, c.on_circle, s.mapped[0], s.mapped[1], s.mapped[2], s.valid)
        _take_physical(c, s)       # physical: learning, and mapped to a plausible mover
    else:
        for i in range(n):
            s.physical[i] = s.learning[i]
    _terminate_step(s.mass_before, s.friction_before, s.mass_kg, s.friction_Nspm, s.learning, s.physical,
                    c.termination_tolerance, c.friction_termination_tolerance, c.termination_samples, s.updates,
                    s.quiet, s.converged)
    for i in range(n):
        s.error[i] *= c.position_scale_m
    if _watch_step(s.error, s.frozen_moving, c.rearm_error_m, c.rearm_samples, s.surprise, s.quiet, s.converged,
                   s.rearms, s.rearm):
        restart_covariance(s.covariance, s.rearm, c.initial_covariance)


@numba.njit(cache=True)
def restart_covariance(covariance: np.ndarray, rows: np.ndarray, r: float) -> None:
    """P = r I for the problems in ``rows`` (bool), in place."""
    m = covariance.shape[1]
    for i in range(covariance.shape[0]):
        if rows[i]:
            for a in range(m):
                for b in range(m):
                    covariance[i, a, b] = r if a == b else 0.0


@numba.njit(cache=True)
def take_sample(y: np.ndarray, force: np.ndarray, constants: tuple[Any, ...], blocks: tuple[Any, ...]) -> int:
    """:func:`take_sample_records` called from Python: ``constants`` and ``blocks`` the fields
    of the :class:`IdentifierConstants` and :class:`IdentifierBlocks` (module docstring,
    "Records")."""
    return take_sample_records(y, force, IdentifierConstants(*constants), state_of(*blocks))


@numba.njit(cache=True)
def take_sample_records(y: np.ndarray, force: np.ndarray, c: IdentifierConstants, s: IdentifierState) -> int:
    """One sample of :meth:`MoverIdentifier.update` in one kernel: y_k (m) and F_(k-1) (N)
    taken, learned from where they inform. Returns the flags of :func:`sample_step`
    (:data:`NOT_FINITE`: nothing was taken)."""
    flags = sample_step(y, force, c, s)
    if flags == NOT_FINITE:
        return flags
    s.samples[0] += 1
    if flags:
        learn(flags, c, s)
    return flags
