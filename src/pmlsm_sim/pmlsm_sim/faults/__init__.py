"""``pmlsm faults``: the fault scenarios of the bench, each through the real ROS 2 graph.

NOT SAFETY-RATED. These are the bench's software reactions to faults, for a simulator;
a real machine needs certified safety functions (STO, safe limits, brakes) in hardware.

Every case starts ``pmlsm launch`` as a subprocess (its own ROS_DOMAIN_ID, localhost-only
discovery, logs in its run directory), injects the fault with signals (SIGSTOP, SIGKILL,
SIGINT, SIGTERM), loads or messages, watches the graph through a small probe node of its
own (drive state, /pmlsm/faults, the Trigger services) and reads the figures from the run
directory (``sim_summary.json``, ``<node>_summary.json``, ``sim_trace.npz``,
``launch.json``, ``metrics.json``). Each case returns its figures and the checks they
pass; :func:`table` prints them. tests/integration/test_faults.py runs the same cases.

All waits are bounded, and every process a case starts is killed when it ends (by its run
directory), whatever happens.
"""
from __future__ import annotations

from pmlsm_sim.faults.harness import AXES, Case, Graph, Probe, derive, write_scenario
from pmlsm_sim.faults.messages import bad_messages, plausible_garbage
from pmlsm_sim.faults.runner import CASES, run_case, run_cases, table

__all__ = ['AXES', 'CASES', 'Case', 'Graph', 'Probe', 'bad_messages', 'plausible_garbage', 'derive', 'run_case',
           'run_cases', 'table', 'write_scenario']
