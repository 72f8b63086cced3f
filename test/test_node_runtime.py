"""The nodes' shared runtime helpers (no ROS graph needed)."""

import time

import pytest

from dmp_handover.nodes._runtime import ThrottledLog


class RecordingLogger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str) -> None:
        self.lines.append(("info", message))

    def warning(self, message: str) -> None:
        self.lines.append(("warning", message))

    def error(self, message: str) -> None:
        self.lines.append(("error", message))


def test_throttled_log_passes_one_message_per_kind_and_period():
    logger = RecordingLogger()
    log = ThrottledLog(logger, period_s=0.2)
    for k in range(50):  # the same kind with changing values: once
        log.warning(f"control cycle late by {k * 0.1:.1f} ms: dt clamped")
    log.warning("hand [0.9, 0.1, 0.3] outside the workspace")  # another kind: passes
    log.error("lwr/joint_trajectory refused: 'q' missing")
    assert [level for level, _ in logger.lines] == ["warning", "warning", "error"]
    assert logger.lines[0][1] == "control cycle late by 0.0 ms: dt clamped"
    time.sleep(0.25)  # after the period the kind passes again
    log.warning("control cycle late by 9.9 ms: dt clamped")
    assert logger.lines[-1] == ("warning", "control cycle late by 9.9 ms: dt clamped")


def test_rate_monitor_keeps_the_latest_periods_in_a_fixed_ring():
    import numpy as np

    from dmp_handover.nodes.dmp_node import RateMonitor

    class SmallRing(RateMonitor):
        MAX_PERIODS = 8

    rate = SmallRing()
    times = np.cumsum(np.r_[0.0, np.full(20, 0.002), [0.010], np.full(5, 0.002)])
    for k, t in enumerate(times):
        rate.record(float(t), late=k == 21)
    stats = rate.statistics()
    assert stats["cycles"] == len(times) and stats["late_cycles"] == 1
    # the ring holds the last 8 periods: 2 ms ones and the 10 ms one
    assert stats["period_max_s"] == pytest.approx(0.010, abs=1e-12)  # differences of sums
    assert stats["period_p50_s"] == pytest.approx(0.002, abs=1e-12)
    assert stats["rate_node_clock_hz"] == pytest.approx((len(times) - 1) / (times[-1] - times[0]))
    rate.reset()
    assert rate.statistics()["cycles"] == 0 and rate.statistics()["period_max_s"] == 0.0
