"""The sample protocol (pmlsm_msgs_py.core.protocol) over arbitrary message sequences.

Properties: nothing outside a receiver's window is ever taken; a refused message changes
nothing; in lockstep the samples taken from a stream that carries the run's own messages
among any amount of foreign, stale, future and duplicate ones are exactly the run's, in
order (what the engine uses at each sample); the drives' arbiter takes only commands for
the sample being stepped (lockstep) or within the watchdog (real time) and applies what an
independent re-statement of the rules says.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmlsm_msgs_py.core.protocol import (DUPLICATE, FOREIGN, FUTURE, STALE, START_GRACE_SAMPLES, CommandArbiter,
                                         CouplingWatch, Freshness, NewestInbox, SampleClock, SequentialInbox,
                                         StateStream, check_run_id, held_axis_setpoint, held_setpoint, run_refusal)

PERIOD_NS = 1_000_000
RUN = 'r1'


class FakeWall:
    """A wall clock the test steps by hand, ns."""

    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


def snapshot(obj: object) -> dict:
    """Every attribute of ``obj`` (arrays as lists), to compare before and after."""
    return copy.deepcopy({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(obj).items()
                          if k not in ('clock', 'wall_ns')})


# -- lockstep -------------------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(depth=st.integers(0, 5),
       events=st.lists(st.one_of(st.tuples(st.just('offer'), st.integers(-3, 12)), st.just(('take', 0))),
                       max_size=60))
def test_sequential_inbox_takes_only_its_window_and_a_refusal_changes_nothing(depth, events):
    box = SequentialInbox(depth)
    for what, k in events:
        if what == 'take':
            if box.ready():
                expected = box.expected
                assert box.take() == ('value', expected)
                assert box.expected == expected + 1
            continue
        before = snapshot(box)
        why = box.offer(k, ('value', k))
        inside = before['expected'] <= k <= before['expected'] + depth
        if why is None:
            assert inside and k not in before['held']
        else:
            assert snapshot(box) == before
            assert why == (STALE if k < before['expected'] else FUTURE if not inside else DUPLICATE)


@settings(max_examples=300, deadline=None)
@given(n=st.integers(2, 60), lost=st.sets(st.integers(0, 59), max_size=20))
def test_a_lost_message_is_skipped_once_the_next_one_comes_and_the_rest_is_taken_in_order(n, lost):
    """One writer sends 0..n-1 in order and some never arrive (never two in a row): each
    arrival takes every sample it can, skipping a lost one once the next comes (skip_lost),
    so every arriving sample is taken once, in order, and none is refused as future (with
    depth 0 the first loss refused everything after it)."""
    lost = {k for k in lost if k - 1 not in lost and 0 < k < n - 1}   # single losses after the first sample
    box: SequentialInbox[int] = SequentialInbox(1)
    taken, skipped = [], 0
    for k in range(n):
        if k in lost:
            continue
        assert box.offer(k, k) is None
        while box.ready() or box.skip_lost():
            skipped = box.expected - len(taken)     # the samples before this one that never came
            taken.append(box.take())
    assert taken == [k for k in range(n) if k not in lost]
    assert skipped == len(lost) and box.expected == n
    assert box.skip_lost() == 0                   # nothing held: nothing to skip


def test_skip_lost_by_hand_skips_one_sample_never_further():
    box: SequentialInbox[str] = SequentialInbox(1)
    assert box.skip_lost() == 0
    box.offer(1, 'b')
    assert box.skip_lost() == 0 and box.expected == 0      # the first sample is never skipped
    box.held.clear()
    box.offer(0, 'a')
    assert box.skip_lost() == 0 and box.take() == 'a'      # the expected one is there: no skip
    assert box.offer(2, 'c') is None                        # 1 lost, 2 came: held within depth 1
    assert box.skip_lost() == 1 and box.expected == 2 and box.take() == 'c'
    assert box.offer(2, 'late') == STALE                    # taken already
    assert box.offer(1, 'late') == STALE                    # the skipped one, coming after all
    assert box.offer(5, 'far') == FUTURE                    # two or more ahead: refused as before
    # a receiver that holds messages far ahead (the coordinator, depth 1000) never jumps to them
    deep: SequentialInbox[str] = SequentialInbox(1000)
    deep.offer(0, 'first')
    assert deep.take() == 'first'
    deep.offer(500, 'forged')
    assert deep.skip_lost() == 0 and deep.expected == 1
    deep.offer(2, 'next')
    assert deep.skip_lost() == 1 and deep.take() == 'next' and deep.skip_lost() == 0



def test_rejoin_moves_only_beyond_the_window_and_drops_what_is_held_before():
    box: SequentialInbox[str] = SequentialInbox(1)
    box.offer(0, 'a')
    assert box.take() == 'a' and box.offer(2, 'c') is None  # expected 1, 2 held (depth 1)
    assert box.rejoin(2, 'c2') == 0 and box.held == {2: 'c'}   # within the window: nothing changes
    assert box.rejoin(0, 'old') == 0 and box.expected == 1     # behind it: nothing either
    assert box.offer(9, 'i') == FUTURE
    assert box.rejoin(9, 'i') == 8 and box.expected == 9 and box.held == {9: 'i'}
    assert box.take() == 'i' and box.offer(10, 'j') is None and box.take() == 'j'
    assert box.offer(8, 'late') == STALE                    # what was skipped stays behind


@given(depth=st.integers(0, 5), expected=st.integers(0, 50), ahead=st.integers(0, 60))
def test_rejoin_is_offer_where_offer_takes_and_a_jump_only_where_it_refuses_future(depth, expected, ahead):
    """Against offer as the oracle: rejoin changes nothing where offer would take the message
    or call it stale, and where offer says future it leaves the inbox expecting that sample
    with that message alone held."""
    box: SequentialInbox[int] = SequentialInbox(depth, first=expected)
    probe: SequentialInbox[int] = SequentialInbox(depth, first=expected)
    k = expected + ahead
    if probe.offer(k, k) == FUTURE:
        assert box.rejoin(k, k) == ahead and box.expected == k and box.held == {k: k}
    else:
        assert box.rejoin(k, k) == 0 and box.expected == expected and box.held == {}

# One event of a received stream: the run's next message, or junk of a kind.
JUNK = st.sampled_from(['foreign', 'stale', 'future', 'duplicate'])


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 40), depth=st.integers(0, 3),
       junk=st.lists(st.tuples(JUNK, st.integers(0, 10 ** 9), st.floats(allow_nan=True)), max_size=80),
       order=st.randoms(use_true_random=False))
def test_lockstep_takes_exactly_the_runs_samples_in_order_among_any_junk(n, depth, junk, order):
    """The run's messages 0..n-1 (value k * 1.5: what the engine uses at sample k) come in
    order, one sample at a time as in lockstep; junk of every kind comes between them. The
    receiver takes the run's samples, each once, in order, and no junk."""
    box: SequentialInbox[float] = SequentialInbox(depth)
    taken: list[tuple[int, float]] = []
    events = ['run'] * n + [('junk', j) for j in junk]
    order.shuffle(events)
    sent = 0

    def receive(k: int, run_id: str, value: float) -> None:
        why = run_refusal(run_id, RUN) or box.offer(k, value)
        if why is None:
            while box.ready():
                kk = box.expected
                taken.append((kk, box.take()))

    for event in events:
        if event == 'run':
            if sent < n:
                receive(sent, RUN, sent * 1.5)
                sent += 1
            continue
        kind, stamp, value = event[1]
        if kind == 'foreign':
            receive(stamp % (box.expected + depth + 2), 'other-run', value)
        elif kind == 'stale' and box.expected > 0:
            receive(stamp % box.expected, RUN, value)
        elif kind == 'future':
            receive(box.expected + depth + 1 + stamp % 1000, RUN, value)
        elif kind == 'duplicate' and box.held:
            receive(sorted(box.held)[stamp % len(box.held)], RUN, value)
    while sent < n:
        receive(sent, RUN, sent * 1.5)
        sent += 1
    assert taken == [(k, k * 1.5) for k in range(n)]


