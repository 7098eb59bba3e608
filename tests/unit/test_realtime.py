"""The real-time module (pmlsm_msgs_py.runtime.realtime): the request's checks, the CPU split, the
control loop on a clock of the test's, the log relay, and the scheduler request and its
fallback in a child process that may not have SCHED_FIFO."""
from __future__ import annotations

import json
import mmap
import os
import subprocess
import sys
import threading

import pytest

from pmlsm_msgs_py.runtime import logrelay, realtime as rt, scheduling


def test_cpu_lists_by_hand():
    assert scheduling.parse_cpus('1') == (1,)
    assert scheduling.parse_cpus('0,2') == (0, 2)
    assert scheduling.parse_cpus('2-3,1') == (1, 2, 3)
    assert scheduling.parse_cpus('all') == ()
    for bad in ('', 'a', '1-', '3-1', '1;2', '-1', '\u00b2'):
        with pytest.raises(scheduling.SchedulingError, match='--cpus'):
            scheduling.parse_cpus(bad)


def test_requests_outside_the_allowed_range_name_the_option():
    for priority in (0, 100, -5):
        with pytest.raises(scheduling.SchedulingError, match=r'--rt-priority .*1-99'):
            scheduling.check_request(priority, None, [0, 1])
    with pytest.raises(scheduling.SchedulingError, match=r'--cpus 7: .*no CPU 7'):
        scheduling.check_request(50, (7,), [0, 1])
    with pytest.raises(scheduling.SchedulingError, match='leaves no CPU for the rest'):
        scheduling.check_request(50, (0, 1), [0, 1])
    scheduling.check_request(1, (1,), [0, 1])
    scheduling.check_request(99, None, [0])


def test_the_environment_hands_the_request_to_node_processes():
    cpus = sorted(os.sched_getaffinity(0))
    request = scheduling.RealtimeRequest(70, (cpus[-1],))
    env = request.environ()
    assert env == {scheduling.ENV_PRIORITY: '70', scheduling.ENV_CPUS: str(cpus[-1])}
    if len(cpus) >= 2:
        assert scheduling.RealtimeRequest.from_environ(env) == request
    assert scheduling.RealtimeRequest.from_environ({}) == scheduling.RealtimeRequest(scheduling.DEFAULT_PRIORITY, None)
    with pytest.raises(scheduling.SchedulingError, match=scheduling.ENV_PRIORITY):
        scheduling.RealtimeRequest.from_environ({scheduling.ENV_PRIORITY: 'high'})
    with pytest.raises(scheduling.SchedulingError, match=scheduling.ENV_PRIORITY):
        scheduling.RealtimeRequest.from_environ({scheduling.ENV_PRIORITY: '0'})
    for bad in ('--5', '\u00b2'):
        with pytest.raises(scheduling.SchedulingError, match=scheduling.ENV_PRIORITY):
            scheduling.RealtimeRequest.from_environ({scheduling.ENV_PRIORITY: bad})


def test_cpu_split():
    default = scheduling.RealtimeRequest()
    assert scheduling.split_cpus(default, [0, 1], composed=True) == ([1], [0])
    assert scheduling.split_cpus(default, [0, 1, 2, 3], composed=True) == ([3], [0, 1, 2])
    assert scheduling.split_cpus(default, [0], composed=True) == ([0], [0])          # one CPU: shared
    assert scheduling.split_cpus(default, [0, 1], composed=False) == ([0, 1], [0, 1])   # a node process: not pinned
    assert scheduling.split_cpus(scheduling.RealtimeRequest(50, (0,)), [0, 1], composed=True) == ([0], [1])
    assert scheduling.split_cpus(scheduling.RealtimeRequest(50, ()), [0, 1], composed=True) == ([0, 1], [0, 1])   # all
    assert scheduling.RealtimeRequest(50, ()).environ()[scheduling.ENV_CPUS] == 'all'
    assert scheduling.RealtimeRequest.from_environ({scheduling.ENV_CPUS: 'all'}).cpus == ()


class FakeClock:
    """The loop's clock: time moves only when the loop waits (serve) or a tick works."""

    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


