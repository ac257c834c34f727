"""One run from spec to saved results: prepare -> build -> simulate -> save.

The verbs (`run`, `compare`, `sweep`) and the batch executor call these stages; the
report (formation_drake/report/) renders only what they return and save. The stages of
one `run` (README "The verbs"; docs/failures.md for what each failure does):

1. `prepare`: a `RunSpec` -> the validated `Scenario` (formation_drake/batch/run_spec.py).
2. `start_run`: the output folder, the live Meshcat (optional), the diagram
   (`builder.build_diagram`), the live tuner (optional), the Meshcat recording.
3. `simulate_run`: the simulation, with a progress bar; Ctrl-C in live tuning ends it.
4. `save_results`: log.npz, then metrics.json, each atomically, before any optional
   stage, so that a failure after them never loses the run's numbers.

`simulate_spec` is stages 1-4 without Meshcat for one run of a study.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formation_drake import atomic_io
from formation_drake.batch.run_spec import RunSpec, prepare_scenario
from formation_drake.builder import BuiltDiagram, build_diagram
from formation_drake.errors import UserError, say
from formation_drake.evaluation.safety import violation_lines
from formation_drake.laws.formation_shapes import min_slot_spacing
from formation_drake.scenario import Scenario
from formation_drake.simulate import RunResult, simulate

# Live tuning reads the sliders after every chunk of this many simulated seconds.
INTERACTIVE_CHUNK = 0.05
# How long `--interactive` waits for a browser to connect before it starts anyway [s].
BROWSER_WAIT = 20.0

__all__ = [
    "BROWSER_WAIT",
    "INTERACTIVE_CHUNK",
    "Run",
    "RunSpec",
    "prepare_scenario",
    "save_logs",
    "save_results",
    "simulate_run",
    "simulate_spec",
    "start_run",
]


@dataclass
class Run:
    """What the stages of one run share: the scenario, the diagram, the result.

    Args:
        s: the validated scenario.
        out_dir: the run's folder.
        built: the diagram and its systems (`builder.BuiltDiagram`).
        mc: the live Meshcat, or None.
        tuner: the live tuner (`live_tuning.LiveTuner`) of an interactive run, or None.
        quiet: print nothing but errors and warnings.
        keep_serving: after the files, keep serving the recording (`meshcat_wait`).
        result: the simulated result (after `simulate_run`).
        ctrl_c: the interactive run was stopped by Ctrl-C.
        torque: the applied-torque summary of metrics.json (after `save_results`).
        verdict: the verdict's problem lines (after `save_results`).
        notes: lines the page shows under the figures.
    """

    s: Scenario
    out_dir: Path
    built: BuiltDiagram
    mc: object = None
    tuner: object = None
    quiet: bool = False
    keep_serving: bool = False
    result: RunResult | None = None
    ctrl_c: bool = False
    torque: dict = field(default_factory=dict)
    verdict: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def tuned(self) -> dict | None:
        """The live tuner's final values, or None when the run was not tuned."""
        return self.tuner.values() if self.tuner is not None else None


def save_logs(path: Path, logs: dict[str, np.ndarray]) -> None:
    """log.npz, atomically and uncompressed (`run_log.write_log`, docs/performance.md):
    time, states, references, errors, commands, torques, gains."""
    from formation_drake.evaluation.metrics import tracking_errors
    from formation_drake.formats.run_log import write_log

    data = dict(logs)
    if "errors" not in data:  # a run's simulate() computed them once for its metrics
        data["errors"] = tracking_errors(logs["state"], logs["reference"])
    write_log(path, data)


def _planned_extent(s: Scenario, built: BuiltDiagram) -> np.ndarray:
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
    if s.world.obstacles:
        pts.append(np.asarray(s.world.obstacles, dtype=float)[:, :2])
    return np.vstack(pts)


def _viewer_lifetime(s: Scenario, keep_serving: bool) -> str:
    """What the Meshcat URL line adds when the viewer will not outlive the run."""
    from formation_drake.pipeline.meshcat_wait import can_wait

    if keep_serving and s.simulation.meshcat_wait > 0 and can_wait(sys.stdin):
        return ""
    return " (the viewer closes when the run exits; replay.html keeps it)"


def _wait_for_browser(mc: object, timeout: float) -> None:
    if timeout <= 0 or mc.GetNumActiveConnections() > 0:
        return
    say(f"waiting up to {timeout:g} s for a browser at {mc.web_url()} ...", flush=True)
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and mc.GetNumActiveConnections() == 0:
        time.sleep(0.1)


