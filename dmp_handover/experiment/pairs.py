"""The experiment on real people: within a pair and across pairs (``evaluate --design``).

Recordings of several pairs of people (KTH processed CSV files, raw handover folders, or bags of
the contract, e.g. from ``import-kth``) are grouped by their pair (``/experiment/info``
``pair``, or the ``P<n>_`` of the name). For each pair one handover is the demonstration: the
first, in (set, handover number) order, whose taker was still when the recording started (a
DMP learns a motion from rest; the rule does not look at any result). Then

- **within pair**: the DMP learned from a pair's demonstration is driven by each of that pair's
  other handovers;
- **across pairs**: the DMP learned from a pair's demonstration is driven by each handover of
  the next pair (in pair order, the last pair's by the first's): people it never saw.

Each handover is driven by every variant (:data:`~dmp_handover.experiment.variants.VARIANTS`,
``replay`` the baseline) with the goal = the giver's observed hand plus the demonstration's
exchange offset (or a given one). Sources are read one at a time and only the trials' arrays are
kept (a few kB each); the generated paths are scored and dropped, so memory stays bounded by
the number of handovers times a few kB.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from dmp_handover.errors import InputError, RecordingError
from dmp_handover.experiment import report
from dmp_handover.experiment.evaluate import (
    DEFAULT_DT,
    Trial,
    evaluate_trials,
    exchange_offset_of,
    trial_of_recording,
)
from dmp_handover.experiment.learn import (
    Demonstration,
    extract_demonstration,
    learn_demonstration,
    load_for_experiment,
)
from dmp_handover.experiment.results import Result
from dmp_handover.experiment.settings import DEFAULT_SETTINGS, DmpSettings
from dmp_handover.experiment.variants import VARIANTS

DESIGNS = ("within pair", "across pairs")
_PAIR = re.compile(r"P(\d+)_S(\d+)_handover_(\d+)")


@dataclass(frozen=True)
class Handover:
    """One usable handover of a pair: its trial and, if it can teach, its demonstration."""

    name: str
    pair: int
    order: tuple[int, int]  # (set, handover number)
    trial: Trial
    demonstration: Demonstration


def _recording(source: Path, processed_scale: float | None):
    from dmp_handover.recordings.kth import (
        DEFAULT_PROCESSED_SCALE_M,
        is_kth_source,
        read_source,
    )

    if is_kth_source(source):
        scale = DEFAULT_PROCESSED_SCALE_M if processed_scale is None else processed_scale
        return read_source(source, processed_scale=scale).recording()
    return load_for_experiment(source)


def read_handovers(
    sources: Sequence[Path], *, processed_scale: float | None = None, progress: bool = True,
) -> tuple[list[Handover], list[str]]:  # fmt: skip
    """Read and segment every source; ``(usable handovers, one line per skipped source)``.

    A source that cannot be read is an error (bad input); one that reads but cannot be used
    (no reach of the taker before the exchange) is skipped and reported.
    """
    from tqdm import tqdm

    out, skipped = [], []
    for source in tqdm(list(sources), desc="read", unit="file", disable=not progress,
                       file=sys.stderr):  # fmt: skip
        source = Path(source)
        rec = _recording(source, processed_scale)
        info = rec.info or {}
        match = _PAIR.search(rec.name)
        pair = info.get("pair") if info.get("pair") is not None else (
            int(match[1]) if match else None)
        if pair is None:
            raise InputError(f"{source}: no pair (expected P<pair>_S<set>_handover_<n> or an "
                             "/experiment/info 'pair')")
        order = (int(match[2]), int(match[3])) if match else (0, 0)
        try:
            trial = trial_of_recording(rec, source)
            demo = extract_demonstration(rec, "receiver")
        except RecordingError as err:
            skipped.append(f"{source.name}: {err}")
            continue
        out.append(Handover(rec.name, int(pair), order, trial, demo))
    return out, skipped


def choose_demonstration(handovers: Sequence[Handover]) -> Handover:
    """The pair's demonstration: the first (set, number) whose taker started from rest."""
    ordered = sorted(handovers, key=lambda h: h.order)
    still = [h for h in ordered if not h.demonstration.already_moving]
    return (still or ordered)[0]


@dataclass
class PairEvaluation:
    """What :func:`run_pair_evaluation` computed."""

    rows: dict[str, list[Result]]  # design -> rows
    demonstrations: dict[int, str]  # pair -> demonstration name
    offsets: dict[int, list[float]]  # pair -> exchange offset used (m, lwr_base)
    skipped: list[str]
    metrics_file: Path
    report_file: Path
    elapsed_s: float


