"""The paper's Mamdani fuzzy gain schedule (section 3.2, Figs. 4-5, Eq. 20), over N axes.

Inputs per axis, each normalised to the universe [-1, 1]:

* ``error``: distance to the reference position, |d_i| / error_scale mapped to [-1, 1]
  (-1: on it, +1: at least error_scale away). d_i = U_0 - y_i with U_0 the reference
  position the axis is to come to rest at (the paper's input "reference position U_0"):
  the plain square wave, also where the coordinator shapes its steps into synchronised
  moves (:meth:`pmlsm_coordinator.coupling.Coordinator.update`, ``target_m``), so the
  input is large through a whole move and small at rest;
* ``mass``: (M_i - M_ref,i) / (span * M_ref,i), clipped (-1: light, +1: heavy);
* ``friction``: (B_i - B_ref,i) / (span * B_ref,i), clipped (-1: low, +1: high).

M_ref,i and B_ref,i are axis i's own nominal values (``relative_to: nominal``: the
identified values measure how the motor has changed, the paper's "system variations"), or
the means of the nominal values over the axes (``relative_to: mean``: the motors compared
with one another).

Three triangular sets on every universe (Fig. 5): NB = (-1, -1, 0), Z0 = (-1, 0, 1),
PB = (0, 1, 1). The paper states its three rules for the "small" case only. Rule 1 is
completed over its input's three sets, so every input value fires some rule; rules 2 and
3 are modifiers that fire only where the motor differs from its reference values (no rule
for their Z0):

1. near the reference the gain is smaller: error NB -> NB, Z0 -> Z0, PB -> PB;
2. a smaller mass gets a bigger gain: mass NB -> PB, PB -> NB;
3. a smaller friction raises the gain: friction NB -> PB, PB -> NB. The paper's "to an
   appropriate small value" is the rule's degree (1 only at half the nominal friction);
   concluding Z0 instead raised the gain at rest but lowered it in a move (max aggregation
   pulls the centroid towards Z0 from either side).

Why no Z0 -> Z0 for the modifiers: with it every nominal axis fired Z0 at full degree, the
max aggregate held the middle of the output universe, and the crisp output never exceeded
5/24: on the bench the gain stayed between 1.2 at rest and 1.8 during moves of a
[0.5, 2.5] range, so rule 1 could make it neither small at rest nor large in a move.

Mamdani inference: each rule clips its output set at its firing degree (min), the clipped
sets are combined by max, and the crisp output is the centre of gravity (Eq. 20) of that
aggregate, computed exactly for its piecewise-linear interpolation on a uniform grid of the
output universe (the same rule as scikit-fuzzy's ``centroid``). The output v0 lies in
[-2/3, 2/3] (the centroids of NB and PB alone, reached on the reference and far from it
with nominal mass and friction); it maps linearly onto [gain_min, gain_max], so v0 = 0
gives their midpoint.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pmlsm_msgs_py.core.spec import check_fields, param

from .errors import CoordinatorConfigError
from . import kernels

SETS = ('NB', 'Z0', 'PB')
#: For each input, the output set each of its input sets (NB, Z0, PB) concludes (None: no rule).
RULES: dict[str, tuple[str | None, str | None, str | None]] = {
    'error': ('NB', 'Z0', 'PB'),
    'mass': ('PB', None, 'NB'),
    'friction': ('PB', None, 'NB'),
}
OUTPUT_RANGE = (-2.0 / 3.0, 2.0 / 3.0)


def rule_list() -> list[tuple[str, str, str]]:
    """The rules that exist, as (input, input set, output set): 7 of the 9 (input, set) pairs."""
    return [(name, in_set, out_set) for name, outs in RULES.items() for in_set, out_set in zip(SETS, outs)
            if out_set is not None]


#: What an axis's identified M and B are compared with: its own nominal values, or the means
#: of the nominal values over the axes.
RELATIVE_TO = ('nominal', 'mean')


def triangle_memberships(x: np.ndarray) -> np.ndarray:
    """Degrees of NB, Z0, PB for values on [-1, 1]; shape x.shape + (3,)."""
    x = np.minimum(np.maximum(x, -1.0), 1.0)
    out = np.empty(np.shape(x) + (3,))
    np.maximum(-x, 0.0, out=out[..., 0])
    np.subtract(1.0, np.abs(x), out=out[..., 1])
    np.maximum(x, 0.0, out=out[..., 2])
    return out


@dataclass(frozen=True)
class FuzzyScheduleConfig:
    """Scaling of the schedule's inputs and output.

    Attributes:
        error_scale_m: distance to the reference position at and beyond which it is "far"
            (+1), m.
        mass_span: relative mass deviation that maps to +-1 (0.3 = +-30 %).
        friction_span: relative friction deviation that maps to +-1.
        gain_min, gain_max: coupling gain multipliers at the output's extremes.
        resolution: points of the output universe grid for the centroid.
        relative_to: ``nominal`` (each axis's identified M, B against its own nominal
            values) or ``mean`` (against the means of the nominal values over the axes).
    """

    error_scale_m: float = param(1e-3, 'm', 0.0, 10.0, 'distance to the reference position at and beyond '
                                 'which it is "far" (+1)', open_low=True)
    mass_span: float = param(0.3, '', 0.0, 10.0, 'relative mass deviation that maps to +-1 (0.3: +-30 %)',
                             open_low=True)
    friction_span: float = param(0.5, '', 0.0, 10.0, 'relative friction deviation that maps to +-1',
                                 open_low=True)
    gain_min: float = param(0.5, '', 0.0, 100.0, 'coupling gain multiplier at the low end of the output')
    gain_max: float = param(3.0, '', 0.0, 100.0, 'coupling gain multiplier at the high end (>= gain_min)')
    resolution: int = param(201, 'points', 11, 100_001, 'points of the output universe grid for the centroid')
    relative_to: str = param('nominal', description='estimates against each axis\'s own nominal values, or '
                             'against their mean over the axes', choices=RELATIVE_TO)

    def __post_init__(self) -> None:
        check_fields(self, 'fuzzy', CoordinatorConfigError)
        if not self.gain_min <= self.gain_max:
            raise CoordinatorConfigError(
                f'fuzzy.gain_min = {self.gain_min!r}, gain_max = {self.gain_max!r}: need 0 <= gain_min <= gain_max')


class MamdaniGainSchedule:
    """Gain multiplier per axis from (error, mass, friction) by the rules above."""

    def __init__(self, config: FuzzyScheduleConfig | None = None) -> None:
        self.config = cfg = config or FuzzyScheduleConfig()
        self.universe = np.linspace(-1.0, 1.0, cfg.resolution)
        self.output_sets = np.ascontiguousarray(triangle_memberships(self.universe).T)   # (3, R)
        index = {name: i for i, name in enumerate(SETS)}
        # conclusion[input, input set] -> index of the output set it concludes, -1 for no rule.
        self.conclusion = np.array([[-1 if c is None else index[c] for c in RULES[k]]
                                     for k in ('error', 'mass', 'friction')])
        h = self.universe[1] - self.universe[0]
        x0, x1 = self.universe[:-1], self.universe[1:]
        self.area_weights = np.full(cfg.resolution, h)                            # trapezoid weights
        self.area_weights[[0, -1]] = h / 2.0
        # Exact moment of the piecewise-linear interpolant: per segment h/6 [y0 (2x0 + x1) + y1 (x0 + 2x1)].
        moment = np.zeros(cfg.resolution)
        moment[:-1] += h / 6.0 * (2 * x0 + x1)
        moment[1:] += h / 6.0 * (x0 + 2 * x1)
        self.moment_weights = moment

    def normalise(self, error_m: np.ndarray, mass_kg: np.ndarray, friction_Nspm: np.ndarray,
                  mass_ref_kg: np.ndarray, friction_ref_Nspm: np.ndarray) -> np.ndarray:
        """The three normalised inputs, shape (N, 3), each in [-1, 1]."""
        cfg = self.config
        f64 = np.float64
        error = np.asarray(error_m, dtype=f64).reshape(-1)
        n = error.size
        out = np.empty((n, 3))
        mass, friction, mass_ref, friction_ref = (np.broadcast_to(np.asarray(v, dtype=f64), (n,)).copy()
                                                  for v in (mass_kg, friction_Nspm, mass_ref_kg, friction_ref_Nspm))
        kernels.normalise(error, mass, friction, mass_ref, friction_ref,
                          cfg.error_scale_m, cfg.mass_span, cfg.friction_span, out)
        return out

    def infer(self, inputs: np.ndarray) -> np.ndarray:
        """Crisp output v0 in [-2/3, 2/3] per axis from normalised inputs of shape (N, 3)."""
        x = np.ascontiguousarray(inputs, dtype=np.float64)
        out = np.empty(x.shape[0])
        kernels.mamdani_centroid(x, self.conclusion, self.output_sets, self.area_weights, self.moment_weights, out)
        return out

    def gains_for(self, error_m: np.ndarray, mass_kg: np.ndarray, friction_Nspm: np.ndarray,
                  mass_ref_kg: np.ndarray, friction_ref_Nspm: np.ndarray) -> np.ndarray:
        """``gain(normalise(...))`` in one pass: the gain multiplier of every axis."""
        cfg = self.config
        out = np.empty(np.shape(error_m)[0])
        kernels.scheduled_gains(error_m, mass_kg, friction_Nspm, mass_ref_kg, friction_ref_Nspm,
                                np.array(schedule_scaling(cfg)), self.conclusion, self.output_sets, self.area_weights,
                                self.moment_weights, out)
        return out

    def gain(self, inputs: np.ndarray) -> np.ndarray:
        """Coupling gain multiplier per axis, in [gain_min, gain_max]."""
        cfg = self.config
        v0 = self.infer(inputs)
        kernels.to_gain(v0, OUTPUT_RANGE[0], OUTPUT_RANGE[1], cfg.gain_min, cfg.gain_max)
        return v0


def schedule_scaling(cfg: FuzzyScheduleConfig) -> list[float]:
    """The schedule's entries of :data:`.kernels.SETTINGS`, in its order (its first seven):
    error scale (m), mass and friction spans, the crisp output range, the gain range."""
    return [cfg.error_scale_m, cfg.mass_span, cfg.friction_span, OUTPUT_RANGE[0], OUTPUT_RANGE[1], cfg.gain_min,
            cfg.gain_max]
