"""The sample protocol of the graph: which message a node takes for which sample, and what
it does without one. Pure (no rclpy): every node and the engine use these rules, and the
property tests (tests/unit/test_protocol.py) check them over arbitrary message sequences.

It lives in the contract package beside the message views and the time-outs
(:mod:`~pmlsm_msgs_py.core.supervision`): these are rules of the contract between the nodes,
not control maths, and every package already depends on the contract.

**Samples and clocks.** Every control message is stamped with the sample k it belongs to
(``k * T_s``). A receiver judges a stamp against *its own sample clock*, never against the
wall time since the start of the run:

* lockstep: the sample it is to take next (it has taken every one before); a message is
  taken only inside a small window after it (:class:`SequentialInbox`);
* real time: the newest drive state it has taken, advanced by the wall time since it took
  it (:class:`SampleClock`); a message is taken only up to ``REALTIME_WINDOW_SAMPLES``
  beyond that. The sim steps no faster than the wall clock, so no message of the run can
  be further ahead; after the receiver itself was stalled the clock has advanced by the
  stall, so the run's present is still inside the window.

A refused message changes nothing: the inboxes keep their state, and the nodes call the
controllers only with what an inbox gave them. Refusals have a kind (what the nodes count
them by): ``foreign`` (another run's id), ``stale`` (at or before what was already taken),
``duplicate`` (a second message for a sample already held), ``future`` (beyond the window).

**Without a sample** (the hold policy, written once here):

* a fault in the graph (some node reports ERROR): every axis is held at its position of
  the sample the coordinator (or the engine) learnt of it, :func:`held_setpoint`;
* an axis whose coordinator is lost continues uncoupled on its own reference, or keeps its
  last setpoint still while a fault is active (:func:`held_axis_setpoint`); it re-couples
  only on request, when the setpoints are fresh again (:class:`CouplingWatch`);
* a drive holds its newest valid command for at most ``hold_samples`` samples, then
  applies zero current; a drive whose newest valid command is older than the watchdog
  quick-stops its axis (:class:`CommandArbiter`).
"""
from __future__ import annotations

import re
import time
from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np
from pmlsm_msgs_py.core.errors import SettingError

T = TypeVar('T')

#: The most axes a message names (a scenario's ``axes`` is bounded by it): a message that
#: names more is refused by its size before its names are read (a 10**6-element drive state
#: took 0.24 s to be refused by its names, 2026-12-21).
MAX_AXES = 1000

FOREIGN, STALE, DUPLICATE, FUTURE = 'foreign', 'stale', 'duplicate', 'future'
REFUSALS = (FOREIGN, STALE, DUPLICATE, FUTURE)

#: Real time: how far beyond its own sample clock a receiver takes a message, samples.
#: Covers the delivery jitter between the graph's nodes (a few samples on a loaded 2-core
#: machine); a message further ahead cannot have been sent by this run.
REALTIME_WINDOW_SAMPLES = 10
#: Lockstep: the control topics' history depth (topics.CONTROL_QOS), the most a writer can
#: be ahead of a reader that has fallen behind (a coordinator behind uncoupled axes).
LOCKSTEP_DEPTH_SAMPLES = 1000
#: Real time: before its first setpoint, an axis gives the coordinator this long to start;
#: before its first command, a drive gives its axis as long, samples.
START_GRACE_SAMPLES = 1000
#: Lockstep start-up: the longest a writer holds the first sample until its readers have
#: matched it (:class:`pmlsm_msgs_py.runtime.watching.FirstSampleGate`), s. Matching across processes
#: took more than 1 s on a loaded 2-core machine (2026-12-17: the coordinator's setpoint
#: writer had matched 2 of 3 axes after 1.0 s, and axis1 lost sample 0).
START_MATCH_S = 3.0