class FakeBus:
    def __init__(self) -> None:
        self.drained = 0
        self.pending = False

    def drain(self, max_s: float) -> int:
        self.drained += 1
        return 0


def test_the_loop_ticks_at_absolute_deadlines_and_skips_the_slots_a_stall_passed(monkeypatch):
    """Ticks that cost 300 us each come at 1, 2, 3 ms...; a tick that took 20.3 ms (a stall)
    is followed by the next slot after it, not by 20 make-up ticks; every wait is a blocking
    serve up to GUARD_S before the deadline and then a sleep to it, never a spin."""
    clock, bus = FakeClock(), FakeBus()
    waits: list[tuple[str, float]] = []

    def serve(timeout_s: float) -> None:
        waits.append(('serve', timeout_s))
        clock.ns += int(round(timeout_s * 1e9))

    def sleep(s: float) -> None:
        waits.append(('sleep', s))
        clock.ns += int(round(s * 1e9))
    monkeypatch.setattr(rt.time, 'sleep', sleep)
    loop = rt.RealtimeLoop(bus, serve, clock_ns=clock)
    ticks: list[int] = []

    def tick() -> None:
        ticks.append(clock.ns)
        clock.ns += 20_300_000 if len(ticks) == 5 else 300_000
        if len(ticks) == 12:
            loop.cancel()
    loop.start(1_000_000, 0, tick)
    loop.run(lambda: not loop.running)
    assert ticks[:5] == [1_000_000, 2_000_000, 3_000_000, 4_000_000, 5_000_000]
    assert ticks[5] == 26_000_000                     # the first slot after the stall ended (25.3 ms)
    assert ticks[6:] == [27_000_000 + 1_000_000 * j for j in range(6)]
    assert loop.late_wakeups == 1
    # per period: a blocking serve up to the guard, then a sleep of the guard (then,
    # cancelled, the idle waits of 10 ms)
    timed = waits[:24]
    assert [w[0] for w in timed] == ['serve', 'sleep'] * 12
    assert timed[2] == ('serve', pytest.approx(0.001 - 0.0003 - loop.GUARD_S))
    assert all(w[1] == pytest.approx(loop.GUARD_S) for w in timed[1::2])
    assert all(w == ('serve', loop.IDLE_WAIT_S) for w in waits[24:])
    figures = loop.figures()
    assert figures['ticks'] == 12 and figures['sample_cost_us']['max'] == pytest.approx(20_300.0)
    assert figures['sample_cost_us']['p50'] == pytest.approx(300.0)
    # the first 10 ticks kept apart: each on time (the one after the stall runs at the start of
    # the first slot after it), 300 us each but the stall
    first = figures['first_ticks_us']
    assert [(t['late'], t['cost']) for t in first] == [(0.0, 20_300.0 if j == 4 else 300.0) for j in range(10)]
    # the thread's own CPU time (real: the fake clock does not move it) and its CPU's steal
    assert all(t['cpu'] >= 0.0 and t['cpu_before'] >= 0.0 and t['steal'] >= 0.0 for t in first)
    # the slowest ticks by number (the stall was the fifth, tick 4), then the 300 us ones
    slowest = figures['slowest_ticks_us']
    assert len(slowest) == 5 and slowest[0]['tick'] == 4 and slowest[0]['cost'] == pytest.approx(20_300.0)
    assert all(t['cost'] == pytest.approx(300.0) and 0 <= t['tick'] < 12 for t in slowest[1:])
    assert figures['outside_readers'] is None          # this bus writes nothing for outside readers
    bus.outside = type('Outside', (), {'figures': lambda self: {'sent': {'/a': 3}}})()
    assert loop.figures()['outside_readers'] == {'sent': {'/a': 3}}


