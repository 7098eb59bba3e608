"""Simulated CiA 402 drives: this project's plant behind a CANopen object dictionary.

:class:`SimulatedCanopenCabinet` puts one python-canopen ``LocalNode`` per axis (the EDS of
:mod:`pmlsm_sim.canopen.objects`) in front of :class:`pmlsm_sim.drives.SimulatedDrives`
(current loop, mover, loads, encoder, the drives' own limits and trips), on any python-can
bus: the virtual bus in the bridge's process for tests and demos.

Each drive behaves as a drive's firmware does:

* its power state machine (CiA 402): NOT READY TO SWITCH ON -> SWITCH ON DISABLED at boot;
  shutdown, switch on, enable operation, disable voltage, quick stop and fault reset by the
  controlword (0x6040), its state in the statusword (0x6041, sent on change by TPDO2);
* it applies torque only in OPERATION ENABLED and in cyclic synchronous torque mode (0x6060
  = 10): enabling operation in another mode is refused (the state stays SWITCHED ON and an
  EMCY 0x6320 says why); in every other state it applies no current;
* quick stop (from OPERATION ENABLED): the plant's quick-stop ramp (QUICK STOP ACTIVE until
  enable operation or disable voltage);
* a trip of the plant (overcurrent, overspeed, position limit, a state no longer finite):
  FAULT, the error code in 0x603F and an EMCY with it, until fault reset.

The motion clock is the bus's SYNC: on each SYNC the cabinet applies every drive's target
torque (0x6071, received by RPDO1 before the SYNC) over one sample, measures the next
sample and sends each drive's TPDO1 (position actual 0x6064 in increments, torque actual
0x6077 in per mille of rated force). Before the first SYNC the position of sample 0 is
readable by SDO. The cabinet's motors configure the drives' objects (rated force, force
constant, encoder increment, software position limits).
"""
from __future__ import annotations

import struct
import threading
from collections.abc import Sequence
from typing import Any

import canopen
import numpy as np
from canopen.sdo import SdoAbortedError
from canopen.profiles.p402 import State402

from pmlsm_sim.canopen import objects as obj
from pmlsm_sim.drives import SimulatedDrives

__all__ = ['SimulatedCanopenCabinet', 'statusword_of']

_SW_BITS = {state: bits for state, (_, bits) in State402.SW_MASK.items()}
REMOTE = 0x0200                 # statusword bit 9: the drive follows the controlword


def statusword_of(state: str) -> int:
    """The statusword a drive in ``state`` sends (CiA 402's bits for it, remote set)."""
    return _SW_BITS[state] | REMOTE


def _command(controlword: int) -> str:
    """The device command a controlword gives (CiA 402, table of device control commands)."""
    if controlword & 0x0080:
        return 'fault reset'            # acted on at its rising edge (the caller keeps the last word)
    if controlword & 0x0002 == 0:
        return 'disable voltage'
    if controlword & 0x0004 == 0:
        return 'quick stop'
    if controlword & 0x0001 == 0:
        return 'shutdown'
    return 'enable operation' if controlword & 0x0008 else 'switch on'


#: (state, command) -> next state, for the transitions a drive makes on a controlword.
_NEXT = {
    ('SWITCH ON DISABLED', 'shutdown'): 'READY TO SWITCH ON',
    ('READY TO SWITCH ON', 'switch on'): 'SWITCHED ON',
    ('READY TO SWITCH ON', 'enable operation'): 'OPERATION ENABLED',  # 3 and 4 at once
    ('SWITCHED ON', 'enable operation'): 'OPERATION ENABLED',
    ('OPERATION ENABLED', 'switch on'): 'SWITCHED ON',
    ('OPERATION ENABLED', 'shutdown'): 'READY TO SWITCH ON',
    ('SWITCHED ON', 'shutdown'): 'READY TO SWITCH ON',
    ('OPERATION ENABLED', 'quick stop'): 'QUICK STOP ACTIVE',
    ('READY TO SWITCH ON', 'quick stop'): 'SWITCH ON DISABLED',
    ('SWITCHED ON', 'quick stop'): 'SWITCH ON DISABLED',
    ('QUICK STOP ACTIVE', 'enable operation'): 'OPERATION ENABLED',
    **{(s, 'disable voltage'): 'SWITCH ON DISABLED'
       for s in ('READY TO SWITCH ON', 'SWITCHED ON', 'OPERATION ENABLED', 'QUICK STOP ACTIVE')},
}


