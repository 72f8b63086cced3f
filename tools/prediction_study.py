"""Study on real handovers: predicting where and when the giver's reach ends.

Reads the pre-processed KTH handovers (Khanna, Björkman, Smith, RO-MAN 2023; pre-processing by
Fredberg 2023, MIT licence; see ../shared/data/kth_handovers/README.md) with a small reader of
its own (columns ``time, {x,y,z,dx,dy,dz,ddx,ddy,ddz}_{taker,giver}_RHand``; x and y are divided
by the chest-to-chest distance, taken as 1.25 m, z is in metres; the exchange is the last sample
before the padding), then

1. runs :class:`~dmp_handover.perception.reach_prediction.ReachPredictor` causally on the
   giver's hand and prints its error against the true exchange point (the giver's hand at the
   exchange) and against the exchange time, as a function of the fraction of the giver's reach
   completed (time from the file's start, the beginning of the reach, to the exchange), beside
   the observed hand;
2. simulates the taker with the project's DMP (decoupled, K = 300, critical damping, kv = D:
   the project's defaults) learned from one handover's taker path, driven by the giver's hand
   plus the learned exchange offset, for the options ``goal_model`` (observed, predicted) x
   ``timing`` (fixed, coupled), plus ``replay``; within pair and across pairs.

Nothing here is tuned on these pairs: the predictor's and the coupler's parameters are their
library defaults (chosen from the motor-control literature, see their modules).

Usage: ``python tools/prediction_study.py [--data DIR] [--out DIR] [--pairs 1-8]``
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from dmp_handover.dmp import DMP
from dmp_handover.dmp.timing import TimingCoupler
from dmp_handover.perception.reach_prediction import ReachEstimate, ReachPredictor

CHEST_DISTANCE_M = 1.25  # the README's scale of the processed files' x and y
TAKER_ONSET_SPEED = 0.05  # m/s, the project's onset threshold (perception.onset)
TAKER_ONSET_HOLD = 0.1  # s
DT = 0.02  # simulation step (s)
SETTLE_S = 1.0  # simulated past the exchange to find where the robot ends
ARRIVAL_TOLERANCE_M = 0.02
FRACTIONS = np.linspace(0.0, 1.0, 21)
OPTIONS = ("replay", "observed/fixed", "predicted/fixed", "observed/coupled",
           "predicted/coupled")
DMP_PARAMETERS = dict(formulation="decoupled", n_basis=50, K=300.0, D=None, alpha=4.0,
                      mu=0.7, sigma=0.05)


@dataclass
class Handover:
    name: str
    pair: int
    set: int
    number: int
    t: np.ndarray  # (n,) up to the exchange
    taker: np.ndarray  # (n, 3) metres
    taker_velocity: np.ndarray
    giver: np.ndarray
    onset: int  # index of the taker's onset

    @property
    def t_end(self) -> float:
        return float(self.t[-1])


def read_handover(path: Path) -> Handover:
    """One processed KTH file (columns and scale in the module docstring)."""
    match = re.fullmatch(r"P(\d+)_S(\d+)_handover_(\d+)\.csv", path.name)
    if match is None:
        raise ValueError(f"{path}: expected a name P<pair>_S<set>_handover_<n>.csv")
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    col = {name: k for k, name in enumerate(header)}

    def block(kind: str, who: str) -> np.ndarray:
        values = data[:, [col[f"{p}{a}_{who}_RHand"] for a in "xyz" for p in [kind]]].copy()
        values[:, :2] *= CHEST_DISTANCE_M
        return values

    velocities = np.hstack([block("d", "taker"), block("d", "giver"),
                            block("dd", "taker"), block("dd", "giver")])
    padded = np.all(velocities == 0.0, axis=1)
    end = int(np.argmax(padded)) - 1 if padded.any() else len(data) - 1
    keep = slice(0, end + 1)
    taker_velocity = block("d", "taker")[keep]
    speed = np.linalg.norm(taker_velocity, axis=1)
    t = data[keep, 0]
    onset = 0
    hold = max(1, round(TAKER_ONSET_HOLD / float(np.median(np.diff(t)))))
    for k in range(len(t) - hold):
        if np.all(speed[k : k + hold + 1] >= TAKER_ONSET_SPEED):
            onset = k
            break
    return Handover(path.name[:-4], int(match[1]), int(match[2]), int(match[3]), t,
                    block("", "taker")[keep], taker_velocity, block("", "giver")[keep], onset)


def predictions(ho: Handover) -> list[ReachEstimate]:
    predictor = ReachPredictor()
    return [predictor.update(t, g) for t, g in zip(ho.t, ho.giver, strict=True)]


# -- part 1: the predictor -------------------------------------------------------------------
def prediction_errors(handovers: list[Handover], estimates: dict[str, list[ReachEstimate]]):
    goal_err, endpoint_err, observed_err, time_err, confidence = [], [], [], [], []
    for ho in handovers:
        est = estimates[ho.name]
        n = len(ho.t) - 1
        exchange = ho.giver[-1]
        rows = [[], [], [], [], []]
        for q in FRACTIONS:
            e = est[round(q * n)]
            rows[0].append(np.linalg.norm(e.goal - exchange))
            fitted = np.isfinite(e.arrival_time)
            rows[1].append(np.linalg.norm((e.endpoint if fitted else e.hand) - exchange))
            rows[2].append(np.linalg.norm(e.hand - exchange))
            rows[3].append(e.arrival_time - ho.t_end if e.reliable else math.nan)
            rows[4].append(e.confidence)
        for target, row in zip((goal_err, endpoint_err, observed_err, time_err, confidence),
                               rows, strict=True):
            target.append(row)
    return tuple(np.array(x) for x in (goal_err, endpoint_err, observed_err, time_err,
                                       confidence))


# -- part 2: the taker simulated ---------------------------------------------------------------
@dataclass
class Demo:
    dmp: DMP
    offset: np.ndarray
    spline: CubicHermiteSpline
    start: float
    lag: float


def learn_demo(ho: Handover, est: list[ReachEstimate]) -> Demo:
    """DMP of the taker's path from its onset to the exchange (resampled at 100 Hz through the
    file's own positions and velocities), the exchange offset taker - giver at the end, and the
    exchange lag: the exchange time minus the giver's predicted arrival (median over the
    demonstration's reliable estimates; the transfer's duration plus the model's bias), learned
    from the demonstration like the offset."""
    k = ho.onset
    spline = CubicHermiteSpline(ho.t[k:], ho.taker[k:], ho.taker_velocity[k:], axis=0)
    t = np.arange(ho.t[k], ho.t_end + 1e-9, DT)
    if t[-1] < ho.t_end - 1e-9:
        t = np.append(t, ho.t_end)
    y = spline(t)
    dmp = DMP.learn(t - t[0], y, kv=0.0, **DMP_PARAMETERS)
    dmp = dmp.with_parameters(kv=dmp.D)  # kv = D (the project's decoupled_kv)
    dmp.step_table(DT)
    arrivals = [e.arrival_time for e in est if e.reliable]
    lag = ho.t_end - float(np.median(arrivals)) if arrivals else 0.0
    return Demo(dmp, ho.taker[-1] - ho.giver[-1], spline, float(ho.t[k]), lag)


def simulate(demo: Demo, ho: Handover, est: list[ReachEstimate], option: str) -> np.ndarray:
    """Robot positions at ``ho.t[onset:] `` and at the settled end; (m, 3) and (3,)."""
    t_start = float(ho.t[ho.onset])
    x0 = ho.taker[ho.onset]
    steps = math.ceil((ho.t_end + SETTLE_S - t_start) / DT)
    times = t_start + DT * np.arange(steps + 1)
    if option == "replay":
        local = np.clip(times - t_start + demo.start, demo.start, demo.spline.x[-1])
        path = x0 + demo.spline(local) - demo.spline(demo.start)
        return times, path
    goal_model, timing = option.split("/")
    integrator = demo.dmp.start(x0=x0)
    # the DMP's u = 1 is its demonstration's exchange: coupled to the predicted exchange
    coupler = TimingCoupler(demo.dmp.tau, 1.0) if timing == "coupled" else None
    path = np.empty((steps + 1, 3))
    path[0] = x0
    index = np.searchsorted(ho.t, times, side="right") - 1  # latest sample at each time
    x = x0
    for k in range(steps):
        e = est[index[k]]
        goal = (e.goal if goal_model == "predicted" else e.hand) + demo.offset
        if coupler is not None:
            arrival = e.arrival_time + demo.lag if e.reliable else math.nan
            integrator.set_tau(coupler.update(times[k], integrator.normalised_time,
                                              float(np.linalg.norm(goal - x)), arrival))
        x = integrator.step(DT, np.asarray(goal, dtype=float))
        path[k + 1] = x
    return times, path


def metrics(ho: Handover, times: np.ndarray, path: np.ndarray) -> dict[str, float]:
    sample_t = ho.t[ho.onset :]
    robot = np.column_stack([np.interp(sample_t, times, path[:, j]) for j in range(3)])
    taker = ho.taker[ho.onset :]
    rmse = float(np.sqrt(np.mean(np.sum((robot - taker) ** 2, axis=1))))
    final = float(np.linalg.norm(robot[-1] - taker[-1]))
    away = np.linalg.norm(path - path[-1], axis=1) > ARRIVAL_TOLERANCE_M
    last = np.flatnonzero(away)
    arrival = float(times[last[-1] + 1] if len(last) else times[0]) - ho.t_end
    within = times <= ho.t_end + 1e-9
    speed = np.linalg.norm(np.diff(path[within], axis=0), axis=1) / DT
    taker_peak = float(np.max(np.linalg.norm(ho.taker_velocity[ho.onset :], axis=1)))
    return {"rmse": rmse, "final": final, "arrival": arrival,
            "speed_ratio": float(np.max(speed, initial=0.0)) / taker_peak}


def run_protocol(demo_of: dict[str, Handover], drives: dict[str, list[Handover]],
                 estimates: dict[str, list[ReachEstimate]]) -> dict[str, list[dict]]:
    results: dict[str, list[dict]] = {o: [] for o in OPTIONS}
    for key, demo_ho in demo_of.items():
        demo = learn_demo(demo_ho, estimates[demo_ho.name])
        for ho in drives[key]:
            for option in OPTIONS:
                times, path = simulate(demo, ho, estimates[ho.name], option)
                results[option].append(metrics(ho, times, path) | {"name": ho.name})
    return results


def summary_rows(results: dict[str, list[dict]]) -> list[tuple]:
    rows = []
    for option, items in results.items():
        rmse = np.array([r["rmse"] for r in items])
        final = np.array([r["final"] for r in items])
        arrival = np.array([r["arrival"] for r in items])
        ratio = np.array([r["speed_ratio"] for r in items])
        rows.append((option, len(items), 1000 * rmse.mean(), 1000 * final.mean(),
                     float(np.mean(np.abs(arrival))), float(np.median(arrival)),
                     float(np.median(ratio)), float(ratio.max())))
    return rows


def print_table(title: str, rows: list[tuple], reference: str = "observed/fixed") -> None:
    print(f"\n### {title}\n")
    print("| option | n | RMSE to taker, mean (mm) | vs decoupled_kv | final error, mean (mm) "
          "| arrival error, mean abs / median (s) | peak speed ratio, median / worst |")
    print("|---|---|---|---|---|---|---|")
    base = {r[0]: r for r in rows}[reference][2]
    for option, n, rmse, final, arr_abs, arr_med, ratio_med, ratio_max in rows:
        label = "decoupled_kv (observed/fixed)" if option == reference else option
        print(f"| {label} | {n} | {rmse:.1f} | {100 * (rmse / base - 1):+.0f} % | {final:.1f} "
              f"| {arr_abs:.2f} / {arr_med:+.2f} | {ratio_med:.2f} / {ratio_max:.2f} |")


def figure(out: Path, errors, example: tuple) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    goal_err, endpoint_err, observed_err, time_err, confidence = errors
    pct = 100 * FRACTIONS
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    ax = axes[0]
    for data, label, color in ((observed_err, "observed hand (baseline)", "0.4"),
                               (endpoint_err, "fitted end point (raw)", "tab:orange"),
                               (goal_err, "predicted goal (with fallback)", "tab:blue")):
        ax.plot(pct, 1000 * np.mean(data, axis=0), color=color, label=label + ", mean")
        lo, hi = np.percentile(1000 * data, [25, 75], axis=0)
        ax.fill_between(pct, lo, hi, color=color, alpha=0.15)
    ax.set_xlabel("giver's reach completed (% of the time to the exchange)")
    ax.set_ylabel("error to the exchange point (mm)")
    ax.set_title("Where: mean, band = 25-75 %")
    ax.legend(fontsize=8)
    ax = axes[1]
    med = np.nanmedian(time_err, axis=0)
    lo, hi = np.nanpercentile(time_err, [25, 75], axis=0)
    ax.plot(pct, med, color="tab:blue", label="predicted arrival - exchange time, median")
    ax.fill_between(pct, lo, hi, color="tab:blue", alpha=0.15)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax2 = ax.twinx()
    ax2.plot(pct, np.mean(confidence, axis=0), color="tab:green", ls="--", label="confidence")
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("mean confidence", color="tab:green")
    ax.set_xlabel("giver's reach completed (%)")
    ax.set_ylabel("s")
    ax.set_title("When (where the estimate is used)")
    ax.legend(fontsize=8, loc="lower right")
    ax = axes[2]
    ho, paths = example
    ax.plot(ho.t, ho.taker[:, 0], color="k", lw=2, label="real taker x")
    ax.plot(ho.t, ho.giver[:, 0], color="0.6", lw=1, label="giver x")
    for option, (times, path) in paths.items():
        keep = times <= ho.t_end + 0.3
        ax.plot(times[keep], path[keep, 0], label=option)
    ax.axvline(ho.t_end, color="0.5", ls=":", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("x, chest-to-chest frame (m)")
    ax.set_title(f"{ho.name}: the taker and the options")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "prediction_study.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path,
                        default=Path(__file__).resolve().parents[1].parent.parent
                        / "shared/data/kth_handovers/processed")
    parser.add_argument("--out", type=Path, default=Path("out/prediction_study"))
    parser.add_argument("--pairs", default="1-8")
    args = parser.parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)  # progress as it comes
    low, high = (int(v) for v in args.pairs.split("-"))
    files = sorted(args.data.glob("P*_S*_handover_*.csv"))
    handovers = [read_handover(f) for f in files]
    handovers = [h for h in handovers if low <= h.pair <= high]
    if not handovers:
        print(f"no processed handovers of pairs {args.pairs} in {args.data}", file=sys.stderr)
        return 2
    handovers.sort(key=lambda h: (h.pair, h.set, h.number))
    args.out.mkdir(parents=True, exist_ok=True)
    clock = time.perf_counter()
    estimates = {h.name: predictions(h) for h in handovers}
    updates = sum(len(h.t) for h in handovers)
    print(f"{len(handovers)} handovers, pairs {args.pairs}; predictor: {updates} updates in "
          f"{time.perf_counter() - clock:.1f} s (24 Hz input: every sample refits)")
    errors = prediction_errors(handovers, estimates)
    goal_err, endpoint_err, observed_err, time_err, confidence = errors
    print("\n### The predictor against the true exchange point (giver's hand at the exchange)\n")
    print("| reach completed | predicted goal, mean / median (mm) | raw end point, mean (mm) "
          "| observed hand, mean / median (mm) | arrival - exchange, median / mean abs (s) "
          "| confidence, mean |")
    print("|---|---|---|---|---|---|")
    for j in range(0, len(FRACTIONS), 2):
        te = time_err[:, j]
        te = te[np.isfinite(te)]
        timing = f"{np.median(te):+.2f} / {np.mean(np.abs(te)):.2f}" if len(te) else "-"
        print(f"| {100 * FRACTIONS[j]:.0f} % | {1000 * goal_err[:, j].mean():.0f} / "
              f"{1000 * np.median(goal_err[:, j]):.0f} | {1000 * endpoint_err[:, j].mean():.0f} "
              f"| {1000 * observed_err[:, j].mean():.0f} / "
              f"{1000 * np.median(observed_err[:, j]):.0f} | {timing} "
              f"| {confidence[:, j].mean():.2f} |")

    by_pair: dict[int, list[Handover]] = {}
    for h in handovers:
        by_pair.setdefault(h.pair, []).append(h)
    clock = time.perf_counter()
    within = run_protocol(
        {f"P{p}": hs[0] for p, hs in by_pair.items()},
        {f"P{p}": hs[1:] for p, hs in by_pair.items()}, estimates,
    )
    print_table("Within pair: learn from each pair's first handover, drive the pair's others "
                "(in-sample for the pair)", summary_rows(within))
    for source in (1, 5):
        if source not in by_pair:
            continue
        across = run_protocol(
            {f"P{source}": by_pair[source][0]},
            {f"P{source}": [h for h in handovers if h.pair != source]}, estimates,
        )
        print_table(f"Across pairs: learn from pair {source}'s first handover, drive the other "
                    "pairs", summary_rows(across))
    print(f"\nsimulations: {time.perf_counter() - clock:.1f} s")
    example_ho = by_pair[min(by_pair)][1]
    first = by_pair[min(by_pair)][0]
    demo = learn_demo(first, estimates[first.name])
    paths = {o: simulate(demo, example_ho, estimates[example_ho.name], o) for o in OPTIONS}
    print(f"figure: {figure(args.out, errors, (example_ho, paths))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
