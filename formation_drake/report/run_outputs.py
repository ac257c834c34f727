"""What a run folder shows, rendered from a saved run (README "The verbs").

formation_drake/pipeline/ simulates and saves the results first; this module draws
the rest. Files of a run folder, each written atomically, index.html last:

    metrics.json         scenario, controller, seed, allocation and the metrics (pipeline)
    log.npz              logged signals (pipeline.save_logs)
    trajectory.png       paper Fig. 7
    velocity_errors.png  paper Fig. 8/9
    torque.png           the applied wheel torque per robot over time, with its limit
    fuzzy_gain.png       q_v(t), q_w(t) and the sliding variables (fsmc only)
    safety_filter.png    the filter's smallest barrier value and action (with a filter)
    diagram.dot/.svg     the closed loop in the layout of Fig. 4/6 (SVG with Graphviz)
    replay.html          the recorded Meshcat animation (unless meshcat is off)
    index.html           the page that shows all of the above (report/page.py)
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the types of what the pipeline hands over; report/ runs no stage
    from formation_drake.pipeline import Run
    from formation_drake.simulate import RunResult

from formation_drake.allocation.summary import allocation_summary
from formation_drake.atomic_io import write_text
from formation_drake.errors import UserError, raise_if_terminated, say
from formation_drake.evaluation.safety import safety_text, worst_cases
from formation_drake.laws.formation_shapes import min_slot_spacing
from formation_drake.report.diagram_render import write_diagram
from formation_drake.report.figure_workers import run_concurrently
from formation_drake.report.page import (
    PAGE_NAME,
    RUN_DATA_FILES,
    RUN_FIGURES,
    SAFETY_FILTER_FIGURE,
    write_run_page,
)
from formation_drake.report.tables import metrics_table
from formation_drake.scenario import Scenario

# Every file a run writes (what `run --force` replaces in an earlier run's folder).
RUN_FILES = (*RUN_DATA_FILES, *RUN_FIGURES, SAFETY_FILTER_FIGURE, PAGE_NAME)
# The figure functions, imported at the figure stage (matplotlib is heavy, and a run
# that fails before its figures, or a verb that only reads RUN_FILES, never needs it).
_FIGURE_NAMES = ("plot_trajectory", "plot_velocity_errors", "plot_wheel_torque", "robot_colors")
# The fuzzy-gain figure draws at most this many robots (evenly spread over the indices).
MAX_GAIN_ROBOTS = 8


def _logged_extent(s: Scenario, logs: dict[str, np.ndarray]) -> np.ndarray:
    """Points the replay must show: every logged robot, slot and leader position."""
    pts = [
        logs["state"][..., :2].reshape(-1, 2),
        logs["reference"][..., :2].reshape(-1, 2),
        logs["leader"][:, :2],
    ]
    if s.world.obstacles:
        pts.append(np.asarray(s.world.obstacles, dtype=float)[:, :2])
    return np.vstack(pts)


def __getattr__(name: str) -> object:
    if name in _FIGURE_NAMES:
        from formation_drake.report import figures

        value = globals()[name] = getattr(figures, name)
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _figure(name: str) -> Callable:
    """A figure function of report/figures.py (a test may have replaced it here)."""
    return globals()[name] if name in globals() else __getattr__(name)


def summary_text(run: Run) -> str:
    """What `run` prints after the simulation: the run line, the allocation, the
    metrics table and the safety summary."""
    from formation_drake.configs import describe_params

    s, result = run.s, run.result
    lines = []
    if result.duration < s.simulation.duration - 1e-9:
        lines.append(f"stopped early at t = {result.duration:g} s")
    given = describe_params(s.controller.params)
    plant_given = describe_params(s.plant.params)
    lines.append(
        f"{s.name} with {result.controller}"
        + (f" ({given})" if given else "")
        + f" on {result.plant}"
        + (f" ({plant_given})" if plant_given else "")
        + f": {result.num_robots} robots, "
        f"{result.duration:g} s simulated in {result.wall_time:.2f} s "
        f"(real-time factor {result.realtime_factor:.1f})"
    )
    lines.append(allocation_summary(result.allocation, s.allocation.enabled))
    lines.append(
        metrics_table(
            result.metrics,
            title=f"Metrics ({result.controller}, paper units; f = mean over robots)",
        )
    )
    lines.append(safety_text(result.metrics.get("safety", {})))
    if result.metrics.get("safety_filter"):
        from formation_drake.report.page import safety_filter_text

        sf = result.metrics["safety_filter"]
        text = safety_filter_text(sf, result.safety_filter, s.safety_filter.params)
        lines.append("safety filter " + text)
    return "\n".join(lines)


def _note_figure(path: Path, title: str, text: str) -> Path:
    """A figure that says why the real one could not be drawn (keeps the folder complete)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3), dpi=100)
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.set_title(title)
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True, fontsize=11)
    from formation_drake.report.figure_file import save_figure

    return save_figure(fig, path, tight=False)


