"""The paper's figures from the library: ``dmp-handover figures`` and those of ``evaluate``.

- Fig 1: original (eq 1) vs bio-inspired (eq 5) DMP with the goal moved from 1 to 1.5 at start.
- Fig 2: weights of the shape attractor (s) and of the goal attractor (1 - s).
- Fig 3, Fig 4: the goal weight w_g (eq 9) for several mu, sigma, without / with the linear term.
- Fig 5: the decoupled DMP (eq 7) for mu = 0.3, 0.5, 0.7 with sigma = 0.05, goal 1 -> 1.5.
- Fig 6: the motion reversal of the decoupled DMP driven by an observed hand without kv, and the
  same with the velocity term of eq 11 (bundled recordings).
- Figs 8-10 (evaluate): X, Y, Z against time for one sequence: demonstration, observed hand,
  proposed DMP output, recorded partner, bio-inspired output; and a 3-D view of the exchange.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dmp_handover.experiment.plotting import (
    AXIS_NAMES,
    BIO_COLOUR,
    DEMO_COLOUR,
    OBSERVED_COLOUR,
    ORIGINAL_COLOUR,
    PROPOSED_COLOUR,
    Curve,
    plot_curves,
    plot_panels,
    plot_paths_3d,
)

#: Duration of the 1-D sample trajectory of Figs 1 and 5 (s).
SAMPLE_TAU = 1.0
#: Goal of the sample trajectory and the moved goal of Figs 1 and 5.
SAMPLE_GOAL = 1.0
MOVED_GOAL = 1.5


def sample_trajectory(n: int = 501) -> tuple[NDArray, NDArray]:
    """The 1-D demonstration of Figs 1 and 5: 0 to 1 in 1 s with an overshoot.

    .. math::

        y(u) = 10u^3 - 15u^4 + 6u^5 + 0.3 \\sin^2(\\pi u), \\qquad u = t / \\tau

    A minimum-jerk reach plus a bump: it starts and ends at rest and has a shape (the overshoot
    to about 1.05 at t = 0.77 s) that makes the difference between the formulations visible.
    """
    t = np.linspace(0.0, SAMPLE_TAU, n)
    u = t / SAMPLE_TAU
    return t, 10 * u**3 - 15 * u**4 + 6 * u**5 + 0.3 * np.sin(np.pi * u) ** 2


def fig1_goal_sensitivity(out_dir: Path) -> Path:
    """Fig 1: original and bio-inspired DMP reproducing the sample with the goal moved to 1.5."""
    from dmp_handover.dmp import DMP

    t, y = sample_trajectory()
    t_run = np.linspace(0.0, 1.5 * SAMPLE_TAU, 751)
    curves = [Curve(t, y, "learned trajectory (goal 1)", {"color": DEMO_COLOUR, "lw": 2})]
    for name, colour in (("original", PROPOSED_COLOUR), ("bio", OBSERVED_COLOUR)):
        dmp = DMP.learn(t, y, formulation=name)
        out = np.asarray(dmp.rollout(t_run, goal=np.array([MOVED_GOAL]))).reshape(-1)
        label = "original DMP (eq 1)" if name == "original" else "bio-inspired DMP (eq 5)"
        curves.append(Curve(t_run, out, f"{label}, goal 1.5", {"color": colour}))
    return plot_curves(
        out_dir / "fig1_goal_sensitivity.png",
        curves,
        "Fig 1: sensitivity to a goal changed from 1 to 1.5 at the start",
        "time t (s)",
        "position x",
        hlines=[(MOVED_GOAL, "new goal g = 1.5", {}), (SAMPLE_GOAL, "demonstrated goal g = 1",
                                                        {"color": "black", "ls": ":"})],
    )


def fig2_attractor_weights(out_dir: Path, alpha: float = 4.0) -> Path:
    """Fig 2: shape-attractor weight s and goal-attractor weight 1 - s against t / tau."""
    from dmp_handover.dmp.phase import phase
    from dmp_handover.dmp.weighting import bio_goal_weight

    u = np.linspace(0.0, 1.0, 501)
    s = phase(u, 1.0, alpha)
    crossing = np.log(2.0) / alpha
    return plot_curves(
        out_dir / "fig2_attractor_weights.png",
        [
            Curve(u, s, "shape attractor: s (eq 4)", {"color": DEMO_COLOUR}),
            Curve(u, bio_goal_weight(s), "goal attractor: 1 - s (eq 5)",
                  {"color": PROPOSED_COLOUR}),
        ],
        f"Fig 2: attractor weights of the original / bio-inspired DMP (alpha = {alpha:g})",
        "normalised time t / tau",
        "weight",
        vlines=[(crossing, f"equal weights at t = {crossing:.3f} tau", {})],
    )


#: (mu, sigma) pairs of Figs 3 and 4.
WEIGHT_PARAMETERS = ((0.3, 0.05), (0.5, 0.05), (0.7, 0.05), (0.5, 0.1), (0.5, 0.2))


def _goal_weight_figure(out_dir: Path, linear: bool) -> Path:
    from dmp_handover.dmp.weighting import goal_weight

    u = np.linspace(0.0, 1.0, 501)
    curves = [
        Curve(u, goal_weight(u, mu, sigma, linear=linear), f"mu = {mu:g}, sigma = {sigma:g}")
        for mu, sigma in WEIGHT_PARAMETERS
    ]
    if linear:
        return plot_curves(
            out_dir / "fig4_goal_weight_linear.png",
            curves,
            "Fig 4: w_g (eq 9) times the linear term 0.9 + 0.1 t/tau",
            "normalised time t / tau",
            "goal-attractor weight w_g",
            hlines=[(1.0, "1", {})],
        )
    return plot_curves(
        out_dir / "fig3_goal_weight.png",
        curves,
        "Fig 3: weighting function w_g (eq 9)",
        "normalised time t / tau",
        "goal-attractor weight w_g",
        hlines=[(1.0, "1", {})],
    )


def fig3_goal_weight(out_dir: Path) -> Path:
    """Fig 3: w_g of eq 9 for several mu, sigma."""
    return _goal_weight_figure(out_dir, linear=False)


def fig4_goal_weight_linear(out_dir: Path) -> Path:
    """Fig 4: w_g of eq 9 times the linear term (no division by zero in eq 10)."""
    return _goal_weight_figure(out_dir, linear=True)


def fig5_decoupled_mu(out_dir: Path, sigma: float = 0.05) -> Path:
    """Fig 5: decoupled DMP (eq 7) for mu = 0.3, 0.5, 0.7 with the goal moved to 1.5."""
    from dmp_handover.dmp import DMP

    t, y = sample_trajectory()
    t_run = np.linspace(0.0, 1.5 * SAMPLE_TAU, 751)
    panels = []
    for mu in (0.3, 0.5, 0.7):
        dmp = DMP.learn(t, y, formulation="decoupled", mu=mu, sigma=sigma)
        out = np.asarray(dmp.rollout(t_run, goal=np.array([MOVED_GOAL]))).reshape(-1)
        panels.append(
            (
                f"mu = {mu:g}, sigma = {sigma:g}",
                [
                    Curve(t, y, "learned trajectory", {"color": DEMO_COLOUR, "lw": 2}),
                    Curve(t_run, out, "decoupled DMP, goal 1.5", {"color": PROPOSED_COLOUR}),
                    Curve([t_run[0], t_run[-1]], [MOVED_GOAL] * 2, "new goal",
                          {"color": "grey", "ls": ":"}),
                ],
            )
        )
    return plot_panels(
        out_dir / "fig5_decoupled_mu.png",
        panels,
        "Fig 5: decoupled DMP with different mu (goal 1 -> 1.5 from the start)",
        "time t (s)",
        "position x",
        vlines=[(SAMPLE_TAU, "t = tau", {"color": "grey", "ls": "--"})],
    )


def _choose_trial(trials, rows) -> int:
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
    from dmp_handover.experiment.metrics import reversal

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
    from dmp_handover.experiment.metrics import smooth_track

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
    Fig 6 illustrates, see :func:`_choose_trial`); Figs 8-10 and the 3-D view use the same
    sequence.
    """
    trial = trials[_choose_trial(trials, rows)]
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


