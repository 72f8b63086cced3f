#!/usr/bin/env python3
"""Replay recordings with one process per node, as the README's commands do, and compare with
the deterministic demo.

For each bag: ``dmp-handover params BAG --out DIR``, then the console scripts started as the
README says (``skeleton_adapter``, ``dmp_node``, ``lwr_driver``, ``robot_recorder`` with
``--params-file DIR/<node>.yaml``, then ``bag_replay`` last), each in its own process group;
``bag_replay`` ends by itself after the bag, then the others get SIGINT. The recorded robot is
evaluated as the demo evaluates it (final error at the exchange time, against the giver's hand)
and printed next to ``dmp-handover demo`` (deterministic, ``--start auto``: dmp_node's own onset
detection, as in the separate processes) on the same bag::

    python tools/replay_processes.py bags/handover_03 bags/handover_00

The nodes run on the system clock, as ``dmp-handover params`` writes them (the replay restamps
the recording's headers; its log gives where the recording's time is on the system clock). The
numbers depend on this machine's load: dmp_node runs on the wall clock here.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NODES = ("skeleton_adapter", "dmp_node", "lwr_driver", "robot_recorder")
#: The README starts these with ``nice -n -10`` (as graph.yaml gives them in the demo).
PRIORITY_NODES = ("dmp_node", "lwr_driver")
PRIORITY_NICENESS = -10
STOP_TIMEOUT_S = 20.0


def _bin(name: str) -> str:
    return str(Path(sys.prefix) / "bin" / name)


def run_separate(bag: Path, workdir: Path, timeout_s: float = 120.0, rate: float = 1.0) -> dict:
    """The README's commands on ``bag``; returns the final error and timings."""
    from dmp_handover.calibration import write_parameter_files
    from dmp_handover.orchestration.processes import can_renice

    params = workdir / "params"
    write_parameter_files(bag, params)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")  # as the README exports
    processes: dict[str, subprocess.Popen] = {}
    started = time.monotonic()
    try:
        for name in (*NODES, "bag_replay"):
            extra = ["-p", f"output:={workdir / 'robot'}"] if name == "robot_recorder" else []
            if name == "bag_replay" and rate != 1.0:
                extra = ["-p", f"rate:={float(rate)}"]
            log = (workdir / f"{name}.log").open("w")
            prefix = ["nice", "-n", str(PRIORITY_NICENESS)] if (
                name in PRIORITY_NODES and can_renice(PRIORITY_NICENESS)) else []  # fmt: skip
            processes[name] = subprocess.Popen(
                [*prefix, _bin(name), "--ros-args", "--params-file", str(params / f"{name}.yaml"),
                 *extra],
                stdout=log, stderr=subprocess.STDOUT, env=env, cwd=workdir,
                start_new_session=True,
            )  # fmt: skip
        replay = processes["bag_replay"]
        replay_status = replay.wait(timeout=timeout_s)
        replay_s = time.monotonic() - started
    finally:
        for process in processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        codes = {}
        for name, process in processes.items():
            try:
                codes[name] = process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                codes[name] = process.wait()
    return {"replay_status": replay_status, "wall_s": replay_s, "exit_codes": codes,
            **evaluate_robot(bag, workdir / "robot")}  # fmt: skip


