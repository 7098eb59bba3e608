"""Topic names and QoS profiles of the bench (see the README's topic table).

All control topics are reliable with a history of 1000 samples (1 s at 1 kHz): in lockstep
no sample may be lost, and a reliable writer only re-sends what is still in its history, so
a subscriber that falls behind for a while (a recorder on a loaded machine) still gets every
sample. The control nodes themselves consume each sample as it comes.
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


CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
