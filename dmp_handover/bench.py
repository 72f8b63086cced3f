"""``dmp-handover bench``: the benchmark suite (peers and the real-time budget).

Prints a table (key, median, p99, target, met, the peers and our speed-up over them) and writes
``DIR/bench.json`` (every figure with its distribution, the machine, the library versions and
the load average before and after) and ``DIR/bench.txt`` (the table).

Figures (see ``docs/performance.md`` for the definitions and the profile):

=====================  ==================================================================
``dmp_step_us``        one online step of a 3-D decoupled DMP with kv and a moving goal
``dmp_learn_ms``       ``DMP.learn`` on the 1000-sample demonstration
``rollout_1000_ms``    a 1000-step rollout with a time-varying goal
``ik_step_us``         one warm-started IK call along a smooth path (palm task, 500 Hz)
``cycle_us``           dmp_node's whole control cycle (goal, step, IK, envelope, publish)
``rate_held_hz``       the rate dmp_node holds asked for 500 Hz and 1 kHz, and late cycles
``latency_us``         ``human/hand`` published -> ``lwr/joint_trajectory`` received
``evaluate_speed_x``   recorded seconds per wall second of ``evaluate``
``demo_speed_x``       the same for ``demo`` (deterministic replay)
``rss_growth_mb``      dmp_node's memory growth over a run at 500 Hz
=====================  ==================================================================

The peers (movement_primitives 0.9.1, pydmps 0.2) are the ``bench`` extra; without them their
columns are empty and a note says so. Numbers on a shared machine are noisy: medians over many
repeats, and the load average is recorded with them.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from dmp_handover.benchmarks import peers
from dmp_handover.benchmarks.timing import load_average, machine_info, timer_overhead_ns

#: Every key of bench.json's ``results``, in table order.
KEYS = (
    "dmp_step_us",
    "dmp_learn_ms",
    "rollout_1000_ms",
    "ik_step_us",
    "cycle_us",
    "rate_held_hz",
    "latency_us",
    "evaluate_speed_x",
    "demo_speed_x",
    "rss_growth_mb",
)

#: The project's speed targets, as printed.
TARGETS = {
    "dmp_step_us": "median <= 2 us, >= 5x movement_primitives",
    "dmp_learn_ms": "median <= 1 ms, >= 5x movement_primitives",
    "rollout_1000_ms": "median <= 2 ms",
    "ik_step_us": "median <= 30 us",
    "cycle_us": "p99 <= 300 us",
    "rate_held_hz": "500 Hz with < 0.5 % late",
    "latency_us": "p50 <= 300 us, p99 <= 1 ms",
    "evaluate_speed_x": ">= 200x",
    "demo_speed_x": ">= 5x",
    "rss_growth_mb": "< 5 MB",
}

#: Sections of the run (each fills one or more keys).
SECTIONS = ("step", "learn", "rollout", "ik", "live", "evaluate", "demo", "rss")
SECTION_KEYS = {
    "step": ("dmp_step_us",),
    "learn": ("dmp_learn_ms",),
    "rollout": ("rollout_1000_ms",),
    "ik": ("ik_step_us",),
    "live": ("cycle_us", "rate_held_hz", "latency_us"),
    "evaluate": ("evaluate_speed_x",),
    "demo": ("demo_speed_x",),
    "rss": ("rss_growth_mb",),
}


@dataclass(frozen=True)
class BenchSettings:
    """Repeats and durations of one run (``normal()`` or ``quick()``, or your own)."""

    step_rounds: int = 10  # motions of core.MOTION_STEPS steps per contender
    step_motion_steps: int = 2000
    learn_rounds: int = 10
    learn_per_round: int = 10
    rollout_rounds: int = 10
    rollout_per_round: int = 20
    ik_calls: int = 20_000
    direct_cycles: int = 5000  # dmp_node's control callback on a simulated clock
    rates_hz: tuple[float, ...] = (500.0, 1000.0)
    rate_seconds: float = 60.0
    live_warmup_s: float = 1.0  # spun after the motion starts, before recording
    executors: tuple[str, ...] = ("single_threaded", "events")
    evaluate_repeats: int = 5
    demo_repeats: int = 3
    rss_seconds: float = 600.0
    rss_warmup_s: float = 5.0
    sections: tuple[str, ...] = SECTIONS
    #: BLAS threads during the run (threadpoolctl): 1 keeps the many small matrix products of
    #: every contender off the second core, which the other processes of a shared machine
    #: also want (multi-threaded OpenBLAS then stalls: movement_primitives' imitate ran 10x
    #: slower in the median); None leaves the library's default.
    blas_threads: int | None = 1

    @classmethod
    def normal(cls, rss_minutes: float = 10.0) -> BenchSettings:
        """The full run (about 20 min, 10 of them the memory run)."""
        return cls(rss_seconds=60.0 * rss_minutes)

    @classmethod
    def quick(cls) -> BenchSettings:
        """The CI run (about 2 min): fewer repeats, 5 s rate runs, a 30 s memory run."""
        return cls(
            step_rounds=2,
            learn_rounds=3,
            learn_per_round=3,
            rollout_rounds=3,
            rollout_per_round=5,
            ik_calls=2000,
            direct_cycles=1000,
            rate_seconds=5.0,
            evaluate_repeats=1,
            demo_repeats=1,
            rss_seconds=30.0,
        )


# ------------------------------------------------------------------------------ sections
def _section_step(s: BenchSettings, results: dict, data) -> None:
    from dmp_handover.benchmarks import core

    out = core.bench_step(data, s.step_rounds, s.step_motion_steps)
    results["dmp_step_us"] = _with_peers(out, "us")


def _section_learn(s: BenchSettings, results: dict, data) -> None:
    from dmp_handover.benchmarks import core

    results["dmp_learn_ms"] = _with_peers(
        core.bench_learn(data, s.learn_rounds, s.learn_per_round), "ms"
    )


def _section_rollout(s: BenchSettings, results: dict, data) -> None:
    from dmp_handover.benchmarks import core

    results["rollout_1000_ms"] = _with_peers(
        core.bench_rollout(data, s.rollout_rounds, s.rollout_per_round), "ms"
    )


def _node_orientation() -> str:
    """The IK task dmp_node runs by default (its ``orientation`` parameter), as a bench mode."""
    try:
        from dmp_handover.nodes.dmp_node import PARAMETERS
    except ImportError:
        return "palm"
    default = next((p.default for p in PARAMETERS if p.name == "orientation"), "palm")
    return {"free": "position", "palm": "palm", "full": "full"}.get(default, "palm")


def _section_ik(s: BenchSettings, results: dict, data) -> None:
    from dmp_handover.benchmarks import core

    modes = core.bench_ik(s.ik_calls)
    task = _node_orientation()
    head = modes[task]
    results["ik_step_us"] = {
        "median": head["median"],
        "p99": head["p99"],
        "unit": "us",
        "task": f"{task} (dmp_node's default orientation)",
        "modes": modes,
    }


def _section_live(s: BenchSettings, results: dict, data) -> None:
    from dmp_handover.benchmarks import ros

    direct = {}
    for label, jitter in (("exact_periods", 0.0), ("jitter_50us", 5e-5)):
        _progress(f"live: dmp_node control callback alone, {s.direct_cycles} cycles, {label}")
        direct[label] = ros.direct_cycles(s.direct_cycles, s.rates_hz[0], jitter, breakdown=True)
    runs: dict[str, dict[str, dict]] = {}
    for executor in s.executors:
        for rate in s.rates_hz:
            _progress(f"live: dmp_node at {rate:g} Hz, {executor} executor, {s.rate_seconds:g} s")
            runs.setdefault(executor, {})[f"{rate:g}"] = ros.live_run(
                rate, s.rate_seconds, executor, warmup_s=s.live_warmup_s
            )
    # the headline is the executor dmp_node's executable runs (rclpy's EventsExecutor)
    headline_executor = "events" if "events" in runs else next(iter(runs))
    base_rate = f"{s.rates_hz[0]:g}"
    head = runs[headline_executor][base_rate]
    results["cycle_us"] = {
        "median": head["cycle_us"]["median"],
        "p99": head["cycle_us"]["p99"],
        "unit": "us",
        "rate_hz": s.rates_hz[0],
        "executor": headline_executor,
        "by_run": {f"{e}@{r}": run["cycle_us"] for e, rr in runs.items() for r, run in rr.items()},
        "direct": direct,
    }
    results["rate_held_hz"] = {
        "median": head["held_hz"],
        "p99": None,
        "unit": "Hz",
        "requested_hz": s.rates_hz[0],
        "late_share_pct": head["late_share_pct"],
        "executor": headline_executor,
        "late_definition": f"interval > {ros.LATE_FACTOR} periods",
        "seconds": s.rate_seconds,
        "by_run": {
            f"{e}@{r}": {
                k: run[k]
                for k in (
                    "requested_hz",
                    "held_hz",
                    "cycles",
                    "late_cycles",
                    "late_share_pct",
                    "interval_ms",
                    "node_rate_monitor",
                )
            }
            for e, rr in runs.items()
            for r, run in rr.items()
        },
    }
    results["latency_us"] = {
        "median": head["latency_us"]["total"]["median"],
        "p99": head["latency_us"]["total"]["p99"],
        "unit": "us",
        "rate_hz": s.rates_hz[0],
        "executor": headline_executor,
        "by_run": {
            f"{e}@{r}": run["latency_us"] for e, rr in runs.items() for r, run in rr.items()
        },
    }


def _speed_result(out: dict) -> dict:
    """A pipeline's speed over real time: the median run, and the slowest in the p99 column."""
    speed = out["speed_x"]
    return {"median": speed["median"], "p99": speed["min"], "unit": "x",
            "p99_is": "slowest run", **out}  # fmt: skip


