"""Summaries, paper-claim checks and the Markdown report of ``dmp-handover evaluate``.

Works on the result rows of ``metrics.json`` (docs/metrics.md): dictionaries with ``bag``,
``formulation``, ``rmse_m``, ``final_error_m``, ``reversal_m``, ``time_to_goal_s`` (float or None)
and ``peak_speed_mps``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dmp_handover.experiment.variants import OPTION_VARIANTS, OPTIONS, VARIANTS

#: The variants of the tables (:data:`~dmp_handover.experiment.variants.VARIANTS`).
FORMULATIONS = VARIANTS

#: Final-error bound of claim (b) (m).
FINAL_ERROR_BOUND_M = 0.02


@dataclass(frozen=True)
class FormulationSummary:
    """Aggregates of one formulation over the evaluated sequences."""

    formulation: str
    n: int
    rmse_mean: float
    rmse_worst: float
    final_error_mean: float
    final_error_worst: float
    reversal_mean: float
    reversal_worst: float
    time_to_goal_mean: float | None  # over the sequences where the goal was reached
    n_reached: int
    peak_speed_mean: float
    peak_speed_ratio_worst: float | None  # generated / recorded partner's, worst sequence
    partner_time_to_exchange_mean: float | None  # the human partner's onset-to-exchange time


@dataclass(frozen=True)
class Claim:
    """One claim of the paper checked on the data."""

    label: str
    statement: str
    holds: bool
    evidence: str


def _rows(results: Sequence[Mapping], formulation: str) -> list[Mapping]:
    return [r for r in results if r["formulation"] == formulation]


def summarise(results: Sequence[Mapping]) -> dict[str, FormulationSummary]:
    """Mean and worst of every metric per formulation.

    Parameters
    ----------
    results : sequence of mapping
        ``metrics.json`` result rows.

    Returns
    -------
    dict
        Formulation name -> :class:`FormulationSummary`, in :data:`FORMULATIONS` order, only for
        formulations present in ``results``.
    """
    out = {}
    for name in FORMULATIONS:
        rows = _rows(results, name)
        if not rows:
            continue
        rmse = np.array([r["rmse_m"] for r in rows])
        final = np.array([r["final_error_m"] for r in rows])
        rev = np.array([r["reversal_m"] for r in rows])
        ttg = [r["time_to_goal_s"] for r in rows if r["time_to_goal_s"] is not None]
        out[name] = FormulationSummary(
            formulation=name,
            n=len(rows),
            rmse_mean=float(rmse.mean()),
            rmse_worst=float(rmse.max()),
            final_error_mean=float(final.mean()),
            final_error_worst=float(final.max()),
            reversal_mean=float(rev.mean()),
            reversal_worst=float(rev.max()),
            time_to_goal_mean=float(np.mean(ttg)) if ttg else None,
            n_reached=len(ttg),
            peak_speed_mean=float(np.mean([r["peak_speed_mps"] for r in rows])),
            peak_speed_ratio_worst=(
                float(max(r["peak_speed_mps"] / r["partner_peak_speed_mps"] for r in rows))
                if all("partner_peak_speed_mps" in r for r in rows) else None
            ),
            partner_time_to_exchange_mean=(
                float(np.mean([r["partner_time_to_exchange_s"] for r in rows]))
                if all("partner_time_to_exchange_s" in r for r in rows) else None
            ),
        )
    return out


def check_claims(results: Sequence[Mapping]) -> list[Claim]:
    """Check the paper's three claims on the evaluated sequences.

    (a) the velocity term of eq 11 removes the motion reversal of Fig 6: mean reversal of
    ``decoupled_kv`` below that of ``decoupled``; (b) ``decoupled_kv`` ends at the observed hand:
    final error under :data:`FINAL_ERROR_BOUND_M` on every sequence; (c) the decoupled DMP
    (eq 7-9, and with eq 11) resembles the recorded partner more closely than the bio-inspired
    one (eq 5): mean RMSE lower.

    Parameters
    ----------
    results : sequence of mapping
        ``metrics.json`` result rows with all four formulations.

    Returns
    -------
    list of Claim
        (a), (b), (c-decoupled), (c-decoupled_kv).

    Raises
    ------
    ValueError
        If a formulation needed by a claim is missing from ``results``.
    """
    by = {}
    for name in ("bio", "decoupled", "decoupled_kv"):
        rows = _rows(results, name)
        if not rows:
            raise ValueError(f"results: no rows for formulation '{name}'")
        by[name] = {r["bag"]: r for r in rows}
    bags = sorted(by["decoupled"])
    n = len(bags)
    claims = []

    rev = {k: np.array([by[k][b]["reversal_m"] for b in bags]) for k in by}
    fewer = int(np.sum(rev["decoupled_kv"] < rev["decoupled"]))
    evidence = (
        f"mean reversal {rev['decoupled'].mean() * 1e3:.1f} mm without kv, "
        f"{rev['decoupled_kv'].mean() * 1e3:.1f} mm with kv; lower with kv on {fewer}/{n} "
        "sequences"
    )
    if all("reversal_per_axis_m" in by[k][b] for k in ("decoupled", "decoupled_kv")
           for b in bags):
        axes = {k: np.mean([by[k][b]["reversal_per_axis_m"] for b in bags], axis=0)
                for k in ("decoupled", "decoupled_kv")}
        evidence += "; per axis of lwr_base (mm, without → with kv): " + ", ".join(
            f"{name} {axes['decoupled'][i] * 1e3:.1f} → {axes['decoupled_kv'][i] * 1e3:.1f}"
            for i, name in enumerate("xyz")
        )
    claims.append(
        Claim(
            "a",
            "the velocity term (eq 11) removes the motion reversal of Fig 6",
            bool(rev["decoupled_kv"].mean() < rev["decoupled"].mean()),
            evidence,
        )
    )

    final = np.array([by["decoupled_kv"][b]["final_error_m"] for b in bags])
    under = int(np.sum(final < FINAL_ERROR_BOUND_M))
    evidence = (f"final error under {FINAL_ERROR_BOUND_M * 100:.0f} cm on {under}/{n} "
                f"sequences, worst {final.max() * 1e3:.1f} mm")
    rows_kv = [by["decoupled_kv"][b] for b in bags]
    if all("partner_time_to_exchange_s" in r for r in rows_kv):
        late = [r["time_to_goal_s"] - r["partner_time_to_exchange_s"] for r in rows_kv
                if r["time_to_goal_s"] is not None]
        if late:
            evidence += (f"; it reaches the hand (stays within 2 cm) on {len(late)}/{n}, on "
                         f"average {np.mean(late):+.2f} s after the partner's exchange "
                         f"(latest {np.max(late):+.2f} s)")
    claims.append(
        Claim(
            "b",
            f"decoupled_kv ends at the observed hand (final error < "
            f"{FINAL_ERROR_BOUND_M * 100:.0f} cm on every sequence)",
            bool(under == n),
            evidence,
        )
    )

    rmse = {k: np.array([by[k][b]["rmse_m"] for b in bags]) for k in by}
    for name in ("decoupled", "decoupled_kv"):
        better = int(np.sum(rmse[name] < rmse["bio"]))
        claims.append(
            Claim(
                f"c ({name})",
                f"{name} resembles the recorded partner more closely than bio (RMSE)",
                bool(rmse[name].mean() < rmse["bio"].mean()),
                f"mean RMSE {rmse[name].mean() * 1e3:.1f} mm vs bio "
                f"{rmse['bio'].mean() * 1e3:.1f} mm; lower on {better}/{n} sequences",
            )
        )
    return claims


def _mm(value: float | None) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value * 1e3:.1f}"


def _s(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def summary_table(summary: Mapping[str, FormulationSummary]) -> str:
    """The per-formulation summary table (mm, s)."""
    header = [
        "formulation",
        "RMSE mean (mm)",
        "RMSE worst (mm)",
        "final error mean (mm)",
        "final error worst (mm)",
        "reversal mean (mm)",
        "reversal worst (mm)",
        "time to goal mean (s)",
        "reached",
        "partner's time to exchange mean (s)",
        "peak speed mean (m/s)",
        "peak speed / partner's, worst",
    ]
    rows = [
        [
            s.formulation,
            _mm(s.rmse_mean),
            _mm(s.rmse_worst),
            _mm(s.final_error_mean),
            _mm(s.final_error_worst),
            _mm(s.reversal_mean),
            _mm(s.reversal_worst),
            _s(s.time_to_goal_mean),
            f"{s.n_reached}/{s.n}",
            _s(s.partner_time_to_exchange_mean),
            f"{s.peak_speed_mean:.2f}",
            _s(s.peak_speed_ratio_worst),
        ]
        for s in summary.values()
    ]
    return markdown_table(header, rows)


def per_sequence_table(results: Sequence[Mapping]) -> str:
    """One row per (sequence, formulation) with every metric."""
    header = ["sequence", "formulation", "RMSE (mm)", "final error (mm)", "reversal (mm)",
              "reversal x / y / z (mm)", "time to goal (s)", "partner's time to exchange (s)",
              "peak speed (m/s)", "partner's peak speed (m/s)"]
    rows = []
    for r in results:
        axes = r.get("reversal_per_axis_m")
        rows.append([
            Path(r["bag"]).name,
            r["formulation"],
            _mm(r["rmse_m"]),
            _mm(r["final_error_m"]),
            _mm(r["reversal_m"]),
            " / ".join(_mm(v) for v in axes) if axes else "—",
            _s(r["time_to_goal_s"]),
            _s(r.get("partner_time_to_exchange_s")),
            f"{r['peak_speed_mps']:.2f}",
            _s(r.get("partner_peak_speed_mps")),
        ])
    return markdown_table(header, rows)


def claims_section(claims: Sequence[Claim]) -> str:
    """The claims as a Markdown table with a verdict each."""
    rows = [
        [c.label, c.statement, "holds" if c.holds else "does NOT hold", c.evidence]
        for c in claims
    ]
    return markdown_table(["claim", "statement", "on this data", "evidence"], rows)


@dataclass(frozen=True)
class SweepTable:
    """A parameter sweep: its title, header, rows (already formatted) and the reasoning."""

    title: str
    header: Sequence[str]
    rows: Sequence[Sequence[str]]
    conclusion: str


def write_report(
    path: Path,
    *,
    demo: str,
    sequences: Sequence[str],
    parameters: Mapping[str, object],
    results: Sequence[Mapping],
    sweeps: Sequence[SweepTable],
    figures: Sequence[tuple[str, Path]],
    method_notes: Sequence[str],
    discussion: Sequence[str] = (),
    elapsed_s: float | None = None,
) -> Path:
    """Write ``report.md``.

    Parameters
    ----------
    path : Path
        Output file.
    demo : str
        The demonstration recording.
    sequences : sequence of str
        The evaluated recordings.
    parameters : mapping
        The DMP and evaluation parameters used (name -> value).
    results : sequence of mapping
        ``metrics.json`` result rows.
    sweeps : sequence of SweepTable
        The parameter sweeps that justify the defaults.
    figures : sequence of (caption, path)
        Figures, linked relative to the report's directory.
    method_notes : sequence of str
        How the experiment was run (bullet points).
    discussion : sequence of str
        What the results mean (bullet points), after the claims.
    elapsed_s : float, optional
        Wall time of the evaluation.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    summary = summarise(results)
    claims = check_claims(results)
    parts = [
        "# DMP handover: the paper's experiment (Section IV) on these recordings",
        "",
        f"Demonstration (learned): `{demo}`. Driven with {len(sequences)} other sequence(s): "
        + ", ".join(f"`{Path(s).name}`" for s in sequences)
        + ".",
        "",
        "## Summary per formulation",
        "",
        summary_table(summary),
        "",
        "## The paper's claims on this data",
        "",
        claims_section(claims),
        "",
        *(["## Discussion", "", *[f"- {note}" for note in discussion], ""] if discussion
          else []),
        "## Parameters",
        "",
        markdown_table(["parameter", "value"], [[k, str(v)] for k, v in parameters.items()]),
        "",
        "## Method",
        "",
        *[f"- {note}" for note in method_notes],
        "",
        "## Parameter sweeps",
        "",
    ]
    for sweep in sweeps:
        parts += [f"### {sweep.title}", "", markdown_table(sweep.header, sweep.rows), "",
                  sweep.conclusion, ""]
    parts += ["## Figures", ""]
    for caption, fig in figures:
        rel = Path(fig).name if Path(fig).parent == path.parent else str(fig)
        parts += [f"**{caption}**", "", f"![{caption}]({rel})", ""]
    parts += ["## Every sequence", "", per_sequence_table(results), ""]
    if elapsed_s is not None:
        parts += [f"Evaluation wall time: {elapsed_s:.1f} s.", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(parts))
    return path


