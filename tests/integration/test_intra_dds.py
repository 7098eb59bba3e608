"""The composed profile through real DDS: in a process under it, a message of the process's
own writer reaches its local subscriber once, in-process, while a reader in another process
(as ``ros2 topic echo`` would) gets every message through DDS; without it, the bus finds
that local readers match and the topic goes one way only."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

CHILD = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from pmlsm_msgs_py.runtime import intra
    QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    use_profile = sys.argv[1] == 'profile'
    if use_profile:
        intra.use_composed_profile()
    rclpy.init()
    bus = intra.enable(rclpy.get_default_context())
    writer, reader = rclpy.create_node('writer'), rclpy.create_node('reader')
    local, from_dds = [], []
    pub = intra.create_publisher(writer, String, '/pmlsm_test/chatter', QOS)
    sub = intra.create_subscription(reader, String, '/pmlsm_test/chatter', local.append, QOS)
    deadline = time.monotonic() + 20
    while pub.publisher.get_subscription_count() < (1 if use_profile else 2) and time.monotonic() < deadline:
        time.sleep(0.01)                     # the outside reader (the test process)
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(writer); ex.add_node(reader)
    for k in range(50):
        msg = String(); msg.data = f'm{k}'
        pub.publish(msg)
        bus.drain(1.0)
        ex.spin_once(timeout_sec=0.002)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
        bus.drain(1.0)
    print(json.dumps({'match': bus.local_endpoints_match, 'local': [m.data for m in local],
                      'counts': bus.counts()}), flush=True)
    rclpy.shutdown()
''')


def _start(code: str, ros_domain: int, *args: str) -> subprocess.Popen:
    """A child process running ``code`` on the test's domain, without the caller's Fast DDS
    profile (the child chooses its own)."""
    env = {k: v for k, v in os.environ.items() if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE',
                                                             'FASTDDS_DEFAULT_PROFILES_FILE')}
    env['ROS_DOMAIN_ID'] = str(ros_domain)
    return subprocess.Popen([sys.executable, '-c', code, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _report(child: subprocess.Popen, out: str, err: str) -> dict:
    """The child's last line (its JSON report), once it has exited 0."""
    assert child.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def _reap(child: subprocess.Popen, node) -> None:
    if child.poll() is None:
        child.kill()
        child.wait()
    node.destroy_node()


@pytest.mark.parametrize('mode', ['profile', 'default'])
def test_local_subscriber_gets_each_message_once_beside_an_outside_reader(mode, ros_domain, context):
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    outside = []
    node = rclpy.create_node('outside_reader', context=context)
    keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(String, '/pmlsm_test/chatter', lambda m: outside.append(m.data), keep_all)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    child = _start(CHILD, ros_domain, mode)
    try:
        deadline = time.monotonic() + 60
        while child.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        out, err = child.communicate(timeout=10)
    finally:
        _reap(child, node)
    report = _report(child, out, err)
    expected = [f'm{k}' for k in range(50)]
    assert report['match'] is (mode == 'default')
    # Either way the local subscriber sees every message exactly once, in order ...
    assert report['local'] == expected
    # ... and the outside reader gets all of them through DDS (reliable, keep all).
    assert outside == expected
    if mode == 'profile':
        assert report['counts']['local_messages'] == 50 and report['counts']['dds_messages'] == 50
    else:
        assert report['counts']['local_messages'] == 0 and report['counts']['dds_messages'] == 50


CLOSED_CHILD = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from pmlsm_msgs_py.runtime import intra
    QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    intra.use_composed_profile()
    rclpy.init()
    bus = intra.enable(rclpy.get_default_context())
    bus.close_to_outside_writers(())          # every writer of the topic is in this process
    writer, reader = rclpy.create_node('writer'), rclpy.create_node('reader')
    got = []
    pub = intra.create_publisher(writer, String, '/pmlsm_test/closed', QOS)
    intra.create_subscription(reader, String, '/pmlsm_test/closed', lambda m: got.append(m.data), QOS)
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(writer); ex.add_node(reader)
    print('ready', flush=True)
    end = time.monotonic() + 30
    k = 0
    while time.monotonic() < end and intra.refused_from_outside(reader).get('/pmlsm_test/closed', 0) < 20:
        if k < 10:
            msg = String(); msg.data = f'own{k}'; pub.publish(msg); k += 1
        bus.drain(1.0)
        ex.spin_once(timeout_sec=0.01)
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
        bus.drain(1.0)
    print(json.dumps({'got': got, 'refused': intra.refused_from_outside(reader)}), flush=True)
    rclpy.shutdown()
''')


def test_a_closed_process_refuses_every_message_of_its_topic_from_another_process(ros_domain, context):
    """A composed process whose every writer of a topic is its own (the whole graph): 20
    messages another process writes there (as a hijacker copying the run id would) are
    refused one by one and counted; its own 10 reach its subscriber in-process."""
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    node = rclpy.create_node('hijacker', context=context)
    keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(String, '/pmlsm_test/closed', keep_all)
    child = _start(CLOSED_CHILD, ros_domain)
    try:
        assert child.stdout.readline().strip() == 'ready'
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert pub.get_subscription_count() >= 1, 'the outside writer never matched the reader'
        for k in range(20):
            msg = String()
            msg.data = f'hijack{k}'
            pub.publish(msg)
        out, err = child.communicate(timeout=60)
    finally:
        _reap(child, node)
    report = _report(child, out, err)
    assert report['got'] == [f'own{k}' for k in range(10)]
    assert report['refused'] == {'/pmlsm_test/closed': 20}
