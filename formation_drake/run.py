"""`python -m formation_drake.run SCENARIO`: simulate one scenario, print and write results.

Writes into the output folder: metrics.json, log.npz, trajectory.png (Fig. 7),
velocity_errors.png (Fig. 8), fuzzy_gain.png, diagram.dot (+ .svg with Graphviz),
replay.html (Meshcat recording, unless --no-meshcat), movie.mp4 and movie.gif (with
--movie) and index.html. Then, with Meshcat
on and a terminal on stdin, it keeps the live Meshcat showing the recording until Enter
(formation_drake.meshcat_wait; --no-wait or simulation.meshcat_wait: 0 skip this).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from formation_drake import atomic_io, randomization
from formation_drake.errors import ArgumentParser, UserError, cli_entry, exit_process
from formation_drake.registry import add_block_arguments
from formation_drake.scenario import Scenario, apply_override, load_scenario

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


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `run` (SPEC section 1)."""
    p = ArgumentParser(
        prog="python -m formation_drake.run",
        description="Simulate one formation-control scenario on Drake, print the paper's "
        "metrics table and write figures, logs, the diagram and a Meshcat replay.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", help="shipped scenario name (e.g. triangle_curve) or YAML path")
    add_block_arguments(p)
    p.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")
    p.add_argument(
        "--seed",
        type=int,
        help="realisation K of the scenario's randomization section (start jitter, "
        "disturbance phases, sensor noise): the run compare and sweep make at seed K "
        "(default: the nominal scenario)",
    )
    p.add_argument(
        "--out", type=Path, help="output folder (default runs/<scenario>-<controller>-<UTC>)"
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an --out folder that holds an earlier run (its files are replaced)",
    )
    p.add_argument("--no-meshcat", action="store_true", help="no Meshcat server, no replay.html")
    p.add_argument(
        "--no-wait",
        action="store_true",
        help="exit once the results are written; by default, with a terminal on stdin, "
        "Meshcat keeps showing the recording until Enter, Ctrl-C or simulation.meshcat_wait s",
    )
    p.add_argument("--realtime", action="store_true", help="pace the simulation at real time")
    p.add_argument(
        "--movie",
        action="store_true",
        help="also write movie.mp4 and movie.gif of the top-down view from log.npz "
        "(python -m formation_drake.movie; needs imageio-ffmpeg or an ffmpeg)",
    )
    p.add_argument(
        "--interactive",
        action="store_true",
        help="live tuning: Meshcat sliders for the gains and a stop button (real time)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field by dotted path (repeatable)",
    )
    return p


def prepare_scenario(args: argparse.Namespace) -> Scenario:
    """Load the scenario and apply --controller/--duration/--seed/--set overrides."""
    from formation_drake.preflight import check_scenario
    from formation_drake.registry import parse_block_spec, resolve_option
    from formation_drake.scenario import apply_block_spec, validate_scenario

    s = load_scenario(args.scenario)
    # The blocks first, so that --set controller.params.* sets the chosen block's params.
    for option, group, text in (
        ("--controller", "controller", args.controller),
        ("--plant", "plant", args.plant),
    ):
        if text:
            spec = parse_block_spec(text, option)
            resolve_option(option, group, spec.name)
            try:
                apply_block_spec(s, group, spec)
            except UserError as e:
                raise UserError(f"{option}: {e}") from None
    for item in args.set:
        if "=" not in item:
            raise UserError(f"--set: expected KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        if key.strip() == "simulation.seed":
            raise UserError("--set: simulation.seed: give the seed with --seed K")
        apply_override(s, key.strip(), value.strip())
    if args.duration is not None:
        if not np.isfinite(args.duration) or args.duration <= 0:
            raise UserError(
                f"--duration: must be a positive number of seconds, got {args.duration}"
            )
        s.simulation.duration = args.duration
    if args.seed is not None:
        if args.seed < 0:
            raise UserError(f"--seed: must be >= 0, got {args.seed}")
        s = randomization.seeded(s, args.seed)
    validate_scenario(s)
    check_scenario(s)
    return s


def default_out_dir(s: Scenario, label: str | None = None) -> Path:
    """runs/<scenario>-<controller's label or name>-<plant block's name>-<UTC time>/"""
    from formation_drake.registry import block_name

    controller = label or block_name("controller", s.controller.name)
    plant = block_name("plant", s.plant.name)
    return atomic_io.default_out_dir(s.name, f"{controller}-{plant}")


def save_logs(path: Path, logs: dict[str, np.ndarray]) -> None:
    """log.npz, atomically: time, states, references, errors, commands, torques, gains."""
    from formation_drake.metrics import tracking_errors

    data = dict(logs)
    data["errors"] = tracking_errors(logs["state"], logs["reference"])
    atomic_io.write_npz(path, data)


def allocation_summary(allocation: object, enabled: bool) -> str:
    """One paragraph on the allocation (Sec. 3.1; paper: 28.2035 m, 10.6301 m, 5.3150 s)."""
    if not enabled:
        return "allocation: off (robot i takes slot i; tracking starts at t = 0)"
    a = allocation
    assign = ", ".join(f"robot {i}->target {int(j)}" for i, j in enumerate(a.assignment[:10]))
    more = " ..." if len(a.assignment) > 10 else ""
    return (
        f"allocation: {assign}{more}\n"
        f"  total path {a.total_path:.4f} m, longest path {a.longest_path:.4f} m, "
        f"initialization time {a.init_time:.4f} s (rank {a.rank}, "
        f"{a.candidates_checked} candidate(s) checked)"
    )


def _label(args: argparse.Namespace) -> str | None:
    from formation_drake.registry import parse_block_spec

    return parse_block_spec(args.controller, "--controller").label if args.controller else None


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.run`."""
    args = build_parser().parse_args(argv)
    s = prepare_scenario(args)
    from formation_drake.preflight import check_fresh_run_dir
    from formation_drake.report.run_outputs import RUN_FILES, execute_run

    execute_run(
        s,
        out_dir=check_fresh_run_dir(
            args.out or default_out_dir(s, _label(args)),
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
    return 0


if __name__ == "__main__":
    exit_process(main())
