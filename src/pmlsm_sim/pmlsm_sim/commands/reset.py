"""``pmlsm reset``: clear a running graph's latched faults and end its hold, in the one order
that can work.

Each node keeps what it latched until its own ``reset_faults`` service is called
(doc/faults.md): the drives (``/pmlsm/sim/reset_faults``), every axis
(``/pmlsm/<axis>/reset_faults``), the identifier's foreign-writer report
(``/pmlsm/identifier/reset_faults``), and the coordinator's hold
(``/pmlsm/coordinator/reset_faults``), which it keeps while any report of an ERROR is still
latched. So the coordinator comes last, and its reset is asked again (every 0.1 s, for at
most ``settle_s``) while it answers that faults are still latched
(:data:`pmlsm_msgs_py.contract.topics.HOLD_KEPT_LATCHED`) and every reset before it succeeded: the
others' fresh reports are on their way to it. The services are found on the domain (``ROS_DOMAIN_ID``); the axes
by their services' names; the look ends once the sim's and the coordinator's are seen and
nothing new has come for 0.3 s.

Exit status: 0 every reset succeeded (the hold, if any, is released), 1 a node refused (its
answer is printed: what is still latched) or no graph answered, 2 a bad option.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import NamedTuple

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import Trigger

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.runtime.domains import key_path
from pmlsm_msgs_py.runtime.writer_services import REFUSED, join_with_run_key

__all__ = ['ResetResult', 'graph_resets', 'reset_graph']

SERVICE_TIMEOUT_S = 5.0       # longest wait for one service's answer, s
STABLE_S = 0.3               # discovery ends once the graph's resets have not changed for this long, s
RETRY_EVERY_S = 0.1           # the coordinator's reset asked again this often while others' reports come in, s


class ResetResult(NamedTuple):
    """One reset's answer."""

    service: str
    success: bool
    message: str


def graph_resets(service_names: list[str]) -> list[str]:
    """The graph's reset services among ``service_names``, in the order they must be called:
    the sim's, every axis's (sorted), the identifier's, the coordinator's."""
    fixed = (topics.SIM_RESET_FAULTS, topics.IDENTIFIER_RESET_FAULTS, topics.COORDINATOR_RESET_FAULTS)
    prefix, suffix = f'{topics.NAMESPACE}/', '/reset_faults'
    axes = sorted(name for name in service_names if name.startswith(prefix) and name.endswith(suffix)
                  and name not in fixed and '/' not in name[len(prefix):-len(suffix)])
    present = set(service_names)
    return [name for name in (topics.SIM_RESET_FAULTS, *axes, topics.IDENTIFIER_RESET_FAULTS,
                              topics.COORDINATOR_RESET_FAULTS) if name in present]


def reset_graph(node, discovery_s: float = 3.0, settle_s: float = 3.0,
                report: Callable[[ResetResult], None] | None = None) -> list[ResetResult]:
    """Call every reset of the graph on ``node``'s domain in order (module docstring); each
    result goes to ``report`` as it comes. Looks at most ``discovery_s`` for the graph's
    resets. Returns the results (empty: no coordinator found)."""
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        # Discovery: until the sim's and the coordinator's resets are seen and the set of
        # resets has not changed for STABLE_S (nodes of other processes come one by one).
        deadline = time.monotonic() + discovery_s
        found: list[str] = []
        since = time.monotonic()
        while time.monotonic() < deadline:
            now_found = graph_resets([name for name, _ in node.get_service_names_and_types()])
            if now_found != found:
                found, since = now_found, time.monotonic()
            elif {topics.SIM_RESET_FAULTS, topics.COORDINATOR_RESET_FAULTS} <= set(found) and \
                    time.monotonic() - since >= STABLE_S:
                break
            time.sleep(0.05)
        if topics.COORDINATOR_RESET_FAULTS not in found:
            return []
        results: list[ResetResult] = []
        for service in found:
            client = node.create_client(Trigger, service)
            try:
                result = _call(executor, client, Trigger, service)
                if service == topics.COORDINATOR_RESET_FAULTS and all(r.success for r in results):
                    settle = time.monotonic() + settle_s
                    while not result.success and result.message.startswith(topics.HOLD_KEPT_LATCHED) and \
                            time.monotonic() < settle:
                        time.sleep(RETRY_EVERY_S)
                        result = _call(executor, client, Trigger, service)
            finally:
                node.destroy_client(client)
            results.append(result)
            if report is not None:
                report(result)
    finally:
        executor.remove_node(node)
        executor.shutdown()
    return results


def _call(executor, client, srv_type, service: str) -> ResetResult:
    if not client.wait_for_service(timeout_sec=SERVICE_TIMEOUT_S):
        return ResetResult(service, False, f'no answer within {SERVICE_TIMEOUT_S:g} s (service not available)')
    future = client.call_async(srv_type.Request())
    executor.spin_until_future_complete(future, timeout_sec=SERVICE_TIMEOUT_S)
    if not future.done() or future.result() is None:
        return ResetResult(service, False, f'no answer within {SERVICE_TIMEOUT_S:g} s')
    answer = future.result()
    return ResetResult(service, bool(answer.success), answer.message)


def main(discovery_s: float, settle_s: float) -> int:
    """The ``pmlsm reset`` command: prints one line per reset and a last line."""
    context = Context()
    rclpy.init(args=[], context=context)
    # A name of its own (two at once must not clash), and nothing of it on /rosout.
    node = rclpy.create_node(f'_pmlsm_reset_{os.getpid()}', context=context, enable_rosout=False)
    # One of the run's processes, with the key its launcher left for this user: the graph's
    # resets answer only the run's processes (pmlsm_msgs_py.runtime.writer_services).
    domain = int(os.environ.get('ROS_DOMAIN_ID') or 0)
    joined = join_with_run_key(node, domain)
    try:
        results = reset_graph(node, discovery_s, settle_s, report=lambda r: print(
            f"{r.service}: {'ok' if r.success else 'refused'}{': ' + r.message if r.message else ''}", flush=True))
        if not joined and any(r.message.startswith(REFUSED) for r in results):
            print(f'pmlsm reset: no key of the run on ROS_DOMAIN_ID={domain} to join with ({key_path(domain)} '
                  'is missing or not this user\'s alone): run it as the user who launched the graph', flush=True)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        context.destroy()
    domain = os.environ.get('ROS_DOMAIN_ID', '0')
    if not results:
        print(f'pmlsm reset: no graph on ROS_DOMAIN_ID={domain}: no {topics.COORDINATOR_RESET_FAULTS} '
              f'within {discovery_s:g} s')
        return 1
    refused = [r.service for r in results if not r.success]
    if refused:
        print(f'pmlsm reset: not reset: {", ".join(refused)} (see above)')
        return 1
    print(f'pmlsm reset: all {len(results)} resets succeeded')
    return 0
