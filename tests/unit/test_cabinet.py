"""The drive cabinet as the sim's parameters (:mod:`pmlsm_sim.cabinet`): the parameters the
launcher writes give back the scenario's cabinet exactly, and a bad one is refused by name."""
from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from pmlsm_sim.bench.scenario import builtin_scenarios, load_scenario, scenario_from_dict
from pmlsm_sim.cabinet import CabinetError, cabinet_from, cabinet_parameters, declarations
from pmlsm_sim.loads import MassChange, RandomLoad, SpringLoad, StepLoad


@pytest.mark.parametrize('name', sorted(builtin_scenarios()))
def test_every_shipped_cabinet_comes_back_from_its_parameters(name):
    cabinet = load_scenario(name).cabinet()
    params = cabinet_parameters(cabinet)
    assert cabinet_from(params['axes'], params) == cabinet


_LOADS = st.one_of(
    st.builds(SpringLoad, st.floats(0, 1e5), st.floats(-1, 1)),
    st.builds(RandomLoad, st.floats(-10, 10), st.floats(0, 10), st.integers(0, 2**32 - 1)),
    st.builds(StepLoad, st.floats(0, 10), st.floats(-100, 100), st.floats(0, 10)),
    st.builds(MassChange, st.floats(0, 10), st.floats(1, 20)))


@settings(max_examples=60, deadline=None)
@given(loads=st.lists(st.lists(_LOADS, max_size=5), min_size=3, max_size=3))
def test_loads_keep_their_kind_order_and_values(loads):
    """Mixed kinds on one axis come back in the file's order (the force sum's order, so the
    sim's loads are the engine's bit for bit)."""
    sc = load_scenario('paper-noload-vgacc')
    sc.loads = [list(a) for a in loads]
    cabinet = sc.cabinet()
    params = cabinet_parameters(cabinet)
    assert all(v != [] for v in params.values())            # a parameter file cannot hold []
    back = cabinet_from(params['axes'], params)
    assert back.loads == cabinet.loads


def _params():
    return cabinet_parameters(load_scenario('paper-random-vgacc').cabinet())


@pytest.mark.parametrize('name, value, message', [
    ('motors.mass_kg', [4.6, -1.0, 5.9], 'motors.mass_kg[1] = -1.0 is outside the allowed range [0.05, 1000] kg'),
    ('motors.mass_kg', [4.6, 5.2], 'motors.mass_kg: 2 values for 3 axes'),
    ('drive_models.force_constant_NpA', [48.0, float('nan'), 52.0], 'drive_models.force_constant_NpA[1] = nan'),
    ('current_loop.rate_hz', 10.0, 'current_loop.rate_hz = 10.0 is outside the allowed range [1000, 1000000] Hz'),
    ('encoder.resolution_m', 0.0, 'encoder.resolution_m = 0.0 is outside'),
    ('loads.axis2.kinds', ['random', 'magnet'], "loads.axis2.kinds: 'magnet' is not a load kind"),
    ('loads.axis2.random.variance_N2', [2.0, 2.0], 'loads.axis2.random.variance_N2: 2 values for 1 random load'),
    ('loads.axis3.random.variance_N2', [-2.0], 'loads.axis3.random.variance_N2[0] = -2.0 is outside'),
    ('axes', ['axis1', 'axis1', 'axis3'], 'expected distinct, non-empty axis names'),
])
def test_a_bad_parameter_is_refused_by_name(name, value, message):
    params = _params()
    params[name] = value
    with pytest.raises(CabinetError) as err:
        cabinet_from(params['axes'], params)
    assert message in str(err.value)


def test_a_required_load_field_that_is_missing_is_named():
    params = _params()
    params['loads.axis1.kinds'] = ['random', 'step']
    with pytest.raises(CabinetError, match=r'loads\.axis1\.step\.time_s: missing'):
        cabinet_from(params['axes'], params)


def test_the_defaults_are_the_paper_bench():
    """``ros2 run pmlsm_sim sim_node`` with no parameters simulates the paper's three motors."""
    values = {name: default for name, (default, _) in declarations(['axis1', 'axis2', 'axis3']).items()}
    cabinet = cabinet_from(['axis1', 'axis2', 'axis3'], values)
    bench = scenario_from_dict({'name': 'x'}).cabinet()
    assert cabinet.motors == bench.motors and cabinet.loads == ((), (), ())