def evaluate_robot(bag: Path, robot: Path) -> dict:
    """The demo's metrics (``orchestration.demo_metrics``: the final error at the exchange, to
    the giver's hand plus the DMP's exchange offset) and the motion's start, from a robot bag."""
    from dmp_handover.calibration import recording_parameters
    from dmp_handover.control.dmp_config import configured_dmp
    from dmp_handover.kinematics import LwrKinematics
    from dmp_handover.nodes.dmp_node import formulation_label
    from dmp_handover.orchestration import read_robot_run
    from dmp_handover.orchestration.realtime import replay_time_origin_ns
    from dmp_handover.orchestration.results import demo_metrics

    parameters, setup = recording_parameters(bag)
    # on the system clock (dmp-handover params): the recording's time line from the replay's log
    origin = replay_time_origin_ns(robot.parent / "bag_replay.log", setup.first_ns)
    run = read_robot_run(robot, origin, LwrKinematics().joint_names)
    calibration = {"posture_error_rad": float(np.max(np.abs(run.joints[0] - setup.initial_posture)))
                   if run.joints.size else None, "run": run}  # fmt: skip
    if run.t_setpoint.size == 0:
        return {"final_error_m": None, "motion_start_s": None, **calibration}
    dmp = configured_dmp(parameters["dmp_node"])
    row = demo_metrics(setup, run, dmp, formulation_label(dmp))[0]["results"][0]
    return {"final_error_m": float(row["final_error_m"]), "motion_start_s": row["motion_start_s"],
            **calibration}  # fmt: skip


def hand_difference_m(separate, demo) -> float | None:
    """Largest distance between the human/hand two runs recorded, at the stamps both have."""
    common, i, j = np.intersect1d(np.round(separate.t_hand, 6), np.round(demo.t_hand, 6),
                                  return_indices=True)  # fmt: skip
    if common.size == 0:
        return None
    return float(np.max(np.linalg.norm(separate.hand[i] - demo.hand[j], axis=1)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bags", nargs="+")
    parser.add_argument("--out", default=None, help="work directory (default: a temporary one)")
    parser.add_argument("--rate", type=float, default=1.0,
                        help="bag_replay's rate (below 1: the wall-clock loops get more time)")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from dmp_handover.orchestration import run_demo

    base = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="replay_processes_"))
    rows = []
    for bag in map(Path, args.bags):
        work = base / bag.name
        work.mkdir(parents=True, exist_ok=True)
        separate = run_separate(bag, work, rate=args.rate)
        demos = {}
        for start in ("receiver_onset", "auto"):
            demo = run_demo(bag, work / f"demo_{start}", start=start, progress=False,
                            figures=False, quiet=True)  # fmt: skip
            demos[start] = demo.metrics["results"][0]
            demos[start]["run"] = demo.run
        rows.append((bag.name, separate, demos))
    print(f"work directory: {base}")
    print("| bag | lwr_driver's first joint state vs the demo's initial posture (rad) | "
          "human/hand vs the demo's, same stamps, max (mm) | hand messages compared |")
    print("|---|---|---|---|")
    for name, sep, demos in rows:
        diff = hand_difference_m(sep["run"], demos["auto"]["run"])
        common = np.intersect1d(np.round(sep["run"].t_hand, 6),
                                np.round(demos["auto"]["run"].t_hand, 6)).size  # fmt: skip
        print(f"| {name} | {sep['posture_error_rad']:.2e} | "
              f"{'n/a' if diff is None else f'{diff * 1000:.2f}'} | {common} |")
    print("| bag | separate processes: final error (cm) | motion start (s) | demo --start auto: "
          "final error (cm) / start (s) | demo (receiver onset): final error (cm) | difference "
          "to demo auto (cm) | replay wall s | exit codes |")
    print("|---|---|---|---|---|---|---|---|")
    for name, sep, demos in rows:
        auto, onset = demos["auto"], demos["receiver_onset"]
        err = sep["final_error_m"]
        diff = "n/a" if err is None else f"{(err - auto['final_error_m']) * 100:+.2f}"
        codes = ",".join(f"{k}={v}" for k, v in sep["exit_codes"].items())
        print(f"| {name} | {'never moved' if err is None else f'{err * 100:.2f}'} | "
              f"{sep['motion_start_s'] if sep['motion_start_s'] is None else round(sep['motion_start_s'], 3)} | "  # noqa: E501
              f"{auto['final_error_m'] * 100:.2f} / {auto['motion_start_s']:.3f} | "
              f"{onset['final_error_m'] * 100:.2f} | {diff} | {sep['wall_s']:.1f} | {codes} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
