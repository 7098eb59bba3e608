"""Topic names and QoS profiles of the bench (see the README's topic table).

All control topics are reliable with a queue of 10 samples: in lockstep no sample may be
lost, and a queue longer than one lets the sim run a sample ahead of slow subscribers.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

NAMESPACE = '/pmlsm'
CLOCK = '/clock'
DRIVE_STATE = f'{NAMESPACE}/drive/state'              # sensor_msgs/JointState, sim -> all
SETPOINT = f'{NAMESPACE}/coordinator/setpoint'        # trajectory_msgs/JointTrajectory, coordinator -> axes
COORDINATOR_STATUS = f'{NAMESPACE}/coordinator/status'  # sensor_msgs/JointState (e, E, gain)
ESTIMATES = f'{NAMESPACE}/identifier/estimates'       # sensor_msgs/JointState (named values)


def current_command_topic(axis: str) -> str:
    """geometry_msgs/Vector3Stamped from the axis node of ``axis`` to its drive."""
    return f'{NAMESPACE}/{axis}/current_command'


CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
