"""Real-time execution of the graph's nodes: the control thread as a real-time task, the
composed graph's 1 kHz loop, and what keeps blocking work off that loop.

As ros2_control's realtime_tools does it (``configure_sched_fifo``, ``lock_memory``), the
thread that does the 1 kHz work asks for SCHED_FIFO (priority ``PMLSM_RT_PRIORITY``, 1-99,
default 50), locks the process's memory, and has a CPU of its own (``PMLSM_RT_CPUS``; in
the composed graph by default the last CPU, the others taking everything else). Where the
system refuses (an unprivileged user without an rtprio limit), one warning line says how to
grant it and the run goes on at the normal priority. :class:`Scheduling` records what was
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

Log lines of the nodes go out from a thread of their own (:class:`LogRelay`): an rclpy log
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

import ctypes
import errno
import gc
import os
import re
import resource
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pmlsm_msgs_py.core.errors import PmlsmError

__all__ = ['ENV_CPUS', 'ENV_PRIORITY', 'DEFAULT_PRIORITY', 'LogRelay', 'RealtimeLoop', 'YoungCollector',
           'RealtimeRequest', 'Scheduling', 'SchedulingError', 'check_request', 'confine', 'cpu_steal_ticks',
           'lock_memory', 'make_realtime', 'parse_cpus', 'split_cpus', 'steal_ms', 'warning_line']

ENV_PRIORITY = 'PMLSM_RT_PRIORITY'      # SCHED_FIFO priority of the control thread, 1-99
ENV_CPUS = 'PMLSM_RT_CPUS'              # CPUs of the control thread, e.g. "1" or "2,3" or "2-3"
DEFAULT_PRIORITY = 50                   # realtime_tools' default (configure_sched_fifo)
GRANT_HINT = ("to grant it, add '<user> - rtprio 99' and '<user> - memlock unlimited' to "
              "/etc/security/limits.conf (or a file in /etc/security/limits.d/) and log in again")


_DIGITS = re.compile(r'[0-9]+')        # ASCII digits only (str.isdigit takes '²', which int() refuses)


class SchedulingError(PmlsmError, ValueError):
    """A real-time request that cannot be honoured as written (names the variable or option)."""


def cpu_steal_ticks(stat: str = '/proc/stat') -> dict[int, int]:
    """Per CPU, its "steal" time so far (``/proc/stat``, the 8th column): time the
    hypervisor gave this virtual machine's CPU to something else while it had work, in
    USER_HZ ticks. {} where the file or the column is missing (not Linux, an old kernel).
    On a virtual machine no priority inside the guest can prevent it: a run that lost its
    control CPU for 10 ms misses 10 deadlines whatever the graph does."""
    try:
        lines = Path(stat).read_text().splitlines()
    except OSError:
        return {}
    out = {}
    for line in lines:
        name, *values = line.split() or ['']
        if name.startswith('cpu') and _DIGITS.fullmatch(name[3:]) and len(values) >= 8 and _DIGITS.fullmatch(values[7]):
            out[int(name[3:])] = int(values[7])
    return out


def steal_ms(before: dict[int, int], after: dict[int, int]) -> dict[str, float]:
    """The steal time between two :func:`cpu_steal_ticks` readings, ms per CPU (by name)."""
    hz = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100
    return {str(cpu): (after[cpu] - before[cpu]) * 1000.0 / hz for cpu in sorted(after) if cpu in before}


def parse_cpus(text: str, what: str = '--cpus') -> tuple[int, ...]:
    """``"1"``, ``"0,2"``, ``"2-3"`` -> sorted CPU numbers; ``"all"`` -> () (not pinned: the
    control thread and everything else on every CPU); a clear error otherwise."""
    if str(text).strip() == 'all':
        return ()
    cpus: set[int] = set()
    for part in str(text).split(','):
        part = part.strip()
        lo, dash, hi = part.partition('-')
        if not _DIGITS.fullmatch(lo) or (dash and not _DIGITS.fullmatch(hi)):
            raise SchedulingError(f'{what} {text!r}: expected CPU numbers such as 1, 0,2 or 2-3, or all')
        a, b = int(lo), int(hi) if dash else int(lo)
        if b < a:
            raise SchedulingError(f'{what} {text!r}: range {part} runs backwards')
        cpus.update(range(a, b + 1))
    return tuple(sorted(cpus))


def check_request(priority: int, cpus: Sequence[int] | None, available: Sequence[int],
                  what: tuple[str, str] = ('--rt-priority', '--cpus')) -> None:
    """Raise :class:`SchedulingError` unless ``priority`` is in 1-99 and ``cpus`` (if given) are
    CPUs of this machine that leave at least one of ``available`` for the rest."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not 1 <= priority <= 99:
        raise SchedulingError(f'{what[0]} {priority}: allowed 1-99 (SCHED_FIFO priorities)')
    if cpus is None or cpus == ():
        return
    have = sorted(available)
    missing = [c for c in cpus if c not in have]
    if not cpus or missing:
        raise SchedulingError(f'{what[1]} {",".join(map(str, cpus))}: this process may use CPUs '
                              f'{",".join(map(str, have))}; no CPU {",".join(map(str, missing))}')
    if not set(have) - set(cpus):
        raise SchedulingError(f'{what[1]} {",".join(map(str, cpus))}: leaves no CPU for the rest '
                              f'(recorder, viewer, executor housekeeping, logging); CPUs here: '
                              f'{",".join(map(str, have))}')


