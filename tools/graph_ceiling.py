"""The ceiling rclpy sets on the lockstep graph with one process per node, on this machine.

    python tools/graph_ceiling.py [--seconds 4] [--repeats 2]

Runs the lockstep graph's message pattern between six Python processes with no control work
at all: a "sim" publishes a JointState of 3 axes to three "axes", an "identifier" and a
"coordinator"; the identifier answers the coordinator with a 24-value JointState (the
estimates), the coordinator publishes a one-point JointTrajectory (the setpoint) to the
axes, each axis answers the sim with a Vector3Stamped (its current command), and the sim
publishes the next state once all three answered. Same message types, QoS (reliable, keep
last 1000), executor (EventsExecutor) and discovery (localhost, a domain of its own) as the
graph. It prints the ticks per second of that pattern, and of the same without the
identifier's per-tick estimates, so the graph's own lockstep real-time factor
(``tools/benchmark.py --ros``) can be read against what the middleware alone allows.

It is an optimistic ceiling: its axes answer a state without waiting for the setpoint and
its coordinator does not wait for the estimates (the graph's lockstep does both), so only
the sim -> axes -> sim chain sets the pace; the other messages only load the machine.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

AXES = 3
QOS_DEPTH = 1000


def run_role(role: str, seconds: float, estimates: bool) -> None:
    """One process of the pattern (the sim prints the ticks per second)."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    rclpy.init()
    node = Node(role)
    executor = EventsExecutor()
    executor.add_node(node)
    never = Future()
    names = [f'axis{i}' for i in range(AXES)]

    def spin(until) -> None:
        while rclpy.ok() and not until():
            executor.spin_until_future_complete(never, timeout_sec=0.05)

    deadline = time.monotonic() + seconds + 30.0
    if role.startswith('axis'):
        i = int(role[4:])
        pub = node.create_publisher(Vector3Stamped, f'/ceiling/cmd{i}', qos)

        def on_state(msg) -> None:
            cmd = Vector3Stamped()
            cmd.header.stamp = msg.header.stamp
            cmd.vector.y = msg.position[i]
            pub.publish(cmd)
        node.create_subscription(JointState, '/ceiling/state', on_state, qos)
        node.create_subscription(JointTrajectory, '/ceiling/setpoint', lambda msg: None, qos)
    elif role == 'identifier':
        pub = node.create_publisher(JointState, '/ceiling/estimates', qos)
        fields = ('a1', 'a2', 'b0', 'b1', 'M_kg', 'B_Nspm', 'K_Npm', 'converged')

        def on_state(msg) -> None:
            if estimates:
                est = JointState()
                est.header.stamp = msg.header.stamp
                est.name = [f'{a}/{f}' for a in names for f in fields]
                est.position = [0.0] * len(est.name)
                pub.publish(est)
        node.create_subscription(JointState, '/ceiling/state', on_state, qos)
    elif role == 'coordinator':
        pub = node.create_publisher(JointTrajectory, '/ceiling/setpoint', qos)

        def on_state(msg) -> None:
            sp = JointTrajectory()
            sp.header.stamp = msg.header.stamp
            sp.joint_names = names
            point = JointTrajectoryPoint()
            point.positions = [0.0] * AXES
            point.velocities = [0.0] * AXES
            point.accelerations = [0.0] * AXES
            point.effort = [0.0] * AXES
            sp.points = [point]
            pub.publish(sp)
        node.create_subscription(JointState, '/ceiling/state', on_state, qos)
        node.create_subscription(JointState, '/ceiling/estimates', lambda msg: None, qos)
    else:   # the sim
        pub = node.create_publisher(JointState, '/ceiling/state', qos)
        answered = [0]
        tick = [0]
        state = JointState()
        state.name = names

        def publish_state() -> None:
            state.header.stamp.sec, state.header.stamp.nanosec = divmod(tick[0] * 1_000_000, 1_000_000_000)
            state.position = [float(tick[0])] * AXES
            state.velocity = [0.0] * AXES
            state.effort = [0.0] * AXES
            pub.publish(state)

        def on_command(msg) -> None:
            answered[0] += 1
            if answered[0] == AXES:
                answered[0] = 0
                tick[0] += 1
                publish_state()
        for i in range(AXES):
            node.create_subscription(Vector3Stamped, f'/ceiling/cmd{i}', on_command, qos)
        def matched() -> bool:
            return pub.get_subscription_count() >= AXES + 2 and all(
                node.count_publishers(f'/ceiling/cmd{i}') >= 1 for i in range(AXES))
        spin(lambda: time.monotonic() > deadline or matched())
        if not matched():
            raise SystemExit('the six processes did not discover each other within 30 s')
        time.sleep(1.5)          # let the other processes' subscriptions settle
        start = time.perf_counter()
        publish_state()
        spin(lambda: time.perf_counter() - start > seconds)
        print(f'{tick[0] / (time.perf_counter() - start):.0f}', flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
        return
    spin(lambda: time.monotonic() > deadline)
    node.destroy_node()
    rclpy.try_shutdown()


def measure(seconds: float, estimates: bool, domain_id: int) -> float:
    """Ticks per second of one run of the pattern (six processes, cleaned up after)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    base = [sys.executable, __file__, '--role']
    flags = ['--seconds', str(seconds), *([] if estimates else ['--no-estimates'])]
    helpers = [subprocess.Popen([*base, role, *flags], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
               for role in (*(f'axis{i}' for i in range(AXES)), 'identifier', 'coordinator')]
    try:
        sim = subprocess.run([*base, 'sim', *flags], env=env, capture_output=True, text=True, timeout=seconds + 60)
    finally:
        for p in helpers:
            p.terminate()
        for p in helpers:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    if sim.returncode != 0 or not sim.stdout.strip():
        raise RuntimeError(f'the sim process failed: {sim.stderr[-2000:]}')
    return float(sim.stdout.split()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=4.0, help='measured time per run, s')
    parser.add_argument('--repeats', type=int, default=2, help='runs per variant')
    parser.add_argument('--role', help=argparse.SUPPRESS)
    parser.add_argument('--no-estimates', dest='estimates', action='store_false', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_LOG_DIR', os.path.join('/tmp', f'pmlsm-ceiling-{os.getuid()}', 'log'))
    os.environ.setdefault('ROS_HOME', os.path.join('/tmp', f'pmlsm-ceiling-{os.getuid()}', 'home'))
    if args.role:
        run_role(args.role, args.seconds, args.estimates)
        return 0
    from pmlsm_msgs_py.runtime.domains import claim_domain
    print(f'# graph ceiling, {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, {os.cpu_count()} cores; '
          f'load average {" ".join(f"{x:.2f}" for x in os.getloadavg())}')
    with claim_domain(1, 99) as claim:
        for label, estimates in (('the lockstep pattern', True), ('without the per-tick estimates', False)):
            rates = [measure(args.seconds, estimates, claim.domain_id) for _ in range(args.repeats)]
            print(f'  {label:32s} ' + ' / '.join(f'{r:.0f}' for r in rates) + ' ticks per second '
                  f'(= {max(rates) / 1000:.2f} x real time at 1 kHz, best run)', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
