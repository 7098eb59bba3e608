#!/usr/bin/env python3
"""What judging each message by its writer costs (pmlsm_msgs_py.runtime.writers).

One writer and one reader in two participants of this process (rclpy contexts of their own,
as two node processes would be), on a domain claimed for the run. The writer sends
``--messages`` drive-state-sized JointStates (3 axes, reliable, keep-all) in windows of 50;
the time from the first publish until the reader's callback has had them all, per message,
for a plain rclpy subscription and for a :class:`~pmlsm_msgs_py.runtime.writers.CheckedSubscription`
(both announced under one key), under each executor, in ``--rounds`` alternating rounds.
Prints min / median / max and the ratio of the medians measured in the same run.

    .venv/bin/python tools/writers_benchmark.py [--messages 5000] [--rounds 3]
"""
from __future__ import annotations

import argparse
import os
import secrets
import statistics
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import rclpy  # noqa: E402  (after the discovery range is set)
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from pmlsm_msgs_py.runtime import intra, writers  # noqa: E402
from pmlsm_msgs_py.runtime.domains import claim_domain  # noqa: E402
from pmlsm_msgs_py.runtime.writers import RunWriters  # noqa: E402

QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
TOPIC = '/pmlsm_bench/judged'
WINDOW = 50


def _spin_until(executor, done, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError(f'{what}: not within {timeout_s:g} s')
        executor.spin_once(timeout_sec=0.01)


def one_round(domain: int, checked: bool, kind: str, messages: int) -> float:
    """Microseconds per message from publish to the reader's callback."""
    contexts = []
    for _ in range(2):
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        contexts.append(ctx)
    reader, writer = Node('bench_reader', context=contexts[0]), Node('bench_writer', context=contexts[1])
    got: list[int] = []
    executor = (EventsExecutor if kind == 'events' else SingleThreadedExecutor)(context=contexts[0])
    try:
        if checked:
            key = secrets.token_bytes(32)
            writers.join_run(reader, RunWriters(key))
            writers.join_run(writer, RunWriters(key))
        intra.create_subscription(reader, JointState, TOPIC, lambda _m: got.append(1), QOS)
        executor.add_node(reader)
        pub = writer.create_publisher(JointState, TOPIC, QOS)
        _spin_until(executor, lambda: pub.get_subscription_count() >= 1, 20, 'matched')
        if checked:
            _spin_until(executor, lambda: len(writers.run_writers_of(reader).participants) == 2, 20, 'announced')
        msg = JointState(name=['axis1', 'axis2', 'axis3'], position=[0.1, 0.2, 0.3], velocity=[0.0] * 3,
                         effort=[1.0] * 3)
        msg.header.frame_id = '@r0123456789ab'
        for _ in range(200):                          # warm both sides
            pub.publish(msg)
        _spin_until(executor, lambda: len(got) >= 200, 20, 'warm-up')
        got.clear()
        start = time.perf_counter()
        for i in range(messages):
            pub.publish(msg)
            if i % WINDOW == WINDOW - 1:
                _spin_until(executor, lambda i=i: len(got) >= i - 2 * WINDOW, 20, 'window')
        _spin_until(executor, lambda: len(got) >= messages, 20, 'the last message')
        return (time.perf_counter() - start) / messages * 1e6
    finally:
        executor.shutdown()                           # before the checked subscriptions go
        for node in (reader, writer):
            writers.leave_run(node)
            node.destroy_node()
        for ctx in contexts:
            ctx.try_shutdown()
            ctx.destroy()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--messages', type=int, default=5000, help='messages per round (default 5000)')
    parser.add_argument('--rounds', type=int, default=3, help='alternating rounds per executor (default 3)')
    args = parser.parse_args(argv)
    if args.messages < 4 * WINDOW or args.rounds < 1:
        print(f'error: --messages must be at least {4 * WINDOW} and --rounds at least 1', file=sys.stderr)
        return 2
    with claim_domain(61, 101) as claim:
        print(f'{args.messages} JointStates of 3 axes per round, {args.rounds} alternating rounds, '
              f'domain {claim.domain_id}; us per message (publish, take, callback): min / median / max')
        for kind in ('events', 'single'):
            times: dict[bool, list[float]] = {False: [], True: []}
            for _ in range(args.rounds):
                for checked in (False, True):
                    times[checked].append(one_round(claim.domain_id, checked, kind, args.messages))
            plain, judged = times[False], times[True]
            print(f'  {kind:6s} plain   {min(plain):6.1f} / {statistics.median(plain):6.1f} / {max(plain):6.1f}')
            print(f'  {kind:6s} checked {min(judged):6.1f} / {statistics.median(judged):6.1f} / {max(judged):6.1f}'
                  f'   (checked / plain, medians: {statistics.median(judged) / statistics.median(plain):.2f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
