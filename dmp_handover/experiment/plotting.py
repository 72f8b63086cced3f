"""Plotting helpers: arrays in, labelled PNG files out (no DMP maths here).

Figures are drawn on :class:`matplotlib.figure.Figure` with the Agg canvas directly, so that no
global pyplot state or interactive backend is involved (safe in tests, in threads and on
machines without a display).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

#: Colours of the paper's Figs 6 and 8-10.
DEMO_COLOUR = "black"
OBSERVED_COLOUR = "tab:blue"
PROPOSED_COLOUR = "tab:red"
BIO_COLOUR = "tab:green"
ORIGINAL_COLOUR = "tab:orange"
AXIS_NAMES = ("X", "Y", "Z")


@dataclass
class Curve:
    """One line of a plot: samples, a legend label and matplotlib line style keywords."""

    t: ArrayLike
    y: ArrayLike
    label: str
    style: dict = field(default_factory=dict)


def new_figure(width: float = 7.0, height: float = 4.5) -> Figure:
    """A figure attached to an Agg canvas (inches)."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: Path, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG to ``path`` (parents created) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format="png")
    return path


def plot_curves(
    path: Path,
    curves: Sequence[Curve],
    title: str,
    xlabel: str,
    ylabel: str,
    hlines: Sequence[tuple[float, str, dict]] = (),
    vlines: Sequence[tuple[float, str, dict]] = (),
) -> Path:
    """Plot curves against time on one axes with labelled axes and a legend, save as PNG.

    Parameters
    ----------
    path : Path
        Output PNG.
    curves : sequence of Curve
        The lines.
    title, xlabel, ylabel : str
        Title and axis labels (with units).
    hlines, vlines : sequence of (value, label, style)
        Horizontal / vertical reference lines.

    Returns
    -------
    Path
        ``path``.
    """
    fig = new_figure()
    ax = fig.add_subplot()
    for c in curves:
        ax.plot(np.asarray(c.t), np.asarray(c.y), label=c.label, **c.style)
    for value, label, style in hlines:
        ax.axhline(value, label=label, **({"color": "grey", "ls": ":"} | style))
    for value, label, style in vlines:
        ax.axvline(value, label=label, **({"color": "grey", "ls": ":"} | style))
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return save_figure(fig, path)


def plot_panels(
    path: Path,
    panels: Sequence[tuple[str, Sequence[Curve]]],
    suptitle: str,
    xlabel: str,
    ylabel: str,
    vlines: Sequence[tuple[float, str, dict]] = (),
) -> Path:
    """Several axes side by side sharing the y axis (one list of curves per panel), as PNG.

    Parameters
    ----------
    path : Path
        Output PNG.
    panels : sequence of (title, curves)
        One panel each.
    suptitle, xlabel, ylabel : str
        Figure title and axis labels (with units).
    vlines : sequence of (value, label, style)
        Vertical reference lines drawn in every panel.

    Returns
    -------
    Path
        ``path``.
    """
    fig = new_figure(width=4.0 * len(panels), height=4.0)
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    for ax, (title, curves) in zip(axes, panels, strict=True):
        for c in curves:
            ax.plot(np.asarray(c.t), np.asarray(c.y), label=c.label, **c.style)
        for value, label, style in vlines:
            ax.axvline(value, label=label, **({"color": "grey", "ls": ":"} | style))
        ax.set_title(title)
        ax.set_xlabel(xlabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[0].set_ylabel(ylabel)
    fig.suptitle(suptitle)
    return save_figure(fig, path)


def plot_paths_3d(
    path: Path,
    paths: Sequence[tuple[ArrayLike, str, dict]],
    title: str,
    frame: str,
    markers: Sequence[tuple[ArrayLike, str, dict]] = (),
) -> Path:
    """3-D view of hand paths, as PNG.

    Parameters
    ----------
    path : Path
        Output PNG.
    paths : sequence of (positions (N, 3), label, style)
        The paths (m).
    title : str
        Figure title.
    frame : str
        Name of the frame the positions are expressed in (axis labels).
    markers : sequence of (point (3,), label, style)
        Single points (start, exchange) drawn as scatter markers.

    Returns
    -------
    Path
        ``path``.
    """
    fig = new_figure(width=6.5, height=6.0)
    ax = fig.add_subplot(projection="3d")
    everything = []
    for positions, label, style in paths:
        p = np.asarray(positions, dtype=float)
        everything.append(p)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], label=label, **style)
    for point, label, style in markers:
        q = np.asarray(point, dtype=float)
        everything.append(q[None, :])
        ax.scatter([q[0]], [q[1]], [q[2]], label=label, **style)
    allp = np.concatenate(everything)
    centre = (allp.max(axis=0) + allp.min(axis=0)) / 2.0
    half = max(float(np.max(allp.max(axis=0) - allp.min(axis=0))) / 2.0, 1e-3)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel(f"x in {frame} (m)")
    ax.set_ylabel(f"y in {frame} (m)")
    ax.set_zlabel(f"z in {frame} (m)")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize="small")
    return save_figure(fig, path)