def test_a_clock_started_from_inside_a_delivery_begins_when_that_delivery_and_its_slack_work_end(monkeypatch):
    """The sim starts the drives' clock from inside sample 0's deliveries (the last command
    of sample 0); the identifier's and the coordinator's answers and the log lines come after
    it. With start_ns None the slot of sample 0 begins when the loop has control again: the
    origin it is told is after all that, and the first tick is one period later, on time
    (with the time of the start itself, that work came out of the first period: every run's
    first tick was about 1 ms late)."""
    clock, bus = FakeClock(), FakeBus()
    monkeypatch.setattr(rt.time, 'sleep', lambda s: setattr(clock, 'ns', clock.ns + int(round(s * 1e9))))
    origins: list[int] = []
    ticks: list[int] = []
    loop = None

    def tick() -> None:
        ticks.append(clock.ns)
        clock.ns += 200_000
        if len(ticks) == 3:
            loop.cancel()

    def serve(timeout_s: float) -> None:
        if not origins and loop.ticks == 0 and not loop.running and clock.ns >= 30_000_000:
            clock.ns += 100_000                               # sample 0's commands ...
            loop.start(1_000_000, None, tick, origin=origins.append)
            clock.ns += 900_000                               # ... then the rest of sample 0
        else:
            clock.ns += int(round(timeout_s * 1e9))

    def slack(left_ns: int) -> None:
        if loop.running and not origins:
            clock.ns += 150_000                               # the log lines sample 0 left
    loop = rt.RealtimeLoop(bus, serve, clock_ns=clock, slack_work=[slack])
    loop.run(lambda: bool(ticks) and not loop.running)
    assert len(origins) == 1
    started = 30_000_000 + 100_000
    assert origins[0] == started + 900_000 + 150_000          # after the delivery and the slack work
    assert ticks == [origins[0] + 1_000_000 * j for j in (1, 2, 3)]
    assert [t['late'] for t in loop.figures()['first_ticks_us']] == [0.0, 0.0, 0.0]
    assert loop.late_wakeups == 0


def test_samples_without_slack_still_serve_the_executor_every_serve_every_s(monkeypatch):
    """Ticks of 0.8 ms leave less than the guard: the loop only sleeps to each deadline, and
    serves the executor without waiting (timeout 0) once every SERVE_EVERY_S."""
    clock, bus = FakeClock(), FakeBus()
    serves: list[tuple[int, float]] = []
    monkeypatch.setattr(rt.time, 'sleep', lambda s: setattr(clock, 'ns', clock.ns + int(round(s * 1e9))))
    def serve(timeout_s: float) -> None:
        serves.append((clock.ns, timeout_s))
        clock.ns += int(round(timeout_s * 1e9))
    loop = rt.RealtimeLoop(bus, serve, clock_ns=clock)

    def tick() -> None:
        clock.ns += 800_000
        if loop.ticks + 1 == 200:
            loop.cancel()
    loop.start(1_000_000, 0, tick)
    loop.run(lambda: not loop.running)
    during = [(at, t) for at, t in serves if 1_000_000 <= at < 200_000_000]   # after the first tick
    assert all(t == 0.0 for _, t in during)
    gaps = [b - a for (a, _), (b, _) in zip(during, during[1:])]
    assert 3 <= len(during) <= 5 and all(g <= loop.SERVE_EVERY_S * 1e9 + 1_000_000 for g in gaps)


def test_the_freeze_hook_stops_the_control_thread_after_its_tick(monkeypatch):
    clock, bus = FakeClock(), FakeBus()
    slept: list[float] = []
    monkeypatch.setattr(rt.time, 'sleep', lambda s: (slept.append(s), setattr(clock, 'ns', clock.ns + int(s * 1e9))))
    loop = rt.RealtimeLoop(bus, lambda t: setattr(clock, 'ns', clock.ns + int(round(t * 1e9))), clock_ns=clock,
                           freeze={3: 0.020})
    ticks: list[int] = []

    def tick() -> None:
        ticks.append(clock.ns)
        if len(ticks) == 5:
            loop.cancel()
    loop.start(1_000_000, 0, tick)
    loop.run(lambda: not loop.running)
    assert 0.020 in slept and all(s == 0.020 or s <= loop.GUARD_S + 1e-9 for s in slept)
    assert ticks == [1_000_000, 2_000_000, 3_000_000, 24_000_000, 25_000_000]


