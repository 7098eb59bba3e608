"""The threads of the OpenBLAS libraries loaded in this process (numpy's and scipy's).

The package asks for one (:mod:`pmlsm_msgs_py`, "One BLAS thread"); this module reads and
sets the count of libraries already loaded, through their own functions (Linux: the
libraries are found in ``/proc/self/maps``; elsewhere nothing is found and nothing changes).
"""
from __future__ import annotations

import ctypes
from collections.abc import Callable
from pathlib import Path

__all__ = ['limit', 'loaded', 'threads']

#: (get, set) function names of the OpenBLAS builds numpy and scipy ship (the 64-bit and
#: 32-bit integer interfaces) and of a plain OpenBLAS.
SYMBOLS = (('scipy_openblas_get_num_threads64_', 'scipy_openblas_set_num_threads64_'),
           ('scipy_openblas_get_num_threads', 'scipy_openblas_set_num_threads'),
           ('openblas_get_num_threads64_', 'openblas_set_num_threads64_'),
           ('openblas_get_num_threads', 'openblas_set_num_threads'))


def loaded() -> list[str]:
    """Paths of the OpenBLAS libraries mapped into this process."""
    try:
        lines = Path('/proc/self/maps').read_text().splitlines()
    except OSError:
        return []
    return sorted({line.split()[-1] for line in lines if 'openblas' in line.lower() and '.so' in line})


def _functions(path: str) -> tuple[Callable[[], int], Callable[[ctypes.c_int], None]] | None:
    try:
        lib = ctypes.CDLL(path)
    except OSError:
        return None
    for get, put in SYMBOLS:
        if hasattr(lib, get) and hasattr(lib, put):
            return getattr(lib, get), getattr(lib, put)
    return None


def threads() -> dict[str, int]:
    """Threads of each loaded OpenBLAS library, by file name."""
    out = {}
    for path in loaded():
        functions = _functions(path)
        if functions is not None:
            out[Path(path).name] = int(functions[0]())
    return out


def limit(n: int = 1) -> dict[str, int]:
    """Set every loaded OpenBLAS library to ``n`` threads; returns :func:`threads`."""
    for path in loaded():
        functions = _functions(path)
        if functions is not None:
            functions[1](ctypes.c_int(n))
    return threads()
