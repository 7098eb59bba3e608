"""Typed views of the bench's messages: dataclasses with ``to_msg`` and ``from_msg``.

Stamps are integer nanoseconds of the sim's clock; in lockstep sample k is stamped
k * T_s exactly, so a stamp names the sample it belongs to. ``from_msg`` refuses
non-finite values, absurd magnitudes, wrong array sizes, missing, empty or repeated names
and malformed stamps with :class:`ContractError` naming the field (and a ``kind`` the
nodes count refusals by), so nothing malformed gets past a subscriber into the control
code. Whether a well-formed message is *for this sample* (stale, future) and *of this run* is
decided by the sample protocol (:mod:`pmlsm_msgs_py.core.protocol`).

Run identity: every message's ``header.frame_id`` ends in ``@<run id>`` (the id the
launcher hands every node, ``run_id``), after the name the message already carries there
(the axis of a command, the source of a fault report; nothing for the others). A node
started without a run id sends and accepts only messages without one.
"""
from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pmlsm_msgs_py.contract.fields import (ContractError, checked_names, doubles, finite_array,
                                           floats_within, frame_id, ns_to_stamp, split_frame_id, stamp_fields,
                                           stamp_to_ns, view_stamp)


@dataclass
class DriveState:
    """/pmlsm/drive/state (sensor_msgs/JointState): what the drives measure at one sample.

    Fields: ``name`` axis names; ``position`` encoder positions at the sample, m;
    ``velocity`` encoder backward difference, m/s; ``effort`` the thrust the drive held over
    the previous sample (k_t i_q* of the current it applied, i.e. the command within the
    drive's own current limit, or its quick-stop ramp; 0 at sample 0), N, which is what the
    identifier regresses the motion on and the axes' observers take as their input. Stamp:
    sample time. ``header.frame_id``: the run (:func:`frame_id`) and, while some drive holds
    a fault of its own (quick stop or brake, latched until /pmlsm/sim/reset_faults), the
    names of those axes as ``stopped=axis1,axis3`` (``stopped``): what a CiA 402 drive's
    status word says in the same PDO as its position, so that a receiver knows from the
    sample itself, whatever order the fault report comes in, that the drive is no longer
    following its commands (an empty name: every drive follows).

    Refused: no, empty or repeated names; array sizes other than the names'; non-finite
    values; |position| > 10 m, |velocity| > 100 m/s, |effort| > 1e5 N; a malformed stamp; a
    ``stopped=`` frame name that lists other than unique names of the state's axes (any
    other frame name says no drive is stopped, as before there was one: a bag of another
    source reads as it did).
    """

    WIRE_TYPE = JointState  # the message type to_msg builds and wire_snapshot stands for

    stamp_ns: int
    names: list[str]
    position_m: np.ndarray
    velocity_mps: np.ndarray
    applied_thrust_N: np.ndarray
    run_id: str = ''
    stopped: tuple[str, ...] = ()       # the axes whose drive holds a fault of its own

    def to_msg(self, msg: JointState | None = None) -> JointState:
        msg = msg or JointState()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = frame_id(stopped_name(self.stopped), self.run_id)
        msg.name = list(self.names)
        msg.position = self.position_m.tolist()
        msg.velocity = self.velocity_mps.tolist()
        msg.effort = self.applied_thrust_N.tolist()
        return msg

    def wire_snapshot(self) -> tuple:
        """``snapshot_of(JointState)(self.to_msg())``, without the message (see above)."""
        return (*stamp_fields(self.stamp_ns), frame_id(stopped_name(self.stopped), self.run_id), tuple(self.names),
                doubles(self.position_m), doubles(self.velocity_mps), doubles(self.applied_thrust_N))

    POSITION_LIMIT_M = 10.0
    VELOCITY_LIMIT_MPS = 100.0
    THRUST_LIMIT_N = 1e5

    @classmethod
    def from_msg(cls, msg: 'JointState | DriveState') -> 'DriveState':
        """The checked view of a message, or of a view handed over in-process (the same
        checks, on copies of its arrays; :func:`pmlsm_msgs_py.runtime.intra.publish_view`)."""
        if isinstance(msg, DriveState):
            stamp, name, pos, vel, eff, run_id = (view_stamp(msg.stamp_ns), msg.names, msg.position_m,
                                                  msg.velocity_mps, msg.applied_thrust_N, msg.run_id)
            stopped = stopped_name(msg.stopped)
        else:
            stamp, name, pos, vel, eff = stamp_to_ns(msg.header.stamp), msg.name, msg.position, msg.velocity, msg.effort
            stopped, run_id = split_frame_id(msg.header.frame_id)
        names = checked_names('name', name)
        n = len(names)
        return cls(stamp_ns=stamp, names=names,
                   position_m=finite_array('position', pos, n, cls.POSITION_LIMIT_M),
                   velocity_mps=finite_array('velocity', vel, n, cls.VELOCITY_LIMIT_MPS),
                   applied_thrust_N=finite_array('effort', eff, n, cls.THRUST_LIMIT_N),
                   run_id=run_id, stopped=parse_stopped(stopped, names))


