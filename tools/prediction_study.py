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
2. what any method could reach under the evaluation's protocol (the robot starts at rest at
   the taker's onset, which in most processed files is the first sample, the taker already
   moving): within pair (each pair's demonstration, :func:`~dmp_handover.experiment.pairs.
   choose_demonstration`, drives the pair's other handovers) and across pairs (the next
   pair's), ``decoupled_kv`` (the controller's motion, :mod:`dmp_handover.experiment.
   evaluate`) at the paper's mu and at :data:`EARLY_MU`, and with oracles the robot cannot
   have: the goal = the true exchange point from the start, and/or tau scaled so that the
   DMP's demonstration ends at the true exchange time; and minimum-jerk reaches from rest told
   both (to the giver's exchange point plus the offset, or to the taker's own exchange point);
3. the spread of the exchange offset between handovers: what a constant offset leaves of the
   final error to the taker with a perfect goal and timing.

The option rows themselves (``predicted``, ``coupled``, ``predicted_coupled``) are
``dmp-handover evaluate --design both``'s. Nothing here is tuned: the predictor's constants are
its library defaults.

Usage: ``python tools/prediction_study.py FILES... [--out DIR]``
"""

from __future__ import annotations

import argparse
import math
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


#: The goal weighting's centre of the rows "mu 0.4": of 0.7, 0.5, 0.4, 0.3 and 0.2 the lowest
#: within-pair RMSE on all eight KTH pairs (across pairs 0.3 was 0.7 mm lower), in-sample;
#: docs/prediction_study.md chooses on pairs 1-4 and checks on pairs 5-8, where the gain does
#: not hold.
EARLY_MU = 0.4
BOUND_ROWS = (
    f"decoupled_kv (the paper, mu {DEFAULT_SETTINGS.mu:g})",
    f"decoupled_kv, mu {EARLY_MU:g}",
    "oracle goal",
    "oracle tau",
    "oracle goal + tau",
    f"oracle goal + tau, mu {EARLY_MU:g}",
    "oracle minimum jerk to the giver's exchange point + offset",
    "oracle minimum jerk to the taker's exchange point",
)


def minimum_jerk_path(t, t0: float, duration: float, x0, xf):
    """A minimum-jerk reach from rest at x0 (time t0) to xf in ``duration`` (Flash and Hogan
    1985), held at xf after it."""
    from dmp_handover.perception.reach_prediction import minimum_jerk

    return x0 + (xf - x0) * minimum_jerk((np.asarray(t) - t0) / duration)[:, None]


def _with_tau(dmp, inputs, x0, tau: float):
    goals = GoalHistory(maxlen=len(inputs.goal_times) + 1)
    for t, g, v in zip(inputs.goal_times.tolist(), inputs.goals, inputs.velocities,
                       strict=True):  # fmt: skip
        goals.append(t, g, v)
    motion = ClockedMotion(dmp, x0, inputs.t_start, inputs.grid_s, goals,
                           Coupling(_FixedTau(tau), ArrivalHistory()))  # fmt: skip
    return evaluate.DrivenPath(inputs.times, np.array(
        [motion.sample(t)[0] for t in inputs.times.tolist()]))  # fmt: skip


def bound_rows(by_pair, design: str):
    """Per row of :data:`BOUND_ROWS`: (rmse, final error to the taker, arrival error, speed
    ratio) of every driven handover, ``design`` "within" (each pair's demonstration drives the
    pair's other handovers) or "across" (the next pair's), under the evaluation's protocol
    (the robot starts at rest at the taker's onset). The oracles are told what no robot
    knows: the exchange point from the start (the giver's de-noised hand at the exchange, plus
    the demonstration's offset; or the taker's own hand there) and/or the exchange time (tau
    scaled so that the demonstration ends at it)."""
    order = sorted(by_pair)
    scores = {n: [] for n in BOUND_ROWS}
    for k, p in enumerate(order):
        demo = pairs.choose_demonstration(by_pair[p])
        base = learn_demonstration(demo.demonstration, DEFAULT_SETTINGS)
        dmp = evaluate.formulation_dmps(base, DEFAULT_SETTINGS)["decoupled_kv"]
        early = dmp.with_parameters(mu=EARLY_MU)
        offset = evaluate.exchange_offset_of(base)
        driven = ([h for h in by_pair[p] if h is not demo] if design == "within"
                  else by_pair[order[(k + 1) % len(order)]])  # fmt: skip
        for h in driven:
            trial = h.trial
            plan = evaluate.plan_trial(trial, goal_offset=offset)
            inputs, t = plan.estimated, plan.estimated.times
            giver = metrics.smooth_track(trial.t_giver, trial.giver, [trial.exchange_time])[0]
            taker = metrics.smooth_track(trial.t_receiver, trial.receiver,
                                         [trial.exchange_time])[0]  # fmt: skip
            told = replace(inputs, goals=np.tile(giver + offset, (len(inputs.goals), 1)),
                           velocities=np.zeros_like(inputs.goals))  # fmt: skip
            approach = trial.exchange_time - trial.onset_time
            tau = dmp.tau * approach / float(base.demo_t[-1])
            paths = [
                evaluate._run(dmp, inputs, plan.x0),
                evaluate._run(early, inputs, plan.x0),
                evaluate._run(dmp, told, plan.x0),
                _with_tau(dmp, inputs, plan.x0, tau),
                _with_tau(dmp, told, plan.x0, tau),
                _with_tau(early, told, plan.x0, tau),
            ]
            for end in (giver + offset, taker):
                path = minimum_jerk_path(t, trial.onset_time, approach, plan.x0, end)
                paths.append(evaluate.DrivenPath(t, path))
            for name, s in zip(BOUND_ROWS, evaluate.score_paths(trial, paths, offset),
                               strict=True):  # fmt: skip
                arrival = math.nan if s.arrival_time_error_s is None else s.arrival_time_error_s
                scores[name].append((s.rmse_m, s.final_error_to_partner_m, arrival,
                                     s.peak_speed_ratio))  # fmt: skip
    return {n: np.array(v) for n, v in scores.items()}


def offset_spread(by_pair) -> tuple[float, float]:
    """Mean distance (m) of each handover's exchange offset (taker minus giver at the exchange,
    both de-noised) from its pair's mean offset, and from the mean over every pair: the final
    error to the taker a constant offset leaves with a perfect goal and timing."""
    per_pair, everyone = [], []
    for handovers in by_pair.values():
        offsets = np.array([
            metrics.smooth_track(h.trial.t_receiver, h.trial.receiver, [h.trial.exchange_time])[0]
            - metrics.smooth_track(h.trial.t_giver, h.trial.giver, [h.trial.exchange_time])[0]
            for h in handovers])  # fmt: skip
        per_pair.append(np.linalg.norm(offsets - offsets.mean(axis=0), axis=1))
        everyone.append(offsets)
    everyone = np.vstack(everyone)
    return (float(np.concatenate(per_pair).mean()),
            float(np.linalg.norm(everyone - everyone.mean(axis=0), axis=1).mean()))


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
    parser.add_argument("--no-oracles", action="store_true", help="skip parts 2 and 3")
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
        moving = np.mean([h.trial.already_moving for h in handovers])
        within, across = offset_spread(by_pair)
        print(f"\nthe taker already moves at the first sample in {100 * moving:.0f} % of the "
              f"handovers; exchange offset, mean distance from the pair's mean "
              f"{1e3 * within:.0f} mm, from the mean over every pair {1e3 * across:.0f} mm")
        for design in ("within", "across"):
            if design == "across" and len(by_pair) < 2:
                continue
            rows = bound_rows(by_pair, design)
            reference = rows[BOUND_ROWS[0]][:, 0].mean()
            print(f"\n| {design} pair(s) | n | RMSE to the taker mean (mm) | vs decoupled_kv | "
                  "final error to the taker mean (mm) | abs(arrival error) mean (s) | peak "
                  "speed ratio median / worst |")
            print("|---|---|---|---|---|---|---|")
            for name, v in rows.items():
                print(f"| {name} | {len(v)} | {1e3 * v[:, 0].mean():.1f} | "
                      f"{100 * (v[:, 0].mean() / reference - 1):+.0f} % | "
                      f"{1e3 * v[:, 1].mean():.1f} | {np.nanmean(np.abs(v[:, 2])):.2f} | "
                      f"{np.median(v[:, 3]):.2f} / {v[:, 3].max():.2f} |")
    print(f"\n{time.perf_counter() - clock:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
