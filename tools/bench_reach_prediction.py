"""Cost of the reach predictor and of the coupled DMP step in a 500 Hz loop.

Feeds a synthetic 0.45 m reach (minimum jerk, 1.1 s, 1 mm noise) sampled at 500 Hz to
:class:`ReachPredictor` and steps a DMP with a :class:`TimingCoupler`; prints the cost per
cycle (mean, 99th percentile, worst). Usage: ``python tools/bench_reach_prediction.py``.
"""

from __future__ import annotations

import time

import numpy as np

from dmp_handover.dmp import DMP
from dmp_handover.dmp.timing import TimingCoupler
from dmp_handover.perception.reach_prediction import ReachPredictor, minimum_jerk

RATE_HZ = 500.0


def main() -> None:
    dt = 1.0 / RATE_HZ
    t = np.arange(0.0, 3.0, dt)
    start, end = np.array([-0.55, -0.25, -0.2]), np.array([-0.15, -0.05, 0.0])
    hand = start + (end - start) * minimum_jerk((t - 0.4) / 1.1)[:, None]
    hand += np.random.default_rng(0).normal(0.0, 0.001, hand.shape)
    demo_t = np.linspace(0.0, 1.0, 200)
    dmp = DMP.learn(demo_t, np.column_stack([0.4 * minimum_jerk(demo_t)] * 3), K=300.0)
    dmp = dmp.with_parameters(kv=dmp.D)
    dmp.step_table(dt)
    rows = []
    for label in ("predictor.update", "predictor + coupler + DMP step (coupled)",
                  "DMP step alone (fixed tau)"):
        predictor = ReachPredictor()
        integrator = dmp.start(x0=np.zeros(3))
        coupler = TimingCoupler(dmp.tau)
        costs = np.empty(len(t))
        for k in range(len(t)):
            c = time.perf_counter()
            if label.startswith("predictor"):
                e = predictor.update(t[k], hand[k])
            if label.startswith("predictor +"):
                goal = e.goal
                if e.reliable:
                    integrator.set_tau(coupler.update(t[k], integrator.normalised_time, 0.1,
                                                      e.arrival_time))
                integrator.step(dt, goal)
            elif label.startswith("DMP"):
                integrator.step(dt, hand[k])
            costs[k] = time.perf_counter() - c
        rows.append((label, 1e6 * costs.mean(), 1e6 * np.percentile(costs, 99),
                     1e6 * costs.max()))
    print(f"| per {RATE_HZ:.0f} Hz cycle | mean (us) | p99 (us) | worst (us) |")
    print("|---|---|---|---|")
    for label, mean, p99, worst in rows:
        print(f"| {label} | {mean:.1f} | {p99:.0f} | {worst:.0f} |")


if __name__ == "__main__":
    main()
