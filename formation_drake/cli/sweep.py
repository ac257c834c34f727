"""`python -m formation_drake.sweep SCENARIO --grid KEY=V1,V2 ...`: many runs on Dask.

The cartesian product of the --grid overrides times the seeds 0..K-1. Seed k is
realisation k of the scenario's ``randomization`` section, exactly as in `compare` and
``run --seed k`` (`formation_drake.builder.randomization`); seeds that would all give the same
run are refused unless --allow-identical-seeds, and so is a duration that ends before
tracking starts. Each run is a Dask task (`formation_drake.batch`): a LocalCluster of
worker processes on 127.0.0.1 by default, a running cluster with --scheduler, or in
this process with --workers 0. Every finished run is appended at once to
``<out>/results.csv`` (one row per run: overrides, seed, every metric, wall time,
status), so an interrupted sweep keeps what finished and the same command with the same
--out runs only what is missing. At the end a summary per grid point is printed (mean
and std over the seeds) and written to ``<out>/summary.txt``.
"""

from __future__ import annotations

import argparse
import difflib
import itertools
import math
import sys
from pathlib import Path

from formation_drake import atomic_io
from formation_drake.atomic_io import write_json, write_text
from formation_drake.batch import STATUS_OK, open_table, run_many, where_runs
from formation_drake.batch.run_spec import RunSpec, prepare_scenario, scenario_field_paths
from formation_drake.blocks import BlockSpec
from formation_drake.builder.randomization import check_seeds_differ, describe
from formation_drake.cli import options
from formation_drake.cli.preflight import check_out_dir, check_scenario
from formation_drake.errors import (
    EXIT_RUN_FAILED,
    UserError,
    cli_entry,
    failed_runs_line,
    help_epilog,
)
from formation_drake.evaluation.safety import safety_counts
from formation_drake.evaluation.verdict import (
    failed_rows,
    failure_reason,
    failure_summary,
    run_failure,
)
from formation_drake.formats.text_tables import terminal_table
from formation_drake.registry import (
    add_block_arguments,
    file_texts,
    parse_block_spec,
    resolve_option,
    safety_filter_overrides,
)
from formation_drake.scenario import load_scenario, moved_field_message

EPILOG = """\
seeds: seed k is realisation k of the scenario's randomization section (start jitter,
disturbance phases, sensor noise; defaults in docs/comparison.md), the same run as
compare's seed k and run --seed k. Grid the factors like any field, e.g.
--grid "randomization.start_jitter=[0.1,0.1,0],[0.3,0.3,0]".

examples:
  # the controller rate at two values times 5 seeds, on one worker process per core
  python -m formation_drake.sweep triangle_curve --grid controller.rate_hz=500,1000 --seeds 5
  # a block's typed params: each value is one YAML list (commas inside brackets stay)
  python -m formation_drake.sweep triangle_curve --seeds 3 \\
      --grid controller.params.loop_gains=[5,5,5],[10,10,10]

  # grids multiply: 2 controllers x 3 disturbance scales = 6 points, 10 s each
  python -m formation_drake.sweep triangle_line --grid controller.name=fsmc,smc \\
      --grid disturbance.scale=0,1,2 --duration 10 --out runs/dist

  # list values keep their brackets; commas inside them do not split
  python -m formation_drake.sweep wedge_30 \\
      --grid "randomization.start_jitter=[0.1,0.1,0],[0.3,0.3,0]"

  # on a running Dask cluster (dask scheduler / dask worker), or serially in-process
  python -m formation_drake.sweep grid_300 --grid controller.rate_hz=500,1000 \\
      --scheduler tcp://10.0.0.5:8786
  python -m formation_drake.sweep triangle_line --grid disturbance.scale=0,1 --workers 0

Rerunning the same command with the same --out skips the runs that finished (failed
runs are tried again). Rows of results.csv: run_id, scenario, controller, seed,
duration, one column per grid key, status, error, wall_time, realtime_factor,
num_robots, init_time, total_path, longest_path, mean.<metric>, formation.<metric>,
per_robot.<metric>.<i>, safety.<name> (docs/safety.md), row_check (a row that fails it
is set aside and run again: docs/failures.md), verdict ("ok" or "failed": the run
finished but failed its verdict, why in error). The summary counts per grid point the
failed runs (crashed, diverged or failed their verdict) and the runs with a safety
violation; the metrics are over the runs that finished, those that failed their verdict
included.
"""

