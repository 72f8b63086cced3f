"""The rate a control loop holds: cycles, late cycles, periods on the node and wall clocks,
and where the loop's CPU time goes."""

from __future__ import annotations

import time
from array import array
from pathlib import Path

import numpy as np

#: The name under which :class:`CpuLedger` reports the loop thread's time waiting for a CPU.
WAITING = "waiting for a CPU"
#: How :meth:`CpuLedger.per_cycle_summary` begins.
SUMMARY_PREFIX = "CPU per cycle (us): "
#: This thread's scheduler statistics (Linux): time on a CPU, time runnable but waiting, ns.
_THREAD_SCHEDSTAT = Path("/proc/thread-self/schedstat")


def _thread_wait_ns() -> int | None:
    """How long this thread has waited for a CPU while runnable (ns; None: not Linux)."""
    try:
        return int(_THREAD_SCHEDSTAT.read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return None


class CpuLedger:
    """Where a control loop's CPU time goes over one motion: the loop thread's CPU time
    (``time.thread_time``) by what it was spent on, the rest of that thread's (the executor,
    other callbacks), the process's other threads (a ROS middleware's receive and send threads)
    and the time the loop thread waited for a CPU while it had work (Linux).

    The loop marks where a piece of work starts (:meth:`start`) and ends (:meth:`lap`, which
    also starts the next piece); each mark reads the thread's CPU clock once (about a
    microsecond). Every call must come from the loop's thread (one single-threaded executor
    runs every callback of the node).
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Start counting anew (a new motion)."""
        self.spent_ns: dict[str, int] = {}
        self._mark_ns = time.thread_time_ns()
        self._thread_start_ns = self._mark_ns
        self._process_start_ns = time.process_time_ns()
        self._wait_start_ns = _thread_wait_ns()

    def start(self) -> None:
        """A piece of work starts now."""
        self._mark_ns = time.thread_time_ns()

    def lap(self, name: str) -> None:
        """The piece of work since the last mark was ``name`` (words, no comma: the summary
        separates the pieces with commas); the next one starts now."""
        now = time.thread_time_ns()
        self.spent_ns[name] = self.spent_ns.get(name, 0) + now - self._mark_ns
        self._mark_ns = now

    def totals_s(self) -> dict[str, float]:
        """CPU seconds since :meth:`reset`: each piece of work by name, ``executor`` (the rest
        of the loop thread's), ``other threads`` (the process's but the loop thread's) and,
        where the system says, ``waiting for a CPU`` (wall time, not CPU time)."""
        thread_ns = time.thread_time_ns() - self._thread_start_ns
        process_ns = time.process_time_ns() - self._process_start_ns
        out = {name: ns * 1e-9 for name, ns in self.spent_ns.items()}
        out["executor"] = max(0, thread_ns - sum(self.spent_ns.values())) * 1e-9
        out["other threads"] = max(0, process_ns - thread_ns) * 1e-9
        wait_ns = _thread_wait_ns()
        if wait_ns is not None and self._wait_start_ns is not None:
            out[WAITING] = (wait_ns - self._wait_start_ns) * 1e-9
        return out

    def per_cycle_summary(self, cycles: int) -> str:
        """``CPU per cycle (us): name N, ...`` over ``cycles`` cycles (the totals of
        :meth:`totals_s`, largest first, then the waiting)."""
        totals = self.totals_s()
        waiting = totals.pop(WAITING, None)
        parts = [f"{name} {seconds * 1e6 / max(cycles, 1):.0f}"
                 for name, seconds in sorted(totals.items(), key=lambda item: -item[1])]
        if waiting is not None:
            parts.append(f"{WAITING} {waiting * 1e6 / max(cycles, 1):.0f}")
        return SUMMARY_PREFIX + ", ".join(parts)


def parse_per_cycle_summary(text: str) -> dict[str, float] | None:
    """The microseconds per cycle by name from a line (a log's) that ends with
    :meth:`CpuLedger.per_cycle_summary`; None where it has none."""
    _, found, parts = text.rpartition(SUMMARY_PREFIX)
    if not found:
        return None
    return {name: float(value) for name, _, value in
            (part.rpartition(" ") for part in parts.strip().split(", "))}  # fmt: skip


class RateMonitor:
    """Counts control cycles and late cycles; the rate actually held on node and wall clocks.

    :attr:`cpu` (a :class:`CpuLedger`) counts where the loop's CPU time goes over the same
    motion."""

    #: Periods kept for the percentiles, the latest ones (a minute at 500 Hz is 30 000).
    MAX_PERIODS = 100_000

    def __init__(self) -> None:
        # raw doubles allocated once (800 kB): the memory does not grow as they fill
        self._periods = array("d", bytes(8 * self.MAX_PERIODS))
        self.cpu = CpuLedger()
        self.reset()

    def reset(self) -> None:
        """Forget every cycle (a new motion), and the CPU time counted (:attr:`cpu`)."""
        self.cpu.reset()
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
