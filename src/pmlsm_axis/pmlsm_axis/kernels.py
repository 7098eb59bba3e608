"""Per-sample numba kernels of the position loop (SI units throughout).

One implementation of each step, per axis: the encoder velocity filter, the extended state
observer, the soft limits'
clamp and braking envelope, the sliding-mode and PID laws and the following-error window.
Each class (:mod:`.estimation`, :mod:`.limits`, :mod:`.smc`, :mod:`.pid`, :mod:`.monitor`)
runs its own array kernel built from its per-axis step; :class:`~.axis.AxisController`
runs :func:`axis_sample`, which chains the same per-axis steps for a
whole sample in one call (numpy costs about 1 us per call on 3-element arrays, and the
loop needed some 30 of them per sample). The formulas are documented in each class's
module; the per-axis steps here do the same floating-point operations in the same order,
so the fused sample is bit for bit the chain of the classes' own updates.

Parameters. Each class keeps its constant per-axis parameters as the rows of one matrix
(``parameters``, shape (rows, N); its named attributes are views of the rows), indexed
here by the row constants below: a numba call costs about 70 ns per array argument, so
one matrix instead of ten arrays matters at 1 kHz.

All the kernels live in this one file on purpose: numba's on-disk cache (``cache=True``)
notices a change only in the file that defines the cached function, not in the files of
the kernels it calls. The per-axis steps are inlined into their callers
(``inline='always'``; numba cannot inline a call with more than about 25 arguments).

Vectors that may be given as one value for every axis (a reference, a feed-forward) are
1-D arrays of either 1 or N entries, read with :func:`at`.
"""
from __future__ import annotations

import math

import numba
import numpy as np

#: Rows of :attr:`pmlsm_axis.limits.SoftLimits.parameters`: soft limits (m), braking
#: deceleration (m/s^2), nominal mass (kg) and friction (N*s/m), lag (s), envelope gain
#: and position gain (1/s).
LIMIT_ROWS = ('min_m', 'max_m', 'decel', 'mass', 'friction', 'lag_s', 'gain', 'position_gain')
LIM_MIN, LIM_MAX, LIM_DECEL, LIM_MASS, LIM_FRICTION, LIM_LAG, LIM_GAIN, LIM_POSITION_GAIN = range(8)
#: Rows of :attr:`pmlsm_axis.smc.SlidingModeController.parameters` (units: see SmcGains).
SMC_ROWS = ('mass', 'friction', 'force_limit', 'omega', 'zeta', 'lam', 'eta', 'eps', 'k_sw', 'sigma')
SMC_MASS, SMC_FRICTION, SMC_LIMIT, SMC_OMEGA, SMC_ZETA, SMC_LAMBDA, SMC_ETA, SMC_EPS, SMC_K, SMC_SIGMA = range(10)
#: Rows of :attr:`pmlsm_axis.pid.PidController.parameters`: K_p (N/m), K_i (N/(m*s)),
#: K_d (N*s/m), thrust limit (N).
PID_ROWS = ('kp', 'ki', 'kd', 'force_limit')
PID_KP, PID_KI, PID_KD, PID_LIMIT = range(4)
#: Rows of :attr:`pmlsm_axis.monitor.FollowingErrorMonitor.parameters`: window (m),
#: time-out, settling time and move time-out (s).
MONITOR_ROWS = ('window', 'timeout', 'settle', 'move_timeout')
MON_WINDOW, MON_TIMEOUT, MON_SETTLE, MON_MOVE_TIMEOUT = range(4)

#: :func:`axis_sample` results: < 0 nothing was updated; >= 0 the
#: OR of the flags below.
NOT_FINITE = -1         # an input is NaN or infinite
BAD_DT = -2             # the sample time is not a finite time > 0
CLAMPED = 1             # some target was clamped to the soft limits
CAPPED = 2              # the braking envelope capped some thrust command
NEW_FAULT = 4           # some axis's following-error fault latched


