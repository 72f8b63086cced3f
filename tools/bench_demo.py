#!/usr/bin/env python3
"""Where the deterministic demo's time goes: per node callback, per replay second, and the
replay's real-time factor, on each recording; optionally a git revision side by side.

    python tools/bench_demo.py                          # both default bags, 1 round
    python tools/bench_demo.py --baseline d0a1a79 --rounds 2
    python tools/bench_demo.py --bag bags/handover_03 --no-figures

Each run is ``dmp-handover demo`` (``run_demo``, deterministic, direct dispatch) in a fresh
process, instrumented from outside so that any revision can be measured the same way: every
timer and subscription callback of the graph's nodes is wrapped with ``time.perf_counter``
(the nodes' time sources are left alone: they are the dispatcher's), the dispatcher's message
hand-over (``DirectDispatcher._publish``: the copies for typed subscribers, the CDR bytes for
raw ones) is timed on its own and subtracted from the callback that published, and
``BagReplay.step`` is timed the same way. The rest of the replay is the dispatcher's rounds
(polling the timers), the time sources' ``/clock`` callbacks and the progress loop.

With ``--baseline REV`` the revision is exported (``git archive``) to a temporary directory
and each round runs it, then the working tree, on each bag, so both see the same background
load; the printed metrics of the two must be equal (checked, reported). Printed: per node
callback, milliseconds of wall time per second of replayed recording (median over the
rounds), the replay's real-time factor (recording duration / replay wall time: median and
best), the start-up, metrics and figures phases, and the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_BAGS = ("bags/kth/P2_S1_handover_27", "bags/handover_03")

CHILD = r"""
import json, os, sys, time
sys.path.insert(0, sys.argv[1])
os.environ.setdefault("MPLBACKEND", "Agg")
from pathlib import Path
import dmp_handover
assert Path(dmp_handover.__file__).resolve().is_relative_to(Path(sys.argv[1]).resolve()), \
    dmp_handover.__file__
from dmp_handover.orchestration import demo as demo_module

bag, out, figures = sys.argv[2], Path(sys.argv[3]), sys.argv[4] == "1"
clock, cpu = time.perf_counter, time.thread_time
own = {}          # label -> [calls, wall s, cpu s], both without the dispatcher's hand-over
nested = [0.0, 0.0]    # wall and cpu seconds inside the dispatcher's hand-over so far
phases = {}
info = {}


def timed(label, call):
    entry = own.setdefault(label, [0, 0.0, 0.0])

    def wrapper(*args):
        wall, used = nested
        start, start_cpu = clock(), cpu()
        try:
            return call(*args)
        finally:
            entry[0] += 1
            entry[1] += clock() - start - (nested[0] - wall)
            entry[2] += cpu() - start_cpu - (nested[1] - used)

    return wrapper


def instrument(graph):
    from rclpy.time_source import TimeSource

    for name, node in graph.nodes.items():
        for timer in node.timers:
            timer.callback = timed(f"{name}|timer {getattr(timer.callback, '__name__', '?')}",
                                   timer.callback)
        for sub in node.subscriptions:
            if isinstance(getattr(sub.callback, "__self__", None), TimeSource):
                continue
            sub.callback = timed(f"{name}|{sub.topic_name}", sub.callback)
    replay = graph.node("bag_replay")
    replay.step = timed("bag_replay|step()", replay.step)
    info["duration_s"] = (replay.end_time_ns - replay.start_time_ns) * 1e-9
    dispatcher = graph.dispatcher
    publish = dispatcher._publish
    entry = own.setdefault("dispatcher|hand-over (copies, CDR)", [0, 0.0, 0.0])

    def hand_over(pub, msg):
        start, start_cpu = clock(), cpu()
        try:
            return publish(pub, msg)
        finally:
            elapsed, used = clock() - start, cpu() - start_cpu
            nested[0] += elapsed
            nested[1] += used
            entry[0] += 1
            entry[1] += elapsed
            entry[2] += used

    dispatcher._publish = hand_over


build = demo_module.build_graph


def build_instrumented(*args, **kwargs):
    graph = build(*args, **kwargs)
    instrument(graph)
    return graph


def phase(name, call):
    def wrapper(*args, **kwargs):
        start, start_cpu = clock(), cpu()
        try:
            return call(*args, **kwargs)
        finally:
            phases[name] = phases.get(name, 0.0) + clock() - start
            if name == "replay":
                phases["replay cpu"] = cpu() - start_cpu

    return wrapper


demo_module.build_graph = phase("build graph", build_instrumented)
demo_module._replay_deterministic = phase("replay", demo_module._replay_deterministic)
demo_module.demo_setup = phase("setup (recording, IK)", demo_module.demo_setup)
demo_module.demo_metrics = phase("metrics", demo_module.demo_metrics)
demo_module.demo_figures = phase("figures", demo_module.demo_figures)
start = clock()
result = demo_module.run_demo(bag=Path(bag), out_dir=out, progress=False, figures=figures,
                              quiet=True)
phases["whole run_demo"] = clock() - start
row = {k: v for k, v in result.metrics["results"][0].items()
       if k not in ("wall_time_s", "dmp_rate_wall_hz")}