def method_notes(demo, trials: Sequence, run_after_exchange_s: float,
                 exchange_offset: Sequence[float]) -> list[str]:  # fmt: skip
    """The bullet points of the report's Method section."""
    from_meta = sum(t.exchange_from == "exchange_time" for t in trials)
    return [
        "The robot takes the receiver's role: the DMP learns the three Cartesian dimensions of "
        f"the receiver's right hand of `{Path(demo.source).name}` from its detected onset "
        f"({demo.onset_time:.2f} s) to the exchange ({demo.end_time:.2f} s, from "
        f"{demo.end_from}), low-passed at 8 Hz (zero phase) before learning; tau = "
        f"{demo.t[-1]:.3f} s.",
        "Frame: each recording's `lwr_base` (origin at the receiver's shoulder at the start, "
        "z up, x horizontal toward the giver's shoulder), the frame of `dmp-handover learn` and "
        "of the DMP node; metrics in metres in that frame.",
        "Each other sequence: the DMP starts at the receiver's hand position at the receiver's "
        "onset, detected from the data (`dmp_handover.perception.detect_onset`: speed >= 0.05 "
        "m/s for 0.1 s), with the demonstration's tau, and is stepped at a fixed 2 ms until "
        f"{run_after_exchange_s:g} s after the exchange ({from_meta}/{len(trials)} exchange "
        "times from `/experiment/info`, the others at the closest approach of the hands).",
        "The goal at every step is the giver's raw observed hand, the latest sample at or before "
        "the step (zero-order hold, causal). `decoupled_kv` gets the goal velocity from the "
        "causal `GoalVelocityEstimator` (5 Hz), the other formulations run with kv = 0.",
        "RMSE: 3-D distance to the receiver's recorded hand over the approach [onset, "
        "exchange]. Final error: at the exchange. Reversal, peak speed and time to goal: over "
        "the whole run (the robot does not stop when the humans' hands meet; the overshoot of "
        "Fig 6 happens around and after that moment). Final error and time to goal compare "
        "with the giver's hand de-noised by a centred ±50 ms linear fit (offline), so marker "
        "noise does not count as error. Reversal: per axis of `lwr_base`, (total variation − "
        "|net displacement|) / 2, summed.",
        "The DMP's goal is the giver's observed hand plus the exchange offset learned from the "
        "demonstration (the receiver's hand minus the giver's at the exchange, in lwr_base: "
        f"({', '.join(f'{v * 1e3:.0f}' for v in exchange_offset)}) mm here; zero gives the "
        "paper's goal, the giver's hand itself). Final error and time to goal are to that goal; "
        "`final_error_to_partner_m` is to the recorded receiver's hand at the exchange. "
        "`replay` is the demonstration's path shifted to the start, no DMP (the baseline).",
    ]


