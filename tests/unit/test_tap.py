"""The recorder's CDR bytes against an independent encoder (rosbags' typestore)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore

from pmlsm_msgs_py.contract.cdr import cdr_end, wire_bytes, wire_bytes_of
from pmlsm_msgs_py.recording.tap import type_name_of
from pmlsm_msgs_py.contract.views import CurrentCommand, DriveState, Setpoint

STORE = get_typestore(Stores.ROS2_JAZZY)


def _estimates():
    from sensor_msgs.msg import JointState
    names = [f'axis{i}/{f}' for i in (1, 2, 3) for f in ('a1', 'a2', 'M_kg', 'B_Nspm', 'converged')]
    return JointState(name=names, position=[0.5] * len(names))       # empty velocity and effort


@pytest.mark.parametrize('make', [
    _estimates,
    lambda: DriveState(3_000_000, ['axis1', 'axis2', 'axis3'], np.zeros(3), np.ones(3), np.full(3, 2.0)).to_msg(),
    lambda: Setpoint(5_000_000, ['axis1', 'axis2'], 0.03, 0.1, 0.0, np.zeros(2)).to_msg(),
    lambda: CurrentCommand(1_000_000, 'axis2', 1.5, 75.0).to_msg(),
])
def test_wire_bytes_are_what_rosbags_encodes(make):
    """rosbags accepts at most 3 trailing bytes; its own encoding of the decoded message is
    the reference for the length, and what it decodes is the message's every field (the
    padding bytes are left as Fast CDR leaves them, not compared)."""
    msg = make()
    data = wire_bytes(serialize_message(msg), msg)
    decoded = STORE.deserialize_cdr(data, type_name_of(msg))
    reference = STORE.serialize_cdr(decoded, type_name_of(msg))
    assert 4 + cdr_end(msg) == len(reference)
    assert len(data) == len(reference) + (-len(reference)) % 4 and len(data) % 4 == 0
    assert _fields(decoded) == _fields(msg)


def _fields(value):
    """Every field of a ROS message (rclpy's or rosbags'), as plain Python values."""
    slots = getattr(value, 'get_fields_and_field_types', None)
    if slots is not None:
        return {k: _fields(getattr(value, k)) for k in value.get_fields_and_field_types()}
    if hasattr(value, '__dataclass_fields__'):
        return {k: _fields(getattr(value, k)) for k in value.__dataclass_fields__ if k != '__msgtype__'}
    if isinstance(value, (list, tuple, np.ndarray)) or type(value).__name__ == 'array':
        return [_fields(v) for v in value]
    return value.item() if isinstance(value, np.generic) else value


def test_the_estimates_are_too_long_before_the_cut():
    """serialize_message gives 8 bytes too many for a JointState whose velocity and effort
    are empty (the identifier's estimates), which rosbags refuses."""
    msg = _estimates()
    raw = serialize_message(msg)
    assert len(raw) - len(wire_bytes(raw, msg)) == 8
    with pytest.raises(Exception, match='size mismatch'):
        STORE.deserialize_cdr(raw, type_name_of(msg))


# No NUL: rclpy's serialiser ends a string at its first NUL, which the bytes then say and the
# message walk (len of the Python text) does not know.
_TEXT = st.text(alphabet=st.characters(codec='utf-8', exclude_categories=('Cs',), exclude_characters='\x00'),
                max_size=12)
_FLOATS = st.lists(st.floats(allow_nan=False, width=64), max_size=5)


def _joint_state(names, position, velocity, effort, frame):
    from sensor_msgs.msg import JointState
    msg = JointState(name=names, position=position, velocity=velocity, effort=effort)
    msg.header.frame_id = frame
    return msg


def _trajectory(joints, points, frame):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory(joint_names=joints, points=[JointTrajectoryPoint(positions=p, velocities=v)
                                                      for p, v in points])
    msg.header.frame_id = frame
    return msg


def _diagnostics(statuses):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    return DiagnosticArray(status=[DiagnosticStatus(level=bytes([lvl]), name=n, message=m,
                                                    values=[KeyValue(key=k, value=v) for k, v in kv])
                                   for lvl, n, m, kv in statuses])


_MESSAGES = st.one_of(
    st.builds(_joint_state, st.lists(_TEXT, max_size=4), _FLOATS, _FLOATS, _FLOATS, _TEXT),
    st.builds(_trajectory, st.lists(_TEXT, max_size=3), st.lists(st.tuples(_FLOATS, _FLOATS), max_size=3), _TEXT),
    st.builds(_diagnostics, st.lists(st.tuples(st.integers(0, 3), _TEXT, _TEXT,
                                               st.lists(st.tuples(_TEXT, _TEXT), max_size=2)), max_size=3)),
    st.builds(lambda x, f: CurrentCommand(1_000_000, f or 'a', x, 2 * x).to_msg(),
              st.floats(-10, 10), st.text(alphabet='abc12', max_size=8)))


@settings(max_examples=300, deadline=None)
@given(msg=_MESSAGES)
def test_the_bytes_alone_give_the_same_cut_as_the_message(msg):
    """The bag writer cuts serialize_message's bytes by reading the lengths in them
    (:func:`wire_bytes_of`); it must cut where the walk of the message (:func:`wire_bytes`)
    does, for every layout the graph publishes: strings (multi-byte too), empty and full
    sequences of doubles and of strings, nested sequences, octets before strings."""
    data = serialize_message(msg)
    assert wire_bytes_of(data, type(msg)) == wire_bytes(data, msg)


def test_a_message_without_fields_keeps_its_placeholder_byte():
    """std_msgs/Empty is one placeholder octet on the wire: neither cut may drop it."""
    from std_msgs.msg import Empty
    data = serialize_message(Empty())
    assert wire_bytes_of(data, Empty) == wire_bytes(data, Empty()) == data
    assert STORE.deserialize_cdr(data, 'std_msgs/msg/Empty') is not None


def test_the_recorded_writers_profile_shortens_the_heartbeat_unless_the_user_has_a_profile():
    import xml.etree.ElementTree as ET
    from pmlsm_msgs_py.recording.recorder import WRITER_PROFILE, recorded_writers_environment
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    period = ET.parse(WRITER_PROFILE).getroot().find('.//f:data_writer/f:times/f:heartbeatPeriod', ns)
    assert int(period.find('f:sec', ns).text) == 0 and int(period.find('f:nanosec', ns).text) == 10_000_000
    env = recorded_writers_environment({'ROS_DOMAIN_ID': '5'})
    assert env['FASTDDS_DEFAULT_PROFILES_FILE'] == env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(WRITER_PROFILE)
    assert env['ROS_DOMAIN_ID'] == '5'
    own = {'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}
    # the user's file stays, given under the name Fast DDS 2.14 reads as well
    assert recorded_writers_environment(own) == {**own, 'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}


def test_the_recorders_executor_thread_keeps_what_ended_it():
    """An exception in discovery or a service ends the recorder's executor thread; it is kept
    for main(), which stops and exits 1 (before, the recorder went on without discovery)."""
    from unittest import mock

    from pmlsm_msgs_py.recording.recorder import _spin_until, _StopFlag

    class Failing:
        def spin_once(self, timeout_sec):
            raise ValueError('discovery failed')
    failure: list = []
    with mock.patch('pmlsm_msgs_py.recording.recorder.rclpy.ok', lambda: True):
        _spin_until(Failing(), _StopFlag(), failure)
    assert [repr(e) for e in failure] == [repr(ValueError('discovery failed'))]
