"""The real-time demo against the deterministic one, recording by recording.

``dmp-handover demo --realtime`` runs one process per node on the wall clock: on the system
clock (the default; no ``/clock``, the replay's headers restamped) or on the recording's
``/clock`` (``demo.realtime_clock``); ``dmp-handover demo`` steps simulated time and runs every
callback before the next step. The robot should not notice the difference: for each recording
and start mode (``receiver_onset``: ``dmp/start`` called at the recorded receiver's onset;
``auto``: dmp_node's own onset detection) this module runs both and compares

- the final error at the exchange time (tool to the goal: the giver's hand plus the exchange
  offset, ``docs/metrics.md``), within :data:`FINAL_ERROR_TOLERANCE_M`;
- the time to goal, within :data:`TIME_TO_GOAL_TOLERANCE_S` (both "never" agrees);
- the motion's start (the first setpoint's stamp; with ``auto`` the onset detected live),
  within :data:`START_TOLERANCE_S`;

and reports the real-time run's control rate, its late cycles, each node's CPU share and the
time its threads spent runnable but waiting for a CPU, and the machine's CPU time over the
run: busy, stolen by the hypervisor (a virtual machine's CPUs are shared) and idle.
``python tools/bench_realtime.py`` prints the table (``docs/performance.md``). The real-time
figures depend on the machine and its load: the table says the load it was measured at.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

#: Agreement asked of the real-time demo with the deterministic one on the same recording.
FINAL_ERROR_TOLERANCE_M = 0.01
TIME_TO_GOAL_TOLERANCE_S = 0.05
START_TOLERANCE_S = 0.05

START_MODES = ("receiver_onset", "auto")


def bundled_recordings(root: Path | None = None) -> list[Path]:
    """Every bundled recording: the synthetic ``bags/handover_*`` and the real ``bags/kth/*``."""
    from dmp_handover.recordings import default_demo_bag

    root = Path(root) if root is not None else Path(default_demo_bag()).parents[1]
    found = sorted(p.parent for p in root.glob("handover_*/metadata.yaml"))
    found += sorted(p.parent for p in (root / "kth").glob("*/metadata.yaml"))
    return found


#: ``demo.realtime_clock`` values (:data:`dmp_handover.orchestration.realtime.REALTIME_CLOCKS`).
CLOCKS = ("system", "recording")


#: dmp_node's preview in the real-time runs: ``on`` = the node's defaults, ``off`` =
#: ``preview_s`` 0 (the driver holds a late setpoint after ``setpoint_hold_s``); a number is the
#: preview on with that ``preview_step_s`` (s), to compare steps side by side.
PREVIEWS = ("on", "off")


def _check_preview(preview: str) -> str:
    if preview in PREVIEWS:
        return preview
    try:
        step = float(preview)
    except ValueError:
        step = 0.0
    if not step > 0.0:
        raise ValueError(f"preview: expected on, off or a preview_step_s in s, got {preview!r}")
    return preview


def _run(bag: Path, start: str, mode: str, out: Path, clock: str = "system",
         preview: str = "on") -> dict[str, Any]:  # fmt: skip
    from dmp_handover.orchestration import load_graph_config, run_demo

    config = load_graph_config(None)
    config["demo"]["realtime_clock"] = clock
    if preview != "on":
        node = config["nodes"]["dmp_node"]
        change = {"preview_s": 0.0} if preview == "off" else {"preview_step_s": float(preview)}
        node["parameters"] = {**(node.get("parameters") or {}), **change}
    result = run_demo(bag=bag, out_dir=out, config=config, start=start, mode=mode,
                      progress=False, figures=False, quiet=True)  # fmt: skip
    return result.metrics["results"][0]


def _difference(a: float | None, b: float | None) -> float | None:
    """|a - b|; 0 when both are None (both never), None when only one is."""
    if a is None and b is None:
        return 0.0
    if a is None or b is None:
        return None
    return abs(float(a) - float(b))


