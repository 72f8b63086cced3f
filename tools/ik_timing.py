"""Time LwrKinematics.solve in a control loop and inverse off-line; print a table.

Usage: python tools/ik_timing.py [--calls N]

The loop call is one warm-started iteration per control cycle (500 Hz), the tool following a
handover-like path in front of the shoulder, with the velocity bound of the cycle; three
orientation modes (free, palm normal toward the partner, full handover rotation). Timing on a
shared machine is noisy: the median is the figure to quote, p99 shows the interference, p5 is
near what an idle core gives.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dmp_handover.kinematics import LwrKinematics


def _loop(k: LwrKinematics, calls: int, **task) -> tuple[np.ndarray, float]:
    dt = 0.002
    start = k.forward(k.ready_posture())[:3, 3]
    goal = np.array([0.55, 0.15, -0.3])
    bound = k.velocity_limit * dt
    q = k.ready_posture()
    times = np.empty(calls)
    worst = 0.0
    for i in range(calls):
        s = 0.5 - 0.5 * np.cos(2 * np.pi * i * dt / 2.4)  # to the goal and back, 2.4 s
        target = start + s * (goal - start)
        t0 = time.perf_counter()
        result = k.solve(target, q, max_joint_step=bound, **task)
        times[i] = time.perf_counter() - t0
        q = result.q
        worst = max(worst, result.position_error_m)
    return times * 1e6, worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    args = parser.parse_args()
    k = LwrKinematics()
    partner = np.array([1.0, 0.0, 0.0])
    modes = {
        "position only": {},
        "palm normal": {"palm_normal": partner},
        "full rotation": {"rotation": k.handover_rotation(partner)},
    }
    header = f"{'solve, 1 iteration, 500 Hz loop':34s} {'median us':>10s} {'p99 us':>8s}"
    print(f"{header} {'p5 us':>7s} {'max err mm':>11s}")
    for name, task in modes.items():
        _loop(k, 500, **task)  # warm-up
        times, worst = _loop(k, args.calls, **task)
        print(
            f"{name:34s} {np.median(times):10.1f} {np.percentile(times, 99):8.1f} "
            f"{np.percentile(times, 5):7.1f} {worst * 1e3:11.4f}"
        )
    rng = np.random.default_rng(0)
    times, errors = [], []
    for q in rng.uniform(k.lower, k.upper, size=(200, 7)):
        target = k.forward(q)[:3, 3]
        t0 = time.perf_counter()
        result = k.inverse_result(target, k.ready_posture())
        times.append(time.perf_counter() - t0)
        errors.append(result.position_error_m)
    times = np.array(times) * 1e3
    print(
        f"{'inverse, random targets (200)':34s} {np.median(times) * 1e3:10.0f} "
        f"{np.percentile(times, 99) * 1e3:8.0f} {np.percentile(times, 5) * 1e3:7.0f} "
        f"{max(errors) * 1e3:11.4f}"
    )


if __name__ == "__main__":
    main()