def discussion(rows: Sequence[Mapping], sweeps: Sequence, default_k: float) -> list[str]:
    """Data-driven remarks for the report: where the claims come from on this data."""
    notes = []
    by = {(r["bag"], r["formulation"]): r for r in rows}
    bags = sorted({r["bag"] for r in rows})
    if all((b, f) in by and "reversal_per_axis_m" in by[(b, f)] for b in bags
           for f in ("decoupled", "decoupled_kv")):
        axes = {f: np.mean([by[(b, f)]["reversal_per_axis_m"] for b in bags], axis=0)
                for f in ("decoupled", "decoupled_kv")}
        names = "xyz"
        cut = int(np.argmax(axes["decoupled"] - axes["decoupled_kv"]))
        left = int(np.argmax(axes["decoupled_kv"]))
        worst = max(bags, key=lambda b: by[(b, "decoupled_kv")]["reversal_m"])
        notes.append(
            f"Reversal: the velocity term removes most along {names[cut]} "
            f"({axes['decoupled'][cut] * 1e3:.1f} → {axes['decoupled_kv'][cut] * 1e3:.1f} mm "
            "mean): without it the goal attractor brings the DMP to the partner's hand while "
            "that hand still moves, and the DMP overshoots it and comes back (Fig 6). What is "
            f"left with kv is mostly along {names[left]} "
            f"({axes['decoupled_kv'][left] * 1e3:.1f} mm mean, worst sequence "
            f"`{Path(worst).name}` {by[(worst, 'decoupled_kv')]['reversal_m'] * 1e3:.1f} mm): "
            "the shape attractor replays the demonstration's displacement for the first "
            "~70 % of tau whatever the goal, so where the exchange site lies on the other side "
            "of the demonstration's path the DMP goes the demonstrated way first and turns back "
            "when w_g rises; the goal velocity does not address that."
        )
    kv = [by[(b, "decoupled_kv")] for b in bags if (b, "decoupled_kv") in by]
    if kv and all("partner_time_to_exchange_s" in r for r in kv):
        finals = np.array([r["final_error_m"] for r in kv])
        ratio = [r["time_to_goal_s"] / r["partner_time_to_exchange_s"] for r in kv
                 if r["time_to_goal_s"] is not None]
        text = (
            f"Final error: decoupled_kv is within 2 cm of the hand at the exchange on "
            f"{int(np.sum(finals < 0.02))}/{len(kv)} sequences (worst {finals.max() * 1e3:.1f} "
            "mm)"
        )
        if ratio:
            text += (f" and settles there at {np.mean(ratio):.2f} x the partner's "
                     f"onset-to-exchange time on average (latest {np.max(ratio):.2f} x)")
        text += (
            ". With mu = 0.7 the goal attractor has only the last ~30 % of tau to close the "
            "distance to the hand (the paper notes of its Fig 5 that with mu = 0.7 the DMP "
            "reaches a changed goal only shortly after tau); the goal attractor's stiffness "
            "decides whether that is enough"
        )
        k_sweep = next((r for r in sweeps if r.parameter == "K"), None)
        if k_sweep is not None:
            cells = [
                f"K = {v:g}: worst final {a['decoupled_kv']['final_worst'] * 1e3:.0f} mm at "
                f"{a['decoupled_kv']['speed_ratio_worst']:.2f} x the partner's peak speed"
                for v, a in zip(k_sweep.values, k_sweep.aggregates, strict=True)
                if v in (150.0, default_k)
            ]
            if cells:
                text += " (" + "; ".join(cells) + "): arriving in time costs speed"
        notes.append(text + ".")
    for result in sweeps:
        if result.parameter == "mu":
            cells = "; ".join(
                f"mu = {v:g}: worst final {a['decoupled_kv']['final_worst'] * 1e3:.0f} mm, RMSE "
                f"{a['decoupled_kv']['rmse_mean'] * 1e3:.0f} mm, peak speed "
                f"{a['decoupled_kv']['speed_ratio_worst']:.2f} x the partner's"
                for v, a in zip(result.values, result.aggregates, strict=True)
            )
            notes.append(f"Switching time (mu sweep, informational): {cells}.")
    notes.append(
        "The defaults were chosen by the sweeps on these same recordings (no held-out set), so "
        "the results above are in-sample for K and D; mu and sigma are the paper's, kv = D is "
        "also the value that follows a constant-speed goal without lag (eq 11, docs/dmp.md)."
    )
    return notes