# -- real time ------------------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(window=st.integers(1, 12),
       events=st.lists(st.tuples(st.integers(0, 3_000_000), st.integers(-5, 3000)), max_size=60))
def test_state_stream_never_takes_beyond_its_own_clock(window, events):
    """States offered at arbitrary wall times: one is taken only when newer than the newest
    taken and not beyond the clock's limit; a refused one moves nothing; the limit is never
    below the newest taken + window; and a take moves the present back by one sample at
    most (before the first state: the start-up grace plus the wall time since the first
    offer, which only the first take ends)."""
    wall = FakeWall()
    clock = SampleClock(PERIOD_NS, window, wall)
    stream = StateStream(clock)
    first = None
    for dt_ns, k in events:
        wall.ns += dt_ns
        first = wall.ns if first is None else first
        newest, before = clock.newest, clock.now()
        limit = clock.limit()
        assert limit == before + window and before >= newest
        if newest < 0:
            assert before == START_GRACE_SAMPLES + (wall.ns - first) // PERIOD_NS
        why = stream.offer(k)
        if why is None:
            assert newest < k <= limit
            assert clock.newest == k
            if newest >= 1:
                assert clock.now() >= min(before, k) - 1 and clock.now() >= k
        else:
            assert clock.newest == newest and clock.now() == before
            assert why == (STALE if k <= newest else FUTURE)
            assert k <= newest or k > limit


