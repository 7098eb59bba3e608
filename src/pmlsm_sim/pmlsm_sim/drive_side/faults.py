"""The drive faults of a run, as the drive side keeps and reports them (:class:`FaultLog`).

Pure bookkeeping, no ROS: each latched fault's event (what the summary lists), each axis's
latched code, the axes with a second writer on their command topic, and the per-axis
entries of the drives' report on /pmlsm/faults.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from pmlsm_msgs_py.contract.views import ERROR, AxisFault

__all__ = ['FaultLog']


class FaultLog:
    """The faults of N drives (``names`` in the node's axis order; ``sample_time_s``, s)."""

    def __init__(self, names: Sequence[str], sample_time_s: float) -> None:
        self.names = list(names)
        self.sample_time_s = sample_time_s
        self.events: list[dict[str, Any]] = []          # every fault latched, in order
        self.codes = [''] * len(self.names)              # per axis: the code of its latched fault
        self.foreign = np.zeros(len(self.names), dtype=bool)   # a second writer on its command topic

    def record(self, i: int, code: str, sample: int, message: str, last_valid_sample: int,
               detection_samples: int, velocity_mps: float, **detail: object) -> dict[str, Any]:
        """A drive fault of axis ``i`` latched at ``sample``: its event (returned, and kept);
        ``detail`` what the drive said of it (a CANopen drive's EMCY code)."""
        event = {'axis': self.names[i], 'code': code, 'sample': sample, 't_s': sample * self.sample_time_s,
                 'last_valid_sample': last_valid_sample, 'detection_samples': detection_samples,
                 'velocity_mps': velocity_mps, 'message': message, **detail}
        self.events.append(event)
        self.codes[i] = code
        return event

    def latched_at(self, i: int) -> int:
        """The sample of axis ``i``'s latest fault (-1: none)."""
        return next((e['sample'] for e in reversed(self.events) if e['axis'] == self.names[i]), -1)

    def clear(self, cleared: np.ndarray) -> list[str]:
        """A reset: the drives in ``cleared`` were faulted and are no more, and every foreign
        writer's mark goes. Returns the axes the reset cleared something on."""
        names = [a for a, c in zip(self.names, cleared | self.foreign) if c]
        self.foreign[:] = False
        for i in np.flatnonzero(cleared):
            self.codes[i] = ''
        return names

    def axis_faults(self, faulted: np.ndarray, sample: int, writers: Callable[[], str]) -> list[AxisFault]:
        """Each axis's entry of the drives' report at ``sample``: its latched drive fault, else
        its foreign writer (``writers`` says who), else OK."""
        axes = []
        for i, a in enumerate(self.names):
            if faulted[i]:
                axes.append(AxisFault(a, ERROR, self.codes[i], int(self.latched_at(i)),
                                      f'drive fault ({self.codes[i]}): quick stop, latched'))
            elif self.foreign[i]:
                axes.append(AxisFault(a, ERROR, 'foreign_writer', int(sample), writers()))
            else:
                axes.append(AxisFault(a))
        return axes
