"""The sim node's own parameters, declared once (pure, no rclpy).

Beside these the sim takes the graph's shared parameters
(:class:`pmlsm_msgs_py.core.graph_params.GraphParams`), the drives' supervision
(:class:`pmlsm_msgs_py.core.supervision.Supervision`), the quick stop and the drive cabinet
(:mod:`pmlsm_sim.cabinet`).
"""
from __future__ import annotations

from dataclasses import dataclass

from pmlsm_msgs_py.core.spec import check_fields, param
from pmlsm_sim.errors import SimConfigError

REALTIME_CLOCKS = ('wall', 'paced')


@dataclass(frozen=True)
class SimNodeParams:
    """How the sim node runs the drives (see :mod:`pmlsm_sim.sim_node`)."""

    extra_subscribers: int = param(0, '', 0, 100, 'subscribers beyond the graph itself (a recorder: 1) that every '
                                   'topic must have before motion starts')
    extra_state_subscribers: int = param(0, '', 0, 100, 'subscribers of /pmlsm/drive/state beyond the graph '
                                         '(monitors, test probes) that must be matched before motion starts')
    clock_period_samples: int = param(10, 'samples', 1, 1000, 'publish /clock every this many samples (lockstep); '
                                      'the nodes read no time for control, every control message carries its '
                                      'exact sample stamp')
    start_timeout_s: float = param(60.0, 's', 0.1, 3600.0, 'longest wait for the graph to match')
    hold_samples: int = param(5, 'samples', 0, 100_000, 'real time: a drive applies its newest valid command for '
                              'at most this many samples after the sample it answered, then zero current until the '
                              'watchdog latches (a stale command is not held indefinitely)')
    realtime_clock: str = param('wall', choices=REALTIME_CLOCKS, description="real time: 'wall' (the drives keep "
                                'the wall clock: a late tick steps every sample whose slot passed, each a missed '
                                "deadline) or 'paced' (the plant waits for the timer, as a simulator that slows "
                                'down rather than miss; only missing commands count: for supervision tests on a '
                                'machine that cannot keep the rate)')

    def __post_init__(self) -> None:
        check_fields(self, '', SimConfigError)
