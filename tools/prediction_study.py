"""Study on real handovers: the predicted goal against the truth, and what oracles would give.

Reads handovers with the project's importer and segmentation
(:func:`dmp_handover.experiment.pairs.read_handovers`: KTH processed CSV files, raw folders or
bags; Khanna, Björkman, Smith, RO-MAN 2023, MIT licence), then

1. runs the ``predicted`` goal model (:class:`~dmp_handover.control.GoalModel`, the causal reach
   predictor the controller runs; ``Trial.giver_estimates``) on each giver's hand and prints,
   and draws, its error against the true exchange point (the giver's de-noised hand at the
   exchange) and its predicted arrival against the exchange time, as a function of the
   fraction of the giver's reach completed (time from the file's start, when the giver's hand
   leaves its pick-up zone, to the exchange), beside the observed hand;
2. within pair (each pair's demonstration, :func:`~dmp_handover.experiment.pairs.
   choose_demonstration`), drives ``decoupled_kv`` (the controller's motion,
   :mod:`dmp_handover.experiment.evaluate`) with oracles the robot cannot have: the goal = the
   true exchange point from the start, and/or tau scaled so that the DMP's demonstration ends
   at the true exchange time: how much a perfect goal prediction or a perfect timing could win
   at most, under the evaluation's protocol (the robot starts at rest at the taker's onset).

The option rows themselves (``predicted``, ``coupled``, ``predicted_coupled``) are
``dmp-handover evaluate --design both``'s. Nothing here is tuned: the predictor's constants are
its library defaults.

Usage: ``python tools/prediction_study.py FILES... [--out DIR]``
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dmp_handover.control.motion_clock import ArrivalHistory, ClockedMotion, Coupling, GoalHistory
from dmp_handover.experiment import evaluate, metrics, pairs
from dmp_handover.experiment.learn import learn_demonstration
from dmp_handover.experiment.settings import DEFAULT_SETTINGS

FRACTIONS = np.linspace(0.0, 1.0, 11)


class _FixedTau:
    """A 'coupler' that holds one tau (the oracle timing)."""

    def __init__(self, tau: float) -> None:
        self.tau = tau

    def update(self, *_args: object) -> float:
        return self.tau


def prediction_errors(trials):
    """Per trial and reach fraction: predicted point error, observed hand error (m), predicted
    arrival minus exchange (s, nan when unreliable), confidence."""
    out = np.full((4, len(trials), len(FRACTIONS)), np.nan)
    for i, trial in enumerate(trials):
        estimates = trial.giver_estimates
        times = np.array([e.time for e in estimates])
        truth = metrics.smooth_track(trial.t_giver, trial.giver, [trial.exchange_time])[0]
        t0 = trial.t_giver[0]
        for j, q in enumerate(FRACTIONS):
            k = int(np.searchsorted(times, t0 + q * (trial.exchange_time - t0) + 1e-9)) - 1
            e = estimates[max(k, 0)]
            out[0, i, j] = np.linalg.norm(e.point - truth)
            out[1, i, j] = np.linalg.norm(trial.giver[max(k, 0)] - truth)
            out[2, i, j] = e.arrival_time - trial.exchange_time
            out[3, i, j] = e.confidence
    return out


def oracle_rows(by_pair):
    """Mean RMSE / final error to the taker (m) of decoupled_kv with the oracles, within pair."""
    names = ("decoupled_kv", "oracle goal", "oracle tau", "oracle goal + tau")
    scores = {n: [] for n in names}
    for handovers in by_pair.values():
        demo = pairs.choose_demonstration(handovers)
        base = learn_demonstration(demo.demonstration, DEFAULT_SETTINGS)
        dmp = evaluate.formulation_dmps(base, DEFAULT_SETTINGS)["decoupled_kv"]
        offset = evaluate.exchange_offset_of(base)
        for h in handovers:
            if h is demo:
                continue
            trial = h.trial
            plan = evaluate.plan_trial(trial, goal_offset=offset)
            inputs = plan.estimated
            truth = metrics.smooth_track(trial.t_giver, trial.giver, [trial.exchange_time])[0]
            tau = dmp.tau * (trial.exchange_time - trial.onset_time) / float(base.demo_t[-1])
            for name in names:
                goal_inputs = inputs
                if "goal" in name:
                    goal_inputs = replace(inputs, goals=np.tile(truth + offset,
                                                                (len(inputs.goals), 1)),
                                          velocities=np.zeros_like(inputs.goals))  # fmt: skip
                if "tau" in name:
                    goals = GoalHistory(maxlen=len(goal_inputs.goal_times) + 1)
                    for t, g, v in zip(goal_inputs.goal_times.tolist(), goal_inputs.goals,
                                       goal_inputs.velocities, strict=True):  # fmt: skip
                        goals.append(t, g, v)
                    motion = ClockedMotion(dmp, plan.x0, goal_inputs.t_start, goal_inputs.grid_s,
                                           goals, Coupling(_FixedTau(tau), ArrivalHistory()))
                    path = evaluate.DrivenPath(goal_inputs.times, np.array(
                        [motion.sample(t)[0] for t in goal_inputs.times.tolist()]))  # fmt: skip
                else:
                    path = evaluate._run(dmp, goal_inputs, plan.x0)
                s = evaluate.score(trial, path, offset)
                scores[name].append((s.rmse_m, s.final_error_to_partner_m))
    return {n: np.array(v) for n, v in scores.items()}


def figure(out: Path, errors) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    point, hand, arrival, confidence = errors
    pct = 100 * FRACTIONS
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4))
    ax = axes[0]
    for data, label, color in ((hand, "observed hand (the paper's goal)", "0.4"),
                               (point, "predicted goal (goal_model: predicted)", "tab:blue")):
        ax.plot(pct, 1e3 * np.nanmean(data, axis=0), color=color, label=label + ", mean")
        lo, hi = np.nanpercentile(1e3 * data, [25, 75], axis=0)
        ax.fill_between(pct, lo, hi, color=color, alpha=0.15)
    ax.set_xlabel("giver's reach completed (% of the time from the file's start to the exchange)")
    ax.set_ylabel("distance to the true exchange point (mm)")
    ax.set_title("Where: mean, band 25-75 %")
    ax.legend(fontsize=8)
    ax = axes[1]
    ax.plot(pct, np.nanmedian(arrival, axis=0), color="tab:blue",
            label="predicted arrival - exchange, median (reliable estimates)")
    lo, hi = np.nanpercentile(arrival, [25, 75], axis=0)
    ax.fill_between(pct, lo, hi, color="tab:blue", alpha=0.15)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax2 = ax.twinx()
    ax2.plot(pct, np.nanmean(confidence, axis=0), color="tab:green", ls="--")
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("mean confidence (dashed)", color="tab:green")
    ax.set_xlabel("giver's reach completed (%)")
    ax.set_ylabel("s")
    ax.set_title("When")
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    path = out / "prediction_vs_reach_fraction.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sources", nargs="+", type=Path, help="KTH files, raw folders or bags")
    parser.add_argument("--out", type=Path, default=Path("out/prediction_study"))
    parser.add_argument("--no-oracles", action="store_true", help="skip part 2")
    args = parser.parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)
    clock = time.perf_counter()
    handovers, skipped = pairs.read_handovers(args.sources, progress=False)
    if not handovers:
        print("sources: no usable handover", file=sys.stderr)
        return 2
    trials = [h.trial for h in handovers]
    errors = prediction_errors(trials)
    n_pairs = len({h.pair for h in handovers})
    print(f"{len(trials)} handovers of {n_pairs} pairs ({len(skipped)} skipped); goal model: "
          f"{time.perf_counter() - clock:.0f} s\n")
    print("| reach completed | predicted goal, mean / median (mm) | observed hand, mean / median "
          "(mm) | predicted arrival - exchange, median / mean abs (s) | used (confidence > 0) "
          "| confidence, mean |")
    print("|---|---|---|---|---|---|")
    point, hand, arrival, confidence = errors
    for j, q in enumerate(FRACTIONS):
        a = arrival[:, j][np.isfinite(arrival[:, j])]
        when = f"{np.median(a):+.2f} / {np.mean(np.abs(a)):.2f}" if len(a) else "-"
        print(f"| {100 * q:.0f} % | {1e3 * point[:, j].mean():.0f} / "
              f"{1e3 * np.median(point[:, j]):.0f} | {1e3 * hand[:, j].mean():.0f} / "
              f"{1e3 * np.median(hand[:, j]):.0f} | {when} | {len(a)}/{len(trials)} "
              f"| {confidence[:, j].mean():.2f} |")
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"\nfigure: {figure(args.out, errors)}")
    if not args.no_oracles:
        by_pair: dict[int, list] = {}
        for h in handovers:
            by_pair.setdefault(h.pair, []).append(h)
        rows = oracle_rows(by_pair)
        reference = rows["decoupled_kv"][:, 0].mean()
        print("\n| within pair, decoupled_kv with | n | RMSE to the taker mean (mm) | vs "
              "decoupled_kv | final error to the taker's hand mean (mm) |")
        print("|---|---|---|---|---|")
        for name, v in rows.items():
            print(f"| {name} | {len(v)} | {1e3 * v[:, 0].mean():.1f} | "
                  f"{100 * (v[:, 0].mean() / reference - 1):+.0f} % | {1e3 * v[:, 1].mean():.1f} |")
    print(f"\n{time.perf_counter() - clock:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
