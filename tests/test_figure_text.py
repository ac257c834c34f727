"""Every figure's text is readable where it is shown (docs/visualization.md, "Text in
figures"): at least figure_text.MIN_TEXT_PX px high at the width its page shows it (the
GIF at its own width), titles clear of tick labels, colour bars where colour is a number.

The figures are the ones the product writes (captured while written, tests/figure_text.py):
a run's, a comparison's, the fuzzy verb's and a movie frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from figure_text import (
    MIN_TEXT_PX,
    WrittenFigure,
    capture_figures,
    displayed_width,
    overlaps,
)

from formation_drake import colours


def _check(fig: WrittenFigure, shown: float) -> None:
    assert fig.texts, fig.name  # the capture saw the texts
    assert fig.too_small(shown) == [], (fig.name, shown, fig.width_px)
    assert overlaps(fig, "title", "tick") == [], fig.name
    assert overlaps(fig, "tick", "tick") == [], fig.name  # no crowded tick labels


@pytest.fixture(scope="module")
def run_figures(tmp_path_factory) -> tuple[Path, dict[str, WrittenFigure]]:
    """The figures of a short triangle_curve run (fsmc: all four), drawn in-process."""
    from formation_drake.cli.run import execute_run
    from formation_drake.scenario import load_scenario

    mp = pytest.MonkeyPatch()
    mp.setenv("FORMATION_DRAKE_FIGURE_WORKERS", "0")  # figures in this process, captured
    s = load_scenario("triangle_curve")
    s.simulation.duration = 7.0  # initialization ends at 5.35 s, then tracking
    out = tmp_path_factory.mktemp("figure_text_run")
    try:
        with capture_figures() as figs:
            execute_run(s, out, meshcat=False, quiet=True)
    finally:
        mp.undo()
    return out, {f.name: f for f in figs}


@pytest.mark.parametrize(
    "name", ["trajectory.png", "velocity_errors.png", "torque.png", "fuzzy_gain.png"]
)
def test_run_figure_text_is_readable_on_the_run_page(run_figures, name: str) -> None:
    _, figs = run_figures
    fig = figs[name]
    _check(fig, displayed_width(fig.width_px, fig.height_px, first=name == "trajectory.png"))


def test_movie_frame_text_is_readable_in_the_mp4_and_the_gif(run_figures) -> None:
    from PIL import Image

    from formation_drake.report.movie_render import SIZE, write_movie

    out, _ = run_figures
    with capture_figures() as frames:
        write_movie(out, max_frames=3)
    assert len(frames) == 3 and frames[0].width_px == SIZE[0]
    with Image.open(out / "movie.gif") as gif:
        gif_width = gif.size[0]
    # The MP4 plays at its size on the page (at most the page's width), the GIF at its own.
    _check(frames[0], displayed_width(frames[0].width_px, frames[0].height_px))
    assert frames[0].too_small(gif_width) == [], gif_width


def test_many_robots_movie_frame_has_a_colour_bar_and_readable_text(tmp_path: Path) -> None:
    """12 robots coloured along the colour map: the movie says which colour is which."""
    from formation_drake.report.movie_render import GIF_WIDTH, write_movie

    n, k = 12, 40
    t = np.linspace(0.0, 2.0, k)
    ang = 2 * np.pi * np.arange(n) / n
    x = np.zeros((k, n, 5))
    x[..., 0] = t[:, None] + 2 * np.cos(ang)
    x[..., 1] = 2 * np.sin(ang)
    leader = np.stack([t, 0 * t, 0 * t], 1)
    np.savez(tmp_path / "log.npz", t=t, state=x, reference=x, leader=leader)
    with capture_figures() as frames:
        write_movie(tmp_path, max_frames=2, gif=False)
    assert frames[0].colour_bars == 1
    assert frames[0].too_small(GIF_WIDTH) == []


def test_many_robots_trajectory_and_torque_read_and_key_their_colours(tmp_path: Path) -> None:
    """12 robots: paths coloured along a colour map get a colour bar; the torque figure
    draws a band; both readable as the run page shows them."""
    from types import SimpleNamespace

    from formation_drake.report.figures import plot_trajectory, plot_wheel_torque

    n, k = 12, 200
    t = np.linspace(0.0, 4.0, k)
    ang = 2 * np.pi * np.arange(n) / n
    x = np.zeros((k, n, 5))
    x[..., 0] = t[:, None] + 2 * np.cos(ang)
    x[..., 1] = 2 * np.sin(ang)
    logs = {"t": t, "state": x, "reference": x.copy(), "leader": np.stack([t, 0 * t, 0 * t], 1)}
    torque = 3.0 * np.sin(t[:, None] * np.arange(1, 2 * n + 1))
    torque[100, :] = 4000.0  # a path switch's spike: the axis turns logarithmic beyond 10
    with capture_figures() as figs:
        plot_trajectory(logs, SimpleNamespace(init_time=0.0), [], tmp_path / "trajectory.png")
        plot_wheel_torque(t, torque, tmp_path / "torque.png")
        plot_wheel_torque(t, torque, tmp_path / "limited.png", limit=2.0)
    trajectory, torque_fig, limited = figs
    assert trajectory.colour_bars == 1
    _check(trajectory, displayed_width(trajectory.width_px, trajectory.height_px, first=True))
    assert "right-wheel torque [N m]\n(log beyond ±10)" in [t.text for t in torque_fig.texts]
    for fig in (torque_fig, limited):
        _check(fig, displayed_width(fig.width_px, fig.height_px))


def _comparison_rows():
    from formation_drake.batch import RunSpec

    rng = np.random.default_rng(3)
    rows, specs = [], []
    names = ("ave_x", "ave_y", "ave_theta", "ave_c_pos", "ave_v", "ave_w", "ave_c_vel")
    for seed in range(4):
        for k, c in enumerate(("fsmc", "smc")):
            spec = RunSpec("triangle_line", (), seed, c, 7.0)
            row = {"run_id": spec.run_id, "controller": c, "seed": seed, "status": "ok"}
            row["init_time"] = 5.03
            for m in (*names, "ave_c", "settle_v", "tv_torque", "hf_share"):
                per = (1.0 + k) * 1e-3 * (1.0 + 0.1 * rng.standard_normal(3))
                for i, v in enumerate(per):
                    row[f"per_robot.{m}.{i}"] = float(v)
                row[f"mean.{m}"] = float(per.mean())
            rows.append(row)
            specs.append(spec)
    return rows, specs


def test_comparison_figure_text_is_readable_on_the_compare_page(tmp_path: Path) -> None:
    from formation_drake.cli.compare import collect, write_outputs
    from formation_drake.report.comparison import PAGE_FIGURES

    rows, specs = _comparison_rows()
    comp = collect(tmp_path, ["fsmc", "smc"], specs, rows, tmp_path / "runs")
    with capture_figures() as figs:
        write_outputs(comp, "triangle_line: fsmc vs smc on the wheeled plant", ["s"])
    by_name = {f.name: f for f in figs}
    assert {"velocity_indices.png", "position_indices.png", "chattering.png"} <= set(by_name)
    for name, fig in by_name.items():
        first = name == PAGE_FIGURES[0]
        _check(fig, displayed_width(fig.width_px, fig.height_px, first=first))


@pytest.mark.parametrize("example", ["default", "two_input"])
def test_fuzzy_verb_figure_text_is_readable_at_page_width(tmp_path: Path, example: str) -> None:
    from formation_drake.cli.fuzzy import main

    with capture_figures() as figs:
        assert main(["--example", example, "--out", str(tmp_path)]) == 0
    (fig,) = figs
    assert fig.name == "fuzzy_rule_base.png"
    assert fig.colour_bars == (3 if example == "two_input" else 0)  # surfaces, rule matrix
    _check(fig, displayed_width(fig.width_px, fig.height_px))


def test_the_reading_rule_is_the_formula(tmp_path: Path) -> None:
    """text px = fontsize / 72 * dpi * displayed / image width, sub/superscripts at 0.7."""
    from matplotlib.figure import Figure

    from formation_drake.report.figure_file import save_figure

    fig = Figure(figsize=(10, 2), dpi=100)
    fig.text(0.1, 0.5, "plain", fontsize=9)
    fig.text(0.5, 0.5, "$q_{min}$", fontsize=10)
    with capture_figures() as figs:
        save_figure(fig, tmp_path / "a.png", tight=False)
    (w,) = figs
    assert w.width_px == 1000
    shown = dict(w.shown(500))
    assert shown["plain"] == pytest.approx(9 / 72 * 100 * 0.5)  # 6.25 px: too small
    assert shown["$q_{min}$"] == pytest.approx(10 * 0.7 / 72 * 100 * 0.5)
    assert len(w.too_small(500)) == 2  # 6.25 and 4.86 px
    assert w.too_small(1000) == []  # 12.5 and 9.72 px
    assert MIN_TEXT_PX == 9.0


def test_highlight_colour_is_no_robots_controllers_or_the_worst_cases() -> None:
    """A highlighted mark (a selected trial) never looks like a robot, a controller or a
    violation: far from every palette colour and every colour of the robots' map."""
    others = [
        *colours.robot_colours(colours.QUALITATIVE_ROBOTS),
        *colours.robot_colours(300),
        *colours.CONTROLLER_PALETTE,
        colours.WORST_CASE,
    ]
    distance = min(float(np.abs(np.subtract(colours.HIGHLIGHT, c)).max()) for c in others)
    assert distance > 0.3, distance