def compare(bag: Path, start: str, workdir: Path, clocks: Sequence[str] = ("system",),
            previews: Sequence[str] = ("on",)) -> list[dict[str, Any]]:  # fmt: skip
    """Run the deterministic demo on ``bag`` with ``start``, then the real-time demo on each of
    ``clocks`` with each of ``previews``; one row per clock and preview.

    A run that fails (a node that could not start, a refused ``dmp/start``) is a row with its
    ``error`` and no agreement, not an exception: the table goes on.
    """
    from dmp_handover.errors import InputError, RecordingError

    name = f"{Path(bag).name}_{start}"
    try:
        det = _run(Path(bag), start, "deterministic", workdir / f"{name}_det")
    except (InputError, RecordingError, RuntimeError) as exc:  # e.g. a receiver never moving
        return [{"bag": str(bag), "start": start, "clock": clock, "preview": preview,
                 "deterministic": None, "realtime": None, "error": " ".join(str(exc).split()),
                 "agrees": False}
                for clock in clocks for preview in previews]  # fmt: skip
    rows = []
    for clock, preview in [(c, p) for c in clocks for p in previews]:
        row: dict[str, Any] = {"bag": str(bag), "start": start, "clock": clock,
                               "preview": preview, "deterministic": det}  # fmt: skip
        rows.append(row)
        try:
            rt = _run(Path(bag), start, "realtime", workdir / f"{name}_{clock}_{preview}_rt",
                      clock, preview)  # fmt: skip
        except RuntimeError as exc:
            row.update(realtime=None, error=" ".join(str(exc).split()), agrees=False)
            continue
        row["realtime"] = rt
        diffs = {
            "final_error_m": _difference(det["final_error_m"], rt["final_error_m"]),
            "time_to_goal_s": _difference(det["time_to_goal_s"], rt["time_to_goal_s"]),
            "motion_start_s": _difference(det["motion_start_s"], rt["motion_start_s"]),
        }
        row["differences"] = diffs
        bounds = {"final_error_m": FINAL_ERROR_TOLERANCE_M,
                  "time_to_goal_s": TIME_TO_GOAL_TOLERANCE_S,
                  "motion_start_s": START_TOLERANCE_S}  # fmt: skip
        row["agrees"] = all(d is not None and d <= bounds[k] for k, d in diffs.items())
    return rows


def run_comparison(
    bags: Iterable[Path] | None = None,
    starts: Sequence[str] = START_MODES,
    workdir: Path | None = None,
    progress: bool = True,
    clocks: Sequence[str] = ("system",),
    previews: Sequence[str] = ("on",),
) -> dict[str, Any]:
    """:func:`compare` over ``bags`` (default: :func:`bundled_recordings`), ``starts``,
    ``clocks`` and ``previews`` (the real-time runs of one recording and start side by side)."""
    for start in starts:
        if start not in START_MODES:
            raise ValueError(f"start: expected one of {', '.join(START_MODES)}, got {start!r}")
    for clock in clocks:
        if clock not in CLOCKS:
            raise ValueError(f"clock: expected one of {', '.join(CLOCKS)}, got {clock!r}")
    for preview in previews:
        _check_preview(preview)
    bags = list(bags) if bags is not None else bundled_recordings()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory(prefix="dmp_rt_") as tmp:
        base = Path(workdir) if workdir is not None else Path(tmp)
        jobs = [(bag, start) for bag in bags for start in starts]
        if progress:
            from tqdm import tqdm

            jobs = tqdm(jobs, desc="real time vs deterministic", unit="run")
        for bag, start in jobs:
            rows.extend(compare(Path(bag), start, base, clocks, previews))
    return {"rows": rows, "load_before": load_before, "load_after": os.getloadavg()[0],
            "cpus": os.cpu_count(), "wall_s": time.perf_counter() - started}  # fmt: skip


def _cm(value: float | None) -> str:
    return "never" if value is None else f"{value * 100:.2f}"


def _s(value: float | None) -> str:
    return "never" if value is None else f"{value:.3f}"


