"""The rate a control loop holds: cycles, late cycles, periods on the node and wall clocks."""

from __future__ import annotations

import time
from array import array

import numpy as np


class RateMonitor:
    """Counts control cycles and late cycles; the rate actually held on node and wall clocks."""

    #: Periods kept for the percentiles, the latest ones (a minute at 500 Hz is 30 000).
    MAX_PERIODS = 100_000

    def __init__(self) -> None:
        # raw doubles allocated once (800 kB): the memory does not grow as they fill
        self._periods = array("d", bytes(8 * self.MAX_PERIODS))
        self.reset()

    def reset(self) -> None:
        """Forget every cycle (a new motion)."""
        self.cycles = 0
        self.late_cycles = 0
        self._first_node_s: float | None = None
        self._last_node_s = 0.0
        self._first_wall_s = 0.0
        self._last_wall_s = 0.0
        self._period_count = 0  # periods recorded; the ring holds the last MAX_PERIODS

    def record(self, node_time_s: float, late: bool) -> None:
        """One cycle at ``node_time_s`` (s, node clock); ``late``: its period was too long."""
        wall = time.perf_counter()
        if self._first_node_s is None:
            self._first_node_s, self._first_wall_s = node_time_s, wall
        else:
            self._periods[self._period_count % self.MAX_PERIODS] = node_time_s - self._last_node_s
            self._period_count += 1
        self._last_node_s, self._last_wall_s = node_time_s, wall
        self.cycles += 1
        self.late_cycles += int(late)

    def statistics(self) -> dict[str, float | int]:
        """Cycles, late cycles, mean rates over node and wall time (Hz), period percentiles (s)."""
        span_node = self._last_node_s - (self._first_node_s or 0.0)
        span_wall = self._last_wall_s - self._first_wall_s
        intervals = max(self.cycles - 1, 0)
        kept = min(self._period_count, self.MAX_PERIODS)
        periods = np.frombuffer(self._periods, count=kept).copy() if kept else np.zeros(1)
        return {
            "cycles": self.cycles,
            "late_cycles": self.late_cycles,
            "rate_node_clock_hz": intervals / span_node if span_node > 0 else 0.0,
            "rate_wall_clock_hz": intervals / span_wall if span_wall > 0 else 0.0,
            "period_p50_s": float(np.percentile(periods, 50)),
            "period_p99_s": float(np.percentile(periods, 99)),
            "period_max_s": float(periods.max()),
        }