@numba.njit(cache=True, inline='always')
def at(values: np.ndarray, i: int) -> float:
    """Entry ``i`` of a per-axis vector, or its only entry if it has one (broadcast)."""
    return values[i] if values.shape[0] > 1 else values[0]


@numba.njit(cache=True, inline='always')
def all_finite(values: np.ndarray) -> bool:
    """No NaN and no infinity in ``values``."""
    for i in range(values.shape[0]):
        if not math.isfinite(values[i]):
            return False
    return True


# -- encoder velocity (estimation.py) -------------------------------------------------------

@numba.njit(cache=True, inline='always')
def velocity_axis(i: int, position: float, dt: float, alpha: float, velocity: np.ndarray,
                  last: np.ndarray) -> float:
    """Backward difference (m/s) through the first-order low-pass of coefficient ``alpha``;
    updates ``velocity[i]`` and ``last[i]`` (m) in place and returns the new velocity."""
    raw = (position - last[i]) / dt
    velocity[i] += alpha * (raw - velocity[i])
    last[i] = position
    return velocity[i]


@numba.njit(cache=True)
def velocity_step(position: np.ndarray, dt: float, alpha: float, started: bool, velocity: np.ndarray,
                  last: np.ndarray) -> None:
    """:func:`velocity_axis` for every axis; without history (not ``started``) the last
    position is this one (zero raw velocity)."""
    for i in range(velocity.shape[0]):
        y = at(position, i)
        if not started:
            last[i] = y
        velocity_axis(i, y, dt, alpha, velocity, last)


# -- extended state observer (observer.py) ---------------------------------------------------

@numba.njit(cache=True, inline='always')
def observer_axis(i: int, position: float, force: float, phi: np.ndarray, gamma: np.ndarray, gain: np.ndarray,
                  state: np.ndarray, predicted: np.ndarray) -> float:
    """Predict axis ``i``'s state [x, v, F_L] over one sample under the held thrust ``force``
    (N) with (``phi``, ``gamma``) and correct it with the encoder ``position`` (m) through
    ``gain``; updates ``state[i]`` in place (``predicted``: scratch) and returns v (m/s)."""
    n_states = state.shape[1]
    for a in range(n_states):
        acc = gamma[i, a] * force
        for b in range(n_states):
            acc += phi[i, a, b] * state[i, b]
        predicted[a] = acc
    innovation = position - predicted[0]
    for a in range(n_states):
        state[i, a] = predicted[a] + gain[i, a] * innovation
    return state[i, 1]


@numba.njit(cache=True)
def observe_step(phi: np.ndarray, gamma: np.ndarray, gain: np.ndarray, state: np.ndarray, position: np.ndarray,
                 force: np.ndarray, predicted: np.ndarray) -> None:
    """:func:`observer_axis` for every axis."""
    for i in range(state.shape[0]):
        observer_axis(i, at(position, i), at(force, i), phi, gamma, gain, state, predicted)


@numba.njit(cache=True, inline='always')
def estimate_axis(i: int, y: float, dt: float, held: float, use_observer: bool, observer_started: bool,
                  alpha: float, velocity_started: bool, velocity: np.ndarray, last: np.ndarray, phi: np.ndarray,
                  gamma: np.ndarray, gain: np.ndarray, state: np.ndarray, predicted: np.ndarray, ff_alpha: float,
                  feedforward: np.ndarray) -> float:
    """Axis ``i``'s velocity (m/s) from encoder sample ``y`` (m): the observer's, fed with the
    thrust ``held`` (N) since the last sample (its load estimate low-passed into
    ``feedforward[i]`` with coefficient ``ff_alpha``), or the filtered backward difference.
    Without history the observer starts at ``y`` at rest with no load."""
    if use_observer:
        if not observer_started:
            state[i, 0] = y
            for a in range(1, state.shape[1]):
                state[i, a] = 0.0
        else:
            observer_axis(i, y, held, phi, gamma, gain, state, predicted)
        feedforward[i] += ff_alpha * (state[i, 2] - feedforward[i])
        return state[i, 1]
    if not velocity_started:
        last[i] = y
    return velocity_axis(i, y, dt, alpha, velocity, last)