def test_a_graph_behind_the_wall_clock_keeps_the_window_narrow():
    """The drives 10 % slower than the wall clock (a paced clock that cannot keep up) for
    3 s: the present follows the graph, and a stamp 300 samples ahead of it is refused
    (with a clock that never moves back it would be 300 samples ahead by then)."""
    wall = FakeWall()
    clock = SampleClock(PERIOD_NS, 10, wall)
    stream = StateStream(clock)
    for k in range(1, 3000):
        wall.ns = int(k * 1.1 * PERIOD_NS)
        assert stream.offer(k) is None
    assert clock.now() <= 3000 + 10
    assert stream.offer(2999 + 300) == FUTURE


def test_a_late_take_does_not_lock_the_receiver_out():
    """The lock-out of issue 25: one state taken 11 ms late, then on-time states. With the
    clock anchored at every take, each on-time state after it was refused as future."""
    wall = FakeWall()
    stream = StateStream(SampleClock(PERIOD_NS, 10, wall))
    for k in range(5):                                   # on time: state k taken at k ms
        wall.ns = k * PERIOD_NS
        assert stream.offer(k) is None
    wall.ns = 5 * PERIOD_NS + 11 * PERIOD_NS             # state 5 taken 11 ms after its slot
    assert stream.offer(5) is None
    refused = 0
    for k in range(17, 10_017):                          # then every state on time again
        wall.ns = k * PERIOD_NS
        refused += stream.offer(k) is not None
    assert refused == 0


def test_after_a_stall_of_the_whole_process_the_drives_newest_state_is_taken():
    """The process was stopped 2 s: the receiver first takes the states queued before the
    stop (late), then the drives' newest, 2000 samples on."""
    wall = FakeWall()
    stream = StateStream(SampleClock(PERIOD_NS, 10, wall))
    for k in range(100):
        wall.ns = k * PERIOD_NS
        assert stream.offer(k) is None
    wall.ns = 2100 * PERIOD_NS
    assert stream.offer(100) is None                     # queued before the stop, taken late
    assert stream.offer(2100) is None                    # the drives' present
    for k in range(2101, 2200):
        wall.ns = k * PERIOD_NS
        assert stream.offer(k) is None


