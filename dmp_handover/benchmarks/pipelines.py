"""Speed of the two pipelines over the bundled recordings: ``evaluate`` and ``demo``.

The figure is recorded seconds per wall second: how much faster than real time the job runs.

- ``evaluate_speed_x``: the summed durations of the recordings ``evaluate`` drives (each
  counted once, although all four formulations are driven with it) over the wall time of
  ``run_evaluation(with_sweep=False, with_figures=False)``, loading included.
- ``demo_speed_x``: the duration of the bundled demonstration recording over the wall time of
  ``run_demo`` in deterministic replay (figures off), the graph's start-up included.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from dmp_handover.benchmarks.timing import Stats


def recording_duration_s(bag: Path) -> float:
    """Duration of a rosbag2 directory from its ``metadata.yaml`` (s)."""
    info = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())
    return info["rosbag2_bagfile_information"]["duration"]["nanoseconds"] * 1e-9


def bench_evaluate(repeats: int) -> dict:
    """Run ``evaluate`` ``repeats`` times on the bundled recordings; speed over real time."""
    from dmp_handover.experiment.evaluate import resolve_bags, run_evaluation

    _demo, bags = resolve_bags(None, None)
    recorded = sum(recording_duration_s(b) for b in bags)
    walls = []
    rows = 0
    with tempfile.TemporaryDirectory(prefix="dmp_bench_eval_") as tmp:
        for _ in range(repeats):
            started = time.perf_counter()
            evaluation = run_evaluation(
                None, None, Path(tmp), with_sweep=False, with_figures=False, progress=False
            )
            walls.append(time.perf_counter() - started)
            rows = len(evaluation.rows)
    speed = recorded / np.asarray(walls)
    return {
        "speed_x": Stats.of(speed, "x").as_dict(),
        "wall_s": Stats.of(walls, "s").as_dict(),
        "recorded_s": round(recorded, 3),
        "recordings": len(bags),
        "results": rows,
    }


def bench_demo(repeats: int) -> dict:
    """Run ``demo`` (deterministic replay) ``repeats`` times on the bundled demonstration."""
    from dmp_handover.orchestration import run_demo
    from dmp_handover.recordings import bundled_recordings

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    bag = Path(bundled_recordings()[0])
    recorded = recording_duration_s(bag)
    walls, cycles = [], 0
    with tempfile.TemporaryDirectory(prefix="dmp_bench_demo_") as tmp:
        for i in range(repeats):
            started = time.perf_counter()
            # the nodes log to stderr; the metrics table to stdout (quiet): keep both out
            with contextlib.redirect_stdout(io.StringIO()):
                result = run_demo(
                    bag=bag,
                    out_dir=Path(tmp) / f"run{i}",
                    progress=False,
                    figures=False,
                    quiet=True,
                )
            walls.append(time.perf_counter() - started)
            cycles = int(result.metrics["results"][0].get("dmp_cycles", 0))
    speed = recorded / np.asarray(walls)
    return {
        "speed_x": Stats.of(speed, "x").as_dict(),
        "wall_s": Stats.of(walls, "s").as_dict(),
        "recorded_s": round(recorded, 3),
        "bag": bag.name,
        "dmp_cycles": cycles,
    }
