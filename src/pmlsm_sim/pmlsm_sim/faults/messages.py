"""Bad and plausible-but-foreign messages for every input of the graph."""
from __future__ import annotations

from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pmlsm_msgs_py.contract.views import ESTIMATE_FIELDS, frame_id, ns_to_stamp


def bad_messages(period_ns: int, now: int, names: list[str], run_id: str = '') -> dict[str, list]:
    """Malformed, non-finite, absurd, misnamed, stale and future messages for every input of
    the graph, carrying ``run_id`` (so that each is refused for its own defect, not as
    foreign); ``now`` is a recent sample (stale stamps are well before it)."""
    far = (now + 100_000) * period_ns
    old = max(now - 100, 0) * period_ns

    tag = frame_id('', run_id)

    def state(stamp: int, names_: list[str], pos: list[float], vel=None, eff=None) -> JointState:
        m = JointState()
        m.header.stamp = ns_to_stamp(stamp)
        m.header.frame_id = tag
        m.name, m.position = names_, pos
        m.velocity = vel if vel is not None else [0.0] * len(pos)
        m.effort = eff if eff is not None else [0.0] * len(pos)
        return m

    def command(stamp: int, axis: str, iq: float, thrust: float = 0.0) -> Vector3Stamped:
        m = Vector3Stamped()
        m.header.stamp = ns_to_stamp(stamp)
        m.header.frame_id = frame_id(axis, run_id)
        m.vector.y, m.vector.z = iq, thrust
        return m

    def setpoint(stamp: int, names_: list[str], pos: list[float], eff=None, n_points: int = 1) -> JointTrajectory:
        m = JointTrajectory()
        m.header.stamp = ns_to_stamp(stamp)
        m.header.frame_id = tag
        m.joint_names = names_
        for _ in range(n_points):
            p = JointTrajectoryPoint()
            p.positions = pos
            p.velocities = [0.0] * len(pos)
            p.accelerations = [0.0] * len(pos)
            p.effort = eff if eff is not None else [0.0] * len(pos)
            m.points.append(p)
        return m

    def estimates(stamp: int, names_: list[str], value: float) -> JointState:
        m = JointState()
        m.header.stamp = ns_to_stamp(stamp)
        m.header.frame_id = tag
        m.name = [f'{a}/{f}' for a in names_ for f in ESTIMATE_FIELDS]
        m.position = [value] * len(m.name)
        return m

    nan, inf = float('nan'), float('inf')
    odd = now * period_ns + 1                    # not a multiple of the sample time
    bad_stamp = state(old, names, [0.0] * 3)
    bad_stamp.header.stamp.nanosec = 1_500_000_000                   # nanoseconds out of range
    states = [state(old, names, [nan, 0.0, 0.0]), state(old, names, [inf, 0.0, 0.0]),
              state(old, names, [1e6, 0.0, 0.0]), state(old, names, [0.0, 0.0]),
              state(old, [], []), state(old, [names[0], names[0], names[2]], [0.0] * 3),
              state(old, ['x', 'y', 'z'], [0.0] * 3), state(odd, names, [0.0] * 3),
              state(far, names, [0.0] * 3), state(old, names, [0.0] * 3), bad_stamp]
    commands = []
    for a in names:
        commands += [command(now * period_ns, a, nan), command(now * period_ns, a, inf),
                     command(now * period_ns, a, 1e6), command(now * period_ns, 'not-' + a, 1.0),
                     command(odd, a, 1.0), command(far, a, 1.0), command(old, a, 1.0)]
    setpoints = [setpoint(old, names, [nan, 0.0, 0.0]), setpoint(old, names, [0.0, 0.0]),
                 setpoint(old, names, [0.0] * 3, n_points=2), setpoint(old, [names[0]] * 3, [0.0] * 3),
                 setpoint(old, ['x', 'y', 'z'], [0.0] * 3), setpoint(odd, names, [0.0] * 3),
                 setpoint(far, names, [0.0] * 3), setpoint(old, names, [0.0] * 3),
                 setpoint(old, names, [1e3, 0.0, 0.0]), setpoint(old, names, [0.0] * 3, eff=[5.0, 0.0, 0.0])]
    est = [estimates(old, names, nan), estimates(old, names, 1e12), estimates(odd, names, 5.0),
           estimates(far, names, 5.0), estimates(old, names[:2] + ['x'], 5.0)]
    bad_names = estimates(old, names, 5.0)
    bad_names.name[3] = 'axis1/oops'
    est.append(bad_names)
    return {'state': states, 'command': commands, 'setpoint': setpoints, 'estimates': est}


def plausible_garbage(period_ns: int, now: int, names: list[str]) -> dict[str, list]:
    """Well-formed messages that *would* disturb the run if they reached it (the next
    samples' stamps, large but valid values): for the other domain."""
    states, commands = [], []
    for k in range(now, now + 40):
        m = JointState()
        m.header.stamp = ns_to_stamp(k * period_ns)
        m.name, m.position, m.velocity, m.effort = list(names), [0.05, -0.05, 0.02], [1.0, -1.0, 0.5], [100.0] * 3
        states.append(m)
        for a in names:
            c = Vector3Stamped()
            c.header.stamp = ns_to_stamp(k * period_ns)
            c.header.frame_id = a
            c.vector.y, c.vector.z = 11.0, 550.0
            commands.append(c)
    return {'state': states, 'command': commands}