@dataclass(frozen=True)
class RealtimeRequest:
    """What a real-time process asks for: SCHED_FIFO ``priority`` and the control thread's
    ``cpus`` (None: the composed graph takes the last CPU when there are two or more; a
    node process of its own is not pinned; (): not pinned, every thread on every CPU, for
    a graph whose topics carry much DDS traffic to other processes: confined to the other
    CPU, its middleware threads fell behind (the fault suite's probes))."""

    priority: int = DEFAULT_PRIORITY
    cpus: tuple[int, ...] | None = None

    @classmethod
    def from_environ(cls, environ: dict[str, str] | None = None) -> 'RealtimeRequest':
        env = os.environ if environ is None else environ
        text = env.get(ENV_PRIORITY, '').strip()
        if text and not _DIGITS.fullmatch(text.removeprefix('-')):
            raise SchedulingError(f'{ENV_PRIORITY}={text!r}: allowed 1-99 (SCHED_FIFO priorities)')
        priority = int(text) if text else DEFAULT_PRIORITY
        cpus = parse_cpus(env[ENV_CPUS], ENV_CPUS) if env.get(ENV_CPUS, '').strip() else None
        check_request(priority, cpus, sorted(os.sched_getaffinity(0)), (ENV_PRIORITY, ENV_CPUS))
        return cls(priority, cpus)

    def environ(self) -> dict[str, str]:
        """The variables that hand this request to a node process."""
        env = {ENV_PRIORITY: str(self.priority)}
        if self.cpus is not None:
            env[ENV_CPUS] = ','.join(map(str, self.cpus)) if self.cpus else 'all'
        return env


@dataclass
class Scheduling:
    """What the control thread obtained (the sim's summary: ``realtime.scheduling``)."""

    requested_priority: int
    policy: str = 'SCHED_OTHER'
    priority: int = 0
    cpus: list[int] = field(default_factory=list)          # the control thread's
    other_cpus: list[int] = field(default_factory=list)    # everything else's
    memory_locked: bool = False
    python_arenas_reserved: int = 0      # interpreter arenas mapped and kept before the clock
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def split_cpus(request: RealtimeRequest, available: Sequence[int], composed: bool) -> tuple[list[int], list[int]]:
    """(control CPUs, the others' CPUs). Composed without a request: the last CPU for control,
    the rest for everything else (one CPU: both share it). A process of its own without a
    request: not pinned (every available CPU for both)."""
    have = sorted(available)
    if request.cpus == ():
        return have, have
    if request.cpus is not None:
        control = sorted(request.cpus)
        return control, [c for c in have if c not in control]
    if composed and len(have) >= 2:
        return have[-1:], have[:-1]
    return have, have