def sweep_table(result, defaults) -> SweepTable:
    """A sweep (``evaluate.SweepResult``) as a report table, with its conclusion."""

    formulations = list(result.aggregates[0])
    header = [f"swept: {result.parameter}", "K", "D", "kv"]
    for f in formulations:
        header += [f"{f} RMSE mean (mm)", f"{f} final worst (mm)", f"{f} reversal mean (mm)",
                   f"{f} reached", f"{f} peak speed / partner's, worst"]
    rows = []
    default_index = None
    for i, (value, cfg, agg) in enumerate(zip(result.values, result.settings, result.aggregates,
                                              strict=True)):
        if cfg == defaults:
            default_index = i
        mark = (" (default)" if cfg == defaults else "") + (" ← best" if i == result.best_index
                                                              else "")
        row = [f"{value:g}{mark}", f"{cfg.K:g}", f"{cfg.D:.1f}", f"{cfg.kv:.1f}"]
        for f in formulations:
            a = agg[f]
            row += [f"{a['rmse_mean'] * 1e3:.1f}", f"{a['final_worst'] * 1e3:.1f}",
                    f"{a['reversal_mean'] * 1e3:.1f}", f"{a['reached']}/{a['n']}",
                    f"{a['speed_ratio_worst']:.2f}"]
        rows.append(row)
    if result.best_index is None:
        conclusion = (f"Informational: the paper's {result.parameter} = {defaults.mu:g} is "
                      "kept whatever this sweep shows.")
    elif default_index == result.best_index:
        conclusion = (f"Rule: {result.rule}. The default {result.parameter} = "
                      f"{result.values[result.best_index]:g} is the best row of this sweep.")
    else:
        conclusion = (f"Rule: {result.rule}. Best row: {result.parameter} = "
                      f"{result.values[result.best_index]:g}; the default differs.")
    meeting = [f"{v:g} ({a['decoupled_kv']['speed_ratio_worst']:.2f} x the partner's peak "
               "speed)" for v, a in zip(result.values, result.aggregates, strict=True)
               if a["decoupled_kv"]["final_worst"] < 0.02]
    conclusion += (
        f" Rows where decoupled_kv ends within 2 cm of the observed hand on every sequence "
        f"(claim b): {', '.join(meeting)}." if meeting else
        " No row of this sweep has decoupled_kv within 2 cm of the observed hand at the "
        "exchange on every sequence (claim b)."
    )
    return SweepTable(f"Sweep of {result.parameter}", header, rows, conclusion)