def start_run(
    s: Scenario,
    out_dir: Path,
    meshcat: bool = True,
    interactive: bool = False,
    quiet: bool = False,
    browser_wait: float = BROWSER_WAIT,
    tuner_hook: Callable[[object], None] | None = None,
    keep_serving: bool = False,
) -> Run:
    """Stage 2: the folder, the live Meshcat, the diagram, the tuner, the recording.

    Args:
        s: a validated scenario.
        out_dir: the run's folder (created).
        meshcat: start a localhost Meshcat and show the run live.
        interactive: live tuning (`formation_drake.pipeline.gain_sliders`): Meshcat sliders for
            the gains and a Stop button.
        quiet: print nothing but errors.
        browser_wait: with `interactive`, wait up to this long for a browser [s].
        tuner_hook: with `interactive`, called with the LiveTuner before the run
            (tests use it to press the button or move a slider).
        keep_serving: the run will keep serving its recording once written.
    """
    out_dir = Path(out_dir)
    if interactive and not meshcat:
        raise UserError("--interactive: live tuning needs Meshcat; drop --no-meshcat")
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
        viz.draw_obstacles(s.world.obstacles, s.obstacle_ring_margin())
        viz.draw_state(built.initial_state)
        viz.frame(_planned_extent(s, built), min_slot_spacing(built.slots))
    tuner = None
    if interactive:
        from formation_drake.pipeline.gain_sliders import LiveTuner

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
    return Run(s, out_dir, built, mc=mc, tuner=tuner, quiet=quiet, keep_serving=keep_serving)


def _progress_bar(total: float) -> tuple[object, Callable[[float, float], None]]:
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


def simulate_run(run: Run, realtime: bool = False) -> RunResult:
    """Stage 3: simulate `run.built` (paced at real time with `realtime` or live tuning).

    Live tuning reads the sliders every INTERACTIVE_CHUNK simulated seconds; it ends at
    the scenario's duration, on Stop or on Ctrl-C (`run.ctrl_c`), and every file is then
    written for what was simulated.
    """
    bar, update = _progress_bar(run.s.simulation.duration)
    try:
        if run.tuner is None:
            run.result = simulate(run.built, realtime=realtime, progress=update)
        else:
            from formation_drake.pipeline.gain_sliders import interrupt_flag

            tuner = run.tuner
            with interrupt_flag() as interrupted:
                run.result = simulate(
                    run.built,
                    realtime=True,
                    progress=update,
                    chunk=INTERACTIVE_CHUNK,
                    on_chunk=tuner.apply,
                    stop_requested=lambda: tuner.stop_requested() or interrupted(),
                )
                run.ctrl_c = interrupted()
    finally:
        bar.close()
    return run.result


def warn_violations(run: Run) -> None:
    """Print the safety violations on stderr, even when quiet (docs/safety.md)."""
    result = run.result
    for line in violation_lines(result.metrics.get("safety", {}), result.tracking_start):
        print(f"warning: {line}", file=sys.stderr)


def _run_metrics_json(run: Run, extra: dict) -> dict:
    s, result = run.s, run.result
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
        "torque": run.torque,
        "verdict": {"ok": not run.verdict, "problems": run.verdict},
        **extra,
    }


def save_results(run: Run) -> None:
    """Stage 4: log.npz, then metrics.json, each atomically; the verdict's warnings.

    A failure here is an error (the run's numbers would be lost); the optional stages
    (figures, diagram, replay, page) come after, in formation_drake/report/run_outputs.py.
    """
    from formation_drake.evaluation.verdict import applied_torque, run_verdict, torque_limits

    s, result, built = run.s, run.result, run.built
    limits = torque_limits(s, built.plant)
    run.torque = applied_torque(result.logs, limits, result.tracking_start)
    run.verdict = run_verdict(
        result.metrics, run.torque, tuple(s.metrics.settle_band), result.safety_filter
    )
    extra: dict = {}
    viz = built.systems.get("meshcat_visualizer")
    if run.mc is not None and viz is not None and viz.reduction_note():
        run.notes.append(viz.reduction_note())
    if run.tuner is not None:
        values = run.tuner.values()
        extra["live_tuning"] = {
            "final_gains": values,
            "stopped_early": result.duration < s.simulation.duration - 1e-9,
        }
        run.notes.append(
            "Live-tuned run; final slider values: "
            + ", ".join(f"{k} = {v:g}" for k, v in values.items())
        )
    save_logs(run.out_dir / "log.npz", result.logs)
    atomic_io.write_json(run.out_dir / "metrics.json", _run_metrics_json(run, extra))
    for line in run.verdict:
        print(f"warning: {line}", file=sys.stderr)


def keep_serving(run: Run) -> None:
    """With Meshcat and a terminal, serve the recording until Enter, Ctrl-C or
    `simulation.meshcat_wait` s; not after an interactive run that Ctrl-C stopped."""
    if run.keep_serving and run.mc is not None and not run.ctrl_c:
        from formation_drake.pipeline.meshcat_wait import wait_for_exit

        wait_for_exit(run.mc.web_url(), run.s.simulation.meshcat_wait)


def simulate_spec(
    spec: RunSpec,
    log_dir: str | None = None,
    on_built: Callable[[BuiltDiagram], None] | None = None,
) -> tuple[Scenario, BuiltDiagram, RunResult]:
    """Stages 1-4 of one study run, without Meshcat: the scenario, diagram and result.

    Args:
        spec: the run.
        log_dir: if given, the logs go atomically to ``<log_dir>/<run_id>/log.npz``.
        on_built: called with the diagram before it is simulated (a failed run's row
            still tells its number of robots).
    """
    if spec.block_files:
        from formation_drake.registry import ship_files

        ship_files(spec.block_files)
    s = prepare_scenario(spec)
    built = build_diagram(s)
    if on_built is not None:
        on_built(built)
    result = simulate(built)
    if log_dir is not None:
        save_logs(Path(log_dir) / spec.run_id / "log.npz", result.logs)
    return s, built, result
