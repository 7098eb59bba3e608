"""The recorder's snapshot and CDR encoder (pmlsm_msgs_py.contract.cdr) against two independent
decoders: rclpy's own (Fast CDR) and rosbags' typestore. Padding bytes are not compared
(Fast CDR leaves them uninitialised; the encoder writes zeros)."""
from __future__ import annotations

import importlib

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

from pmlsm_msgs_py.contract import cdr
from pmlsm_msgs_py.contract.cdr import cdr_end, wire_bytes, wire_bytes_of
from pmlsm_msgs_py.recording.tap import type_name_of
from pmlsm_msgs_py.recording.writer_process import snapshot_or_serialise, wire_encoder
from pmlsm_msgs_py.contract.views import (AxisFault, CoordinatorStatus, CurrentCommand, DriveState, Estimates,
                                          FaultReport, Setpoint)

STORE = get_typestore(Stores.ROS2_JAZZY)
MESSAGE_PACKAGES = ('builtin_interfaces', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'trajectory_msgs',
                    'diagnostic_msgs', 'rosgraph_msgs', 'nav_msgs', 'visualization_msgs', 'shape_msgs',
                    'stereo_msgs', 'actionlib_msgs', 'unique_identifier_msgs', 'rcl_interfaces', 'lifecycle_msgs',
                    'std_srvs', 'action_msgs')


def _message_classes() -> list[type]:
    out = []
    for package in MESSAGE_PACKAGES:
        for kind in ('msg', 'srv', 'action'):      # services' and actions' messages too (their _Event types)
            try:
                module = importlib.import_module(f'{package}.{kind}')
            except ImportError:
                continue
            for name in sorted(dir(module)):
                cls = getattr(module, name)
                if isinstance(cls, type) and hasattr(cls, 'SLOT_TYPES') and hasattr(cls, '_TYPE_SUPPORT'):
                    out.append(cls)
    return out


CLASSES = _message_classes()


def _encoded(msg) -> bytes:
    return cdr.encoder_of(type(msg))(cdr.snapshot_of(type(msg))(msg))


def _same_as_rclpy(msg) -> None:
    """As long as the data (cdr.cdr_end walks the message itself; rclpy's bytes are that
    long, or longer, see test_tap), rclpy's header, and rclpy decodes it to the message."""
    mine = _encoded(msg)
    reference = serialize_message(msg)
    assert len(mine) == 4 + (cdr_end(msg) if msg.SLOT_TYPES else 1) <= len(reference)   # no fields: one byte
    assert mine[:4] == reference[:4] == cdr.ENCAPSULATION
    assert deserialize_message(mine, type(msg)) == msg


def test_there_are_message_types_to_check():
    assert len(CLASSES) > 100, [c.__name__ for c in CLASSES]


@pytest.mark.parametrize('cls', CLASSES, ids=lambda c: f'{c.__module__.split(".")[0]}/{c.__name__}')
def test_every_installed_message_type_encodes_as_rclpy_does_or_is_refused_by_name(cls):
    """A default message of every installed type: either the encoding matches rclpy's, or
    compiling it raises UnsupportedType naming the field (the recorder then uses rclpy)."""
    try:
        cdr.snapshot_of(cls)
        cdr.encoder_of(cls)
    except cdr.UnsupportedType as exc:
        assert 'not supported' in str(exc)
        return
    _same_as_rclpy(cls())


def test_installed_types_it_refuses_are_few():
    refused = []
    for cls in CLASSES:
        try:
            cdr.encoder_of(cls)
        except cdr.UnsupportedType:
            refused.append(cls.__name__)
    assert len(refused) <= len(CLASSES) // 10, refused


_finite = st.floats(-1e6, 1e6, allow_nan=False)
_text = st.characters(codec='utf-8', exclude_categories=('Cs',), exclude_characters='\x00')   # ROS strings end at NUL
_names = st.lists(st.text(_text, max_size=12), min_size=1,
                  max_size=4, unique=True)
_stamp = st.integers(0, 2**31 * 10**9 - 1)
_run = st.text('abcdef0123456789', max_size=12)


