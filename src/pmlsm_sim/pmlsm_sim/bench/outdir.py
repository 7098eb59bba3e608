"""Output directories of the ``pmlsm`` commands: created with their parents, checked first.

A run directory is checked before any work starts, so a run of minutes never ends in a
traceback because its results cannot be written.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from pmlsm_sim.bench.errors import InputError


def prepare_out(path: Path, option: str = '--out') -> Path:
    """Create ``path`` (and its parents) as a writable directory, or raise InputError naming
    ``option``, the path and why it cannot be one."""
    path = Path(path)
    try:
        exists, is_dir = path.exists(), path.is_dir()
    except OSError as exc:                        # a name longer than the filesystem allows, ...
        raise InputError(f'{option} {path}: {exc.strerror or exc}') from None
    if path.is_symlink() and not exists:
        raise InputError(f'{option} {path}: a symbolic link to nothing')
    if exists and not is_dir:
        raise InputError(f'{option} {path}: exists and is not a directory')
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InputError(f'{option} {path}: a parent of it is not a directory') from None
    except OSError as exc:
        raise InputError(f'{option} {path}: cannot create the directory: {exc.strerror or exc}') from None
    try:                                    # os.access says yes to root; a real file says it all
        with tempfile.NamedTemporaryFile(dir=path, prefix='.pmlsm-write-check-'):
            pass
    except OSError as exc:
        raise InputError(f'{option} {path}: the directory is not writable: {exc.strerror or exc}') from None
    return path


def default_out(name: str, suffix: str = '') -> Path:
    """``runs/<scenario name><suffix>``: where a run of scenario ``name`` goes by default."""
    return Path('runs') / f'{name}{suffix}'