def test_state_0_does_not_anchor_the_clock():
    """Real time: state 0 goes out, and the drives' clock starts once it is answered (here
    1 s later). Had state 0 anchored the clock, the window would stay 1000 samples wide."""
    wall = FakeWall()
    clock = SampleClock(PERIOD_NS, 10, wall)
    stream = StateStream(clock)
    assert stream.offer(0) is None
    wall.ns += 1000 * PERIOD_NS                          # the start handshake
    assert clock.limit() == 10                           # before state 1: state 0 + the window
    assert stream.offer(11) == FUTURE
    assert stream.offer(1) is None
    wall.ns += PERIOD_NS
    assert stream.offer(2 + 11) == FUTURE and stream.offer(2) is None


def test_the_clock_follows_a_stalled_receiver_but_not_a_spoofed_stamp():
    wall = FakeWall()
    clock = SampleClock(PERIOD_NS, 10, wall)
    stream = StateStream(clock)
    assert stream.offer(10 ** 9) == FUTURE               # a far-future first state
    assert stream.offer(0) is None
    wall.ns += PERIOD_NS
    assert stream.offer(1) is None
    assert stream.offer(50) == FUTURE                    # 50 ahead, 0 ms later
    wall.ns += 300 * PERIOD_NS                           # the receiver was stalled for 300 ms
    assert stream.offer(301) is None                     # the run's present is inside the window
    assert stream.offer(301 + 11) == FUTURE
    assert stream.offer(300) == STALE


@settings(max_examples=300, deadline=None)
@given(lead=st.integers(0, 2),
       events=st.lists(st.tuples(st.sampled_from(['state', 'msg', 'ask']), st.integers(0, 2_000_000),
                                 st.integers(-5, 80)), max_size=60))
def test_newest_inbox_gives_the_newest_message_for_a_sample_and_never_a_later_one(lead, events):
    wall = FakeWall()
    clock = SampleClock(PERIOD_NS, 10, wall)
    stream = StateStream(clock)
    box: NewestInbox[int] = NewestInbox(clock, lead)
    accepted: list[int] = []
    for what, dt_ns, k in events:
        wall.ns += dt_ns
        if what == 'state':
            stream.offer(k)
        elif what == 'msg':
            before = (box.newest, list(box._items))
            limit = clock.limit(lead)
            why = box.offer(k, k)
            if why is None:
                assert before[0] < k <= limit
                accepted.append(k)
            else:
                assert (box.newest, box._items) == before
        else:
            got = box.for_sample(k)
            kept = accepted[-box.keep:]
            candidates = [a for a in kept if a <= k]
            assert got == ((candidates[-1], candidates[-1]) if candidates else None)


# -- the drives' arbiter -------------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(offers=st.lists(st.tuples(st.integers(0, 2), st.integers(-2, 3), st.floats(-10, 10)), max_size=40))
def test_lockstep_arbiter_takes_the_first_command_for_this_sample_from_each_axis(offers):
    k = 5
    arb = CommandArbiter(3, realtime=False, watchdog_samples=5, hold_samples=5)
    first: dict[int, float] = {}
    for axis, dj, iq in offers:
        j = k + dj
        before = snapshot(arb)
        why = arb.offer(axis, j, iq, k)
        if j == k and axis not in first:
            assert why is None
            first[axis] = iq
        else:
            assert why == (FUTURE if j > k else STALE if j < k else DUPLICATE)
            assert snapshot(arb) == before
    assert arb.complete(np.zeros(3, dtype=bool)) == (len(first) == 3)
    for axis, iq in first.items():
        assert arb.pending[axis] == iq


@settings(max_examples=300, deadline=None)
@given(watchdog=st.integers(1, 6), hold=st.integers(0, 6),
       events=st.lists(st.tuples(st.sampled_from(['cmd', 'tick']), st.integers(0, 2), st.integers(-9, 1),
                                 st.floats(-10, 10)), max_size=80))