@st.composite
def _graph_messages(draw):
    """One message of each kind the graph publishes, with drawn values."""
    names = draw(_names)
    n = len(names)
    vec = st.lists(_finite, min_size=n, max_size=n).map(np.array)
    kind = draw(st.sampled_from(('state', 'command', 'setpoint', 'status', 'estimates', 'faults')))
    stamp, run = draw(_stamp), draw(_run)
    if kind == 'state':
        return DriveState(stamp, names, draw(vec), draw(vec), draw(vec), run).to_msg()
    if kind == 'command':
        return CurrentCommand(stamp, names[0], draw(_finite), draw(_finite), draw(_finite), run).to_msg()
    if kind == 'setpoint':
        return Setpoint(stamp, names, draw(_finite), draw(_finite), draw(_finite), draw(vec), run).to_msg()
    if kind == 'status':
        return CoordinatorStatus(stamp, names, draw(vec), draw(vec), draw(vec), run).to_msg()
    if kind == 'estimates':
        mat = np.array(draw(st.lists(_finite, min_size=4 * n, max_size=4 * n))).reshape(n, 4)
        conv = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
        return Estimates(stamp, names, mat, draw(vec), draw(vec), draw(vec), conv, run).to_msg()
    faults = [AxisFault(a, draw(st.integers(0, 2)), draw(st.sampled_from(('', 'watchdog', 'hold'))),
                        draw(st.integers(-1, 10**6)), draw(st.text(_text, max_size=30))) for a in names]
    return FaultReport(stamp, draw(st.text(_text, min_size=1, max_size=10)), faults, run).to_msg()


@settings(max_examples=300, deadline=None)
@given(_graph_messages())
def test_the_graphs_messages_encode_as_rclpy_and_rosbags_read_them(msg):
    _same_as_rclpy(msg)
    mine = _encoded(msg)
    decoded = STORE.deserialize_cdr(mine, type_name_of(msg))       # refuses more than 3 trailing bytes
    again = bytes(STORE.serialize_cdr(decoded, type_name_of(msg)))  # rosbags' own encoding of what it read
    assert len(mine) == len(again)
    assert deserialize_message(again, type(msg)) == msg


def test_a_snapshot_keeps_the_values_of_a_message_that_is_filled_again():
    """A publisher may fill the same message for the next sample (intra.reusable): the
    snapshot taken at publish still encodes the first sample."""
    first = DriveState(1_000_000, ['axis1', 'axis2'], np.array([0.1, 0.2]), np.zeros(2), np.ones(2), 'r1').to_msg()
    expected = _encoded(first)
    snapshot = cdr.snapshot_of(type(first))(first)
    DriveState(2_000_000, ['axisX', 'axis2'], np.array([9.0, 9.0]), np.ones(2), np.zeros(2), 'r2').to_msg(first)
    first.position[0] = -5.0                                    # in place, too
    first.name[1] = 'changed'
    assert cdr.encoder_of(type(first))(snapshot) == expected


def test_a_field_type_it_does_not_take_is_refused_by_name():
    from rosidl_parser import definition as d

    class Wide:
        __slots__ = ('_text', '_check_fields')
        SLOT_TYPES = (d.UnboundedWString(),)

    with pytest.raises(cdr.UnsupportedType, match=r'Wide\.text'):
        cdr.snapshot_of(Wide)
    with pytest.raises(cdr.UnsupportedType, match=r'Wide\.text'):
        cdr.encoder_of(Wide)


def test_the_recorders_two_sides_agree_for_a_type_the_snapshot_refuses(monkeypatch):
    """Where the snapshot refuses a type, the control thread keeps rclpy's bytes and the
    writer cuts them to the wire end: the same bytes as the snapshot path, padding aside."""
    from sensor_msgs.msg import JointState
    msg = DriveState(4_000_000, ['axis1'], np.array([0.5]), np.zeros(1), np.ones(1), 'r9').to_msg()
    fast = wire_encoder(JointState)(snapshot_or_serialise(JointState)(msg))

    def refuse(cls):
        raise cdr.UnsupportedType('refused for the test')
    monkeypatch.setattr('pmlsm_msgs_py.recording.writer_process.snapshot_of', refuse)
    monkeypatch.setattr('pmlsm_msgs_py.recording.writer_process.encoder_of', refuse)
    kept = snapshot_or_serialise(JointState)(msg)
    assert isinstance(kept, bytes)
    slow = wire_encoder(JointState)(kept)
    assert len(slow) == len(fast) + (-len(fast)) % 4          # wire_bytes pads a cut to 4 bytes
    assert deserialize_message(slow, JointState) == deserialize_message(fast, JointState) == msg



def test_sequences_of_messages_without_fields_and_strings_with_nul_encode_as_rclpy_does():
    """A message without fields is one placeholder byte, also as an element of a sequence (a
    service's _Event type); a string ends at its first NUL, as the C string rclpy makes of it."""
    from std_msgs.msg import String
    from std_srvs.srv import Empty, Trigger
    for msg in (Empty.Event(request=[Empty.Request()], response=[Empty.Response()]),
                Trigger.Event(request=[Trigger.Request()], response=[Trigger.Response(success=True, message='ok')]),
                String(data='a\x00bc')):
        mine = _encoded(msg)
        raw = serialize_message(msg)
        assert len(mine) == len(wire_bytes(raw, msg)) == len(wire_bytes_of(raw, type(msg)))  # the cuts count it too
        assert deserialize_message(mine, type(msg)) == deserialize_message(raw, type(msg))
