"""The suite: its cases, running them on their own domains, and the table."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from pmlsm_msgs_py.core import dds_profiles
from pmlsm_msgs_py.runtime.domains import claim_domain
from pmlsm_sim.commands.procs import reap
from pmlsm_sim.faults.harness import Case, case_row
from pmlsm_sim.faults.hijack import case_outside_hijack, case_process_hijack
from pmlsm_sim.faults.isolation import (case_bad_messages, case_bad_parameters, case_far_future_state,
                                        case_foreign_publisher, case_nan_burst_at_rest, case_second_run,
                                        case_spoofed_setpoint, case_startup_death)
from pmlsm_sim.faults.stops import case_sigint, case_sigterm
from pmlsm_sim.faults.supervision import (case_coordinator_killed, case_coordinator_stalled, case_following_error,
                                          case_identifier_lost, case_lockstep_timeout, case_soft_limits, case_watchdog)
from pmlsm_sim.bench.errors import InputError

CASES: dict[str, Case] = {c.name: c for c in (
    Case('watchdog', 'realtime', case_watchdog.__doc__.split('\n')[0], case_watchdog),
    Case('lockstep_timeout', 'lockstep', case_lockstep_timeout.__doc__.split('\n')[0], case_lockstep_timeout),
    Case('following_error', 'lockstep', case_following_error.__doc__.split('\n')[0], case_following_error),
    Case('coordinator_stalled', 'realtime', case_coordinator_stalled.__doc__.split('\n')[0], case_coordinator_stalled),
    Case('coordinator_killed', 'lockstep', case_coordinator_killed.__doc__.split('\n')[0], case_coordinator_killed),
    Case('identifier_lost', 'lockstep', case_identifier_lost.__doc__.split('\n')[0], case_identifier_lost),
    Case('bad_messages_isolation', 'lockstep', case_bad_messages.__doc__.split('\n')[0], case_bad_messages),
    Case('spoofed_setpoint', 'realtime', case_spoofed_setpoint.__doc__.split('\n')[0], case_spoofed_setpoint),
    Case('far_future_state', 'realtime', case_far_future_state.__doc__.split('\n')[0], case_far_future_state),
    Case('nan_burst_at_rest', 'realtime', case_nan_burst_at_rest.__doc__.split('\n')[0], case_nan_burst_at_rest),
    Case('second_run', 'lockstep', case_second_run.__doc__.split('\n')[0], case_second_run),
    Case('foreign_publisher', 'lockstep', case_foreign_publisher.__doc__.split('\n')[0], case_foreign_publisher),
    Case('outside_hijack', 'lockstep', case_outside_hijack.__doc__.split('\n')[0], case_outside_hijack),
    Case('process_hijack', 'lockstep', case_process_hijack.__doc__.split('\n')[0], case_process_hijack),
    Case('startup_death', 'start-up', case_startup_death.__doc__.split('\n')[0], case_startup_death),
    Case('soft_limits', 'lockstep', case_soft_limits.__doc__.split('\n')[0], case_soft_limits),
    Case('bad_parameters', 'start-up', case_bad_parameters.__doc__.split('\n')[0], case_bad_parameters),
    Case('stop_sigterm', 'lockstep', case_sigterm.__doc__.split('\n')[0], case_sigterm),
    Case('stop_sigint', 'realtime', case_sigint.__doc__.split('\n')[0], case_sigint),
)}


def run_case(name: str, out: Path, domain: int, other: int) -> dict:
    """Run one case in ``out`` on ``domain`` (and ``other``, a second free domain); never
    leaves a process behind."""
    try:
        return CASES[name].run(out, domain, other)
    except Exception as exc:           # a case that cannot even finish is a failed row, not a crash
        return case_row(name, CASES[name].mode, {'error': repr(exc)}, {'ran to the end': False}, f'ERROR: {exc!r}')
    finally:
        reap(out)


def run_cases(names: list[str], out: Path, domain_base: int | None = None, progress: bool = False) -> list[dict]:
    """Run the named cases one after the other, each on its own two domains (1-99, claimed
    machine-wide while the case runs; ``domain_base``: where to start looking)."""
    for name in names:
        if name not in CASES:
            raise InputError(f'case {name!r}: unknown; cases: {", ".join(CASES)}')
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    dds_profiles.on_this_host(force=True)    # this process's probes too: loopback UDP only
    os.environ.setdefault('ROS_LOG_DIR', str(out / 'ros_log'))
    os.environ.setdefault('ROS_HOME', str(out / 'ros_home'))
    rows = []
    for i, name in enumerate(names):
        start = time.monotonic()
        # Two domains per case, held machine-wide while it runs (pmlsm_msgs_py.runtime.domains).
        first = None if domain_base is None else 1 + (domain_base - 1 + 2 * i) % 99
        with claim_domain(1, 99, first) as main, claim_domain(1, 99, first) as second:
            domain, other = main.domain_id, second.domain_id
            if progress:
                print(f'{name} (domain {domain}) ...', file=sys.stderr, flush=True)
            row = run_case(name, out / name, domain, other)
        row['seconds'] = round(time.monotonic() - start, 1)
        if progress:
            print(f'  {"ok" if row["passed"] else "FAILED"} in {row["seconds"]} s: {row["summary"]}', file=sys.stderr,
                  flush=True)
        rows.append(row)
    return rows


def table(rows: list[dict]) -> str:
    """Markdown table of the cases: what was done, the figures, the result."""
    lines = ['| case | mode | figures | result |', '|---|---|---|---|']
    for r in rows:
        failed = [k for k, ok in r['checks'].items() if not ok]
        result = 'pass' if r['passed'] else 'FAIL: ' + '; '.join(failed)
        cell = r['summary'].replace('|', '\\|')
        lines.append(f"| {r['case']} | {r['mode']} | {cell} | {result} |")
    lines.append('')
    lines.append('Not safety-rated: the bench\'s software reactions to faults, for a simulator.')
    return '\n'.join(lines)
