"""The drive bridge's own parameters, declared once (pure, no rclpy).

Beside these the bridge takes what every drive side takes (the graph's parameters, the
supervision, the quick stop; :mod:`pmlsm_sim.drive_side.node`) and, with the simulated
drives, the cabinet the sim node takes (:mod:`pmlsm_sim.cabinet`).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from pmlsm_msgs_py.core.spec import check_fields, param, specs
from pmlsm_sim.errors import SimConfigError

__all__ = ['DRIVE_KINDS', 'BridgeParams', 'check_node_ids', 'checked_drives']

DRIVE_KINDS = ('canopen-sim', 'canopen')


@dataclass(frozen=True)
class BridgeParams:
    """Which drives, on which bus (see :mod:`pmlsm_sim.canopen.bridge_node`)."""

    drives: str = param('canopen-sim', choices=DRIVE_KINDS, description="'canopen-sim': simulated CiA 402 drives "
                        "of the cabinet on python-can's virtual bus in this process; 'canopen': drives on the bus "
                        'can_interface / can_channel')
    can_interface: str = param('virtual', description="python-can's interface (virtual, socketcan, pcan, kvaser, "
                               '...); the simulated drives are always on the virtual bus')
    can_channel: str = param('', description="python-can's channel (can0, PCAN_USBBUS1, ...); empty: a virtual "
                             'channel of this run alone')
    bitrate: int = param(1_000_000, 'bit/s', 10_000, 1_000_000, 'the bus bit rate (where the interface sets it)')
    answer_timeout_s: float = param(0.05, 's', 1e-4, 1.0, "the longest a sample waits for every drive's TPDO1 "
                                    'after its SYNC; a drive that has not answered by then trips no_answer')
    heartbeat_ms: int = param(100, 'ms', 0, 10_000, "each drive's producer heartbeat (0x1017); a drive silent for "
                              'three periods trips heartbeat_lost (0: not watched)')
    sim_rated_force_share: float = param(1 / 3, '', 0.01, 1.0, "simulated drives: each motor's rated force "
                                         '(0x6076, what the torque objects are per mille of) as a share of its peak '
                                         'force')

    def __post_init__(self) -> None:
        check_fields(self, '', SimConfigError)


def checked_drives(drives: Mapping[str, object], n_axes: int, error: type[Exception]) -> dict[str, object]:
    """The bridge's parameters a launcher gives the drive side (``drives``, ``can_*``,
    ``node_ids``), checked against their declarations; ``error`` (naming the field) if not."""
    out = dict(drives)
    try:
        given = {k: v for k, v in out.items() if k in specs(BridgeParams)}
        BridgeParams(**given)                   # type: ignore[arg-type]
        unknown = sorted(set(out) - set(given) - {'node_ids'})
        if unknown:
            raise SimConfigError(f'{", ".join(unknown)}: not a parameter of the drive bridge')
        if 'node_ids' in out:
            check_node_ids(out['node_ids'], n_axes)     # type: ignore[arg-type]
    except (SimConfigError, TypeError) as exc:
        raise error(f'the drive bridge: {exc}') from None
    return out


def check_node_ids(node_ids: Sequence[int], n_axes: int) -> list[int]:
    """One CANopen node id per axis, each in [1, 127], all different; raise naming the parameter."""
    ids = [int(i) for i in node_ids]
    if len(ids) != n_axes or len(set(ids)) != len(ids) or not all(1 <= i <= 127 for i in ids):
        raise SimConfigError(f'node_ids = {list(node_ids)!r}: need {n_axes} different CANopen node ids in '
                             '[1, 127], one per axis in the axes order')
    return ids
