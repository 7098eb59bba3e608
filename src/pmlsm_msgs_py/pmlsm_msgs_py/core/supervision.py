"""How long each node of the graph waits for the others before it declares a fault.

Part of the contract between the nodes (pure, no rclpy), so that every node and the
launcher use the same defaults. None of this is safety-rated.

Real time (the sim steps on the wall clock; counted in samples of the drive state):

* ``watchdog_samples``: a drive whose newest valid command is older than this many samples
  quick-stops its axis and latches a fault (sim).
* ``coordinator_timeout_samples``: an axis whose newest setpoint is older than this many
  samples behind the drive state declares the coordinator lost and continues uncoupled.
* ``estimates_timeout_samples``: the coordinator marks the identifier lost when its newest
  estimates are this many samples behind (it keeps the last good ones either way).

Lockstep (the sim waits for every answer; wall-clock seconds, since sim time stands still
while somebody is missing). They nest, so that the node nearest the fault detects it first:
``estimates_timeout_s`` (coordinator waits for the identifier) < ``coordinator_timeout_s``
(axes wait for the coordinator) < ``lockstep_timeout_s`` (sim waits for the axes). The wait
for a node's *first* sample adds the start-up gates of the writers before it
(:func:`pmlsm_msgs_py.core.protocol.first_sample_wait`), so the start-up waits nest too.
"""
from __future__ import annotations

from dataclasses import dataclass

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.spec import check_fields, param


class SupervisionError(PmlsmError, ValueError):
    """A time-out is out of range or the lockstep time-outs do not nest; names the field."""


@dataclass(frozen=True)
class Supervision:
    """Time-outs of the graph (see the module docstring).

    Attributes:
        watchdog_samples: drive watchdog in real time, samples.
        lockstep_timeout_s: longest wall time the sim waits for the commands of a sample, s.
        coordinator_timeout_samples: setpoint age at which an axis declares the coordinator
            lost in real time, samples.
        coordinator_timeout_s: longest wall time an axis waits for the setpoint of a sample
            in lockstep, s.
        estimates_timeout_samples: estimates age at which the coordinator declares the
            identifier lost in real time, samples.
        estimates_timeout_s: longest wall time the coordinator waits for the estimates of a
            sample in lockstep, s.
    """

    watchdog_samples: int = param(5, 'samples', 1, 100_000, 'real time: a drive whose newest valid command '
                                  'is older than this quick-stops its axis')
    lockstep_timeout_s: float = param(4.0, 's', 0.01, 3600.0, 'lockstep: longest wall time the sim waits for '
                                      'the commands of a sample')
    coordinator_timeout_samples: int = param(3, 'samples', 1, 100_000, 'real time: setpoint age at which an '
                                             'axis declares the coordinator lost')
    coordinator_timeout_s: float = param(2.0, 's', 0.01, 3600.0, 'lockstep: longest wall time an axis waits '
                                         'for the setpoint of a sample')
    estimates_timeout_samples: int = param(50, 'samples', 1, 100_000, 'real time: estimates age at which the '
                                           'coordinator declares the identifier lost')
    estimates_timeout_s: float = param(1.0, 's', 0.01, 3600.0, 'lockstep: longest wall time the coordinator '
                                       'waits for the estimates of a sample')

    def __post_init__(self) -> None:
        check_fields(self, 'supervision', SupervisionError)
        if not self.estimates_timeout_s < self.coordinator_timeout_s < self.lockstep_timeout_s:
            raise SupervisionError(
                'supervision: the lockstep time-outs must nest, estimates_timeout_s '
                f'({self.estimates_timeout_s}) < coordinator_timeout_s ({self.coordinator_timeout_s}) '
                f'< lockstep_timeout_s ({self.lockstep_timeout_s})')