def _gain_subset(n: int) -> np.ndarray:
    """Indices of at most MAX_GAIN_ROBOTS robots, evenly spread (first and last kept)."""
    if n <= MAX_GAIN_ROBOTS:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, MAX_GAIN_ROBOTS).round().astype(int))


def write_gain_figure(
    s: Scenario, result: RunResult, path: Path, tuned: dict | None = None
) -> str | None:
    """fuzzy_gain.png for an fsmc run; returns a note when the figure is skipped.

    The figure shows the fuzzy configuration the run ended with (after live tuning, the
    tuned q_min, q_max).
    """
    lg = result.logs
    if result.gain_scheduler != "fuzzy" or not all(k in lg for k in ("q_v", "q_w", "s_v", "s_w")):
        logged = [k for k in ("q_v", "q_w") if k in lg]
        where = f" (its gains {', '.join(logged)} are in log.npz)" if logged else ""
        return (
            f"fuzzy_gain.png: not drawn, {result.controller} has no fuzzy switching gain{where}."
        )
    from formation_drake.report.fuzzy_surfaces import plot_gain_history

    idx = _gain_subset(result.num_robots)
    colors = _figure("robot_colors")(result.num_robots)  # once, not once per robot shown
    config = result.gain_scheduler_config
    if tuned and "q_min_v" in tuned:
        config = dataclasses.replace(
            config,
            linear=dataclasses.replace(
                config.linear,
                q_min=tuned["q_min_v"],
                q_max=max(tuned["q_max_v"], tuned["q_min_v"]),
            ),
            angular=dataclasses.replace(
                config.angular,
                q_min=tuned["q_min_w"],
                q_max=max(tuned["q_max_w"], tuned["q_min_w"]),
            ),
        )
    plot_gain_history(
        lg["t_control"],
        lg["s_v"][:, idx],
        lg["q_v"][:, idx],
        lg["s_w"][:, idx],
        lg["q_w"][:, idx],
        config,
        path,
        robot_labels=[f"f{i + 1}" for i in idx],
        robot_colors=[colors[i] for i in idx],
    )
    if len(idx) < result.num_robots:
        return (
            f"fuzzy_gain.png shows {len(idx)} of {result.num_robots} robots: "
            + ", ".join(f"f{i + 1}" for i in idx)
            + "."
        )
    return None


def _trajectory_figure(s: Scenario, result: RunResult, out_dir: Path) -> list[str]:
    """trajectory.png (Fig. 7); returns its notes for the page (none)."""
    _figure("plot_trajectory")(
        result.logs,
        result.allocation,
        s.world.obstacles,
        out_dir / "trajectory.png",
        title=f"{s.name}: formation trajectories ({result.controller}, {result.plant} plant)",
        obstacle_margin=s.obstacle_ring_margin(),
        violations=worst_cases(result.metrics.get("safety", {})),
    )
    return []


def _velocity_figure(s: Scenario, result: RunResult, out_dir: Path) -> list[str]:
    """velocity_errors.png (Fig. 8/9), or a note figure when nothing was tracked."""
    t = result.logs["t"]
    if t.size and t[-1] >= result.tracking_start:
        settle = {
            result.controller: (
                result.metrics.get("mean", {}).get("settle_v", float("nan")),
                result.metrics.get("mean", {}).get("settle_w", float("nan")),
            )
        }
        _figure("plot_velocity_errors")(
            {result.controller: result.logs},
            result.tracking_start,
            out_dir / "velocity_errors.png",
            settle=settle,
            title=f"{s.name}: average velocity tracking errors ({result.plant} plant)",
            bands=(s.metrics.settle_band[0], s.metrics.settle_band[1]),
        )
        return []
    msg = (
        f"No tracking phase in the simulated {result.duration:g} s: tracking starts "
        f"at t = {result.tracking_start:.3f} s, after the initialization paths."
    )
    _note_figure(
        out_dir / "velocity_errors.png", f"{s.name}: average velocity tracking errors", msg
    )
    return ["velocity_errors.png: " + msg]


def _torque_figure(
    s: Scenario, result: RunResult, out_dir: Path, limits: list[tuple[str, float]]
) -> list[str]:
    """torque.png: the applied wheel torque per robot with the binding limit; returns
    its notes for the page (one when the log has no torque)."""
    from formation_drake.report.page import binding_limit

    lg = result.logs
    if "torque" not in lg or not np.asarray(lg["torque"]).size:
        return ["torque.png: not drawn, log.npz has no wheel torque."]
    bind = binding_limit(limits)
    limit = None if bind is None else bind[1]
    what = f"limit {limit:g} N m" if limit is not None else "no torque limit"
    _figure("plot_wheel_torque")(
        lg["t_control"],
        lg["torque"],
        out_dir / "torque.png",
        limit=limit,
        title=f"{s.name}: applied wheel torque ({result.controller}, {result.plant} plant, "
        f"{what})",
        tracking_start=result.tracking_start,
    )
    return []