# Printed per grid point: (column, label, scale into the printed unit).
SUMMARY_METRICS = (
    ("mean.ave_x", "Ave_x [1e-3 m]", 1e3),
    ("mean.ave_y", "Ave_y [1e-4 m]", 1e4),
    ("mean.ave_theta", "Ave_th [1e-4 rad]", 1e4),
    ("mean.ave_v", "Ave_v [1e-3 m/s]", 1e3),
    ("mean.ave_w", "Ave_w [1e-3 rad/s]", 1e3),
    ("wall_time", "wall [s]", 1.0),
)


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `sweep` (README "The verbs")."""
    p = options.verb_parser(
        "sweep",
        "Run the cartesian product of scenario overrides times seeds in "
        "parallel on Dask and collect one table of metrics (one row per run).",
        help_epilog(EPILOG),
    )
    options.add_scenario(p)
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a scenario field by dotted path and its values (YAML each, split on the "
        "commas outside brackets: controller.params.loop_gains=[5,5,5],[10,10,10]); "
        "repeatable, the grids multiply",
    )
    p.add_argument("--seeds", type=int, default=1, metavar="K", help="seeds 0..K-1 (default 1)")
    options.add_dask(p)
    options.add_duration(p)
    add_block_arguments(p)
    options.add_out(p, "runs/sweep-<scenario>-<UTC>")
    p.add_argument(
        "--save-logs", action="store_true", help="also write <out>/logs/<run_id>/log.npz"
    )
    options.add_study_flags(p)
    return p


def split_values(text: str) -> list[str]:
    """Split ``1,2,[3,4]`` on the commas outside brackets and quotes -> ['1', '2', '[3,4]']."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    if depth != 0 or quote:
        raise UserError(f"--grid: unbalanced brackets or quotes in {text!r}")
    return out


def parse_grid(items: list[str]) -> list[tuple[str, list[str]]]:
    """``["a.b=1,2", "c=x"]`` -> [("a.b", ["1", "2"]), ("c", ["x"])]; UserError on bad syntax."""
    grid: list[tuple[str, list[str]]] = []
    for item in items:
        key, eq, values = item.partition("=")
        key = key.strip()
        if not eq or not key or not values.strip():
            raise UserError(f"--grid: expected KEY=V1,V2,..., got {item!r}")
        vals = split_values(values)
        if "" in vals:
            raise UserError(f"--grid {key}: empty value in {values!r}")
        if len(set(vals)) != len(vals):
            raise UserError(f"--grid {key}: repeated value in {values!r}")
        if any(key == k for k, _ in grid):
            raise UserError(f"--grid {key}: given twice; list all its values in one --grid")
        grid.append((key, vals))
    return grid


