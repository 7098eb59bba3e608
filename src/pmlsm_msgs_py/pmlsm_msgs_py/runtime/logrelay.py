"""Log lines of the real-time nodes from a thread of their own (:class:`LogRelay`): an rclpy
log call writes the console, the log file and /rosout, and took 0.4 ms (median) to 20 ms on
this machine, so a node's logger in the real-time graph is a :class:`DeferredLogger` that
queues the line, and the relay writes it where the loop has slack or from its thread."""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any


__all__ = ['DeferredLogger', 'LogRelay']

# rclpy keys a log call's severity (and its once / throttle state) by the calling line: one
# line per severity, or the relay's second severity raises "Logger severity cannot be
# changed between calls".
def _debug(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.debug(message, **kwargs)


def _info(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.info(message, **kwargs)


def _warning(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.warning(message, **kwargs)


def _error(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.error(message, **kwargs)


def _fatal(logger: Any, message: str, kwargs: dict) -> Any:
    return logger.fatal(message, **kwargs)


_WRITERS = {'debug': _debug, 'info': _info, 'warning': _warning, 'error': _error, 'fatal': _fatal}


class DeferredLogger:
    """A node's logger whose lines the :class:`LogRelay` writes (every other attribute is the
    rclpy logger's)."""

    def __init__(self, relay: 'LogRelay', logger: Any) -> None:
        self._relay, self._logger = relay, logger

    def _put(self, level: str, message: str, **kwargs: Any) -> bool:
        self._relay.put(self._logger, level, message, kwargs)
        return True

    def debug(self, message: str, **kwargs: Any) -> bool:
        return self._put('debug', message, **kwargs)

    def info(self, message: str, **kwargs: Any) -> bool:
        return self._put('info', message, **kwargs)

    def warning(self, message: str, **kwargs: Any) -> bool:
        return self._put('warning', message, **kwargs)

    warn = warning

    def error(self, message: str, **kwargs: Any) -> bool:
        return self._put('error', message, **kwargs)

    def fatal(self, message: str, **kwargs: Any) -> bool:
        return self._put('fatal', message, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._logger, name)


class LogRelay:
    """Writes the nodes' log lines apart from the callbacks that log them, in order (at most
    ``keep`` waiting; past that the oldest are dropped and counted). :meth:`close` writes
    what is left.

    ``threaded``: from a thread of its own (a node process's own spin loop). Otherwise from
    the real-time loop's slack (:meth:`write_in_slack`, one of its ``slack_work``), on the
    control thread itself: a second Python thread holds the interpreter lock while it writes,
    and where it shares its CPU with other work the kernel can preempt it holding the lock,
    so the control thread waits for a thread of ordinary priority (with the relay threaded, a
    composed run beside two CPU hogs found its first tick 6.6 ms late, with 0.3 ms of the
    control thread's CPU time in that wait, while the relay had "graph matched: starting
    motion" to write; 2026-12-24, ``control_loop.first_ticks_us``)."""

    #: The slack a line is written in, ns (rclpy and rcutils take 20-60 us a line here).
    LINE_SLACK_NS = 150_000
    #: A line waits at most this long for slack; then it is written after the next sample
    #: anyway, one at a time (samples without slack: a held graph's), ns.
    LATE_NS = 100_000_000

    def __init__(self, keep: int = 10_000, threaded: bool = True) -> None:
        self._lines: deque = deque(maxlen=keep)
        self.put_count = 0
        self.written = 0
        self.failed = 0                  # lines rclpy refused to write (the first error kept)
        self.first_error: str | None = None
        self._wake = threading.Event()
        self._stop = False
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._run, name='pmlsm-log', daemon=True)
            self._thread.start()

    def wrap(self, logger: Any) -> DeferredLogger:
        return DeferredLogger(self, logger)

    def put(self, logger: Any, level: str, message: str, kwargs: dict) -> None:
        if self._stop:                   # closed: the caller writes it (the shutdown hooks' lines)
            self.put_count += 1
            self._write_one(logger, level, message, kwargs)
            return
        self._lines.append((logger, level, message, kwargs, time.perf_counter_ns()))
        self.put_count += 1
        if self._thread is not None:
            self._wake.set()

    @property
    def dropped(self) -> int:
        return self.put_count - self.written - len(self._lines)

    def _write_one(self, logger: Any, level: str, message: str, kwargs: dict, _queued_ns: int = 0) -> None:
        """One line; an error of rclpy's (a filter changed between calls) is counted, never
        raised: a log line must not end the relay or the run."""
        try:
            _WRITERS[level](logger, message, kwargs)
        except Exception as exc:
            self.failed += 1
            if self.first_error is None:
                self.first_error = f'{type(exc).__name__}: {exc}'
        self.written += 1

    def _write_all(self) -> None:
        while self._lines:
            self._write_one(*self._lines.popleft())

    def write_in_slack(self, slack_ns: int) -> None:
        """The real-time loop's slack work: the lines that fit in ``slack_ns`` (ns left before
        the next deadline's guard), :data:`LINE_SLACK_NS` each; without slack, one line that
        has waited :data:`LATE_NS`."""
        lines = self._lines
        if not lines:
            return
        start = time.perf_counter_ns()
        if slack_ns < self.LINE_SLACK_NS:
            if start - lines[0][4] >= self.LATE_NS:
                self._write_one(*lines.popleft())
            return
        while lines and slack_ns - (time.perf_counter_ns() - start) >= self.LINE_SLACK_NS:
            self._write_one(*lines.popleft())

    def _run(self) -> None:
        while not self._stop:
            self._wake.wait(0.1)
            self._wake.clear()
            self._write_all()

    def close(self) -> None:
        self._stop = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self._write_all()
