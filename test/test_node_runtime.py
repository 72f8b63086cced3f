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


def _burn(seconds: float) -> None:
    """Spend ``seconds`` of this thread's CPU time."""
    deadline = time.thread_time() + seconds
    while time.thread_time() < deadline:
        pass


def test_cpu_ledger_puts_each_piece_of_work_under_its_name():
    """The loop's CPU per cycle in the rate summary: what a lap measured is its piece of work,
    what no lap measured is the executor's, and CPU burnt on another thread is the other
    threads'. Thread CPU clocks count in scheduler ticks at worst (10 ms)."""
    import threading

    from dmp_handover.control import CpuLedger

    tick = 0.01
    ledger = CpuLedger()
    ledger.start()
    _burn(0.05)
    ledger.lap("DMP and IK")
    _burn(0.03)  # unmarked: the executor's
    ledger.start()
    _burn(0.02)
    ledger.lap("publishing")
    worker = threading.Thread(target=_burn, args=(0.05,))
    worker.start()
    worker.join()
    totals = ledger.totals_s()
    assert totals["DMP and IK"] == pytest.approx(0.05, abs=tick)
    assert totals["publishing"] == pytest.approx(0.02, abs=tick)
    assert totals["executor"] == pytest.approx(0.03, abs=tick)
    assert totals["other threads"] >= 0.05 - tick
    assert totals.get("waiting for a CPU", 0.0) >= 0.0
    line = ledger.per_cycle_summary(10)  # per cycle, largest first, in microseconds
    assert line.startswith("CPU per cycle (us): ")
    names = [part.rsplit(" ", 1)[0] for part in line.removeprefix("CPU per cycle (us): ")
             .split(", ")]  # fmt: skip
    assert names[0] in ("DMP and IK", "other threads")
    assert f"publishing {totals['publishing'] * 1e5:.0f}" in line
    ledger.reset()
    assert ledger.totals_s()["executor"] < tick
    assert "DMP and IK" not in ledger.totals_s()


def test_the_per_cycle_summary_reads_back_from_a_log_line():
    """The real-time bench reads dmp_node's log line back: every piece, the executor, the
    other threads and the waiting, at the microseconds per cycle the line printed."""
    from dmp_handover.control.rate import CpuLedger, parse_per_cycle_summary

    ledger = CpuLedger()
    ledger.start()
    _burn(0.02)
    ledger.lap("rest of the tick")
    summary = ledger.per_cycle_summary(4)
    line = f"[INFO] [1.0] [dmp_node]: control loop: 5 cycles at 500.0 Hz ...; {summary}"
    parsed = parse_per_cycle_summary(line)
    expected = {name: round(seconds * 1e6 / 4) for name, seconds in ledger.totals_s().items()}
    assert set(parsed) == set(expected) and "rest of the tick" in parsed
    assert parsed["rest of the tick"] == expected["rest of the tick"]  # laps do not move
    assert parse_per_cycle_summary("control loop: 5 cycles at 500.0 Hz, 0 late") is None