def run_pair_evaluation(
    sources: Sequence[Path],
    out_dir: Path,
    *,
    designs: Sequence[str] = DESIGNS,
    settings: DmpSettings = DEFAULT_SETTINGS,
    dt: float = DEFAULT_DT,
    exchange_offset: ArrayLike | None = None,
    processed_scale: float | None = None,
    progress: bool = True,
    variants: Sequence[str] | None = None,
) -> PairEvaluation:
    """Within-pair and across-pair evaluation of every variant; writes metrics.json, report.md.

    Parameters
    ----------
    sources : sequence of Path
        KTH processed CSV files, raw handover folders, or bags; two pairs at least for
        ``across pairs``.
    out_dir : Path
        Output directory.
    designs : sequence of str
        Some of :data:`DESIGNS`.
    settings, dt
        As for :func:`~dmp_handover.experiment.evaluate.run_evaluation`.
    exchange_offset : array_like, shape (3,), optional
        The goal's offset from the observed hand for every DMP (m, lwr_base); default: each
        demonstration's own (learned).
    processed_scale : float, optional
        The x, y scale of processed KTH files (m); default
        :data:`~dmp_handover.recordings.kth.DEFAULT_PROCESSED_SCALE_M`.
    progress : bool
        Progress bars on stderr.
    variants : sequence of str, optional
        Some of :data:`~dmp_handover.experiment.variants.VARIANTS` (default: all).

    Raises
    ------
    InputError
        Unknown design, a bad source, or too few pairs or handovers for a design.
    """
    started = time.perf_counter()
    unknown = [d for d in designs if d not in DESIGNS]
    if unknown or not designs:
        raise InputError(f"designs: expected some of {DESIGNS}, got {list(designs)}")
    handovers, skipped = read_handovers(sources, processed_scale=processed_scale,
                                        progress=progress)  # fmt: skip
    by_pair: dict[int, list[Handover]] = {}
    for h in handovers:
        by_pair.setdefault(h.pair, []).append(h)
    pairs = sorted(by_pair)
    if not pairs:
        raise InputError("sources: no usable handover")
    demos = {p: choose_demonstration(by_pair[p]) for p in pairs}
    bases = {p: learn_demonstration(demos[p].demonstration, settings) for p in pairs}
    offsets = {
        p: (exchange_offset_of(bases[p]) if exchange_offset is None
            else np.asarray(exchange_offset, dtype=float)).tolist()
        for p in pairs
    }  # fmt: skip
    plan: list[tuple[str, int, list[Trial]]] = []
    for design in designs:
        for k, p in enumerate(pairs):
            if design == "within pair":
                target = [h.trial for h in by_pair[p] if h is not demos[p]]
            else:
                if len(pairs) < 2:
                    raise InputError("sources: 'across pairs' needs handovers of two pairs")
                target = [h.trial for h in by_pair[pairs[(k + 1) % len(pairs)]]]
            if target:
                plan.append((design, p, target))
    from tqdm import tqdm

    rows: dict[str, list[Result]] = {d: [] for d in designs}
    bar = tqdm(total=sum(len(t) for _, _, t in plan), desc="evaluate", unit="handover",
               disable=not progress, file=sys.stderr)  # fmt: skip
    for design, p, target in plan:
        result, _ = evaluate_trials(
            bases[p], target, settings, VARIANTS if variants is None else tuple(variants),
            dt=dt, goal_offset=offsets[p],
            extra={"design": design, "demo": demos[p].name},
        )  # fmt: skip
        rows[design] += result
        bar.update(len(target))
    bar.close()
    elapsed = time.perf_counter() - started

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics_file = out_dir / "metrics.json"
    metrics_file.write_text(json.dumps({
        "designs": list(designs),
        "demonstrations": {str(p): demos[p].name for p in pairs},
        "exchange_offsets_m": {str(p): offsets[p] for p in pairs},
        "skipped": skipped,
        "results": [r.to_json() for d in designs for r in rows[d]],
    }, indent=2))  # fmt: skip
    report_file = report.write_pair_report(
        out_dir / "report.md",
        rows=rows,
        demonstrations={p: demos[p].name for p in pairs},
        offsets=offsets,
        offset_given=exchange_offset is not None,
        skipped=skipped,
        settings_text=(f"K = {settings.K:g}, D = {settings.D:.1f}, kv = {settings.kv:.1f}, "
                       f"mu = {settings.mu:g}, sigma = {settings.sigma:g}, dt = {dt * 1e3:g} ms"),
        elapsed_s=elapsed,
    )
    return PairEvaluation(rows, {p: demos[p].name for p in pairs}, offsets, skipped,
                          metrics_file, report_file, elapsed)
