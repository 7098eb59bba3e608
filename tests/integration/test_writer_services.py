"""Each request of a judged service judged by its caller (pmlsm_msgs_py.runtime.writer_services),
through real DDS.

Participants on the test's domain, each an rclpy context of its own (its own DDS
participant, as a process would be): the server's (a node of the run: the run's key); a
caller of the run (announced under the key: answered by the callback); one of another run
(another key) and one without any (a ``ros2 service call`` from a shell): answered
``success: false`` with the reason after UNANNOUNCED_WAIT_S, the callback never called;
and one that joins with the key file a launcher leaves (``join_with_run_key``, as
``pmlsm reset`` does) only after its request was sent: answered by the callback once its
announcement comes. Under both rclpy executors, and for a node of a composed process (an
in-process bus on the server's context: its resets are judged alike since 2026-12-25)."""
from __future__ import annotations

import os
import secrets
import stat
import time

import pytest

SERVICE = '/pmlsm_test/reset_faults'


@pytest.mark.parametrize('kind', ['events', 'single', 'composed'])
def test_a_judged_service_answers_only_the_run(ros_domain, participants, spin_until, kind, tmp_path, monkeypatch):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from pmlsm_msgs_py.runtime import domains, intra, writer_services, writers
    from pmlsm_msgs_py.runtime.writers import UNANNOUNCED_WAIT_S, RunWriters

    monkeypatch.setenv('PMLSM_DOMAIN_LOCK_DIR', str(tmp_path))
    key, other_key = secrets.token_bytes(32), secrets.token_bytes(32)
    contexts = [participants() for _ in range(5)]
    if kind == 'composed':
        intra.enable(contexts[0])                    # the server's nodes share an in-process bus
    server = Node('server', context=contexts[0])
    names = ('own', 'other_run', 'keyless', 'late')
    callers = {name: Node(f'caller_{name}', context=contexts[i]) for i, name in enumerate(names, start=1)}
    calls: list[int] = []

    def on_reset(request, response):
        calls.append(1)
        response.success, response.message = True, f'cleared {len(calls)}'
        return response

    writers.join_run(server, RunWriters(key))
    service = writer_services.create_run_service(server, Trigger, SERVICE, on_reset)
    assert isinstance(service, writer_services.CheckedService)
    writers.join_run(callers['own'], RunWriters(key))
    writers.join_run(callers['other_run'], RunWriters(other_key))
    executors = [(SingleThreadedExecutor if kind == 'single' else EventsExecutor)(context=c) for c in contexts]
    for executor, node in zip(executors, [server, *callers.values()]):
        executor.add_node(node)
    try:
        clients = {name: node.create_client(Trigger, SERVICE) for name, node in callers.items()}
        for name, client in clients.items():
            spin_until(executors[0], client.service_is_ready, 20, f'{name} found the service')
        probe = callers['own'].create_publisher(String, '/pmlsm_test/prefix', 1)      # any endpoint of its participant
        own_prefix = writers.publisher_gid(probe)[:writers.GUID_PREFIX_BYTES]
        spin_until(executors[0], lambda: own_prefix in service.judge.participants, 20, "the own caller's announcement")
        futures = {name: client.call_async(Trigger.Request()) for name, client in clients.items()}
        sent = time.monotonic()
        spin_until(executors[0], lambda: service.answered == 1 and len(service.waiting) == 3, 20,
                   'the own caller answered at once, the three others waiting')
        # The late caller joins with the key file a launcher leaves, after its request waits.
        path = domains.write_run_key(ros_domain, key.hex())
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
        assert writer_services.join_with_run_key(callers['late'], ros_domain)

        def spin_all() -> bool:
            for executor in executors[1:]:
                executor.spin_once(timeout_sec=0)
            return all(f.done() for f in futures.values())

        spin_until(executors[0], spin_all, 30, 'every caller answered')
        answers = {name: f.result() for name, f in futures.items()}
        waited = time.monotonic() - sent
        print(f'{kind}: ' + '; '.join(f'{n}: {a.success} {a.message[:60]!r}' for n, a in answers.items()) +
              f'; all answered after {waited:.2f} s; refused {service.refused}, answered {service.answered}')
        assert answers['own'].success and answers['late'].success and len(calls) == 2
        for name in ('other_run', 'keyless'):
            assert not answers[name].success and answers[name].message.startswith(writer_services.REFUSED)
        assert waited >= UNANNOUNCED_WAIT_S                  # the refused waited for an announcement first
        assert service.refused == 2 and service.answered == 2 and service.refused_so_far() == 2
        assert writers.refused(server).get(SERVICE) == 2
        domains.remove_run_key(ros_domain, other_key.hex())  # not its key: kept
        assert domains.read_run_key(ros_domain) == key.hex()
        domains.remove_run_key(ros_domain, key.hex())
        assert domains.read_run_key(ros_domain) is None
    finally:
        for executor in executors:
            executor.shutdown(timeout_sec=1.0)
        intra.disable(contexts[0])
        writers.leave_run(server)
        for node in [server, *callers.values()]:
            node.destroy_node()


def test_a_node_without_the_key_answers_every_caller(context):
    """Started by hand (no key): a plain rclpy service, as before."""
    from rclpy.node import Node
    from rclpy.service import Service
    from std_srvs.srv import Trigger

    from pmlsm_msgs_py.runtime import writer_services
    node = Node('by_hand', context=context)
    try:
        service = writer_services.create_run_service(node, Trigger, SERVICE, lambda q, r: r)
        assert isinstance(service, Service)
    finally:
        node.destroy_node()


def test_only_trigger_shaped_services_are_judged(context):
    """A request with fields, or a response without success and message, has no way to say
    the refusal: refused at creation, naming the type."""
    from rclpy.node import Node
    from std_srvs.srv import SetBool

    from pmlsm_msgs_py.runtime import writer_services, writers
    from pmlsm_msgs_py.runtime.writers import RunWriters
    node = Node('shapes', context=context)
    try:
        judge = writers.join_run(node, RunWriters(secrets.token_bytes(32)))
        with pytest.raises(TypeError, match='SetBool'):
            writer_services.CheckedService(node, SetBool, SERVICE, lambda q, r: r, judge)
    finally:
        writers.leave_run(node)
        node.destroy_node()
