"""The processes of a launched graph, found by their run directory (for tests and the fault
suite): every node process of ``pmlsm launch --out DIR`` has DIR in its command line."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from pmlsm_sim.bench.errors import LaunchError


def leftovers(out: Path) -> list[int]:
    """PIDs of processes (other than this one) whose command line mentions ``out``."""
    pids = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmd = (entry / 'cmdline').read_bytes().decode(errors='replace')
            except OSError:
                continue
            if str(out) in cmd:
                pids.append(int(entry.name))
    return pids


def reap(out: Path) -> None:
    """Kill every process still running from ``out`` (resumed first if it was stopped)."""
    for pid in leftovers(out):
        for sig in (signal.SIGCONT, signal.SIGKILL):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass


def node_pid(out: Path, node: str, timeout_s: float = 10.0) -> int:
    """PID of the process of ``node`` (its ``__node:=`` remap) launched from ``out``, waiting
    at most ``timeout_s``; raises RuntimeError if none appears."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for pid in leftovers(out):
            try:
                cmd = Path(f'/proc/{pid}/cmdline').read_bytes().decode(errors='replace')
            except OSError:
                continue
            if f'__node:={node}' in cmd.split('\0'):
                return pid
        time.sleep(0.05)
    raise LaunchError(f'no process for node {node}')


def wait_for_motion(out: Path, timeout_s: float = 60.0, alive=None) -> None:
    """Wait until the sim (alone or composed) of the run in ``out`` logs that motion started;
    ``alive()``, if given, is asked between looks and a False ends the wait early. Raises
    RuntimeError after ``timeout_s``."""
    wait_for_log(out, 'starting motion', timeout_s, alive, what='started moving')


def wait_for_log(out: Path, text: str, timeout_s: float = 60.0, alive=None, what: str | None = None) -> None:
    """Wait until a node log of the run in ``out`` (``logs/*.log``: one per process, or
    composed.log) holds ``text``; ``alive()``, if given, is asked between looks and a False
    ends the wait early. Raises RuntimeError after ``timeout_s``, saying ``what`` was
    awaited (default: the text logged)."""
    what = what or f'logged {text!r}'
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for log in sorted((out / 'logs').glob('*.log')):
            if text in log.read_text(errors='replace'):
                return
        if alive is not None and not alive():
            raise LaunchError(f'the graph stopped before it {what}')
        time.sleep(0.05)
    raise LaunchError(f'the graph never {what} (waited {timeout_s:.0f} s)')