class SimulatedCanopenCabinet:
    """N simulated CiA 402 drives on ``network`` (a connected ``canopen.Network``), node ids
    ``node_ids`` in axis order, in front of ``drives``; ``rated_force_N`` per axis is each
    motor's rated force (0x6076; the torque objects' per mille are of it); ``supported_modes``
    per axis the drive's 0x6502 (default: cyclic synchronous torque; a write of a mode it does
    not support is refused with an SDO abort, as a drive of another kind would)."""

    def __init__(self, drives: SimulatedDrives, node_ids: Sequence[int], rated_force_N: Sequence[float],
                 network: canopen.Network, supported_modes: Sequence[int] | None = None) -> None:
        self.drives = drives
        self.network = network
        self.node_ids = list(node_ids)
        n = len(self.node_ids)
        self.scaling = [obj.DriveScaling(float(rated_force_N[i]), float(drives.force_constant[i]),
                                         drives.encoder.resolution_m) for i in range(n)]
        self.states = ['NOT READY TO SWITCH ON'] * n
        self.supported = list(supported_modes or [1 << (obj.CST_MODE - 1)] * n)
        self.mode = [0] * n
        self.target = [0] * n                      # target torque from the last RPDO1, per mille
        self.last_controlword = [0] * n
        self.emcy_sent: list[tuple[int, int]] = []      # (axis, code)
        self.syncs = 0
        self._lock = threading.Lock()
        self.nodes = []
        self._reported_trips = 0
        self._layouts: dict[tuple[int, int], list[tuple[int, int]]] = {}   # (axis, TPDO) -> mapped objects
        for i, node_id in enumerate(self.node_ids):
            node = canopen.LocalNode(node_id, str(obj.EDS_PATH))
            network.add_node(node)
            self._commission(i, node)
            node.add_write_callback(lambda index, subindex, od, data, i=i: self._on_write(i, index, data))
            for rpdo in node.rpdo.values():
                rpdo.add_callback(lambda pdo, i=i: self._on_rpdo(i, pdo))
            self.nodes.append(node)
        y, _, _ = drives.measure()                       # sample 0, readable by SDO before the first SYNC
        self._publish_measurement(y, send=False)
        for i, node in enumerate(self.nodes):
            self._set_state(i, 'SWITCH ON DISABLED', send=False)
            node.nmt.state = 'PRE-OPERATIONAL'
        network.subscribe(0x80, self._on_sync)
        network.subscribe(0, self._on_nmt)

    def _commission(self, i: int, node: canopen.LocalNode) -> None:
        """The drive's commissioning data, from the cabinet's motor and limits."""
        s, lim = self.scaling[i], self.drives.limits
        node.sdo[obj.RATED_TORQUE].raw = int(round(s.rated_force_N * 1e3))
        node.sdo[obj.FORCE_CONSTANT].raw = int(round(s.force_constant_NpA * 1e3))
        node.sdo[obj.ENCODER_NM].raw = int(round(s.increment_m * 1e9))
        node.sdo[0x607D][1].raw = int(np.floor(lim.position_min_m / s.increment_m))
        node.sdo[0x607D][2].raw = int(np.ceil(lim.position_max_m / s.increment_m))
        peak = self.drives.plant.peak_current[i] * s.force_constant_NpA
        node.sdo[obj.MAX_TORQUE].raw = int(min(65535, round(peak / s.rated_force_N * 1e3)))
        node.data_store.setdefault(obj.SUPPORTED_MODES, {})[0] = struct.pack('<I', self.supported[i])

    # -- the drive's reactions ----------------------------------------------------------------

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        """NMT start: take the PDO configuration the master wrote by SDO."""
        if len(data) >= 2 and data[0] == 0x01:
            for node_id, node in zip(self.node_ids, self.nodes):
                if data[1] in (0, node_id):
                    node.rpdo.read()
                    node.tpdo.read()
                    i = self.nodes.index(node)
                    for number, tpdo in node.tpdo.map.items():
                        if tpdo.enabled:
                            for var in tpdo:           # every mapped object has a value to send
                                node.data_store.setdefault(var.index, {}).setdefault(
                                    var.subindex, node.get_data(var.index, var.subindex))
                            self._layouts[(i, number)] = [(var.index, var.subindex) for var in tpdo]
                    for tpdo in node.tpdo.values():        # an event timer: sent at least that often
                        if tpdo.enabled and tpdo.trans_type >= 254 and tpdo.event_timer:
                            tpdo.start(tpdo.event_timer / 1e3)
                    self._send_status(self.nodes.index(node))    # an event PDO goes out on entering OPERATIONAL

    def _on_rpdo(self, i: int, pdo: Any) -> None:
        """An RPDO of drive ``i``: each object it maps is written, as by SDO."""
        for var in pdo:
            try:
                self.nodes[i].set_data(var.index, var.subindex, var.get_data())
            except SdoAbortedError:
                pass                    # a value the drive refuses (a mode it does not have) is not taken

    def _on_write(self, i: int, index: int, data: bytes) -> None:
        if index == obj.TARGET_TORQUE:
            self.target[i] = struct.unpack_from('<h', data)[0]
        elif index == obj.CONTROLWORD:
            self._on_controlword(i, struct.unpack_from('<H', data)[0])
        elif index == obj.MODES_OF_OPERATION:
            mode = struct.unpack_from('<b', data)[0]
            if mode and not (0 < mode <= 32 and self.supported[i] >> (mode - 1) & 1):
                raise SdoAbortedError(0x06090030)        # value range of the parameter exceeded
            self.mode[i] = mode
            self.nodes[i].data_store.setdefault(obj.MODES_DISPLAY, {})[0] = struct.pack('<b', self.mode[i])
            self._send_status(i)

    def _on_controlword(self, i: int, controlword: int) -> None:
        with self._lock:
            state, command = self.states[i], _command(controlword)
            rising = bool(controlword & 0x0080) and not self.last_controlword[i] & 0x0080
            self.last_controlword[i] = controlword
            if state == 'FAULT':
                if command == 'fault reset' and rising:
                    self.drives.reset_faults(self._mask(i))
                    self.nodes[i].data_store.setdefault(obj.ERROR_CODE, {})[0] = struct.pack('<H', 0)
                    self._set_state(i, 'SWITCH ON DISABLED')
                return
            new = _NEXT.get((state, command))
            if new is None:
                return
            if new == 'OPERATION ENABLED' and self.mode[i] != obj.CST_MODE:
                self._emcy(i, obj.EMCY_CODES['mode'])   # torque only in cyclic synchronous torque mode
                return
            if new == 'QUICK STOP ACTIVE':
                self.drives.fault(self._mask(i))         # the drive's own quick-stop ramp
            elif state == 'QUICK STOP ACTIVE':
                self.drives.reset_faults(self._mask(i))
            self._set_state(i, new)

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        """One sample of every drive: apply the target torques, measure, send TPDO1."""
        with self._lock:
            self.syncs += 1
            n = len(self.nodes)
            iq = np.zeros(n)
            for i in range(n):
                if self.states[i] == 'OPERATION ENABLED' and self.mode[i] == obj.CST_MODE:
                    iq[i] = self.scaling[i].current_A(self.target[i])
            if self.drives.sample >= self.drives.n_samples:
                return                                   # past the run the plant was built for
            self.drives.apply(iq)
            for trip in self.drives.trips[self._reported_trips:]:
                i = trip['axis']
                self._set_state(i, 'FAULT')
                code = obj.EMCY_CODES.get(trip['code'], 0x1000)
                self.nodes[i].data_store.setdefault(obj.ERROR_CODE, {})[0] = struct.pack('<H', code)
                self._emcy(i, code)
            self._reported_trips = len(self.drives.trips)
            y, _, _ = self.drives.measure()
            self._publish_measurement(y, send=True)

    # -- what the drives send ---------------------------------------------------------------

    def _mask(self, i: int) -> np.ndarray:
        mask = np.zeros(len(self.nodes), dtype=bool)
        mask[i] = True
        return mask

    def _publish_measurement(self, y: np.ndarray, send: bool) -> None:
        applied = self.drives.applied_iq_A
        for i, node in enumerate(self.nodes):
            s = self.scaling[i]
            counts = int(round(y[i] / s.increment_m))
            torque = s.permille(float(applied[i]))
            node.data_store.setdefault(obj.POSITION_ACTUAL, {})[0] = struct.pack('<i', counts)
            node.data_store.setdefault(obj.TORQUE_ACTUAL, {})[0] = struct.pack('<h', torque)
            if send:
                self._send_tpdo(i, 1)

    def _set_state(self, i: int, state: str, send: bool = True) -> None:
        self.states[i] = state
        self.nodes[i].data_store.setdefault(obj.STATUSWORD, {})[0] = struct.pack('<H', statusword_of(state))
        if send:
            self._send_status(i)

    def _send_status(self, i: int) -> None:
        self._send_tpdo(i, 2)

    def _send_tpdo(self, i: int, number: int) -> None:
        """Send TPDO ``number`` of drive ``i`` as the master mapped it (in OPERATIONAL only):
        the mapped objects' bytes in order (whole-byte objects, as every mapping here is)."""
        node = self.nodes[i]
        tpdo = node.tpdo[number]
        layout = self._layouts.get((i, number))
        if layout is None or node.nmt.state != 'OPERATIONAL':
            return
        store = node.data_store
        data = b''.join([store[index][sub] for index, sub in layout])
        tpdo.data[:] = data                    # the event timer's task sends the newest
        tpdo.update()
        self.network.send_message(tpdo.cob_id, data)

    def _emcy(self, i: int, code: int) -> None:
        self.emcy_sent.append((i, code))
        self.nodes[i].emcy.send(code, register=0x01)

    def figures(self) -> dict[str, Any]:
        return {'syncs': self.syncs, 'states': list(self.states), 'emcy': [(self.node_ids[i], f'0x{c:04X}')
                                                                            for i, c in self.emcy_sent]}
