"""Profile the hot paths of dmp_handover with pyinstrument; print or save the call trees.

Usage: python tools/profile_hotpaths.py [TARGET ...] [--out DIR] [--seconds S]

Targets: learn, step, step_jitter, rollout, ik, cycle (dmp_node live at 500 Hz), evaluate,
demo (all by default). pyinstrument (``pip install pyinstrument==5.1.3``) samples the stack every
``--interval`` seconds; micro-benchmarks are repeated until they fill about ``--seconds`` so
that the sampled tree is representative. The trees guided docs/performance.md.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("MPLBACKEND", "Agg")


def _repeat(call, seconds: float) -> None:
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        call()


# Each target sets up (imports, learning, tables) and returns the call to profile; main runs
# it once untimed (warm caches) and then repeatedly for --seconds under the profiler.
def target_learn():
    from dmp_handover.benchmarks import core

    data = core.inputs()
    return lambda: core.learn_ours(data)


def _integrator_loop(dts: list[float]):
    from dmp_handover.benchmarks import core

    data = core.inputs()
    dmp = core.learn_ours(data)
    dmp.step_table(core.DT_S)
    goals, velocities = list(data.goals), list(data.goal_velocities)

    def motion() -> None:
        it = dmp.start(goal=goals[0])
        for k in range(len(goals)):
            it.step(dts[k], goals[k], velocities[k])

    return motion


def target_step():
    from dmp_handover.benchmarks import core

    return _integrator_loop([core.DT_S] * core.MOTION_STEPS)


def target_step_jitter():
    """Steps whose dt jitters by 50 us around 1 ms, as a timer on the wall clock gives."""
    from dmp_handover.benchmarks import core

    rng = np.random.default_rng(0)
    dts = (core.DT_S + rng.normal(0.0, 5e-5, core.MOTION_STEPS)).tolist()
    return _integrator_loop(dts)


def target_rollout():
    from dmp_handover.benchmarks import core

    data = core.inputs()
    dmp = core.learn_ours(data)
    t = np.arange(1000) * core.DT_S
    goals = data.goals[:1000].copy()
    return lambda: dmp.rollout(t, goal=goals)


def target_ik():
    from dmp_handover.benchmarks import core
    from dmp_handover.kinematics import LwrKinematics

    k = LwrKinematics()
    targets = list(core.ik_path(k, 1200))
    bound = k.velocity_limit * core.IK_DT_S
    normal = np.array([1.0, 0.0, 0.0])

    def path() -> None:
        q = k.ready_posture()
        for target in targets:
            q = k.solve(target, q, max_joint_step=bound, palm_normal=normal).q

    return path


def target_evaluate():
    from dmp_handover.experiment.evaluate import run_evaluation

    def run() -> None:
        with tempfile.TemporaryDirectory() as tmp:
            run_evaluation(
                None, None, Path(tmp), with_sweep=False, with_figures=False, progress=False
            )

    return run


def target_demo():
    from dmp_handover.orchestration import run_demo

    def run() -> None:
        with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
            run_demo(out_dir=Path(tmp), progress=False, figures=False, quiet=True)

    return run


TARGETS = {
    "learn": target_learn,
    "step": target_step,
    "step_jitter": target_step_jitter,
    "rollout": target_rollout,
    "ik": target_ik,
    "cycle": None,
    "evaluate": target_evaluate,
    "demo": target_demo,
}


def profile_cycle(seconds: float, interval: float):
    """dmp_node live at 500 Hz with the bench partner; the profile covers the recorded span."""
    from pyinstrument import Profiler

    from dmp_handover.benchmarks import ros

    with ros.LiveGraph(500.0, "single_threaded", "echo", seconds + 1.0) as graph:
        graph.start_motion()
        graph.spin_for(0.5)
        profiler = Profiler(interval=interval)
        profiler.start()
        graph.record(seconds)
        profiler.stop()
    return profiler


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("targets", nargs="*", metavar="NAME", help=", ".join(TARGETS))
    parser.add_argument("--out", type=Path, help="write TARGET.txt profiles here")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--interval", type=float, default=0.0002, help="sampling period (s)")
    args = parser.parse_args()
    unknown = [n for n in args.targets if n not in TARGETS]
    if unknown:
        parser.error(f"unknown {unknown}; choose from {', '.join(TARGETS)}")
    args.targets = args.targets or list(TARGETS)
    from pyinstrument import Profiler

    for name in args.targets:
        if name == "cycle":
            profiler = profile_cycle(args.seconds, args.interval)
        else:
            call = TARGETS[name]()
            call()  # warm-up: imports, caches, tables
            profiler = Profiler(interval=args.interval)
            profiler.start()
            _repeat(call, args.seconds)
            profiler.stop()
        text = profiler.output_text(unicode=False, color=False)
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / f"{name}.txt").write_text(text)
            print(f"{name}: {args.out / (name + '.txt')}")
        else:
            print(f"===== {name}\n{text}")


if __name__ == "__main__":
    main()