#: The frame name of a drive state while some drive holds a fault of its own (see DriveState).
STOPPED_MARK = 'stopped='


def stopped_name(stopped: Sequence[str]) -> str:
    """The drive state's frame name for the axes ``stopped`` ('' when none is)."""
    return STOPPED_MARK + ','.join(stopped) if stopped else ''


def parse_stopped(name: str, names: list[str]) -> tuple[str, ...]:
    """The stopped axes a drive state's frame name lists (:func:`stopped_name`; none for a
    name without the mark), checked against the state's axis ``names``; raises
    :class:`ContractError` (kind ``names``)."""
    if not name.startswith(STOPPED_MARK):
        return ()
    listed = name[len(STOPPED_MARK):].split(',')
    if any(a not in names for a in listed) or len(set(listed)) != len(listed):
        raise ContractError(f'header.frame_id: {name!r} does not list unique names of {names} after '
                            f'{STOPPED_MARK!r}', 'names')
    return tuple(listed)


class LastDecoded:
    """``decode(msg)``, kept for the newest message: called again with the very same message
    object it returns the same view without checking it again.

    In a composed process every subscriber of a topic gets the same message object
    (in-process delivery, :mod:`pmlsm_msgs_py.runtime.intra`, where a published message is never
    changed afterwards, as ROS requires of a received one): the drive state has five
    subscribers, the setpoint three. The views are shared: read them, do not write them."""

    def __init__(self, decode: Callable[[object], object]) -> None:
        self.decode = decode
        self._last: tuple[object, object] | None = None     # (message, view)

    def __call__(self, msg):
        last = self._last
        if last is not None and last[0] is msg:
            return last[1]
        view = self.decode(msg)               # raises ContractError before anything is kept
        self._last = (msg, view)
        return view


_decode_drive_state = LastDecoded(DriveState.from_msg)


def _order_holds(order: list[int] | None, axes: list[str], names: list[str]) -> bool:
    """Whether ``names[order[i]] == axes[i]`` for every axis (the indices found last time)."""
    if order is None or len(order) != len(axes):
        return False
    n = len(names)
    for j, a in zip(order, axes):
        if j >= n or names[j] != a:
            return False
    return True


def decode_state(msg: JointState, axes: list[str], order: list[int] | None,
                 period_ns: int) -> tuple['DriveState', list[int]]:
    """What every consumer of /pmlsm/drive/state does first: check the message, find its
    ``axes`` in it (reusing ``order``, the indices found last time, while they still match)
    and check the stamp is a whole sample.

    Returns the state and the indices of ``axes`` in it (the state is shared with the other
    subscribers of the same message, see :class:`LastDecoded`: read it, do not write it).
    Raises :class:`ContractError` with kind ``unknown_axis`` or ``stamp`` (or the message's
    own fault).
    """
    state = _decode_drive_state(msg)
    names = state.names
    if not _order_holds(order, axes, names):
        try:
            order = [names.index(a) for a in axes]
        except ValueError:
            raise ContractError(f'name: {axes} not all in {names}', 'unknown_axis') from None
    if state.stamp_ns % period_ns:
        raise ContractError(f'header.stamp: {state.stamp_ns} ns is not a whole sample of {period_ns} ns', 'stamp')
    return state, order


