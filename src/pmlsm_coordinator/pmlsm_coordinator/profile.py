"""Synchronised reference: the common target reached with an acceleration every axis has.

Why: a 60 mm step of the square wave drives every axis into its current limit, where axis i
accelerates at k_t,i I_peak,i / M_i (125, 115 and 106 m/s^2 on the bench). Axes that
accelerate differently drift apart by millimetres within 30 ms, and no feedback acting a
sample late on saturated axes can pull them together. Coordinated axes are therefore given
the move the *slowest* of them can follow: the coordinator turns each step of the reference
into the time-optimal move of a double integrator whose acceleration is limited to

    a_sync = accel_fraction * min_i (k_t,i I_peak,i / M_i)            (m/s^2)

(bang-bang: accelerate, then brake, no cruise), and sends r, dr/dt and d2r/dt2 of that move.
Every axis then has thrust left to track it (1 - accel_fraction of the weakest, more for
the others), so the synergistic errors stay small during the move. The fraction leaves room
for the load (the spring, the random force) and for the inertia feed-forward's model error.

Each move starts from the profile's own state when the underlying target changes and is
planned the first time a sample at or after its start is asked for; the coordinator node
and the engine ask for the samples in the same order relative to the coordinator's updates,
so they plan with the same masses and sample identical values. ``vgacc`` plans each move
with the identified masses the coordinator has accepted by then (converged and plausible;
the catalogue values until then), ``acc`` with the catalogue values. Only piecewise-constant
references (``square``, ``step``) are shaped; the smooth ``p2p`` reference is passed through
unchanged.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param

from . import reference_kernels
from .errors import CoordinatorConfigError
from .reference import PointToPoint, Reference, Segment
from .reference_kernels import BANG_BANG, PLAIN, WINDOW, ReferenceView


@dataclass(frozen=True)
class SyncConfig:
    """Synchronised moves of the coupled strategies (``acc``, ``vgacc``).

    Attributes:
        enabled: shape every step of the reference into a move all axes can follow.
        accel_fraction: a_sync as a fraction of the smallest k_t I_peak / M of the axes (0, 1].
        jerk_time_s: the acceleration ramps over this time instead of jumping, s [0, 1].
    """

    enabled: bool = param(True, '', description='shape every step of the reference into a move all axes '
                          'can follow')
    accel_fraction: float = param(0.8, '', 0.0, 1.0, 'a_sync as a fraction of the smallest k_t I_peak / M '
                                  'of the axes', open_low=True)
    jerk_time_s: float = param(0.01, 's', 0.0, 1.0, 'the acceleration ramps over this time instead of jumping')

    def __post_init__(self) -> None:
        check_fields(self, 'sync', CoordinatorConfigError)


def sync_acceleration(force_limit_N: Iterable[float], mass_kg: Iterable[float], accel_fraction: float) -> float:
    """a_sync = accel_fraction * min_i F_max,i / M_i, m/s^2."""
    ratios = [float(f) / float(m) for f, m in zip(force_limit_N, mass_kg, strict=True)]
    if not ratios or not all(math.isfinite(r) and r > 0 for r in ratios):
        raise CoordinatorConfigError(f'sync: force limits {list(force_limit_N)!r} and masses {list(mass_kg)!r} '
                                     'must be positive, one per axis')
    return accel_fraction * min(ratios)


@dataclass(frozen=True)
class _Piece:
    """Constant acceleration from ``t0``: position p0, velocity v0, acceleration a (SI)."""

    t0: float
    p0: float
    v0: float
    a: float

    def at(self, t: float) -> tuple[float, float]:
        """(position m, velocity m/s) at t."""
        tau = t - self.t0
        return self.p0 + self.v0 * tau + 0.5 * self.a * tau * tau, self.v0 + self.a * tau


def bang_bang(t0: float, p0: float, v0: float, target: float, accel: float) -> list[_Piece]:
    """Time-optimal move of a double integrator from (p0, v0) at t0 to rest at ``target``
    with |acceleration| <= accel: accelerate, brake, stand (three pieces; the kernel the
    planner writes them with, :func:`.reference_kernels.bang_bang_rows`)."""
    rows = np.empty((3, 4))
    reference_kernels.bang_bang_rows(float(t0), float(p0), float(v0), float(target), float(accel), rows, 0)
    return [_Piece(*(float(x) for x in row)) for row in rows]


class SynchronisedReference:
    """``base`` with each of its steps replaced by a synchronised move (see module doc).

    Each step becomes the bang-bang move at ``accel_mps2``, averaged over a sliding window of
    ``jerk_time_s``: r(t) = (1/T_j) int_(t-T_j)^t r_bb dt (and the same for dr/dt, d2r/dt2,
    all in closed form). The average ramps the acceleration over T_j instead of switching it
    at once (a current cannot jump: the drive's voltage limits di/dt), keeps it within
    +-accel_mps2, and still ends at rest on the target, T_j later.

    Args:
        base: the reference whose targets are followed.
        accel_mps2: a_sync, the moves' acceleration limit, m/s^2.
        jerk_time_s: T_j, s (0: the plain bang-bang move).
        accel_source: if given, called when a move is planned (the first time a sample at
            or after its start is asked for) for that move's a_sync, m/s^2, instead of
            ``accel_mps2``: the coordinator plans with the masses it knows by then.
    """

    def __init__(self, base: Reference, accel_mps2: float, jerk_time_s: float = 0.01,
                 accel_source: Callable[[], float] | None = None) -> None:
        if not (math.isfinite(accel_mps2) and accel_mps2 > 0):
            raise CoordinatorConfigError(f'sync: acceleration {accel_mps2!r} must be > 0 m/s^2')
        if not (math.isfinite(jerk_time_s) and 0.0 <= jerk_time_s <= 1.0):
            raise CoordinatorConfigError(f'sync.jerk_time_s = {jerk_time_s!r} is outside [0, 1]')
        self.base = base
        self.kind = base.kind
        self.accel_mps2 = float(accel_mps2)
        self.jerk_time_s = float(jerk_time_s)
        self.accel_source = accel_source
        self.planned_accels: list[float] = []   # a_sync of each planned move, m/s^2
        self._shaped = not isinstance(base, PointToPoint)
        self._kind = base.view().kind            # the base's kind as reference_kernels numbers it
        self._shape = PLAIN if not self._shaped else WINDOW if self.jerk_time_s > 0.0 else BANG_BANG
        self._pieces = np.zeros((16, 4))        # the bang-bang moves in time order (reference_kernels.T0...)
        self._count = 0                         # rows of _pieces planned
        self._segments: list[Segment] = []
        self._planned = 0                       # segments planned so far
        self._horizon = 0.0
        self._rejoin_span = (math.inf, math.inf)   # unshaped base: where the pieces (a rejoin) apply, s
        self._rejoin_open = False                  # ... and whether that span may still grow

    def _plan_to(self, t: float) -> None:
        """Plan the moves of every base segment that starts by ``t``."""
        if t >= self._horizon:
            self._horizon = max(2.0 * self._horizon, t + 10.0)
            self._segments = self.base.segments(self._horizon)
        while self._planned < len(self._segments) and self._segments[self._planned].start_s <= t + 1e-12:
            seg = self._segments[self._planned]
            start = float(seg.start_s)
            if self._count:
                p0, v0, _ = reference_kernels.sample(self._kind, self.base.params, BANG_BANG, self._pieces,
                                                     self._count, 0.0, start)
                self._cut(start, True)                   # a move still under way is cut
            else:
                p0, v0 = seg.from_m, 0.0
            accel = self.accel_mps2 if self.accel_source is None else float(self.accel_source())
            if not (math.isfinite(accel) and accel > 0):
                raise CoordinatorConfigError(f'sync: acceleration {accel!r} for the move at {seg.start_s} s must be '
                                             '> 0 m/s^2')
            self.planned_accels.append(accel)
            self._append_move(start, p0, v0, seg.target_m, accel)
            self._planned += 1

    def sample(self, t: float) -> tuple[float, float, float]:
        """(r m, dr/dt m/s, d2r/dt2 m/s^2) at t s."""
        t = float(t)
        if self._shaped:
            self._plan_to(t)
        shape = self._shape
        if not self._shaped:
            if self._rejoin_open and t >= self._rejoin_span[1]:
                self._extend_rejoin(t)
            if self._rejoin_span[0] <= t < self._rejoin_span[1]:
                shape = WINDOW if self.jerk_time_s > 0.0 else BANG_BANG
        return reference_kernels.sample(self._kind, self.base.params, shape, self._pieces, self._count,
                                        self.jerk_time_s, t)

    def rejoin(self, t: float, position_m: float) -> None:
        """After a hold: from t s on, r leaves ``position_m`` (m, where the axes stood held) from
        rest by the synchronised move to the target of the segment under way, and the next step
        starts from wherever that leaves it (for a ``p2p`` base: the base's next move, from its
        start on). Without it a released hold sends the axes back to wherever the planned move
        stands: released 21 ms after a 60 mm step, r was 44 mm behind the held axes and
        coming at 1.8 m/s, and an axis overshot the target by 8 mm (a CI run of 2026-12-23).

        Samples before t are not to be asked for again (they were the hold's)."""
        t, p0 = float(t), float(position_m)
        if not math.isfinite(p0):
            raise CoordinatorConfigError(f'sync: rejoin from position {position_m!r} m: not finite')
        stand = t - self.jerk_time_s         # at rest at p0 over the window the first sample averages
        if self._shaped:
            self._plan_to(t)
            self._cut(stand, False)
        else:
            self._count = 0
            self._rejoin_span, self._rejoin_open = (stand, self._next_boundary(t)), True
        accel = self.acceleration()          # first: a source that raises leaves the plan as it was
        self._reserve(1)
        self._pieces[self._count] = (stand, p0, 0.0, 0.0)
        self._count += 1
        self._append_move(t, p0, 0.0, self.base.target(t), accel)

    def acceleration(self) -> float:
        """a_sync for a move planned now, m/s^2."""
        return self.accel_mps2 if self.accel_source is None else float(self.accel_source())

    def _reserve(self, rows: int) -> None:
        """Room for ``rows`` more pieces."""
        while self._count + rows > self._pieces.shape[0]:
            self._pieces = np.concatenate([self._pieces, np.zeros_like(self._pieces)])

    def _cut(self, t: float, inclusive: bool) -> None:
        """Forget the pieces that start after t s (and at t unless ``inclusive``)."""
        self._count = int(reference_kernels.pieces_up_to(self._pieces, self._count, float(t), inclusive))

    def _append_move(self, t0: float, p0: float, v0: float, target: float, accel: float) -> None:
        """The bang-bang move from (p0, v0) at t0 to rest at ``target`` after the planned pieces."""
        self._reserve(3)
        reference_kernels.bang_bang_rows(float(t0), float(p0), float(v0), float(target), float(accel), self._pieces,
                                         self._count)
        self._count += 3

    def _next_boundary(self, t: float) -> float:
        """A p2p base's next move start after t, s (its targets change there, as base_target has it)."""
        half = float(self.base.params[reference_kernels.HALF_PERIOD])
        return (math.floor(t / half + 1e-9) + 1.0) * half

    def _extend_rejoin(self, t: float) -> None:
        """A p2p base after a rejoin, at each of its move starts up to t: hand back to the base
        there once the rejoin's moves are over (their window mean at rest on the target the base
        starts from); until then the target's change is one more synchronised move from where
        the rejoin stands (a rejoin late in a half-period is not done by the next move start: the
        base's move from the old target at rest would have made r jump, by 29 mm in one case)."""
        while self._rejoin_open and t >= self._rejoin_span[1]:
            b = self._rejoin_span[1]
            if self._pieces[self._count - 1, reference_kernels.T0] + self.jerk_time_s <= b + 1e-12:   # at rest by b
                self._rejoin_open = False
                return
            p, v, _ = reference_kernels.sample(self._kind, self.base.params, BANG_BANG, self._pieces, self._count,
                                               0.0, b)
            self._cut(b, True)
            self._append_move(b, p, v, self.base.target(b), self.acceleration())
            self._rejoin_span = (self._rejoin_span[0], self._next_boundary(b))

    def view(self) -> ReferenceView:
        """The moves planned so far as the compiled kernels take them: valid for every t
        before the next planning (:func:`.reference_kernels.plan_due`). Not for a p2p base
        after a rejoin (the engine, which holds nothing, never rejoins)."""
        if not self._shaped and self._rejoin_span[0] < math.inf:
            raise CoordinatorConfigError('sync: a rejoined p2p reference has no compiled view')
        following = self._segments[self._planned].start_s if self._planned < len(self._segments) else math.inf
        return ReferenceView(self._kind, self.base.params, self._shape, self._pieces, self._count,
                             self.jerk_time_s, self._horizon, following)

    def segments(self, duration_s: float) -> list[Segment]:
        """The base reference's segments (the metrics judge against the targets)."""
        return self.base.segments(duration_s)


#: An axis held off the others comes back to them after a release at most this fast, m/s ...
REJOIN_SPEED_MPS = 0.25
#: ... and with at most this fraction of the synchronised moves' acceleration a_sync (the
#: setpoint feeds the common reference's rate and acceleration forward, not this move's:
#: the axis follows it by feedback alone).
REJOIN_ACCEL_FRACTION = 0.25


class RejoinOffsets:
    """After a hold, each axis's distance from where the reference rejoins (its held position
    minus the held positions' median, m), brought to 0 by a move of its own: at most
    ``speed_mps`` and ``accel_mps2`` (accelerate, cruise, brake; a triangle when the distance
    is short), from rest at ``t_s`` to rest.

    The coordinator adds :meth:`at` to each axis's setpoint and takes it off the positions its
    coupling sees, so the release is bumpless for every axis: without it an axis held off the
    others (after a fault of its own: a drive stopped 230 mm away by its watchdog, a fault
    case beside two CPU hogs on 2026-12-24) was sent back by a step, at full thrust, until its
    drive tripped on overspeed (3 m/s)."""

    def __init__(self, offsets_m: np.ndarray, t_s: float, speed_mps: float, accel_mps2: float) -> None:
        if not (math.isfinite(speed_mps) and speed_mps > 0 and math.isfinite(accel_mps2) and accel_mps2 > 0):
            raise CoordinatorConfigError(f'rejoin: speed {speed_mps!r} m/s and acceleration {accel_mps2!r} m/s^2 '
                                         'must be > 0')
        offsets = np.asarray(offsets_m, dtype=float)
        if not np.all(np.isfinite(offsets)):
            raise CoordinatorConfigError(f'rejoin: offsets {offsets!r} m must be finite')
        self.offsets_m, self.t_s = offsets.copy(), float(t_s)
        self.speed_mps, self.accel_mps2 = float(speed_mps), float(accel_mps2)
        distance = np.abs(offsets)
        triangle = distance <= speed_mps * speed_mps / accel_mps2
        # per axis: the time spent accelerating (and braking), and the whole move, s
        self._ramp_s = np.where(triangle, np.sqrt(distance / accel_mps2), speed_mps / accel_mps2)
        self.duration_s = np.where(triangle, 2.0 * self._ramp_s, distance / speed_mps + speed_mps / accel_mps2)

    def at(self, t: float) -> np.ndarray:
        """Each axis's offset left at t s, m (the whole offset before ``t_s``, 0 after its move)."""
        tau = min(max(t - self.t_s, 0.0), float(self.duration_s.max()))
        out = np.empty_like(self.offsets_m)
        a = self.accel_mps2
        for i, (offset, ramp, whole) in enumerate(zip(self.offsets_m, self._ramp_s, self.duration_s)):
            distance = abs(offset)
            if tau >= whole:
                covered = distance
            elif tau <= ramp:
                covered = 0.5 * a * tau * tau
            elif tau >= whole - ramp:
                covered = distance - 0.5 * a * (whole - tau) ** 2
            else:                                    # cruising
                covered = 0.5 * a * ramp * ramp + a * ramp * (tau - ramp)
            out[i] = math.copysign(max(distance - covered, 0.0), offset)
        return out

    def done(self, t: float) -> bool:
        """Whether every axis is back (t s at or past the end of every move)."""
        return t - self.t_s >= float(self.duration_s.max())


def rejoin(reference: Reference | SynchronisedReference, t: float, position_m: float) -> bool:
    """After a hold, ``reference`` from t s on leaves ``position_m`` (m) by a synchronised move
    (:meth:`SynchronisedReference.rejoin`); False for a plain reference (``parallel``,
    ``master-slave``, ``sync.enabled`` false), which the axes rejoin as a step, as they take
    each of its steps."""
    if not isinstance(reference, SynchronisedReference):
        return False
    reference.rejoin(t, position_m)
    return True


def target_position(reference: Reference | SynchronisedReference, t: float) -> float:
    """Where the axes are to come to rest, at t s, m: the target of the step or move under
    way (for a synchronised reference its base's, not the move towards it)."""
    base = reference.base if isinstance(reference, SynchronisedReference) else reference
    return base.target(t)
