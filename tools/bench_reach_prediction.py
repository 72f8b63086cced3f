"""The node's cycle budget with the goal model and the coupled timing on.

Runs the ROS-free :class:`~dmp_handover.control.HandoverController` (what ``dmp_node`` calls
each cycle) at 500 Hz on a float clock with a perfect robot (joint states = the last setpoint)
over a synthetic 0.3 m giver reach (minimum jerk, 1.0 s, 1 mm noise) observed at the skeleton's
30 Hz, once per option combination (``goal_model`` x ``timing``). The reach predictor refits
only in ``observe_hand``, when a hand sample arrives (30 Hz), never in ``tick`` (500 Hz).
Prints one table: the cost of ``tick`` per cycle, of ``observe_hand`` per sample, and of the
cycles in which a sample arrived (both), mean / p99 / worst, against the 2 ms period.

Usage: ``python tools/bench_reach_prediction.py [--seconds 3]``. Timings depend on the machine
and its load; they are printed, never asserted.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dmp_handover.control import ControllerConfig, HandoverController
from dmp_handover.dmp import DMP
from dmp_handover.kinematics import LwrKinematics
from dmp_handover.perception.reach_prediction import minimum_jerk

RATE_HZ = 500.0
HAND_HZ = 30.0


def run(goal_model: str, timing: str, seconds: float) -> dict[str, np.ndarray]:
    kinematics = LwrKinematics()
    demo_t = np.linspace(0.0, 1.0, 200)
    a, b = np.array([0.3, 0.0, -0.5]), np.array([0.5, 0.0, -0.3])
    dmp = DMP.learn(demo_t, a + minimum_jerk(demo_t)[:, None] * (b - a), K=300.0)
    dmp = dmp.with_parameters(kv=dmp.D)
    controller = HandoverController(dmp, kinematics, ControllerConfig(
        auto_start=False, goal_model=goal_model, timing=timing,
        exchange_offset=(-0.2, 0.0, 0.0)))  # fmt: skip
    rng = np.random.default_rng(0)
    start, end = np.array([0.75, 0.10, -0.35]), np.array([0.55, 0.02, -0.25])
    period = 1.0 / RATE_HZ
    q = kinematics.ready_posture()
    next_hand = 0.0
    ticks, hands, both = [], [], []
    controller.observe_joints(kinematics.joint_names, q, 0.0, 0.0)
    for k in range(int(seconds * RATE_HZ)):
        now = k * period
        hand_cost = None
        if now >= next_hand - 1e-12:
            hand = start + (end - start) * minimum_jerk((now - 0.3) / 1.0)
            hand = hand + rng.normal(0.0, 0.001, 3)
            c = time.perf_counter()
            controller.observe_hand(hand, now, now)
            hand_cost = time.perf_counter() - c
            hands.append(hand_cost)
            next_hand += 1.0 / HAND_HZ
        controller.observe_joints(kinematics.joint_names, q, now, now)
        if k == 1:
            controller.start(now)
        c = time.perf_counter()
        setpoint = controller.tick(now)
        tick_cost = time.perf_counter() - c
        if setpoint is not None:
            q = setpoint.positions
            ticks.append(tick_cost)
            if hand_cost is not None:
                both.append(tick_cost + hand_cost)
    return {"tick": np.array(ticks), "observe_hand": np.array(hands),
            "cycle with a hand sample": np.array(both)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per row")
    args = parser.parse_args(argv)
    print(f"| goal_model / timing | what | n | mean (us) | p99 (us) | worst (us) | "
          f"budget {1e6 / RATE_HZ:.0f} us |")
    print("|---|---|---|---|---|---|---|")
    for goal_model, timing in (("observed", "fixed"), ("predicted", "fixed"),
                               ("observed", "coupled"), ("predicted", "coupled")):
        for what, costs in run(goal_model, timing, args.seconds).items():
            us = 1e6 * costs
            print(f"| {goal_model} / {timing} | {what} | {len(us)} | {us.mean():.0f} | "
                  f"{np.percentile(us, 99):.0f} | {us.max():.0f} | "
                  f"{'within' if np.percentile(us, 99) < 1e6 / RATE_HZ else 'OVER'} (p99) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
