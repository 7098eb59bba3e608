"""Scenario files and the in-process engine (pmlsm_sim.bench.scenario, .engine).

* Every shipped scenario (builtin_scenarios()) loads and validates.
* Malformed files raise ScenarioError whose message names the offending field.
* Determinism: two runs of paper-noload-vgacc give bit-identical traces.
* The paper's cases (no load / spring x acc / vgacc, 5 s) track: steady-state max |e| <= 3 um
  on every axis and every axis settles (settling_ms not None). The figures are printed
  (pytest -s) and carried in the assertion messages.
"""
from __future__ import annotations

import dataclasses
import textwrap

import numpy as np
import pytest

from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import ScenarioError, builtin_scenarios, load_scenario, scenario_from_dict
from pmlsm_sim.loads import RandomLoad, SpringLoad

PAPER_CASES = ['paper-noload-acc', 'paper-noload-vgacc', 'paper-spring-acc', 'paper-spring-vgacc']

BASE = textwrap.dedent('''\
    name: test-case
    duration_s: 1.0
    axes: 3
    reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
    strategy: vgacc
    ''')


def test_builtin_scenarios_all_load():
    shipped = builtin_scenarios()
    assert set(PAPER_CASES) <= set(shipped)
    assert len(shipped) >= 10
    for name, path in shipped.items():
        sc = load_scenario(name)
        assert sc.name == name, f'{path}: name {sc.name!r} differs from the file name'
        assert len(sc.motors) == sc.axes == len(sc.loads)
        sc.make_reference()


def test_paper_spring_case_has_the_papers_spring_and_random_load():
    sc = load_scenario('paper-spring-vgacc')
    assert all(loads == [SpringLoad(10_000.0, 0.0), RandomLoad(0.0, 2.0, 1)] for loads in sc.loads)
    assert sc.strategy == 'vgacc' and sc.controller == 'smc'
    assert sc.reference == {'kind': 'square', 'amplitude_m': 0.03, 'frequency_hz': 0.2}


def test_overrides_apply():
    sc = load_scenario('paper-noload-vgacc', {'duration_s': 2.0, 'axes': 5, 'seed': 7})
    assert (sc.duration_s, sc.axes, sc.seed, len(sc.motors)) == (2.0, 5, 7, 5)


def _write(tmp_path, text: str):
    path = tmp_path / 'case.yaml'
    path.write_text(text)
    return path


def test_valid_base_file_loads(tmp_path):
    sc = load_scenario(str(_write(tmp_path, BASE)))
    assert sc.name == 'test-case' and sc.duration_s == 1.0


@pytest.mark.parametrize('text,field', [
    (BASE + 'colour: blue\n', r'colour: unknown field'),
    (BASE.replace('kind: square', 'kind: sqare'), r"reference\.kind = 'sqare'"),
    (BASE + 'loads:\n  axis4: [{kind: spring, stiffness_Npm: 1.0e4}]\n', r'loads\.axis4: unknown axis'),
    (BASE + 'loads:\n  axs1: [{kind: spring, stiffness_Npm: 1.0e4}]\n', r'loads\.axs1: unknown axis'),
    (BASE.replace('strategy: vgacc', 'strategy: vgac'), r"strategy = 'vgac'"),
    (BASE.replace('duration_s: 1.0', 'duration_s: -5.0'), r'duration_s = -5\.0 is outside'),
    (BASE + 'motors: [{mass_kg: -5.0}]\n', r'motors\[0\].*mass_kg'),
    (BASE + 'motors: [{}, {mass_kgs: 5.0}]\n', r'motors\[1\]\.mass_kgs: unknown field'),
    (BASE + 'loads:\n  all: [{kind: sprung}]\n', r'loads\.all\[0\]\.kind'),
    (BASE + 'loads:\n  all: [{kind: spring, stiffnes_Npm: 1.0}]\n', r'loads\.all\[0\]\.stiffnes_Npm: unknown field'),
    (BASE + 'smc: {natural_frequency_radps: fast}\n',
     r"smc\.natural_frequency_radps = 'fast': expected a finite number in \[0\.1, 10000\] rad/s"),
    (BASE + 'coupling: {kp: -1.0}\n', r'coupling.*kp'),
    (BASE + 'controller: lqr\n', r"controller = 'lqr'"),
    (BASE + 'reference_kind: square\n', r'reference_kind: unknown field'),
    (BASE.replace('amplitude_m: 0.03', 'amplitude: 0.03'), r'reference\.amplitude: unknown field'),
    (BASE.replace('axes: 3', 'axes: 2.5'), r'axes = 2\.5: expected an integer in \[2, 1000\]'),
    (BASE + 'identification: {forgeting: 0.99}\n', r'identification\.forgeting: unknown field'),
    (BASE.replace('name: test-case', 'name: ""'), r'name'),
])
def test_bad_file_names_the_field(tmp_path, text, field):
    with pytest.raises(ScenarioError, match=field):
        load_scenario(str(_write(tmp_path, text)))


