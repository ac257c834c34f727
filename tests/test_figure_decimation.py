"""Many robots' paths: one collection each, thinned to the figure's pixels, looking the same.

report/figures.py draws the trajectory figure's robot and initialization paths of more
than 30 robots as one LineCollection each, with every `pixel_stride`-th sample (chords
of at most DECIMATE_CHORD_PX pixels; docs/performance.md, "A run's outputs").
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.figure import Figure

from formation_drake.report import figures


def test_the_stride_keeps_chords_under_half_a_pixel() -> None:
    fig = Figure(figsize=(5.0, 4.0), dpi=100)  # 500 x 400 px
    x = np.arange(1001) / 128.0  # 1/128 m per sample (exact in binary)
    paths = np.stack([x, np.zeros_like(x)], axis=-1)[:, None, :]
    wide = np.array([[0.0, 0.0], [78.125, 40.0]])  # over 500 px: 0.15625 m per px
    assert figures.data_per_pixel(fig, paths, wide) == 0.15625
    # 0.5 px = 0.078125 m = 10 samples.
    assert figures.pixel_stride(paths, 0.15625) == 10
    tall = np.array([[0.0, 0.0], [10.0, 125.0]])  # the height binds: 125 m over 400 px
    assert figures.data_per_pixel(fig, paths, tall) == 0.3125
    assert figures.pixel_stride(paths, 0.3125) == 20
    diagonal = paths * np.array([1.0, 1.0])  # steps of hypot(1/128, 1/128)
    diagonal[..., 1] = diagonal[..., 0]
    assert figures.pixel_stride(diagonal, 0.15625) == int(10 / np.sqrt(2))
    assert figures.pixel_stride(paths[:2], 0.15625) == 1  # too short to thin
    still = np.zeros((50, 3, 2))
    assert figures.pixel_stride(still, 0.15625) == 1  # no motion: every sample


def test_thinning_keeps_the_first_and_the_last_sample() -> None:
    paths = np.arange(11 * 2 * 2, dtype=float).reshape(11, 2, 2)
    assert np.array_equal(figures.decimated(paths, 4), paths[[0, 4, 8, 10]])
    assert np.array_equal(figures.decimated(paths, 5), paths[[0, 5, 10]])
    assert figures.decimated(paths, 1) is paths


class _Allocation:
    init_time = 0.0


def _logs(n: int, samples: int) -> dict[str, np.ndarray]:
    """Robots on arcs of circles 5 m apart, wobbling by a few pixels every ten or so."""
    t = np.linspace(0.0, 30.0, samples)
    k = np.arange(n)
    radius = 100.0 + 5.0 * k[None, :]
    ang = 0.003 * t[:, None] + 0.004 * np.sin(2.0 * t[:, None] + k[None, :])
    state = np.zeros((samples, n, 5))
    state[..., 0] = radius * np.cos(ang)
    state[..., 1] = radius * np.sin(ang)
    leader = np.stack([98.0 * np.cos(0.003 * t), 98.0 * np.sin(0.003 * t), t], axis=1)
    return {"t": t, "state": state, "reference": state.copy(), "leader": leader}


def _draw(logs: dict, path: Path, chord_px: float, monkeypatch) -> np.ndarray:
    monkeypatch.setattr(figures, "DECIMATE_CHORD_PX", chord_px)
    return mpimg.imread(figures.plot_trajectory(logs, _Allocation(), [], path))[..., :3]


def test_the_thinned_figure_has_the_full_figures_pixels(tmp_path: Path, monkeypatch) -> None:
    logs = _logs(40, 6001)
    xy = logs["state"][..., :2]
    stride = figures.pixel_stride(xy, figures.data_per_pixel(Figure((7.5, 6.5), 130), xy))
    assert stride >= 5  # really thinned: 1200 of 6001 samples or fewer
    full = _draw(logs, tmp_path / "full.png", 0.0, monkeypatch)  # stride 1: every sample
    thin = _draw(logs, tmp_path / "thin.png", figures.DECIMATE_CHORD_PX, monkeypatch)
    assert thin.shape == full.shape
    # Only antialiased edges move, by a fraction of a pixel: no pixel turns from the
    # background to a line's colour (that is a change of 0.5 or more for these colours).
    diff = np.abs(thin - full).max(axis=-1)
    assert diff.max() < 0.3
    assert np.mean(diff > 0.05) < 2e-3
    # The measure sees thinning that is too coarse: chords of 8 px cut the wobbles.
    coarse = _draw(logs, tmp_path / "coarse.png", 8.0, monkeypatch)
    assert coarse.shape != full.shape or np.abs(coarse - full).max() >= 0.3


@pytest.mark.parametrize("n", [3, 30])
def test_up_to_30_robots_each_path_is_its_own_line_of_every_sample(
    tmp_path: Path, monkeypatch, n
) -> None:
    drawn = []
    monkeypatch.setattr(figures, "_add_paths", lambda *a, **k: drawn.append(a))
    figures.plot_trajectory(_logs(n, 301), _Allocation(), [], tmp_path / "t.png")
    assert drawn == []
