"""Each message judged by its writer (pmlsm_msgs_py.runtime.writers), through real DDS.

Participants on the test's domain, each an rclpy context of its own (its own DDS participant,
as a process would be): the reader's; a writer of the run (announced under the run's key); one
of another run (another key); one that replays the run writer's announcement; and one whose
announcement comes after its first messages (in time, and too late). The reader's callback
gets every message of the run's writers, the late-announced one's once announced, and none of
the others, whose messages are refused under their gids; a malformed announcement or message
is counted and ends nothing. Under both rclpy executors (the EventsExecutor waits on a
Waitable through a wait set of its own)."""
from __future__ import annotations

import secrets
import time

import pytest

QOS_DEPTH = 100
TOPIC = '/pmlsm_test/judged'


@pytest.mark.parametrize('kind', ['events', 'single'])
def test_only_the_run_writers_reach_the_callback(participants, spin_until, kind):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from pmlsm_msgs_py.runtime import intra, writers
    from pmlsm_msgs_py.contract import topics
    from pmlsm_msgs_py.runtime.writers import GUID_PREFIX_BYTES, RunWriters

    key, other_key = secrets.token_bytes(32), secrets.token_bytes(32)
    qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    contexts = [participants() for _ in range(6)]
    reader = Node('reader', context=contexts[0])
    nodes = {name: Node(name, context=contexts[i]) for i, name in
             enumerate(('own', 'other_run', 'replayer', 'slow', 'tardy'), start=1)}
    got: list[str] = []
    judge = writers.join_run(reader, RunWriters(key))
    sub = intra.create_subscription(reader, String, TOPIC, lambda m: got.append(m.data), qos)
    assert isinstance(sub, writers.CheckedSubscription)
    executor = (EventsExecutor if kind == 'events' else SingleThreadedExecutor)(context=contexts[0])
    executor.add_node(reader)
    try:
        writers.join_run(nodes['own'], RunWriters(key))
        writers.join_run(nodes['other_run'], RunWriters(other_key))
        replay = nodes['replayer'].create_publisher(String, topics.WRITERS, topics.WRITERS_QOS)
        pubs = {name: node.create_publisher(String, TOPIC, qos) for name, node in nodes.items()}
        own_prefix = writers.publisher_gid(pubs['own'])[:GUID_PREFIX_BYTES]
        spin_until(executor, lambda: own_prefix in judge.participants, 20, "the run writer's announcement")
        replay.publish(String(data=RunWriters(key).announcement(own_prefix)))    # a copy, from elsewhere
        replay.publish(b'\x00\x01\x00\x00\xff\xff\xff\x7f')     # bytes that are no String: refused, no crash
        spin_until(executor, lambda: all(p.get_subscription_count() == 1 for p in pubs.values())
                    and judge.refused_announcements == 3, 20,
                    'every writer matched, three announcements refused')
        # The handshake's count: only announced writers of TOPIC ('own').
        assert sub.get_publisher_count() == 1
        for i in range(5):
            for name, pub in pubs.items():
                pub.publish(String(data=f'{name} {i}'))
        spin_until(executor, lambda: len(got) == 5 and len(sub.waiting) == 20, 20, 'the 25 messages taken')
        assert got == [f'own {i}' for i in range(5)]
        writers.join_run(nodes['slow'], RunWriters(key))       # its announcement after its messages
        spin_until(executor, lambda: len(got) == 10, 20, "the slow writer's announcement")
        assert got[5:] == [f'slow {i}' for i in range(5)]     # they waited for it, in order
        time.sleep(writers.UNANNOUNCED_WAIT_S + 0.2)
        writers.join_run(nodes['tardy'], RunWriters(key))     # announced after its messages waited too long
        tardy_prefix = writers.publisher_gid(pubs['tardy'])[:GUID_PREFIX_BYTES]
        spin_until(executor, lambda: tardy_prefix in judge.participants, 20, "the tardy writer's announcement")
        assert not sub.waiting and sub.refused == 15 and len(got) == 10      # refused, not delivered late
        pubs['own'].publish(b'\x00\x01\x00\x00\xff\xff\xff\x7f')    # bytes that are no String: dropped
        pubs['own'].publish(String(data='last'))
        spin_until(executor, lambda: len(got) == 11, 20, 'the last message')
        assert sub.refused == 15 and not sub.waiting and sub.taken == 11 and sub.malformed == 1
        # The gids read from the messages' info are those writers' own (rmw's, and the graph's).
        refused_gids = {writers.publisher_gid(pubs[n]) for n in ('other_run', 'replayer', 'tardy')}
        assert sub.refused_writers == refused_gids
        assert refused_gids <= {bytes(i.endpoint_gid) for i in reader.get_publishers_info_by_topic(TOPIC)}
        assert intra.refused_from_outside(reader) == {TOPIC: 15, topics.WRITERS: 3}
        assert writers.judges(reader, TOPIC) is judge and writers.judges(reader, '/other') is None
    finally:
        executor.shutdown()                 # first: the EventsExecutor holds the subscriptions' rcl pointers
        for node in (reader, *nodes.values()):
            writers.leave_run(node)
            node.destroy_node()


