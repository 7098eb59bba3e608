"""The bridge's drives: N CiA 402 drives over CANopen as :class:`~pmlsm_sim.drive_side.interface.Drives`.

:class:`CanopenDrives` speaks CiA 402 through python-canopen's ``BaseNode402`` (its power
state machine: the transition table, the statusword decoding and the controlword path):

* :meth:`CanopenDrives.configure`: each node answers (its device type is a CiA 402 drive),
  NMT pre-operational, the process data mapped by SDO (:data:`pmlsm_sim.canopen.objects.PDO_MAPS`),
  cyclic synchronous torque mode (0x6060 = 10, confirmed in 0x6061), the scaling read from
  the drive (rated force 0x6076, force constant 0x2000, encoder increment 0x2001), the
  producer heartbeat, NMT operational, then shutdown, switch on and enable operation. A
  node that does not answer, or a drive that will not take the mode or the state, is a
  :class:`DriveBridgeError` naming the node id; nothing is enabled then.
* each sample: :meth:`apply` writes every target torque (0x6071, per mille of rated force)
  by RPDO1 and sends one SYNC; the drives answer with TPDO1 (position actual, torque actual),
  which the sample's own thread takes off the bus, and :meth:`measure` reads them (encoder
  positions, m; backward-difference velocity, m/s).
  A drive that does not answer within the answer time is a trip (``no_answer``).
* a drive's EMCY is a trip carrying its error code; a drive whose statusword says FAULT,
  or whose heartbeat is older than its limit, is a trip too (``drive_fault``,
  ``heartbeat_lost``). :meth:`fault` sends quick stop (controlword 0x0002) and
  :meth:`reset_faults` fault reset and enable operation again.

Not safety-rated: the drives' STO and hardware enable stay outside.
"""
from __future__ import annotations

import contextlib
import logging
import struct
import time
from collections.abc import Iterator, Sequence
from typing import Any

import can
import canopen
import numpy as np
from canopen.profiles.p402 import BaseNode402, State402
from canopen.nmt import NmtError
from canopen.sdo.exceptions import SdoError

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_sim.canopen import objects as obj

__all__ = ['CanopenDrives', 'DriveBridgeError']

_TPDO1 = struct.Struct('<ih')      # position actual (increments), torque actual (per mille)
RECEIVE_CYCLE_S = 0.005            # the receive threads' poll while a reset speaks SDO, s
MODE_SWITCH_S = 0.5                # the longest the bridge waits for 0x6061 to show the mode, s
logger = logging.getLogger(__name__)


class DriveBridgeError(PmlsmError, RuntimeError):
    """A drive on the bus cannot be configured or enabled; the message names its node id."""


