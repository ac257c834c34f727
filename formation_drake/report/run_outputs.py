"""One run from scenario to files: simulate, print, and write every artefact (SPEC 1).

Files of a run folder, each written atomically, index.html last:

    metrics.json         scenario, controller, seed, allocation and the metrics
    log.npz              logged signals (formation_drake.run.save_logs)
    trajectory.png       paper Fig. 7
    velocity_errors.png  paper Fig. 8/9
    fuzzy_gain.png       q_v(t), q_w(t) and the sliding variables (fsmc only)
    diagram.dot/.svg     the closed loop in the layout of Fig. 4/6 (SVG with Graphviz)
    replay.html          the recorded Meshcat animation (unless meshcat is off)
    index.html           the page that shows all of the above (report/page.py)
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from formation_drake.atomic_io import atomic_path, write_json, write_text
from formation_drake.builder import build_diagram
from formation_drake.errors import UserError, say
from formation_drake.report.diagram_render import write_diagram
from formation_drake.report.figure_workers import run_concurrently
from formation_drake.report.figures import plot_trajectory, plot_velocity_errors, robot_colors
from formation_drake.report.page import write_run_page
from formation_drake.report.tables import metrics_table
from formation_drake.safety import safety_text, violation_lines, worst_cases
from formation_drake.scenario import Scenario
from formation_drake.simulate import RunResult, simulate

FIGURES = ("trajectory.png", "velocity_errors.png", "fuzzy_gain.png")
# Every file a run writes (what `run --force` replaces in an earlier run's folder).
RUN_FILES = (
    "metrics.json",
    "log.npz",
    *FIGURES,
    "diagram.dot",
    "diagram.svg",
    "replay.html",
    "movie.mp4",
    "movie.gif",
    "index.html",
)
# The fuzzy-gain figure draws at most this many robots (evenly spread over the indices).
MAX_GAIN_ROBOTS = 8
# Live tuning reads the sliders after every chunk of this many simulated seconds.
INTERACTIVE_CHUNK = 0.05
# How long `--interactive` waits for a browser to connect before it starts anyway [s].
BROWSER_WAIT = 20.0


def _progress_bar(total: float):
    from tqdm import tqdm

    bar = tqdm(
        total=round(total, 3),
        unit="sim s",
        file=sys.stderr,
        leave=False,
        disable=None,
        bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}]",
    )

    def update(t: float, _total: float) -> None:
        bar.update(round(t - bar.n, 3))

    return bar, update


def _planned_extent(s: Scenario, built) -> np.ndarray:
    """Points the live view must show: starts, targets, obstacles, the leader's path."""
    sl = s.leader
    x0, y0, th0 = sl.start
    t = np.linspace(0.0, s.simulation.duration, 200)
    th = th0 + sl.angular_speed * t
    if abs(sl.angular_speed) > 1e-9:
        rad = sl.linear_speed / sl.angular_speed
        x = x0 + rad * (np.sin(th) - np.sin(th0))
        y = y0 - rad * (np.cos(th) - np.cos(th0))
    else:
        x = x0 + sl.linear_speed * t * np.cos(th0)
        y = y0 + sl.linear_speed * t * np.sin(th0)
    reach = float(np.max(np.hypot(built.slots[:, 0], built.slots[:, 1]), initial=0.0))
    leader = np.stack([x, y], axis=1)
    pts = [
        built.initial_state.reshape(-1, 5)[:, :2],
        built.targets,
        leader + reach,
        leader - reach,
    ]
    if s.allocation.obstacles:
        pts.append(np.asarray(s.allocation.obstacles, dtype=float)[:, :2])
    return np.vstack(pts)


def obstacle_ring_margin(s: Scenario) -> float | None:
    """Margin of the ring around each obstacle in the replay [m]: the robot's footprint
    radius when the scenario has one (None: the visualizer's default footprint)."""
    r = getattr(s.robot, "footprint_radius", None)
    return None if r is None else float(r)


def _logged_extent(s: Scenario, logs: dict[str, np.ndarray]) -> np.ndarray:
    """Points the replay must show: every logged robot, slot and leader position."""
    pts = [
        logs["state"][..., :2].reshape(-1, 2),
        logs["reference"][..., :2].reshape(-1, 2),
        logs["leader"][:, :2],
    ]
    if s.allocation.obstacles:
        pts.append(np.asarray(s.allocation.obstacles, dtype=float)[:, :2])
    return np.vstack(pts)


def _min_slot_spacing(slots: np.ndarray) -> float:
    if len(slots) < 2:
        return float("inf")
    d = np.hypot(*(slots[:, None, :] - slots[None, :, :]).transpose(2, 0, 1))
    d[np.diag_indices_from(d)] = np.inf
    return float(d.min())


def _viewer_lifetime(s: Scenario, keep_serving: bool) -> str:
    """What the Meshcat URL line adds when the viewer will not outlive the run."""
    from formation_drake.meshcat_wait import can_wait

    if keep_serving and s.simulation.meshcat_wait > 0 and can_wait(sys.stdin):
        return ""
    return " (the viewer closes when the run exits; replay.html keeps it)"


