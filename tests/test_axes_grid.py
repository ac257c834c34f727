"""The one-pass layout of report/axes_grid.py: every text inside the figure, none over
another axes' texts, and each axes the size it asked for."""

from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib.image as mimage
import numpy as np
import pytest
from matplotlib.figure import Figure

from formation_drake.laws.fuzzy_rules import (
    FuzzyGainConfig,
    default_rule_base,
    two_input_rule_base,
)
from formation_drake.report import fuzzy_surfaces as fuzzy_figures
from formation_drake.report.axes_grid import EDGE_PAD, place_axes_grid
from formation_drake.report.figure_file import figure_renderer


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def _assert_laid_out(fig: Figure, axes, others=()) -> None:
    """Each axes' texts (and the ``others``: suptitle, figure legend) inside the figure
    with EDGE_PAD to spare, and no two of them over each other."""
    renderer = figure_renderer(fig)
    fig.draw_without_rendering()
    frame = fig.bbox.padded(-EDGE_PAD * fig.dpi + 1.0)  # 1 px for rounding
    boxes = [ax.get_tightbbox(renderer) for ax in np.ravel(axes)]
    boxes += [a.get_window_extent(renderer) for a in others]
    for b in boxes:
        assert frame.x0 <= b.x0 and b.x1 <= frame.x1, (b, frame)
        assert frame.y0 <= b.y0 and b.y1 <= frame.y1, (b, frame)
    for a, b in itertools.combinations(boxes, 2):
        assert not _overlap(a, b), (a, b)


def test_axes_keep_their_size_and_long_labels_push_their_neighbours_away() -> None:
    fig = Figure(figsize=(4, 3), dpi=100)
    axs = fig.subplots(2, 2)
    axs[0, 1].set_ylabel("a long label\nof two lines", fontsize=20)
    axs[1, 0].set_xticks([0, 0.5, 1], ["a rotated tick label"] * 3, rotation=60)
    axs[0, 0].set_title("a title")
    out = place_axes_grid(fig, axs, (2.0, 1.5), gap=(0.3, 0.2), top=0.4, right=0.5)
    renderer = figure_renderer(fig)
    for ax in axs.ravel():
        box = ax.get_window_extent(renderer)
        assert box.width / fig.dpi == pytest.approx(2.0)
        assert box.height / fig.dpi == pytest.approx(1.5)
    _assert_laid_out(fig, axs)
    width, height = fig.get_size_inches()
    assert (out["width"], out["height"]) == pytest.approx((width, height))
    # The room asked for right of and above the grid is left free.
    right = max(ax.get_tightbbox(renderer).x1 for ax in axs.ravel()) / fig.dpi
    top = max(ax.get_tightbbox(renderer).y1 for ax in axs.ravel()) / fig.dpi
    assert out["right"] == pytest.approx(right, abs=0.02)
    assert width - right == pytest.approx(0.5 + EDGE_PAD, abs=0.02)
    assert height - top == pytest.approx(0.4 + EDGE_PAD, abs=0.02)

    # The right column (its 20 pt label) starts gap[0] right of the left column's texts
    # (the rotated tick labels below reach furthest); the rows likewise.
    def column(c):
        return [ax.get_tightbbox(renderer) for ax in axs[:, c]]

    def row(r):
        return [ax.get_tightbbox(renderer) for ax in axs[r, :]]

    gap = min(b.x0 for b in column(1)) - max(b.x1 for b in column(0))
    assert gap / fig.dpi == pytest.approx(0.3, abs=0.02)
    gap = min(b.y0 for b in row(0)) - max(b.y1 for b in row(1))
    assert gap / fig.dpi == pytest.approx(0.2, abs=0.02)


@pytest.mark.parametrize("n, two_input", [(3, True), (20, False)])
def test_the_gain_figure_holds_every_text(tmp_path: Path, monkeypatch, n, two_input) -> None:
    drawn = {}
    real = fuzzy_figures.save_figure

    def keep(fig, path, **kwargs):
        drawn["fig"] = fig
        return real(fig, path, **kwargs)

    monkeypatch.setattr(fuzzy_figures, "save_figure", keep)
    cfg = FuzzyGainConfig(rule_base=two_input_rule_base() if two_input else default_rule_base())
    t = np.linspace(0.0, 2.0, 401)
    s = 0.3 * np.exp(-3 * t)[:, None] * np.linspace(0.5, 1.5, n)[None, :]
    q = np.full_like(s, 1.0)
    fuzzy_figures.plot_gain_history(t, s, q, -s, 10 * q, cfg, tmp_path / "g.png")
    fig = drawn["fig"]
    axs = np.reshape(fig.axes, (3, 2))
    _assert_laid_out(fig, axs, [fig._suptitle, fig.legends[0]])
    # The image is the figure: nothing cropped away, nothing added.
    height, width = mimage.imread(tmp_path / "g.png").shape[:2]
    assert np.abs(np.subtract((width, height), fig.get_size_inches() * fig.dpi)).max() <= 1.0