def first_sample_wait(timeout_s: float, gates: int) -> float:
    """Lockstep: how long a node waits for the message of the *first* sample it needs, s: its
    time-out plus ``START_MATCH_S`` for each writer gate on the way (the coordinator's before
    the setpoint of sample 0: 1; the coordinator's and the axis's before the commands of
    sample 0: 2; the identifier's before the estimates of sample 0: 1). The start-up waits
    then nest as the time-outs do."""
    return float(timeout_s) + gates * START_MATCH_S


def lockstep_wait(timeout_s: float, first: bool, gates: int) -> float:
    """Lockstep: how long a node waits for the message it needs now, s: ``timeout_s``, or
    :func:`first_sample_wait` when it is the first sample's (``gates`` writer gates before it)."""
    return first_sample_wait(timeout_s, gates) if first else float(timeout_s)

_RUN_ID = re.compile(r'[A-Za-z0-9_-]{0,64}')


def check_run_id(run_id: str) -> str:
    """A run id as the launcher hands it out: up to 64 letters, digits, ``_`` or ``-``."""
    if not isinstance(run_id, str) or not _RUN_ID.fullmatch(run_id):
        raise SettingError(f'run_id = {run_id!r}: up to 64 letters, digits, _ or -')
    return run_id


def run_refusal(message_run_id: str, own_run_id: str) -> str | None:
    """``foreign`` when a message is not of this run, else None."""
    return None if message_run_id == own_run_id else FOREIGN


# -- clocks ---------------------------------------------------------------------------------