@dataclass
class CurrentCommand:
    """/pmlsm/<axis>/current_command (geometry_msgs/Vector3Stamped): one drive's command.

    ``vector.x`` i_d* (A, always 0: the i_d = 0 strategy), ``vector.y`` i_q* (A),
    ``vector.z`` the thrust command it stands for, F* = k_t i_q* (N), for monitoring.
    ``header.frame_id`` is the axis name (and the run, :func:`frame_id`); the stamp is that of
    the drive state it answers.
    """

    WIRE_TYPE = Vector3Stamped  # the message type to_msg builds and wire_snapshot stands for

    stamp_ns: int
    axis: str
    iq_ref_A: float
    thrust_N: float
    id_ref_A: float = 0.0
    run_id: str = ''

    def to_msg(self, msg: Vector3Stamped | None = None) -> Vector3Stamped:
        msg = msg or Vector3Stamped()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = frame_id(self.axis, self.run_id)
        msg.vector.x, msg.vector.y, msg.vector.z = float(self.id_ref_A), float(self.iq_ref_A), float(self.thrust_N)
        return msg

    def wire_snapshot(self) -> tuple:
        """``snapshot_of(Vector3Stamped)(self.to_msg())``, without the message."""
        return (*stamp_fields(self.stamp_ns), frame_id(self.axis, self.run_id), float(self.id_ref_A),
                float(self.iq_ref_A), float(self.thrust_N))

    @classmethod
    def from_msg(cls, msg: 'Vector3Stamped | CurrentCommand', peak_current_A: float = 1e4) -> 'CurrentCommand':
        """Refuses non-finite values, |i_d*| or |i_q*| above ``peak_current_A`` (A), |F*| above
        1e6 N, a missing axis name and a malformed stamp (a view handed over in-process: the
        same checks)."""
        if isinstance(msg, CurrentCommand):
            values, (axis, run_id), stamp = (msg.id_ref_A, msg.iq_ref_A, msg.thrust_N), (msg.axis, msg.run_id), \
                view_stamp(msg.stamp_ns)
            if floats_within(values, 1e6) and abs(values[0]) <= peak_current_A and \
                    abs(values[1]) <= peak_current_A and axis:
                return cls(stamp, axis, values[1], values[2], values[0], run_id)     # the usual command
        else:
            values, (axis, run_id) = [msg.vector.x, msg.vector.y, msg.vector.z], split_frame_id(msg.header.frame_id)
            stamp = stamp_to_ns(msg.header.stamp)
        v = finite_array('vector', values, 3, 1e6)
        if abs(v[0]) > peak_current_A or abs(v[1]) > peak_current_A:
            raise ContractError(f'vector: |i_d*| or |i_q*| above the peak current {peak_current_A} A', 'magnitude')
        if not axis:
            raise ContractError('header.frame_id: the axis name is required', 'names')
        return cls(stamp, axis, float(v[1]), float(v[2]), float(v[0]), run_id)


@dataclass
class Setpoint:
    """/pmlsm/coordinator/setpoint (trajectory_msgs/JointTrajectory, one point).

    ``joint_names`` axis names; ``points[0].positions`` the coupled reference r + c_i each
    axis tracks, m; ``velocities`` dr/dt, m/s; ``accelerations`` d2r/dt2, m/s^2; ``effort``
    the compensation c_i alone, m (so r = positions - effort). The stamp is the sample the
    setpoint applies to (one sample after the state it was computed from).
    """

    WIRE_TYPE = JointTrajectory  # the message type to_msg builds and wire_snapshot stands for

    stamp_ns: int
    names: list[str]
    reference_m: float
    rate_mps: float
    accel_mps2: float
    compensation_m: np.ndarray
    run_id: str = ''
    positions_m: np.ndarray | None = None     # r + c_i, m (set by from_msg)

    def to_msg(self, msg: JointTrajectory | None = None) -> JointTrajectory:
        msg = msg or JointTrajectory()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = frame_id('', self.run_id)
        msg.joint_names = list(self.names)
        n = len(self.names)
        point = JointTrajectoryPoint()
        point.positions = (self.reference_m + self.compensation_m).tolist()
        point.velocities = [float(self.rate_mps)] * n
        point.accelerations = [float(self.accel_mps2)] * n
        point.effort = self.compensation_m.tolist()
        msg.points = [point]
        return msg

    def wire_snapshot(self) -> tuple:
        """``snapshot_of(JointTrajectory)(self.to_msg())``, without the message (one point;
        time_from_start 0)."""
        n = len(self.names)
        point = (doubles(self.reference_m + self.compensation_m), doubles([float(self.rate_mps)] * n),
                 doubles([float(self.accel_mps2)] * n), doubles(self.compensation_m), 0, 0)
        return (*stamp_fields(self.stamp_ns), frame_id('', self.run_id), tuple(self.names), (point,))

    @classmethod
    def from_msg(cls, msg: 'JointTrajectory | Setpoint') -> 'Setpoint':
        """Refuses anything but one point for unique, non-empty joint names with finite
        values within |r + c| <= 10 m, |c| <= 1 m, |dr/dt| <= 100 m/s, |d2r/dt2| <= 1e5 m/s^2,
        and a malformed stamp. A view handed over in-process is read as its message would be
        (r + c_i as the message carries it, r = (r + c_0) - c_0), with the same checks."""
        if isinstance(msg, Setpoint):
            names = checked_names('joint_names', msg.names)
            n = len(names)
            positions = msg.reference_m + msg.compensation_m
            efforts, rates, accels = msg.compensation_m, [float(msg.rate_mps)] * n, [float(msg.accel_mps2)] * n
            stamp, run_id = view_stamp(msg.stamp_ns), msg.run_id
        else:
            names = checked_names('joint_names', msg.joint_names)
            n = len(names)
            if len(msg.points) != 1:
                raise ContractError(f'points: exactly one point is required, got {len(msg.points)}', 'size')
            p = msg.points[0]
            positions, efforts, rates, accels = p.positions, p.effort, p.velocities, p.accelerations
            stamp, run_id = stamp_to_ns(msg.header.stamp), split_frame_id(msg.header.frame_id)[1]
        pos = finite_array('points[0].positions', positions, n, 10.0)
        comp = finite_array('points[0].effort', efforts, n, 1.0)
        vel = finite_array('points[0].velocities', rates, n, 100.0)
        acc = finite_array('points[0].accelerations', accels, n, 1e5)
        return cls(stamp, names, float(pos[0] - comp[0]), float(vel[0]), float(acc[0]), comp, run_id, pos)


