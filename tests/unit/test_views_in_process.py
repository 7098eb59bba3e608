"""A view handed over in-process (pmlsm_msgs_py.runtime.intra.publish_view) reads as its message
would: the same values to the bit, the same refusals (views.from_msg takes both)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmlsm_msgs_py.contract.views import ContractError, CurrentCommand, DriveState, Estimates, Setpoint

NAMES = ['axis1', 'axis2', 'axis3']
finite = st.floats(-0.5, 0.5, allow_nan=False, width=64)
triple = st.lists(finite, min_size=3, max_size=3).map(np.array)


def _same(a, b) -> None:
    for field in a.__dataclass_fields__:
        x, y = getattr(a, field), getattr(b, field)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), field
        else:
            assert x == y and type(x) is type(y), field


@settings(max_examples=200, deadline=None)
@given(k=st.integers(0, 10**7), y=triple, v=triple, f=triple, r=finite, rate=finite, accel=finite, c=triple,
       iq=finite, est=st.lists(st.one_of(st.floats(-1e3, 1e3, width=64), st.just(float('nan'))),
                               min_size=21, max_size=21),
       conv=st.lists(st.booleans(), min_size=3, max_size=3))
def test_a_view_reads_as_its_message_does(k, y, v, f, r, rate, accel, c, iq, est, conv):
    stamp = k * 1_000_000
    for stopped in ((), ('axis2',), ('axis3', 'axis1')):
        state = DriveState(stamp, NAMES, y, v, f, 'r1', stopped)
        _same(DriveState.from_msg(state), DriveState.from_msg(state.to_msg()))
    command = CurrentCommand(stamp, 'axis2', iq, 50 * iq, run_id='r1')
    _same(CurrentCommand.from_msg(command, 12.0), CurrentCommand.from_msg(command.to_msg(), 12.0))
    setpoint = Setpoint(stamp, NAMES, r, rate, accel, c * 0.1, 'r1')
    _same(Setpoint.from_msg(setpoint), Setpoint.from_msg(setpoint.to_msg()))
    e = np.array(est).reshape(3, 7)
    estimates = Estimates(stamp, NAMES, e[:, :4], e[:, 4], e[:, 5], e[:, 6], np.array(conv), 'r1')
    _same(Estimates.from_msg(estimates), Estimates.from_msg(estimates.to_msg()))


def test_a_view_is_refused_as_its_message_would_be():
    nan = DriveState(0, NAMES, np.array([0.0, np.nan, 0.0]), np.zeros(3), np.zeros(3), 'r1')
    with pytest.raises(ContractError) as exc:
        DriveState.from_msg(nan)
    assert exc.value.kind == 'non_finite'
    with pytest.raises(ContractError) as exc:
        CurrentCommand.from_msg(CurrentCommand(0, 'axis1', 20.0, 1000.0, run_id='r1'), 12.0)
    assert exc.value.kind == 'magnitude'
    with pytest.raises(ContractError) as exc:
        CurrentCommand.from_msg(CurrentCommand(-1_000_000, 'axis1', 1.0, 50.0, run_id='r1'), 12.0)
    assert exc.value.kind == 'stamp'
    short = Estimates(0, NAMES, np.zeros((3, 4)), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3, bool), 'r1')
    with pytest.raises(ContractError) as exc:
        Estimates.from_msg(short)
    assert exc.value.kind == 'size'
    with pytest.raises(ContractError) as exc:
        Setpoint.from_msg(Setpoint(0, ['axis1', 'axis1'], 0.0, 0.0, 0.0, np.zeros(2), 'r1'))
    assert exc.value.kind == 'names'


_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.sampled_from([0.0, 1e9, -1e9, 1.0000001e9, 4.6, np.nan, np.inf]))


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 4), data=st.data())
def test_an_estimates_view_is_read_quickly_as_its_message_would_be(n, data):
    """The coordinator's every-sample path (Estimates._view_quickly) against the message
    path (the view's message, read back): the same values, or the same refusal."""
    floats = data.draw(st.lists(_VALUES, min_size=7 * n, max_size=7 * n))
    converged = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    arr = np.array(floats)
    view = Estimates(5_000_000, [f'axis{i}' for i in range(n)], arr[:4 * n].reshape(n, 4), arr[4 * n:5 * n],
                     arr[5 * n:6 * n], arr[6 * n:], converged, 'r1')
    try:
        expected = Estimates.from_msg(view.to_msg())
    except ContractError as exc:
        with pytest.raises(ContractError) as got:
            Estimates.from_msg(view)
        assert got.value.kind == exc.kind
        return
    got = Estimates.from_msg(view)
    for field in ('arx', 'mass_kg', 'friction_Nspm', 'stiffness_Npm', 'converged'):
        assert np.array_equal(getattr(got, field), getattr(expected, field)), field
    assert (got.names, got.stamp_ns, got.run_id) == (expected.names, expected.stamp_ns, expected.run_id)


wide = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=400, deadline=None)
@given(values=st.lists(st.one_of(_VALUES, st.floats(-20.0, 20.0), st.integers(-20, 20),
                                 st.floats(-20.0, 20.0).map(np.float64)), min_size=3, max_size=3),
       peak=st.sampled_from([12.0, 1e7, 0.0, float('nan')]), axis=st.sampled_from(['axis2', '']),
       stamp=st.sampled_from([0, 5_000_000, 2**31 * 10**9 - 1]))