def format_table(report: dict[str, Any]) -> str:
    """The comparison as a Markdown table, with the machine's load."""
    lines = [
        f"Real-time demo against the deterministic demo ({report['cpus']} CPUs, load average "
        f"{report['load_before']:.1f} before, {report['load_after']:.1f} after, "
        f"{report['wall_s']:.0f} s). Tolerances: final error {FINAL_ERROR_TOLERANCE_M * 100:g} "
        f"cm, time to goal {TIME_TO_GOAL_TOLERANCE_S * 1e3:g} ms, start "
        f"{START_TOLERANCE_S * 1e3:g} ms.",
        "",
        "| recording | start | rt clock | preview | final error det / rt (cm) | time to goal det "
        "/ rt (s) | start det / rt (s) | rt rate (Hz), late | CPU share (of a core), + waiting "
        "for one | machine: busy / steal / idle (cores) | agrees |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in report["rows"]:
        det, rt = row["deterministic"], row["realtime"]
        name = (f"{Path(row['bag']).name} | {row['start']} | {row.get('clock', 'system')} | "
                f"{row.get('preview', 'on')}")
        if det is None:
            lines.append(f"| {name} | - | - | - | - | - | - | "
                         f"no: {row['error'][:80]} |")  # fmt: skip
            continue
        if rt is None:
            lines.append(
                f"| {name} | {_cm(det['final_error_m'])} / - | "
                f"{_s(det['time_to_goal_s'])} / - | {_s(det['motion_start_s'])} / - | - | - | - | "
                f"no: {row['error'][:80]} |"
            )
            continue
        late = rt["dmp_late_cycles"] / max(1, rt["dmp_cycles"])
        waits = rt.get("cpu_wait_share", {})
        cpu = ", ".join(f"{k} {v:.0%}" + (f" +{waits[k]:.0%}" if k in waits else "")
                        for k, v in sorted(rt.get("cpu_share", {}).items()))  # fmt: skip
        machine = rt.get("machine_share")
        machine = ("-" if machine is None else
                   f"{machine['busy']:.2f} / {machine['steal']:.2f} / {machine['idle']:.2f}")
        lines.append(
            f"| {name} | {_cm(det['final_error_m'])} / "
            f"{_cm(rt['final_error_m'])} | {_s(det['time_to_goal_s'])} / "
            f"{_s(rt['time_to_goal_s'])} | {_s(det['motion_start_s'])} / "
            f"{_s(rt['motion_start_s'])} | {rt['dmp_rate_hz']:.0f}, {late:.1%} | {cpu} | "
            f"{machine} | "
            f"{'yes' if row['agrees'] else 'no'} |"
        )
    agreed = sum(r["agrees"] for r in report["rows"])
    lines += ["", f"{agreed} of {len(report['rows'])} runs agree within the tolerances."]
    return "\n".join(lines)


def format_cycle_table(report: dict[str, Any]) -> str:
    """Where dmp_node's control cycle went in each real-time run, as a Markdown table: CPU per
    cycle (us) by the pieces its log names (the controller's tick: the DMP step and the IK, the
    safety envelope, the preview, the rest of the tick; the node: the rest of its timer
    callback, publishing, the subscriptions; the rest of the loop thread, the executor: taking
    the events, the other timers; the process's other threads, the middleware's), the largest
    over the runs first, their sum, and the time the loop thread waited for a CPU while it had
    work. The last column is the sum times the rate held: the cores the process used. A slower
    loop does more per cycle (the IK catches up along the DMP's path in steps of the nominal
    period), so a cycle's cost at 500 Hz is not these columns'."""
    from dmp_handover.control.rate import WAITING

    runs = [(row, row["realtime"]) for row in report["rows"]
            if (row.get("realtime") or {}).get("dmp_cpu_per_cycle_us")]  # fmt: skip
    names: dict[str, float] = {}
    for _, rt in runs:
        for name, us in rt["dmp_cpu_per_cycle_us"].items():
            if name != WAITING:
                names[name] = names.get(name, 0.0) + us
    columns = sorted(names, key=lambda name: -names[name])
    lines = [
        "dmp_node's control cycle in the real-time runs: CPU per cycle (us) from its log "
        "(CpuLedger, over the motion).",
        "",
        "| recording | start | rate (Hz) | " + " | ".join(columns)
        + f" | CPU in all | {WAITING} | cores (CPU in all x rate) |",
        "|---|---|---|" + "---|" * (len(columns) + 3),
    ]
    for row, rt in runs:
        parts = rt["dmp_cpu_per_cycle_us"]
        total = sum(parts.get(name, 0.0) for name in columns)
        waiting = parts.get(WAITING)
        lines.append(
            f"| {Path(row['bag']).name} | {row['start']} | {rt['dmp_rate_hz']:.0f} | "
            + " | ".join(f"{parts.get(name, 0.0):.0f}" for name in columns)
            + f" | {total:.0f} | {'-' if waiting is None else f'{waiting:.0f}'} | "
            f"{total * rt['dmp_rate_hz'] * 1e-6:.2f} |"
        )
    return "\n".join(lines)