def _wait_for_browser(mc, timeout: float) -> None:
    if timeout <= 0 or mc.GetNumActiveConnections() > 0:
        return
    say(f"waiting up to {timeout:g} s for a browser at {mc.web_url()} ...", flush=True)
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and mc.GetNumActiveConnections() == 0:
        time.sleep(0.1)


def execute_run(
    s: Scenario,
    out_dir: Path,
    meshcat: bool = True,
    realtime: bool = False,
    interactive: bool = False,
    quiet: bool = False,
    browser_wait: float = BROWSER_WAIT,
    tuner_hook=None,
    keep_serving: bool = False,
    movie: bool = False,
) -> RunResult:
    """Simulate `s` and write all outputs into `out_dir`; returns the result.

    Args:
        s: a validated scenario.
        out_dir: the run's folder (created).
        meshcat: start a localhost Meshcat, show the run live and write replay.html.
        realtime: pace the simulation at real time.
        interactive: live tuning (`formation_drake.live_tuning`): Meshcat sliders for
            the gains and a Stop button; real time, the sliders are read every
            INTERACTIVE_CHUNK simulated seconds; the run ends at the scenario's
            duration, on Stop or on Ctrl-C, and every file is written for what was
            simulated.
        quiet: print nothing but errors.
        browser_wait: with `interactive`, wait up to this long for a browser [s].
        tuner_hook: with `interactive`, called with the LiveTuner before the run
            (tests use it to press the button or move a slider).
        keep_serving: with Meshcat, once every file is written, keep serving the
            recording until Enter, Ctrl-C or `simulation.meshcat_wait` seconds
            (`formation_drake.meshcat_wait`); only when stdin is a terminal, and not
            after an interactive run that Ctrl-C stopped (the user asked to quit).
        movie: also write movie.mp4 and movie.gif from log.npz (report/movie.py).
    """
    out_dir = Path(out_dir)
    if interactive and not meshcat:
        raise UserError("--interactive: live tuning needs Meshcat; drop --no-meshcat")
    if movie:  # a missing ffmpeg is one line before anything is simulated
        from formation_drake.report.movie import ffmpeg_exe

        ffmpeg_exe()
    out_dir.mkdir(parents=True, exist_ok=True)
    mc = None
    if meshcat:
        from formation_drake.systems.formation_visualizer import start_meshcat

        mc = start_meshcat()
        if not quiet:
            say(f"Meshcat (localhost only): {mc.web_url()}{_viewer_lifetime(s, keep_serving)}")
    built = build_diagram(s, meshcat=mc)
    viz = built.systems.get("meshcat_visualizer")
    if viz is not None:
        viz.draw_obstacles(s.allocation.obstacles, obstacle_ring_margin(s))
        viz.draw_state(built.initial_state)
        viz.frame(_planned_extent(s, built), _min_slot_spacing(built.slots))
    tuner = None
    if interactive:
        from formation_drake.live_tuning import LiveTuner

        tuner = LiveTuner(mc, built)
        if not quiet:
            say(tuner.instructions(), flush=True)
        if tuner_hook is not None:
            tuner_hook(tuner)
        _wait_for_browser(mc, browser_wait)
    if mc is not None:
        mc.StartRecording(
            frames_per_second=1.0 / s.simulation.meshcat_period,
            set_visualizations_while_recording=True,
        )
    bar, update = _progress_bar(s.simulation.duration)
    ctrl_c = False
    try:
        if tuner is None:
            result = simulate(built, realtime=realtime, progress=update)
        else:
            from formation_drake.live_tuning import interrupt_flag

            with interrupt_flag() as interrupted:
                result = simulate(
                    built,
                    realtime=True,
                    progress=update,
                    chunk=INTERACTIVE_CHUNK,
                    on_chunk=tuner.apply,
                    stop_requested=lambda: tuner.stop_requested() or interrupted(),
                )
                ctrl_c = interrupted()
    finally:
        bar.close()
    if not quiet:
        if result.duration < s.simulation.duration - 1e-9:
            say(f"stopped early at t = {result.duration:g} s")
        from formation_drake.configs import describe_params

        given = describe_params(s.controller.params)
        plant_given = describe_params(s.plant.params)
        say(
            f"{s.name} with {result.controller}"
            + (f" ({given})" if given else "")
            + f" on {result.plant}"
            + (f" ({plant_given})" if plant_given else "")
            + f": {result.num_robots} robots, "
            f"{result.duration:g} s simulated in {result.wall_time:.2f} s "
            f"(real-time factor {result.realtime_factor:.1f})"
        )
        say(allocation_text(s, result))
        say(
            metrics_table(
                result.metrics,
                title=f"Metrics ({result.controller}, paper units; f = mean over robots)",
            )
        )
        say(safety_text(result.metrics.get("safety", {})))
    # Printed even when quiet: a run that hit something must say so (docs/safety.md).
    for line in violation_lines(result.metrics.get("safety", {}), result.tracking_start):
        print(f"warning: {line}", file=sys.stderr)
    write_outputs(s, built, result, out_dir, mc, tuner=tuner, quiet=quiet, movie=movie)
    if not quiet:
        say(f"results written to {out_dir}/ (open {out_dir / 'index.html'})")
    if keep_serving and mc is not None and not ctrl_c:
        from formation_drake.meshcat_wait import wait_for_exit

        wait_for_exit(mc.web_url(), s.simulation.meshcat_wait)
    return result