class FakeLogger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str) -> None:
        self.lines.append(('info', message))

    def warning(self, message: str) -> None:
        self.lines.append(('warning', message))

    def error(self, message: str) -> None:
        self.lines.append(('error', message))


def test_a_line_rclpy_refuses_is_counted_and_the_relay_goes_on():
    class Refusing(FakeLogger):
        def info(self, message: str) -> None:
            raise ValueError('Requested logging filters cannot be changed between calls.')
    relay = logrelay.LogRelay()
    logger = Refusing()
    deferred = relay.wrap(logger)
    deferred.info('refused')
    deferred.error('kept')
    relay.close()
    assert logger.lines == [('error', 'kept')] and relay.failed == 1 and 'filters' in relay.first_error


def test_the_log_relay_writes_every_line_in_order_and_after_close_at_once():
    relay = logrelay.LogRelay()
    logger = FakeLogger()
    deferred = relay.wrap(logger)
    deferred.info('a')
    deferred.warning('b')
    deferred.warn('c')
    deferred.error('d')
    relay.close()
    assert logger.lines == [('info', 'a'), ('warning', 'b'), ('warning', 'c'), ('error', 'd')]
    deferred.error('after')                       # a shutdown hook's line, after the relay closed
    assert logger.lines[-1] == ('error', 'after') and relay.dropped == 0


def test_without_a_thread_the_relay_writes_in_the_loops_slack_and_a_late_line_without_it(monkeypatch):
    """In a composed real-time run no Python thread runs beside the control thread: the
    relay writes in the slack the loop offers, LINE_SLACK_NS a line (each line here costs
    40 us of a fake clock), and without slack it writes one line that has waited LATE_NS."""
    clock = FakeClock()
    monkeypatch.setattr(rt.time, 'perf_counter_ns', clock)
    before = {t.name for t in threading.enumerate()}

    class Slow(FakeLogger):
        def info(self, message: str) -> None:
            clock.ns += 40_000
            super().info(message)
    relay = logrelay.LogRelay(threaded=False)
    assert {t.name for t in threading.enumerate()} == before          # no thread of its own
    logger = Slow()
    deferred = relay.wrap(logger)
    for i in range(9):
        deferred.info(f'line {i}')
    relay.write_in_slack(100_000)                 # less than a line's slack: nothing yet
    assert logger.lines == []
    # 400 us: a line while at least 150 us are left, i.e. at 0, 40, ... 240 us: 7 lines
    relay.write_in_slack(400_000)
    assert logger.lines == [('info', f'line {i}') for i in range(7)]
    relay.write_in_slack(0)                       # no slack, and line 7 has not waited LATE_NS
    assert len(logger.lines) == 7
    clock.ns += logrelay.LogRelay.LATE_NS               # now it has: one line, no more
    relay.write_in_slack(0)
    assert logger.lines[-1] == ('info', 'line 7') and len(logger.lines) == 8
    relay.close()                                 # the rest at once
    assert logger.lines[-1] == ('info', 'line 8') and relay.dropped == 0 and relay.written == 9


_CHILD = r'''
import json, os, resource, sys
from pmlsm_msgs_py.runtime import scheduling
if os.geteuid() == 0:                 # root passes any RLIMIT_RTPRIO: become nobody, who may not
    os.setgid(65534); os.setuid(65534)
resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
got = scheduling.make_realtime(scheduling.RealtimeRequest(50, None), sorted(os.sched_getaffinity(0)), [])
print(json.dumps({'got': got.as_dict(), 'line': scheduling.warning_line(got),
                  'policy': os.sched_getscheduler(0)}))
'''


