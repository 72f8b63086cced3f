"""Timing and machine helpers of the benchmarks: per-call samples, medians, p99, RSS, load.

Every figure is a distribution, not a mean: each call is timed on its own with
``time.perf_counter_ns`` (the median is robust to the other engineers' processes that share
this machine; the p99 shows their interference and our own spikes).
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import resource
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

#: Divisors from nanoseconds to each unit of bench.json.
UNITS_NS = {"ns": 1.0, "us": 1e3, "ms": 1e6, "s": 1e9}


@dataclass(frozen=True)
class Stats:
    """Median, p99 and the extremes of a sample, in ``unit``."""

    median: float
    p99: float
    mean: float
    min: float
    max: float
    n: int
    unit: str

    @classmethod
    def of(cls, samples: Sequence[float] | np.ndarray, unit: str) -> Stats:
        """Statistics of ``samples`` already expressed in ``unit``."""
        a = np.asarray(samples, dtype=float)
        if a.size == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, 0, unit)
        return cls(
            median=float(np.median(a)),
            p99=float(np.percentile(a, 99)),
            mean=float(a.mean()),
            min=float(a.min()),
            max=float(a.max()),
            n=int(a.size),
            unit=unit,
        )

    @classmethod
    def of_ns(cls, samples_ns: Sequence[float] | np.ndarray, unit: str) -> Stats:
        """Statistics of nanosecond samples, converted to ``unit`` (``us``, ``ms``, ...)."""
        return cls.of(np.asarray(samples_ns, dtype=float) / UNITS_NS[unit], unit)

    def as_dict(self, digits: int = 4) -> dict[str, float | int | str]:
        """JSON-ready, rounded to ``digits`` significant digits."""
        out: dict[str, float | int | str] = {}
        for key, value in asdict(self).items():
            out[key] = _round(value, digits) if isinstance(value, float) else value
        return out


def _round(value: float, digits: int) -> float:
    if not np.isfinite(value) or value == 0.0:
        return float(value) if np.isfinite(value) else None  # type: ignore[return-value]
    return float(f"{value:.{digits}g}")


def time_calls(call: Callable[[], object], count: int) -> np.ndarray:
    """Run ``call`` ``count`` times; the duration of each, ns (int64)."""
    out = np.empty(count, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(count):
        start = clock()
        call()
        out[i] = clock() - start
    return out


def timer_overhead_ns(count: int = 20_000) -> float:
    """Median cost of the timing itself (two clock reads and a no-op call), ns."""
    return float(np.median(time_calls(lambda: None, count)))


def interleaved(
    calls: dict[str, Callable[[int], np.ndarray]], rounds: int
) -> dict[str, np.ndarray]:
    """Alternate the contenders ``rounds`` times; concatenate each one's samples.

    ``calls[name](round_index)`` times one batch and returns its samples. Alternating short
    batches exposes every contender to the same background load, so their ratio is fair on a
    shared machine even when the absolute figures drift.
    """
    samples: dict[str, list[np.ndarray]] = {name: [] for name in calls}
    for r in range(rounds):
        for name, batch in calls.items():
            samples[name].append(np.asarray(batch(r)))
    return {name: np.concatenate(parts) for name, parts in samples.items()}


def rss_mb() -> float:
    """Resident set size of this process now, MB (from /proc; ru_maxrss elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def load_average() -> list[float]:
    """``os.getloadavg()``: runnable processes over 1, 5, 15 minutes."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def package_version(name: str) -> str | None:
    """The installed version of a distribution, or None."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine_info() -> dict[str, object]:
    """CPU, cores, OS, Python and the versions of the libraries the figures depend on."""
    versions = {
        name: package_version(dist)
        for name, dist in (
            ("numpy", "numpy"),
            ("scipy", "scipy"),
            ("pin", "pin"),
            ("ruckig", "ruckig"),
            ("rclpy", "ros-jazzy-rclpy"),
            ("dmp_handover", "dmp_handover"),
            ("movement_primitives", "movement_primitives"),
            ("pydmps", "pydmps"),
        )
    }
    try:
        blas = _blas_info()
    except Exception:  # noqa: BLE001 - informative only
        blas = None
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "versions": versions,
        "blas": blas,
        "env": {
            k: os.environ[k]
            for k in (
                "OPENBLAS_CORETYPE",
                "OPENBLAS_L2_SIZE",
                "OPENBLAS_NUM_THREADS",
                "OMP_NUM_THREADS",
                "RMW_IMPLEMENTATION",
            )
            if k in os.environ
        },
    }


def _blas_info() -> str | None:
    config = np.show_config(mode="dicts")
    blas = config.get("Build Dependencies", {}).get("blas", {})
    name = blas.get("name")
    return f"{name} {blas.get('version', '')}".strip() if name else None
