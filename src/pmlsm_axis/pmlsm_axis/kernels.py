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

Records. What a whole sample reads and updates comes in named records (:class:`AxisInputs`,
:class:`AxisConstants`, :class:`AxisParameters`, :class:`AxisState`, :class:`AxisOutputs`,
:class:`MonitorState`), whose arrays are the owning objects' own. Python calls
:func:`axis_sample` with the plain tuple of each record's fields (numba types a plain tuple in
C but a NamedTuple field by field in Python: 0.97 against 1.85 us a call with 10 arrays,
0.78 us as separate arguments, 2026-12-24), which names them again for
:func:`axis_sample_records`; the engine's compiled loop calls that with the records. The
inlined per-axis steps take their few arrays as arguments: a record handed to one is copied,
a reference count per array and axis.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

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


class AxisParameters(NamedTuple):
    """The constant parameter matrices the fused kernel reads (rows: the constants above). They are
    the per-step objects' own arrays, so a live retune (which writes them in place) reaches
    the next sample."""

    limits: np.ndarray          # SoftLimits.parameters, LIMIT_ROWS x N
    law: np.ndarray             # the position law's parameters, SMC_ROWS or PID_ROWS x N
    monitor: np.ndarray         # FollowingErrorMonitor.parameters, MONITOR_ROWS x N
    enabled: np.ndarray         # following-error supervision on, per axis (bool)
    drive: np.ndarray           # rows k_t (N/A) and I_peak (A)


class AxisState(NamedTuple):
    """Every array one sample of the position loop updates in place: one record the
    controller owns and hands to :func:`axis_sample`. They are the per-step objects' own
    arrays (no copies), so the objects' reports (faults, peaks, estimates) and their
    ``reset`` see what the kernel wrote. The flags that change once (the velocity filter's,
    the observer's and the law's ``started``) are the objects' public attributes; the
    controller sets them after each sample."""

    observer: np.ndarray        # ExtendedStateObserver.state: position m, velocity m/s, load N per axis
    observer_scratch: np.ndarray  # its prediction buffer
    load_feedforward_N: np.ndarray  # low-passed observer load force, N
    velocity_mps: np.ndarray    # EncoderVelocityEstimator.velocity, m/s
    last_position_m: np.ndarray  # its previous encoder sample, m
    clamped: np.ndarray         # SoftLimits.clamped (bool)
    z: np.ndarray               # the SMC's integral state (unused by the PID), m/s
    surface: np.ndarray         # the SMC's sliding variable s (unused by the PID), m/s
    integral: np.ndarray        # the PID's integral of x1 (unused by the SMC), m*s
    saturated: np.ndarray       # the law's thrust was at its limit (bool)
    monitor: Any                # the following-error window's MonitorState (as its fields from Python)


def fields_of(record: tuple[Any, ...]) -> tuple[Any, ...]:
    """A record as a kernel takes it from Python: the plain tuple of its fields, a record
    within it as the plain tuple of its own (module docstring, "Records")."""
    return tuple(fields_of(f) if isinstance(f, tuple) else f for f in record)


class AxisConstants(NamedTuple):
    """What :func:`axis_sample` takes beside the parameters and the state, for a
    sample of a given length (:meth:`pmlsm_axis.axis.AxisController.compiled_constants`)."""

    observer_on: bool             # the extended state observer runs
    observer_started: bool        # it has history
    load_feedforward: bool        # the observer's load estimate is fed forward
    feedforward_alpha: float      # its low-pass coefficient
    velocity_started: bool        # the velocity filter has history
    velocity_alpha: float         # its coefficient
    smc: bool                     # the law is the SMC (else the PID)
    law_started: bool             # the SMC's integral has history
    phi: np.ndarray               # the observer's discrete model
    gamma: np.ndarray
    observer_gain: np.ndarray
    force_constant: np.ndarray    # k_t per axis, N/A


class AxisInputs(NamedTuple):
    """One sample's inputs of :func:`axis_sample`, 1-D arrays of 1 (every axis) or N entries."""

    position_m: np.ndarray        # encoder positions, m
    reference_m: np.ndarray       # the reference the law tracks (r + c_i in an axis node), m
    rate_mps: np.ndarray          # its rate, m/s
    accel_mps2: np.ndarray        # its acceleration, m/s^2
    compensation_m: np.ndarray    # the coordinator's compensation c_i, m
    held_N: np.ndarray            # the thrust the drives held since the last sample, N
    plain_m: np.ndarray           # the plain reference r, whose steps disarm the window, m


class AxisOutputs(NamedTuple):
    """What :func:`axis_sample` writes per axis."""

    force_N: np.ndarray           # thrust command
    target_m: np.ndarray          # the clamped target
    iq_A: np.ndarray              # q-axis current command


#: Rows of :attr:`MonitorState.values` (m): the plain reference of the last sample, the
#: largest |e| while armed.
WINDOW_LAST_REFERENCE, WINDOW_PEAK = range(2)
#: Rows of :attr:`MonitorState.counts`: consecutive samples inside the window, outside it
#: while armed, samples since the last reference step while disarmed, the fault's code (an
#: index into monitor.CODES).
WINDOW_INSIDE, WINDOW_OUTSIDE, WINDOW_SINCE_STEP, WINDOW_CODE = range(4)
#: Rows of :attr:`MonitorState.flags`: the window armed, a latched fault, a fault latched in
#: this sample.
WINDOW_ARMED, WINDOW_FAULT, WINDOW_NEW = range(3)