def test_where_sched_fifo_is_not_permitted_one_line_says_how_to_grant_it_and_the_run_goes_on():
    out = subprocess.run([sys.executable, '-c', _CHILD], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc['got']['policy'] == 'SCHED_OTHER' and doc['got']['priority'] == 0
    assert doc['policy'] == os.SCHED_OTHER
    assert any('SCHED_FIFO 50 not permitted' in w for w in doc['got']['warnings'])
    line = doc['line']
    assert '\n' not in line and 'limits.conf' in line and 'rtprio' in line and 'normal priority' in line


def _capable(bit: int) -> bool:
    """Whether this process holds capability ``bit`` (CAP_SYS_NICE 23, CAP_IPC_LOCK 14)."""
    with open('/proc/self/status') as status:
        caps = next(line for line in status if line.startswith('CapEff:'))
    return bool(int(caps.split()[1], 16) >> bit & 1)


CAN_FIFO = _capable(23) and _capable(14)       # root in a container may have neither


@pytest.mark.skipif(not CAN_FIFO, reason='SCHED_FIFO and mlockall need CAP_SYS_NICE and CAP_IPC_LOCK here')
def test_where_permitted_the_control_thread_gets_sched_fifo_and_its_cpu():
    child = r'''
import json, os
from pmlsm_msgs_py.runtime import scheduling
cpus = sorted(os.sched_getaffinity(0))
got = scheduling.make_realtime(scheduling.RealtimeRequest(42, None), cpus[-1:], cpus[:-1])
print(json.dumps({'got': got.as_dict(), 'policy': os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK,
                  'prio': os.sched_getparam(0).sched_priority, 'cpus': sorted(os.sched_getaffinity(0)),
                  'child': os.popen('python3 -c "import os; print(os.sched_getscheduler(0))"').read().strip()}))
'''
    out = subprocess.run([sys.executable, '-c', child], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc['got']['policy'] == 'SCHED_FIFO' and doc['policy'] == os.SCHED_FIFO and doc['prio'] == 42
    assert doc['cpus'] == doc['got']['cpus'] and doc['got']['memory_locked'] and not doc['got']['warnings']
    assert doc['child'] == str(os.SCHED_OTHER)          # a child it starts runs at the normal priority



class FakeGc:
    """The collector's counters as the loop sees them: ``waiting`` objects in the youngest
    generation; a collection empties it and is recorded with the clock's time."""

    def __init__(self, clock: FakeClock) -> None:
        self.clock, self.enabled, self.waiting = clock, True, 0
        self.collected: list[tuple[int, int]] = []

    def isenabled(self) -> bool:
        return self.enabled

    def disable(self) -> None:
        self.enabled = False

    def enable(self) -> None:
        self.enabled = True

    def get_count(self) -> tuple[int, int, int]:
        return (self.waiting, 0, 0)

    def collect(self, generation: int) -> int:
        self.collected.append((generation, self.clock.ns))
        self.clock.ns += 40_000                     # 40 us of collecting
        self.waiting = 0
        return 0


def _run_with_gc(monkeypatch, cost_ns, allocations: int, ticks: int):
    clock, bus = FakeClock(), FakeBus()
    monkeypatch.setattr(rt.time, 'sleep', lambda s: setattr(clock, 'ns', clock.ns + int(round(s * 1e9))))
    fake = FakeGc(clock)
    collector = rt.YoungCollector(fake, clock_ns=clock)
    loop = rt.RealtimeLoop(bus, lambda t: setattr(clock, 'ns', clock.ns + int(round(t * 1e9))), clock_ns=clock,
                           collector=collector)
    starts: list[int] = []
    enabled_during: list[bool] = []

    def tick() -> None:
        starts.append(clock.ns)
        enabled_during.append(fake.enabled)
        clock.ns += cost_ns(len(starts))
        fake.waiting += allocations
        if len(starts) == ticks:
            loop.cancel()
    fake.waiting = 5000                              # what the start left
    loop.start(1_000_000, 0, tick)
    loop.run(lambda: not loop.running)
    return fake, collector, starts, enabled_during


def test_the_collector_runs_only_in_a_samples_slack_and_never_delays_a_tick(monkeypatch):
    """Python's automatic collection is off while the loop runs (on again after); what the
    start left is collected before the clock; then a young collection runs once YOUNG
    objects wait, right after a sample that leaves SLACK_NS before the guard: every tick
    stays on its deadline. Samples of 0.4 ms, 100 objects each: one collection every third
    sample."""
    fake, collector, starts, enabled_during = _run_with_gc(monkeypatch, lambda j: 400_000, 100, 30)
    assert fake.enabled and not any(enabled_during)
    assert fake.collected[0] == (0, 0)               # before the clock: at start(), time 0
    assert starts == [1_000_000 * (j + 1) for j in range(30)]
    during = [at for _, at in fake.collected[1:]]
    assert all(g == 0 for g, _ in fake.collected)
    assert len(during) == 30 // 3                   # 300 >= YOUNG objects wait after every third sample
    # each right after a sample's end (deadline + 0.4 ms), never in the last guard + slack
    assert all(at % 1_000_000 == 400_000 for at in during)
    figures = collector.figures()
    assert figures['young_collections'] == 10 and figures['without_slack'] == 0
    assert figures['cost_us']['max'] == pytest.approx(40.0)


def test_without_slack_the_collector_waits_and_collects_only_at_force(monkeypatch):
    """Samples of 0.6 ms leave 0.1 ms before the guard, less than SLACK_NS: nothing is
    collected until FORCE objects wait; then one collection, counted as without slack."""
    fake, collector, starts, _ = _run_with_gc(monkeypatch, lambda j: 600_000, 256, 40)
    during = fake.collected[1:]
    assert len(during) == 40 * 256 // collector.FORCE == 2
    figures = collector.figures()
    assert figures['young_collections'] == 2 and figures['without_slack'] == 2
    assert starts == [1_000_000 * (j + 1) for j in range(40)]


def test_slack_work_is_offered_the_time_left_before_the_guard_after_every_sample(monkeypatch):
    """Ticks of 0.4 ms: after each, every slack_work callable gets 1 - 0.4 - GUARD_S ms (ns),
    less what the work before it took; a tick late by a stall gets the slack of its new slot."""
    clock, bus = FakeClock(), FakeBus()
    monkeypatch.setattr(rt.time, 'sleep', lambda s: setattr(clock, 'ns', clock.ns + int(round(s * 1e9))))
    offered: list[tuple[str, int]] = []

    def first(slack_ns: int) -> None:
        offered.append(('first', slack_ns))
        clock.ns += 50_000

    loop = rt.RealtimeLoop(bus, lambda t: setattr(clock, 'ns', clock.ns + int(round(t * 1e9))), clock_ns=clock,
                           collector=rt.YoungCollector(FakeGc(clock), clock_ns=clock),
                           slack_work=[first, lambda s: offered.append(('second', s))])

    def tick() -> None:
        clock.ns += 2_400_000 if loop.ticks == 3 else 400_000
        if loop.ticks + 1 == 6:
            loop.cancel()
    loop.start(1_000_000, 0, tick)
    loop.run(lambda: not loop.running)
    guard = int(loop.GUARD_S * 1e9)
    plain = 1_000_000 - 400_000 - guard
    assert offered[:6] == [('first', plain), ('second', plain - 50_000)] * 3
    # the fourth tick (at 4 ms) took 2.4 ms: its next slot is 7 ms, 0.6 ms after it ended
    assert offered[6] == ('first', 7_000_000 - 6_400_000 - guard)
    # six samples, then (cancelled) the idle waits, each offered the idle slack
    assert all(slack == loop.IDLE_SLACK_NS for _, slack in offered[12:]) and len(offered) > 12
    assert all(slack != loop.IDLE_SLACK_NS for _, slack in offered[:12])


def test_without_a_clock_python_keeps_collecting_and_a_cancel_hands_collection_back(monkeypatch):
    """A loop whose tick source never starts (the fault suite's paced clock) leaves Python's
    automatic collection on; once started it is off, and a cancel turns it on again while the
    loop still serves (and offers its idle slack to slack_work)."""
    clock, bus = FakeClock(), FakeBus()
    monkeypatch.setattr(rt.time, 'sleep', lambda s: setattr(clock, 'ns', clock.ns + int(round(s * 1e9))))
    fake = FakeGc(clock)
    seen: list[tuple[bool, int]] = []
    loop = rt.RealtimeLoop(bus, lambda t: setattr(clock, 'ns', clock.ns + int(round(t * 1e9))), clock_ns=clock,
                           collector=rt.YoungCollector(fake, clock_ns=clock),
                           slack_work=[lambda slack: seen.append((fake.enabled, slack))])
    loop.run(lambda: clock.ns > 50_000_000)          # never started: 5 idle waits of 10 ms
    assert fake.enabled and fake.collected == [] and seen[0] == (True, loop.IDLE_SLACK_NS)

    def tick() -> None:
        clock.ns += 100_000
        if loop.ticks + 1 == 3:
            loop.cancel()
    seen.clear()
    loop.start(1_000_000, clock.ns, tick)
    assert not fake.enabled                           # the clock runs
    loop.run(lambda: clock.ns > 200_000_000)
    assert fake.enabled
    # after the three samples (the third cancelled the loop in its tick: collection is back on)
    assert [enabled for enabled, _ in seen[:3]] == [False, False, True]
    assert all(enabled and slack == loop.IDLE_SLACK_NS for enabled, slack in seen[3:]) and len(seen) > 3


def test_steal_time_is_read_per_cpu_from_proc_stat_and_given_in_ms(tmp_path):
    """/proc/stat: user nice system idle iowait irq softirq steal ... per CPU; the steal
    column (8th) in USER_HZ ticks, hand-made here; lines without it are left out."""
    from pmlsm_msgs_py.runtime.scheduling import cpu_steal_ticks, steal_ms
    stat = tmp_path / 'stat'
    stat.write_text('cpu  2065035 16593 399535 2520744 3303 0 9987 3269 0 0\n'
                    'cpu0 783529 7234 185337 1527080 471 0 6685 1664 0 0\n'
                    'cpu1 1281505 9359 214198 993663 2831 0 3302 1605 0 0\n'
                    'cpu2 1 2 3 4\n'
                    'intr 12345 0 0\n')
    before = cpu_steal_ticks(str(stat))
    assert before == {0: 1664, 1: 1605}
    stat.write_text('cpu0 783529 7234 185337 1527080 471 0 6685 1664 0 0\n'
                    'cpu1 1281505 9359 214198 993663 2831 0 3302 1631 0 0\n')
    hz = os.sysconf('SC_CLK_TCK')
    assert steal_ms(before, cpu_steal_ticks(str(stat))) == {'0': 0.0, '1': 26 * 1000.0 / hz}
    assert cpu_steal_ticks(str(tmp_path / 'missing')) == {}


def test_the_slowest_ticks_are_named_by_their_number_once_the_kept_samples_wrap(monkeypatch):
    """With 8 samples kept, a 2 ms tick 13 of 20 is still named as tick 13."""
    clock, bus = FakeClock(), FakeBus()
    monkeypatch.setattr(rt.time, 'sleep', lambda s: setattr(clock, 'ns', clock.ns + int(round(s * 1e9))))

    class Short(rt.RealtimeLoop):
        COST_KEPT = 8

    def serve(timeout_s: float) -> None:
        clock.ns += int(round(timeout_s * 1e9))
    loop = Short(bus, serve, clock_ns=clock)
    done = []

    def tick() -> None:
        clock.ns += 2_000_000 if len(done) == 13 else 100_000 + 1_000 * len(done)
        done.append(1)
        if len(done) == 20:
            loop.cancel()
    loop.start(1_000_000, 0, tick)
    loop.run(lambda: not loop.running)
    slowest = loop.figures()['slowest_ticks_us']
    assert [t['tick'] for t in slowest] == [13, 19, 18, 17, 16]
    assert slowest[0]['cost'] == pytest.approx(2_000.0) and slowest[1]['cost'] == pytest.approx(119.0)


def test_a_helper_thread_runs_one_below_the_control_thread_on_the_other_cpus():
    """take_helper_thread in a thread of its own: pinned to the CPUs given; SCHED_FIFO one
    below a SCHED_FIFO control thread where permitted (said either way), 1 below 2 but
    never 0, and the normal priority beside a control thread that has it."""
    cpus = sorted(os.sched_getaffinity(0))[:1]
    seen: dict[str, tuple] = {}

    def helper(name: str, control: scheduling.Scheduling) -> None:
        said = scheduling.take_helper_thread(control, cpus)
        seen[name] = (said, sorted(os.sched_getaffinity(0)), os.sched_getscheduler(0),
                      os.sched_getparam(0).sched_priority)
    for name, control in (('other', scheduling.Scheduling(50)), ('fifo', scheduling.Scheduling(50, 'SCHED_FIFO', 50)),
                          ('lowest', scheduling.Scheduling(1, 'SCHED_FIFO', 1))):
        t = threading.Thread(target=helper, args=(name, control))
        t.start()
        t.join(10)
    assert seen['other'][0] == f'SCHED_OTHER, CPUs {cpus}' and seen['other'][1:3] == (cpus, os.SCHED_OTHER)
    for name, priority in (('fifo', 49), ('lowest', 1)):
        said, affinity, policy, got = seen[name]
        assert affinity == cpus
        if said.startswith('SCHED_FIFO'):
            assert said == f'SCHED_FIFO {priority}, CPUs {cpus}' and (policy & ~os.SCHED_RESET_ON_FORK, got) == \
                (os.SCHED_FIFO, priority)
        else:
            assert said.startswith(f'SCHED_OTHER (SCHED_FIFO {priority} not permitted') and policy == os.SCHED_OTHER


ARENA_CHILD = r'''
import json, resource, sys
from pmlsm_msgs_py.runtime import realtime as rt, scheduling
kept = scheduling.reserve_arenas(int(sys.argv[1])) if int(sys.argv[1]) else 0
def chain(n):                      # small objects only (tuples and floats), no large array
    x = None
    for i in range(n):
        x = (x, float(i))
    return x
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
x = chain(6 * 1024 * 1024 // 88)   # about 6 MiB of them
print(json.dumps({'kept': kept, 'faults': resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before}))
'''


def test_reserved_arenas_take_the_runs_growth_without_mapping_new_pages():
    """A fresh interpreter that grows by about 6 MiB of small objects maps new arenas and
    faults their pages in (1 fault per 4 KiB page: well over 1000); after reserve_arenas(16)
    the same growth lands in the reserved arenas (a handful of faults), and the reserve says
    how many arenas it holds (at least the 16 asked for)."""
    def run(arenas: int) -> dict:
        out = subprocess.run([sys.executable, '-c', ARENA_CHILD, str(arenas)], capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)
    plain, reserved = run(0), run(16)
    assert plain['faults'] > 1000, plain
    assert reserved['faults'] < 100 and reserved['kept'] >= 16, reserved


def test_the_page_faults_of_each_sample_are_counted_beside_its_cost(monkeypatch):
    """A tick that touches 64 fresh pages (a 256 KiB anonymous mapping, written) shows about 64 page
    faults in its slowest-ticks entry and in the loop's totals; the others show none."""
    clock, bus = FakeClock(), FakeBus()
    monkeypatch.setattr(rt.time, 'sleep', lambda s: setattr(clock, 'ns', clock.ns + int(round(s * 1e9))))
    loop = rt.RealtimeLoop(bus, lambda t: setattr(clock, 'ns', clock.ns + int(round(t * 1e9))), clock_ns=clock)
    done, keep = [], []

    def tick() -> None:
        clock.ns += 100_000
        if len(done) == 5:
            clock.ns += 900_000                    # the slowest tick, and the one that faults
            # fresh pages, zero-filled on first touch: an anonymous mapping of its own (a
            # bytearray may come from heap pages an earlier test touched: glibc raises its
            # mmap threshold once a large block is freed, and the full suite then saw 0 faults)
            block = mmap.mmap(-1, 256 * 1024)
            for i in range(0, len(block), 4096):
                block[i] = 1
            keep.append(block)
        done.append(1)
        if len(done) == 10:
            loop.cancel()
    loop.start(1_000_000, 0, tick)
    loop.run(lambda: not loop.running)
    figures = loop.figures()
    slowest = figures['slowest_ticks_us'][0]
    assert slowest['tick'] == 5 and 60 <= slowest['page_faults'] <= 80, figures['slowest_ticks_us']
    assert figures['page_faults']['samples_with'] >= 1 and figures['page_faults']['max'] == slowest['page_faults']
    keep.pop().close()