#: The project's targets on real people for ``decoupled_kv`` with the exchange offset.
TARGET_FINAL_TO_PARTNER_M = 0.030
TARGET_PEAK_SPEED_RATIO = 1.5


def real_summary_table(results: Sequence[Mapping]) -> str:
    """Per variant on real recordings: RMSE to the taker, final error to the taker's hand,
    peak speed ratio, arrival time error (mm, s)."""
    header = ["variant", "n", "RMSE to the taker mean (mm)", "RMSE worst (mm)",
              "final error to the taker's hand mean (mm)", "worst (mm)",
              "final error to the goal mean (mm)", "peak speed / taker's mean", "worst",
              "arrival − exchange mean (s)", "settled"]
    rows = []
    for name in FORMULATIONS:
        sel = _rows(results, name)
        if not sel:
            continue
        rmse = np.array([r["rmse_m"] for r in sel])
        partner = np.array([r["final_error_to_partner_m"] for r in sel])
        ratio = np.array([r["peak_speed_ratio"] for r in sel])
        arrival = [r["arrival_time_error_s"] for r in sel if r["arrival_time_error_s"] is not None]
        rows.append([name, len(sel), _mm(rmse.mean()), _mm(rmse.max()), _mm(partner.mean()),
                     _mm(partner.max()), _mm(float(np.mean([r["final_error_m"] for r in sel]))),
                     f"{ratio.mean():.2f}", f"{ratio.max():.2f}",
                     f"{np.mean(arrival):+.2f}" if arrival else "—", f"{len(arrival)}/{len(sel)}"])
    return markdown_table(header, rows)


