"""Summaries, paper-claim checks and the Markdown report of ``dmp-handover evaluate``.

Works on the result rows of ``metrics.json`` (CONTRACTS.md §5): dictionaries with ``bag``,
``formulation``, ``rmse_m``, ``final_error_m``, ``reversal_m``, ``time_to_goal_s`` (float or None)
and ``peak_speed_mps``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMULATIONS = ("original", "bio", "decoupled", "decoupled_kv")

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