decode_setpoint = LastDecoded(Setpoint.from_msg)   # Setpoint.from_msg, shared by an axis process's subscribers


@dataclass
class CoordinatorStatus:
    """/pmlsm/coordinator/status (sensor_msgs/JointState): for monitoring and reports.

    ``position`` tracking errors e_i = r - y_i, m; ``velocity`` synergistic errors
    E_i = e_i - e_(i+1), m; ``effort`` coupling gains g_i (dimensionless). Stamp: the
    sample of the drive state they were computed from.
    """

    stamp_ns: int
    names: list[str]
    errors_m: np.ndarray
    synergistic_m: np.ndarray
    gains: np.ndarray
    run_id: str = ''

    def to_msg(self, msg: JointState | None = None) -> JointState:
        msg = msg or JointState()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = frame_id('', self.run_id)
        msg.name = list(self.names)
        msg.position = self.errors_m.tolist()
        msg.velocity = self.synergistic_m.tolist()
        msg.effort = self.gains.tolist()
        return msg

    @classmethod
    def from_msg(cls, msg: JointState) -> 'CoordinatorStatus':
        n = len(checked_names('name', msg.name))
        return cls(stamp_to_ns(msg.header.stamp), list(msg.name), finite_array('position', msg.position, n),
                   finite_array('velocity', msg.velocity, n), finite_array('effort', msg.effort, n),
                   split_frame_id(msg.header.frame_id)[1])


ESTIMATE_FIELDS = ('a1', 'a2', 'b0', 'b1', 'M_kg', 'B_Nspm', 'K_Npm', 'converged')


@functools.lru_cache(maxsize=64)
def _estimate_names(axes: tuple[str, ...]) -> tuple[str, ...]:
    """The estimates message's names: ``<axis>/<field>`` for every axis and field."""
    return tuple(f'{a}/{f}' for a in axes for f in ESTIMATE_FIELDS)