def _section_evaluate(s: BenchSettings, results: dict, data) -> None:
    from dmp_handover.benchmarks import pipelines

    results["evaluate_speed_x"] = _speed_result(pipelines.bench_evaluate(s.evaluate_repeats))


def _section_demo(s: BenchSettings, results: dict, data) -> None:
    from dmp_handover.benchmarks import pipelines

    results["demo_speed_x"] = _speed_result(pipelines.bench_demo(s.demo_repeats))


def _section_rss(s: BenchSettings, results: dict, data) -> None:
    from dmp_handover.benchmarks import ros

    _progress(f"rss: dmp_node at 500 Hz for {s.rss_seconds:g} s")
    out = ros.rss_run_in_subprocess(s.rss_seconds, warmup_s=s.rss_warmup_s)
    results["rss_growth_mb"] = {"median": out["growth_mb"], "p99": None, "unit": "MB", **out}


_SECTION_FUNCTIONS: dict[str, Callable[[BenchSettings, dict, Any], None]] = {
    "step": _section_step,
    "learn": _section_learn,
    "rollout": _section_rollout,
    "ik": _section_ik,
    "live": _section_live,
    "evaluate": _section_evaluate,
    "demo": _section_demo,
    "rss": _section_rss,
}


@contextlib.contextmanager
def _blas_threads(limit: int | None):
    """Limit the BLAS thread pools for the block (no-op without threadpoolctl or a limit)."""
    if limit is None:
        yield
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield
        return
    with threadpool_limits(limits=limit, user_api="blas"):
        yield


