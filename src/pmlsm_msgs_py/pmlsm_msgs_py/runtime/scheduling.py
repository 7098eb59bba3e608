"""The control thread as a real-time task, as ros2_control's realtime_tools does it
(``configure_sched_fifo``, ``lock_memory``): the request (:class:`RealtimeRequest`:
``PMLSM_RT_PRIORITY``, 1-99, default 50; ``PMLSM_RT_CPUS``), its checks, the CPUs split
between the control thread and the rest, SCHED_FIFO, locked memory and reserved arenas, and
what was obtained (:class:`Scheduling`, in the sim's summary and ``metrics.json``). Where the
system refuses, one warning line says how to grant it and the run goes on at the normal
priority. The host's steal of the CPUs (``/proc/stat``) is read here too.

Pure Python and the operating system (os, ctypes, resource)."""
from __future__ import annotations

import ctypes
import errno
import os
import re
import resource
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pmlsm_msgs_py.core.errors import PmlsmError

__all__ = ['DEFAULT_PRIORITY', 'ENV_CPUS', 'ENV_PRIORITY', 'GRANT_HINT', 'RealtimeRequest', 'Scheduling',
           'SchedulingError', 'check_request', 'confine', 'cpu_steal_ticks', 'lock_memory', 'make_realtime',
           'parse_cpus', 'reserve_arenas', 'split_cpus', 'steal_ms', 'take_helper_thread', 'warning_line']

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