def allocation_text(s: Scenario, result: RunResult) -> str:
    """The allocation summary `run` prints (Sec. 3.1)."""
    from formation_drake.run import allocation_summary

    return allocation_summary(result.allocation, s.allocation.enabled)


def _note_figure(path: Path, title: str, text: str) -> Path:
    """A figure that says why the real one could not be drawn (keeps the folder complete)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3), dpi=100)
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.set_title(title)
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True, fontsize=11)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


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
    from formation_drake.report.fuzzy_figures import plot_gain_history

    idx = _gain_subset(result.num_robots)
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
        robot_colors=[robot_colors(result.num_robots)[i] for i in idx],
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
    plot_trajectory(
        result.logs,
        result.allocation,
        s.allocation.obstacles,
        out_dir / "trajectory.png",
        title=f"{s.name}: formation trajectories ({result.controller}, {result.plant} plant)",
        obstacle_margin=obstacle_ring_margin(s),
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
        plot_velocity_errors(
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


def _write_replay(s: Scenario, built, result: RunResult, out_dir: Path, mc, tuner) -> None:
    """replay.html: the recorded Meshcat animation, framed on what was logged."""
    viz = built.systems["meshcat_visualizer"]
    viz.frame(_logged_extent(s, result.logs), _min_slot_spacing(built.slots))
    viz.record_map()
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

    Only Exceptions: Ctrl-C and SIGTERM still stop the run (its files so far are kept).
    """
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


def _run_metrics_json(s, result: RunResult, torque: dict, verdict: list[str], extra: dict):
    a = result.allocation
    return {
        "scenario": s.name,
        "controller": result.controller,
        "plant": result.plant,
        "seed": result.seed,
        "num_robots": result.num_robots,
        "duration": result.duration,
        "wall_time": result.wall_time,
        "allocation": {
            "assignment": [int(v) for v in a.assignment],
            "total_path": float(a.total_path),
            "longest_path": float(a.longest_path),
            "init_time": float(a.init_time),
            "rank": int(a.rank),
            "candidates_checked": int(a.candidates_checked),
        },
        **result.metrics,
        "torque": torque,
        "verdict": {"ok": not verdict, "problems": verdict},
        **extra,
    }


def write_outputs(
    s,
    built,
    result: RunResult,
    out_dir: Path,
    mc,
    tuner=None,
    quiet: bool = False,
    movie: bool = False,
) -> list[str]:
    """Write a run's files; returns the warning lines of the optional stages that failed.

    First the results, each atomically: log.npz, then metrics.json. A failure there is an
    error (the run's numbers would be lost). Then the optional stages: the figures, the
    diagram, replay.html, the movie (with `movie`) and index.html last. Each that fails
    becomes one warning line (printed on stderr here) and the page lists what is missing
    (docs/failures.md).
    """
    from formation_drake.run import save_logs
    from formation_drake.verdict import applied_torque, run_verdict, torque_limits

    tuned = tuner.values() if tuner is not None else None
    limits = torque_limits(s, built.plant)
    torque = applied_torque(result.logs, limits, result.tracking_start)
    verdict = run_verdict(result.metrics, torque, tuple(s.metrics.settle_band))
    extra: dict = {}
    notes: list[str] = []
    viz = built.systems.get("meshcat_visualizer")
    if mc is not None and viz is not None and viz.reduction_note():
        notes.append(viz.reduction_note())
    if tuner is not None:
        extra["live_tuning"] = {
            "final_gains": tuner.values(),
            "stopped_early": result.duration < s.simulation.duration - 1e-9,
        }
        notes.append(
            "Live-tuned run; final slider values: "
            + ", ".join(f"{k} = {v:g}" for k, v in tuner.values().items())
        )
    save_logs(out_dir / "log.npz", result.logs)
    write_json(out_dir / "metrics.json", _run_metrics_json(s, result, torque, verdict, extra))
    for line in verdict:
        print(f"warning: {line}", file=sys.stderr)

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

    try:
        drawn = run_concurrently(
            {
                "trajectory.png": figure(
                    "trajectory.png", lambda: _trajectory_figure(s, result, out_dir)
                ),
                "velocity_errors.png": figure(
                    "velocity_errors.png", lambda: _velocity_figure(s, result, out_dir)
                ),
                "fuzzy_gain.png": figure("fuzzy_gain.png", gain_figure),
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
        from formation_drake.report.movie import write_movie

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
            allocation_text(s, result),
            FIGURES,
            notes,
            verdict=verdict,
            missing=missing,
            torque=torque,
        ),
        warnings,
    )
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    return warnings