class MonitorState(NamedTuple):
    """The following-error window's state per axis, updated in place: three matrices, a row
    per quantity (:class:`pmlsm_axis.monitor.FollowingErrorMonitor`'s named attributes are
    views of the rows), so that the window's per-axis step takes three arrays."""

    values: np.ndarray            # WINDOW_LAST_REFERENCE, WINDOW_PEAK x N, m
    counts: np.ndarray            # WINDOW_INSIDE ... WINDOW_CODE x N (int64)
    flags: np.ndarray             # WINDOW_ARMED, WINDOW_FAULT, WINDOW_NEW x N (bool)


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
def estimate_axis(i: int, y: float, held: float, started: bool, ff_alpha: float, phi: np.ndarray, gamma: np.ndarray,
                  gain: np.ndarray, state: np.ndarray, predicted: np.ndarray, feedforward: np.ndarray) -> float:
    """Axis ``i``'s velocity (m/s) from the observer, fed with encoder sample ``y`` (m) and
    the thrust ``held`` (N) since the last sample; its load estimate is low-passed into
    ``feedforward[i]`` with coefficient ``ff_alpha``. Without history (not ``started``) the
    observer starts at ``y`` at rest with no load. (The velocity filter's case is
    :func:`velocity_axis`; the arrays come one by one because a record handed to an inlined
    step is copied, a reference count per array and axis: 0.3 us a sample of 3 axes.)"""
    if not started:
        state[i, 0] = y
        for a in range(1, state.shape[1]):
            state[i, a] = 0.0
    else:
        observer_axis(i, y, held, phi, gamma, gain, state, predicted)
    feedforward[i] += ff_alpha * (state[i, 2] - feedforward[i])
    return state[i, 1]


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
                 enabled: np.ndarray, values: np.ndarray, counts: np.ndarray, flags: np.ndarray) -> bool:
    """One sample of axis ``i``'s window (parameters ``p``: :data:`MONITOR_ROWS`; ``enabled``
    per axis; the state's matrices of :class:`MonitorState`, updated in place): plain
    reference r, target and encoder position (m). Durations are counted in samples, a
    duration D s being ceil(D / dt) samples. Returns (and flags ``WINDOW_NEW``) whether its
    fault latched at this sample."""
    window = p[MON_WINDOW, i]
    error = abs(target - position)
    if not abs(reference - values[WINDOW_LAST_REFERENCE, i]) <= window:          # a step (NaN at the start)
        flags[WINDOW_ARMED, i] = False
        counts[WINDOW_SINCE_STEP, i] = 0
        counts[WINDOW_INSIDE, i] = 0
    values[WINDOW_LAST_REFERENCE, i] = reference
    inside = error <= window
    armed = flags[WINDOW_ARMED, i]
    counts[WINDOW_INSIDE, i] = counts[WINDOW_INSIDE, i] + 1 if inside else 0
    counts[WINDOW_OUTSIDE, i] = 0 if (inside or not armed) else counts[WINDOW_OUTSIDE, i] + 1
    counts[WINDOW_SINCE_STEP, i] = 0 if armed else counts[WINDOW_SINCE_STEP, i] + 1
    if counts[WINDOW_INSIDE, i] >= math.ceil(p[MON_SETTLE, i] / dt - 1e-9):
        flags[WINDOW_ARMED, i] = True
    new = False
    if enabled[i] and not flags[WINDOW_FAULT, i]:
        if flags[WINDOW_ARMED, i]:
            values[WINDOW_PEAK, i] = max(values[WINDOW_PEAK, i], error)
            if counts[WINDOW_OUTSIDE, i] > math.ceil(p[MON_TIMEOUT, i] / dt - 1e-9):
                new = True
                counts[WINDOW_CODE, i] = 1
        elif counts[WINDOW_SINCE_STEP, i] > math.ceil(p[MON_MOVE_TIMEOUT, i] / dt - 1e-9):
            new = True
            counts[WINDOW_CODE, i] = 2
        if new:
            flags[WINDOW_FAULT, i] = True
    flags[WINDOW_NEW, i] = new
    return new


@numba.njit(cache=True)
def monitor_step(dt: float, reference: np.ndarray, target: np.ndarray, position: np.ndarray, p: np.ndarray,
                 enabled: np.ndarray, values: np.ndarray, counts: np.ndarray, flags: np.ndarray) -> bool:
    """:func:`monitor_axis` for every axis; True if some fault latched."""
    any_new = False
    for i in range(target.shape[0]):
        any_new |= monitor_axis(i, dt, at(reference, i), target[i], position[i], p, enabled, values, counts, flags)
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
def axis_sample(dt: float, inputs: tuple[Any, ...], constants: tuple[Any, ...], parameters: tuple[Any, ...],
                state: tuple[Any, ...], outputs: tuple[Any, ...]) -> int:
    """:func:`axis_sample_records` called from Python: the arguments are the fields of its
    records (module docstring, "Records"), the state's :class:`MonitorState` included."""
    # its last field: the window's record (numba builds the records from the tuples' fields)
    s = AxisState(*state[:-1], MonitorState(*state[-1]))  # type: ignore[call-arg]
    return axis_sample_records(dt, AxisInputs(*inputs), AxisConstants(*constants), AxisParameters(*parameters), s,
                               AxisOutputs(*outputs))