def _blas_description(limit: int | None) -> str:
    try:
        import threadpoolctl  # noqa: F401
    except ImportError:
        return "library default (threadpoolctl not installed)"
    return "library default" if limit is None else f"{limit} (threadpoolctl)"


def _with_peers(out: dict, unit: str) -> dict:
    ours = out["contenders"]["ours"]
    return {
        "median": ours["median"],
        "p99": ours["p99"],
        "unit": unit,
        "peers": out["peers"],
        "contenders": out["contenders"],
    }


# --------------------------------------------------------------------------------- targets
def _met(key: str, r: dict) -> bool | None:
    """Whether a result meets its target (None: not measured)."""
    if r.get("status") != "ok":
        return None
    median, p99 = r.get("median"), r.get("p99")
    mp_ratio = r.get("peers", {}).get("movement_primitives", {}).get("ratio")
    checks = {
        "dmp_step_us": lambda: median <= 2.0 and (mp_ratio is None or mp_ratio >= 5.0),
        "dmp_learn_ms": lambda: median <= 1.0 and (mp_ratio is None or mp_ratio >= 5.0),
        "rollout_1000_ms": lambda: median <= 2.0,
        "ik_step_us": lambda: median <= 30.0,
        "cycle_us": lambda: p99 <= 300.0,
        "rate_held_hz": lambda: median >= 0.995 * r["requested_hz"] and r["late_share_pct"] < 0.5,
        "latency_us": lambda: median <= 300.0 and p99 <= 1000.0,
        "evaluate_speed_x": lambda: median >= 200.0,
        "demo_speed_x": lambda: median >= 5.0,
        "rss_growth_mb": lambda: median < 5.0,
    }
    try:
        return bool(checks[key]())
    except (TypeError, KeyError):
        return None


