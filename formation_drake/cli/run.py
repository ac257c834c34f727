"""`python -m formation_drake.run SCENARIO`: simulate one scenario, print and write results.

Writes into the output folder: metrics.json, log.npz, trajectory.png (Fig. 7),
velocity_errors.png (Fig. 8), fuzzy_gain.png, diagram.dot (+ .svg with Graphviz),
replay.html (Meshcat recording, unless --no-meshcat), movie.mp4 and movie.gif (with
--movie) and index.html. Then, with Meshcat
on and a terminal on stdin, it keeps the live Meshcat showing the recording until Enter
(formation_drake.pipeline.meshcat_wait; --no-wait or simulation.meshcat_wait: 0 skip this).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from formation_drake import atomic_io
from formation_drake.batch import run_spec
from formation_drake.batch.run_spec import RunSpec
from formation_drake.cli.options import add_duration, add_out, add_scenario, add_set, verb_parser
from formation_drake.errors import (
    EXIT_RUN_FAILED,
    UserError,
    cli_entry,
    exit_note,
    exit_process,
    help_epilog,
    say,
)
from formation_drake.registry import add_block_arguments

if TYPE_CHECKING:
    from formation_drake.scenario import Scenario
    from formation_drake.simulate import RunResult

EPILOG = """\
examples:
  python -m formation_drake.run triangle_curve
  python -m formation_drake.run triangle_curve --seed 3   # compare's seed-3 run
  python -m formation_drake.run triangle_line --controller smc --duration 10 --no-meshcat
  python -m formation_drake.run my_scenario.yaml --set controller.rate_hz=500 --out runs/a
  python -m formation_drake.run triangle_curve --controller ./my_ctrl.py \\
      --set controller.params.kp=2
  python -m formation_drake.run triangle_curve --no-meshcat \\
      --controller '{name: fsmc, params: {loop_gains: [5, 5, 5]}, label: fsmc_c5}'
