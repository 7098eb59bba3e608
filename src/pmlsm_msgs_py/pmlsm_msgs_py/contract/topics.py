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
FAULTS = f'{NAMESPACE}/faults'                        # diagnostic_msgs/DiagnosticArray, sim, axes, coordinator -> all
WRITERS = f'{NAMESPACE}/writers'                      # std_msgs/String, each node process -> all (writers.py)

# std_srvs/srv/Trigger services (not safety-rated fault handling):
SIM_RESET_FAULTS = f'{NAMESPACE}/sim/reset_faults'            # clear the drives' latched faults
COORDINATOR_RESET_FAULTS = f'{NAMESPACE}/coordinator/reset_faults'  # end the hold (no ERROR may be active)
#: The coordinator's reset answers with this (and what is latched) while an ERROR is still
#: reported: the reports of the other nodes' resets may still be on their way (pmlsm reset).
HOLD_KEPT_LATCHED = 'hold kept: faults still latched'
IDENTIFIER_RESET_FAULTS = f'{NAMESPACE}/identifier/reset_faults'    # clear its foreign-writer report, report again


def axis_reset_faults_service(axis: str) -> str:
    """std_srvs/Trigger: clear ``axis``'s latched following-error fault."""
    return f'{NAMESPACE}/{axis}/reset_faults'


def axis_rearm_coupling_service(axis: str) -> str:
    """std_srvs/Trigger: re-couple ``axis`` to the coordinator after it was declared lost."""
    return f'{NAMESPACE}/{axis}/rearm_coupling'


def current_command_topic(axis: str) -> str:
    """geometry_msgs/Vector3Stamped from the axis node of ``axis`` to its drive."""
    return f'{NAMESPACE}/{axis}/current_command'


CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
# Real time: an axis needs only the newest drive state and setpoint (answering a backlog of
# old ones after a stall is worse than useless), so its readers keep one sample, best effort:
# a reliable reader that was stopped makes the writer resend its whole history first (seen
# to starve a resumed axis for hundreds of samples), a lost sample is a deadline miss anyway.
REALTIME_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
# The setpoints likewise, but two: the coordinator answers the drive state of sample 0 with
# the setpoints of samples 0 and 1 at once, and the axes answer sample 0 (which starts the
# drives' clock) with the first of them.
REALTIME_SETPOINT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2, reliability=ReliabilityPolicy.BEST_EFFORT,
                                   durability=DurabilityPolicy.VOLATILE)
# Fault reports are few and must not be missed by a node that starts listening late: the
# last reports of each publisher are kept for late joiners.
FAULTS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Each node process's announcement of itself as one of the run's writers: few, and a node
# that starts late must still get every one.
WRITERS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


def graph_topics(axes: list[str]) -> list[str]:
    """Every topic of the graph with these axes (what a recording of a run holds)."""
    return [CLOCK, DRIVE_STATE, SETPOINT, COORDINATOR_STATUS, ESTIMATES, FAULTS,
            *[current_command_topic(a) for a in axes]]