# ----------------------------------------------------------------------------------- table
def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


def format_table(report: dict) -> str:
    """The table of a bench report: one row per key, peers and speed-ups at the right."""
    header = ["key", "median", "p99", "target", "met", "movement_primitives", "pydmps"]
    rows = [header]
    for key in KEYS:
        r = report["results"].get(key, {"status": "skipped"})
        status = r.get("status", "ok")
        if status != "ok":
            rows.append([key, status, "", TARGETS[key], "-", "", ""])
            continue
        p99 = r.get("p99")
        if key == "rate_held_hz":
            p99_text = f"late {_fmt(r.get('late_share_pct'))} %"
        elif key == "rss_growth_mb":
            p99_text = f"{_fmt(r.get('seconds'))} s run"
        elif key in ("evaluate_speed_x", "demo_speed_x"):
            p99_text = f"min {_fmt(p99)}"
        else:
            p99_text = _fmt(p99)
        met = r.get("met")
        peer_cells = []
        for peer in ("movement_primitives", "pydmps"):
            p = r.get("peers", {}).get(peer)
            peer_cells.append(
                f"{_fmt(p['median'])} ({_fmt(p['ratio'])}x, min {_fmt(p.get('ratio_min'))}x)"
                if p
                else ""
            )
        rows.append(
            [
                key,
                f"{_fmt(r.get('median'))} {r.get('unit', '')}".strip(),
                p99_text,
                TARGETS[key],
                {True: "yes", False: "NO", None: "-"}[met],
                *peer_cells,
            ]
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        for row in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    extra = _extra_lines(report)
    return "\n".join(lines + extra)


def _extra_lines(report: dict) -> list[str]:
    res = report["results"]
    lines = []
    live = res.get("rate_held_hz", {})
    for name, run in live.get("by_run", {}).items():
        lines.append(
            f"  rate {name}: held {_fmt(run['held_hz'])} Hz, late "
            f"{_fmt(run['late_share_pct'])} %, interval p99 "
            f"{_fmt(run['interval_ms']['p99'])} ms"
        )
    for name, cyc in res.get("cycle_us", {}).get("by_run", {}).items():
        lines.append(f"  cycle {name}: median {_fmt(cyc['median'])} us, p99 {_fmt(cyc['p99'])} us")
    for name, cyc in res.get("cycle_us", {}).get("direct", {}).items():
        parts = ", ".join(f"{p} {_fmt(v['median'])}" for p, v in cyc.get("parts_us", {}).items())
        lines.append(
            f"  cycle alone ({name}): median {_fmt(cyc['median'])} us, p99 "
            f"{_fmt(cyc['p99'])} us; parts (median us): {parts}"
        )
    for name, lat in res.get("latency_us", {}).get("by_run", {}).items():
        lines.append(
            f"  latency {name}: total p50 {_fmt(lat['total']['median'])} / p99 "
            f"{_fmt(lat['total']['p99'])} us; without the wait for the cycle p50 "
            f"{_fmt(lat['excluding_wait']['median'])} / p99 "
            f"{_fmt(lat['excluding_wait']['p99'])} us"
        )
    modes = res.get("ik_step_us", {}).get("modes", {})
    if modes:
        lines.append(
            "  ik: "
            + ", ".join(
                f"{m} {_fmt(v['median'])} us (p99 {_fmt(v['p99'])})" for m, v in modes.items()
            )
        )
    head = [
        f"load average {report['load']['start']} -> {report['load']['end']} on "
        f"{report['machine']['cores']} cores ({report['machine']['cpu']}); "
        f"{'quick' if report['quick'] else 'normal'} run, {report['wall_s']:.0f} s"
    ]
    notes = [f"  note: {n}" for n in report["notes"]]
    return ["", *head, *lines, *notes] if lines or notes else ["", *head]


# ------------------------------------------------------------------------------------ run
def _progress(message: str) -> None:
    print(f"bench: {message}", file=sys.stderr, flush=True)


def run_bench(
    out_dir: Path,
    quick: bool,
    *,
    rss_minutes: float | None = None,
    rate_seconds: float | None = None,
    settings: BenchSettings | None = None,
    echo: bool = True,
) -> dict:
    """Run the benchmarks, print the table, write ``out_dir/bench.json`` and ``bench.txt``.

    Parameters
    ----------
    out_dir : Path
        Output directory (created).
    quick : bool
        The CI settings (:meth:`BenchSettings.quick`, about 2 minutes) instead of the full run.
    rss_minutes, rate_seconds : float, optional
        Override the duration of the memory run (normal default 10 min, quick 0.5 min) and of
        each rate run (normal 60 s, quick 5 s).
    settings : BenchSettings, optional
        Everything explicitly (then ``quick`` only labels the report).
    echo : bool
        Print the table on stdout.

    Returns
    -------
    dict
        The report written to bench.json: ``machine``, ``load``, ``inputs``, ``peers``,
        ``results`` (one entry per key of :data:`KEYS`, each with ``status``, ``median``,
        ``p99``, ``unit``, ``target``, ``met`` and the details), ``notes``.

    Raises
    ------
    ValueError
        A negative or zero duration, or an unknown section in ``settings``.
    """
    if settings is None:
        settings = BenchSettings.quick() if quick else BenchSettings.normal()
    if rss_minutes is not None:
        if not rss_minutes > 0:
            raise ValueError(f"rss_minutes must be > 0, got {rss_minutes!r}")
        settings = replace(settings, rss_seconds=60.0 * float(rss_minutes))
    if rate_seconds is not None:
        if not rate_seconds > 0:
            raise ValueError(f"rate_seconds must be > 0, got {rate_seconds!r}")
        settings = replace(settings, rate_seconds=float(rate_seconds))
    unknown = set(settings.sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"settings.sections: unknown {sorted(unknown)} (known: {SECTIONS})")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    from dmp_handover.benchmarks import core

    started = time.perf_counter()
    load_start = load_average()
    notes: list[str] = []
    absent = peers.missing()
    if absent:
        notes.append(
            f"peer(s) not installed, columns empty: {', '.join(absent)} "
            "(pip install 'dmp_handover[bench]' or -r requirements-bench.txt)"
        )
    data = core.inputs()
    results: dict[str, dict] = {}
    partial = out_dir / "bench.partial.json"
    for section in SECTIONS:
        keys = SECTION_KEYS[section]
        if section not in settings.sections:
            for key in keys:
                results[key] = {"status": "skipped"}
            continue
        _progress(section)
        t0 = time.perf_counter()
        try:
            with _blas_threads(settings.blas_threads):
                _SECTION_FUNCTIONS[section](settings, results, data)
            for key in keys:
                results[key]["status"] = "ok"
        except Exception as exc:  # noqa: BLE001 - one failing section must not lose the rest
            message = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            notes.append(f"{section} failed: {message}")
            traceback.print_exc(file=sys.stderr)
            for key in keys:
                results[key] = {"status": "error", "error": message}
        for key in keys:
            results[key]["section_wall_s"] = round(time.perf_counter() - t0, 2)
        # what is done so far, for a long run that is interrupted (removed at the end)
        partial.write_text(json.dumps({"results": results}, indent=2, default=_json_default))
    for key in KEYS:
        results[key]["target"] = TARGETS[key]
        results[key]["met"] = _met(key, results[key])
    report = {
        "schema": 1,
        "quick": bool(quick),
        "machine": machine_info(),
        "load": {"start": load_start, "end": load_average()},
        "timer_overhead_ns": round(timer_overhead_ns(), 1),
        "blas_threads": _blas_description(settings.blas_threads),
        "inputs": {
            "demonstration_samples": core.N_SAMPLES,
            "duration_s": core.DURATION_S,
            "n_basis": core.N_BASIS,
            "dt_s": core.DT_S,
            "dims": 3,
            "formulation": core.FORMULATION,
            "K": core.STIFFNESS,
            "kv": "D",
            "motion_steps": settings.step_motion_steps,
        },
        "peers": peers.versions(),
        "settings": asdict(settings),
        "results": {key: results[key] for key in KEYS},
        "notes": notes,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    table = format_table(report)
    report["table"] = table
    (out_dir / "bench.json").write_text(json.dumps(report, indent=2, default=_json_default))
    (out_dir / "bench.txt").write_text(table + "\n")
    partial.unlink(missing_ok=True)
    if echo:
        print(table)
    return report


def _json_default(value: Any) -> Any:
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)
