#!/usr/bin/env python3
"""Print how far a stalled control loop puts the arm off its path, with and without a preview.

Usage: ``python tools/bench_stalls.py [--dmp FILE] [--stalls 0.05,0.1,0.17] [--at 0.3,0.5,0.7]``
(default: the bundled DMP, dmp_node's default; about 30 s). ROS-free and deterministic
(:mod:`dmp_handover.benchmarks.stalls`): the controller and the mock arm in one loop, the loop
stalled for each length at each of the times, against the same run without stalls, for a giver
reaching toward the robot and for a still hand; then the controller's cost per tick with the
preview on and off, side by side (this one depends on the machine).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def _tick_cost_us(dmp, kinematics, preview_s: float,
                  rounds: int = 3) -> tuple[float, float, dict[str, float]]:  # fmt: skip
    """The controller's median and mean time per tick (us) over a 1 s motion toward a still
    hand at 500 Hz, each the median of ``rounds`` runs, and the tick's CPU by piece of work
    (us per tick, the controller's CpuLedger, median of the rounds)."""
    from dmp_handover.control import ControllerConfig, HandoverController

    hand = np.array([0.7, -0.05, -0.4])
    medians, means, pieces = [], [], []
    for _ in range(rounds):
        c = HandoverController(dmp, kinematics, ControllerConfig(auto_start=False,
                                                                 preview_s=preview_s))
        q = kinematics.ready_posture()
        names = list(kinematics.joint_names)
        c.observe_hand(hand, 0.0, 0.0)
        c.observe_joints(names, q, 0.0, 0.0)
        c.start(0.0)
        spent = []
        for n in range(1, 501):
            t = n * 0.002
            c.observe_hand(hand, t, t)
            c.observe_joints(names, q, t, t)
            begin = time.perf_counter()
            setpoint = c.tick(t)
            spent.append(time.perf_counter() - begin)
            q = setpoint.positions
        medians.append(float(np.median(spent)) * 1e6)
        means.append(float(np.mean(spent)) * 1e6)
        pieces.append({name: ns * 1e-3 / len(spent) for name, ns in c.rate.cpu.spent_ns.items()})
    split = {name: float(np.median([p.get(name, 0.0) for p in pieces])) for name in pieces[0]}
    return float(np.median(medians)), float(np.median(means)), split


def main() -> int:
    from dmp_handover.benchmarks.stalls import format_stall_table, reach_hand, stall_table
    from dmp_handover.control.dmp_config import load_dmp_file, resolve_dmp_file
    from dmp_handover.kinematics import LwrKinematics

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dmp", default="", help="DMP file (default: the bundled one)")
    parser.add_argument("--stalls", type=_floats, default=[0.05, 0.1, 0.17],
                        help="stall lengths, s")
    parser.add_argument("--at", type=_floats, default=[0.3, 0.5, 0.7],
                        help="when the stalls start, s (the motion starts at 0.05 s)")
    args = parser.parse_args()
    kinematics = LwrKinematics()
    dmp = load_dmp_file(resolve_dmp_file(args.dmp))
    giver = reach_hand((1.0, 0.1, -0.5), (0.7, -0.05, -0.4), 0.0, 0.8)
    hands = {
        "reaching giver (0.8 s, 0.34 m)": giver,
        "still hand": lambda t: np.array([0.7, -0.05, -0.4]),
    }
    print(f"DMP {resolve_dmp_file(args.dmp)} (tau {dmp.tau:.2f} s); stalls at "
          f"{', '.join(f'{a:g}' for a in args.at)} s; {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f}\n")  # fmt: skip
    for name, hand in hands.items():
        rows = stall_table(dmp, kinematics, hand, 1.6, args.stalls, args.at, [0.0, 0.2])
        print(f"{name}:\n\n{format_stall_table(rows)}\n")
    off = _tick_cost_us(dmp, kinematics, 0.0)
    on = _tick_cost_us(dmp, kinematics, 0.2)
    names = list(on[2])
    print("| controller tick at 500 Hz | median (us) | mean (us) | "
          + " | ".join(f"{name} (CPU, us)" for name in names) + " |")
    print("|---|---|---|" + "---|" * len(names))
    for label, cost in (("preview off", off), ("preview 0.2 s", on)):
        print(f"| {label} | {cost[0]:.0f} | {cost[1]:.0f} | "
              + " | ".join(f"{cost[2].get(name, 0.0):.0f}" for name in names) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