def test_not_yaml_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(str(_write(tmp_path, 'name: [unclosed\n')))
    with pytest.raises(ScenarioError, match='no such file'):
        load_scenario(str(tmp_path / 'absent.yaml'))
    with pytest.raises(ScenarioError, match='top level'):
        scenario_from_dict(['name', 'x'])


def test_engine_is_deterministic():
    runs = [Engine(load_scenario('paper-noload-vgacc', {'duration_s': 3.0})).run() for _ in range(2)]
    a, b = runs[0].trace, runs[1].trace
    for f in dataclasses.fields(a):
        assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), f.name
    assert a.t.size == 3000 and np.ptp(a.position) > 0.05      # it did run the square wave
    assert runs[0].metrics['axes'] == runs[1].metrics['axes']


def test_engine_random_load_is_seeded():
    a = Engine(load_scenario('paper-random-vgacc', {'duration_s': 0.5})).run().trace
    b = Engine(load_scenario('paper-random-vgacc', {'duration_s': 0.5})).run().trace
    c = Engine(load_scenario('paper-random-vgacc', {'duration_s': 0.5, 'seed': 2})).run().trace
    assert np.array_equal(a.true_position, b.true_position)
    assert not np.array_equal(a.true_position, c.true_position)


def test_engine_models_the_one_sample_coordinator_delay():
    """compensation[k] is what the coordinator computed at sample k - 1 (0 at k = 0)."""
    trace = Engine(load_scenario('paper-noload-acc', {'duration_s': 0.3})).run().trace
    assert np.all(trace.compensation[0] == 0.0)
    assert np.abs(trace.compensation).max() > 0.0


def _ms(value):
    return 'never' if value is None else f'{value:.0f} ms'


@pytest.mark.parametrize('name', PAPER_CASES)
def test_paper_cases_track(name):
    result = Engine(load_scenario(name, {'duration_s': 5.0})).run()
    axes = result.metrics['axes']
    figures = ', '.join(
        f"{a['name']}: ss max|e| {a['ss_max_abs_e_um']:.2f} um, ss max|E| {a['ss_max_abs_E_um']:.2f} um, "
        f"peak|E| {a['peak_abs_E_um']:.0f} um, overshoot {a['overshoot_um']:.1f} um, settling {_ms(a['settling_ms'])}, "
        f"M_hat {a['M_hat_kg']:.3f} kg"
        for a in axes)
    print(f'\n{name}: {figures}; saturated samples {result.extra["saturated_samples"]}')
    for a in axes:
        assert a['ss_max_abs_e_um'] is not None and a['ss_max_abs_e_um'] <= 3.0, f'{name}: {figures}'
        assert a['settling_ms'] is not None, f'{name}: {figures}'
        assert a['ss_max_abs_E_um'] <= 6.0, f'{name}: {figures}'


def test_compensation_acts_one_sample_late():
    """Replaying the coordinator offline over the recorded positions: the compensation the
    axes used at sample k is the one computed from sample k-1, not from sample k."""
    from pmlsm_coordinator.coupling import Coordinator
    from pmlsm_sim.bench.engine import coordinator_config, setpoint_reference
    sc = load_scenario('paper-noload-acc', {'duration_s': 0.3})
    result = Engine(sc).run()
    tr = result.trace
    nominal_m = np.array([m.mass_kg for m in sc.nominal_motors])
    nominal_b = np.array([m.viscous_friction_Nspm for m in sc.nominal_motors])
    replay = Coordinator(coordinator_config(sc), nominal_m, nominal_b)
    moves = setpoint_reference(sc)           # acc plans from the catalogue masses: the engine's moves
    computed = []
    for k in range(len(tr.t)):
        r, _, accel = moves.sample(k * sc.sample_time_s)
        assert r == tr.reference[k]
        computed.append(replay.update(k * sc.sample_time_s, sc.sample_time_s, r, tr.position[k],
                                      target_m=0.03, reference_accel_mps2=accel).copy())
    computed = np.array(computed)
    assert np.array_equal(tr.compensation[0], np.zeros(3))
    assert np.array_equal(tr.compensation[1:], computed[:-1])
    assert not np.array_equal(tr.compensation[1:], computed[1:])


def test_identifier_converges_on_the_bench_and_rearms_after_a_payload():
    # Seed 1: axes 1-2 freeze during the second move (about 2.56 s), axis 3 during the third (5.01 s).
    free = Engine(load_scenario('paper-noload-vgacc', {'duration_s': 5.5})).run()
    assert free.trace.converged[-1].all(), 'free movers: no convergence within three moves'
    true_m = np.array([4.6, 5.2, 5.9])
    m_err = free.trace.mass_hat[-1] / true_m - 1.0
    print('free movers: M error (%)', np.round(100 * m_err, 2), 'B', free.trace.friction_hat[-1])
    assert np.all(np.abs(m_err) < 0.03)
    payload = Engine(load_scenario('payload-vgacc')).run()
    print('payload: rearms', payload.extra['identifier_rearms'], 'M', payload.trace.mass_hat[-1])
    assert payload.extra['identifier_rearms'] == [0, 1, 0]
    assert payload.trace.converged[-1].all()
    assert abs(payload.trace.mass_hat[-1][1] / 7.0 - 1.0) < 0.03