def recording_fig6(out_dir: Path) -> list[Path]:
    """Fig 6 (without and with kv) from the bundled recordings, for ``dmp-handover figures``."""
    from dmp_handover.experiment.evaluate import (
        DEFAULT_SETTINGS,
        evaluate_trials,
        load_trial,
        resolve_bags,
    )
    from dmp_handover.experiment.learn import (
        extract_demonstration,
        learn_demonstration,
        load_for_experiment,
    )

    demo_path, bag_paths = resolve_bags(None, None)
    demo = extract_demonstration(load_for_experiment(demo_path), "receiver")
    trials = [load_trial(p) for p in bag_paths]
    base = learn_demonstration(demo, DEFAULT_SETTINGS)
    rows, paths = evaluate_trials(base, trials, DEFAULT_SETTINGS, ("decoupled", "decoupled_kv"),
                                  keep_paths=True)
    trial = trials[_choose_trial(trials, rows)]
    mine = {f: p for (name, f), p in paths.items() if name == trial.name}
    return fig6_reversal(out_dir, demo, trial, mine)


def write_paper_figures(out_dir: Path) -> list[Path]:
    """``dmp-handover figures``: the paper's Figs 1-6 as PNG files in ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Output directory (created).

    Returns
    -------
    list of Path
        The files written: ``fig1_*.png`` ... ``fig6_*.png``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [
        fig1_goal_sensitivity(out_dir),
        fig2_attractor_weights(out_dir),
        fig3_goal_weight(out_dir),
        fig4_goal_weight_linear(out_dir),
        fig5_decoupled_mu(out_dir),
    ]
    paths += recording_fig6(out_dir)
    return paths