"""

# The switches of `run`: (flag, help).
FLAGS = (
    (
        "--force",
        "write into an --out folder that holds an earlier run (its files are replaced)",
    ),
    ("--no-meshcat", "no Meshcat server, no replay.html"),
    (
        "--no-wait",
        "exit once the results are written; by default, with a terminal on stdin, "
        "Meshcat keeps showing the recording until Enter, Ctrl-C or simulation.meshcat_wait s",
    ),
    ("--realtime", "pace the simulation at real time"),
    (
        "--movie",
        "also write movie.mp4 and movie.gif of the top-down view from log.npz "
        "(python -m formation_drake.movie; needs imageio-ffmpeg or an ffmpeg)",
    ),
    ("--interactive", "live tuning: Meshcat sliders for the gains and a stop button (real time)"),
    (
        "--allow-failures",
        "exit 0 even when the run failed its verdict (by default: exit status 3, after "
        "every file is written; docs/failures.md)",
    ),
)


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `run` (README "The verbs")."""
    p = verb_parser(
        "run",
        "Simulate one formation-control scenario on Drake, print the paper's "
        "metrics table and write figures, logs, the diagram and a Meshcat replay.",
        help_epilog(EPILOG),
    )
    add_scenario(p)
    add_block_arguments(p)
    add_duration(p)
    p.add_argument(
        "--seed",
        type=int,
        help="realisation K of the scenario's randomization section (start jitter, "
        "disturbance phases, sensor noise): the run compare and sweep make at seed K "
        "(default: the nominal scenario)",
    )
    add_out(p, "runs/<scenario>-<controller>-<UTC>")
    for flag, text in FLAGS:
        p.add_argument(flag, action="store_true", help=text)
    add_set(p)
    return p


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The validated scenario of the command line: its blocks, --set, --duration, --seed.

    The options are checked here, by name; `run_spec.prepare_scenario` applies them in
    the order the studies do, so that ``run --seed k`` is seed k of compare and sweep.
    """
    from formation_drake.cli.preflight import check_scenario
    from formation_drake.registry import (
        parse_block_spec,
        resolve_option,
        safety_filter_overrides,
    )

    blocks = {}
    for option, group, text in (
        ("--controller", "controller", args.controller),
        ("--plant", "plant", args.plant),
    ):
        if text:
            spec = parse_block_spec(text, option)
            resolve_option(option, group, spec.name)
            blocks[group] = spec
    overrides = list(safety_filter_overrides(args.safety_filter))
    for item in args.set:
        if "=" not in item:
            raise UserError(f"--set: expected KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        if key.strip() == "simulation.seed":
            raise UserError("--set: simulation.seed: give the seed with --seed K")
        overrides.append((key.strip(), value.strip()))
    if args.duration is not None and (not np.isfinite(args.duration) or args.duration <= 0):
        raise UserError(f"--duration: must be a positive number of seconds, got {args.duration}")
    if args.seed is not None and args.seed < 0:
        raise UserError(f"--seed: must be >= 0, got {args.seed}")
    spec = RunSpec(
        args.scenario,
        tuple(overrides),
        seed=args.seed,
        controller=blocks.get("controller"),
        duration=args.duration,
        plant=blocks.get("plant"),
    )
    s = run_spec.prepare_scenario(spec, options={"controller": "--controller", "plant": "--plant"})
    check_scenario(s)
    return s


def run_out_dir(s: Scenario, label: str | None = None) -> Path:
    """runs/<scenario>-<controller's label or name>-<plant block's name>-<UTC time>/"""
    from formation_drake.registry import block_name

    controller = label or block_name("controller", s.controller.name)
    plant = block_name("plant", s.plant.name)
    return atomic_io.default_out_dir(s.name, f"{controller}-{plant}")


def execute_run(
    s: Scenario,
    out_dir: Path,
    meshcat: bool = True,
    realtime: bool = False,
    interactive: bool = False,
    quiet: bool = False,
    browser_wait: float | None = None,
    tuner_hook: Callable[[object], None] | None = None,
    keep_serving: bool = False,
    movie: bool = False,
) -> RunResult:
    """Simulate `s` and write all outputs into `out_dir`; returns the result.

    The pipeline's stages (formation_drake/pipeline/: start, simulate, save the
    results), then the report's (formation_drake/report/run_outputs.py: figures,
    diagram, replay, movie, page), then, with `keep_serving`, the live Meshcat.

    Args:
        s: a validated scenario.
        out_dir: the run's folder (created).
        meshcat: start a localhost Meshcat, show the run live and write replay.html.
        realtime: pace the simulation at real time.
        interactive: live tuning (`formation_drake.pipeline.gain_sliders`): Meshcat sliders for
            the gains and a Stop button; real time; the run ends at the scenario's
            duration, on Stop or on Ctrl-C, and every file is written for what was
            simulated.
        quiet: print nothing but errors and warnings.
        browser_wait: with `interactive`, wait up to this long for a browser [s]
            (None: `pipeline.BROWSER_WAIT`).
        tuner_hook: with `interactive`, called with the LiveTuner before the run.
        keep_serving: with Meshcat, once every file is written, keep serving the
            recording until Enter, Ctrl-C or `simulation.meshcat_wait` seconds (only
            when stdin is a terminal, and not after Ctrl-C stopped a tuned run).
        movie: also write movie.mp4 and movie.gif from log.npz (report/movie_render.py).
    """
    from formation_drake import pipeline
    from formation_drake.report.run_outputs import render_outputs, summary_text

    if interactive and not meshcat:
        raise UserError("--interactive: live tuning needs Meshcat; drop --no-meshcat")
    if movie:  # a missing ffmpeg is one line before anything is simulated
        from formation_drake.report.movie_render import ffmpeg_exe

        ffmpeg_exe()
    wait = pipeline.BROWSER_WAIT if browser_wait is None else browser_wait
    run = pipeline.start_run(
        s, Path(out_dir), meshcat, interactive, quiet, wait, tuner_hook, keep_serving
    )
    result = pipeline.simulate_run(run, realtime=realtime or interactive)
    if not quiet:
        say(summary_text(run))
    pipeline.warn_violations(run)
    pipeline.save_results(run)
    result.verdict = list(run.verdict)
    render_outputs(run, movie=movie)
    if not quiet:
        say(f"results written to {run.out_dir}/ (open {run.out_dir / 'index.html'})")
    pipeline.keep_serving(run)
    return result


def _label(args: argparse.Namespace) -> str | None:
    from formation_drake.registry import parse_block_spec

    return parse_block_spec(args.controller, "--controller").label if args.controller else None


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.run`."""
    args = build_parser().parse_args(argv)
    s = scenario_from_args(args)
    from formation_drake.cli.preflight import check_fresh_run_dir
    from formation_drake.report.run_outputs import RUN_FILES

    result = execute_run(
        s,
        out_dir=check_fresh_run_dir(
            args.out or run_out_dir(s, _label(args)),
            args.force,
            RUN_FILES,
            "--out" if args.out else "runs/ (the default output folder; give --out)",
        ),
        meshcat=not args.no_meshcat,
        realtime=args.realtime or args.interactive,
        interactive=args.interactive,
        keep_serving=not args.no_wait,
        movie=args.movie,
    )
    if result.verdict:  # docs/failures.md "What counts as a failed run"
        kind = "warning" if args.allow_failures else "error"
        problems = f"{len(result.verdict)} problem{'s' if len(result.verdict) > 1 else ''}"
        print(
            f"{kind}: the run failed its verdict ({problems} above; every file is written; "
            f"{exit_note(args.allow_failures)})",
            file=sys.stderr,
        )
        return 0 if args.allow_failures else EXIT_RUN_FAILED
    return 0


if __name__ == "__main__":
    exit_process(main())