# -- soft limits (limits.py) ----------------------------------------------------------------

@numba.njit(cache=True, inline='always')
def clamp_axis(i: int, target: float, limits: np.ndarray, clamped: np.ndarray) -> float:
    """The target clamped into [min_m, max_m] (m); ``clamped[i]`` says whether it moved."""
    value = min(max(target, limits[LIM_MIN, i]), limits[LIM_MAX, i])
    clamped[i] = value != target
    return value if clamped[i] else target


@numba.njit(cache=True)
def clamp_in_place(target: np.ndarray, limits: np.ndarray, clamped: np.ndarray) -> bool:
    """:func:`clamp_axis` on every entry of ``target`` in place; True if some axis was clamped."""
    any_clamped = False
    for i in range(target.shape[0]):
        target[i] = clamp_axis(i, target[i], limits, clamped)
        any_clamped |= clamped[i]
    return any_clamped


@numba.njit(cache=True, inline='always')
def allowed(distance: float, decel: float, gain: float) -> float:
    """Signed speed (m/s) at which an axis ``distance`` m from a limit can still stop at it
    with deceleration ``decel`` (m/s^2); linear of slope ``gain`` (1/s) next to the limit."""
    x = abs(distance)
    x_lin = decel / (gain * gain)
    speed = gain * x if x <= x_lin else math.sqrt(2.0 * decel * (x - 0.5 * x_lin))
    return math.copysign(speed, distance) if distance != 0.0 else 0.0


@numba.njit(cache=True, inline='always')
def brake_axis(i: int, position: float, v: float, force: float, limits: np.ndarray) -> tuple[float, bool]:
    """(thrust N within the braking envelope's bounds, whether it was capped) for axis ``i``
    at ``position`` (m) and velocity ``v`` (m/s)."""
    lag, decel, gain = limits[LIM_LAG, i], limits[LIM_DECEL, i], limits[LIM_POSITION_GAIN, i]
    d_up = limits[LIM_MAX, i] - position - max(v, 0.0) * lag
    d_down = position - limits[LIM_MIN, i] - max(-v, 0.0) * lag
    v_up = allowed(d_up, decel, gain)
    v_down = -allowed(d_down, decel, gain)
    friction, mass, envelope = limits[LIM_FRICTION, i], limits[LIM_MASS, i], limits[LIM_GAIN, i]
    high = friction * v + mass * envelope * (v_up - v)
    low = friction * v + mass * envelope * (v_down - v)
    capped = False
    if force > high:
        force = high
        capped = True
    if force < low:
        force = low
        capped = True
    return force, capped


@numba.njit(cache=True)
def brake_step(position: np.ndarray, velocity: np.ndarray, force: np.ndarray, limits: np.ndarray,
               out: np.ndarray) -> bool:
    """:func:`brake_axis` for every axis into ``out``; True if some axis was capped."""
    any_capped = False
    for i in range(position.shape[0]):
        out[i], capped = brake_axis(i, position[i], velocity[i], force[i], limits)
        any_capped |= capped
    return any_capped


# -- sliding-mode law (smc.py) ----------------------------------------------------------------