def test_a_command_view_is_read_quickly_as_its_message_would_be(values, peak, axis, stamp):
    """The drives' every-command path (a view of Python floats checked without an array)
    against the message path: the same values and types, or the same refusal, for any
    values (NaN, infinities, numpy floats, ints, beyond 1e6 or the peak current), axis and
    stamp (a view's stamp a message cannot carry is refused as 'stamp' first, above)."""
    i_d, i_q, thrust = values
    view = CurrentCommand(stamp, axis, i_q, thrust, i_d, 'r1')
    try:
        expected = CurrentCommand.from_msg(view.to_msg(), peak)
    except ContractError as exc:
        with pytest.raises(ContractError) as got:
            CurrentCommand.from_msg(view, peak)
        assert got.value.kind == exc.kind
        return
    _same(CurrentCommand.from_msg(view, peak), expected)


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 4), k=st.integers(0, 2**31 * 1000 - 1), data=st.data(),
       run_id=st.sampled_from(['', 'r1', 'run-2026-12-23']))
def test_a_views_wire_snapshot_is_its_messages_snapshot(n, k, data, run_id):
    """What an in-process recorder keeps of a view (``wire_snapshot``, no message built) is
    what it kept of the message ``to_msg`` builds (cdr.snapshot_of), value for value and bit
    for bit: any doubles or floats (NaN, infinities, -0.0), float64 or float32 arrays, any
    stamp a message carries, 1-4 axes."""
    from pmlsm_msgs_py.contract.cdr import encoder_of, snapshot_of
    names = [f'axis{i + 1}' for i in range(n)]
    dtype = data.draw(st.sampled_from([np.float64, np.float32]))     # a view may carry float32 arrays
    element = wide if dtype is np.float64 else st.floats(width=32)
    vec = st.lists(element, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=dtype))
    stamp = k * 1_000_000 + data.draw(st.integers(0, 999_999))
    views = [
        DriveState(stamp, names, data.draw(vec), data.draw(vec), data.draw(vec), run_id,
                   tuple(data.draw(st.lists(st.sampled_from(names), unique=True)))),
        CurrentCommand(stamp, names[-1], data.draw(wide), data.draw(wide), data.draw(wide), run_id),
        Setpoint(stamp, names, data.draw(wide), data.draw(wide), data.draw(wide), data.draw(vec), run_id),
        Estimates(stamp, names, np.array(data.draw(st.lists(element, min_size=4 * n, max_size=4 * n)),
                                         dtype=dtype).reshape(n, 4),
                  data.draw(vec), data.draw(vec), data.draw(vec),
                  np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n))), run_id),
    ]
    for view in views:
        with np.errstate(over='ignore', invalid='ignore'):   # r + c overflows (inf - inf: NaN) alike on both paths
            msg = view.to_msg()
            got = view.wire_snapshot()
        expected = snapshot_of(type(msg))(msg)
        assert got == expected, type(view).__name__
        assert [type(v) for v in got] == [type(v) for v in expected], type(view).__name__
        assert encoder_of(type(msg))(got) == encoder_of(type(msg))(expected)


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 4), data=st.data())
def test_the_estimates_values_are_numpys_column_stack_with_nan_to_num(n, data):
    """Estimates.values() (what its message and its wire snapshot carry) against the plain
    numpy oracle it replaced: column_stack, then nan_to_num(nan=0) (an infinity becomes the
    largest double, which the reader refuses); any doubles, float32 or float64 arrays."""
    dtype = data.draw(st.sampled_from([np.float64, np.float32]))
    element = wide if dtype is np.float64 else st.floats(width=32)
    vec = st.lists(element, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=dtype))
    arx = np.array(data.draw(st.lists(element, min_size=4 * n, max_size=4 * n)), dtype=dtype).reshape(n, 4)
    est = Estimates(0, [f'axis{i + 1}' for i in range(n)], arx, data.draw(vec), data.draw(vec), data.draw(vec),
                    np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n))), 'r1')
    oracle = np.nan_to_num(np.column_stack([est.arx, est.mass_kg, est.friction_Nspm, est.stiffness_Npm,
                                            est.converged.astype(float)]), nan=0.0)
    got = est.values()
    assert got.dtype == oracle.dtype and got.shape == oracle.shape and got.tobytes() == oracle.tobytes()


def test_estimates_of_different_lengths_are_refused_as_before():
    short = Estimates(0, NAMES, np.zeros((3, 4)), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3, bool), 'r1')
    with pytest.raises(ValueError):
        short.values()


def test_a_message_naming_more_axes_than_any_graph_has_is_refused_by_its_size():
    """Issue 27: a drive state of 10**6 elements took 0.24 s to be refused by its names (every
    receiver listed and compared them); past MAX_AXES names it is refused by its size at once,
    and a message at the bound is still read."""
    from sensor_msgs.msg import JointState

    from pmlsm_msgs_py.core.protocol import MAX_AXES
    big = JointState()
    big.name = [f'a{i}' for i in range(MAX_AXES + 1)]
    big.position = big.velocity = big.effort = [0.0] * (MAX_AXES + 1)
    with pytest.raises(ContractError) as exc:
        DriveState.from_msg(big)
    assert exc.value.kind == 'size' and f'at most {MAX_AXES}' in str(exc.value)
    most = JointState()
    most.name = [f'a{i}' for i in range(MAX_AXES)]
    most.position = most.velocity = most.effort = [0.0] * MAX_AXES
    assert len(DriveState.from_msg(most).names) == MAX_AXES
