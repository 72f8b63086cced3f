"""The figures of driven trials: the evaluation's Figs 6, 8-10 and a 3-D view of an exchange.

Drawn from what :mod:`.evaluate` computed (a :class:`~.learn.Demonstration`, its
:class:`~.evaluate.Trial` objects, the result rows and the driven paths), without importing it:
:mod:`.evaluate` draws them at the end of ``dmp-handover evaluate`` and :mod:`.figures` reuses
Fig 6 for ``dmp-handover figures``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dmp_handover.experiment.metrics import reversal, smooth_track
from dmp_handover.experiment.plotting import (
    AXIS_NAMES,
    BIO_COLOUR,
    DEMO_COLOUR,
    OBSERVED_COLOUR,
    ORIGINAL_COLOUR,
    PROPOSED_COLOUR,
    Curve,
    plot_curves,
    plot_paths_3d,
)


def choose_fig6_trial(trials: Sequence, rows: Sequence[Mapping]) -> int:
    """Index of the trial where the velocity term changes the reversal most (Fig 6's case).

    The largest drop of ``reversal_m`` from ``decoupled`` to ``decoupled_kv``: the sequence
    that shows the effect of eq 11 best (not a typical one; the report gives every sequence).
    """
    rev = {(r["bag"], r["formulation"]): r["reversal_m"] for r in rows}
    drop = [rev.get((str(t.path), "decoupled"), 0.0) - rev.get((str(t.path), "decoupled_kv"), 0.0)
            for t in trials]
    return int(np.argmax(drop))


def _window(t: NDArray, y: NDArray, start: float, end: float) -> tuple[NDArray, NDArray]:
    inside = (t >= start) & (t <= end)
    return t[inside], y[inside]


def fig6_reversal(out_dir: Path, demo, trial, paths: dict) -> list[Path]:
    """Fig 6 (decoupled, kv = 0) and the same with kv, on the axis that reverses most.

    Parameters
    ----------
    out_dir : Path
        Output directory.
    demo : Demonstration
        The learned demonstration.
    trial : Trial
        The sequence shown.
    paths : dict
        ``formulation -> DrivenPath`` for ``decoupled`` and ``decoupled_kv`` of ``trial``.
    """
    without, with_kv = paths["decoupled"], paths["decoupled_kv"]
    axis = int(np.argmax([reversal(without.position[:, k]) for k in range(3)]))
    t0 = trial.onset_time
    tg, g = _window(trial.t_giver, trial.giver, t0, trial.end_time)
    out = []
    for name, path, suffix, title in (
        ("decoupled", without, "without_kv", "Fig 6: reversal of the decoupled DMP (kv = 0)"),
        ("decoupled_kv", with_kv, "with_kv", "Fig 6 with the velocity term of eq 11 (kv > 0)"),
    ):
        rev = reversal(path.position[:, axis])
        curves = [
            Curve(demo.t, demo.positions[:, axis], "demonstration (learned)",
                  {"color": DEMO_COLOUR, "lw": 2}),
            Curve(tg - t0, g[:, axis], "observed hand (giver), the goal",
                  {"color": OBSERVED_COLOUR}),
            Curve(path.t - t0, path.position[:, axis],
                  f"{name} output (reversal on {AXIS_NAMES[axis]}: {rev * 1e3:.1f} mm)",
                  {"color": PROPOSED_COLOUR}),
        ]
        out.append(
            plot_curves(
                out_dir / f"fig6_reversal_{suffix}.png",
                curves,
                f"{title}\n{trial.name}, {AXIS_NAMES[axis]} axis of lwr_base",
                "time since the receiver's onset (s)",
                f"{AXIS_NAMES[axis]} in lwr_base (m)",
                vlines=[(trial.exchange_time - t0, "exchange (the humans' hands meet)", {})],
            )
        )
    return out


def figs8_10_axes(out_dir: Path, demo, trial, paths: dict) -> list[Path]:
    """Figs 8, 9, 10: X, Y, Z against time for one sequence (the paper's colour code)."""
    t0 = trial.onset_time
    tg, g = _window(trial.t_giver, trial.giver, t0, trial.end_time)
    tr, r = _window(trial.t_receiver, trial.receiver, t0, trial.end_time)
    out = []
    for axis, number in zip(range(3), (8, 9, 10), strict=True):
        curves = [
            Curve(demo.t, demo.positions[:, axis], "demonstration (learned)",
                  {"color": DEMO_COLOUR, "lw": 2}),
            Curve(tg - t0, g[:, axis], "observed hand (giver)", {"color": OBSERVED_COLOUR}),
            Curve(paths["decoupled_kv"].t - t0, paths["decoupled_kv"].position[:, axis],
                  "decoupled DMP + kv (eq 11)", {"color": PROPOSED_COLOUR}),
            Curve(paths["decoupled"].t - t0, paths["decoupled"].position[:, axis],
                  "decoupled DMP, kv = 0 (eq 7)", {"color": PROPOSED_COLOUR, "ls": "--",
                                                  "alpha": 0.6}),
            Curve(tr - t0, r[:, axis], "recorded partner (receiver)",
                  {"color": OBSERVED_COLOUR, "ls": ":", "lw": 2}),
            Curve(paths["bio"].t - t0, paths["bio"].position[:, axis], "bio-inspired DMP (eq 5)",
                  {"color": BIO_COLOUR}),
        ]
        # the options beyond the paper (goal_model / timing), when evaluated
        for variant, label, style in (
            ("predicted", "decoupled + kv, predicted goal", {"color": "tab:purple"}),
            ("predicted_coupled", "decoupled + kv, predicted goal + coupled tau",
             {"color": "tab:purple", "ls": "-."}),
        ):  # fmt: skip
            if variant in paths:
                curves.append(Curve(paths[variant].t - t0, paths[variant].position[:, axis],
                                    label, style))  # fmt: skip
        name = AXIS_NAMES[axis]
        out.append(
            plot_curves(
                out_dir / f"fig{number}_{name.lower()}_axis.png",
                curves,
                f"Fig {number}: generated trajectory on the {name} axis\n{trial.name}",
                "time since the receiver's onset (s)",
                f"{name} in lwr_base (m)",
                vlines=[(trial.exchange_time - t0, "exchange (the humans' hands meet)", {})],
            )
        )
    return out


def exchange_3d(out_dir: Path, trial, paths: dict) -> Path:
    """3-D view of one exchange: both hands and every formulation's output."""
    t0, t1 = trial.onset_time, trial.end_time
    _, g = _window(trial.t_giver, trial.giver, t0, t1)
    _, r = _window(trial.t_receiver, trial.receiver, t0, t1)
    g_exchange = smooth_track(trial.t_giver, trial.giver, [trial.exchange_time])[0]
    lines = [
        (g, "observed hand (giver)", {"color": OBSERVED_COLOUR}),
        (r, "recorded partner (receiver)", {"color": OBSERVED_COLOUR, "ls": ":", "lw": 2}),
        (paths["decoupled_kv"].position, "decoupled + kv", {"color": PROPOSED_COLOUR}),
        (paths["decoupled"].position, "decoupled, kv = 0",
         {"color": PROPOSED_COLOUR, "ls": "--", "alpha": 0.6}),
        (paths["bio"].position, "bio-inspired", {"color": BIO_COLOUR}),
        (paths["original"].position, "original", {"color": ORIGINAL_COLOUR}),
    ]
    return plot_paths_3d(
        out_dir / "exchange_3d.png",
        lines,
        f"One exchange in 3-D: {trial.name} (receiver onset to exchange + "
        f"{trial.end_time - trial.exchange_time:.1f} s)",
        "lwr_base",
        markers=[(paths["decoupled_kv"].position[0], "DMP start (receiver hand at onset)",
                  {"color": "black", "marker": "o"}),
                 (g_exchange, "giver hand at the exchange",
                  {"color": OBSERVED_COLOUR, "marker": "*", "s": 80})],
    )


def evaluation_figures(out_dir: Path, demo, trials: Sequence, rows: Sequence[dict],
                       paths: dict) -> list[tuple[str, Path]]:
    """The figures of ``dmp-handover evaluate`` with their captions.

    The sequence shown is the one where the velocity term removes most reversal (the case
    Fig 6 illustrates, see :func:`choose_fig6_trial`); Figs 8-10 and the 3-D view use the same
    sequence.
    """
    trial = trials[choose_fig6_trial(trials, rows)]
    mine = {f: p for (name, f), p in paths.items() if name == trial.name}
    fig6 = fig6_reversal(out_dir, demo, trial, mine)
    axes = figs8_10_axes(out_dir, demo, trial, mine)
    view = exchange_3d(out_dir, trial, mine)
    return [
        (f"Fig 6: reversal without kv ({trial.name}, the sequence where kv removes most "
         "reversal)", fig6[0]),
        (f"Fig 6 with kv ({trial.name})", fig6[1]),
        (f"Fig 8: X axis ({trial.name})", axes[0]),
        (f"Fig 9: Y axis ({trial.name})", axes[1]),
        (f"Fig 10: Z axis ({trial.name})", axes[2]),
        (f"3-D view of the exchange ({trial.name})", view),
    ]
