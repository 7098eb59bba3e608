"""What the drives' clock records of a real-time run (:class:`DeadlineRecord`).

Pure numpy, no ROS. Every per-sample record is allocated and its pages touched once, at
construction (``committed``), so the 1 kHz path neither grows nor takes page faults.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from pmlsm_msgs_py.runtime.callback_timing import committed, period_figures

__all__ = ['DeadlineRecord']


class DeadlineRecord:
    """Ticks, deadline misses, held commands and state-to-command latency of a run of
    ``n_samples`` samples of ``n_axes`` drives (empty arrays when not ``realtime``)."""

    def __init__(self, n_samples: int, n_axes: int, realtime: bool) -> None:
        self.latency_ns = committed(n_samples * n_axes if realtime else 0, dtype=np.int64)  # state -> command
        self.latency_count = 0
        self.tick_ns = committed(n_samples if realtime else 0, dtype=np.int64)  # when each tick fired, ns
        self.timer_ticks = 0            # timer callbacks (fewer than samples when it fired late)
        self.overrun_periods = 0        # samples stepped without a tick of their own (the timer overran)
        self.deadline_misses = 0        # samples stepped before some healthy drive's command for it was in
        self.misses_in_a_row_max = 0
        self._miss_run = 0
        self.max_command_age = 0        # the oldest command a healthy drive held, samples
        self.coasting_ticks = 0         # ticks in which some drive's command was too old to hold

    def tick(self, now_ns: int) -> None:
        """The timer fired at ``now_ns``."""
        if self.timer_ticks < self.tick_ns.size:
            self.tick_ns[self.timer_ticks] = now_ns
        self.timer_ticks += 1

    def latency(self, ns: int) -> None:
        """A command for the sample being stepped came ``ns`` after its state went out."""
        if self.latency_count < self.latency_ns.size:
            self.latency_ns[self.latency_count] = ns
            self.latency_count += 1

    def deadline(self, missed: bool) -> None:
        """A sample stepped: some healthy drive's command for it was missing (``missed``) or not."""
        if missed:
            self.deadline_misses += 1
            self._miss_run += 1
            self.misses_in_a_row_max = max(self.misses_in_a_row_max, self._miss_run)
        else:
            self._miss_run = 0

    def overrun(self) -> None:
        """A sample stepped in a period that had no tick (no state went out, nobody answered)."""
        self.overrun_periods += 1
        self.deadline(True)

    def held(self, command_age: int, all_fresh: bool) -> None:
        """A sample's commands as applied: the oldest a healthy drive held (samples), and
        whether every drive had one young enough to hold (else it coasted)."""
        self.max_command_age = max(self.max_command_age, command_age)
        if not all_fresh:
            self.coasting_ticks += 1

    def figures(self, ticks: int, period_ns: int) -> dict[str, Any]:
        """The summary's figures after ``ticks`` samples of ``period_ns``."""
        lat = self.latency_ns[:self.latency_count] / 1e3
        return {'timer_ticks': int(self.timer_ticks), 'overrun_periods': int(self.overrun_periods),
                'deadline_misses': self.deadline_misses, 'deadline_miss_ratio': self.deadline_misses / max(ticks, 1),
                'max_misses_in_a_row': self.misses_in_a_row_max, 'max_command_age_samples': self.max_command_age,
                'coasting_ticks': self.coasting_ticks,
                'latency_us': {'p50': float(np.percentile(lat, 50)) if lat.size else None,
                               'p99': float(np.percentile(lat, 99)) if lat.size else None,
                               'max': float(lat.max()) if lat.size else None},
                **period_figures(self.tick_ns[:min(self.timer_ticks, self.tick_ns.size)], period_ns)}
