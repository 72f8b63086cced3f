"""The paper's figures from the library: ``dmp-handover figures``.

- Fig 1: original (eq 1) vs bio-inspired (eq 5) DMP with the goal moved from 1 to 1.5 at start.
- Fig 2: weights of the shape attractor (s) and of the goal attractor (1 - s).
- Fig 3, Fig 4: the goal weight w_g (eq 9) for several mu, sigma, without / with the linear term.
- Fig 5: the decoupled DMP (eq 7) for mu = 0.3, 0.5, 0.7 with sigma = 0.05, goal 1 -> 1.5.
- Fig 6: the motion reversal of the decoupled DMP driven by an observed hand without kv, and the
  same with the velocity term of eq 11 (bundled recordings).

The figures of driven trials (Fig 6 and Figs 8-10 of ``dmp-handover evaluate``, the 3-D view of
an exchange) live in :mod:`.trial_figures`, below :mod:`.evaluate`, and are importable from here
too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dmp_handover.experiment.evaluate import evaluate_trials, load_trial, resolve_bags
from dmp_handover.experiment.learn import (
    extract_demonstration,
    learn_demonstration,
    load_for_experiment,
)
from dmp_handover.experiment.plotting import (
    DEMO_COLOUR,
    OBSERVED_COLOUR,
    PROPOSED_COLOUR,
    Curve,
    plot_curves,
    plot_panels,
)
from dmp_handover.experiment.settings import DEFAULT_SETTINGS
from dmp_handover.experiment.trial_figures import (  # noqa: F401 - importable from here too
    choose_fig6_trial,
    evaluation_figures,
    exchange_3d,
    fig6_reversal,
    figs8_10_axes,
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


def recording_fig6(out_dir: Path) -> list[Path]:
    """Fig 6 (without and with kv) from the bundled recordings, for ``dmp-handover figures``."""
    demo_path, bag_paths = resolve_bags(None, None)
    demo = extract_demonstration(load_for_experiment(demo_path), "receiver")
    trials = [load_trial(p) for p in bag_paths]
    base = learn_demonstration(demo, DEFAULT_SETTINGS)
    rows, paths = evaluate_trials(base, trials, DEFAULT_SETTINGS, ("decoupled", "decoupled_kv"),
                                  keep_paths=True)
    trial = trials[choose_fig6_trial(trials, rows)]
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
