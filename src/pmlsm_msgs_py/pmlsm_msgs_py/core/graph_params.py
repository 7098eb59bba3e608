"""The parameters every node of one graph is given alike, declared once (pure, no rclpy).

The launcher gives each node the same mode, sample time, run length and output directory;
they are declared here once, with their units and ranges, and every node declares them from
here (:func:`pmlsm_msgs_py.runtime.parameters.declare_field`), so ``ros2 param describe`` says the same
thing on every node.
"""
from __future__ import annotations

import secrets
from dataclasses import dataclass

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.spec import check_fields, param

MODES = ('lockstep', 'realtime')

#: Set to ``managed`` in a node process's environment, its graph nodes are built unconfigured
#: and wait for a lifecycle manager's transitions (``pmlsm launch`` sets it for every node
#: process and starts the manager, :mod:`pmlsm_msgs_py.runtime.lifecycle`); unset, a process brings
#: its own nodes up.
MANAGED_ENV = 'PMLSM_LIFECYCLE'
#: The run's secret key (64 hex digits) in a node process's environment, and only there: the
#: process announces itself as one of the run's writers under it, and its nodes take only the
#: messages of writers so announced (:mod:`pmlsm_msgs_py.runtime.writers`). ``pmlsm launch`` and the
#: launch file draw one per run (:func:`new_run_key`).
KEY_ENV = 'PMLSM_RUN_KEY'


def new_run_key() -> str:
    """A run's key for :data:`KEY_ENV`: 32 random bytes, as hex."""
    return secrets.token_hex(32)


class GraphParamsError(PmlsmError, ValueError):
    """A graph parameter outside its declared range."""


@dataclass(frozen=True)
class GraphParams:
    """What every node of one graph shares (see the module docstring)."""

    mode: str = param('lockstep', choices=MODES, description="'lockstep' (the sim steps once every axis has "
                      "answered: deterministic, identical to the engine) or 'realtime' (the sim steps on the wall "
                      'clock)')
    sample_time_s: float = param(1e-3, 's', 1e-4, 0.01, 'position loop period (the paper: 1 ms)')
    run_samples: int = param(10_000, 'samples', 0, 2**40, 'samples of the run; the sim and the coordinator write '
                             'their traces and exit after the last (the coordinator: 0 runs until stopped; the '
                             'sim needs at least 1)')
    output_dir: str = param('', description="directory for the node's trace and summary at the end ('': the sim "
                            "and the coordinator write into the current directory, the axes and the identifier "
                            'write no summary)')
    profile_callbacks: bool = param(False, description='time every subscription and timer callback (ring buffer of '
                                    'the last 65536 calls each) and write p50/p99/max in us into the summary '
                                    '(callback_us)')

    def __post_init__(self) -> None:
        check_fields(self, '', GraphParamsError)