def test_a_node_without_the_key_takes_every_writer(context, monkeypatch):
    """Without the run's key (a node started by hand) a plain rclpy subscription, as before."""
    from rclpy.node import Node
    from rclpy.subscription import Subscription
    from std_msgs.msg import String

    from pmlsm_msgs_py.runtime import intra, writers
    from pmlsm_msgs_py.core.graph_params import KEY_ENV
    monkeypatch.delenv(KEY_ENV, raising=False)
    node = Node('by_hand', context=context)
    assert writers.join_run(node) is None
    sub = intra.create_subscription(node, String, '/pmlsm_test/plain', lambda m: None, 10)
    assert isinstance(sub, Subscription) and writers.refused(node) == {}


def test_announcements_admit_only_the_announcing_participant_under_the_key():
    """The judge itself: an announcement admits its participant only with the key's tag and
    written by that participant; a message is the run's when its gid's first 12 bytes are an
    admitted participant's (any endpoint of that process)."""
    from pmlsm_msgs_py.runtime.writers import RunWriters
    key = bytes(range(32))
    judge, forger = RunWriters(key), RunWriters(bytes(32))
    p, q = b'P' * 12, b'Q' * 12
    released: list[int] = []
    judge.on_admitted(lambda: released.append(1))
    assert not judge.admits(p + b'\0\0\0\1')
    assert not judge.take_announcement(forger.announcement(p), p + b'\0\0\0\3')   # another key
    assert not judge.take_announcement(judge.announcement(p), q + b'\0\0\0\3')    # replayed by Q
    text = judge.announcement(p)
    for bad in ('', 'x', text + ' extra', 'zz ' + text.split()[1], text[:-1] + ('1' if text[-1] == '0' else '0'),
                p.hex() + '00 ' + text.split()[1], p.hex() + ' \u00e4' * 1):
        assert not judge.take_announcement(bad, p + b'\0\0\0\3'), bad
    assert judge.refused_announcements == 9 and released == [] and not judge.participants
    assert judge.take_announcement(judge.announcement(p), p + b'\0\0\0\3')
    assert judge.take_announcement(judge.announcement(p), p + b'\0\0\0\4') and released == [1]   # once
    assert judge.admits(p + b'\0\0\0\7') and not judge.admits(q + b'\0\0\0\1')
    assert not judge.admits(b'P' * 11 + b'Q' + b'\0\0\0\1')


def test_the_key_from_the_environment():
    from pmlsm_msgs_py.core.graph_params import KEY_ENV, new_run_key
    from pmlsm_msgs_py.runtime.writers import RunWriters
    assert RunWriters.from_environ({}) is None
    assert RunWriters.from_environ({KEY_ENV: new_run_key()}) is not None
    assert new_run_key() != new_run_key() and len(bytes.fromhex(new_run_key())) == 32
    for bad, says in (('xyz', 'hex digits'), ('ab' * 8 + 'a', 'hex digits'), ('ab' * 15, 'at least 16 bytes')):
        with pytest.raises(ValueError, match=says):
            RunWriters.from_environ({KEY_ENV: bad})