def _safety_filter_figure(s: Scenario, result: RunResult, out_dir: Path) -> list[str]:
    """safety_filter.png (docs/safety.md "What a run says"); returns its notes (none)."""
    from formation_drake.report.safety_filter_figures import plot_safety_filter

    lg = result.logs
    plot_safety_filter(
        lg["t_control"],
        lg["nominal_torque"],
        lg["filtered_torque"],
        out_dir / SAFETY_FILTER_FIGURE,
        min_barrier=lg.get("safety_min_barrier"),
        intervened=lg.get("safety_intervened"),
        title=f"{s.name}: safety filter {result.safety_filter} on {result.controller}",
        tracking_start=result.tracking_start,
    )
    return []


def run_captions(s: Scenario, result: RunResult, limits: list[tuple[str, float]]) -> dict:
    """The captions of this run's figures: each names only the marks its figure has
    (no obstacles in a scenario without any, no snapshots where none are drawn;
    docs/visualization.md, "The run page").

    Args:
        s: the scenario that ran (its obstacles).
        result: its result (robots, logs, allocation, metrics).
        limits: `verdict.torque_limits` of the run.
    """
    from formation_drake.report import page

    try:  # already imported for the figures; without matplotlib, the generic captions
        from formation_drake.report.figures import MAX_SNAPSHOT_ROBOTS, MAX_TORQUE_LINES
    except ImportError:
        return {}
    n = result.num_robots
    t = result.logs["t"]
    init = float(getattr(result.allocation, "init_time", 0.0) or 0.0)
    tracked = bool(t.size and np.any(t >= init) and n >= 2)
    formation = "" if not tracked else "final" if n > MAX_SNAPSHOT_ROBOTS else "snapshots"
    mean = result.metrics.get("mean") or {}
    settled = any(
        isinstance(mean.get(k), int | float) and np.isfinite(mean.get(k))
        for k in ("settle_v", "settle_w")
    )
    captions = {
        "trajectory.png": page.trajectory_caption(
            n,
            len(s.world.obstacles),
            init > 0,
            formation,
            len(worst_cases(result.metrics.get("safety", {}))),
        ),
        "torque.png": page.torque_caption(bool(limits), n, n > MAX_TORQUE_LINES),
        "fuzzy_gain.png": page.gain_caption(n > MAX_GAIN_ROBOTS),
    }
    if result.metrics.get("per_robot"):
        captions["velocity_errors.png"] = page.velocity_caption(settled)
    return captions


def _write_replay(s: Scenario, built, result: RunResult, out_dir: Path, mc, tuner) -> None:
    """replay.html: the recorded Meshcat animation, framed on what was logged."""
    viz = built.systems["meshcat_visualizer"]
    viz.frame(_logged_extent(s, result.logs), min_slot_spacing(built.slots))
    lg = result.logs
    if lg["t"].size:  # the replay ends where the run ended, not at its last kept publish
        viz.finish(
            float(lg["t"][-1]),
            lg["state"][-1].reshape(-1),
            lg["reference"][-1].reshape(-1),
            lg["leader"][-1],
        )
    viz.record_map()
    if result.safety_filter:
        lg = result.logs
        n = result.num_robots
        acted = lg.get("safety_intervened")
        if acted is None:
            u_nom = lg["nominal_torque"].reshape(-1, n, 2)
            acted = np.any(lg["filtered_torque"].reshape(-1, n, 2) != u_nom, axis=2)
        viz.mark_filter_activity(lg["t_control"], np.asarray(acted) > 0.5)
    for k, (x, y, _) in enumerate(worst_cases(result.metrics.get("safety", {}))):
        viz.mark_violation(k, x, y)
    mc.StopRecording()
    if tuner is not None:
        tuner.close()
    mc.PublishRecording()
    from formation_drake.systems.formation_visualizer import add_time_readout

    write_text(out_dir / "replay.html", add_time_readout(mc.StaticHtml(), viz.legend_html()))


def _optional(stage: str, work, warnings: list[str]):
    """Run one optional output stage; its failure becomes one line in `warnings`.

    Only Exceptions: Ctrl-C and SIGTERM still stop the run (its files so far are kept),
    also a SIGTERM whose exception a callback dropped (`raise_if_terminated`).
    """
    raise_if_terminated()
    try:
        return work()
    except Exception as e:  # noqa: BLE001 - an optional stage never loses the run
        warnings.append(f"{stage}: not written ({optional_failure(e)})")
        return None


