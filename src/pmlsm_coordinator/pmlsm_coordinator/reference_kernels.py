"""r(t), dr/dt, d2r/dt2 and the target of every reference, as numba kernels (SI units).

The reference classes (:mod:`.reference`, :mod:`.profile`) keep the planning (which move
starts when, with which acceleration) and call these kernels for every value they return;
the engine's compiled sample loop (:mod:`pmlsm_sim.bench.engine_kernel`) calls the same
kernels, so the coordinator node and the engine sample identical bits. The formulas are
documented in those modules.

A reference is described to the kernels by a :class:`ReferenceView`: its base kind
(:data:`SQUARE`, :data:`STEP`, :data:`P2P`) with the base's numbers in ``params`` (rows
:data:`PARAMS`), and how it is shaped (:data:`PLAIN`, the synchronised moves averaged over
the jerk window, :data:`WINDOW`, or the bare bang-bang moves, :data:`BANG_BANG`) with the
planned pieces (rows of ``pieces``: start s, position m, velocity m/s, acceleration m/s^2;
the first ``n_pieces`` rows are planned). ``plan_horizon_s`` and ``next_start_s`` say when the
Python planner must run again (:func:`plan_due`).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

SQUARE, STEP, P2P = range(3)
#: Entries of :attr:`ReferenceView.params`.
PARAMS = ('amplitude_m', 'half_period_s', 'time_s', 'move_time_s')
AMPLITUDE, HALF_PERIOD, TIME, MOVE_TIME = range(4)
PLAIN, WINDOW, BANG_BANG = range(3)
#: Columns of :attr:`ReferenceView.pieces`.
T0, P0, V0, A = range(4)


class ReferenceView(NamedTuple):
    """The kernels' description of one reference at one moment (module docstring)."""

    kind: int
    params: np.ndarray
    shape: int
    pieces: np.ndarray
    n_pieces: int                   # the first n_pieces rows of pieces are planned
    jerk_time_s: float
    plan_horizon_s: float
    next_start_s: float


@numba.njit(cache=True)
def base_target(kind: int, params: np.ndarray, t: float) -> float:
    """Where the axes are to come to rest at t s, m (``square`` and ``p2p``: the square
    wave's value; ``step``: 0 before ``time_s``, ``amplitude_m`` from then on)."""
    if kind == STEP:
        return params[AMPLITUDE] if t >= params[TIME] - 1e-12 else 0.0
    half = math.floor(t / params[HALF_PERIOD] + 1e-9)
    return params[AMPLITUDE] if half % 2.0 == 0.0 else -params[AMPLITUDE]


@numba.njit(cache=True)
def base_sample(kind: int, params: np.ndarray, t: float) -> tuple[float, float, float]:
    """(r m, dr/dt m/s, d2r/dt2 m/s^2) of the base reference at t s; ``p2p`` reaches each
    target by the minimum-jerk move r0 + (r1 - r0)(10 u^3 - 15 u^4 + 6 u^5)."""
    if kind != P2P:
        return base_target(kind, params, t), 0.0, 0.0
    half_period, move_time = params[HALF_PERIOD], params[MOVE_TIME]
    half = math.floor(t / half_period + 1e-9)
    r1 = base_target(kind, params, t)
    r0 = 0.0 if half == 0.0 else -r1
    u = (t - half * half_period) / move_time
    if u >= 1.0:
        return r1, 0.0, 0.0
    u = max(u, 0.0)
    d = r1 - r0
    pos = r0 + d * (10.0 * u ** 3 - 15.0 * u ** 4 + 6.0 * u ** 5)
    vel = d * (30.0 * u ** 2 - 60.0 * u ** 3 + 30.0 * u ** 4) / move_time
    acc = d * (60.0 * u - 180.0 * u ** 2 + 120.0 * u ** 3) / move_time ** 2
    return pos, vel, acc


@numba.njit(cache=True)
def _piece_index(pieces: np.ndarray, count: int, t: float) -> int:
    """Index of the last planned piece that starts at or before t (bisect right, minus 1)."""
    return int(np.searchsorted(pieces[:count, T0], t, side='right')) - 1


@numba.njit(cache=True)
def pieces_up_to(pieces: np.ndarray, count: int, t: float, inclusive: bool) -> int:
    """How many of the first ``count`` pieces (in time order) start before t s, or at t too
    if ``inclusive`` (where a plan is cut: Python's bisect right, or left)."""
    if inclusive:
        return int(np.searchsorted(pieces[:count, T0], t, side='right'))
    return int(np.searchsorted(pieces[:count, T0], t, side='left'))