def confine(cpus: Sequence[int]) -> None:
    """Pin the calling thread to ``cpus``; threads and processes it starts later inherit them."""
    os.sched_setaffinity(0, set(cpus))


def _has_ipc_lock() -> bool:
    try:
        with open('/proc/self/status') as status:
            caps = next(line for line in status if line.startswith('CapEff:'))
        return bool(int(caps.split()[1], 16) >> 14 & 1)        # CAP_IPC_LOCK is capability 14
    except (OSError, StopIteration, ValueError):
        return False


def lock_memory() -> str | None:
    """mlockall(MCL_CURRENT | MCL_FUTURE) where the limit allows all of it (unlimited
    RLIMIT_MEMLOCK or CAP_IPC_LOCK; with a finite limit MCL_FUTURE would make later
    allocations fail); None if locked, else why not."""
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and not _has_ipc_lock():
        return f'memory not locked (RLIMIT_MEMLOCK {soft} bytes)'
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(1 | 2) != 0:                                # MCL_CURRENT | MCL_FUTURE
        return f'memory not locked (mlockall: {os.strerror(ctypes.get_errno())})'
    return None


#: Python's small-object arenas kept mapped before the clock starts (1 MiB each in CPython
#: 3.10+). Without a reserve, the run maps a fresh arena when its objects outgrow the ones it
#: has; with memory locked (MCL_FUTURE) the kernel populates all 256 pages at that mmap, on
#: the control thread, inside a sample: 256 page faults that cost that sample 1.2-5.5 ms here
#: (2026-12-24, ``page_faults`` in the control loop's account: one such sample in every run
#: of 10 s, at 3.2-4.6 s).
RESERVE_ARENAS = 16
_RESERVE_BUCKET_BITS = 18     # one kept object per 256 KiB of addresses: at least one per arena
_reserve: list[object] = []   # the kept objects (each keeps its arena mapped)


def reserve_arenas(arenas: int = RESERVE_ARENAS) -> int:
    """Map about ``arenas`` of Python's small-object arenas now and keep them for the run.

    pymalloc returns an arena to the system only when every object in it is freed, and
    allocates from the fullest arenas first. So: allocate ``arenas`` MiB of small objects,
    keep one of them in every 256 KiB of addresses (so every arena holds a live object and
    stays mapped), free the rest. The rest of each arena is free pools that any object size
    can use, so later growth fills these arenas before the run maps a new one. Called with
    memory locked, the pages are populated here, before the clock. Returns the number of
    distinct arenas (1 MiB address ranges) the kept objects hold."""
    per_arena = (1 << 20) // 32                  # 32-byte blocks (a float is 24: the 32 class)
    fresh = [float(i) + 0.5 for i in range(arenas * per_arena)]
    seen: set[int] = set()
    for obj in fresh:
        bucket = id(obj) >> _RESERVE_BUCKET_BITS
        if bucket not in seen:
            seen.add(bucket)
            _reserve.append(obj)
    del fresh
    return len({id(obj) >> 20 for obj in _reserve})