class SampleClock:
    """A receiver's own sample clock in real time (see the module docstring).

    The present is the newest state taken, projected forward by the wall time since. A state
    that comes at or beyond the present moves it there; one that comes late (after the
    receiver, or the whole process, was stalled) moves it back by one sample at most, so
    the on-time states after it stay inside the window. (The clock used to re-anchor on
    every take: one take 11 ms late, and every on-time state after it looked like the
    future, for the rest of the run.) A graph that falls behind the wall clock for good
    (the paced clock of the fault suite, a slow machine) pulls the present back one sample
    per state, so the window stays a few samples wide and a spoof far ahead is refused.

    Args:
        period_ns: the sample time, ns.
        window: how far beyond the clock a message is taken, samples.
        wall_ns: the receiver's wall clock, ns (monotonic; a test passes its own).
    """

    def __init__(self, period_ns: int, window: int = REALTIME_WINDOW_SAMPLES,
                 wall_ns: Callable[[], int] | None = None) -> None:
        self.period_ns = int(period_ns)
        self.window = int(window)
        self.wall_ns = wall_ns or time.monotonic_ns
        self.newest = -1              # newest drive-state sample taken (-1: none yet)
        self._anchor = -1             # the most punctual sample taken
        self._at_ns = 0               # wall time it was taken
        self._first_ns: int | None = None   # wall time of the first message judged

    def now(self) -> int:
        """The sample the graph can be at by now. Before the first state: the start-up grace
        (a node may join up to ``START_GRACE_SAMPLES`` into the run, as a drive waits that long
        for its axis) advanced by the wall time since the first message was judged, so a
        receiver that began late still starts instead of refusing the run for ever."""
        wall = self.wall_ns()
        if self.newest < 0:
            if self._first_ns is None:
                self._first_ns = wall
            return START_GRACE_SAMPLES + (wall - self._first_ns) // self.period_ns
        if self._anchor < 0:          # only sample 0 so far: the drives' clock waits for its answers
            return self.newest
        return max(self.newest, self._anchor + (wall - self._at_ns) // self.period_ns)

    def limit(self, lead: int = 0) -> int:
        """The newest sample a message may be for (``lead``: how far that stream runs ahead
        of the drive state, e.g. 1 for setpoints, computed for the next sample)."""
        return self.now() + self.window + lead

    def advance(self, k: int) -> None:
        """The receiver has taken the drive state of sample ``k``: the clock re-anchors on it
        unless an earlier state, projected to now, is further on (``k`` came late). Sample 0
        never anchors it: in real time the drives publish it and start their clock only once
        it has been answered (``SimNode.start_clock``), so it comes before its slot; the
        clock then stands at 0 until state 1."""
        if k <= self.newest:
            return
        self.newest = k
        if k < 1:
            return
        wall = self.wall_ns()
        present = self._anchor + (wall - self._at_ns) // self.period_ns
        if self._anchor < 0 or k >= present:
            self._anchor, self._at_ns = k, wall
        else:                         # late: the present moves back by one sample at most
            self._anchor, self._at_ns = max(k, present - 1), wall


# -- inboxes ------------------------------------------------------------------------------

class SequentialInbox(Generic[T]):
    """Lockstep: messages by sample, taken in order, each once.

    A message for sample k is taken when ``expected <= k <= expected + depth`` and no
    message for k is held; :meth:`take` hands the one for ``expected`` out and moves on.

    Args:
        depth: how far ahead of the expected sample messages are held, samples.
        first: the first sample expected.
    """

    def __init__(self, depth: int, first: int = 0) -> None:
        self.depth = int(depth)
        self.expected = int(first)
        self.first = int(first)
        self.held: dict[int, T] = {}

    def offer(self, k: int, value: T) -> str | None:
        """Hold ``value`` for sample ``k``; the refusal kind if it is not taken (None: taken)."""
        if k < self.expected:
            return STALE
        if k > self.expected + self.depth:
            return FUTURE
        if k in self.held:
            return DUPLICATE
        self.held[k] = value
        return None

    def ready(self, k: int | None = None) -> bool:
        """Whether the message for sample ``k`` (default: the expected one) is in."""
        return (self.expected if k is None else k) in self.held

    def take(self) -> T:
        """The message of the expected sample (it must be :meth:`ready`); expects the next."""
        value = self.held.pop(self.expected)
        self.expected += 1
        return value

    def skip_to(self, k: int) -> None:
        """Expect sample ``k`` next; drop what is held for earlier ones."""
        self.expected = max(self.expected, int(k))
        for old in [s for s in self.held if s < self.expected]:
            del self.held[old]

    def skip_lost(self) -> int:
        """The expected sample's message has not come but the next one has: expect that one, and
        return 1 (0: nothing to skip).

        For a stream of one writer that sends in order (the drive state in lockstep: the sim
        sends k + 1 only once sample k is complete, or timed out for the nodes that did not
        answer it), the next sample's message means the expected one is lost: waiting for it
        would stop the receiver for the rest of the run (every later message refused as
        future). Only one sample is skipped: a message further ahead is not jumped to here (a
        forged one could be), so two lost in a row still stop the receiver, unless the
        writer says it went on without it (:meth:`rejoin`). One ahead grants a
        forger nothing new: a forged message for the expected sample itself, coming first, is
        taken as well (judging messages by their writer is issue 27's)."""
        if self.expected == self.first or self.expected in self.held or self.expected + 1 not in self.held:
            return 0                     # (the first sample is never skipped: each node gates it)
        self.expected += 1
        return 1

    def rejoin(self, k: int, value: T) -> int:
        """Lockstep: the writer went on without this receiver, and its message for sample ``k``,
        beyond the window, says so (the drive state marks the receiving axis's drive stopped:
        the sim waits only for the commands of drives that run). Expect ``k``, drop what is
        held for earlier samples, hold ``value``; return how many samples were skipped (0:
        ``k`` is within the window or behind it, nothing changes; offer it instead).

        Without it, a receiver that fell two or more samples behind such a writer (its process
        stalled, say, while the sim timed its drive out) refused every later message as future
        to the end of the run (coordinator_killed beside two CPU hogs, 2026-12-25: axis2
        refused 1196 states). Skipping costs nothing that could move a motor: the drive of a
        stopped axis applies no command until its fault is reset. (If the fault is reset while
        the receiver is still behind, the sim times it out again and it rejoins then.)"""
        if k <= self.expected + self.depth:
            return 0
        skipped = k - self.expected
        self.held.clear()                # all of them earlier than k
        self.expected = k
        self.held[k] = value
        return skipped


class NewestInbox(Generic[T]):
    """Real time: the newest messages of a stream, by sample, within the receiver's clock.

    A message for sample k is taken when it is newer than every one taken before and not
    beyond ``clock.limit(lead)``. :meth:`for_sample` gives the newest one *for* a sample
    (stamped at or before it), so a setpoint that came early is not applied to the sample
    before its own.

    Args:
        clock: the receiver's sample clock.
        lead: how far the stream runs ahead of the drive state, samples.
        keep: how many of the newest messages are kept.
    """

    def __init__(self, clock: SampleClock, lead: int = 0, keep: int = REALTIME_WINDOW_SAMPLES + 2) -> None:
        self.clock = clock
        self.lead = int(lead)
        self.keep = int(keep)
        self.newest = -1
        self._items: list[tuple[int, T]] = []        # (sample, value), oldest first

    def offer(self, k: int, value: T) -> str | None:
        if k <= self.newest:
            return STALE
        if k > self.clock.limit(self.lead):
            return FUTURE
        self.newest = k
        self._items.append((k, value))
        if len(self._items) > self.keep:
            del self._items[0]
        return None

    def for_sample(self, k: int) -> tuple[int, T] | None:
        """(sample, value) of the newest message stamped at or before ``k`` (None: none)."""
        best = None
        for item in self._items:
            if item[0] <= k:
                best = item
            else:
                break
        return best


class StateStream:
    """Real time: the drive states a node takes, newest first: a state older than or equal to
    the newest taken is stale; one beyond the receiver's clock is from the future. Taking a
    state advances the clock."""

    def __init__(self, clock: SampleClock) -> None:
        self.clock = clock

    def offer(self, k: int) -> str | None:
        if k <= self.clock.newest:
            return STALE
        if k > self.clock.limit():
            return FUTURE
        self.clock.advance(k)
        return None


def span_s(k: int, previous_k: int | None, sample_time_s: float) -> float:
    """The time a controller's sample spans, s: from the previous state it took
    (``previous_k``; None or not older: the first) to state ``k``.

    In lockstep every state is taken, so this is one sample time (but after a lost state,
    :meth:`SequentialInbox.skip_lost`, or a rejoin, :meth:`SequentialInbox.rejoin`). In real time a stall makes
    the drives step the slots that passed with the command they hold, and the next state
    taken is some samples on: a controller's derivatives, integrals and filters must span
    those samples, not one. Taken as one sample, a gap of three tripled the axes' velocity
    estimate and drove the position law rail to rail (2026-12-21: 2.7 mm steady-state error
    at 2.5 % missed deadlines, against 3 um without a miss)."""
    return samples_spanned(k, previous_k) * sample_time_s


def samples_spanned(k: int, previous_k: int | None) -> int:
    """How many samples state ``k`` is on from ``previous_k``, the state taken before it (1
    for the first, or for one not newer): more than 1 after a real-time stall (:func:`span_s`)."""
    return 1 if previous_k is None or k <= previous_k else k - previous_k


# -- the hold policy ------------------------------------------------------------------------

def held_setpoint(positions_m: np.ndarray, reference_m: float | None = None) -> tuple[float, float, float, np.ndarray]:
    """The setpoint that holds every axis at ``positions_m`` (m): (r, dr/dt, d2r/dt2, c)
    with r = ``reference_m`` (default the first axis's position) and c_i = y_i - r, so that
    r + c_i = y_i. A hold whose positions change (an axis held where its drive stops it)
    keeps the r it began with: the axes read r's steps as the reference's."""
    r = float(positions_m[0]) if reference_m is None else float(reference_m)
    return r, 0.0, 0.0, positions_m - r


def held_axis_setpoint(last: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """An uncoupled axis while a fault is active: its last setpoint (r + c, dr/dt, d2r/dt2,
    r) held still (rates 0)."""
    return last[0], 0.0, 0.0, last[3]


class CouplingWatch:
    """An axis's coupling to the coordinator: lost when its setpoints stop coming, re-armed
    only on request and only while they are fresh.

    Args:
        timeout_samples: real time: a newest setpoint this many samples behind the drive
            state loses the coordinator.
        timeout_s: lockstep: the longest wall time to wait for the setpoint of a sample, s.
    """

    def __init__(self, timeout_samples: int, timeout_s: float) -> None:
        self.timeout_samples = int(timeout_samples)
        self.timeout_s = float(timeout_s)
        self.coupled = True
        self._newest_seen = -1        # real time: the newest setpoint at the last state answered
        self._states_since = 0        # real time: states answered since it last moved on

    def lost_realtime(self, k: int, newest_setpoint: int) -> bool:
        """Whether state ``k`` with the newest setpoint for ``newest_setpoint`` (-1: none yet)
        loses the coordinator (before the first setpoint: after ``START_GRACE_SAMPLES``).
        Called once per state answered.

        Lost only when the newest setpoint is more than the limit behind the state *and* the
        axis has answered more than the limit of states since a setpoint last came: the
        coordinator had that many chances to answer and took none. After a stall of the whole
        process the drives jump ahead by the stall (one state, many samples later), and the
        coordinator, stalled alike, answers that state next: not lost."""
        if newest_setpoint != self._newest_seen:
            self._newest_seen, self._states_since = newest_setpoint, 0
        self._states_since += 1
        limit = self.timeout_samples if newest_setpoint >= 0 else START_GRACE_SAMPLES
        return self.coupled and k - newest_setpoint > limit and self._states_since > limit

    def lost_lockstep(self, waited_s: float, k: int = 1) -> bool:
        """Whether waiting ``waited_s`` for the setpoint of sample ``k`` loses the coordinator
        (for sample 0: :func:`first_sample_wait` with the coordinator's gate)."""
        return self.coupled and waited_s > lockstep_wait(self.timeout_s, k == 0, 1)

    def fresh_lockstep(self, newest_setpoint: int, answering: int) -> bool:
        """Lockstep: in sync when the newest setpoint is for the sample being answered or the
        one before (the next one then comes before its state is answered)."""
        return newest_setpoint >= answering - 1

    def fresh_realtime(self, newest_setpoint: int, newest_state: int) -> bool:
        return newest_setpoint >= 0 and newest_state - newest_setpoint <= self.timeout_samples


class Freshness:
    """A stream that may be lost and come back on its own (the coordinator's estimates): lost
    when ``timeout_samples`` behind the state, back when within a fifth of that.

    Before its first message the stream is not lost until ``10 * timeout_samples``."""

    def __init__(self, timeout_samples: int) -> None:
        self.timeout_samples = int(timeout_samples)
        self.lost = False

    def check(self, k: int, newest: int) -> str | None:
        """'lost', 'back' or None (no change) at state ``k`` with the newest message for
        ``newest`` (-1: none yet)."""
        lag = k - newest
        if not self.lost and lag > self.timeout_samples and (newest >= 0 or k > 10 * self.timeout_samples):
            self.lost = True
            return 'lost'
        if self.lost and lag <= max(self.timeout_samples // 5, 1):
            self.lost = False
            return 'back'
        return None


# -- the drives' command arbiter ---------------------------------------------------------------

class CommandArbiter:
    """Which current command every drive applies at each sample, and its watchdog.

    Lockstep: the command for sample k is the one stamped k (one per axis); the sample is
    stepped once every live axis has one. Real time: each drive keeps its newest valid
    command (one that comes a few samples late still replaces an older one), applies it for
    at most ``hold_samples`` samples after the sample it answered, then zero current; a
    drive whose newest valid command is older than ``watchdog_samples`` (before its first
    one: ``START_GRACE_SAMPLES``) is to be quick-stopped.

    Args:
        n: number of axes.
        realtime: real time (else lockstep).
        watchdog_samples, hold_samples: see above, samples.
    """

    def __init__(self, n: int, realtime: bool, watchdog_samples: int, hold_samples: int) -> None:
        self.realtime = realtime
        self.watchdog_samples = int(watchdog_samples)
        self.hold_samples = int(hold_samples)
        self.pending = np.zeros(n)                  # lockstep: i_q* for the sample being stepped, A
        self.answered = np.zeros(n, dtype=bool)     # a command for the sample being stepped is in
        self.held = np.zeros(n)                     # real time: newest valid command, A
        self.held_sample = np.full(n, -1, dtype=np.int64)
        self.last_valid = np.zeros(n, dtype=np.int64)   # sample of the newest valid command
        self.armed = np.zeros(n, dtype=bool)            # a first valid command came
        self.late_applied = 0

    def refusal(self, axis: int, j: int, k: int) -> str | None:
        """Why a valid command of ``axis`` for sample ``j`` is not taken while the drives are at
        sample ``k`` (None: it would be); changes nothing."""
        if j > k:
            return FUTURE
        if not self.realtime:
            if j < k:
                return STALE
            return DUPLICATE if self.answered[axis] else None
        if j < k - self.watchdog_samples:
            return STALE
        return DUPLICATE if j <= self.held_sample[axis] else None

    def take(self, axis: int, j: int, iq_A: float, k: int) -> None:
        """Take the command (``refusal`` said None): lockstep, for this sample; real time, as
        the drive's newest."""
        if self.realtime:
            self.held[axis], self.held_sample[axis] = iq_A, j
            if j < k:
                self.late_applied += 1
        else:
            self.pending[axis] = iq_A
        if j == k:
            self.answered[axis] = True
        self.last_valid[axis] = max(self.last_valid[axis], j)
        self.armed[axis] = True

    def offer(self, axis: int, j: int, iq_A: float, k: int) -> str | None:
        """:meth:`refusal`, and :meth:`take` if there is none."""
        why = self.refusal(axis, j, k)
        if why is None:
            self.take(axis, j, iq_A, k)
        return why

    def new_sample(self) -> None:
        """The drives moved on to the next sample: nobody has answered it yet."""
        self.answered[:] = False

    def complete(self, faulted: np.ndarray) -> bool:
        """Lockstep: every axis that is not faulted has answered."""
        return bool((self.answered | faulted).all())

    def overdue(self, k: int, faulted: np.ndarray) -> np.ndarray:
        """Real time, at sample ``k``: the live drives whose newest valid command is older than
        the watchdog (before the first one: ``START_GRACE_SAMPLES``)."""
        limit = np.where(self.armed, self.watchdog_samples, START_GRACE_SAMPLES)
        return ~faulted & (k - self.last_valid > limit)

    def applied(self, k: int) -> tuple[np.ndarray, bool]:
        """Real time: the currents the drives apply over sample ``k`` (A) and whether every
        drive still had a command young enough to hold (False: some coast at zero)."""
        fresh = k - self.last_valid <= self.hold_samples
        if fresh.all():
            return self.held, True
        return np.where(fresh, self.held, 0.0), False

    def command_age(self, k: int, faulted: np.ndarray) -> int:
        """The oldest command a live, armed drive holds at sample ``k``, samples (0: none)."""
        live = self.armed & ~faulted
        return int((k - self.last_valid[live]).max()) if live.any() else 0

    def reset(self, axes: np.ndarray, k: int) -> None:
        """Drives ``axes`` (mask) were reset at sample ``k``: their watchdog starts afresh."""
        self.last_valid[axes] = k
        self.held_sample[axes] = -1
        self.held[axes] = 0.0
