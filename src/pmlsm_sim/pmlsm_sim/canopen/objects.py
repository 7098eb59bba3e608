"""The CiA 402 drive's object dictionary, declared once, and the bridge's scaling.

:data:`OBJECTS` declares every object the bridge and the simulated drives use (CiA 301
communication objects, CiA 402 drive objects, two manufacturer objects); :func:`dictionary`
builds python-canopen's ``ObjectDictionary`` from it, and the EDS file shipped beside this
module (``pmlsm_linear_drive.eds``) is that dictionary exported (``python -m
pmlsm_sim.canopen.objects`` writes it again; a test checks the shipped file against it).

The process data, mapped by the bridge by SDO at configure (:data:`PDO_MAPS`):

* RPDO1, synchronous (applied at the next SYNC): target torque 0x6071;
* RPDO2, asynchronous (acted on at once): controlword 0x6040, modes of operation 0x6060;
* TPDO1, synchronous (sent after each SYNC): position actual 0x6064, torque actual 0x6077;
* TPDO2, on change and every 10 ms (event timer): statusword 0x6041, modes of operation
  display 0x6061.

The statusword travels on change and every 10 ms, so the power state machine's handshake at
configure needs no SYNC (python-canopen's ``BaseNode402`` waits for the next TPDO2, which it
takes for periodic once two have come, at most 10 ms) and the drives' motion clock ticks
only when the bridge sends SYNC.

Units: target and actual torque in per mille of the motor's rated torque 0x6076, which for
a linear motor is its rated force in mN; position in encoder increments, each
0x2001 nm long. Pure python-canopen (no ROS).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable, ObjectDictionary, datatypes

__all__ = ['EDS_PATH', 'EMCY_CODES', 'OBJECTS', 'PDO_MAPS', 'CST_MODE', 'DriveScaling', 'ObjectSpec',
           'dictionary']

EDS_PATH = Path(__file__).with_name('pmlsm_linear_drive.eds')

CONTROLWORD, STATUSWORD = 0x6040, 0x6041
MODES_OF_OPERATION, MODES_DISPLAY = 0x6060, 0x6061
POSITION_ACTUAL, TARGET_TORQUE, MAX_TORQUE = 0x6064, 0x6071, 0x6072
RATED_TORQUE, TORQUE_ACTUAL, ERROR_CODE = 0x6076, 0x6077, 0x603F
SUPPORTED_MODES, DEVICE_TYPE, HEARTBEAT_TIME = 0x6502, 0x1000, 0x1017
FORCE_CONSTANT, ENCODER_NM = 0x2000, 0x2001
CST_MODE = 10                  # 0x6060: cyclic synchronous torque
DEVICE_TYPE_402 = 0x00020192          # CiA 402, servo drive
PER_MILLE_MAX = 32767                 # INTEGER16 of 0x6071

#: EMCY error codes (CiA 402 / CiA 301) of the drive's own trips, by the trip's code.
EMCY_CODES = {'overcurrent': 0x2310, 'not_finite': 0x5000, 'overspeed': 0x8400, 'position_limit': 0x8612,
              'mode': 0x6320}


@dataclass(frozen=True)
class ObjectSpec:
    """One object: ``subs`` empty for a variable, else (subindex, name, type, access, default)."""

    index: int
    name: str
    data_type: int = 0
    access: str = 'rw'
    default: int | str = 0            # a str is written as it is ('$NODEID+0x200': relative to the node id)
    pdo: bool = False
    subs: tuple[tuple[int, str, int, str, int | str], ...] = ()
    array: bool = False


U8, U16, U32, I8, I16, I32 = (datatypes.UNSIGNED8, datatypes.UNSIGNED16, datatypes.UNSIGNED32, datatypes.INTEGER8,
                              datatypes.INTEGER16, datatypes.INTEGER32)


def _pdo_comm(index: int, name: str, cob: int) -> ObjectSpec:
    return ObjectSpec(index, name, subs=((0, 'Highest sub-index supported', U8, 'ro', 5),
                                         (1, 'COB-ID', U32, 'rw', f'$NODEID+0x{cob:X}'),
                                         (2, 'Transmission type', U8, 'rw', 255),
                                         (3, 'Inhibit time', U16, 'rw', 0), (5, 'Event timer', U16, 'rw', 0)))


def _pdo_map(index: int, name: str) -> ObjectSpec:
    return ObjectSpec(index, name, subs=((0, 'Number of mapped objects', U8, 'rw', 0),
                                         *((i, f'Mapped object {i}', U32, 'rw', 0) for i in range(1, 9))))


#: Every object of the drive (``$NODEID`` COB-IDs are given as 0x...+node id at build).
OBJECTS: tuple[ObjectSpec, ...] = (
    ObjectSpec(DEVICE_TYPE, 'Device type', U32, 'ro', DEVICE_TYPE_402),
    ObjectSpec(0x1001, 'Error register', U8, 'ro', 0),
    ObjectSpec(0x1005, 'COB-ID SYNC', U32, 'rw', 0x80),
    ObjectSpec(0x1006, 'Communication cycle period', U32, 'rw', 1000),     # us
    ObjectSpec(0x1014, 'COB-ID EMCY', U32, 'ro', '$NODEID+0x80'),
    ObjectSpec(HEARTBEAT_TIME, 'Producer heartbeat time', U16, 'rw', 0),   # ms
    ObjectSpec(0x1018, 'Identity object', subs=((0, 'Highest sub-index supported', U8, 'ro', 4),
                                                (1, 'Vendor-ID', U32, 'ro', 0), (2, 'Product code', U32, 'ro', 402),
                                                (3, 'Revision number', U32, 'ro', 1),
                                                (4, 'Serial number', U32, 'ro', 0))),
    _pdo_comm(0x1400, 'RPDO1 communication parameter', 0x200),
    _pdo_comm(0x1401, 'RPDO2 communication parameter', 0x300),
    _pdo_map(0x1600, 'RPDO1 mapping parameter'),
    _pdo_map(0x1601, 'RPDO2 mapping parameter'),
    _pdo_comm(0x1800, 'TPDO1 communication parameter', 0x180),
    _pdo_comm(0x1801, 'TPDO2 communication parameter', 0x280),
    _pdo_map(0x1A00, 'TPDO1 mapping parameter'),
    _pdo_map(0x1A01, 'TPDO2 mapping parameter'),
    ObjectSpec(FORCE_CONSTANT, 'Force constant', U32, 'rw', 48000),        # mN/A (k_t)
    ObjectSpec(ENCODER_NM, 'Linear encoder resolution', U32, 'rw', 1000),  # nm per increment
    ObjectSpec(ERROR_CODE, 'Error code', U16, 'ro', 0, pdo=True),
    ObjectSpec(CONTROLWORD, 'Controlword', U16, 'rw', 0, pdo=True),
    ObjectSpec(STATUSWORD, 'Statusword', U16, 'ro', 0, pdo=True),
    ObjectSpec(0x605A, 'Quick stop option code', I16, 'rw', 2),
    ObjectSpec(MODES_OF_OPERATION, 'Modes of operation', I8, 'rw', 0, pdo=True),
    ObjectSpec(MODES_DISPLAY, 'Modes of operation display', I8, 'ro', 0, pdo=True),
    ObjectSpec(POSITION_ACTUAL, 'Position actual value', I32, 'ro', 0, pdo=True),
    ObjectSpec(TARGET_TORQUE, 'Target torque', I16, 'rw', 0, pdo=True),
    ObjectSpec(MAX_TORQUE, 'Max torque', U16, 'rw', 3000, pdo=True),        # per mille of rated
    ObjectSpec(RATED_TORQUE, 'Motor rated torque', U32, 'rw', 192000),     # mN (linear: rated force)
    ObjectSpec(TORQUE_ACTUAL, 'Torque actual value', I16, 'ro', 0, pdo=True),
    ObjectSpec(0x607D, 'Software position limit', I32, array=True,
               subs=((0, 'Highest sub-index supported', U8, 'ro', 2), (1, 'Min position limit', I32, 'rw', -600000),
                     (2, 'Max position limit', I32, 'rw', 600000))),     # increments
    ObjectSpec(SUPPORTED_MODES, 'Supported drive modes', U32, 'ro', 1 << (CST_MODE - 1)),
)

#: The bridge's process data: PDO -> (transmission type, event timer in ms (0: none), mapped
#: (index, subindex, bits)). TPDO2 goes out on each change and at least every event timer, so
#: a statusword read never waits longer (python-canopen's BaseNode402 waits for the next one).
PDO_MAPS: dict[str, tuple[int, int, tuple[tuple[int, int, int], ...]]] = {
    'rpdo1': (1, 0, ((TARGET_TORQUE, 0, 16),)),
    'rpdo2': (255, 0, ((CONTROLWORD, 0, 16), (MODES_OF_OPERATION, 0, 8))),
    'tpdo1': (1, 0, ((POSITION_ACTUAL, 0, 32), (TORQUE_ACTUAL, 0, 16))),
    'tpdo2': (255, 10, ((STATUSWORD, 0, 16), (MODES_DISPLAY, 0, 8))),
}


def _variable(name: str, index: int, sub: int, data_type: int, access: str, default: int | str,
              pdo: bool) -> ODVariable:
    var = ODVariable(name, index, sub)
    var.data_type, var.access_type, var.pdo_mappable = data_type, access, pdo
    # written as given (python-canopen's own export writes a negative value as '0x-...')
    var.default_raw = default if isinstance(default, str) else str(default)
    var.default = int(default.split('+')[-1], 0) if isinstance(default, str) else default
    var.relative = isinstance(default, str)
    return var


def dictionary() -> ObjectDictionary:
    """The drive's object dictionary (node id 0: COB-IDs are the bases)."""
    od = ObjectDictionary()
    od.device_information.product_name = 'pmlsm linear drive (simulated CiA 402)'
    od.device_information.vendor_name = 'pmlsm'
    od.device_information.allowed_baudrates.add(1_000_000)
    for spec in OBJECTS:
        if not spec.subs:
            od.add_object(_variable(spec.name, spec.index, 0, spec.data_type, spec.access, spec.default, spec.pdo))
            continue
        group = (ODArray if spec.array else ODRecord)(spec.name, spec.index)
        for sub, name, data_type, access, default in spec.subs:
            group.add_member(_variable(name, spec.index, sub, data_type, access, default, False))
        od.add_object(group)
    return od


@dataclass(frozen=True)
class DriveScaling:
    """How one drive's objects read in SI units: rated force (0x6076, N), force constant
    (0x2000, N/A) and encoder increment (0x2001, m)."""

    rated_force_N: float
    force_constant_NpA: float
    increment_m: float

    def permille(self, iq_A: float) -> int:
        """Target torque 0x6071 for a current command: k_t i_q in per mille of rated force,
        rounded to the nearest, within INTEGER16."""
        value = self.force_constant_NpA * iq_A / self.rated_force_N * 1000.0
        return int(max(-PER_MILLE_MAX, min(PER_MILLE_MAX, round(value)))) if math.isfinite(value) else 0

    def current_A(self, permille: int) -> float:
        """The current a torque value (per mille of rated force) stands for, A."""
        return permille * self.rated_force_N / 1000.0 / self.force_constant_NpA

    def position_m(self, counts: int) -> float:
        return counts * self.increment_m


def write_eds(path: Path = EDS_PATH) -> None:
    """Write the EDS file of :func:`dictionary` (the file shipped with the package)."""
    canopen.export_od(dictionary(), str(path), 'eds')


if __name__ == '__main__':
    write_eds()