def optional_failure(e: BaseException) -> str:
    """What went wrong in an optional stage, and what to check, in one line."""
    if isinstance(e, OSError):
        from formation_drake.errors import os_error_line

        return os_error_line(e)
    first = str(e).strip().splitlines()[0] if str(e).strip() else ""
    if isinstance(e, UserError):  # says itself what to change
        return first
    return f"{type(e).__name__}: {first}; check the installed matplotlib and Drake"


def render_outputs(run: Run, movie: bool = False) -> list[str]:
    """Render a saved run; returns the warning lines of the stages that failed.

    Every stage here is optional and comes after `pipeline.save_results` wrote log.npz
    and metrics.json: the figures, the diagram, replay.html, the movie (with `movie`) and
    index.html last. Each that fails becomes one warning line (printed on stderr here)
    and the page lists what is missing (docs/failures.md).
    """
    s, built, result, out_dir, mc, tuner = (
        run.s,
        run.built,
        run.result,
        run.out_dir,
        run.mc,
        run.tuner,
    )
    quiet = run.quiet
    tuned = run.tuned()
    notes = list(run.notes)
    verdict, torque = run.verdict, run.torque
    from formation_drake.evaluation.verdict import torque_limits

    limits = torque_limits(s, getattr(built, "plant", None))

    warnings: list[str] = []
    parent_warnings: list[str] = []

    def figure(name: str, draw):
        def task() -> tuple[list[str], list[str]]:
            failed: list[str] = []
            drawn = _optional(name, draw, failed)
            return (drawn or []), failed

        return task

    def gain_figure() -> list[str]:
        note = write_gain_figure(s, result, out_dir / "fuzzy_gain.png", tuned)
        return [note] if note else []

    def write_the_rest() -> None:
        # The live diagram in the paper's layout; its log sinks and visualizer are hidden.
        _optional(
            "diagram",
            lambda: write_diagram(
                built.diagram,
                out_dir,
                num_robots=built.num_robots,
                quiet=quiet,
                warnings=parent_warnings,
            ),
            parent_warnings,
        )
        if mc is not None:
            _optional(
                "replay.html",
                lambda: _write_replay(s, built, result, out_dir, mc, tuner),
                parent_warnings,
            )

    # The three figures are drawn in forked workers while this process writes the
    # diagram and the replay (report/figure_workers.py; docs/performance.md).
    from formation_drake.report.figure_workers import FigureWorkerError

    try:  # matplotlib once, here, before the workers fork
        for name in _FIGURE_NAMES:
            _figure(name)
    except Exception:  # noqa: BLE001, S110 - each figure's own stage says what failed
        pass
    try:
        drawn = run_concurrently(
            {
                "trajectory.png": figure(
                    "trajectory.png", lambda: _trajectory_figure(s, result, out_dir)
                ),
                "velocity_errors.png": figure(
                    "velocity_errors.png", lambda: _velocity_figure(s, result, out_dir)
                ),
                "torque.png": figure(
                    "torque.png", lambda: _torque_figure(s, result, out_dir, limits)
                ),
                "fuzzy_gain.png": figure("fuzzy_gain.png", gain_figure),
                **(
                    {
                        SAFETY_FILTER_FIGURE: figure(
                            SAFETY_FILTER_FIGURE,
                            lambda: _safety_filter_figure(s, result, out_dir),
                        )
                    }
                    if result.safety_filter
                    else {}
                ),
            },
            parent_work=write_the_rest,
        )
    except FigureWorkerError as e:
        drawn = {}
        warnings.append(f"figures: not all drawn ({e}); check free memory and matplotlib")
    figure_notes = [n for drawn_notes, _ in drawn.values() for n in drawn_notes]
    notes = [*figure_notes, *notes]
    warnings += [w for _, failed in drawn.values() for w in failed]
    warnings += parent_warnings
    if movie:
        from formation_drake.report.movie_render import write_movie

        written = _optional("movie", lambda: write_movie(out_dir), warnings) or []
        for path in written:
            if not quiet:
                say(f"wrote {path.name}")
    for n in notes:
        if not quiet:
            say("note:", n)
    missing = list(warnings)
    _optional(
        "index.html",
        lambda: write_run_page(
            out_dir,
            s,
            result,
            allocation_summary(result.allocation, s.allocation.enabled),
            (*RUN_FIGURES, SAFETY_FILTER_FIGURE) if result.safety_filter else RUN_FIGURES,
            notes,
            verdict=verdict,
            missing=missing,
            torque=torque,
            limits=limits,
            captions=run_captions(s, result, limits),
        ),
        warnings,
    )
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    return warnings
