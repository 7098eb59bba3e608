"""How much CPU this machine takes away from a real-time thread, with no ROS and no graph.

One thread, pinned to one CPU at SCHED_FIFO (where permitted), runs a fixed unit of Python
work (about 25 us) over and over for ``--seconds``, sleeping 0.2 ms after every 20 units as
the control thread sleeps between samples. Each unit's wall time and the thread's CPU time
(CLOCK_THREAD_CPUTIME_ID, which leaves out the time the hypervisor reports as stolen) are
kept. It prints:

* units slower than 5x and 20x the median, split into "the CPU itself slow" (the thread's
  CPU time rose with the wall time: the work ran, slowly) and "taken away" (the CPU time
  did not: the thread was not running);
* the most time lost (wall time above the median units) inside any window of
  ``--window-ms`` (default 5 ms, the drives' default watchdog of 5 samples at 1 kHz), and
  how many such windows lost more than 60 % of themselves: stretches in which no software
  on this machine could have answered every sample of a 5-sample watchdog.

Run it beside nothing else: ``sudo .venv/bin/python tools/machine_hiccups.py --seconds 90``
(root or an rtprio limit for SCHED_FIFO; without it the figures include the normal
scheduler's preemptions).
"""
from __future__ import annotations

import argparse
import bisect
import os
import sys
import time


def unit() -> int:
    s = 0
    for i in range(600):
        s += i * i
    return s


def measure(seconds: float) -> tuple[list[int], list[int], list[int]]:
    clk, cpu = time.perf_counter_ns, time.thread_time_ns
    walls, cpus, at = [], [], []
    t0 = clk()
    end = t0 + int(seconds * 1e9)
    while True:
        a, c = clk(), cpu()
        unit()
        b, d = clk(), cpu()
        walls.append(b - a)
        cpus.append(d - c)
        at.append(a - t0)
        if b > end:
            return walls, cpus, at
        if len(walls) % 20 == 0:
            time.sleep(0.0002)


def worst_window(walls: list[int], at: list[int], median: int, window_ns: int) -> tuple[int, list[int]]:
    """(the most wall time above the median lost in any window of ``window_ns``, the starts
    (ms) of the windows that lost more than 60 % of themselves)."""
    pre = [0]
    for w in walls:
        pre.append(pre[-1] + max(w - median, 0))
    worst, marks, i = 0, set(), 0
    while i < len(at):
        j = bisect.bisect_left(at, at[i] + window_ns)
        lost = pre[j] - pre[i]
        worst = max(worst, lost)
        if lost > 0.6 * window_ns:
            marks.add(at[i] // 1_000_000)
        i += max(1, (j - i) // 4)
    # neighbouring starts within one window are one stretch
    stretches: list[int] = []
    for m in sorted(marks):
        if not stretches or m - stretches[-1] > window_ns // 1_000_000:
            stretches.append(m)
    return worst, stretches


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=60.0, help='how long to measure, s (1-3600)')
    parser.add_argument('--cpu', type=int, default=None, help='the CPU to measure (default: the last)')
    parser.add_argument('--priority', type=int, default=50, help='SCHED_FIFO priority, 1-99; 0: normal')
    parser.add_argument('--window-ms', type=float, default=5.0, help='the window of lost time, ms (1-1000)')
    args = parser.parse_args(argv)
    cpus = sorted(os.sched_getaffinity(0))
    cpu = cpus[-1] if args.cpu is None else args.cpu
    if not 1.0 <= args.seconds <= 3600.0:
        parser.error(f'--seconds {args.seconds}: allowed 1-3600')
    if cpu not in cpus:
        parser.error(f'--cpu {cpu}: allowed {cpus}')
    if not 0 <= args.priority <= 99:
        parser.error(f'--priority {args.priority}: allowed 0-99')
    if not 1.0 <= args.window_ms <= 1000.0:
        parser.error(f'--window-ms {args.window_ms}: allowed 1-1000')
    os.sched_setaffinity(0, {cpu})
    policy = 'SCHED_OTHER'
    if args.priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
            policy = f'SCHED_FIFO {args.priority}'
        except PermissionError:
            print(f'machine_hiccups: SCHED_FIFO {args.priority} not permitted; measuring at the normal priority',
                  file=sys.stderr)
    walls, cpus_ns, at = measure(args.seconds)
    median = sorted(walls)[len(walls) // 2]
    slow = [(w, c, t) for w, c, t in zip(walls, cpus_ns, at) if w > 5 * median]
    cpu_slow = sum(1 for w, c, _ in slow if c >= 0.8 * w)
    taken = sum(1 for w, c, _ in slow if c < 0.5 * w)
    window = int(args.window_ms * 1e6)
    worst, stretches = worst_window(walls, at, median, window)
    print(f'CPU {cpu}, {policy}, {args.seconds:.0f} s: {len(walls)} units of work, median {median / 1e3:.1f} us')
    print(f'  slower than 5x: {len(slow)} (the CPU itself slow: {cpu_slow}; taken away: {taken}); '
          f'slower than 20x: {sum(1 for w, _, _ in slow if w > 20 * median)}')
    print('  slowest (wall us / CPU us at s): ' + ', '.join(f'{w / 1e3:.0f} / {c / 1e3:.0f} at {t / 1e9:.1f}'
                                                          for w, c, t in sorted(slow)[-5:][::-1]))
    print(f'  most time lost in a window of {args.window_ms:g} ms: {worst / 1e6:.2f} ms; '
          f'stretches that lost more than 60 % of such a window: {len(stretches)} '
          f'({len(stretches) / args.seconds * 60:.1f} a minute)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