#: The rows of the options table: the paper's decoupled_kv, the options beyond it, the baseline.
OPTION_ROWS = ("decoupled_kv", *OPTION_VARIANTS, "replay")
#: The targets of the options beyond the paper: RMSE below decoupled_kv by this fraction, |arrival
#: error| mean, the median and worst peak speed ratio, the final error to the taker's hand.
TARGET_RMSE_GAIN = 0.30
TARGET_ARRIVAL_S = 0.15
TARGET_RATIO_MEDIAN = (0.7, 1.3)
TARGET_RATIO_WORST = 1.5


def _option_stats(sel: Sequence[Mapping]) -> dict[str, float]:
    arrival = [abs(r["arrival_time_error_s"]) for r in sel
               if r["arrival_time_error_s"] is not None]  # fmt: skip
    ratio = np.array([r["peak_speed_ratio"] for r in sel])
    return {
        "rmse": float(np.mean([r["rmse_m"] for r in sel])),
        "final": float(np.mean([r["final_error_to_partner_m"] for r in sel])),
        "arrival": float(np.mean(arrival)) if arrival else math.inf,
        "settled": len(arrival),
        "ratio_median": float(np.median(ratio)),
        "ratio_worst": float(np.max(ratio)),
    }


def options_table(results: Sequence[Mapping]) -> str:
    """Per option (:data:`OPTION_ROWS`): mean RMSE to the taker, its change from
    ``decoupled_kv``, mean final error to the taker's hand at the exchange, mean
    |arrival_time_error_s| (over the paths that settle), median and worst peak speed ratio."""
    header = ["option (goal_model / timing)", "n", "RMSE to the taker mean (mm)",
              "vs decoupled_kv", "final error to the taker's hand mean (mm)",
              "abs(arrival error) mean (s)", "peak speed ratio median / worst"]
    kv = _rows(results, "decoupled_kv")
    reference = _option_stats(kv)["rmse"] if kv else math.nan
    rows = []
    for name in OPTION_ROWS:
        sel = _rows(results, name)
        if not sel:
            continue
        st = _option_stats(sel)
        label = {"decoupled_kv": "decoupled_kv (observed / fixed: the paper)",
                 "replay": "replay (baseline, no DMP)"}.get(
            name, f"{name} ({' / '.join(OPTIONS[name])})" if name in OPTIONS else name)
        rows.append([label, len(sel), _mm(st["rmse"]),
                     f"{100.0 * (st['rmse'] / reference - 1.0):+.0f} %",
                     _mm(st["final"]), f"{st['arrival']:.2f} ({st['settled']}/{len(sel)})",
                     f"{st['ratio_median']:.2f} / {st['ratio_worst']:.2f}"])
    return markdown_table(header, rows)