def test_realtime_arbiter_holds_the_newest_command_within_hold_and_watchdog(watchdog, hold, events):
    """Against a re-statement of the rules: a drive applies its newest command taken (if it
    answered a sample at most ``hold`` back), else zero; it is overdue past the watchdog
    (before its first command: past the start grace)."""
    arb = CommandArbiter(3, realtime=True, watchdog_samples=watchdog, hold_samples=hold)
    faulted = np.zeros(3, dtype=bool)
    k = 20
    newest: dict[int, tuple[int, float]] = {}
    for what, axis, dj, iq in events:
        if what == 'tick':
            k += 1
            arb.new_sample()
            continue
        j = k + dj
        why = arb.offer(axis, j, iq, k)
        if j > k:
            assert why == FUTURE
        elif j < k - watchdog:
            assert why == STALE
        elif axis in newest and j <= newest[axis][0]:
            assert why == DUPLICATE
        else:
            assert why is None
            newest[axis] = (j, iq)
    applied, all_fresh = arb.applied(k)
    for axis in range(3):
        j, iq = newest.get(axis, (0, 0.0))
        assert applied[axis] == (iq if k - j <= hold else 0.0)
        limit = watchdog if axis in newest else START_GRACE_SAMPLES
        assert arb.overdue(k, faulted)[axis] == (k - j > limit)
    assert all_fresh == all(k - newest.get(a, (0, 0.0))[0] <= hold for a in range(3))


# -- hold policy, coupling, freshness, run ids ------------------------------------------------------

@given(st.lists(st.floats(-1, 1), min_size=1, max_size=8))
def test_held_setpoint_puts_every_axis_where_it_is_at_rest(positions):
    y = np.array(positions)
    r, rate, accel, comp = held_setpoint(y)
    assert rate == accel == 0.0
    np.testing.assert_allclose(r + comp, y, atol=1e-15)
    assert held_axis_setpoint((0.031, 0.2, 3.0, 0.03)) == (0.031, 0.0, 0.0, 0.03)


def test_coupling_watch_by_hand():
    watch = CouplingWatch(timeout_samples=3, timeout_s=2.0)
    assert not watch.lost_realtime(7, 7)                # states 7..10 answered, setpoint 7 the newest
    assert not watch.lost_realtime(8, 7)
    assert not watch.lost_realtime(9, 7)
    assert not watch.lost_realtime(10, 7)               # 3 behind: still coupled
    assert watch.lost_realtime(11, 7)                   # 4 behind, 5 states without a new one: lost
    fresh = CouplingWatch(timeout_samples=3, timeout_s=2.0)
    # none yet: k - (-1) = 1000 is the grace, one state answered per sample
    assert not any(fresh.lost_realtime(k, -1) for k in range(START_GRACE_SAMPLES))
    assert fresh.lost_realtime(START_GRACE_SAMPLES, -1)
    # a stall of the whole process: the drives jump 20 samples ahead in one state, the
    # coordinator answers it next: the axis was given one chance, not twenty
    stalled = CouplingWatch(timeout_samples=3, timeout_s=2.0)
    assert not stalled.lost_realtime(5, 5)
    assert not stalled.lost_realtime(25, 5)
    assert not stalled.lost_realtime(26, 26)
    # a coordinator that stops answering is lost after the limit of states, stall or not
    assert not any(stalled.lost_realtime(k, 26) for k in (27, 28))
    assert stalled.lost_realtime(30, 26)
    assert not watch.lost_lockstep(2.0) and watch.lost_lockstep(2.01)
    assert watch.fresh_lockstep(9, 10) and not watch.fresh_lockstep(8, 10)
    assert watch.fresh_realtime(7, 10) and not watch.fresh_realtime(6, 10) and not watch.fresh_realtime(-1, 0)
    watch.coupled = False
    assert not watch.lost_realtime(10 ** 6, 0)           # lost once, not again


