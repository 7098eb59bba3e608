"""Position references for all axes: the paper's square wave, a step, a smooth profile.

Each reference gives r(t), dr/dt and d2r/dt2 (m, m/s, m/s^2) and the list of its
*segments*: the intervals over which it heads for one constant target, which the metrics
use to find steady state, overshoot and settling.
"""
from __future__ import annotations

import inspect
import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.spec import Spec, check_value

from .errors import CoordinatorConfigError
from .reference_kernels import NO_PIECES, P2P, PLAIN, SQUARE, STEP, ReferenceView, base_sample, base_target, positions


@dataclass(frozen=True)
class Segment:
    """The reference heads for ``target_m`` from ``start_s`` to ``end_s`` (s); the move
    towards it starts at ``start_s`` from ``from_m``."""

    start_s: float
    end_s: float
    from_m: float
    target_m: float


#: What each kind of reference takes (written once: the constructors' checks, the scenario
#: validation and the scenario reference in doc/ read it).
SPECS: dict[str, dict[str, Spec]] = {
    'square': {'amplitude_m': Spec('m', 1e-6, 10.0, 'r = +-amplitude (the paper: 30 mm)'),
               'frequency_hz': Spec('Hz', 1e-3, 100.0, 'square-wave frequency (the paper: 0.2 Hz)')},
    'step': {'amplitude_m': Spec('m', -10.0, 10.0, 'r from time_s on'),
             'time_s': Spec('s', 0.0, 1e6, 'when r steps from 0 to amplitude_m')},
    'p2p': {'amplitude_m': Spec('m', 1e-6, 10.0, 'targets +-amplitude, as the square wave'),
            'frequency_hz': Spec('Hz', 1e-3, 100.0, 'frequency of the targets'),
            'move_time_s': Spec('s', 1e-3, 500.0, 'duration of each minimum-jerk move (at most half a period)')},
}


def _params(amplitude_m: float, half_period_s: float = math.inf, time_s: float = 0.0,
            move_time_s: float = math.inf) -> np.ndarray:
    """A base reference's numbers in the order of :data:`.reference_kernels.PARAMS`."""
    return np.array([amplitude_m, half_period_s, time_s, move_time_s])


def _plain_view(kind: int, params: np.ndarray) -> ReferenceView:
    return ReferenceView(kind, params, PLAIN, NO_PIECES, 0, 0.0, math.inf, math.inf)


def _check(kind: str, name: str, value: float) -> float:
    return typing.cast(float, check_value(SPECS[kind][name], float, f'reference.{name}', value, CoordinatorConfigError))


class SquareWave:
    """r = +A for the first half of each period, -A for the second (the paper: 0.2 Hz, 30 mm).

    The axes start at 0, so the first step is A and every later one 2 A.
    """

    kind = 'square'

    def __init__(self, amplitude_m: float = 0.03, frequency_hz: float = 0.2) -> None:
        _check('square', 'amplitude_m', amplitude_m)
        _check('square', 'frequency_hz', frequency_hz)
        self.amplitude_m, self.frequency_hz = float(amplitude_m), float(frequency_hz)
        self.half_period_s = 0.5 / self.frequency_hz
        self.params = _params(self.amplitude_m, self.half_period_s)

    def target(self, t: float) -> float:
        """Where the axes are to come to rest at t s, m."""
        return base_target(SQUARE, self.params, float(t))

    def sample(self, t: float) -> tuple[float, float, float]:
        """(r m, dr/dt m/s, d2r/dt2 m/s^2) at t s."""
        return base_sample(SQUARE, self.params, float(t))

    def view(self) -> ReferenceView:
        """This reference as the compiled kernels take it (:mod:`.reference_kernels`)."""
        return _plain_view(SQUARE, self.params)

    def segments(self, duration_s: float) -> list[Segment]:
        out, start, previous = [], 0.0, 0.0
        while start < duration_s - 1e-9:
            end = min(start + self.half_period_s, duration_s)
            target = self.target(start)
            out.append(Segment(start, end, previous, target))
            previous, start = target, start + self.half_period_s
        return out


class Step:
    """r = 0 before ``time_s``, ``amplitude_m`` from then on."""

    kind = 'step'

    def __init__(self, amplitude_m: float = 0.03, time_s: float = 0.0) -> None:
        _check('step', 'amplitude_m', amplitude_m)
        _check('step', 'time_s', time_s)
        self.amplitude_m, self.time_s = float(amplitude_m), float(time_s)
        self.params = _params(self.amplitude_m, time_s=self.time_s)

    def target(self, t: float) -> float:
        """Where the axes are to come to rest at t s, m."""
        return base_target(STEP, self.params, float(t))

    def sample(self, t: float) -> tuple[float, float, float]:
        return base_sample(STEP, self.params, float(t))

    def view(self) -> ReferenceView:
        """This reference as the compiled kernels take it (:mod:`.reference_kernels`)."""
        return _plain_view(STEP, self.params)

    def segments(self, duration_s: float) -> list[Segment]:
        out = [] if self.time_s <= 0 else [Segment(0.0, min(self.time_s, duration_s), 0.0, 0.0)]
        if self.time_s < duration_s:
            out.append(Segment(self.time_s, duration_s, 0.0, self.amplitude_m))
        return out


