"""Issue 5's accuracy targets on the engine: the paper cases with the bench's random load.

The same runs as ``pmlsm accuracy`` (seeds 1-5, 10 s each; the README quotes its table).
Targets not met are strict xfails that state the measured figures, so they fail loudly the
day they are met.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

from pmlsm_sim.bench.engine import Engine
from pmlsm_sim.bench.scenario import load_scenario, scenario_from_dict

SEEDS = (1, 2, 3, 4, 5)
CASES = ('noload', 'spring')


@functools.cache
def _run(case: str, strategy: str, seed: int):
    return Engine(load_scenario(f'paper-{case}-{strategy}', {'seed': seed})).run()


def _axes(case: str, strategy: str, seed: int) -> tuple[dict, ...]:
    return tuple(_run(case, strategy, seed).metrics['axes'])


def _worst(case: str, strategy: str, key: str) -> float:
    values = [a[key] for seed in SEEDS for a in _axes(case, strategy, seed)]
    assert all(v is not None for v in values), f'{case} {strategy}: {key} undefined (an axis never settled)'
    return max(values)


@pytest.mark.parametrize('case', CASES)
def test_vgacc_steady_state_with_the_random_load(case):
    e_max, big_e_max = _worst(case, 'vgacc', 'ss_max_abs_e_um'), _worst(case, 'vgacc', 'ss_max_abs_E_um')
    e_mean = _worst(case, 'vgacc', 'ss_mean_abs_e_um')
    print(f'{case} VG-ACC: ss max |e| {e_max:.0f} um, max |E| {big_e_max:.0f} um, mean |e| {e_mean:.2f} um')
    assert e_max <= 4.0 and big_e_max <= 5.0 and e_mean <= 1.2


@pytest.mark.parametrize('case', CASES)
def test_coupling_cuts_the_transient_synergistic_error(case):
    """Synchronised moves: ACC's peak |E| is a small fraction of parallel's (measured 10-26 um
    against 3.7-4.3 mm), with steady-state figures as good."""
    acc, parallel = _worst(case, 'acc', 'peak_abs_E_um'), _worst(case, 'parallel', 'peak_abs_E_um')
    print(f'{case}: peak |E| ACC {acc:.0f} um, parallel {parallel:.0f} um')
    assert acc <= 0.5 * parallel
    assert _worst(case, 'acc', 'ss_max_abs_e_um') <= 4.0


@pytest.mark.parametrize('strategy', ['acc', 'vgacc'])
def test_no_load_steps_overshoot_and_settle_within_the_targets(strategy):
    overshoot, settling = _worst('noload', strategy, 'overshoot_um'), _worst('noload', strategy, 'settling_ms')
    print(f'noload {strategy}: overshoot {overshoot:.0f} um, settling {settling:.0f} ms')
    assert overshoot <= 20.0 and settling <= 150.0


@pytest.mark.parametrize('strategy', ['acc', 'vgacc'])
def test_spring_steps_settle_within_150_ms(strategy):
    assert _worst('spring', strategy, 'settling_ms') <= 150.0


@pytest.mark.parametrize('strategy', ['acc', 'vgacc'])
def test_spring_steps_overshoot_within_20_um(strategy):
    """The spring's force ramps by 600 N during a 63 ms move and the observer's 80 Hz feed-
    forward lags it by tens of um; with the SMC's integral held while the reference
    accelerates that lag is not released as an overshoot (37 um before, 3 um now)."""
    overshoot = _worst('spring', strategy, 'overshoot_um')
    print(f'spring {strategy}: overshoot {overshoot:.0f} um')
    assert overshoot <= 20.0


@pytest.mark.parametrize('case', [
    'spring',
    pytest.param('noload', marks=pytest.mark.xfail(strict=True, reason=(
        'no load: peak |E| VG-ACC 8 um against ACC 10 um (seeds 1-5; 0.8 x, bound 7 um): what is left '
        'is the jerk of the move at its reversal, 3-4 um above the 4-5 um steady-state noise floor, and '
        'faster than the coupling can act through the position loops (a gain of 4 gives 8 um too)'))),
])
def test_vgacc_transient_synergistic_error_below_0_7_of_acc(case):
    """The schedule's gain is 3 x ACC's through a move (far from the reference position) and
    0.5 x at rest: peak |E| 14 against 26 um with the spring (seeds 1-5)."""
    vgacc, acc = _worst(case, 'vgacc', 'peak_abs_E_um'), _worst(case, 'acc', 'peak_abs_E_um')
    print(f'{case}: peak |E| VG-ACC {vgacc:.0f} um, ACC {acc:.0f} um')
    assert vgacc <= 0.7 * acc


@pytest.mark.parametrize('case', CASES)
@pytest.mark.parametrize('key', ['ss_max_abs_e_um', 'ss_max_abs_E_um', 'ss_mean_abs_e_um'])
def test_vgacc_steady_state_no_worse_than_acc(case, key):
    """At rest VG-ACC couples at half ACC's gain: coupling there only trades the axes' encoder
    and load noise (mean |e| 0.56 against 0.58 um, seeds 1-5)."""
    vgacc, acc = _worst(case, 'vgacc', key), _worst(case, 'acc', key)
    print(f'{case} {key}: VG-ACC {vgacc:.3f}, ACC {acc:.3f}')
    assert vgacc <= acc


@pytest.mark.parametrize('case', CASES)
def test_identification_the_schedule_uses(case):
    """M within 5 %, B within 25 % of the simulated movers, and converged, on every axis."""
    true_m, true_b = np.array([4.6, 5.2, 5.9]), np.array([12.0, 15.0, 18.5])
    for seed in SEEDS:
        axes = _axes(case, 'vgacc', seed)
        m_err = np.array([a['M_hat_kg'] for a in axes]) / true_m - 1
        b_err = np.array([a['B_hat_Nspm'] for a in axes]) / true_b - 1
        print(f'{case} seed {seed}: M error {np.round(100 * m_err, 2)} %, B error {np.round(100 * b_err, 1)} %')
        assert np.all(np.abs(m_err) <= 0.05) and np.all(np.abs(b_err) <= 0.25)
        assert all(_run(case, 'vgacc', seed).extra['identifier_converged']), f'{case} seed {seed}: not converged'


@pytest.mark.parametrize('mass,kt,bound_um', [(0.7, 1.1, 6.0), (1.3, 0.9, 6.0), (0.6, 1.1, 50.0)])
def test_lighter_and_heavier_movers_than_the_model_stay_stable(mass, kt, bound_um):
    """The corners of the sweep (mass +-30 %, k_t +-10 % on every axis) settle and hold
    within a few um; 0.6 x the mass, beyond the sweep, still settles (measured 15-18 um in
    steady state: little margin left). The load feed-forward's low-pass is what keeps the
    lighter movers stable (at full bandwidth 0.7 x limit-cycles)."""
    base = load_scenario('paper-noload-vgacc', {'duration_s': 5.0})
    data = dict(base.source, motors=[{'mass_kg': m.mass_kg * mass, 'force_constant_NpA': m.force_constant_NpA * kt}
                                     for m in base.nominal_motors])
    result = Engine(scenario_from_dict(data))
    axes = result.run().metrics['axes']
    print(f'M x {mass}, k_t x {kt}:', [(a['ss_max_abs_e_um'], a['settling_ms']) for a in axes])
    assert all(a['settling_ms'] is not None and a['ss_max_abs_e_um'] <= bound_um for a in axes)


@pytest.mark.parametrize('strategy', ['parallel', 'acc', 'vgacc'])
def test_a_drive_that_cannot_hold_the_spring_stays_bounded_and_recovers(strategy):
    """Axis 3's drive gives 260 N, the spring pulls 400 N at +30 mm: it stalls about 14 mm
    short. Coupled strategies pull the others towards it by at most the 2 mm compensation
    bound; at -30 mm (200 N) every axis is back on target."""
    result = Engine(load_scenario(f'weak-drive-spring-{strategy}')).run()
    tr = result.trace
    plain = np.array([result.scenario.make_reference().sample(t)[0] for t in tr.t])
    e = plain[:, None] - tr.position
    assert np.all(np.isfinite(tr.position)) and result.extra['faults'] == []
    for t_end in (2.49, 7.49):                      # end of a +30 mm plateau: axis 3 stalled
        k = int(round(t_end / 1e-3))
        assert 0.012 < e[k, 2] < 0.016
        healthy = np.abs(e[k, :2]).max()
        assert healthy < (2.1e-3 if strategy != 'parallel' else 5e-6)
    for t_end in (4.99, 9.99):                      # end of a -30 mm plateau: all recovered
        k = int(round(t_end / 1e-3))
        assert np.abs(e[k]).max() < 5e-6
    print(f'{strategy}: stalled axis 3 {e[2490, 2] * 1e3:.2f} mm short, '
          f'others {np.abs(e[2490, :2]).max() * 1e3:.3f} mm; '
          f'recovered at -30 mm: |e| {np.abs(e[4990]).max() * 1e6:.0f} um')


def test_vgacc_plans_its_moves_with_the_identified_masses():
    """Axis 3 23 % heavier than its catalogue value and k_t 3 % lower (sweep draw 18's worst
    axis): a move planned from the catalogue masses is more than it can follow. ACC keeps
    planning so; VG-ACC re-plans once the identifier has converged (during the second move)."""
    def per_move_peak_e(strategy: str) -> list[float]:
        data = dict(load_scenario(f'paper-noload-{strategy}', {'duration_s': 7.7}).source,
                    motors=[{}, {}, {'mass_kg': 5.9 * 1.23, 'force_constant_NpA': 52.0 * 0.97}])
        engine = Engine(scenario_from_dict(data))
        tr = engine.run().trace
        big_e = np.abs(np.roll(tr.position, -1, axis=1) - tr.position)
        return [float(big_e[int(s * 1000):int(s * 1000) + 200].max() * 1e6) for s in (2.5, 5.0, 7.5)]

    acc, vgacc = per_move_peak_e('acc'), per_move_peak_e('vgacc')
    print('peak |E| in the moves at 2.5 / 5 / 7.5 s (um): ACC', np.round(acc), 'VG-ACC', np.round(vgacc))
    assert vgacc[1] <= 0.3 * acc[1] and vgacc[2] <= 0.3 * acc[2]