def _check_key(key: str, args: argparse.Namespace) -> None:
    fields = scenario_field_paths()
    if moved_field_message(key):
        raise UserError(f"--grid: {moved_field_message(key)}")
    if key.startswith(("controller.params.", "plant.params.", "safety_filter.params.")):
        return  # a block's own parameter, at any depth: checked against its config type
    if key not in fields:
        close = difflib.get_close_matches(key, fields, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise UserError(f"--grid: {key}: unknown scenario field{hint}")
    if key == "simulation.seed":
        raise UserError("--grid: simulation.seed: the seeds are set by --seeds K (0..K-1)")
    if key == "simulation.duration" and args.duration is not None:
        raise UserError("--grid: simulation.duration: conflicts with --duration")
    if key == "controller.name" and args.controller is not None:
        raise UserError("--grid: controller.name: conflicts with --controller")
    if key == "plant.name" and args.plant is not None:
        raise UserError("--grid: plant.name: conflicts with --plant")
    if key.startswith("safety_filter.") and args.safety_filter is not None:
        raise UserError(f"--grid: {key}: conflicts with --safety-filter")
    if key == "randomization.enabled":
        raise UserError(
            "--grid: randomization.enabled: every seed of a sweep applies the "
            "randomization; grid its factors (randomization.start_jitter, ...) instead"
        )


def make_specs(args: argparse.Namespace) -> tuple[list[tuple[tuple[str, str], ...]], list]:
    """The grid points and the run specs; every override is validated (UserError) first.

    A grid point whose seeds would be identical runs is refused (UserError) unless
    ``args.allow_identical_seeds``; then a warning is printed.
    """
    if args.seeds < 1:
        raise UserError(f"--seeds: must be at least 1, got {args.seeds}")
    if args.workers is not None and args.workers < 0:
        raise UserError(f"--workers: must be >= 0 (0 = serial), got {args.workers}")
    if args.workers == 0 and args.scheduler:
        raise UserError("--workers: 0 runs serially in this process; it excludes --scheduler")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration: must be a positive number of seconds, got {args.duration}")
    grid = parse_grid(args.grid)
    for key, _ in grid:
        _check_key(key, args)
    from formation_drake.builder import check_blocks

    grid = [(key, shippable_values(key, vals)) for key, vals in grid]
    controller = None
    if args.controller:
        given = parse_block_spec(args.controller, "--controller")
        entry = resolve_option("--controller", "controller", given.name)
        controller = BlockSpec(entry.spec, dict(given.params), given.label)
    extra = ()
    if args.plant:
        extra = (("plant.name", resolve_option("--plant", "plant", args.plant).spec),)
    extra += safety_filter_overrides(args.safety_filter)
    files = file_texts("controller", [controller.name] if controller else [])
    files += file_texts("plant", [args.plant] if args.plant else [])
    files += file_texts("safety_filter", [v for k, v in extra if k == "safety_filter.name"])
    for key, vals in grid:
        if key in ("controller.name", "plant.name", "safety_filter.name"):
            files += file_texts(key.partition(".")[0], [v for v in vals if v != "none"])
    base = load_scenario(args.scenario)
    points = [
        tuple(zip([k for k, _ in grid], combo, strict=True))
        for combo in itertools.product(*[vals for _, vals in grid])
    ]
    for i, point in enumerate(points):
        spec = RunSpec(args.scenario, extra + point, 0, controller, args.duration)
        try:
            s = prepare_scenario(spec, base)
            if i == 0 or any(k.startswith(("controller.", "plant.")) for k, _ in point):
                check_blocks(s)  # a bad block fails here, not in every worker
        except UserError as e:
            raise UserError(f"--grid {_label(point)}: {e}") from None
        where = _label(point) if point else ""
        warning = check_seeds_differ(s, args.seeds, args.allow_identical_seeds, where)
        if warning:
            print(warning, file=sys.stderr)
    specs = [
        RunSpec(args.scenario, extra + point, seed, controller, args.duration, files)
        for point in points
        for seed in range(args.seeds)
    ]
    for spec in specs:  # unsafe start poses of any run, before a cluster starts
        try:
            check_scenario(prepare_scenario(spec, base))
        except UserError as e:
            raise UserError(f"--grid {_label(spec.overrides)}: {e}") from None
    return points, specs


def shippable_values(key: str, values: list[str]) -> list[str]:
    """--grid values of controller.name / plant.name / safety_filter.name as names a Dask
    worker resolves too (``none``: no safety filter)."""
    group = {
        "controller.name": "controller",
        "plant.name": "plant",
        "safety_filter.name": "safety_filter",
    }.get(key)
    if group is None:
        return values
    return [
        v
        if group == "safety_filter" and v == "none"
        else resolve_option(f"--grid {key}", group, v).spec
        for v in values
    ]


def _point_of(spec: RunSpec, points: list) -> tuple[tuple[str, str], ...]:
    """The grid point of a spec: its last overrides (before them: --plant's plant.name)."""
    n = len(points[0]) if points else 0
    return spec.overrides[len(spec.overrides) - n :]


def _label(point: tuple[tuple[str, str], ...]) -> str:
    return ", ".join(f"{k}={v}" for k, v in point) or "(scenario as is)"


def _mean_std(values: list[float]) -> str:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return "n/a"
    m = sum(vals) / len(vals)
    if len(vals) < 2:
        return f"{m:.4g}"
    sd = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1))
    return f"{m:.4g} +- {sd:.2g}"


# Safety columns per grid point (formation_drake.evaluation.safety): runs with a violation, and the
# worst obstacle clearance and robot distance over the point's ok runs.
SAFETY_COLUMNS = (
    ("violation", "violations"),
    ("min_obstacle_clearance", "min clearance [m]"),
    ("min_robot_distance", "min robot dist [m]"),
)


def _min_cell(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.3f}"


def _safety_group(row: dict) -> dict:
    """The scalar ``safety.<name>`` columns of a results row as {name: value}."""
    return {k[7:]: v for k, v in row.items() if k.startswith("safety.") and k.count(".") == 1}