class PointToPoint:
    """The square wave's targets reached by minimum-jerk moves of ``move_time_s``.

    Each move follows r = r0 + (r1 - r0)(10 u^3 - 15 u^4 + 6 u^5), u = (t - t0) / move_time,
    so velocity and acceleration are continuous and the loops need not saturate.
    """

    kind = 'p2p'

    def __init__(self, amplitude_m: float = 0.03, frequency_hz: float = 0.2, move_time_s: float = 0.2) -> None:
        self._square = SquareWave(amplitude_m, frequency_hz)
        _check('p2p', 'move_time_s', move_time_s)
        if move_time_s > self._square.half_period_s:
            raise CoordinatorConfigError(f'reference.move_time_s = {move_time_s!r} is longer than half a period '
                                         f'({self._square.half_period_s:g} s)')
        self.move_time_s = float(move_time_s)
        self.params = _params(self._square.amplitude_m, self._square.half_period_s, move_time_s=self.move_time_s)

    def target(self, t: float) -> float:
        """Where the current move ends (the square wave's value), m."""
        return base_target(P2P, self.params, float(t))

    def sample(self, t: float) -> tuple[float, float, float]:
        return base_sample(P2P, self.params, float(t))

    def view(self) -> ReferenceView:
        """This reference as the compiled kernels take it (:mod:`.reference_kernels`)."""
        return _plain_view(P2P, self.params)

    def segments(self, duration_s: float) -> list[Segment]:
        return self._square.segments(duration_s)


Reference = SquareWave | Step | PointToPoint
REFERENCE_KINDS: dict[str, Callable[..., Reference]] = {'square': SquareWave, 'step': Step, 'p2p': PointToPoint}


#: Defaults of the ``reference.*`` parameters: the paper's 0.2 Hz, 30 mm square wave.
PARAMETER_DEFAULTS = {'kind': 'square', 'amplitude_m': 0.03, 'frequency_hz': 0.2, 'move_time_s': 0.2, 'time_s': 0.0}


def reference_fields(purpose: str = '') -> dict[str, tuple[object, str, float | None, float | None]]:
    """The ``reference.*`` parameters as the nodes declare them (every node that builds r(t)
    declares the same ones: the coordinator, and each axis for its own copy): per field its
    default, description (``purpose`` opens the kind's) and the widest range over the kinds
    that take it, from :data:`SPECS` (each kind's own range is checked when it is built)."""
    fields: dict[str, tuple[object, str, float | None, float | None]] = {
        'kind': (PARAMETER_DEFAULTS['kind'], f'{purpose}one of {", ".join(REFERENCE_KINDS)}', None, None)}
    for name in ('amplitude_m', 'frequency_hz', 'move_time_s', 'time_s'):
        takers = {kind: s[name] for kind, s in SPECS.items() if name in s}
        low = min(typing.cast(float, s.low) for s in takers.values())         # every one is bounded
        high = max(typing.cast(float, s.high) for s in takers.values())
        text = '; '.join(f'{kind}: {s.description}' for kind, s in takers.items())
        unit = next(iter(takers.values())).unit
        fields[name] = (PARAMETER_DEFAULTS[name], f'{text}, {unit}', low, high)
    return fields


def reference_from(values: dict[str, object]) -> Reference:
    """The reference the ``reference.*`` parameter values describe (see :func:`reference_fields`)."""
    return make_reference(str(values['kind']), {k: v for k, v in values.items() if k != 'kind'})


def make_reference(kind: str, values: Mapping[str, object]) -> Reference:
    """The reference of ``kind`` from the fields it takes among ``values`` (others ignored):
    how the coordinator and the axes (their own copy, for when the coordinator is lost)
    build the same r(t) from the same parameters."""
    if kind not in REFERENCE_KINDS:
        raise CoordinatorConfigError(f'reference.kind = {kind!r}; allowed: {", ".join(REFERENCE_KINDS)}')
    wanted = inspect.signature(REFERENCE_KINDS[kind]).parameters
    return REFERENCE_KINDS[kind](**{k: v for k, v in values.items() if k in wanted})


def plain_positions(reference: Reference, times_s: np.ndarray) -> np.ndarray:
    """r (m) of a plain (unshaped) ``reference`` at every one of ``times_s`` (s), in one
    kernel call (:func:`.reference_kernels.positions`): the values its ``sample`` gives one
    by one, which a run's metrics judge the axes against."""
    view = reference.view()
    if view.shape != PLAIN:
        raise CoordinatorConfigError(f'plain_positions: a plain reference is needed, not a shaped '
                                     f'{type(reference).__name__}')
    times = np.ascontiguousarray(times_s, dtype=np.float64)
    out = np.empty(times.shape[0])
    positions(view.kind, view.params, times, out)
    return out