class CanopenDrives:
    """CiA 402 drives ``node_ids`` (axis order) on ``network`` (a connected ``canopen.Network``).

    Args:
        sample_time_s: the SYNC period the drives are told (0x1006), s.
        answer_timeout_s: the longest a sample waits for every drive's TPDO1, s.
        heartbeat_ms: each drive's producer heartbeat (0x1017); a drive silent for three of
            them trips ``heartbeat_lost`` (0: not watched).
        peers: the networks of simulated drives in this process (``canopen-sim``), whose
            frames the sample's thread delivers too.

    After :meth:`configure` no thread of python-canopen's delivers frames: each sample
    delivers its own (it sends, then takes what the bus holds, in order, until every drive
    has answered), so a sample costs no thread hand-over; a reset, which speaks SDO, runs
    with the receive threads again.
    """

    def __init__(self, network: canopen.Network, node_ids: Sequence[int], sample_time_s: float,
                 answer_timeout_s: float = 0.05, heartbeat_ms: int = 100,
                 peers: Sequence[canopen.Network] = ()) -> None:
        self.network = network
        self.peers = list(peers)
        self.node_ids = list(node_ids)
        self.n_axes = n = len(self.node_ids)
        self.sample_time_s = sample_time_s
        self.answer_timeout_s = answer_timeout_s
        self.heartbeat_ms = heartbeat_ms
        self.nodes = [BaseNode402(node_id, str(obj.EDS_PATH)) for node_id in self.node_ids]
        for node in self.nodes:
            network.add_node(node)
        self.scaling: list[obj.DriveScaling] = []
        self.peak_current_A: list[float] = []           # each drive's max torque 0x6072 as a current, A
        self.faulted = np.zeros(n, dtype=bool)
        self.velocity_mps = np.zeros(n)
        self.applied_iq_A = np.zeros(n)
        self.force_constant = np.zeros(n)
        self.trips: list[dict[str, Any]] = []
        self.sample = 0
        self.syncs = 0
        self.malformed_frames = 0          # TPDO1 frames of another length than the mapping's
        self.undecodable_frames = 0        # frames a callback could not decode (logged, else ignored)
        self._counts = np.zeros(n, dtype=np.int64)
        self._increment_m = np.zeros(n)
        self._rated_N = np.ones(n)
        self._torque = np.zeros(n, dtype=np.int64)
        self._answered = np.zeros(n, dtype=bool)
        self._silent = np.zeros(n, dtype=bool)              # tripped no_answer / heartbeat_lost, until reset
        self._last_y: np.ndarray | None = None
        self._emcy: list[tuple[int, int]] = []              # (axis, code), taken by the next sample
        self._heartbeat_at = np.zeros(n)

    # -- configure -----------------------------------------------------------------------------

    def configure(self) -> None:
        """Map, scale and enable every drive (see the module docstring); raise on the first
        drive that cannot be, naming it, with none enabled (those enabled before it are
        disabled again)."""
        try:
            for i, node in enumerate(self.nodes):
                self._configure_one(i, node)
            for node in self.nodes:
                node.nmt.state = 'OPERATIONAL'
            for i, node in enumerate(self.nodes):
                self._enable(i, node)
            self.force_constant = np.array([s.force_constant_NpA for s in self.scaling])
            # DriveScaling's conversions as arrays, in its order of operations (the same bits)
            self._increment_m = np.array([s.increment_m for s in self.scaling])
            self._rated_N = np.array([s.rated_force_N for s in self.scaling])
            self._read_sample_zero()
        except BaseException:
            self.disable()
            raise
        self._receive_threads(False)

    def _receive_threads(self, on: bool) -> None:
        """python-canopen's receive threads on (configure, resets: SDO waits for them) or off
        (the samples deliver their own frames)."""
        for net in (self.network, *self.peers):
            if on and net.notifier is None:        # a short cycle: stopping it waits one cycle at most
                net.notifier = can.Notifier(net.bus, net.listeners, RECEIVE_CYCLE_S)
            elif not on and net.notifier is not None:
                net.notifier.stop(net.NOTIFIER_SHUTDOWN_TIMEOUT)
                net.notifier = None

    @contextlib.contextmanager
    def receiving(self) -> Iterator[None]:
        """Between samples: python-canopen's receive threads deliver frames, so that SDO and
        ``BaseNode402``'s state changes work (a reset, a test); the samples' own delivery after."""
        self._receive_threads(True)
        try:
            yield
        finally:
            self._receive_threads(False)

    def _deliver(self, net: canopen.Network, timeout_s: float) -> bool:
        """Deliver one received frame of ``net`` (waiting at most ``timeout_s``); False: none."""
        msg = net.bus.recv(timeout_s)
        if msg is None:
            return False
        if not (msg.is_error_frame or msg.is_remote_frame):
            try:
                net.notify(msg.arbitration_id, msg.data, msg.timestamp)
            except Exception as exc:     # noqa: BLE001 - as python-canopen's own listener: a frame no callback
                self.undecodable_frames += 1       # can decode (BaseNode402's of a short TPDO) stops nothing
                logger.warning('frame 0x%X not decoded: %s', msg.arbitration_id, exc)
        return True

    def _configure_one(self, i: int, node: BaseNode402) -> None:
        try:
            self._configure_objects(i, node)
        except (SdoError, NmtError) as exc:
            raise DriveBridgeError(f'CANopen node {node.id}: configure failed ({type(exc).__name__}: {exc})') from None

    def _configure_objects(self, i: int, node: BaseNode402) -> None:
        try:
            device_type = node.sdo[obj.DEVICE_TYPE].raw
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
            raise DriveBridgeError(f'CANopen node {node.id}: no answer to an SDO read of 0x1000 ({exc}); check '
                                   'its node id, the bus and its power') from None
        if device_type & 0xFFFF != 402:
            raise DriveBridgeError(f'CANopen node {node.id}: device type 0x{device_type:08X} is not a CiA 402 drive')
        node.nmt.state = 'PRE-OPERATIONAL'
        for name, (trans_type, event_ms, entries) in obj.PDO_MAPS.items():
            pdo = (node.rpdo if name.startswith('r') else node.tpdo)[int(name[-1])]
            pdo.clear()
            for index, subindex, _ in entries:
                pdo.add_variable(index, subindex)
            pdo.trans_type = trans_type
            pdo.event_timer = event_ms or None
            pdo.cob_id = pdo.predefined_cob_id
            pdo.enabled = True
            pdo.save()
        try:
            node.sdo[obj.MODES_OF_OPERATION].raw = obj.CST_MODE
        except canopen.SdoAbortedError as exc:
            raise DriveBridgeError(f'CANopen node {node.id}: refused modes of operation 0x6060 := {obj.CST_MODE} '
                                   f'(cyclic synchronous torque): {exc}') from None
        node.rpdo[2][obj.MODES_OF_OPERATION].raw = obj.CST_MODE   # sent with every controlword
        node.sdo[obj.TARGET_TORQUE].raw = 0          # no torque of an earlier run waits for the enable
        node.rpdo[1][0].raw = 0
        deadline = time.monotonic() + MODE_SWITCH_S  # a drive switches modes in its own time
        while (mode := node.sdo[obj.MODES_DISPLAY].raw) != obj.CST_MODE and time.monotonic() < deadline:
            time.sleep(0.01)
        if mode != obj.CST_MODE:
            raise DriveBridgeError(f'CANopen node {node.id}: modes of operation display 0x6061 = {mode} after '
                                   f'0x6060 := {obj.CST_MODE} (cyclic synchronous torque): the drive refused the mode')
        scaling = obj.DriveScaling(node.sdo[obj.RATED_TORQUE].raw / 1e3, node.sdo[obj.FORCE_CONSTANT].raw / 1e3,
                                   node.sdo[obj.ENCODER_NM].raw / 1e9)
        for what, value in (('rated force 0x6076', scaling.rated_force_N),
                            ('force constant 0x2000', scaling.force_constant_NpA),
                            ('encoder increment 0x2001', scaling.increment_m)):
            if not value > 0:
                raise DriveBridgeError(f'CANopen node {node.id}: {what} is {value:g}: the drive is not commissioned')
        self.scaling.append(scaling)
        self.peak_current_A.append(scaling.current_A(node.sdo[obj.MAX_TORQUE].raw))   # the drive's own limit
        node.sdo[0x1006].raw = int(round(self.sample_time_s * 1e6))
        node.sdo[obj.HEARTBEAT_TIME].raw = self.heartbeat_ms
        # before BaseNode402's own callback, which cannot decode a frame of another length
        node.tpdo[1].add_callback(lambda pdo, i=i: self._on_tpdo1(i, pdo))
        node.setup_402_state_machine(read_pdos=False)
        node.emcy.add_callback(lambda entry, i=i: self._on_emcy(i, entry))
        node.nmt.add_heartbeat_callback(lambda state, i=i: self._on_heartbeat(i))

    def _enable(self, i: int, node: BaseNode402) -> None:
        """Shutdown, switch on, enable operation: python-canopen's state machine."""
        try:
            # From FAULT python-canopen's path is fault reset (a rising edge of bit 7) first:
            # no reset_from_fault, whose wait takes its whole 0.4 s time-out.
            node.state = 'OPERATION ENABLED'
        except (RuntimeError, ValueError, SdoError) as exc:
            raise DriveBridgeError(f'CANopen node {node.id}: not enabled ({exc}; statusword '
                                   f'0x{node.statusword:04X}, state {node.state})') from None
        self._heartbeat_at[i] = time.monotonic()

    def _read_sample_zero(self) -> None:
        for i, node in enumerate(self.nodes):
            self._counts[i] = node.sdo[obj.POSITION_ACTUAL].raw
            self._torque[i] = node.sdo[obj.TORQUE_ACTUAL].raw

    # -- what the drives send -------------------------------------------------------------------

    def _on_tpdo1(self, i: int, pdo: Any) -> None:
        if len(pdo.data) != _TPDO1.size:            # not the mapping the bridge wrote: refused, counted
            self.malformed_frames += 1
            return
        self._counts[i], self._torque[i] = _TPDO1.unpack_from(pdo.data)
        self._answered[i] = True

    def _on_emcy(self, i: int, entry: Any) -> None:
        if entry.code:
            self._emcy.append((i, int(entry.code)))

    def _on_heartbeat(self, i: int) -> None:
        self._heartbeat_at[i] = time.monotonic()

    # -- Drives ---------------------------------------------------------------------------------

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The current sample's encoder positions (m), velocities (m/s) and held thrust (N)."""
        y = self._counts * self._increment_m                      # DriveScaling.position_m
        self.velocity_mps = (np.zeros(self.n_axes) if self._last_y is None
                             else (y - self._last_y) / self.sample_time_s)
        self._last_y = y
        thrust = self.force_constant * self.applied_iq_A
        return y, self.velocity_mps.copy(), thrust

    def apply(self, iq_ref_A: np.ndarray) -> None:
        """Write the target torques, send SYNC, wait for every drive's TPDO1 (at most the
        answer time); a faulted drive is sent zero torque (it is quick-stopping itself)."""
        for i, node in enumerate(self.nodes):
            iq = 0.0 if self.faulted[i] else float(iq_ref_A[i])
            node.rpdo[1][0].raw = self.scaling[i].permille(iq)
            node.rpdo[1].transmit()
        self._answered[:] = False
        self.network.sync.transmit()
        self.syncs += 1
        for peer in self.peers:                 # simulated drives: they take their frames and answer
            while self._deliver(peer, 0.0):
                pass
        deadline = time.monotonic() + self.answer_timeout_s
        while not (self._answered | self._silent).all():      # a silent drive tripped: not waited for
            left = deadline - time.monotonic()
            if left <= 0 or not self._deliver(self.network, left):
                break
        while self._deliver(self.network, 0.0):    # the rest the bus holds: EMCY, heartbeats, statuswords
            pass
        answered = self._answered.copy()
        self.applied_iq_A = self._torque * self._rated_N / 1000.0 / self.force_constant   # DriveScaling.current_A
        self.sample += 1
        self._watch(answered)

    def _watch(self, answered: np.ndarray) -> None:
        """This sample's trips: EMCYs received, drives that did not answer, a statusword in
        FAULT, a heartbeat older than three periods."""
        for i, code in self._take_emcy():
            self._trip(i, 'drive_fault', f'EMCY 0x{code:04X} from node {self.node_ids[i]}', emcy=code)
        now = time.monotonic()
        for i, node in enumerate(self.nodes):
            if self.faulted[i]:
                continue
            if not answered[i]:
                self._silent[i] = True
                self._trip(i, 'no_answer', f'node {node.id}: no TPDO1 within {self.answer_timeout_s * 1e3:.0f} ms '
                           'of the SYNC')
            elif node.state == 'FAULT':
                self._trip(i, 'drive_fault', f'node {node.id}: statusword 0x{node.statusword:04X} (FAULT)')
            elif node.state != 'OPERATION ENABLED':      # STO, undervoltage, its own quick stop, ...
                self._trip(i, 'drive_disabled', f'node {node.id}: statusword 0x{node.statusword:04X} '
                           f'({node.state}) while the bridge had it enabled')
            elif self.heartbeat_ms and now - self._heartbeat_at[i] > 3 * self.heartbeat_ms / 1e3:
                self._silent[i] = True
                self._trip(i, 'heartbeat_lost', f'node {node.id}: no heartbeat for '
                           f'{(now - self._heartbeat_at[i]) * 1e3:.0f} ms')

    def _take_emcy(self) -> list[tuple[int, int]]:
        taken, self._emcy = self._emcy, []
        return taken

    def _trip(self, i: int, code: str, message: str, emcy: int | None = None) -> None:
        if not self.faulted[i]:
            self.fault(self._mask(i))
        trip: dict[str, Any] = {'axis': i, 'code': code, 'sample': self.sample, 'message': message}
        if emcy is not None:
            trip['detail'] = {'emcy_code': f'0x{emcy:04X}'}
        self.trips.append(trip)

    def _mask(self, i: int) -> np.ndarray:
        mask = np.zeros(self.n_axes, dtype=bool)
        mask[i] = True
        return mask

    def fault(self, mask: np.ndarray) -> np.ndarray:
        """Quick stop on the drives in ``mask`` (controlword 0x0002); return the newly faulted."""
        new = np.asarray(mask, dtype=bool) & ~self.faulted
        for i in np.flatnonzero(new):
            self.nodes[i].controlword = State402.CW_QUICK_STOP
        self.faulted |= new
        return new

    def reset_faults(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Fault reset where a drive is in FAULT, then enable operation; return those cleared."""
        m = np.ones(self.n_axes, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        cleared = m & self.faulted
        with self.receiving():
            for i in np.flatnonzero(cleared):
                self._enable(i, self.nodes[i])
        self.faulted &= ~cleared
        self._silent &= ~cleared
        return cleared

    def bring_to_rest(self, max_s: float = 5.0) -> dict[str, Any]:
        """Quick-stop every drive and keep the SYNC going until every mover is at rest (its
        position unchanged over a sample), at most ``max_s``."""
        self.fault(np.ones(self.n_axes, dtype=bool))
        start = self._last_y.copy() if self._last_y is not None else np.zeros(self.n_axes)
        before = float(np.abs(self.velocity_mps).max())
        steps, limit = 0, int(round(max_s / self.sample_time_s))
        while steps < limit:
            self.apply(np.zeros(self.n_axes))
            self.measure()
            steps += 1
            if not np.abs(self.velocity_mps).any():
                break
        y = self._last_y if self._last_y is not None else start
        return {'samples': steps, 'time_to_rest_s': steps * self.sample_time_s,
                'max_stop_distance_m': float(np.abs(y - start).max()), 'max_speed_before_mps': before,
                'max_speed_after_mps': float(np.abs(self.velocity_mps).max()),
                'all_at_rest': not bool(np.abs(self.velocity_mps).any())}

    def disable(self) -> None:
        """Zero target torque, disable voltage and NMT pre-operational on every drive (the end
        of a run, a failed configure): each drive in turn, whatever the others answer."""
        for node in self.nodes:
            try:
                if 0x6071 in node.rpdo_pointers:
                    node.rpdo[1][0].raw = 0
                    node.rpdo[1].transmit()
                node.controlword = State402.CW_DISABLE_VOLTAGE
                node.nmt.state = 'PRE-OPERATIONAL'
            except (SdoError, can.CanError, RuntimeError) as exc:
                logger.error('node %d: not disabled: %s', node.id, exc)
