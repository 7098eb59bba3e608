"""The field checks every message view shares (:mod:`.views`): stamps as integer ns, the
run id in ``header.frame_id``, names, finite values within a magnitude, and the refusal
(:class:`ContractError`, with the ``kind`` the nodes count refusals by).

Every check names the field it refuses, so nothing malformed gets past a subscriber."""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.core.protocol import MAX_AXES


REFUSAL_KINDS = ('size', 'non_finite', 'magnitude', 'names', 'stamp', 'missing', 'value')


class ContractError(PmlsmError, ValueError):
    """A message does not satisfy the bench's contract; the message names the field.

    ``kind`` is one of :data:`REFUSAL_KINDS` (what the nodes count refusals by)."""

    def __init__(self, message: str, kind: str = 'value') -> None:
        super().__init__(message)
        self.kind = kind


def stamp_to_ns(stamp: Time) -> int:
    """Nanoseconds of a stamp; refuses negative seconds and nanoseconds outside [0, 1e9)."""
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if sec < 0 or not 0 <= nanosec < 1_000_000_000:
        raise ContractError(f'header.stamp: {sec} s {nanosec} ns is not a time of the run', 'stamp')
    return sec * 1_000_000_000 + nanosec


STAMP_END_NS = 2**31 * 1_000_000_000      # the first time a message's int32 seconds cannot carry, ns


def view_stamp(ns: object) -> int:
    """A view's stamp, ns, checked as :func:`stamp_to_ns` checks a message's: a whole number,
    not negative, and within what a message's int32 seconds can carry."""
    if type(ns) is int and 0 <= ns < STAMP_END_NS:          # the usual view: a plain int
        return ns
    if isinstance(ns, bool) or not isinstance(ns, (int, np.integer)) or not 0 <= int(ns) < STAMP_END_NS:
        raise ContractError(f'header.stamp: {ns!r} ns is not a time of the run', 'stamp')
    return int(ns)


def checked_names(field: str, names: object, required: int | None = None) -> list[str]:
    """Non-empty, unique names (and exactly ``required`` of them if given), at most
    :data:`MAX_AXES`."""
    if hasattr(names, '__len__') and len(names) > MAX_AXES:
        raise ContractError(f'{field}: {len(names)} names, at most {MAX_AXES}', 'size')
    out = list(names)
    if not out:
        raise ContractError(f'{field}: no names', 'names')
    if required is not None and len(out) != required:
        raise ContractError(f'{field}: expected {required} names, got {len(out)}', 'names')
    if any(not n for n in out) or len(set(out)) != len(out):
        raise ContractError(f'{field}: names must be non-empty and unique, got {out!r}', 'names')
    return out


RUN_MARK = '@'


def frame_id(name: str, run_id: str) -> str:
    """``header.frame_id`` of a message: its ``name`` (axis, source or nothing) and the run."""
    return f'{name}{RUN_MARK}{run_id}' if run_id else name


def split_frame_id(value: str) -> tuple[str, str]:
    """(name, run id) of a ``header.frame_id`` (see :func:`frame_id`)."""
    name, _, run_id = value.partition(RUN_MARK)
    return name, run_id


def ns_to_stamp(ns: int) -> Time:
    sec, nanosec = stamp_fields(ns)
    return Time(sec=sec, nanosec=nanosec)


# -- wire snapshots ---------------------------------------------------------------------------
# A view's ``wire_snapshot()`` is the flat tuple :func:`pmlsm_msgs_py.contract.cdr.snapshot_of` takes
# from the message its ``to_msg()`` builds (the same values, in the order of the message's
# fields), made from the view's own arrays without building that message: an in-process
# recorder or viewer keeps it for the writer, which encodes the CDR (a composed real-time
# run recorded spent 172 us of every 1 ms sample building rclpy messages only for the bag,
# 2026-12-23). tests/unit/test_views_in_process.py checks every view's snapshot against its message's.

def stamp_fields(ns: int) -> tuple[int, int]:
    return int(ns // 1_000_000_000), int(ns % 1_000_000_000)


def doubles(values: object) -> bytes:
    """A float64[] field's snapshot: the raw doubles (as rclpy's array('d') holds them)."""
    return np.ascontiguousarray(values, dtype=np.float64).tobytes()


def all_within(values: list[float], limit: float) -> bool:
    """Whether every |x| <= limit (False for NaN, which fails every comparison)."""
    for x in values:
        if not abs(x) <= limit:
            return False
    return True


SMALL = 32     # up to this many values the check runs in plain Python (numpy costs ~1.2 us per call)


def floats_within(values: tuple, limit: float) -> bool:
    """Whether every value is a Python float with |x| <= limit: the values of a view made
    in-process, checked without an array (anything else takes :func:`finite_array`'s path)."""
    for x in values:
        if type(x) is not float or not abs(x) <= limit:
            return False
    return True


def finite_array(name: str, values: object, size: int | None = None, limit: float = 1e9) -> np.ndarray:
    """Values as a float array, refusing wrong sizes, NaN, +-inf and |x| > limit."""
    arr = np.array(values, dtype=float)
    if arr.ndim != 1 or (size is not None and arr.size != size):
        raise ContractError(f'{name}: expected {size} values, got {arr.size}', 'size')
    if arr.size:
        if arr.size <= SMALL and all_within(arr.tolist(), limit):
            return arr
        peak = float(np.abs(arr).max())
        if not peak <= limit:            # NaN fails every comparison
            if not math.isfinite(peak) or not np.all(np.isfinite(arr)):
                raise ContractError(f'{name}: non-finite value', 'non_finite')
            raise ContractError(f'{name}: magnitude above {limit:g}', 'magnitude')
    return arr
