"""``pmlsm tune`` (:mod:`pmlsm_sim.commands.tune`) on a small budget, serially: the search starts
from the untuned gains, refuses ringing candidates, keeps the constraint, is repeatable for
its seed, and writes a parameter file the engine takes back."""
from __future__ import annotations

import math

import pytest
import yaml

from pmlsm_sim.bench.errors import InputError
from pmlsm_sim.bench.params import scenario_with_parameters
from pmlsm_sim.bench.scenario import load_scenario
from pmlsm_sim.commands.tune import CONSTRAINED, TuneSettings, _evaluate, parameter_file, score, sections, tune, untuned

SMALL = TuneSettings('acc', trials=6, seeds=1, draws=1, duration_s=2.0, batch=3, seed=7)


@pytest.fixture(scope='module')
def result():
    return tune(SMALL, workers=1, progress=False)


def test_the_search_starts_from_the_untuned_gains_and_scores_them_on_every_case(result):
    assert result['trials'][0]['params'] == untuned(SMALL) == {'coupling.kp': 0.5, 'coupling.ki': 20.0}
    assert len(result['cases']) == 2 and len(result['trials']) == 6
    # The untuned figures are the worst of its cases, recomputed here one case at a time.
    source = load_scenario(SMALL.scenario).source
    rows = [_evaluate((source, SMALL.duration_s, seed, factors, untuned(SMALL)))
            for seed, factors in result['cases']]
    assert result['untuned']['figures'] == score(rows)


def test_the_best_candidate_meets_the_constraint_and_beats_or_equals_the_untuned(result):
    best, base = result['best'], result['untuned']['figures']
    assert best is not None and best['feasible'] and best['figures']['stable']
    assert best['figures'][CONSTRAINED] <= base[CONSTRAINED]
    assert best['figures']['peak_abs_E_um'] <= base['peak_abs_E_um']
    for t in result['trials']:
        assert t['feasible'] == (t['figures']['stable'] and t['figures'][CONSTRAINED] <= base[CONSTRAINED])


def test_the_front_is_exactly_the_stable_candidates_nobody_beats(result):
    stable = [t for t in result['trials'] if t['figures']['stable']]

    def beaten(t):
        a = t['figures']
        return any(o['figures']['peak_abs_E_um'] <= a['peak_abs_E_um'] and o['figures'][CONSTRAINED] <= a[CONSTRAINED]
                   and (o['figures']['peak_abs_E_um'], o['figures'][CONSTRAINED]) !=
                   (a['peak_abs_E_um'], a[CONSTRAINED]) for o in stable)
    assert {t['number'] for t in result['front']} == {t['number'] for t in stable if not beaten(t)}


def test_the_same_seed_gives_the_same_search(result):
    again = tune(SMALL, workers=1, progress=False)
    assert [t['params'] for t in again['trials']] == [t['params'] for t in result['trials']]
    assert [t['figures'] for t in again['trials']] == [t['figures'] for t in result['trials']]


def test_the_parameter_file_gives_the_engine_the_best_gains(result, tmp_path):
    path = tmp_path / 'tuned-params.yaml'
    path.write_text(yaml.safe_dump(parameter_file(result)))
    sc = scenario_with_parameters(load_scenario('paper-noload-acc'), path)
    best = result['best']['params']
    assert (sc.coupling.kp, sc.coupling.ki) == (best['coupling.kp'], best['coupling.ki'])
    assert sc.strategy == 'acc' and sc.coupling.kd == 0.0          # the rest as the scenario has it


def test_a_ringing_candidate_is_infeasible():
    """K_p = 3 with the ACC's K_i rings (steady-state max |e| of hundreds of um, never settles)."""
    row = _evaluate((load_scenario('paper-noload-acc').source, 3.0, 1, None, {'coupling.kp': 3.0, 'coupling.ki': 20.0}))
    assert not row['stable'] and row['ss_max_abs_e_um'] > 50.0 and math.isinf(row['settling_ms'])


def test_the_fuzzy_range_is_searched_as_a_valid_pair():
    out = sections({'coupling.kp': 1.0, 'coupling.ki': 5.0, 'fuzzy.gain_min': 0.4, 'fuzzy.gain_span': 1.5,
                    'fuzzy.error_scale_m': 1e-3})
    assert out == {'coupling': {'kp': 1.0, 'ki': 5.0},
                   'fuzzy': {'gain_min': 0.4, 'gain_max': 1.9, 'error_scale_m': 1e-3}}


def test_settings_refuse_what_cannot_be_tuned():
    with pytest.raises(InputError, match='tunable strategies are acc, vgacc'):
        TuneSettings('parallel')
    with pytest.raises(InputError, match='--objective'):
        TuneSettings('acc', objective='speed')


def test_a_parameter_file_the_engine_cannot_take_is_refused_by_name(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text(yaml.safe_dump({'axis1': {'ros__parameters': {'smc': {'damping': 1.2}}}}))
    with pytest.raises(InputError, match=r'smc\.\*: the engine runs one smc for every axis'):
        scenario_with_parameters(load_scenario('paper-noload-acc'), path)


def test_an_axis_quick_stop_is_not_taken_by_the_engine(tmp_path):
    """In the engine the scenario's quick stop is also the drives'; an axis parameter file's
    quick_stop would mean two things, so it is refused by name."""
    path = tmp_path / 'p.yaml'
    axes = ('axis1', 'axis2', 'axis3')
    path.write_text(yaml.safe_dump({a: {'ros__parameters': {'quick_stop': {'decel_mps2': 20.0}}} for a in axes}))
    with pytest.raises(InputError, match=r'axis1\.quick_stop: not a setting of the in-process engine'):
        scenario_with_parameters(load_scenario('paper-noload-acc'), path)