@dataclass
class Estimates:
    """/pmlsm/identifier/estimates (sensor_msgs/JointState used as named values).

    ``name`` holds '<axis>/<field>' for every axis and field in :data:`ESTIMATE_FIELDS`,
    ``position`` the values: ARX coefficients a1, a2 (-), b0, b1 (m/N); mass M (kg);
    viscous friction B (N*s/m); stiffness K (N/m); converged (1.0 or 0.0, Eq. 16).
    Stamp: the sample of the last drive state used.
    """

    WIRE_TYPE = JointState  # the message type to_msg builds and wire_snapshot stands for

    stamp_ns: int
    names: list[str]
    arx: np.ndarray          # (N, 4)
    mass_kg: np.ndarray
    friction_Nspm: np.ndarray
    stiffness_Npm: np.ndarray
    converged: np.ndarray    # bool
    run_id: str = ''

    def values(self) -> np.ndarray:
        """The named values in the message's order, (N, 8); not-yet-known values (NaN, which
        would be refused) travel as 0 with converged = 0."""
        cols = (self.arx, self.mass_kg, self.friction_Nspm, self.stiffness_Npm, self.converged)
        if all(type(a) is np.ndarray for a in cols) and self.arx.ndim == 2 and all(a.ndim == 1 for a in cols[1:]):
            # the identifier's own views: one concatenation (6 us here against 32 us for
            # column_stack and nan_to_num); arrays of different lengths raise ValueError alike
            values = np.concatenate((self.arx, self.mass_kg[:, None], self.friction_Nspm[:, None],
                                     self.stiffness_Npm[:, None], self.converged[:, None]), axis=1, dtype=float)
        else:
            values = np.column_stack([self.arx, self.mass_kg, self.friction_Nspm, self.stiffness_Npm,
                                      self.converged.astype(float)])
        if not np.isfinite(values).all():
            values = np.nan_to_num(values, nan=0.0)
        return values

    def to_msg(self, msg: JointState | None = None) -> JointState:
        msg = msg or JointState()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = frame_id('', self.run_id)
        msg.name = list(_estimate_names(tuple(self.names)))
        msg.position = self.values().ravel().tolist()
        return msg

    def wire_snapshot(self) -> tuple:
        """``snapshot_of(JointState)(self.to_msg())``, without the message."""
        return (*stamp_fields(self.stamp_ns), frame_id('', self.run_id), _estimate_names(tuple(self.names)),
                doubles(self.values()), b'', b'')

    @classmethod
    def from_msg(cls, msg: 'JointState | Estimates') -> 'Estimates':
        """The checked view; a view handed over in-process is read as its message would be
        (:meth:`values`), with the same checks."""
        k = len(ESTIMATE_FIELDS)
        if isinstance(msg, Estimates):
            names = checked_names('name', msg.names)
            quick = cls._view_quickly(msg, names)
            if quick is not None:
                return quick
            try:
                flat = msg.values().ravel()
            except ValueError as exc:        # arrays of different lengths
                raise ContractError(f'position: {exc}', 'size') from None
            values = finite_array('position', flat, len(names) * k, 1e9).reshape(-1, k)
            stamp, run_id = view_stamp(msg.stamp_ns), msg.run_id
        else:
            if len(msg.name) == 0 or len(msg.name) % k:
                raise ContractError(f'name: expected a multiple of {k} named values', 'names')
            values = finite_array('position', msg.position, len(msg.name), 1e9).reshape(-1, k)
            names = checked_names('name', [n.rsplit('/', 1)[0] for n in msg.name[::k]])
            for i, axis in enumerate(names):
                for j, f in enumerate(ESTIMATE_FIELDS):
                    if msg.name[i * k + j] != f'{axis}/{f}':
                        raise ContractError(f'name[{i * k + j}]: expected {axis}/{f!r}, got {msg.name[i * k + j]!r}',
                                            'names')
            stamp, run_id = stamp_to_ns(msg.header.stamp), split_frame_id(msg.header.frame_id)[1]
        return cls(stamp, names, values[:, :4], values[:, 4], values[:, 5], values[:, 6], values[:, 7] > 0.5, run_id)

    @classmethod
    def _view_quickly(cls, view: 'Estimates', names: list[str]) -> 'Estimates | None':
        """:meth:`from_msg` of a view whose arrays have the shapes a message of ``names``
        needs, without stacking them (the coordinator takes one every sample): the same
        values and the same refusals as the message path (a NaN travels as 0, an infinity
        as a value beyond the 1e9 limit); None where a shape differs (the message path then
        names it)."""
        n = len(names)
        arrays = (view.arx, view.mass_kg, view.friction_Nspm, view.stiffness_Npm, view.converged)
        if not all(isinstance(a, np.ndarray) for a in arrays) or view.arx.shape != (n, 4) or \
                any(a.shape != (n,) for a in arrays[1:]):
            return None
        flat = np.concatenate((view.arx.ravel(), view.mass_kg, view.friction_Nspm, view.stiffness_Npm,
                               view.converged.astype(float)))
        flat[np.isnan(flat)] = 0.0
        if flat.size and not float(np.abs(flat).max()) <= 1e9:
            raise ContractError('position: magnitude above 1e+09', 'magnitude')
        return cls(view_stamp(view.stamp_ns), names, flat[:4 * n].reshape(n, 4), flat[4 * n:5 * n],
                   flat[5 * n:6 * n], flat[6 * n:7 * n], flat[7 * n:] > 0.5, view.run_id)