print(json.dumps({"own": own, "phases": phases, "info": info, "metrics": row}))
"""


def _run(tree: Path, bag: str, out: Path, figures: bool) -> dict:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("MPLBACKEND", "Agg")
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(tree), str(REPO / bag), str(out), str(int(figures))],
        capture_output=True, text=True, env=env, cwd=REPO,
    )  # fmt: skip
    if done.returncode != 0:
        raise SystemExit(f"bench_demo: the run on {bag} ({tree}) failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    n = len(ordered)
    return ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])


def _table(runs: dict[str, list[dict]], bag: str) -> list[str]:
    sides = list(runs)
    duration = runs[sides[0]][0]["info"]["duration_s"]
    labels: list[str] = []
    for side in sides:
        for run in runs[side]:
            labels += [label for label in run["own"] if label not in labels]
    lines = [f"{bag}: {duration:.2f} s of recording; ms per replayed second, wall / main "
             "thread's CPU (median of the rounds); calls per run"]  # fmt: skip
    head = f"  {'node':<17} {'callback':<36}" + "".join(f" {s[:20]:>20}" for s in sides)
    lines += [head, "  " + "-" * (len(head) - 2)]

    def cell(side: str, get) -> str:
        values = [get(run) for run in runs[side]]
        values = [v for v in values if v is not None]
        if not values:
            return f" {'-':>20}"
        wall = _median([v[0] for v in values])
        used = _median([v[1] for v in values])
        return f" {f'{wall:.1f} / {used:.1f}':>20}"

    for label in sorted(labels):
        node, callback = label.split("|", 1)
        calls = [run["own"].get(label, [0, 0.0])[0] for run in runs[sides[-1]]]
        text = f"{callback} ({int(_median(calls))})" if calls else callback
        lines.append(f"  {node:<17} {text[:36]:<36}" + "".join(
            cell(s, lambda r, lb=label: (1e3 * r["own"][lb][1] / duration,
                                         1e3 * r["own"][lb][2] / duration)
                 if lb in r["own"] else None) for s in sides))  # fmt: skip
    lines.append(f"  {'(rest)':<17} {'rounds, timer polls, /clock, loop':<36}" + "".join(
        cell(s, lambda r: (
            1e3 * (r["phases"]["replay"] - sum(v[1] for v in r["own"].values())) / duration,
            1e3 * (r["phases"]["replay cpu"] - sum(v[2] for v in r["own"].values())) / duration,
        )) for s in sides))  # fmt: skip
    lines.append(f"  {'replay':<17} {'total':<36}" + "".join(
        cell(s, lambda r: (1e3 * r["phases"]["replay"] / duration,
                           1e3 * r["phases"]["replay cpu"] / duration)) for s in sides))
    lines.append("")
    for side in sides:
        factors = [duration / run["phases"]["replay"] for run in runs[side]]
        on_cpu = [duration / run["phases"]["replay cpu"] for run in runs[side]]
        phases = {k: _median([run["phases"].get(k, 0.0) for run in runs[side]])
                  for k in runs[side][0]["phases"]}  # fmt: skip
        lines.append(
            f"  {side}: replay {_median(factors):.2f}x real time (best {max(factors):.2f}x, "
            f"{len(factors)} runs; on the main thread's CPU time {_median(on_cpu):.2f}x); "
            "phases (s, median): "
            + ", ".join(f"{k} {v:.2f}" for k, v in phases.items())
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bag", action="append", help=f"recording (default: {DEFAULT_BAGS})")
    parser.add_argument("--baseline", help="git revision to run side by side (git archive)")
    parser.add_argument("--rounds", type=int, default=1, help="runs per side and bag")
    parser.add_argument("--no-figures", action="store_true", help="skip the demo's figures")
    parser.add_argument("--json", type=Path, help="also write every run's measurements here")
    args = parser.parse_args(argv)
    bags = args.bag or list(DEFAULT_BAGS)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="dmp_bench_demo_") as tmp:
        trees = {}
        if args.baseline:
            old = Path(tmp) / "baseline"
            old.mkdir()
            archive = subprocess.run(["git", "-C", str(REPO), "archive", args.baseline],
                                     capture_output=True, check=True).stdout  # fmt: skip
            subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
            trees[f"baseline {args.baseline}"] = old
        trees["working tree"] = REPO
        runs: dict[str, dict[str, list[dict]]] = {b: {s: [] for s in trees} for b in bags}
        for k in range(args.rounds):
            for bag in bags:
                for side, tree in trees.items():
                    out = Path(tmp) / f"{side.split()[0]}_{k}_{Path(bag).name}"
                    runs[bag][side].append(_run(tree, bag, out, not args.no_figures))
                    print(f"round {k + 1}/{args.rounds} {bag} {side}: replay "
                          f"{runs[bag][side][-1]['phases']['replay']:.2f} s", file=sys.stderr)
    load_after = os.getloadavg()
    lines = []
    for bag in bags:
        lines += _table(runs[bag], bag)
        if len(trees) > 1:
            metrics = [json.dumps(run["metrics"], sort_keys=True)
                       for side in trees for run in runs[bag][side]]  # fmt: skip
            same = all(m == metrics[0] for m in metrics)
            lines.append("  metrics of every run identical: " + ("yes" if same else "NO"))
        lines.append("")
    lines.append(f"load average {[round(v, 2) for v in load_before]} -> "
                 f"{[round(v, 2) for v in load_after]} on {os.cpu_count()} cores")  # fmt: skip
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