def summary_table(points: list, specs: list[RunSpec], rows: list[dict]) -> str:
    """Per grid point: ok / failed counts (`verdict.run_failure`: crashed, diverged or
    failed its verdict), mean +- std over the seeds of key metrics (every finished run,
    one that failed its verdict too), and the runs with a safety violation with the
    worst clearance and robot distance; then the failed runs, one line each."""
    by_point: dict = {p: [] for p in points}
    for spec, row in zip(specs, rows, strict=True):
        by_point[_point_of(spec, points)].append(row)
    # Keys with one value are the same for every point: print them once, above.
    keys = [k for k, _ in points[0]] if points else []
    fixed = [k for k in keys if len({dict(p)[k] for p in points}) == 1]
    header = [
        "grid point",
        "ok",
        "failed",
        *[label for _, label, _ in SUMMARY_METRICS],
        *[label for _, label in SAFETY_COLUMNS],
    ]
    table = [header]
    for point, prows in by_point.items():
        ok = [r for r in prows if r["status"] == STATUS_OK]  # finished: has metrics
        failed = len(failed_rows(prows))
        varying = tuple((k, v) for k, v in point if k not in fixed)
        cells = [_label(varying), str(len(prows) - failed), str(failed)]
        for column, _, scale in SUMMARY_METRICS:
            vals = [r.get(column) for r in ok]
            cells.append(_mean_std([v * scale for v in vals if isinstance(v, int | float)]))
        counts = safety_counts([{"safety": _safety_group(r)} for r in ok])
        for key, _ in SAFETY_COLUMNS:
            cells.append(str(counts[key]) if key == "violation" else _min_cell(counts[key]))
        table.append(cells)
    lines = terminal_table(header, table[1:])
    if fixed:
        lines.insert(0, "every point: " + _label(tuple((k, dict(points[0])[k]) for k in fixed)))
    shown = [
        f"  {_label(spec.overrides)}, seed {row.get('seed')}: {failure_reason(row)}"
        for spec, row in zip(specs, rows, strict=True)
        if run_failure(row) is not None
    ]
    if shown:
        lines.append("")
        lines.append(f"failures: {failure_summary(rows)}")
        lines += shown[:10]
        if len(shown) > 10:
            lines.append(f"  ... and {len(shown) - 10} more (see results.csv)")
    return "\n".join(lines)


def _tracked(row: dict) -> bool:
    """Whether an ok row has tracking metrics (its run got past the initialization)."""
    return any(k.startswith("mean.") and v is not None for k, v in row.items())


def untracked_points(points: list, specs: list[RunSpec], rows: list[dict]) -> list:
    """(point, init_time) of the grid points whose ok runs all ended before tracking."""
    out = []
    for point in points:
        ok = [
            r
            for s, r in zip(specs, rows, strict=True)
            if _point_of(s, points) == point and r["status"] == STATUS_OK
        ]
        if ok and not any(_tracked(r) for r in ok):
            out.append((point, max(float(r.get("init_time") or 0.0) for r in ok)))
    return out


def check_tracking(points: list, specs: list[RunSpec], rows: list[dict], duration) -> list[str]:
    """UserError if no ok run reached tracking (as compare); else notes on the points
    that did not."""
    missing = untracked_points(points, specs, rows)
    ok_points = {
        _point_of(s, points) for s, r in zip(specs, rows, strict=True) if r["status"] == STATUS_OK
    }
    shown = f"{duration:g} s" if duration is not None else "the scenario's duration"
    if missing and len(missing) == len(ok_points):
        init = max(t for _, t in missing)
        raise UserError(
            f"--duration: {shown} ends before the tracking phase starts (initialization "
            f"takes {init:.3f} s); no metrics to summarize (runs kept in results.csv)"
        )
    return [
        f"note: {_label(p)}: the runs end before tracking starts (initialization "
        f"{t:.3f} s), so its metrics are n/a"
        for p, t in missing
    ]


def sweep_out_dir(scenario: str) -> Path:
    """runs/sweep-<scenario>-<UTC time>/"""
    return atomic_io.default_out_dir("sweep", Path(scenario).stem)


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.sweep`."""
    args = build_parser().parse_args(argv)
    points, specs = make_specs(args)
    out = check_out_dir(args.out if args.out else sweep_out_dir(args.scenario))
    table_path = out / "results.csv"
    table, todo = open_table(table_path, specs)
    where = where_runs(args.workers, args.scheduler, "on a local cluster")
    print(
        f"sweep {args.scenario}: {len(points)} grid point(s) x {args.seeds} seed(s) = "
        f"{len(specs)} runs; {len(specs) - todo} already done in {out}/, {todo} to run {where}"
    )
    print(f"seed k changes: {describe(prepare_scenario(specs[0]))}")
    write_json(
        out / "sweep.json",
        {
            "scenario": args.scenario,
            "grid": [[k, v] for k, v in parse_grid(args.grid)],
            "seeds": args.seeds,
            "controller": args.controller,
            "duration": args.duration,
            "runs": [
                {"run_id": s.run_id, "overrides": [list(o) for o in s.overrides], "seed": s.seed}
                for s in specs
            ],
        },
    )
    log_dir = str(out / "logs") if args.save_logs else None
    rows = run_many(specs, table_path, log_dir=log_dir, **options.study_execution(args))
    notes = check_tracking(points, specs, rows, args.duration)
    text = "\n".join([summary_table(points, specs, rows), *notes])
    print(text)
    write_text(out / "summary.txt", text + "\n")
    # docs/failures.md "What counts as a failed run": crashed, diverged or failed its verdict.
    failed = len(failed_rows(rows))
    print(f"{failure_summary(rows)}; table: {table_path}")
    if failed:
        print(
            failed_runs_line(failed, len(rows), str(table_path), args.allow_failures),
            file=sys.stderr,
        )
        return 0 if args.allow_failures else EXIT_RUN_FAILED
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