@numba.njit(cache=True, inline='always')
def smc_axis(i: int, dt: float, x1: float, x2: float, velocity: float, accel: float, feedforward: float,
             p: np.ndarray, z: np.ndarray, surface: np.ndarray, saturated: np.ndarray) -> float:
    """Thrust command (N) of axis ``i`` from its errors x1 (m), x2 (m/s), velocity (m/s),
    reference acceleration (m/s^2) and load feed-forward (N), with the parameters ``p``
    (:data:`SMC_ROWS`); updates z, surface, saturated in place."""
    mass, lam, omega, sigma, limit = p[SMC_MASS, i], p[SMC_LAMBDA, i], p[SMC_OMEGA, i], p[SMC_SIGMA, i], \
        p[SMC_LIMIT, i]
    cx = lam * x1 + x2
    s = cx - z[i]
    target = omega * omega * x1 + 2.0 * p[SMC_ZETA, i] * omega * x2
    norm_x = math.sqrt((lam * x1) * (lam * x1) + x2 * x2)
    switching = min(max(s / sigma, -1.0), 1.0)
    f = (p[SMC_FRICTION, i] * velocity + mass * accel - mass * target
         - mass * p[SMC_ETA, i] * s - (mass * p[SMC_EPS, i] * norm_x + p[SMC_K, i]) * switching + feedforward)
    # z integrates C (A + B K) x = lambda x2 - (w^2 x1 + 2 zeta w x2), while the reference
    # does not accelerate (smc.py's docstring).
    if accel == 0.0:
        z[i] += dt * (lam * x2 - target)
    saturated[i] = abs(f) > limit
    if saturated[i]:
        z[i] = cx - min(max(cx - z[i], -sigma), sigma)
        f = min(max(f, -limit), limit)
    surface[i] = s
    return f


@numba.njit(cache=True)
def smc_step(dt: float, x1: np.ndarray, x2: np.ndarray, velocity: np.ndarray, accel: np.ndarray,
             feedforward: np.ndarray, p: np.ndarray, z: np.ndarray, surface: np.ndarray, saturated: np.ndarray,
             force: np.ndarray) -> None:
    """:func:`smc_axis` for every axis into ``force``."""
    for i in range(x1.shape[0]):
        force[i] = smc_axis(i, dt, x1[i], x2[i], velocity[i], at(accel, i), at(feedforward, i), p, z, surface,
                            saturated)


# -- PID law (pid.py) -------------------------------------------------------------------------