def _fifo(priority: int) -> str | None:
    """SCHED_FIFO at ``priority`` for the calling thread (reset to normal in any child it
    forks); None if obtained, else why not."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
        return None
    except PermissionError:
        return f'SCHED_FIFO {priority} not permitted (RLIMIT_RTPRIO {resource.getrlimit(resource.RLIMIT_RTPRIO)[0]})'
    except OSError as exc:
        return f'SCHED_FIFO {priority}: {os.strerror(exc.errno or errno.EINVAL)}'


def make_realtime(request: RealtimeRequest, control: Sequence[int], others: Sequence[int],
                  lock: bool = True) -> Scheduling:
    """Make the calling thread the control thread: pinned to ``control``, SCHED_FIFO at the
    requested priority, memory locked (``lock``). What was refused is in ``warnings`` (the
    caller prints them as one line) and the run goes on without it."""
    got = Scheduling(request.priority, cpus=sorted(control), other_cpus=sorted(others))
    try:
        confine(control)
    except OSError as exc:
        got.warnings.append(f'CPUs {list(control)} not taken ({os.strerror(exc.errno or errno.EINVAL)})')
        got.cpus = sorted(os.sched_getaffinity(0))
    why = _fifo(request.priority)
    if why is None:
        got.policy, got.priority = 'SCHED_FIFO', request.priority
    else:
        got.warnings.append(why)
    if lock:
        why = lock_memory()
        got.memory_locked = why is None
        if why is not None:
            got.warnings.append(why)
    got.python_arenas_reserved = reserve_arenas()
    return got


def take_helper_thread(control: Scheduling, cpus: Sequence[int]) -> str:
    """Make the calling thread a helper of the control thread (the writer for outside
    readers): pinned to ``cpus`` (the others'), at SCHED_FIFO one below the control thread
    (1 where that has 1) where the control thread got SCHED_FIFO, else at the normal
    priority (a thread the control thread starts begins at SCHED_OTHER: it asked for
    SCHED_RESET_ON_FORK). Returns what it got, in words."""
    got = []
    try:
        confine(cpus)
        got.append(f'CPUs {sorted(cpus)}')
    except OSError as exc:
        got.append(f'CPUs {sorted(cpus)} not taken ({os.strerror(exc.errno or errno.EINVAL)})')
    if control.policy != 'SCHED_FIFO':
        return ', '.join(['SCHED_OTHER', *got])
    priority = max(1, control.priority - 1)
    why = _fifo(priority)
    return ', '.join([f'SCHED_FIFO {priority}' if why is None else f'SCHED_OTHER ({why})', *got])


def warning_line(got: Scheduling) -> str | None:
    """The one line a process prints when it did not get all it asked for (None: it did)."""
    if not got.warnings:
        return None
    return ('pmlsm: real time: ' + '; '.join(got.warnings) + ('; the control thread runs at the normal priority'
            if got.policy != 'SCHED_FIFO' else '') + f'; {GRANT_HINT}')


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
                # the messages for readers outside the process (intra.OutsideSender), if any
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


# rclpy keys a log call's severity (and its once / throttle state) by the calling line: one
# line per severity, or the relay's second severity raises "Logger severity cannot be
# changed between calls".
def _debug(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.debug(message, **kwargs)


def _info(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.info(message, **kwargs)


def _warning(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.warning(message, **kwargs)


def _error(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.error(message, **kwargs)


def _fatal(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.fatal(message, **kwargs)


_WRITERS = {'debug': _debug, 'info': _info, 'warning': _warning, 'error': _error, 'fatal': _fatal}


class DeferredLogger:
    """A node's logger whose lines the :class:`LogRelay` writes (every other attribute is the
    rclpy logger's)."""

    def __init__(self, relay: 'LogRelay', logger: Any) -> None:
        self._relay, self._logger = relay, logger

    def _put(self, level: str, message: str, **kwargs: Any) -> bool:
        self._relay.put(self._logger, level, message, kwargs)
        return True

    def debug(self, message: str, **kwargs: Any) -> bool:
        return self._put('debug', message, **kwargs)

    def info(self, message: str, **kwargs: Any) -> bool:
        return self._put('info', message, **kwargs)

    def warning(self, message: str, **kwargs: Any) -> bool:
        return self._put('warning', message, **kwargs)

    warn = warning

    def error(self, message: str, **kwargs: Any) -> bool:
        return self._put('error', message, **kwargs)

    def fatal(self, message: str, **kwargs: Any) -> bool:
        return self._put('fatal', message, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._logger, name)


class LogRelay:
    """Writes the nodes' log lines apart from the callbacks that log them, in order (at most
    ``keep`` waiting; past that the oldest are dropped and counted). :meth:`close` writes
    what is left.

    ``threaded``: from a thread of its own (a node process's own spin loop). Otherwise from
    the real-time loop's slack (:meth:`write_in_slack`, one of its ``slack_work``), on the
    control thread itself: a second Python thread holds the interpreter lock while it writes,
    and where it shares its CPU with other work the kernel can preempt it holding the lock,
    so the control thread waits for a thread of ordinary priority (with the relay threaded, a
    composed run beside two CPU hogs found its first tick 6.6 ms late, with 0.3 ms of the
    control thread's CPU time in that wait, while the relay had "graph matched: starting
    motion" to write; 2026-12-24, ``control_loop.first_ticks_us``)."""

    #: The slack a line is written in, ns (rclpy and rcutils take 20-60 us a line here).
    LINE_SLACK_NS = 150_000
    #: A line waits at most this long for slack; then it is written after the next sample
    #: anyway, one at a time (samples without slack: a held graph's), ns.
    LATE_NS = 100_000_000

    def __init__(self, keep: int = 10_000, threaded: bool = True) -> None:
        self._lines: deque = deque(maxlen=keep)
        self.put_count = 0
        self.written = 0
        self.failed = 0                  # lines rclpy refused to write (the first error kept)
        self.first_error: str | None = None
        self._wake = threading.Event()
        self._stop = False
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._run, name='pmlsm-log', daemon=True)
            self._thread.start()

    def wrap(self, logger: Any) -> DeferredLogger:
        return DeferredLogger(self, logger)

    def put(self, logger: Any, level: str, message: str, kwargs: dict) -> None:
        if self._stop:                   # closed: the caller writes it (the shutdown hooks' lines)
            self.put_count += 1
            self._write_one(logger, level, message, kwargs)
            return
        self._lines.append((logger, level, message, kwargs, time.perf_counter_ns()))
        self.put_count += 1
        if self._thread is not None:
            self._wake.set()

    @property
    def dropped(self) -> int:
        return self.put_count - self.written - len(self._lines)

    def _write_one(self, logger: Any, level: str, message: str, kwargs: dict, _queued_ns: int = 0) -> None:
        """One line; an error of rclpy's (a filter changed between calls) is counted, never
        raised: a log line must not end the relay or the run."""
        try:
            _WRITERS[level](logger, message, kwargs)
        except Exception as exc:
            self.failed += 1
            if self.first_error is None:
                self.first_error = f'{type(exc).__name__}: {exc}'
        self.written += 1

    def _write_all(self) -> None:
        while self._lines:
            self._write_one(*self._lines.popleft())

    def write_in_slack(self, slack_ns: int) -> None:
        """The real-time loop's slack work: the lines that fit in ``slack_ns`` (ns left before
        the next deadline's guard), :data:`LINE_SLACK_NS` each; without slack, one line that
        has waited :data:`LATE_NS`."""
        lines = self._lines
        if not lines:
            return
        start = time.perf_counter_ns()
        if slack_ns < self.LINE_SLACK_NS:
            if start - lines[0][4] >= self.LATE_NS:
                self._write_one(*lines.popleft())
            return
        while lines and slack_ns - (time.perf_counter_ns() - start) >= self.LINE_SLACK_NS:
            self._write_one(*lines.popleft())

    def _run(self) -> None:
        while not self._stop:
            self._wake.wait(0.1)
            self._wake.clear()
            self._write_all()

    def close(self) -> None:
        self._stop = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self._write_all()