def sample_index(stamp_ns: int, sample_time_s: float) -> int:
    """Sample number k of a stamp k * T_s (every control message is stamped so)."""
    period_ns = int(round(sample_time_s * 1e9))
    k, rem = divmod(stamp_ns, period_ns)
    if rem != 0:
        raise ContractError(f'header.stamp: {stamp_ns} ns is not a multiple of the sample time {period_ns} ns',
                            'stamp')
    return k


# -- faults -------------------------------------------------------------------------------

OK, WARN, ERROR = 0, 1, 2          # DiagnosticStatus levels (STALE = 3 is not used)
FAULT_CODES = ('', 'watchdog', 'lockstep_timeout', 'overcurrent', 'plant_nonfinite', 'following_error',
               'move_timeout', 'coordinator_lost', 'identifier_lost', 'hold', 'foreign_writer', 'position_limit',
               'overspeed')
#: ERROR codes that mean the drive itself quick-stops its axis (the sim's reports).
DRIVE_STOP_CODES = ('watchdog', 'lockstep_timeout', 'overcurrent', 'plant_nonfinite', 'position_limit', 'overspeed')
#: ERROR codes with which an axis's own controller quick-stops its mover (its own reports).
AXIS_STOP_CODES = ('following_error', 'move_timeout')


@dataclass
class AxisFault:
    """One axis as one source sees it: ``level`` OK/WARN/ERROR; ``code`` one of
    :data:`FAULT_CODES` ('' when OK); ``sample`` at which it latched (-1: none); ``message``
    in words. ERROR means the axis is being stopped (latched until reset)."""

    axis: str
    level: int = OK
    code: str = ''
    sample: int = -1
    message: str = ''


@dataclass
class FaultReport:
    """/pmlsm/faults (diagnostic_msgs/DiagnosticArray): what one node knows of every axis.

    One DiagnosticStatus per axis: ``level``; ``name`` '<source>/<axis>'; ``hardware_id`` the
    axis; ``message`` in words; ``values`` code, sample and source as key/value strings.
    A node publishes its whole report whenever something in it changes. Stamp: the sample
    time at which it changed. Not safety-rated.
    """

    stamp_ns: int
    source: str
    axes: list[AxisFault]
    run_id: str = ''

    def to_msg(self, msg: DiagnosticArray | None = None) -> DiagnosticArray:
        msg = msg or DiagnosticArray()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = frame_id(self.source, self.run_id)
        msg.status = [DiagnosticStatus(level=bytes([a.level]), name=f'{self.source}/{a.axis}', message=a.message,
                                       hardware_id=a.axis,
                                       values=[KeyValue(key='code', value=a.code),
                                               KeyValue(key='sample', value=str(a.sample)),
                                               KeyValue(key='source', value=self.source)])
                      for a in self.axes]
        return msg

    @classmethod
    def from_msg(cls, msg: DiagnosticArray) -> 'FaultReport':
        source, run_id = split_frame_id(msg.header.frame_id)
        if not source:
            raise ContractError('header.frame_id: the source node is required', 'names')
        axes = []
        for i, st in enumerate(msg.status):
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            if level not in (OK, WARN, ERROR):
                raise ContractError(f'status[{i}].level: {level} is not OK, WARN or ERROR', 'value')
            if st.name != f'{source}/{st.hardware_id}':
                raise ContractError(f'status[{i}].name: expected {source}/{st.hardware_id}, got {st.name!r}', 'names')
            values = {kv.key: kv.value for kv in st.values}
            code = values.get('code', '')
            if code not in FAULT_CODES or (level == OK) != (code == ''):
                raise ContractError(f'status[{i}].values.code: {code!r} with level {level}', 'value')
            try:
                sample = int(values.get('sample', '-1'))
            except ValueError:
                raise ContractError(f'status[{i}].values.sample: {values.get("sample")!r}', 'value') from None
            axes.append(AxisFault(st.hardware_id, level, code, sample, st.message))
        checked_names('status[].hardware_id', [a.axis for a in axes])
        return cls(stamp_to_ns(msg.header.stamp), source, axes, run_id)
