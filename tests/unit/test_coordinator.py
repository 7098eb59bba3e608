"""Coordinator (pmlsm_coordinator.coupling) and references against hand values.

* synergistic_errors for N = 2, 3, 5 written out by hand (ring: E_i = e_i - e_(i+1), the last
  with the first; sum of E is 0).
* parallel -> 0; master-slave -> c_1 = 0, c_i = -e_1.
* acc: first sample c_i = (kp + ki dt)(E_i - E_(i-1)) (the integral is updated before the
  PID output is formed, the derivative starts at 0); second sample with kd and its
  low-pass by hand; |c_i| <= max_compensation_m with the integral's anti-windup; the
  integral holds while the reference accelerates.
* vgacc: with converged=False the identified values are ignored (nominal used); with
  converged=True they change the gains exactly as the schedule says; the estimates are
  compared with each axis's own nominal values (or the means, relative_to: mean); the
  schedule's error input is the distance to the target (target_m) while E uses r.
* configuration errors name the field; references' samples and segments by hand.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pmlsm_coordinator.coupling import (CoordinatorConfig, Coordinator, CouplingPid, synergistic_errors,
                                        tracking_errors)
from pmlsm_coordinator.errors import CoordinatorConfigError
from pmlsm_coordinator.fuzzy import FuzzyScheduleConfig, MamdaniGainSchedule
from pmlsm_coordinator.reference import PointToPoint, Segment, SquareWave, Step

T = 1e-3
NOMINAL_M = np.array([4.6, 5.2, 5.9])
NOMINAL_B = np.array([12.0, 15.0, 18.5])


def _coordinator(strategy: str, **coupling) -> Coordinator:
    return Coordinator(CoordinatorConfig(strategy=strategy, coupling=CouplingPid(**coupling)), NOMINAL_M, NOMINAL_B)


def test_tracking_errors():
    np.testing.assert_allclose(tracking_errors(0.03, np.array([0.029, 0.031, 0.03])), [1e-3, -1e-3, 0.0], atol=1e-15)


def test_synergistic_errors_n2():
    np.testing.assert_allclose(synergistic_errors(np.array([3.0, 1.0])), [2.0, -2.0])


def test_synergistic_errors_n3_papers_e12_e23_e31():
    e1, e2, e3 = 1.0, -2.0, 4.0
    np.testing.assert_allclose(synergistic_errors(np.array([e1, e2, e3])), [e1 - e2, e2 - e3, e3 - e1])  # 3, -6, 3


def test_synergistic_errors_n5():
    e = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    np.testing.assert_allclose(synergistic_errors(e), [-1.0, -2.0, -4.0, -8.0, 15.0])


@pytest.mark.parametrize('n', [2, 3, 5, 8])
def test_synergistic_errors_sum_to_zero_and_batch(n):
    e = np.random.default_rng(n).normal(size=(10, n))
    sync = synergistic_errors(e)
    np.testing.assert_allclose(sync.sum(axis=-1), 0.0, atol=1e-12)
    for row in range(10):
        np.testing.assert_array_equal(sync[row], synergistic_errors(e[row]))


def test_parallel_gives_zero():
    coord = _coordinator('parallel')
    c = coord.update(0.0, T, 0.03, np.array([0.0, 0.01, 0.02]))
    np.testing.assert_array_equal(c, np.zeros(3))
    np.testing.assert_allclose(coord.synergistic, [0.01, 0.01, -0.02], atol=1e-15)   # e = [0.03, 0.02, 0.01]


def test_master_slave():
    coord = _coordinator('master-slave')
    y = np.array([0.025, 0.01, 0.02])
    c = coord.update(0.0, T, 0.03, y)
    # c_1 = 0; c_i = -e_1 = y_1 - r = -0.005: slaves track r + c = y_1.
    np.testing.assert_allclose(c, [0.0, -0.005, -0.005], atol=1e-15)
    np.testing.assert_allclose(0.03 + c[1:], y[0])


E = np.array([1e-5, -2e-5, 3e-5])           # e_i = r - y_i
SYNC = np.array([3e-5, -5e-5, 2e-5])        # E_12, E_23, E_31
DIFF = np.array([1e-5, -8e-5, 7e-5])        # E_i - E_(i-1): E_12 - E_31, E_23 - E_12, E_31 - E_23


def test_acc_first_sample_by_hand():
    """Order in coupling.py: derivative from (E - E_last)/dt with E_last = E at the first
    sample (so 0), then integral += dt E, then P(E) = kp E + ki integral + kd derivative, and
    c_i = P(E_i) - P(E_(i-1)) = (kp + ki dt)(E_i - E_(i-1)) = 0.52 * [1, -8, 7] e-5."""
    coord = _coordinator('acc', kp=0.5, ki=20.0, kd=0.7)
    r = 0.03
    c = coord.update(0.0, T, r, r - E)
    np.testing.assert_allclose(coord.synergistic, SYNC, rtol=1e-9)
    np.testing.assert_allclose(c, (0.5 + 20.0 * T) * DIFF, rtol=1e-9)
    np.testing.assert_allclose(c, [5.2e-6, -4.16e-5, 3.64e-5], rtol=1e-9)
    np.testing.assert_array_equal(coord.gains, np.ones(3))
    assert abs(c.sum()) < 1e-18          # the ring's compensations cancel


def test_acc_second_sample_by_hand():
    """Second sample E' = 2 E: derivative = alpha (E' - E)/dt with alpha = 1 - exp(-2 pi 100 dt)
    = 0.46651; integral = dt (E + E'); P = kp E' + ki integral + kd derivative."""
    kp, ki, kd = 0.5, 20.0, 0.7
    # (bound raised: the derivative kick, kd * 14 mm/s ~ 10 mm, would otherwise clip and freeze the integral)
    coord = _coordinator('acc', kp=kp, ki=ki, kd=kd, derivative_cutoff_hz=100.0, max_compensation_m=1.0)
    r = 0.03
    coord.update(0.0, T, r, r - E)
    c = coord.update(T, T, r, r - 2 * E)
    alpha = 1 - math.exp(-2 * math.pi * 100.0 * T)
    assert alpha == pytest.approx(0.466512, abs=1e-6)
    derivative = alpha * (2 * SYNC - SYNC) / T
    per = kp * 2 * SYNC + ki * T * (SYNC + 2 * SYNC) + kd * derivative
    np.testing.assert_allclose(coord.derivative, derivative, rtol=1e-9)
    np.testing.assert_allclose(coord.integral, 3 * T * SYNC, rtol=1e-9)
    np.testing.assert_allclose(c, per - np.roll(per, 1), rtol=1e-9)


def test_acc_pushes_the_lagging_axis():
    coord = _coordinator('acc')
    c = coord.update(0.0, T, 0.03, np.array([0.03, 0.0299, 0.03]))   # axis 2 lags by 100 um
    assert c[1] > 0 and c[0] < 0 and c[2] < 0       # axis 2 aims further, its neighbours wait
    assert c[1] == pytest.approx(-2 * c[0])


def test_integral_holds_while_the_reference_accelerates():
    """During a synchronised move (d2r/dt2 != 0) the integral keeps its value and only the
    proportional part acts: c = kp (E_i - E_(i-1)) = 0.5 * [1, -8, 7] e-5 on the first sample;
    once the move ends (d2r/dt2 = 0) integration resumes from where it stopped."""
    coord = _coordinator('acc', kp=0.5, ki=20.0)
    r = 0.03
    c = coord.update(0.0, T, r, r - E, reference_accel_mps2=84.6)
    np.testing.assert_allclose(coord.integral, 0.0, atol=0)
    np.testing.assert_allclose(c, 0.5 * DIFF, rtol=1e-12)
    coord.update(T, T, r, r - E, reference_accel_mps2=-84.6)
    np.testing.assert_allclose(coord.integral, 0.0, atol=0)
    c = coord.update(2 * T, T, r, r - E)
    np.testing.assert_allclose(coord.integral, T * SYNC, rtol=1e-12)
    np.testing.assert_allclose(c, (0.5 + 20.0 * T) * DIFF, rtol=1e-9)


def test_compensation_clipped_and_integral_frozen():
    limit = 2e-3
    coord = _coordinator('acc', kp=0.5, ki=20.0, max_compensation_m=limit)
    y = np.array([0.03, 0.02, 0.03])                 # axis 2 10 mm behind: E = [-0.01, 0.01, 0]
    c = coord.update(0.0, T, 0.03, y)
    # Unclipped: (0.5 + 0.02) * [E12 - E31, E23 - E12, E31 - E23] = 0.52 * [-0.01, 0.02, -0.01].
    np.testing.assert_allclose(c, [-limit, limit, -limit])
    integral = coord.integral.copy()
    # Every axis is at its bound, so no synergistic error integrates any further.
    for k in range(1, 20):
        c = coord.update(k * T, T, 0.03, y)
        np.testing.assert_allclose(c, [-limit, limit, -limit])
    np.testing.assert_allclose(coord.integral, integral, atol=1e-18)
    np.testing.assert_allclose(integral, 0.0, atol=1e-18)     # the first sample backed out too


def test_integral_runs_below_the_bound():
    coord = _coordinator('acc', kp=0.5, ki=20.0, max_compensation_m=1.0)
    y = np.array([0.03, 0.02, 0.03])
    for k in range(20):
        coord.update(k * T, T, 0.03, y)
    np.testing.assert_allclose(coord.integral, 20 * T * np.array([-0.01, 0.01, 0.0]), rtol=1e-9, atol=1e-18)


def test_vgacc_ignores_identified_values_until_converged():
    y = np.array([0.0299, 0.03, 0.03005])
    crazy_m, crazy_b = np.array([50.0, 0.5, 1.0]), np.array([500.0, 1.0, 0.1])
    nominal = _coordinator('vgacc')
    c_nominal = nominal.update(0.0, T, 0.03, y)
    unconverged = _coordinator('vgacc')
    c_unconverged = unconverged.update(0.0, T, 0.03, y, crazy_m, crazy_b, np.zeros(3, dtype=bool))
    np.testing.assert_array_equal(c_unconverged, c_nominal)
    np.testing.assert_array_equal(unconverged.gains, nominal.gains)
    # The gains are the schedule's on (|e_i|, nominal M_i, nominal B_i) against each axis's
    # own nominal values (fuzzy.relative_to: nominal).
    sched = MamdaniGainSchedule()
    inputs = sched.normalise(0.03 - y, NOMINAL_M, NOMINAL_B, NOMINAL_M, NOMINAL_B)
    np.testing.assert_allclose(inputs[:, 1:], 0.0, atol=1e-15)
    np.testing.assert_allclose(nominal.gains, sched.gain(inputs), rtol=1e-12)
    assert np.ptp(nominal.gains) > 0.01            # the schedule does vary across axes
    # Converged estimates (and only finite ones) do count.
    partly = _coordinator('vgacc')
    c_partly = partly.update(0.0, T, 0.03, y, np.array([50.0, np.nan, 5.9]), crazy_b,
                             np.array([True, True, False]))
    inputs_p = sched.normalise(0.03 - y, np.array([50.0, 5.2, 5.9]), np.array([500.0, 15.0, 18.5]),
                               NOMINAL_M, NOMINAL_B)
    np.testing.assert_allclose(partly.gains, sched.gain(inputs_p), rtol=1e-12)
    assert not np.allclose(c_partly, c_nominal)


def test_vgacc_schedule_against_the_mean_of_the_axes():
    """fuzzy.relative_to: mean compares every axis with the means of the nominal values, so
    the bench's lighter axis 1 counts as light (mass input (4.6 - 5.233)/(0.3 x 5.233) = -0.40)."""
    y = np.array([0.0299, 0.03, 0.03005])
    coord = Coordinator(CoordinatorConfig(strategy='vgacc', fuzzy=FuzzyScheduleConfig(relative_to='mean')),
                        NOMINAL_M, NOMINAL_B)
    coord.update(0.0, T, 0.03, y)
    sched = MamdaniGainSchedule()
    inputs = sched.normalise(0.03 - y, NOMINAL_M, NOMINAL_B, np.full(3, NOMINAL_M.mean()), np.full(3, NOMINAL_B.mean()))
    assert inputs[0, 1] == pytest.approx((4.6 - NOMINAL_M.mean()) / (0.3 * NOMINAL_M.mean()), rel=1e-12)
    np.testing.assert_allclose(coord.gains, sched.gain(inputs), rtol=1e-12)
    own = _coordinator('vgacc')
    own.update(0.0, T, 0.03, y)
    assert coord.gains[0] > own.gains[0]            # light against the mean: a bigger gain


def test_vgacc_schedule_takes_the_distance_to_the_target():
    """During a synchronised move r (0.0 here) is the move's sample and the target (30 mm) is
    where it ends: E and the coupling PID use r, the schedule the distance to the target, so
    the gains are those of axes 30 mm away (gain_max) while the compensation is the gains
    times ACC's, computed from r."""
    y = np.array([-1e-5, 0.0, 2e-5])
    acc, vg = _coordinator('acc'), _coordinator('vgacc')
    c_acc = acc.update(0.0, T, 0.0, y)
    c_vg = vg.update(0.0, T, 0.0, y, target_m=0.03)
    np.testing.assert_allclose(vg.gains, 3.0, rtol=1e-12)
    np.testing.assert_allclose(c_vg, 3.0 * c_acc, rtol=1e-12)
    np.testing.assert_allclose(vg.errors, acc.errors, rtol=0, atol=0)
    at_rest = _coordinator('vgacc')
    at_rest.update(0.0, T, 0.0, y)                  # no target: the distance is to r itself
    # 10, 0 and 20 um from the reference: gain_min 0.5 on it, rising with the distance, and
    # well below ACC's 1 (Z0 at degree 0.04 already moves the centroid: 0.66 at 20 um).
    assert at_rest.gains[1] == pytest.approx(0.5, abs=1e-12)
    assert at_rest.gains[1] < at_rest.gains[0] < at_rest.gains[2] < 0.7


def test_vgacc_compensation_is_gain_times_acc():
    y = np.array([0.0299, 0.03, 0.03005])
    acc, vg = _coordinator('acc'), _coordinator('vgacc')
    c_acc = acc.update(0.0, T, 0.03, y)
    c_vg = vg.update(0.0, T, 0.03, y)
    np.testing.assert_allclose(c_vg, vg.gains * c_acc, rtol=1e-12)


@pytest.mark.parametrize('strategy', ['acc', 'vgacc'])
@pytest.mark.parametrize('gain', ['kp', 'ki', 'kd'])
def test_a_retuned_gain_takes_effect_at_the_next_sample(strategy, gain):
    """A coupling gain changed while running (the node's live parameter) reaches the kernel:
    from the next sample on the compensation is bit-identical to that of a coordinator built
    with the new gain from the start and fed the same samples (the states it keeps, the
    integral and the filtered derivative, do not depend on the gains while |c| stays inside
    its bound)."""
    old = {'kp': 0.5, 'ki': 20.0, 'kd': 0.7}
    new = dict(old, **{gain: old[gain] * 3.0})
    retuned, fresh = _coordinator(strategy, **old), _coordinator(strategy, **new)
    rng = np.random.default_rng(7)
    for k in range(40):
        r = 0.03 + 1e-4 * k
        y = r + rng.normal(0.0, 5e-8, 3)        # |c| well inside its bound (no clipping)
        if k == 20:
            retuned.retune(CouplingPid(**new))
        c_retuned = retuned.update(k * T, T, r, y).copy()
        c_fresh = fresh.update(k * T, T, r, y).copy()
        if k >= 20:
            np.testing.assert_array_equal(c_retuned, c_fresh)
        elif k > 0:
            assert not np.array_equal(c_retuned, c_fresh)     # the gain does matter before
    assert retuned.config.coupling == CouplingPid(**new)


def test_a_refused_retune_changes_nothing():
    coord = _coordinator('acc', kp=0.5)
    settings = coord.settings.copy()
    with pytest.raises(CoordinatorConfigError, match='kp'):
        coord.retune(CouplingPid(kp=-1.0))
    np.testing.assert_array_equal(coord.settings, settings)
    assert coord.config.coupling.kp == 0.5


def test_reset():
    coord = _coordinator('acc')
    coord.update(0.0, T, 0.03, np.array([0.0, 0.01, 0.02]))
    coord.reset()
    assert np.all(coord.integral == 0) and np.all(coord.compensation == 0) and np.all(coord.gains == 1)
    c = coord.update(0.0, T, 0.03, 0.03 - E)
    np.testing.assert_allclose(c, 0.52 * DIFF, rtol=1e-9)


def test_unknown_strategy_raises():
    with pytest.raises(CoordinatorConfigError, match='strategy'):
        CoordinatorConfig(strategy='cross-coupled')


@pytest.mark.parametrize('field,kwargs', [('kp', {'kp': -1.0}), ('ki', {'ki': float('nan')}),
                                          ('kd', {'kd': 1e7}),
                                          ('derivative_cutoff_hz', {'derivative_cutoff_hz': 0.0}),
                                          ('max_compensation_m', {'max_compensation_m': 0.0})])
def test_bad_coupling_names_field(field, kwargs):
    with pytest.raises(CoordinatorConfigError, match=field):
        CouplingPid(**kwargs)


def test_bad_axes_and_dt():
    with pytest.raises(CoordinatorConfigError, match='axes'):
        Coordinator(CoordinatorConfig(), np.array([5.0]), np.array([15.0]))
    with pytest.raises(CoordinatorConfigError, match='dt'):
        _coordinator('acc').update(0.0, 0.0, 0.03, np.zeros(3))


def test_square_wave_samples_and_segments():
    sq = SquareWave(0.03, 0.2)
    assert [sq.sample(t)[0] for t in (0.0, 2.499, 2.5, 4.999, 5.0, 7.5)] == [0.03, 0.03, -0.03, -0.03, 0.03, -0.03]
    assert sq.segments(6.0) == [Segment(0.0, 2.5, 0.0, 0.03), Segment(2.5, 5.0, 0.03, -0.03),
                                Segment(5.0, 6.0, -0.03, 0.03)]


def test_step_reference():
    st = Step(0.01, 0.5)
    assert st.sample(0.4999)[0] == 0.0 and st.sample(0.5)[0] == 0.01
    assert st.segments(2.0) == [Segment(0.0, 0.5, 0.0, 0.0), Segment(0.5, 2.0, 0.0, 0.01)]


def test_point_to_point_minimum_jerk():
    p2p = PointToPoint(0.03, 0.2, 0.2)
    pos, vel, acc = p2p.sample(0.1)           # u = 1/2: 10/8 - 15/16 + 6/32 = 1/2
    assert (pos == pytest.approx(0.015) and vel == pytest.approx(0.03 * 30 / 16 / 0.2)
            and acc == pytest.approx(0.0, abs=1e-12))
    assert p2p.sample(0.2) == (0.03, 0.0, 0.0)
    pos, _, _ = p2p.sample(2.6)               # second move, from +A to -A, u = 1/2
    assert pos == pytest.approx(0.0, abs=1e-12)


def test_bad_reference_names_field():
    with pytest.raises(CoordinatorConfigError, match='frequency_hz'):
        SquareWave(0.03, 0.0)
    with pytest.raises(CoordinatorConfigError, match='move_time_s'):
        PointToPoint(0.03, 0.2, 5.0)
