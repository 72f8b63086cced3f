"""``dmp-handover figures``: the paper's Figs 1-6 as labelled PNG files."""

import re

import numpy as np
import pytest
from matplotlib.image import imread

from dmp_handover.experiment import figures, plotting

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def bundled_bags():
    """The bundled recordings (they ship with the package: missing ones are an error)."""
    from dmp_handover.recordings import bundled_recordings

    return bundled_recordings()


def assert_drawn_png(path):
    """A PNG file with something drawn on it (not a blank canvas)."""
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = imread(path)
    assert image.shape[0] > 200 and image.shape[1] > 200
    # a blank figure is one colour; lines, text and a legend give many distinct grey levels
    assert np.unique(np.round(image[..., :3].mean(axis=2), 2)).size > 20


def test_plot_curves_writes_a_labelled_png(tmp_path):
    t = np.linspace(0.0, 1.0, 50)
    out = plotting.plot_curves(
        tmp_path / "sub" / "a.png",
        [plotting.Curve(t, t**2, "square"), plotting.Curve(t, t, "line", {"ls": "--"})],
        "title", "time (s)", "x (m)", hlines=[(1.0, "one", {})],
    )
    assert out == tmp_path / "sub" / "a.png"
    assert_drawn_png(out)


def test_plot_paths_3d(tmp_path):
    t = np.linspace(0.0, 1.0, 50)
    p = np.column_stack([t, np.sin(t), t**2])
    out = plotting.plot_paths_3d(tmp_path / "b.png", [(p, "path", {})], "3-D", "lwr_base",
                                 markers=[(p[0], "start", {"marker": "o"})])
    assert_drawn_png(out)


def test_sample_trajectory_starts_and_ends_at_rest():
    # Figs 1 and 5 need a demonstration from rest to rest (the DMP starts with v = 0)
    t, y = figures.sample_trajectory()
    assert y[0] == pytest.approx(0.0) and y[-1] == pytest.approx(figures.SAMPLE_GOAL)
    v = np.gradient(y, t)
    assert abs(v[0]) < 0.05 and abs(v[-1]) < 0.05
    assert y.max() > 1.04  # the overshoot (1.048) that makes the formulations differ


def test_library_figures_1_to_5(tmp_path):
    paths = [
        figures.fig1_goal_sensitivity(tmp_path),
        figures.fig2_attractor_weights(tmp_path),
        figures.fig3_goal_weight(tmp_path),
        figures.fig4_goal_weight_linear(tmp_path),
        figures.fig5_decoupled_mu(tmp_path),
    ]
    for number, path in enumerate(paths, start=1):
        assert re.fullmatch(rf"fig{number}_\w+\.png", path.name)
        assert_drawn_png(path)


@pytest.mark.slow
def test_write_paper_figures_writes_figs_1_to_6(tmp_path, bundled_bags):
    paths = figures.write_paper_figures(tmp_path / "figs")
    names = sorted(p.name for p in paths)
    for number in range(1, 7):
        assert any(re.fullmatch(rf"fig{number}_\w+\.png", n) for n in names), names
    assert {"fig6_reversal_without_kv.png", "fig6_reversal_with_kv.png"} <= set(names)
    for path in paths:
        assert path.parent == tmp_path / "figs"
        assert_drawn_png(path)