def option_target_lines(results: Sequence[Mapping]) -> list[str]:
    """The targets of the options beyond the paper, one line per option with the
    ones met and missed."""
    kv, replay = _rows(results, "decoupled_kv"), _rows(results, "replay")
    if not kv or not replay:
        return []
    rmse_kv, rmse_replay = _option_stats(kv)["rmse"], _option_stats(replay)["rmse"]
    lines = []
    for name in ("decoupled_kv", *OPTION_VARIANTS):
        sel = _rows(results, name)
        if not sel:
            continue
        st = _option_stats(sel)
        checks = {
            f"RMSE >= {TARGET_RMSE_GAIN:.0%} below decoupled_kv":
                st["rmse"] <= (1.0 - TARGET_RMSE_GAIN) * rmse_kv,
            "RMSE below replay": st["rmse"] < rmse_replay,
            f"abs(arrival error) <= {TARGET_ARRIVAL_S} s": st["arrival"] <= TARGET_ARRIVAL_S,
            "peak speed ratio median in [0.7, 1.3]":
                TARGET_RATIO_MEDIAN[0] <= st["ratio_median"] <= TARGET_RATIO_MEDIAN[1],
            f"worst <= {TARGET_RATIO_WORST}": st["ratio_worst"] <= TARGET_RATIO_WORST,
            f"final error to the taker <= {TARGET_FINAL_TO_PARTNER_M * 1e3:.0f} mm":
                st["final"] <= TARGET_FINAL_TO_PARTNER_M,
        }
        met = [k for k, ok in checks.items() if ok]
        missed = [k for k, ok in checks.items() if not ok]
        lines.append(f"`{name}`: met: {', '.join(met) or 'none'}; NOT met: "
                     f"{', '.join(missed) or 'none'}.")
    return lines


def target_lines(results: Sequence[Mapping]) -> list[str]:
    """The project's three targets for ``decoupled_kv`` on these rows, each with its verdict."""
    kv, replay = _rows(results, "decoupled_kv"), _rows(results, "replay")
    if not kv or not replay:
        return []
    rmse_kv = float(np.mean([r["rmse_m"] for r in kv]))
    rmse_replay = float(np.mean([r["rmse_m"] for r in replay]))
    final = float(np.mean([r["final_error_to_partner_m"] for r in kv]))
    ratio = float(np.max([r["peak_speed_ratio"] for r in kv]))

    def verdict(ok: bool) -> str:
        return "met" if ok else "NOT met"

    return [
        f"decoupled_kv mean RMSE to the taker {rmse_kv * 1e3:.1f} mm vs replay "
        f"{rmse_replay * 1e3:.1f} mm (target: below replay): {verdict(rmse_kv < rmse_replay)}.",
        f"decoupled_kv final error to the taker's hand at the exchange {final * 1e3:.1f} mm mean "
        f"(target <= {TARGET_FINAL_TO_PARTNER_M * 1e3:.0f} mm): "
        f"{verdict(final <= TARGET_FINAL_TO_PARTNER_M)}.",
        f"decoupled_kv peak speed / the taker's {ratio:.2f} worst (target <= "
        f"{TARGET_PEAK_SPEED_RATIO}): {verdict(ratio <= TARGET_PEAK_SPEED_RATIO)}.",
    ]


def real_data_notes(results: Sequence[Mapping]) -> list[str]:
    """What the numbers say about the paper's method on real people (data-driven remarks)."""
    notes = []
    by = {name: _rows(results, name) for name in FORMULATIONS}
    if by.get("decoupled_kv") and by.get("replay"):
        kv, rp = by["decoupled_kv"], by["replay"]
        late = [r["arrival_time_error_s"] for r in kv if r["arrival_time_error_s"] is not None]
        late_replay = [r["arrival_time_error_s"] for r in rp
                       if r["arrival_time_error_s"] is not None]
        notes.append(
            "Timing: the DMP runs with the demonstration's tau from the detected onset, so its "
            "arrival follows the demonstration's duration, not the new taker's: decoupled_kv "
            f"settles {np.mean(late):+.2f} s from the exchange on average "
            f"(spread {np.std(late):.2f} s) and replay "
            f"{np.mean(late_replay) if late_replay else float('nan'):+.2f} s."
            if late else "Timing: decoupled_kv never settles within the run."
        )
        moving = [r for r in kv if r["onset_time_s"] == 0.0]
        if moving:
            notes.append(
                f"{len(moving)}/{len(kv)} handovers start with the taker already moving (onset "
                "at the first sample): the DMP starts from rest where the human was at speed."
            )
    notes.append(
        "The goal offset is one constant vector per demonstration (the baton between the two "
        "hands, in the frame of the two people); it does not follow how a particular taker "
        "grasps, so the final error to the taker's hand keeps the spread of that vector "
        "between handovers (and between pairs, across pairs)."
    )
    return notes