@numba.njit(cache=True)
def bang_bang_rows(t0: float, p0: float, v0: float, target: float, accel: float, out: np.ndarray,
                   row: int) -> None:
    """The time-optimal move of a double integrator from (p0 m, v0 m/s) at t0 s to rest at
    ``target`` (m) with |acceleration| <= ``accel`` (m/s^2): accelerate, brake, stand, as
    rows ``row`` to ``row + 2`` of ``out`` (columns :data:`T0` ... :data:`A`)."""
    d = target - p0
    stop = v0 * abs(v0) / (2.0 * accel)                 # distance covered braking from v0
    if d - stop == 0.0:
        sign = -math.copysign(1.0, v0) if v0 != 0.0 else 1.0
        t1 = 0.0
    else:
        sign = math.copysign(1.0, d - stop)
        peak = math.sqrt(max(sign * accel * d + 0.5 * v0 * v0, 0.0))     # |v| where braking starts
        t1 = max((sign * peak - v0) / (sign * accel), 0.0)
    a1 = sign * accel
    t_brake = t0 + t1
    tau = t_brake - t0
    v1 = v0 + a1 * tau
    out[row, T0], out[row, P0], out[row, V0], out[row, A] = t0, p0, v0, a1
    out[row + 1, T0], out[row + 1, P0], out[row + 1, V0] = t_brake, p0 + v0 * tau + 0.5 * a1 * tau * tau, v1
    out[row + 1, A] = -sign * accel
    out[row + 2, T0], out[row + 2, P0], out[row + 2, V0], out[row + 2, A] = t_brake + abs(v1) / accel, target, 0.0, \
        0.0


@numba.njit(cache=True)
def window_mean(pieces: np.ndarray, count: int, t1: float, t2: float,
                width: float) -> tuple[float, float, float]:
    """Means of (r, dr/dt, d2r/dt2) of the planned bang-bang pieces over [t1, t2] divided by
    ``width`` (the jerk window, s), in closed form; before the first piece the reference
    stands at the first piece's start position."""
    total_p, total_v, total_a = 0.0, 0.0, 0.0
    first = pieces[0, T0]
    if t1 < first:
        total_p += pieces[0, P0] * (min(t2, first) - t1)
        t1 = min(t2, first)
    i = max(_piece_index(pieces, count, t1), 0)
    while t1 < t2:
        end = pieces[i + 1, T0] if i + 1 < count else math.inf
        upper = min(t2, end)
        t0, p0, v0, a = pieces[i, T0], pieces[i, P0], pieces[i, V0], pieces[i, A]
        u1, u2 = t1 - t0, upper - t0
        total_p += p0 * (u2 - u1) + v0 * (u2 ** 2 - u1 ** 2) / 2.0 + a * (u2 ** 3 - u1 ** 3) / 6.0
        total_v += v0 * (u2 - u1) + a * (u2 ** 2 - u1 ** 2) / 2.0
        total_a += a * (u2 - u1)
        t1, i = upper, i + 1
    return total_p / width, total_v / width, total_a / width


@numba.njit(cache=True)
def sample(kind: int, params: np.ndarray, shape: int, pieces: np.ndarray, count: int, jerk_time_s: float,
           t: float) -> tuple[float, float, float]:
    """(r m, dr/dt m/s, d2r/dt2 m/s^2) at t s of a reference whose moves up to t are planned."""
    if shape == PLAIN:
        return base_sample(kind, params, t)
    if shape == WINDOW:
        return window_mean(pieces, count, t - jerk_time_s, t, jerk_time_s)
    if count == 0 or t < pieces[0, T0]:
        return base_sample(kind, params, t)
    i = _piece_index(pieces, count, t)
    tau = t - pieces[i, T0]
    a = pieces[i, A]
    return pieces[i, P0] + pieces[i, V0] * tau + 0.5 * a * tau * tau, pieces[i, V0] + a * tau, a


@numba.njit(cache=True)
def positions(kind: int, params: np.ndarray, times: np.ndarray, out: np.ndarray) -> None:
    """r (m) of the base reference at every one of ``times`` (s), into ``out``: what
    :func:`base_sample` gives one by one (a run's metrics judge against it)."""
    for j in range(times.shape[0]):
        out[j] = base_sample(kind, params, times[j])[0]


@numba.njit(cache=True)
def plan_due(shape: int, plan_horizon_s: float, next_start_s: float, t: float) -> bool:
    """Whether a sample at t s needs the Python planner first (a shaped reference whose next
    move starts by t, or whose segment list ends before t)."""
    return shape != PLAIN and (t >= plan_horizon_s or next_start_s <= t + 1e-12)


NO_PIECES = np.zeros((1, 4))


def warm_up() -> None:
    """Load every kernel here (numba's cache, or a compile) on throwaway values, so that a
    node's first samples are not late by their loading time (tens of ms each)."""
    params = np.array([0.03, 2.5, 0.0, 0.2])
    pieces = np.array([[0.0, 0.0, 0.0, 1.0], [0.1, 0.005, 0.1, -1.0], [0.2, 0.01, 0.0, 0.0]])
    for kind in (SQUARE, STEP, P2P):
        base_target(kind, params, 0.05)
        base_sample(kind, params, 0.05)
        positions(kind, params, np.array([0.0, 0.05]), np.empty(2))
        bang_bang_rows(0.0, 0.0, 0.0, 0.01, 80.0, pieces.copy(), 0)
        pieces_up_to(pieces, 3, 0.1, True)
        pieces_up_to(pieces, 3, 0.1, False)
        for shape in (PLAIN, WINDOW, BANG_BANG):
            sample(kind, params, shape, pieces, 3, 0.01, 0.05)
            plan_due(shape, 10.0, 2.5, 0.05)
