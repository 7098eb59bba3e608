"""MamdaniGainSchedule (pmlsm_coordinator.fuzzy) against scikit-fuzzy and hand values.

* skfuzzy's low-level API (interp_membership, fmin/fmax, defuzz(..., 'centroid')) on the same
  201-point universe, the same trimf sets and the 7 single-antecedent rules of
  pmlsm_coordinator.fuzzy.rule_list(): must agree to 1e-12 (same aggregate on the same grid).
* skfuzzy.control (Antecedent/Consequent/Rule/ControlSystemSimulation): agrees to 5e-5 only,
  because it upsamples the output universe at the points where each term is cut (and not
  where two clipped terms cross), i.e. it integrates a slightly different polyline; the
  difference is the O(h^2) discretisation of the centroid (h = 0.01, h^2 = 1e-4). Measured: 2.3e-5
  (7.6e-6 with the earlier rule base, whose aggregates had fewer kinks).
* Hand-derived values (centroids of max(Z0, PB) etc. integrated by hand).
* Monotonicity (hypothesis): non-increasing in mass and in friction everywhere;
  non-decreasing in error while the two modifiers push the same way (mass and friction
  inputs both <= 0 or both >= 0), not when they oppose (xfail documents the counterexample).
* The output range (all of [-2/3, 2/3]: the gain spans [gain_min, gain_max]), gain bounds,
  and config validation.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skfuzzy as fuzz
from pmlsm_coordinator.errors import CoordinatorConfigError
from pmlsm_coordinator.fuzzy import SETS, FuzzyScheduleConfig, MamdaniGainSchedule, rule_list, triangle_memberships

UNIVERSE = np.linspace(-1.0, 1.0, 201)
TRIMF = {'NB': [-1.0, -1.0, 0.0], 'Z0': [-1.0, 0.0, 1.0], 'PB': [0.0, 1.0, 1.0]}
INPUTS = ('error', 'mass', 'friction')


@pytest.fixture(scope='module')
def random_inputs() -> np.ndarray:
    return np.random.default_rng(2021).uniform(-1.0, 1.0, (200, 3))


@pytest.fixture(scope='module')
def schedule() -> MamdaniGainSchedule:
    return MamdaniGainSchedule()


def _skfuzzy_low_level(x: np.ndarray) -> float:
    mfs = {s: fuzz.trimf(UNIVERSE, TRIMF[s]) for s in SETS}
    level = {s: 0.0 for s in SETS}
    value = dict(zip(INPUTS, x))
    for name, in_set, out_set in rule_list():
        level[out_set] = max(level[out_set], float(fuzz.interp_membership(UNIVERSE, mfs[in_set], value[name])))
    aggregate = np.zeros_like(UNIVERSE)
    for s in SETS:
        aggregate = np.fmax(aggregate, np.fmin(level[s], mfs[s]))
    return float(fuzz.defuzz(UNIVERSE, aggregate, 'centroid'))


def test_matches_skfuzzy_low_level_api(schedule, random_inputs):
    ours = schedule.infer(random_inputs)
    ref = np.array([_skfuzzy_low_level(x) for x in random_inputs])
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)
    assert np.ptp(ref) > 0.3           # the inputs do exercise the output range


@pytest.mark.filterwarnings('ignore::DeprecationWarning')
def test_matches_skfuzzy_control(schedule, random_inputs):
    pytest.importorskip('networkx', reason='skfuzzy.control needs networkx (not declared by scikit-fuzzy 0.5.0)')
    from skfuzzy import control as ctrl
    antecedents = {name: ctrl.Antecedent(UNIVERSE, name) for name in INPUTS}
    gain = ctrl.Consequent(UNIVERSE, 'gain', defuzzify_method='centroid')
    for var in (*antecedents.values(), gain):
        for s in SETS:
            var[s] = fuzz.trimf(UNIVERSE, TRIMF[s])
    rules = [ctrl.Rule(antecedents[name][in_set], gain[out_set]) for name, in_set, out_set in rule_list()]
    assert len(rules) == 7
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))
    ref = []
    for x in random_inputs:
        for name, value in zip(INPUTS, x):
            sim.input[name] = value
        sim.compute()
        ref.append(sim.output['gain'])
    ref = np.array(ref)
    ours = schedule.infer(random_inputs)
    diff = np.abs(ours - ref).max()
    assert diff < 5e-5, f'max |ours - skfuzzy.control| = {diff:.2e}'
    # And skfuzzy.control is the finer of the two polylines: both converge to the exact
    # centroid of the continuous aggregate (approximated here on a 100001-point grid).
    exact = MamdaniGainSchedule(FuzzyScheduleConfig(resolution=100_001)).infer(random_inputs)
    assert np.abs(ours - exact).max() < 5e-5 and np.abs(ref - exact).max() < 5e-5


def test_membership_functions_are_the_papers_triangles():
    x = np.array([-1.0, -0.5, 0.0, 0.25, 1.0, 3.0])
    expected = np.array([[1.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.0, 1.0, 0.0],
                         [0.0, 0.75, 0.25], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])   # clipped beyond +1
    np.testing.assert_allclose(triangle_memberships(x), expected)
    for s in SETS:
        np.testing.assert_allclose(triangle_memberships(UNIVERSE)[:, SETS.index(s)],
                                   fuzz.trimf(UNIVERSE, TRIMF[s]), atol=1e-15)


def test_hand_values(schedule):
    """Hand integration of the aggregate (then the linear map onto [gain_min, gain_max]).

    * all inputs 0: only Z0 fires (error Z0; the modifiers' Z0 conclude nothing) -> centroid
      of Z0 = 0 -> gain (0.5 + 3.0)/2 = 1.75.
    * error +1, others 0: only PB fires -> 2/3 -> gain_max. Error -1: only NB -> -2/3 -> gain_min.
    * mass -1 (light), error 0: Z0 (error) and PB (mass NB -> PB) at 1. max(Z0, PB):
      area = 1/2 (on [-1,0]) + 3/8 + 3/8 = 5/4; moment = -1/6 + 1/12 + 7/24 = 5/24 ->
      v0 = (5/24)/(5/4) = 1/6. Mass +1 (heavy): Z0 and NB, by symmetry -1/6.
    * friction -1 (low), error 0: Z0 (error) and PB (friction NB -> PB): 1/6. Friction +1: Z0
      and NB: -1/6.
    * error -1, mass +1, friction +1: only NB fires -> -2/3.
    * error -1, mass -1 (a light axis at rest): NB and PB at 1, symmetric -> 0.
    * error +1, friction -1 (low friction in a move): PB from both -> 2/3 (the rule raises,
      never lowers, the gain).
    """
    cases = np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, -1, 0], [0, 1, 0],
                      [0, 0, -1], [0, 0, 1], [-1, 1, 1], [-1, -1, 0], [1, 0, -1]], dtype=float)
    expected = np.array([0.0, 2 / 3, -2 / 3, 1 / 6, -1 / 6, 1 / 6, -1 / 6, -2 / 3, 0.0, 2 / 3])
    np.testing.assert_allclose(schedule.infer(cases), expected, rtol=0, atol=1e-12)
    gains = schedule.gain(cases)
    # v0 in [-2/3, 2/3] maps linearly onto [0.5, 3.0]: gain = 1.75 + 1.875 v0.
    np.testing.assert_allclose(gains, 1.75 + 1.875 * expected, atol=1e-12)
    assert gains[1] == pytest.approx(3.0, abs=1e-12) and gains[2] == pytest.approx(0.5, abs=1e-12)


def test_half_degrees_by_hand(schedule):
    """error 0.5 (Z0 0.5, PB 0.5), mass 0, friction 0: Z0 and PB both clipped at 0.5.

    max(min(Z0, 0.5), min(PB, 0.5)): the ramp 1 + x on [-1, -0.5], then 0.5 up to x = 1.
    Area: 1/8 + 0.5 * 3/2 = 7/8. Moment: int_(-1)^(-0.5) x (1 + x) dx = -1/12, plus
    0.5 * (1/2 - 1/8) = 3/16 -> 5/48; v0 = (5/48)/(7/8) = 5/42.
    """
    assert schedule.infer(np.array([[0.5, 0.0, 0.0]]))[0] == pytest.approx(5 / 42, abs=1e-12)


def test_normalise(schedule):
    inputs = schedule.normalise(np.array([0.0, 5e-4, -2e-3]), np.array([5.0, 6.5, 2.0]),
                                np.array([15.0, 7.5, 100.0]), np.full(3, 5.0), np.full(3, 15.0))
    expected = np.array([[-1.0, 0.0, 0.0],     # on the reference, nominal
                         [0.0, 1.0, -1.0],      # |e| = half the scale; M +30 % = +span; B -50 % = -span
                         [1.0, -1.0, 1.0]])     # clipped
    np.testing.assert_allclose(inputs, expected, atol=1e-12)


unit = st.floats(-1.0, 1.0)
non_negative = st.floats(0.0, 1.0)


@settings(deadline=None, derandomize=True, database=None, max_examples=300)
@given(e1=unit, e2=unit, m=non_negative, b=non_negative, sign=st.sampled_from([-1.0, 1.0]))
def test_gain_non_decreasing_in_error_while_the_modifiers_agree(schedule, e1, e2, m, b, sign):
    lo, hi = min(e1, e2), max(e1, e2)
    g = schedule.gain(np.array([[lo, sign * m, sign * b], [hi, sign * m, sign * b]]))
    assert g[1] >= g[0] - 1e-12


@settings(deadline=None, derandomize=True, database=None, max_examples=200)
@given(e=unit, m=unit, b1=unit, b2=unit)
def test_gain_non_increasing_in_friction(schedule, e, m, b1, b2):
    lo, hi = min(b1, b2), max(b1, b2)
    g = schedule.gain(np.array([[e, m, lo], [e, m, hi]]))
    assert g[1] <= g[0] + 1e-12


@settings(deadline=None, derandomize=True, database=None, max_examples=200)
@given(e=unit, m1=unit, m2=unit, b=unit)
def test_gain_non_increasing_in_mass(schedule, e, m1, m2, b):
    lo, hi = min(m1, m2), max(m1, m2)
    g = schedule.gain(np.array([[e, lo, b], [e, hi, b]]))
    assert g[1] <= g[0] + 1e-12


@pytest.mark.xfail(strict=True, reason=(
    'FINDING fuzzy.py RULES + max aggregation: where the modifiers oppose (a light mover with high '
    'friction: mass NB -> PB and friction PB -> NB both firing) the gain is not monotone in error, '
    'contrary to rule 1 of the docstring: infer([[-0.475, -1, 0.475]]) = 0.09970 > '
    'infer([[-0.45, -1, 0.475]]) = 0.09771 (more error, less gain); on an 81^3 grid the largest drop '
    'between any two errors is 0.0169 in v0 (0.032 in gain), e.g. [-0.525, 0.525, -1] -> 0.0853 '
    'against [0, 0.525, -1] -> 0.0685'))
def test_gain_monotone_in_error_with_high_friction(schedule):
    v = schedule.infer(np.array([[-0.475, -1.0, 0.475], [-0.45, -1.0, 0.475]]))
    assert v[1] >= v[0]


@settings(deadline=None, derandomize=True, database=None, max_examples=200)
@given(x=st.lists(unit, min_size=3, max_size=3),
       lo=st.floats(0.0, 5.0), span=st.floats(0.0, 5.0))
def test_gain_within_bounds(x, lo, span):
    sched = MamdaniGainSchedule(FuzzyScheduleConfig(gain_min=lo, gain_max=lo + span))
    v = sched.infer(np.array([x]))[0]
    assert -2 / 3 - 1e-12 <= v <= 2 / 3 + 1e-12
    g = sched.gain(np.array([x]))[0]
    assert lo - 1e-12 <= g <= lo + span + 1e-12
    assert g == pytest.approx(lo + span * (v + 2 / 3) / (4 / 3), abs=1e-9)


def test_output_spans_the_whole_range(schedule, random_inputs):
    """Far from the reference with nominal mass and friction only PB fires (2/3, gain_max);
    on it only NB (-2/3, gain_min): rule 1 alone spans the gain range, the modifiers move it
    inwards only where the motor differs from its reference values. On an 41^3 grid the
    output covers [-2/3, 2/3] and never leaves it."""
    assert schedule.gain(np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])) == pytest.approx([3.0, 0.5], abs=1e-12)
    grid = np.linspace(-1.0, 1.0, 41)
    cube = np.stack(np.meshgrid(grid, grid, grid, indexing='ij'), axis=-1).reshape(-1, 3)
    v = schedule.infer(cube)
    assert v.max() == pytest.approx(2 / 3, abs=1e-12) and v.min() == pytest.approx(-2 / 3, abs=1e-12)
    # A modifier away from nominal pulls a far axis's gain in: a heavy mover gets less.
    assert schedule.infer(np.array([[1.0, 0.5, 0.0]]))[0] < 2 / 3 - 0.05


@pytest.mark.parametrize('field,kwargs', [
    ('error_scale_m', {'error_scale_m': 0.0}),
    ('mass_span', {'mass_span': -0.1}),
    ('friction_span', {'friction_span': float('nan')}),
    ('gain_min', {'gain_min': 3.0, 'gain_max': 2.0}),
    ('gain_min', {'gain_min': -0.1}),
    ('resolution', {'resolution': 5}),
    ('resolution', {'resolution': 201.0}),
    ('relative_to', {'relative_to': 'median'}),
])
def test_bad_config_names_field(field, kwargs):
    with pytest.raises(CoordinatorConfigError, match=field):
        FuzzyScheduleConfig(**kwargs)
