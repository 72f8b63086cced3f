"""Smoke tests of ``dmp-handover bench``: the structure of bench.json and the table, not numbers.

Timing is never asserted (speed is for the benchmark itself, on a shared machine); what is
checked is what a user of bench.json relies on: every key it documents is there with a status,
its distribution, target and verdict; peers that are missing leave a note instead of failing;
and the latency analysis attributes each hand message to the first setpoint computed from it.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from dmp_handover import bench
from dmp_handover.benchmarks import peers, ros
from dmp_handover.benchmarks.timing import Stats

# Reduced settings: every section but the demo (whose graph run takes ~20 s; `bench --quick`
# in CI covers it), each with the fewest repeats that still exercise its code.
TINY = bench.BenchSettings(
    step_rounds=1,
    step_motion_steps=200,
    learn_rounds=1,
    learn_per_round=1,
    rollout_rounds=1,
    rollout_per_round=1,
    ik_calls=50,
    direct_cycles=50,
    rates_hz=(500.0,),
    rate_seconds=1.0,
    live_warmup_s=0.2,
    executors=("events",),
    evaluate_repeats=1,
    demo_repeats=1,
    rss_seconds=1.0,
    rss_warmup_s=0.2,
    sections=("step", "learn", "rollout", "ik", "live", "evaluate", "rss"),
)


def test_stats_convert_units_and_order_statistics():
    # 1..100 us in ns: median 50.5 us, p99 by linear interpolation 99.01 us
    samples_ns = np.arange(1, 101) * 1000
    s = Stats.of_ns(samples_ns, "us")
    assert s.median == pytest.approx(50.5)
    assert s.p99 == pytest.approx(99.01)
    assert (s.min, s.max, s.n, s.unit) == (1.0, 100.0, 100, "us")
    assert Stats.of([], "ms").n == 0


def _synthetic_run():
    """Two hands; cycles every 2 ms; the first cycle after each hand's arrival uses it."""
    ms = 1_000_000
    log = ros._Log(capacity=16)
    # hand A sent at 0.0 ms, arrives 0.1 ms; hand B sent 5.0 ms, arrives 5.2 ms
    sent = {111: 0, 222: 5 * ms}
    log.hand_stamp[:2] = [111, 222]
    log.hand_arrival[:2] = [int(0.1 * ms), int(5.2 * ms)]
    log.hands = 2
    # cycles start at 1, 3, 5, 7 ms, each 0.3 ms long; the ones at 1 and 3 ms use hand A,
    # the one at 5 ms still A (B arrives at 5.2), the one at 7 ms uses B
    starts = np.array([1, 3, 5, 7]) * ms
    log.tick_start[:4] = starts
    log.tick_end[:4] = starts + int(0.3 * ms)
    log.tick_stamp[:4] = [1001, 1003, 1005, 1007]
    log.tick_hand[:4] = [111, 111, 111, 222]
    log.ticks = 4
    # each setpoint arrives 0.05 ms after its cycle ends
    partner = SimpleNamespace(
        sent=sent,
        arrival_stamp=np.array([1001, 1003, 1005, 1007]),
        arrival=starts + int(0.35 * ms),
        arrivals=4,
    )
    return SimpleNamespace(log=log, partner=partner, rate_hz=500.0)


def test_latency_uses_first_setpoint_after_each_hand():
    lat = ros.latency(_synthetic_run())
    # hand A: sent 0, setpoint of the 1 ms cycle arrives at 1.35 ms; hand B: sent 5 ms,
    # first cycle using it starts at 7 ms, its setpoint arrives at 7.35 ms -> 2.35 ms
    assert lat["total"]["n"] == 2
    assert lat["total"]["min"] == pytest.approx(1350.0)
    assert lat["total"]["max"] == pytest.approx(2350.0)
    # the parts add up to the total for each message (here: the means)
    parts = ("transport_in", "wait_for_cycle", "cycle", "transport_out")
    assert sum(lat[p]["mean"] for p in parts) == pytest.approx(lat["total"]["mean"])
    assert lat["wait_for_cycle"]["max"] == pytest.approx(1800.0)  # B: 5.2 -> 7.0 ms


def test_bad_durations_are_refused(tmp_path):
    with pytest.raises(ValueError, match="rss_minutes"):
        bench.run_bench(tmp_path, quick=True, rss_minutes=0, settings=TINY)
    with pytest.raises(ValueError, match="sections"):
        bench.run_bench(tmp_path, quick=True, settings=bench.BenchSettings(sections=("nope",)))


def test_missing_peers_leave_a_note_and_empty_columns(tmp_path, monkeypatch):
    monkeypatch.setattr(peers, "missing", lambda: ["movement_primitives", "pydmps"])
    monkeypatch.setattr(peers, "versions", lambda: {"movement_primitives": None, "pydmps": None})
    settings = bench.BenchSettings(
        step_rounds=1, step_motion_steps=100, learn_rounds=1, learn_per_round=1,
        sections=("step", "learn"),
    )  # fmt: skip
    report = bench.run_bench(tmp_path, quick=True, settings=settings, echo=False)
    step = report["results"]["dmp_step_us"]
    assert step["status"] == "ok"
    assert step["peers"] == {}
    assert list(step["contenders"]) == ["ours"]
    assert any("movement_primitives" in n and "not installed" in n for n in report["notes"])
    # without peers the ratio part of the target is not required: met depends on ours only
    assert step["met"] in (True, False)


@pytest.mark.ros
def test_reduced_run_writes_every_key(tmp_path, capsys):
    report = bench.run_bench(tmp_path, quick=True, settings=TINY)
    written = json.loads((tmp_path / "bench.json").read_text())
    assert written["results"].keys() == report["results"].keys()
    assert list(written["results"]) == list(bench.KEYS)
    for key in ("cpu", "cores", "python", "versions"):
        assert key in written["machine"]
    for lib in ("numpy", "scipy", "pin", "rclpy"):
        assert written["machine"]["versions"][lib]
    assert len(written["load"]["start"]) == 3
    ran = {k for s in TINY.sections for k in bench.SECTION_KEYS[s]}
    for key, result in written["results"].items():
        assert result["target"] == bench.TARGETS[key]
        if key in ran:
            assert result["status"] == "ok", (key, result.get("error"))
            assert result["median"] is not None and result["unit"]
            assert result["met"] in (True, False)
        else:
            assert result["status"] == "skipped"
            assert result["met"] is None
    if not peers.missing():
        for key in ("dmp_step_us", "dmp_learn_ms", "rollout_1000_ms"):
            mp = written["results"][key]["peers"]["movement_primitives"]
            assert mp["ratio"] > 0 and mp["fastest"].startswith("movement_primitives")
    # the live run's latency has its parts; the callback alone has its breakdown
    latency = written["results"]["latency_us"]["by_run"]["events@500"]
    assert set(latency) >= {"total", "transport_in", "wait_for_cycle", "cycle", "transport_out"}
    direct = written["results"]["cycle_us"]["direct"]["exact_periods"]
    assert direct["state_at_end"] == "running"
    assert {"dmp_step", "ik_solve"} <= set(direct["parts_us"])
    # the table: printed and written, one row per key
    table = (tmp_path / "bench.txt").read_text()
    assert table.strip() in capsys.readouterr().out
    rows = {line.split()[0] for line in table.splitlines()[2:] if line and line[0] != " "}
    assert set(bench.KEYS) <= rows