def write_pair_report(
    path: Path,
    *,
    rows: Mapping[str, Sequence[Mapping]],
    demonstrations: Mapping[int, str],
    offsets: Mapping[int, Sequence[float]],
    offset_given: bool,
    skipped: Sequence[str],
    settings_text: str,
    elapsed_s: float | None = None,
) -> Path:
    """Write the ``report.md`` of the experiment on real people (within / across pairs)."""
    path = Path(path)
    n_handovers = len({r["bag"] for design in rows.values() for r in design})
    parts = [
        "# DMP handover on real people (KTH human-human handovers)",
        "",
        "Data: P. Khanna, M. Björkman, C. Smith, \"A Multimodal Data Set of Human Handovers "
        "with Design Implications for Human-Robot Handovers\", IEEE RO-MAN 2023, "
        "doi:10.1109/RO-MAN57019.2023.10309537 (MIT licence); pre-processed files from "
        "STLHandovers (J. Fredberg, KTH 2023, MIT licence).",
        "",
        f"{n_handovers} handovers of {len(demonstrations)} pairs; DMP settings: {settings_text} "
        "(the defaults, chosen on the synthetic recordings: out of sample for these people). "
        "The robot takes the taker's role; the goal is the giver's observed hand plus the "
        "exchange offset " + ("given on the command line." if offset_given else
                              "learned from each pair's demonstration."),
        "",
        markdown_table(
            ["pair", "demonstration", "exchange offset (mm, lwr_base)"],
            [[str(p), f"`{demonstrations[p]}`",
              "(" + ", ".join(f"{v * 1e3:.0f}" for v in offsets[p]) + ")"]
             for p in sorted(demonstrations)],
        ),
        "",
    ]
    for design, design_rows in rows.items():
        if not design_rows:
            continue
        what = ("learn from the pair's demonstration, drive the pair's other handovers"
                if design == "within pair" else
                "learn from a pair's demonstration, drive the next pair's handovers")
        parts += [f"## {design.capitalize()} ({what})", "", real_summary_table(design_rows), "",
                  "Targets:", "", *[f"- {line}" for line in target_lines(design_rows)], "",
                  "The options beyond the paper (`goal_model`, `timing`; "
                  "`dmp_handover.control.goal_model`), on `decoupled_kv`:", "",
                  options_table(design_rows), "",
                  *[f"- {line}" for line in option_target_lines(design_rows)], "",
                  "The paper's claims on this data:", ""]
        try:
            parts += [claims_section(check_claims(design_rows)), ""]
        except ValueError as err:
            parts += [f"(not checked: {err})", ""]
        parts += [*[f"- {note}" for note in real_data_notes(design_rows)], ""]
    parts += [
        "## Method", "",
        "- Each handover: the taker's reach onset (`perception.segmentation.detect_reach_onset`:"
        " held frames dropped, the run of motion with the peak speed before the exchange, a "
        "taker already moving starts at the first sample), the exchange from the grip forces "
        "(raw files) or the hands' first entry within 5 mm of their closest approach "
        "(processed files), the run until 0.5 s after the exchange.",
        "- `replay`: the demonstration's taker path shifted to the new start, no DMP.",
        "- Options (`decoupled_kv` with the controller's `goal_model` / `timing`, "
        "`control.goal_model`): `predicted` = the goal is the giver's predicted reach end "
        "point (`perception.reach_prediction`, causal, lognormal profile, blended with the "
        "observed hand by its confidence) plus the offset; `coupled` = tau adapted online to "
        "the giver's predicted arrival plus the demonstration's exchange lag "
        "(`dmp.timing.TimingCoupler`, bounded by 1.2 m/s, 5 m/s^2, 0.5-2 tau0); the predictor's "
        "and the coupler's constants are from the motor-control literature, not fitted to "
        "these pairs; the exchange offset and the exchange lag are learned from each "
        "demonstration (within pair: in-sample for the pair's people).",
        "- RMSE: to the recorded taker's hand over [onset, exchange]. Final error to the "
        "taker's hand: at the exchange. Peak speed ratio: the robot's peak speed over the run / "
        "the taker's over the approach. Arrival − exchange: the first time from which the path "
        "stays within 2 cm of its end, minus the exchange time.",
        "",
    ]
    if skipped:
        parts += ["## Skipped handovers", "", *[f"- {line}" for line in skipped], ""]
    if elapsed_s is not None:
        parts += [f"Evaluation wall time: {elapsed_s:.1f} s.", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(parts))
    return path
