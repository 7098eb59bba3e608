"""Synchronised reference (pmlsm_coordinator.profile): closed forms and numerical checks."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from pmlsm_coordinator.coupling import CoordinatorConfig, coordinated_reference
from pmlsm_coordinator.errors import CoordinatorConfigError
from pmlsm_coordinator.profile import (RejoinOffsets, SyncConfig, SynchronisedReference, bang_bang, rejoin,
                                       sync_acceleration, target_position)
from pmlsm_coordinator.reference import PointToPoint, SquareWave, Step, plain_positions

A = 84.6          # 0.8 x 52 N/A * 12 A / 5.9 kg, the bench's a_sync, m/s^2


def _sample(ref, t):
    return np.array([ref.sample(x) for x in t])


def test_sync_acceleration_is_the_weakest_axis_fraction():
    # k_t I_peak / M: 576/4.6 = 125.2, 600/5.2 = 115.4, 624/5.9 = 105.8 m/s^2
    a = sync_acceleration([576.0, 600.0, 624.0], [4.6, 5.2, 5.9], 0.8)
    assert a == pytest.approx(0.8 * 624.0 / 5.9, rel=1e-12)
    with pytest.raises(CoordinatorConfigError, match='sync'):
        sync_acceleration([600.0, -1.0], [5.0, 5.0], 0.8)


def test_bang_bang_rest_to_rest_by_hand():
    """60 mm at 84.6 m/s^2: accelerate for sqrt(d / a) = 26.63 ms to 2.253 m/s, brake as long."""
    pieces = bang_bang(2.5, 0.03, 0.0, -0.03, A)
    t_half = math.sqrt(0.06 / A)
    assert pieces[1].t0 - pieces[0].t0 == pytest.approx(t_half, rel=1e-12)
    assert pieces[2].t0 - pieces[1].t0 == pytest.approx(t_half, rel=1e-12)
    assert pieces[1].v0 == pytest.approx(-A * t_half, rel=1e-12)
    assert pieces[1].p0 == pytest.approx(0.0, abs=1e-15)          # half way at the switch
    assert (pieces[2].p0, pieces[2].v0, pieces[2].a) == (-0.03, 0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(p0=st.floats(-0.1, 0.1), v0=st.floats(-3.0, 3.0), target=st.floats(-0.1, 0.1))
def test_bang_bang_from_any_state_ends_at_rest_on_target(p0, v0, target):
    pieces = bang_bang(0.0, p0, v0, target, A)
    end = pieces[2].t0
    p_end, v_end = pieces[1].at(end)
    assert p_end == pytest.approx(target, abs=1e-9)
    assert v_end == pytest.approx(0.0, abs=1e-6)
    assert all(abs(p.a) <= A for p in pieces)
    assert pieces[1].t0 >= pieces[0].t0 and end >= pieces[1].t0


def test_shaped_square_wave_is_smooth_bounded_and_ends_on_target():
    ref = SynchronisedReference(SquareWave(0.03, 0.2), A, 0.01)
    t = np.arange(0.0, 5.2, 1e-4)
    r, v, a = _sample(ref, t).T
    assert np.max(np.abs(a)) <= A * (1 + 1e-12)
    jerk = np.diff(a) / 1e-4
    assert np.max(np.abs(jerk)) <= 2 * A / 0.01 * (1 + 1e-6)      # +a to -a within T_j at most
    # position, velocity continuous (steps of at most v dt, a dt)
    assert np.max(np.abs(np.diff(r))) <= np.max(np.abs(v)) * 1e-4 * 1.01 + 1e-15
    assert np.max(np.abs(np.diff(v))) <= A * 1e-4 * 1.01
    # velocity is the derivative of position (numerically)
    np.testing.assert_allclose(np.gradient(r, 1e-4)[10:-10], v[10:-10], atol=A * 1e-4)
    # on target and at rest once each move (2 sqrt(d / a) + T_j) is over
    move = 2 * math.sqrt(0.06 / A) + 0.01
    for t_end, target in ((2 * math.sqrt(0.03 / A) + 0.01, 0.03), (2.5 + move, -0.03), (5.0 + move, 0.03)):
        assert ref.sample(t_end + 1e-6) == (pytest.approx(target, abs=1e-12), pytest.approx(0.0, abs=1e-9),
                                            pytest.approx(0.0, abs=1e-9))


def test_window_mean_equals_numerical_average_of_the_bang_bang_move():
    ref = SynchronisedReference(SquareWave(0.03, 0.2), A, 0.01)
    plain = SynchronisedReference(SquareWave(0.03, 0.2), A, 0.0)
    for t in (2.505, 2.52, 2.531, 2.55):
        grid = np.linspace(t - 0.01, t, 20001)
        values = _sample(plain, grid)
        mean = np.trapezoid(values, grid, axis=0) / 0.01
        got = ref.sample(t)
        np.testing.assert_allclose(got[:2], mean[:2], rtol=1e-6, atol=1e-9)
        # the trapezoid rule is first order across the +-a switch: |error| <= 2 a h / T_j
        assert got[2] == pytest.approx(mean[2], abs=2 * A * (grid[1] - grid[0]) / 0.01)


def test_pure_function_of_time_in_any_order():
    a = SynchronisedReference(SquareWave(0.03, 0.2), A)
    b = SynchronisedReference(SquareWave(0.03, 0.2), A)
    times = [7.51, 0.01, 2.52, 12.6, 5.03]
    forward = [a.sample(x) for x in sorted(times)]
    shuffled = dict((x, b.sample(x)) for x in times)
    assert forward == [shuffled[x] for x in sorted(times)]


def test_step_and_p2p():
    step = SynchronisedReference(Step(0.01, 1.0), A)
    assert step.sample(0.5) == (0.0, 0.0, 0.0)
    assert step.sample(2.0)[0] == pytest.approx(0.01, abs=1e-12)
    smooth = PointToPoint(0.03, 0.2, 0.2)
    passed = SynchronisedReference(smooth, A)
    assert passed.sample(0.1) == smooth.sample(0.1)


def test_only_coupled_strategies_are_synchronised():
    base = SquareWave()
    limits, masses = np.array([576.0, 600.0, 624.0]), np.array([4.6, 5.2, 5.9])
    for strategy in ('parallel', 'master-slave'):
        assert coordinated_reference(CoordinatorConfig(strategy=strategy), base, limits, masses) is base
    off = CoordinatorConfig(strategy='acc', sync=SyncConfig(enabled=False))
    assert coordinated_reference(off, base, limits, masses) is base
    shaped = coordinated_reference(CoordinatorConfig(strategy='vgacc'), base, limits, masses)
    assert shaped.accel_mps2 == pytest.approx(A, rel=1e-3)


def test_bad_sync_settings_are_refused_by_name():
    with pytest.raises(CoordinatorConfigError, match='sync.accel_fraction'):
        SyncConfig(accel_fraction=1.5)
    with pytest.raises(CoordinatorConfigError, match='sync.jerk_time_s'):
        SyncConfig(jerk_time_s=-0.01)
    with pytest.raises(CoordinatorConfigError, match='sync.enabled'):
        SyncConfig(enabled=1)


def test_each_move_is_planned_with_the_acceleration_known_when_it_starts():
    """accel_source is asked once per move, when the first sample at or after its start is
    asked for; earlier moves keep their plan."""
    asked = []

    def source() -> float:
        asked.append(len(asked))
        return [A, A, 0.5 * A][min(len(asked) - 1, 2)]

    ref = SynchronisedReference(SquareWave(0.03, 0.2), A, 0.01, source)
    ref.sample(0.0)
    ref.sample(2.5)
    assert ref.planned_accels == [A, A]
    ref.sample(5.0)
    assert ref.planned_accels == [A, A, 0.5 * A] and len(asked) == 3
    for t in (0.01, 2.51, 5.001, 7.6):                      # no move is planned twice
        ref.sample(t)
    assert len(asked) == 4                                  # the move at 7.5 s
    # the move at 5 s takes sqrt(2) times longer at half the acceleration
    assert abs(ref.sample(5.0 + 2 * math.sqrt(0.06 / A) + 0.01)[0] - 0.03) > 1e-3


def test_vgacc_plans_with_the_identified_masses_acc_with_the_catalogue():
    from pmlsm_coordinator.coupling import Coordinator
    limits, masses = np.array([576.0, 600.0, 624.0]), np.array([4.6, 5.2, 5.9])
    coord = Coordinator(CoordinatorConfig(strategy='vgacc'), masses, np.array([12.0, 15.0, 18.5]), limits)
    assert coord.sync_acceleration() == pytest.approx(A, rel=1e-3)
    heavy = np.array([4.6, 5.2, 7.5])                       # axis 3 found 27 % heavier, converged
    coord.update(0.0, 1e-3, 0.0, np.zeros(3), heavy, np.array([12.0, 15.0, 18.5]), np.ones(3, dtype=bool))
    assert coord.sync_acceleration() == pytest.approx(0.8 * 624.0 / 7.5, rel=1e-12)
    fixed = Coordinator(CoordinatorConfig(strategy='acc'), masses, np.array([12.0, 15.0, 18.5]), limits)
    fixed.update(0.0, 1e-3, 0.0, np.zeros(3), heavy, np.array([12.0, 15.0, 18.5]), np.ones(3, dtype=bool))
    assert fixed.sync_acceleration() == pytest.approx(A, rel=1e-3)


def test_target_position_is_where_the_move_under_way_ends():
    """The schedule's "reference position": the square wave's value for a synchronised move
    (not the move's sample), the end of a p2p move (not its minimum-jerk sample), a step's
    value, the square wave itself."""
    moves = SynchronisedReference(SquareWave(0.03, 0.2), 80.0)
    assert moves.sample(0.01)[0] < 0.002 and target_position(moves, 0.01) == 0.03
    assert target_position(moves, 2.51) == -0.03
    p2p = PointToPoint(0.03, 0.2, 0.2)
    assert p2p.sample(0.05)[0] < 0.004 and target_position(p2p, 0.05) == 0.03
    assert target_position(p2p, 2.6) == -0.03
    assert target_position(Step(0.02, 1.0), 0.5) == 0.0 and target_position(Step(0.02, 1.0), 1.0) == 0.02
    assert target_position(SquareWave(0.03, 0.2), 2.5) == -0.03


def _check_rejoin(ref, t_r, p0, target, t_next):
    """From t_r on: r starts at p0 at rest, the acceleration stays within a_sync, the jerk
    within 2 a / T_j, r and dr/dt are continuous, and r is at rest on ``target`` before t_next."""
    t = np.arange(t_r, t_next, 1e-4)
    r, v, a = _sample(ref, t).T
    assert (r[0], v[0], a[0]) == (pytest.approx(p0, abs=1e-12), pytest.approx(0.0, abs=1e-12),
                                  pytest.approx(0.0, abs=1e-12))
    assert np.max(np.abs(a)) <= A * (1 + 1e-12)
    assert np.max(np.abs(np.diff(a))) <= 2 * A / 0.01 * 1e-4 * (1 + 1e-6)
    assert np.max(np.abs(np.diff(r))) <= np.max(np.abs(v)) * 1e-4 * 1.01 + 1e-15
    assert np.max(np.abs(np.diff(v))) <= A * 1e-4 * 1.01
    assert min(p0, target) - 1e-12 <= r.min() and r.max() <= max(p0, target) + 1e-12    # no overshoot
    move = 2 * math.sqrt(abs(target - p0) / A) + 0.01
    assert ref.sample(t_r + move + 1e-6) == (pytest.approx(target, abs=1e-12), pytest.approx(0.0, abs=1e-9),
                                             pytest.approx(0.0, abs=1e-9))


def test_a_released_hold_rejoins_from_the_held_position_not_from_the_move_under_way():
    """The CI run of 2026-12-23: held at +30 mm across two steps of a 1 Hz square wave and
    released 21 ms after the step at 7 s, when the planned move stood at -14 mm and came at
    1.8 m/s. With rejoin, r leaves the held +30 mm at rest (a null move to the target +30 mm)
    and the next step starts from there; a release mid-move towards -30 mm moves there."""
    plain = SynchronisedReference(SquareWave(0.03, 1.0), A, 0.01)
    ref = SynchronisedReference(SquareWave(0.03, 1.0), A, 0.01)
    for x in np.arange(0.0, 7.021, 1e-3):          # the hold's samples, asked for as the node does
        ref.sample(x)
    r, v, _ = ref.sample(7.021)
    assert r < 0.0 and v > 1.0                     # the move the release used to send the axes to
    assert rejoin(ref, 7.021, 0.03)
    _check_rejoin(ref, 7.021, 0.03, 0.03, 7.5)
    assert ref.sample(7.2) == pytest.approx((0.03, 0.0, 0.0), abs=1e-15)
    # the next step is the ordinary move from +30 mm
    for x in (7.5, 7.51, 7.53, 7.56, 7.6):
        assert ref.sample(x) == pytest.approx(plain.sample(x), abs=1e-12)
    # released mid-move towards -30 mm, held at +30 mm: a whole move, no overshoot
    again = SynchronisedReference(SquareWave(0.03, 1.0), A, 0.01)
    again.sample(7.51)
    again.rejoin(7.52, 0.03)
    _check_rejoin(again, 7.52, 0.03, -0.03, 8.0)


@settings(max_examples=100, deadline=None)
@given(t_r=st.floats(0.3, 2.9), p0=st.floats(-0.05, 0.05))
@example(t_r=2.453125, p0=0.046875)
def test_rejoin_from_any_position_at_any_time_is_smooth_and_ends_on_target(t_r, p0):
    ref = SynchronisedReference(SquareWave(0.03, 0.2), A, 0.01)
    ref.sample(t_r - 0.001)
    ref.rejoin(t_r, p0)
    target = 0.03 if t_r < 2.5 else -0.03
    move = 2 * math.sqrt(abs(target - p0) / A) + 0.01
    # The check's window (the move and 10 ms after it) must end before the next step: a rejoin
    # at 2.453125 s from 46.875 mm ended its move 8.6 ms before the step at 2.5 s, and the
    # window then held the next move's start (found by hypothesis in a fresh clone).
    if t_r + move + 0.01 < 2.5 or t_r >= 2.5:
        _check_rejoin(ref, t_r, p0, target, min(t_r + move + 0.01, 5.0))
    # whatever it left, the following steps end on their targets at rest
    assert ref.sample(5.0 + 2 * math.sqrt(0.1 / A) + 0.02) == (
        pytest.approx(0.03, abs=1e-12), pytest.approx(0.0, abs=1e-9), pytest.approx(0.0, abs=1e-9))


def test_rejoin_of_a_p2p_base_lasts_until_its_next_move_and_plain_references_step():
    smooth = PointToPoint(0.03, 1.0, 0.2)
    ref = SynchronisedReference(smooth, A, 0.01)
    ref.sample(0.6)
    assert ref.sample(0.6) == smooth.sample(0.6)   # a min-jerk move under way
    assert rejoin(ref, 0.61, 0.03)
    _check_rejoin(ref, 0.61, 0.03, -0.03, 1.0)
    for x in (1.0, 1.05, 1.3):                     # the base's own next move, from -30 mm
        assert ref.sample(x) == smooth.sample(x)
    base = SquareWave(0.03, 1.0)
    assert not rejoin(base, 0.61, 0.03) and base.sample(0.61) == (-0.03, 0.0, 0.0)
    with pytest.raises(CoordinatorConfigError, match='not finite'):
        ref.rejoin(1.2, float('nan'))
    with pytest.raises(CoordinatorConfigError, match='no compiled view'):
        ref.view()


def test_a_p2p_rejoin_not_done_by_the_next_move_start_goes_on_from_where_it_stands():
    """A review's counter-example (2026-12-24): released 10 ms before the p2p base's next move
    starts, the rejoin (47.7 ms) was cut there and r jumped 29 mm to the base's move from the
    old target. Now the target's change at 2.5 s is one more synchronised move from where the
    rejoin stands, r stays continuous within a_sync, and the base takes over at 5 s, at rest."""
    smooth = PointToPoint(0.03, 0.2, 0.2)
    ref = SynchronisedReference(smooth, A, 0.01)
    ref.sample(2.489)
    ref.rejoin(2.49, 0.0)
    t = np.arange(2.49, 5.4, 1e-4)
    r, v, a = _sample(ref, t).T
    assert (r[0], v[0]) == (pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-12))
    assert np.max(np.abs(a)) <= A * (1 + 1e-12)
    assert np.max(np.abs(np.diff(r))) <= np.max(np.abs(v)) * 1e-4 * 1.01 + 1e-15
    assert np.max(np.abs(np.diff(v))) <= A * 1e-4 * 1.01
    assert r.min() >= -0.03 - 1e-12 and r.max() <= 0.03 + 1e-12
    assert ref.sample(4.99) == pytest.approx((-0.03, 0.0, 0.0), abs=1e-12)
    for x in (5.0, 5.05, 5.3, 7.6):                # the base's own moves from 5 s on
        assert ref.sample(x) == smooth.sample(x)


def test_rejoin_offsets_by_hand():
    """Triangle: 20 mm at 10 m/s^2 and at most 1 m/s (1 m/s would need 100 mm): accelerate
    for sqrt(0.02 / 10) = 44.7 ms, brake as long; half way (10 mm) at 44.7 ms. Trapezoid:
    -200 mm at 0.25 m/s, 10 m/s^2: 25 ms ramps, 0.2 / 0.25 + 0.025 = 0.825 s in all."""
    ramp = math.sqrt(0.02 / 10.0)
    tri = RejoinOffsets(np.array([0.02, 0.0]), 1.0, 1.0, 10.0)
    assert tri.duration_s[0] == pytest.approx(2 * ramp) and tri.duration_s[1] == 0.0
    assert tri.at(1.0 + ramp)[0] == pytest.approx(0.01)                    # half way at the end of the ramp
    assert tri.at(1.0 + 2 * ramp - 0.01)[0] == pytest.approx(0.5 * 10 * 0.01 ** 2)
    rj = RejoinOffsets(np.array([0.02, -0.2, 0.0]), 1.0, 0.25, 10.0)
    assert rj.duration_s[1] == pytest.approx(0.825)
    np.testing.assert_array_equal(rj.at(0.5), [0.02, -0.2, 0.0])           # before the release: all of it
    np.testing.assert_allclose(rj.at(1.0 + 0.01), [0.02 - 0.5 * 10 * 0.01 ** 2, -0.2 + 0.5 * 10 * 0.01 ** 2, 0.0])
    assert rj.at(1.0 + 0.025 + 0.4)[1] == pytest.approx(-0.2 + 0.5 * 10 * 0.025 ** 2 + 0.25 * 0.4)  # cruising
    assert rj.at(1.0 + 0.825 - 0.01)[1] == pytest.approx(-0.5 * 10 * 0.01 ** 2)   # braking
    assert not rj.done(1.82) and rj.done(1.826)
    np.testing.assert_array_equal(rj.at(2.0), [0.0, 0.0, 0.0])
    with pytest.raises(CoordinatorConfigError, match='speed'):
        RejoinOffsets(np.zeros(2), 0.0, 0.0, 1.0)
    with pytest.raises(CoordinatorConfigError, match='finite'):
        RejoinOffsets(np.array([np.nan]), 0.0, 1.0, 1.0)


@settings(max_examples=200, deadline=None)
@given(offset=st.one_of(st.just(0.0), st.floats(1e-9, 0.6), st.floats(-0.6, -1e-9)), speed=st.floats(0.01, 3.0),
       accel=st.floats(0.1, 200.0))
def test_rejoin_offsets_move_within_their_limits_to_zero(offset, speed, accel):
    """From the whole offset to 0, monotonic, never faster than speed_mps nor (over two
    samples) accelerating harder than accel_mps2, and at rest at 0 at the end."""
    rj = RejoinOffsets(np.array([offset]), 0.0, speed, accel)
    ts = max(float(rj.duration_s[0]), 1e-3) / 2000       # a second difference averages the acceleration
    t = np.arange(0.0, float(rj.duration_s[0]) + 3 * ts, ts)
    d = np.array([rj.at(float(x))[0] for x in t])
    assert d[0] == offset and d[-1] == 0.0 and rj.done(float(t[-1]))
    assert np.all(np.abs(d[1:]) <= np.abs(d[:-1]) + 1e-15)
    v = np.diff(d) / ts
    assert np.abs(v).max() <= speed * (1 + 1e-9) + 1e-12
    assert np.abs(np.diff(v) / ts).max() <= accel * (1 + 1e-6) + 1e-6


@pytest.mark.parametrize('reference', [SquareWave(0.03, 0.2), Step(0.02, 0.35), PointToPoint(0.04, 0.2, 0.3)],
                         ids=['square', 'step', 'p2p'])
def test_plain_positions_are_the_samples_one_by_one(reference):
    """The metrics' plain reference in one kernel call: bit for bit what ``sample`` gives at
    each time (on the sample grid and between)."""
    times = np.concatenate([np.arange(6000) * 1e-3, np.linspace(0.0, 6.0, 777)])
    one_by_one = np.array([reference.sample(t)[0] for t in times])
    assert np.array_equal(plain_positions(reference, times), one_by_one)


def test_plain_positions_refuse_a_shaped_reference():
    """A synchronised square wave's r is planned move by move: no one-call form."""
    shaped = SynchronisedReference(SquareWave(0.03, 0.2), A, 0.01)
    with pytest.raises(CoordinatorConfigError, match='plain_positions: a plain reference is needed'):
        plain_positions(shaped, np.zeros(3))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([0.0, 0.01, 0.5, 2.5, 2.51, 5.0]), min_size=0, max_size=12),
       st.sampled_from([-1.0, 0.0, 0.01, 0.5, 2.5, 3.0, 5.0, 9.0]))
def test_a_plan_is_cut_where_bisect_cuts_it(starts, t):
    """pieces_up_to (the planner's cut, compiled) is Python's bisect right and left on the
    pieces' start times, ties included; rows past ``count`` are not looked at."""
    import bisect

    from pmlsm_coordinator.reference_kernels import pieces_up_to
    starts = sorted(starts)
    pieces = np.full((len(starts) + 2, 4), -7.0)
    pieces[:len(starts), 0] = starts
    assert pieces_up_to(pieces, len(starts), t, True) == bisect.bisect_right(starts, t)
    assert pieces_up_to(pieces, len(starts), t, False) == bisect.bisect_left(starts, t)
