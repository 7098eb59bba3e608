"""What a set of drives offers the drive side of the graph (:class:`Drives`).

:class:`~pmlsm_sim.drive_side.node.DriveSideNode` runs the graph's drive interface (state
out, current commands in, watchdog, quick stop, faults, reset, lockstep and real time) over
any drives that offer this: the simulated cabinet (:class:`pmlsm_sim.drives.SimulatedDrives`,
the sim node) or drives on a field bus. Arrays are per axis, in the node's axis order.
"""
from __future__ import annotations

from typing import Any, Protocol

import numpy as np

__all__ = ['Drives']


class Drives(Protocol):
    """N drives stepped one sample at a time by their node."""

    faulted: np.ndarray          # a fault is latched: the drive quick-stops and ignores commands (bool)
    velocity_mps: np.ndarray     # encoder velocity of the last measurement, m/s
    applied_iq_A: np.ndarray     # i_q* the drive held over the last sample (its own limits, a stop), A
    force_constant: np.ndarray   # what each drive takes its motor's k_t to be, N/A
    trips: list[dict[str, Any]]  # faults the drives latched themselves: axis index, code, sample, message
    #                              (and 'detail', a dict of what the drive said: a CANopen EMCY code)

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The current sample's encoder positions (m), velocities (m/s) and thrust (N)."""
        ...

    def apply(self, iq_ref_A: np.ndarray) -> None:
        """Hold these current commands (A) over the current sample; move to the next one.
        A faulted drive applies its quick stop instead; a new trip is appended to ``trips``."""
        ...

    def fault(self, mask: np.ndarray) -> np.ndarray:
        """Latch a fault on the drives in ``mask`` (they quick-stop); return the newly faulted."""
        ...

    def reset_faults(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Clear the faults of ``mask`` (default all); return the drives that were faulted."""
        ...

    def bring_to_rest(self, max_s: float = 5.0) -> dict[str, Any]:
        """Quick-stop every axis until all are at rest (at most ``max_s``); the stop's figures."""
        ...