@numba.njit(cache=True, inline='always')
def sign(x: float) -> float:
    """-1, 0 or 1 (numpy's sign for finite values)."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@numba.njit(cache=True, inline='always')
def pid_axis(i: int, dt: float, x1: float, x2: float, feedforward: float, p: np.ndarray, integral: np.ndarray,
             saturated: np.ndarray) -> float:
    """Thrust command (N) of axis ``i`` from x1 = y - r (m), x2 = v - dr/dt (m/s) and the
    load feed-forward (N), within the limit, with the parameters ``p`` (:data:`PID_ROWS`);
    conditional integration: ``integral[i]`` (m*s) holds while saturated unless the error
    would unwind it."""
    e = -x1
    de = -x2
    limit = p[PID_LIMIT, i]
    force = p[PID_KP, i] * e + p[PID_KI, i] * integral[i] + p[PID_KD, i] * de + feedforward
    saturated[i] = abs(force) > limit
    unwinding = sign(e) != sign(force)
    integral[i] += dt * e if (not saturated[i] or unwinding) else 0.0
    return min(max(force, -limit), limit)


@numba.njit(cache=True)
def pid_step(dt: float, x1: np.ndarray, x2: np.ndarray, feedforward: np.ndarray, p: np.ndarray,
             integral: np.ndarray, saturated: np.ndarray, force: np.ndarray) -> None:
    """:func:`pid_axis` for every axis into ``force``."""
    for i in range(force.shape[0]):
        force[i] = pid_axis(i, dt, at(x1, i), at(x2, i), at(feedforward, i), p, integral, saturated)


# -- following-error window (monitor.py) ------------------------------------------------------

@numba.njit(cache=True, inline='always')
def monitor_axis(i: int, dt: float, reference: float, target: float, position: float, p: np.ndarray,
                 enabled: np.ndarray, last_reference: np.ndarray, armed: np.ndarray, inside_for: np.ndarray,
                 outside_for: np.ndarray, since_step: np.ndarray, fault: np.ndarray, code: np.ndarray,
                 peak: np.ndarray, new: np.ndarray) -> bool:
    """One sample of axis ``i``'s window (parameters ``p``: :data:`MONITOR_ROWS`): plain
    reference r, target and encoder position (m). Durations are counted in samples, a
    duration D s being ceil(D / dt) samples. Returns (and sets ``new[i]``) whether its
    fault latched at this sample."""
    window = p[MON_WINDOW, i]
    error = abs(target - position)
    if not abs(reference - last_reference[i]) <= window:          # a step (NaN at the start)
        armed[i] = False
        since_step[i] = 0
        inside_for[i] = 0
    last_reference[i] = reference
    inside = error <= window
    inside_for[i] = inside_for[i] + 1 if inside else 0
    outside_for[i] = 0 if (inside or not armed[i]) else outside_for[i] + 1
    since_step[i] = 0 if armed[i] else since_step[i] + 1
    if inside_for[i] >= math.ceil(p[MON_SETTLE, i] / dt - 1e-9):
        armed[i] = True
    new[i] = False
    if enabled[i] and not fault[i]:
        if armed[i]:
            peak[i] = max(peak[i], error)
            if outside_for[i] > math.ceil(p[MON_TIMEOUT, i] / dt - 1e-9):
                new[i] = True
                code[i] = 1
        elif since_step[i] > math.ceil(p[MON_MOVE_TIMEOUT, i] / dt - 1e-9):
            new[i] = True
            code[i] = 2
        if new[i]:
            fault[i] = True
    return new[i]


@numba.njit(cache=True)
def monitor_step(dt: float, reference: np.ndarray, target: np.ndarray, position: np.ndarray, p: np.ndarray,
                 enabled: np.ndarray, last_reference: np.ndarray, armed: np.ndarray, inside_for: np.ndarray,
                 outside_for: np.ndarray, since_step: np.ndarray, fault: np.ndarray, code: np.ndarray,
                 peak: np.ndarray, new: np.ndarray) -> bool:
    """:func:`monitor_axis` for every axis; True if some fault latched."""
    any_new = False
    for i in range(target.shape[0]):
        any_new |= monitor_axis(i, dt, at(reference, i), target[i], position[i], p, enabled, last_reference, armed,
                                inside_for, outside_for, since_step, fault, code, peak, new)
    return any_new


# -- one whole sample of the position loop (axis.py) ------------------------------------------

@numba.njit(cache=True, inline='always')
def _refused(dt: float, position: np.ndarray, reference: np.ndarray, rate: np.ndarray, accel: np.ndarray,
             compensation: np.ndarray, held: np.ndarray) -> int:
    """0, or why the sample must be refused (:data:`NOT_FINITE` before :data:`BAD_DT`)."""
    if not (all_finite(position) and all_finite(reference) and all_finite(rate) and all_finite(accel)
            and all_finite(compensation) and all_finite(held)):
        return NOT_FINITE
    if not (math.isfinite(dt) and dt > 0.0):
        return BAD_DT
    return 0


@numba.njit(cache=True, inline='always')
def _target(i: int, reference: np.ndarray, rate: np.ndarray, accel: np.ndarray, compensation: np.ndarray,
            limits: np.ndarray, clamped: np.ndarray) -> tuple[float, float, float]:
    """Step 2 of :mod:`.axis` for axis ``i``: (target m, its rate m/s and acceleration
    m/s^2, both zero while the target is clamped)."""
    target = clamp_axis(i, at(reference, i) + at(compensation, i), limits, clamped)
    if clamped[i]:
        return target, 0.0, 0.0
    return target, at(rate, i), at(accel, i)


@numba.njit(cache=True, inline='always')
def current_axis(i: int, force: float, drive: np.ndarray) -> float:
    """q-axis current command (A) for the thrust command ``force`` (N): force / k_t within
    +-I_peak (``drive``: rows k_t N/A, I_peak A)."""
    return min(max(force / drive[0, i], -drive[1, i]), drive[1, i])


@numba.njit(cache=True, inline='always')
def _flags(clamped: bool, capped: bool, latched: bool) -> int:
    return (CLAMPED if clamped else 0) | (CAPPED if capped else 0) | (NEW_FAULT if latched else 0)


@numba.njit(cache=True)
def axis_sample(dt: float, position: np.ndarray, reference: np.ndarray, rate: np.ndarray, accel: np.ndarray,
                compensation: np.ndarray, held: np.ndarray, plain: np.ndarray,
                use_observer: bool, observer_started: bool, use_feedforward: bool, ff_alpha: float,
                velocity_started: bool, alpha: float, use_smc: bool, law_started: bool,
                phi: np.ndarray, gamma: np.ndarray, gain: np.ndarray,
                limits: np.ndarray, law: np.ndarray, monitor: np.ndarray, enabled: np.ndarray, drive: np.ndarray,
                state: np.ndarray, predicted: np.ndarray, feedforward: np.ndarray, velocity: np.ndarray,
                last: np.ndarray, clamped: np.ndarray, z: np.ndarray, surface: np.ndarray, integral: np.ndarray,
                saturated: np.ndarray, last_reference: np.ndarray, armed: np.ndarray, inside_for: np.ndarray,
                outside_for: np.ndarray, since_step: np.ndarray, fault: np.ndarray, code: np.ndarray,
                peak: np.ndarray, new: np.ndarray,
                force_out: np.ndarray, target_out: np.ndarray, iq_out: np.ndarray) -> int:
    """One sample of every axis: velocity (the observer's, fed with the thrust ``held`` since
    the last sample, or the filter of coefficient ``alpha``; see :func:`estimate_axis`),
    clamped target, position law, braking envelope, following-error window, current command.

    The law is the sliding-mode one if ``use_smc`` (``law``: :data:`SMC_ROWS`; its integral
    state z starts on the surface unless ``law_started``; ``integral`` unused), the PID
    otherwise (``law``: :data:`PID_ROWS`, state ``integral``; ``z``, ``surface`` unused);
    the low-passed load estimate is added if ``use_feedforward``. The inputs are checked
    first: if they are refused nothing is updated. Other parameter matrices: ``limits``
    (:data:`LIMIT_ROWS`), ``monitor`` (:data:`MONITOR_ROWS`), ``drive`` (k_t N/A, I_peak A).

    The arguments come in five groups: the sample's inputs (``dt`` to ``plain``), its flags
    and coefficients (``use_observer`` to ``gain``), the constant parameters (``limits`` to
    ``drive``: :class:`pmlsm_axis.axis.AxisParameters`), the state it updates in place
    (``state`` to ``new``: :class:`pmlsm_axis.axis.AxisState`) and the outputs.
    Returns :data:`NOT_FINITE`, :data:`BAD_DT` or the flags of the sample."""
    status = _refused(dt, position, reference, rate, accel, compensation, held)
    if status < 0:
        return status
    for i in range(velocity.shape[0]):
        y = at(position, i)
        v = estimate_axis(i, y, dt, at(held, i), use_observer, observer_started, alpha, velocity_started, velocity,
                          last, phi, gamma, gain, state, predicted, ff_alpha, feedforward)
        target, target_rate, target_accel = _target(i, reference, rate, accel, compensation, limits, clamped)
        x1 = y - target
        x2 = v - target_rate
        load = feedforward[i] if use_feedforward else 0.0
        if use_smc:
            if not law_started:
                z[i] = law[SMC_LAMBDA, i] * x1 + x2
            force = smc_axis(i, dt, x1, x2, v, target_accel, load, law, z, surface, saturated)
        else:
            force = pid_axis(i, dt, x1, x2, load, law, integral, saturated)
        force, capped = brake_axis(i, y, v, force, limits)
        latched = monitor_axis(i, dt, at(plain, i), target, y, monitor, enabled, last_reference, armed, inside_for,
                               outside_for, since_step, fault, code, peak, new)
        force_out[i] = force
        target_out[i] = target
        iq_out[i] = current_axis(i, force, drive)
        status |= _flags(clamped[i], capped, latched)
    return status
