"""The discrete loop check of a position law's gains (pmlsm_axis.stability): the gains every
shipped scenario uses settle, slow gains are stable, gains that are in range but too fast
for the sample time (issue 27: w T_s = 10) are refused, and what it refuses misbehaves in the
engine while what it takes does not (an independent check: the whole closed loop, plant
and drives)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pmlsm_axis.axis import AxisConfig
from pmlsm_axis.stability import loop_problem, verdict
from pmlsm_sim.bench.engine import Engine, axis_configs
from pmlsm_sim.bench.scenario import builtin_scenarios, load_scenario, scenario_from_dict

BASE = AxisConfig(nominal_mass_kg=4.6, nominal_friction_Nspm=12.0, force_constant_NpA=48.0)


def smc(**gains) -> AxisConfig:
    return dataclasses.replace(BASE, smc=dataclasses.replace(BASE.smc, **gains))


@pytest.mark.parametrize('name', sorted(builtin_scenarios()))
def test_every_shipped_scenario_s_gains_settle(name):
    sc = load_scenario(name)
    for config in axis_configs(sc):
        assert loop_problem(config, sc.sample_time_s) is None, (name, config.controller)


@pytest.mark.parametrize('gains', [{'natural_frequency_radps': 0.1}, {'natural_frequency_radps': 600.0},
                                   {'damping': 0.1}, {'damping': 5.0}, {'surface_slope_per_s': 0.0},
                                   {'reaching_rate_per_s': 0.0}, {'switching_force_N': 0.0}])
def test_slow_and_moderate_gains_are_stable(gains):
    assert loop_problem(smc(**gains), 1e-3) is None


@pytest.mark.parametrize('gains, what', [({'natural_frequency_radps': 1e4}, 'grows'),    # issue 27: w T_s = 10
                                         ({'natural_frequency_radps': 2000.0}, 'rings'),
                                         ({'damping': 10.0}, 'grows'),
                                         ({'reaching_rate_per_s': 1e5}, 'grows'),
                                         ({'surface_slope_per_s': 1e5}, 'grows')])
def test_gains_too_fast_for_the_sample_time_are_refused_with_figures(gains, what):
    problem = loop_problem(smc(**gains), 1e-3)
    assert problem is not None and 'does not settle at T_s = 1 ms' in problem and f'its error {what}' in problem
    # a tenth of the sample time takes w = 1e4 (w T_s = 1)
    if gains == {'natural_frequency_radps': 1e4}:
        assert loop_problem(smc(**gains), 1e-4) is None


def test_pid_too_fast_is_refused_too():
    fast = dataclasses.replace(BASE, controller='pid', pid=dataclasses.replace(BASE.pid, pole_radps=3000.0))
    assert 'grows' in loop_problem(fast, 1e-3)
    assert loop_problem(dataclasses.replace(BASE, controller='pid'), 1e-3) is None


@pytest.mark.parametrize('w, refused', [(300.0, False), (2000.0, True), (1e4, True)])
def test_what_it_refuses_misbehaves_in_the_engine_and_what_it_takes_does_not(w, refused):
    """The paper's first move (0.8 s, vgacc) with every axis at these gains, through the
    engine. (Between, 600-1000 rad/s pass the check but the coupled graph still errs by
    5-20 mm after 0.4 s there: doc/known-gaps.md.)"""
    sc = scenario_from_dict({'name': f'w{w:g}', 'duration_s': 0.8, 'smc': {'natural_frequency_radps': w}})
    assert (loop_problem(axis_configs(sc)[0], sc.sample_time_s) is not None) == refused
    result = Engine(sc).run()
    faults = result.metrics['faults']
    error_um = float(np.abs(result.trace.position[400:] - result.trace.reference[400:, None]).max() * 1e6)
    print(f'w = {w:g}: faults {[f["code"] for f in faults]}, max |e| after 0.4 s {error_um:.1f} um')
    if refused:
        assert faults or error_um > 100.0
    else:
        assert not faults and error_um <= 5.0


@pytest.mark.parametrize('config', [BASE, smc(natural_frequency_radps=2000.0),
                                    dataclasses.replace(BASE, controller='pid'),
                                    dataclasses.replace(BASE, observer=dataclasses.replace(BASE.observer,
                                                                                           enabled=False))],
                         ids=['smc', 'smc-fast', 'pid', 'no-observer'])
def test_the_compiled_check_is_the_controller_s_own_loop(config):
    """The check's compiled loop against AxisController.update called sample by sample on the
    same mover: the same error, bit for bit (as test_axis_fused checks the fused kernel)."""
    from pmlsm_axis.axis import AxisController
    from pmlsm_axis.stability import HORIZON_S, STEP_M, _mover_step, _step_response
    dt = 1e-3
    axis = dataclasses.replace(config, soft_limits=dataclasses.replace(config.soft_limits, min_m=-1.0, max_m=1.0),
                               following_error=dataclasses.replace(config.following_error, enabled=False))
    samples = int(round(HORIZON_S / dt))
    p, q, a, b = _mover_step(config.nominal_mass_kg, config.nominal_friction_Nspm, dt)
    by_hand = AxisController([axis])
    x = v = 0.0
    expected = np.zeros(samples)
    for k in range(samples):
        by_hand.update(k * dt, dt, np.array([x]), STEP_M, 0.0, 0.0, 0.0, STEP_M)
        force = float(by_hand.force_N[0])
        x, v = x + p * v + q * force, a * v + b * force
        expected[k] = STEP_M - x
    compiled = AxisController([axis])
    errors = np.zeros(samples)
    assert _step_response(samples, dt, STEP_M, np.array([p, q, a, b]), compiled.compiled_constants(dt),
                          compiled.parameters, compiled.state, errors) == samples
    assert np.array_equal(errors, expected)


def _ring(amplitudes: list[float], samples: int = 400, period: int = 7) -> np.ndarray:
    """An error that rings with a sign change every ``period`` samples, its amplitude
    stepping through ``amplitudes`` (one per quarter), m."""
    k = np.arange(samples)
    envelope = np.repeat(amplitudes, samples // len(amplitudes))
    return envelope * np.where((k // period) % 2 == 0, 1.0, -1.0)


@pytest.mark.parametrize('tail_share', [1.0, 0.9, 0.6])
def test_a_ring_of_about_constant_amplitude_is_refused_whichever_quarter_peaks_higher(tail_share):
    """A limit cycle's last quarter peaks a little above or below its second by chance (w =
    2000 rad/s: 49 against 55 um on this machine, the other way on another): refused alike."""
    problem = verdict(_ring([60e-6, 55e-6, 55e-6, 55e-6 * tail_share]), 1e-3, 4.6)
    assert problem is not None and 'rings' in problem


def test_a_ring_that_decays_to_less_than_half_is_not_refused_for_ringing():
    assert verdict(_ring([60e-6, 40e-6, 25e-6, 15e-6]), 1e-3, 4.6) is None
    assert verdict(_ring([60e-6, 55e-6, 55e-6, 90e-6]), 1e-3, 4.6) is not None     # grows


def test_a_response_too_short_for_quarters_is_refused_by_name():
    with pytest.raises(ValueError, match='at least 8'):
        verdict(np.zeros(7), 1e-3, 4.6)