@numba.njit(cache=True)
def axis_sample_records(dt: float, x: AxisInputs, c: AxisConstants, p: AxisParameters, s: AxisState,
                        out: AxisOutputs) -> int:
    """One sample of every axis: velocity (the observer's, fed with the thrust held since the
    last sample, or the filter's; see :func:`estimate_axis`), clamped target, position law,
    braking envelope, following-error window, current command.

    The records: this sample's inputs ``x``, the constants ``c``, the parameters ``p``, the
    state ``s`` it updates in place, and the outputs ``out`` it writes (kernels called in a
    kernel take the records themselves: rebuilding one from its fields costs a reference
    count per array, 0.35 us a call of this kernel with 3 axes). The law is the sliding-mode
    one if ``c.smc`` (``p.law``: :data:`SMC_ROWS`; its integral state z starts on the surface
    unless ``law_started``; ``integral`` unused), the PID otherwise (:data:`PID_ROWS`, state
    ``integral``; ``z``, ``surface`` unused); the low-passed load estimate is added if
    ``load_feedforward``. The inputs are checked first: if they are refused nothing is
    updated. Other parameter matrices: ``limits`` (:data:`LIMIT_ROWS`), ``monitor``
    (:data:`MONITOR_ROWS`), ``drive`` (k_t N/A, I_peak A). Returns :data:`NOT_FINITE`,
    :data:`BAD_DT` or the flags of the sample."""
    reference, rate, accel, compensation = x.reference_m, x.rate_mps, x.accel_mps2, x.compensation_m
    status = _refused(dt, x.position_m, reference, rate, accel, compensation, x.held_N)
    if status < 0:
        return status
    # The fields the per-axis loop reads, once (a field read in the loop costs each axis).
    position, held, plain = x.position_m, x.held_N, x.plain_m
    law, limits, clamped, monitor, enabled, drive = p.law, p.limits, s.clamped, p.monitor, p.enabled, p.drive
    z, surface, integral, saturated, feedforward = s.z, s.surface, s.integral, s.saturated, s.load_feedforward_N
    force_out, target_out, iq_out = out.force_N, out.target_m, out.iq_A
    smc, law_started, use_feedforward = c.smc, c.law_started, c.load_feedforward
    use_observer, observer_started, ff_alpha, velocity_started, alpha = (c.observer_on, c.observer_started,
                                                                        c.feedforward_alpha, c.velocity_started,
                                                                        c.velocity_alpha)
    phi, gamma, gain, observer, scratch = c.phi, c.gamma, c.observer_gain, s.observer, s.observer_scratch
    velocity, last = s.velocity_mps, s.last_position_m
    values, counts, flags = s.monitor.values, s.monitor.counts, s.monitor.flags
    for i in range(s.velocity_mps.shape[0]):
        y = at(position, i)
        if use_observer:
            v = estimate_axis(i, y, at(held, i), observer_started, ff_alpha, phi, gamma, gain, observer, scratch,
                              feedforward)
        else:
            if not velocity_started:
                last[i] = y
            v = velocity_axis(i, y, dt, alpha, velocity, last)
        target, target_rate, target_accel = _target(i, reference, rate, accel, compensation, limits, clamped)
        x1 = y - target
        x2 = v - target_rate
        load = feedforward[i] if use_feedforward else 0.0
        if smc:
            if not law_started:
                z[i] = law[SMC_LAMBDA, i] * x1 + x2
            force = smc_axis(i, dt, x1, x2, v, target_accel, load, law, z, surface, saturated)
        else:
            force = pid_axis(i, dt, x1, x2, load, law, integral, saturated)
        force, capped = brake_axis(i, y, v, force, limits)
        latched = monitor_axis(i, dt, at(plain, i), target, y, monitor, enabled, values, counts, flags)
        force_out[i] = force
        target_out[i] = target
        iq_out[i] = current_axis(i, force, drive)
        status |= _flags(clamped[i], capped, latched)
    return status


@numba.njit(cache=True, inline='always')
def constants_after_sample(c: AxisConstants) -> AxisConstants:
    """The constants of the sample after one :func:`axis_sample` ran: the velocity filter,
    the observer (if on) and the SMC's integral (if the law is the SMC) have history (what
    :meth:`pmlsm_axis.axis.AxisController.account` records on the objects)."""
    return AxisConstants(c.observer_on, c.observer_started or c.observer_on, c.load_feedforward, c.feedforward_alpha,
                         True, c.velocity_alpha, c.smc, c.law_started or c.smc, c.phi, c.gamma, c.observer_gain,
                         c.force_constant)
