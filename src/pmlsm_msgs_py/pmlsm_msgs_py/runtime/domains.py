"""ROS_DOMAIN_IDs claimed machine-wide, so graphs started at the same time never share one.

Two test sessions, a benchmark and a launcher may run at once on one machine; graphs on the
same domain would exchange messages (a setpoint of one run reaching the axes of another).
Each user of a domain therefore holds an exclusive ``flock`` on a file named after it in
``$PMLSM_DOMAIN_LOCK_DIR`` (default: ``<tmp>/pmlsm-ros-domains``) for as long as its graph
runs. The kernel drops the lock when the process ends, however it ends, so a crashed run
never leaves a domain blocked.

Domains above 101 put Fast DDS's ports into Linux's ephemeral port range (32768+), so the
claimable range is 0-101.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from pathlib import Path

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.errors import OperationError, SettingError

MAX_DOMAIN = 101


class DomainClaim:
    """An exclusively held ROS_DOMAIN_ID; :meth:`release` (or the end of the process) frees it."""

    def __init__(self, domain_id: int, fd: int) -> None:
        self.domain_id = domain_id
        self._fd: int | None = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)            # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> 'DomainClaim':
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class DomainBusy(PmlsmError, RuntimeError):
    """Another graph runs on the domain; the message names its holder."""


class RunLock:
    """The lock a running graph holds on its domain (``domain-<id>.run``), however the domain
    was chosen: a second launcher on the same domain cannot take it. :meth:`release` (or the
    end of the process) frees it."""

    def __init__(self, domain_id: int, who: str = '') -> None:
        self.domain_id = domain_id
        path = lock_dir() / f'domain-{domain_id}.run'
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 4096).decode(errors='replace').strip() or 'unknown'
            os.close(fd)
            raise DomainBusy(f'ROS_DOMAIN_ID={domain_id} is in use by another run ({holder}; lock {path})') from None
        os.ftruncate(fd, 0)
        os.write(fd, f'pid {os.getpid()}{", " + who if who else ""}'.encode())
        self._fd: int | None = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def lock_dir() -> Path:
    path = Path(os.environ.get('PMLSM_DOMAIN_LOCK_DIR') or Path(tempfile.gettempdir()) / 'pmlsm-ros-domains')
    path.mkdir(parents=True, exist_ok=True)
    return path


def claim_domain(low: int = 1, high: int = MAX_DOMAIN, start: int | None = None) -> DomainClaim:
    """Claim the first free domain in [low, high], searching from ``start`` (default: from
    the process id, so concurrent claimers rarely contend for the same file).

    Raises:
        ValueError: the range is outside 0-101 or empty.
        RuntimeError: every domain of the range is held by another process.
    """
    if not (0 <= low <= high <= MAX_DOMAIN):
        raise SettingError(f'domain range [{low}, {high}] must lie within [0, {MAX_DOMAIN}]')
    span = high - low + 1
    first = (os.getpid() if start is None else start - low) % span
    directory = lock_dir()
    for i in range(span):
        domain = low + (first + i) % span
        fd = os.open(directory / f'domain-{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        return DomainClaim(domain, fd)
    raise OperationError(f'no free ROS_DOMAIN_ID in [{low}, {high}]: all are held by other runs '
                       f'(locks in {directory})')


# -- the run's key, for the run's own callers ----------------------------------------------
# The launcher gives the processes of a run a secret key (pmlsm_msgs_py.core.graph_params.KEY_ENV)
# and leaves it in a file of the lock directory that only its user can read, so that a tool
# of that user (``pmlsm reset``, the fault suite's probes) can join the run and be answered by
# its judged services (pmlsm_msgs_py.runtime.writer_services). Another user cannot read it; a process
# of the same user could read the key from the nodes' environment anyway (doc/known-gaps.md).

def key_path(domain_id: int) -> Path:
    """Where the run on ``domain_id`` leaves its key (``domain-<id>.key``)."""
    return lock_dir() / f'domain-{int(domain_id)}.key'


def write_run_key(domain_id: int, key_hex: str) -> Path:
    """Leave the run's key for its user's tools (call it holding the domain's
    :class:`RunLock`): written to a new file of mode 0600, then renamed over any older one (a
    reader never sees half a key)."""
    path = key_path(domain_id)
    fd, tmp = tempfile.mkstemp(prefix=f'{path.name}.', suffix='.tmp', dir=path.parent)     # mode 0600
    try:
        os.write(fd, key_hex.encode())
        os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def read_run_key(domain_id: int) -> str | None:
    """The key the run on ``domain_id`` left: None if there is none, or the file is not this
    user's alone (another owner, or readable by group or others), or not a key."""
    path = key_path(domain_id)
    try:
        info = os.stat(path)
        if info.st_uid != os.getuid() or info.st_mode & 0o077:
            return None
        text = path.read_text(encoding='ascii').strip()
    except (OSError, ValueError):         # ValueError: not ASCII (UnicodeDecodeError)
        return None
    return text if text and all(c in '0123456789abcdef' for c in text) else None


def remove_run_key(domain_id: int, key_hex: str) -> None:
    """Remove the run's key file, if it still holds ``key_hex`` (not a later run's; call it
    holding the domain's :class:`RunLock`, as its writer did)."""
    if read_run_key(domain_id) == key_hex:
        with contextlib.suppress(OSError):
            key_path(domain_id).unlink()
