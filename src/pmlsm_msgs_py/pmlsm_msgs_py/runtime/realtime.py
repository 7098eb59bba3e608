"""Real-time execution of the graph's nodes: the composed graph's 1 kHz loop
(:class:`RealtimeLoop`) and its cycle collector (:class:`YoungCollector`). The control
thread as a real-time task is :mod:`.scheduling`; the log lines off the loop,
:mod:`.logrelay`; this docstring tells how the three work together.

As ros2_control's realtime_tools does it (``configure_sched_fifo``, ``lock_memory``), the
thread that does the 1 kHz work asks for SCHED_FIFO (priority ``PMLSM_RT_PRIORITY``, 1-99,
default 50), locks the process's memory, and has a CPU of its own (``PMLSM_RT_CPUS``; in
the composed graph by default the last CPU, the others taking everything else). Where the
system refuses (an unprivileged user without an rtprio limit), one warning line says how to
grant it and the run goes on at the normal priority. :class:`.scheduling.Scheduling` records what was
obtained (the sim's summary and ``metrics.json`` carry it).

The composed graph in real time (:class:`RealtimeLoop`): the **control thread** (the
process's main thread, SCHED_FIFO on its CPU) runs the drives' tick (the sim node's
``on_realtime_tick``) at each sample's absolute deadline and then every in-process delivery
it caused (axes, identifier, coordinator, the commands back to the drives) until the bus is
empty, so a sample is answered within its own period. Between samples it waits in the
executor (``spin_once`` with the time left until the deadline: a blocking wait, never a
busy one), which runs the graph's other work one event at a time: services, parameter
changes, the writer checks, messages from other processes. Those callbacks stay on the
control thread on purpose: every one of them needs the interpreter, which only one thread
runs at a time, and on one thread no node is ever entered twice at once (a housekeeping
thread with rclpy's Python executor was tried: it spent 3 ms of interpreter time per wake-up
building its wait set, and the samples slowed by half). What needs no interpreter goes to
the other CPUs: the middleware's own threads, the bag writer and the viewer processes, and
the log lines.

Log lines of the nodes go out from a thread of their own (:class:`.logrelay.LogRelay`): an rclpy log
call writes the console, the log file and /rosout, and took 0.4 ms (median) to 20 ms here.

While the drives' clock runs, the cycle collector runs only where the loop has slack
(:class:`YoungCollector`): Python's own trigger (every 700 allocations net) would start a
collection wherever it fell, inside a sample too (a young one took up to 0.83 ms and one of
the middle generation 1.1 ms here, under a probe that allocated per sample; the loop itself
leaves next to nothing alive, so this is a guarantee more than a measured gain).

Pure Python and the operating system (os, ctypes, resource); rclpy only through the
executor the caller hands in.
"""
from __future__ import annotations

import gc
import os
import resource
import time
from collections.abc import Callable, Sequence
from typing import Any

from pmlsm_msgs_py.runtime.scheduling import cpu_steal_ticks, steal_ms

__all__ = ['RealtimeLoop', 'YoungCollector']

# -- the composed graph's loop ------------------------------------------------------------------

