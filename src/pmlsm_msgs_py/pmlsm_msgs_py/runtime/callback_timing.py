"""Per-callback wall-time figures for the nodes (``profile_callbacks``), pure Python + numpy.

``CallbackTimes`` keeps, for every named callback, the durations (``time.perf_counter_ns``)
of its last ``capacity`` calls in a fixed-size ring buffer (one preallocated int64 row per
name): recording a call appends nothing and allocates nothing that lives on, so a node can
run with it for hours. ``wrap(name, fn)`` returns ``fn`` timed into row ``name``;
``report()`` gives, per name, the number of calls, p50 / p99 / max over the calls still in
the buffer and the largest duration ever seen, in microseconds (what the nodes write into
``<node>_summary.json`` under ``callback_us``).
"""
from __future__ import annotations

import functools
import time
from collections.abc import Callable

import numpy as np
from pmlsm_msgs_py.core.errors import SettingError

DEFAULT_CAPACITY = 1 << 16      # 65 536 calls per callback: 65 s of a 1 kHz callback


class CallbackTimes:
    """Ring buffers of callback durations, one per name (see the module docstring)."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity < 1:
            raise SettingError(f'capacity = {capacity}; must be >= 1')
        self.capacity = int(capacity)
        self._rows: dict[str, np.ndarray] = {}
        self._counts: dict[str, list[int]] = {}     # name -> [calls, largest ns ever]

    def _slot(self, name: str) -> tuple[np.ndarray, list[int]]:
        if name not in self._rows:
            self._rows[name] = np.zeros(self.capacity, dtype=np.int64)
            self._counts[name] = [0, 0]
        return self._rows[name], self._counts[name]

    def add(self, name: str, duration_ns: int) -> None:
        """Record one call of ``name`` that took ``duration_ns``."""
        row, state = self._slot(name)
        n = state[0]
        row[n % self.capacity] = duration_ns
        state[0] = n + 1
        if duration_ns > state[1]:
            state[1] = duration_ns

    def wrap(self, name: str, fn: Callable) -> Callable:
        """``fn``, timed into ``name`` on every call (also when it raises)."""
        row, state = self._slot(name)
        capacity = self.capacity
        clock = time.perf_counter_ns

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            start = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                d = clock() - start
                n = state[0]
                row[n % capacity] = d
                state[0] = n + 1
                if d > state[1]:
                    state[1] = d
        return timed

    def durations_ns(self, name: str) -> np.ndarray:
        """The durations still held for ``name``, oldest first (a copy)."""
        row, state = self._slot(name)
        n = state[0]
        if n <= self.capacity:
            return row[:n].copy()
        start = n % self.capacity
        return np.concatenate([row[start:], row[:start]])

    def report(self) -> dict[str, dict]:
        """Per name: ``calls``, ``window`` (calls held), ``p50``, ``p99``, ``max`` (over the
        window) and ``max_ever``, in microseconds (None for a name never called)."""
        out = {}
        for name in self._rows:
            d = self.durations_ns(name).astype(float) / 1e3
            calls, largest = self._counts[name]
            out[name] = {'calls': calls, 'window': int(d.size),
                         'p50': float(np.percentile(d, 50)) if d.size else None,
                         'p99': float(np.percentile(d, 99)) if d.size else None,
                         'max': float(d.max()) if d.size else None,
                         'max_ever': largest / 1e3 if calls else None,
                         # the first calls (start-up costs), while the ring still holds them
                         'first': [float(v) / 1e3 for v in self._rows[name][:min(calls, 8)]]
                         if calls <= self.capacity else None}
        return out


class NoTiming:
    """What a node uses when ``profile_callbacks`` is off: ``wrap`` returns ``fn`` itself."""

    def wrap(self, name: str, fn: Callable) -> Callable:
        return fn

    def report(self) -> None:
        return None


def callback_timing(enabled: bool, capacity: int = DEFAULT_CAPACITY) -> CallbackTimes | NoTiming:
    return CallbackTimes(capacity) if enabled else NoTiming()


def committed(shape: int | tuple[int, ...], dtype: object = float) -> np.ndarray:
    """A zeroed array whose pages are written now (``np.zeros`` leaves them to the first
    write): a node's per-sample records then take no page faults on its 1 kHz path, and its
    resident size does not creep up as a long run fills them."""
    out = np.empty(shape, dtype=dtype)
    out.fill(0)
    return out


def period_figures(tick_ns: np.ndarray, period_ns: int) -> dict[str, dict]:
    """Control-period figures from the wall times (ns) at which successive ticks fired:
    ``period_us`` (p50 / p99 / min / max of the intervals) and ``period_jitter_us``
    (p50 / p99 / max of |interval - period|), in microseconds; None with fewer than 2 ticks."""
    d = np.diff(np.asarray(tick_ns, dtype=np.int64)).astype(float) / 1e3
    if d.size == 0:
        empty = {'p50': None, 'p99': None, 'max': None}
        return {'period_us': {**empty, 'min': None}, 'period_jitter_us': empty}
    dev = np.abs(d - period_ns / 1e3)
    return {'period_us': {'p50': float(np.percentile(d, 50)), 'p99': float(np.percentile(d, 99)),
                          'min': float(d.min()), 'max': float(d.max())},
            'period_jitter_us': {'p50': float(np.percentile(dev, 50)), 'p99': float(np.percentile(dev, 99)),
                                 'max': float(dev.max())}}