def test_freshness_by_hand():
    f = Freshness(50)
    assert f.check(100, 50) is None                      # 50 behind: fresh
    assert f.check(101, 50) == 'lost' and f.lost
    assert f.check(102, 50) is None                      # still lost, said once
    assert f.check(200, 189) is None                     # 11 behind: not back yet (needs <= 10)
    assert f.check(200, 190) == 'back' and not f.lost
    assert f.check(500, -1) is None                      # none yet: not lost before 10 x timeout
    assert f.check(501, -1) == 'lost'


def test_run_ids():
    assert run_refusal('a1', 'a1') is None and run_refusal('', 'a1') == FOREIGN and run_refusal('a1', '') == FOREIGN
    assert check_run_id('3f2a9c_x-1') == '3f2a9c_x-1' and check_run_id('') == ''
    for bad in ('a@b', 'a b', 'x' * 65, 'ä'):
        with pytest.raises(ValueError, match='run_id'):
            check_run_id(bad)


def test_start_up_waits_nest_as_the_time_outs_do():
    """Lockstep start-up: each wait for a first sample covers the writer gates before it, and
    the waits still nest (estimates < setpoints < commands), for every valid supervision."""
    from pmlsm_msgs_py.core.protocol import START_MATCH_S, first_sample_wait
    from pmlsm_msgs_py.core.supervision import Supervision
    sup = Supervision()
    estimates, setpoint, commands = (first_sample_wait(sup.estimates_timeout_s, 1),
                                     first_sample_wait(sup.coordinator_timeout_s, 1),
                                     first_sample_wait(sup.lockstep_timeout_s, 2))
    assert (estimates, setpoint, commands) == (4.0, 5.0, 10.0)
    assert estimates < setpoint < commands and setpoint - sup.coordinator_timeout_s == START_MATCH_S
    watch = CouplingWatch(3, sup.coordinator_timeout_s)
    assert not watch.lost_lockstep(4.9, k=0) and watch.lost_lockstep(5.01, k=0)   # the first setpoint
    assert watch.lost_lockstep(2.01, k=1)                                        # any later one


@given(e=st.floats(0.01, 100), c=st.floats(0.01, 100), lock=st.floats(0.01, 100))
def test_start_up_waits_nest_whenever_the_time_outs_do(e, c, lock):
    from pmlsm_msgs_py.core.protocol import first_sample_wait
    if e < c < lock:
        assert first_sample_wait(e, 1) < first_sample_wait(c, 1) < first_sample_wait(lock, 2)


def test_a_receiver_that_starts_late_still_starts():
    """A receiver whose first state is far into the run (its process was slow to start on a
    loaded machine: axis2 once refused every one of 4696 states as future) takes it, within
    the start-up grace and then as its wait goes on; a state beyond that is refused."""
    wall = FakeWall()
    stream = StateStream(SampleClock(PERIOD_NS, 10, wall))
    assert stream.offer(START_GRACE_SAMPLES + 500) == FUTURE   # first look: beyond the grace
    wall.ns += 600 * PERIOD_NS                                  # 0.6 s on, the run has moved on
    assert stream.offer(START_GRACE_SAMPLES + 500) is None
    assert stream.offer(START_GRACE_SAMPLES + 500 + 11) == FUTURE   # from then on: its own clock


def test_a_sample_spans_the_samples_since_the_state_taken_before_it():
    """Lockstep takes every state: one sample time. In real time after a stall the next
    state taken is some samples on, and the controllers' dt must span them."""
    from pmlsm_msgs_py.core.protocol import samples_spanned, span_s
    assert samples_spanned(0, None) == 1 and span_s(0, None, 1e-3) == 1e-3     # the first state
    assert samples_spanned(8, 7) == 1 and span_s(8, 7, 1e-3) == 1e-3
    assert samples_spanned(10, 7) == 3 and span_s(10, 7, 1e-3) == 3e-3         # two slots passed
    assert samples_spanned(7, 7) == 1 and samples_spanned(5, 7) == 1           # not newer: one sample