class YoungCollector:
    """The cycle collector of a real-time loop: from the drives' clock start (:meth:`take_over`,
    when the loop's tick source starts) to its end (:meth:`hand_back`: the loop cancelled or
    left) Python's automatic collection is off, and the loop calls :meth:`after_sample` once
    a sample is answered, with the slack it has before it must stop serving (ns). A
    collection of the youngest generation (what was allocated since the last one and is still
    alive: bounded by ``YOUNG``) runs there when at least ``YOUNG`` objects are waiting and the
    slack is at least ``SLACK_NS``; when the samples leave no such slack, it runs anyway once
    ``FORCE`` objects wait (a bounded cost instead of growing memory). The older generations
    are not collected while the clock runs: one of the middle generation took 1.1 ms here,
    more than a period. What refcounting frees (nearly everything a sample allocates) is
    freed at once either way; only reference cycles that outlived one young collection wait
    for the end of the run, where the automatic collection is on again. A loop whose tick
    source never starts (the fault suite's paced clock: the sim ticks on an rclpy timer) keeps
    Python's automatic collection.

    ``gc_module``: the collector to drive (a fake in tests)."""

    #: Objects waiting before a collection. Python's own trigger is 700 (under a probe that
    #: allocated per sample, such collections took 88 us median and up to 0.83 ms here);
    #: without it the loop leaves next to nothing alive, and this is rarely reached.
    YOUNG = 256
    #: The slack a collection needs, ns (its cost's tail with YOUNG waiting, and a margin).
    SLACK_NS = 150_000
    #: Objects waiting when a collection runs without slack.
    FORCE = 16 * YOUNG
    COST_KEPT = 1 << 12

    def __init__(self, gc_module: Any = gc, clock_ns: Callable[[], int] = time.perf_counter_ns) -> None:
        self.gc, self.clock_ns = gc_module, clock_ns
        self._taken = False
        self._was_enabled = False
        self.collections = 0
        self.forced = 0
        self.cost_ns = [0] * self.COST_KEPT

    def take_over(self) -> None:
        """The clock starts: automatic collection off, and what the start left in the youngest
        generation (every allocation since the nodes were built: discovery, sample 0)
        collected now, before the first deadline."""
        if not self._taken:
            self._taken, self._was_enabled = True, self.gc.isenabled()
            self.gc.disable()
        self.gc.collect(0)

    def hand_back(self) -> None:
        """The clock stopped: Python's automatic collection as it was before."""
        if self._taken:
            self._taken = False
            if self._was_enabled:
                self.gc.enable()

    def after_sample(self, slack_ns: int) -> None:
        waiting = self.gc.get_count()[0]
        if waiting < self.YOUNG or (slack_ns < self.SLACK_NS and waiting < self.FORCE):
            return
        start = self.clock_ns()
        self.gc.collect(0)
        self.cost_ns[self.collections & (self.COST_KEPT - 1)] = self.clock_ns() - start
        self.collections += 1
        self.forced += slack_ns < self.SLACK_NS

    def figures(self) -> dict[str, Any]:
        """Young collections run in the loop, those without slack, and their cost, us."""
        n = min(self.collections, self.COST_KEPT)
        v = sorted(self.cost_ns[:n])
        return {'young_collections': self.collections, 'without_slack': self.forced,
                'cost_us': {'p50': v[n // 2] / 1e3 if n else None, 'max': v[-1] / 1e3 if n else None}}


class RealtimeLoop:
    """The composed graph's control thread in real time (see the module docstring).

    It is the drives' tick source: the sim node calls :meth:`start` once sample 0 has been
    answered, with the wall time (``clock_ns``'s) its sample 0 slot began; from then the loop
    runs the tick at every ``start_ns + j * period_ns`` and drains ``bus`` until it is empty.
    Until ``GUARD_S`` before the next deadline it waits in ``serve`` (an executor's
    ``spin_once(timeout_sec)``: it blocks until an event is ready or the time-out, runs at
    most one event, and returns), draining whatever that queued; the last ``GUARD_S`` it
    sleeps (``time.sleep``, ``clock_nanosleep`` underneath), so that no housekeeping
    callback (a writer check, a parameter service) starts so late that it delays the tick,
    and the wake-up is the kernel's timer, not the executor's. A sample that costs more than
    ``period - GUARD_S`` leaves no time to serve; the executor is then served without waiting
    at least every ``SERVE_EVERY_S``. It never busy-waits. A deadline that has passed when the
    loop gets to it (the process was stalled) is not made up tick by tick: the tick itself
    steps every sample whose slot passed (the drives keep the wall clock), and the loop goes
    on at the next slot. Before the start and after :meth:`cancel` it serves and drains.

    The cycle collector runs only in a sample's slack (:class:`YoungCollector`, ``collector``),
    and so does ``slack_work``: callables the loop calls after every sample with the time left
    before the guard (ns), each deciding whether it fits (the in-process recorder's sending).

    ``freeze``: {tick: seconds}, a fault-injection hook for tests: the control thread stops
    for that long right after that tick (as a stall of the process would)."""

    DONE_EVERY_S = 0.05
    FIRST_KEPT = 10
    IDLE_WAIT_S = 0.01
    COST_KEPT = 1 << 16
    #: The end of a period that only sleeps, s: a chosen margin, not a measured callback
    #: length (with it, --record missed 1.0 / 4.2 % against 8.1 / 5.9 % without, and --view
    #: 0.47 / 0.44 % against 0.74 / 1.21 %: tools/benchmark.py --rt-figures, 2026-12-21 19:30).
    GUARD_S = 0.0003
    #: The longest the executor goes unserved when the samples leave no slack, s.
    SERVE_EVERY_S = 0.05
    #: The slack offered to ``slack_work`` while no clock runs, ns (no deadline to keep).
    IDLE_SLACK_NS = 10_000_000

    def __init__(self, bus: Any, serve: Callable[[float], None], clock_ns: Callable[[], int] = time.perf_counter_ns,
                 freeze: dict[int, float] | None = None, collector: YoungCollector | None = None,
                 slack_work: Sequence[Callable[[int], None]] = ()) -> None:
        self.bus, self.serve, self.clock_ns = bus, serve, clock_ns
        self.slack_work = tuple(slack_work)
        self.freeze = dict(freeze or {})
        self.collector = collector if collector is not None else YoungCollector(clock_ns=clock_ns)
        self._tick: Callable[[], None] | None = None
        self._origin: Callable[[int], None] | None = None   # started without a time: told it here
        self._period = 0
        self._next = 0
        self.ticks = 0
        self.late_wakeups = 0          # deadlines the loop reached after the next one had passed
        self.wake_late_ns = 0          # the latest a tick ran after its deadline, ns
        # What each sample cost the control thread (tick and deliveries), ns: the last
        # COST_KEPT samples, preallocated, and the wake-up's lateness beside it.
        self.cost_ns = [0] * self.COST_KEPT
        self.late_ns = [0] * self.COST_KEPT
        # The control thread's CPU time in the same samples, ns (wall far above it: the
        # thread waited, for the interpreter lock or the kernel).
        self.cpu_ns = [0] * self.COST_KEPT
        # The page faults the control thread took in the same samples (minor + major:
        # getrusage(RUSAGE_THREAD)), to tell a sample slowed by memory from one slowed by work.
        self.faults = [0] * self.COST_KEPT
        # The first FIRST_KEPT ticks, kept apart (how the clock started): lateness, cost, the
        # control thread's CPU time in the tick and since the tick before (or the start), and
        # the steal of its CPU since the start, ns (wall far above CPU: the thread waited, for
        # the interpreter lock or the kernel; CPU with steal: the host took the CPU).
        self.first_ticks: list[tuple[int, int, int, int, int]] = []
        self._cpu_mark = 0
        self._own_cpu: int | None = None
        self._steal_at_start: dict[int, int] = {}

    # the tick source the sim node uses
    def start(self, period_ns: int, start_ns: int | None, callback: Callable[[], None],
              origin: Callable[[int], None] | None = None) -> None:
        """Tick ``callback`` every ``period_ns`` from ``start_ns`` (the wall time its sample 0
        slot began, ns) on. ``start_ns`` None: the slot begins when the loop next has control,
        after what is being delivered now (the rest of sample 0: the identifier's and the
        coordinator's first answers, which come after the commands), the log lines it left and
        the collection of what the start allocated; ``origin(ns)`` is then told that time.
        Started from inside sample 0's deliveries with a time of then, the first tick came
        about 1 ms late in every run, its period taken by that work (2026-12-24,
        ``first_ticks_us``: late 1009-1117 us, 890-970 us of the thread's CPU before it)."""
        self._period, self._tick = int(period_ns), callback
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else []
        self._own_cpu = cpus[0] if len(cpus) == 1 else None      # the control thread's, when pinned
        if start_ns is None:                 # the loop takes over collection at the origin (_run)
            self._origin = origin if origin is not None else (lambda _ns: None)
            return
        self.collector.take_over()
        self._anchor(int(start_ns))

    def _anchor(self, start_ns: int) -> None:
        """Sample 0's slot began at ``start_ns``: the first deadline is one period later."""
        self._steal_at_start = cpu_steal_ticks()
        self._next = start_ns + self._period
        self._cpu_mark = time.thread_time_ns()

    def cancel(self) -> None:
        self._tick = None
        self._origin = None
        self.collector.hand_back()

    @property
    def running(self) -> bool:
        return self._tick is not None

    def figures(self) -> dict[str, Any]:
        """The loop's account (the sim's summary: ``realtime.control_loop``): ticks, late
        wake-ups, per sample the control thread's cost (wall), its CPU time in it and its
        wake-up's lateness, us, and
        the hypervisor's steal time per CPU since the clock started, ms
        (:func:`cpu_steal_ticks`; empty where the system does not say), and what went to
        readers outside the process (``outside_readers``: written and overwritten per topic)."""
        n = min(self.ticks, self.COST_KEPT)

        def pct(values: list[int]) -> dict[str, float | None]:
            if not n:
                return {'p50': None, 'p99': None, 'max': None}
            v = sorted(values[:n])
            return {'p50': v[n // 2] / 1e3, 'p99': v[min(n - 1, (99 * n) // 100)] / 1e3, 'max': v[-1] / 1e3}
        slowest = sorted(range(n), key=self.cost_ns.__getitem__)[-5:][::-1]
        base = self.ticks - n                # the tick of slot 0's oldest kept sample
        return {'ticks': self.ticks, 'late_wakeups': self.late_wakeups, 'sample_cost_us': pct(self.cost_ns),
                'sample_cpu_us': pct(self.cpu_ns),
                'page_faults': {'total': sum(self.faults[:n]), 'max': max(self.faults[:n], default=0),
                                'samples_with': sum(1 for f in self.faults[:n] if f)},
                'slowest_ticks_us': [{'tick': base + (slot - base) % n,
                                      'cost': self.cost_ns[slot] / 1e3, 'cpu': self.cpu_ns[slot] / 1e3,
                                      'page_faults': self.faults[slot]}
                                     for slot in slowest],
                'wake_late_us': pct(self.late_ns),
                'first_ticks_us': [dict(zip(('late', 'cost', 'cpu', 'cpu_before', 'steal'), (v / 1e3 for v in tick)))
                                   for tick in self.first_ticks],
                'collector': self.collector.figures(),
                # the messages for readers outside the process (outside_sender.OutsideSender), if any
                'outside_readers': outside.figures() if (outside := getattr(self.bus, 'outside', None)) else None,
                'cpu_steal_ms': steal_ms(self._steal_at_start, cpu_steal_ticks()) if self._steal_at_start else {}}

    def _keep_first(self, late_ns: int, cost_ns: int, cpu_start_ns: int) -> None:
        """One of the first ticks' account (reading /proc/stat costs about 50 us: only these)."""
        cpu_end = time.thread_time_ns()
        stolen = steal_ms(self._steal_at_start, cpu_steal_ticks()) if self._steal_at_start else {}
        steal = stolen.get(str(self._own_cpu), 0.0) if self._own_cpu is not None else 0.0
        self.first_ticks.append((late_ns, cost_ns, cpu_end - cpu_start_ns, cpu_start_ns - self._cpu_mark,
                                 int(steal * 1e6)))
        self._cpu_mark = time.thread_time_ns()       # this account's own cost is not the next tick's

    def _serve(self, timeout_s: float) -> None:
        self.serve(timeout_s)
        if self.bus.pending:
            self.bus.drain(float('inf'))

    def run(self, done: Callable[[], bool]) -> None:
        """Until ``done()`` (asked every DONE_EVERY_S)."""
        try:
            self._run(done)
        finally:
            self.collector.hand_back()

    def _run(self, done: Callable[[], bool]) -> None:
        asked = served = self.clock_ns()
        every = int(self.DONE_EVERY_S * 1e9)
        guard, serve_every = int(self.GUARD_S * 1e9), int(self.SERVE_EVERY_S * 1e9)
        while True:
            now = self.clock_ns()
            if now - asked >= every:
                asked = now
                if done():
                    return
            if self._tick is None:
                self._serve(self.IDLE_WAIT_S)
                for work in self.slack_work:       # no clock (yet, or any more): no deadline to keep
                    work(self.IDLE_SLACK_NS)
                continue
            if self._origin is not None:       # started from inside a delivery: sample 0's slot begins now
                self.collector.take_over()     # what the rest of sample 0 allocated, before the clock
                origin, self._origin = self._origin, None
                served = now = self.clock_ns()
                self._anchor(now)
                origin(now)
            if now - served >= serve_every:
                self._serve(0.0)               # no slack for a while: one ready event, no wait
                served = now = self.clock_ns()
            while now < self._next:
                left = self._next - now
                if left > guard:
                    self._serve((left - guard) / 1e9)
                    served = self.clock_ns()
                else:
                    time.sleep(left / 1e9)
                now = self.clock_ns()
                if self._tick is None:
                    break
            tick = self._tick
            if tick is None:
                continue
            self.wake_late_ns = max(self.wake_late_ns, now - self._next)
            first = self.ticks < self.FIRST_KEPT
            cpu_start = time.thread_time_ns()
            use = resource.getrusage(resource.RUSAGE_THREAD)
            faults = use.ru_minflt + use.ru_majflt
            tick()
            self.bus.drain(float('inf'))
            slot = self.ticks & (self.COST_KEPT - 1)
            end = self.clock_ns()
            self.cost_ns[slot], self.late_ns[slot] = end - now, now - self._next
            self.cpu_ns[slot] = time.thread_time_ns() - cpu_start
            use = resource.getrusage(resource.RUSAGE_THREAD)
            self.faults[slot] = use.ru_minflt + use.ru_majflt - faults
            if first:
                self._keep_first(now - self._next, end - now, cpu_start)
            self.ticks += 1
            pause = self.freeze.pop(self.ticks, None)
            if pause is not None:
                time.sleep(pause)
            now = self.clock_ns()
            self._next += self._period
            if self._next <= now:
                self.late_wakeups += 1
                self._next += ((now - self._next) // self._period + 1) * self._period
            self.collector.after_sample(self._next - guard - now)
            for work in self.slack_work:
                work(self._next - guard - self.clock_ns())
