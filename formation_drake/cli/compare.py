"""`python -m formation_drake.compare SCENARIO --controllers A B ...`: paired A/B runs.

Seed k gives every controller the same realisation of the scenario's ``randomization``
section (start-pose jitter, disturbance phases, sensor-noise sequence: all drawn from
seed k; `formation_drake.builder.randomization`), so the controllers are compared on identical
conditions and ``run --seed k`` repeats one of the runs. The runs go through
`formation_drake.batch.run_many` (a Dask LocalCluster by default, ``--workers 0`` in
this process) into ``<out>/runs.csv``; then the Table-2-style table and the figures of
`formation_drake.report.comparison` are written into ``<out>/``. Argument parsing and
output only; the statistics are in `formation_drake.stats`, see docs/comparison.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formation_drake import atomic_io
from formation_drake.atomic_io import write_json
from formation_drake.batch import (
    STATUS_OK,
    RunSpec,
    open_table,
    prepare_scenario,
    run_many,
    where_runs,
)
from formation_drake.batch.overrides import (
    comparison_overrides,
    item_overrides,
    parse_sets,
)
from formation_drake.blocks import BlockSpec
from formation_drake.builder import randomization
from formation_drake.cli import options
from formation_drake.cli.preflight import check_out_dir, check_scenario
from formation_drake.configs import describe_params
from formation_drake.errors import (
    EXIT_RUN_FAILED,
    UserError,
    cli_entry,
    failed_runs_line,
    help_epilog,
)
from formation_drake.evaluation.verdict import (
    failed_rows,
    failure_summary,
    limits_text,
    torque_limits,
)
from formation_drake.formats.run_log import LOG_NAME, DamagedLogError, read_log
from formation_drake.registry import (
    NO_SAFETY_FILTER,
    add_safety_filter_argument,
    file_texts,
    parse_block_spec,
    resolve_option,
    safety_filter_overrides,
)
from formation_drake.scenario import load_scenario
from formation_drake.stats import TESTS

EPILOG = """\
pairing:
  seed k gives every controller the same start poses, disturbance phases and sensor
  noise: realisation k of the scenario's randomization section, whose defaults are
      randomization.start_jitter=[0.2, 0.2, 0.1]   (std of the start poses [m, m, rad])
      randomization.disturbance_phase=true         (one random phase per robot)
      randomization.sensor_noise=true              (the noise sequence follows the seed)
  (run --seed k repeats seed k's run). Seeds that would all be the same run are refused
  unless --allow-identical-seeds.

controllers: each item is a block name or path, or a YAML flow mapping
  '{name: BLOCK, params: {...}, label: TEXT}' (quote it for the shell): the same block may
  appear twice with different params; labels (default: the block's name, made unique)
  name the rows, folders, figures and legends. Any item may be first (the reference).

statistics (--test paired, the default): per index and controller against the first,
  the mean paired difference with its 95 % t interval, the ratio of the means, the
  paired t-test and Wilcoxon signed-rank p-values and Holm's correction over the table;
  a power note gives the seeds needed for a 10 % difference. --test welch: Welch's
  unpaired t-test instead (docs/comparison.md says when each applies).

--actual-environment (the paper's Table 3) sets, unless the scenario file or --set does:
      environment.sensor_noise=[0.0005, 0.0005, 0.001, 0.005, 0.005]  (std of x, y, theta, v, w)
      environment.actuation_delay=true      (one control sample)
      environment.torque_limit=30           (N m per wheel)
      controller.params.command_filter_hz=10  (command-rate filter, each block that has it)

outputs in --out (default runs/compare-<scenario>-<UTC>/):
  runs.csv (one row per run), runs/<run_id>/log.npz, comparison.md|csv|json,
  velocity_errors.png, position_indices.png, velocity_indices.png, chattering.png,
  compare.json (the settings). The same command with the same --out runs only what is
  missing; Ctrl-C keeps the finished runs.

examples:
  python -m formation_drake.compare triangle_curve --controllers fsmc smc fagntsmc --seeds 5
  python -m formation_drake.compare triangle_line --controllers fsmc fagntsmc --seeds 10 \\
      --actual-environment --duration 20 --out runs/line-actual
  python -m formation_drake.compare triangle_curve --controllers fsmc fagntsmc --seeds 2 \\
      --duration 3 --workers 0 --set disturbance.scale=2
  python -m formation_drake.compare triangle_curve --seeds 3 --controllers \\
      '{name: fsmc, params: {loop_gains: [5, 5, 5]}, label: c5}' '{name: fsmc, label: c10}'
"""


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `compare` (README "The verbs")."""
    p = options.verb_parser(
        "compare",
        "Paired comparison of controllers: every controller runs on the same "
        "seeds (identical start poses, disturbances and noise); prints and writes a "
        "Table-2-style table (per robot and mean, paper units, mean ± std over seeds), "
        "the paired statistics of every controller against the first (difference with "
        "95 % CI, ratio, paired t and Wilcoxon p, Holm-corrected) and the figures of "
        "the paper's Fig. 8-11 plus chattering.",
        help_epilog(EPILOG),
    )
    options.add_scenario(p)
    p.add_argument(
        "--controllers",
        nargs="+",
        required=True,
        metavar="BLOCK",
        help="two or more controller blocks: fsmc, smc, smc_sat, fagntsmc, an entry point "
        "name, package.module:factory or path/to/file.py[:factory], or a YAML flow mapping "
        "'{name: BLOCK, params: {...}, label: TEXT, safety_filter: FILTER}' (the same "
        "controller with and without a filter: '{name: fsmc, safety_filter: cbf}'); the "
        "first is the reference of the tests",
    )
    p.add_argument(
        "--plant",
        metavar="BLOCK",
        help="plant block of every run (default: the scenario's, the paper's wheeled robots)",
    )
    add_safety_filter_argument(p)
    p.add_argument(
        "--seeds", type=int, default=5, metavar="K", help="seeds 0..K-1 per controller (default 5)"
    )
    p.add_argument(
        "--first-seed",
        type=int,
        default=0,
        metavar="S",
        help="use seeds S..S+K-1 instead (default 0)",
    )
    options.add_duration(p)
    options.add_out(p, "runs/compare-<scenario>-<UTC>")
    options.add_dask(p)
    options.add_set(p, "repeatable; applied last")
    p.add_argument(
        "--actual-environment",
        action="store_true",
        help="sensor noise, one-sample actuation delay and a torque limit "
        "(the paper's Table 3; values below)",
    )
    p.add_argument(
        "--test",
        choices=TESTS,
        default="paired",
        help="paired: paired t-test and Wilcoxon on the per-seed differences (default); "
        "welch: Welch's unpaired t-test",
    )
    p.add_argument(
        "--tune-budget",
        type=int,
        metavar="T",
        help="first tune every controller with T trials (the same training seeds and "
        "objective for each; docs/tuning.md), then compare the tuned controllers",
    )
    p.add_argument(
        "--tune-seeds",
        type=int,
        default=3,
        metavar="K",
        help="training seeds of each study (default 3)",
    )
    p.add_argument(
        "--tune-first-seed",
        type=int,
        default=1000,
        metavar="S",
        help="first training seed (default 1000; must not overlap the compared seeds)",
    )
    p.add_argument(
        "--tune-objective",
        action="append",
        default=[],
        metavar="METRIC",
        help="the studies' objective (repeatable; default mean.ave_c)",
    )
    p.add_argument(
        "--space",
        type=Path,
        metavar="FILE",
        help="with --tune-budget: YAML mapping each item's label to its search space "
        "(tune's --space format; docs/tuning.md)",
    )
    options.add_study_flags(p)
    return p


# ---------------------------------------------------------------------------- settings


def comparison_specs(
    scenario: str,
    controllers: Sequence[str | BlockSpec],
    seeds: Sequence[int],
    duration: float | None,
    overrides: tuple[tuple[str, str], ...],
    block_files: tuple[tuple[str, str], ...] = (),
) -> list[RunSpec]:
    """The paired runs, seed-major, so an interrupted comparison holds whole pairs.

    Seed k is the same experiment for every item: the same overrides and realisation k,
    except that an --actual-environment setting of ``controller.params`` goes only to
    the blocks whose config has the field. `block_files` (`registry.file_texts`) travel
    with every run, for remote workers.
    """
    own = [item_overrides(c, overrides) for c in controllers]
    return [
        RunSpec(scenario, own[i], seed, controller, duration, block_files)
        for seed in seeds
        for i, controller in enumerate(controllers)
    ]


@dataclass(frozen=True)
class StudyItem:
    """One controller of a study: its spec, as workers resolve it, and its label."""

    spec: BlockSpec  # name resolvable in every process (a file by its absolute path)
    label: str  # rows, folders, figures and legends
    given: str  # as the user wrote it (for messages)


def study_items(texts: Sequence[str], option: str = "--controllers") -> list[StudyItem]:
    """The blocks of a study from their command-line items; UserError naming `option`.

    Each item is a name or path, or ``{name: BLOCK, params: {...}, label: TEXT}``. The
    params are checked against the block's config type; labels default to the block's
    name, made unique with ``_2``, ``_3``; two items with the same given label, or the
    same block with the same params, are an error.
    """
    from formation_drake.scenario import Scenario, apply_block_spec

    items: list[StudyItem] = []
    seen_spec: dict[str, str] = {}
    explicit = [s.label for s in (parse_block_spec(t, option) for t in texts) if s.label]
    taken: set[str] = set()
    for text in texts:
        spec = parse_block_spec(text, option)
        entry = resolve_option(option, "controller", spec.name)
        sf, sf_name = spec.safety_filter, None
        try:
            probe = Scenario()
            apply_block_spec(probe, "controller", BlockSpec(entry.spec, spec.params))
            if sf is not None and sf.name != NO_SAFETY_FILTER:
                sf_entry = resolve_option("safety_filter", "safety_filter", sf.name)
                sf, sf_name = BlockSpec(sf_entry.spec, dict(sf.params)), sf_entry.name
                apply_block_spec(probe, "safety_filter", sf)
        except UserError as e:
            raise UserError(f"{option}: {text}: {e}") from None
        filter_key = None if sf is None else [sf.name, sf.params]
        key = json.dumps([entry.spec, spec.params, filter_key], sort_keys=True)
        if key in seen_spec and spec.label is None:
            if seen_spec[key] == text:
                raise UserError(f"{option}: {text!r} given twice")
            raise UserError(
                f"{option}: {text!r} and {seen_spec[key]!r} are the same block with the same "
                "params; give one other params or a label"
            )
        seen_spec.setdefault(key, text)
        if spec.label is not None:
            if spec.label in taken:
                raise UserError(f"{option}: two items have the label {spec.label!r}")
            label = spec.label
        else:
            stem = entry.name + (f"+{sf_name}" if sf_name else "")
            label, k = stem, 2
            while label in taken or label in explicit:
                label, k = f"{stem}_{k}", k + 1
        taken.add(label)
        run_label = None if label == entry.name else label
        block = BlockSpec(entry.spec, dict(spec.params), run_label, sf)
        items.append(StudyItem(block, label, text))
    if len(items) < 2:
        raise UserError(f"{option}: need at least two to compare, got {len(items)}")
    return items


def check_controllers(controllers: Sequence[str]) -> list[str]:
    """The labels of the study's controllers, or UserError naming a bad item (`study_items`)."""
    return [item.label for item in study_items(controllers)]


def shippable_controllers(controllers: Sequence[str]) -> list[str | BlockSpec]:
    """The controllers as every process resolves them (a file by its absolute path)."""
    return [item.spec for item in study_items(controllers)]


def check_numbers(
    seeds: int, first_seed: int, duration: float | None, workers: int | None, scheduler: str | None
) -> None:
    """UserError naming a bad --seeds, --first-seed, --duration or --workers."""
    if seeds < 1:
        raise UserError(f"--seeds: must be at least 1, got {seeds}")
    if first_seed < 0:
        raise UserError(f"--first-seed: must be >= 0, got {first_seed}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise UserError(f"--duration: must be a positive number of seconds, got {duration}")
    if workers is not None and workers < 0:
        raise UserError(f"--workers: must be >= 0 (0 = serial), got {workers}")
    if workers == 0 and scheduler:
        raise UserError("--workers: 0 runs serially in this process; it excludes --scheduler")


def scenario_torque_limits(s: object) -> list[tuple[str, float]]:
    """`torque_limits` of a scenario before its diagram is built (for settings lines).

    The plant's own limit is read from the plant block's config (its defaults updated by
    ``plant.params``), e.g. the multibody plant's ``motor_torque_limit`` of 10 N m
    (docs/failures.md "A failed run says so").

    Args:
        s: a prepared scenario.
    """
    from types import SimpleNamespace

    from formation_drake.registry import block_config, resolve

    try:
        params = block_config(resolve("plant", s.plant.name), s.plant.params, "plant.params")
    except UserError:  # a bad plant is refused before any run (check_blocks), named there
        params = None
    return torque_limits(s, SimpleNamespace(params=params, robot=s.robot))


def settings_lines(
    scenario: str,
    controllers: Sequence[str],
    seeds: Sequence[int],
    duration: float | None,
    overrides: Sequence[tuple[str, str]],
    actual_environment: bool,
    items: Sequence[StudyItem] = (),
) -> list[str]:
    """The settings of a comparison as the list on top of comparison.md.

    `items` (`study_items`) adds what each label is: its block and the params it gives.
    """
    first = items[0].spec if items else None
    own = item_overrides(first, tuple(overrides)) if first else tuple(overrides)
    s = prepare_scenario(RunSpec(scenario, own, seeds[0], first, duration))
    env = s.environment
    seeds_text = f"{seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    lines = [
        f"scenario: {scenario} ({s.description})" if s.description else f"scenario: {scenario}",
        f"controllers: {', '.join(controllers)} (reference of the tests: {controllers[0]})",
        f"seeds: {seeds_text} ({len(seeds)} per controller, paired: seed k is the same "
        "start, disturbance and noise for every controller; `run --seed k` repeats it)",
        f"seed changes: {randomization.describe(s)}",
        f"simulated time: {s.simulation.duration:g} s per run",
        "environment: "
        + ("actual (Table 3)" if actual_environment else "as in the scenario")
        + f"; sensor noise std {env.sensor_noise}, actuation delay "
        f"{'on' if env.actuation_delay else 'off'}, torque limits: "
        + limits_text(scenario_torque_limits(s)),
        "overrides: " + (", ".join(f"{k}={v}" for k, v in overrides) or "none"),
    ]
    for item in items:
        given = describe_params(item.spec.params)
        block = Path(item.spec.name).name if item.spec.name.endswith(".py") else item.spec.name
        if given or block != item.label:
            lines.append(f"{item.label}: block {block}" + (f", params {given}" if given else ""))
    return lines


# ------------------------------------------------------------------------------ running


@dataclass
class Comparison:
    """A finished comparison: its runs and the files written."""

    out_dir: Path
    controllers: list[str]
    specs: list[RunSpec]
    rows: list[dict]
    results: dict[str, list[dict]]
    table_rows: list[dict] = field(default_factory=list)
    markdown: str = ""
    logs: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    tracking_start: float = 0.0
    test: str = "paired"


def load_logs(log_dir: Path, run_id: str) -> dict[str, np.ndarray] | None:
    """``<log_dir>/<run_id>/log.npz`` as a dict of arrays, or None if missing.

    Raises:
        run_log.DamagedLogError: the file is truncated or damaged (one line naming it).
    """
    path = Path(log_dir) / run_id / LOG_NAME
    if not path.is_file():
        return None
    return read_log(path)


def seed_logs(
    specs: Sequence[RunSpec], rows: Sequence[dict], log_dir: Path, seed: int
) -> tuple[dict[str, dict[str, np.ndarray]], float]:
    """controller -> logs of its ok run at `seed`, and that seed's tracking start [s]."""
    logs: dict[str, dict[str, np.ndarray]] = {}
    start = math.nan
    for spec, row in zip(specs, rows, strict=True):
        if spec.seed != seed or row.get("status") != STATUS_OK:
            continue
        try:
            lg = load_logs(log_dir, spec.run_id)
        except DamagedLogError as e:  # the table stands; the figures go without this run
            print(f"warning: {e}; its curves are left out of the figures", file=sys.stderr)
            continue
        if lg is not None:
            logs[str(row["controller"])] = lg
            if not math.isfinite(start):
                start = float(row.get("init_time") or 0.0)
    return logs, (0.0 if not math.isfinite(start) else start)


def write_outputs(
    comp: Comparison, title: str, settings: Sequence[str], prefix: str = ""
) -> Comparison:
    """The table and figures of `comp` into its folder (`report.comparison`)."""
    from formation_drake.report.comparison import failures, write_comparison

    files = write_comparison(
        comp.out_dir,
        comp.results,
        comp.controllers,
        comp.logs,
        comp.tracking_start,
        title,
        settings,
        failures(comp.rows),
        prefix=prefix,
        seed=min(s.seed for s in comp.specs),
        test=comp.test,
    )
    comp.table_rows, comp.markdown = files.rows, files.markdown
    if not prefix:
        from formation_drake.report import comparison as rc
        from formation_drake.report.page import write_comparison_page

        write_comparison_page(
            comp.out_dir,
            title,
            files.markdown,
            figures=list(rc.PAGE_FIGURES),
            captions=rc.FIGURE_CAPTIONS,
            links=["comparison.md", "comparison.csv", "comparison.json", "runs.csv"],
            verdict=rc.comparison_verdict(
                files.rows, comp.controllers, len(comp.rows), failures(comp.rows)
            ),
            outcome=rc.comparison_outcome(len(comp.rows), failures(comp.rows)),
            runs=rc.name_run_folders(
                comp.out_dir / "runs",
                # The rows name each run by its label (a spec may be a BlockSpec).
                [(r["run_id"], str(r["controller"]), r["seed"]) for r in comp.rows],
            ),
        )
    return comp


def collect(
    out_dir: Path,
    controllers: Sequence[str],
    specs: Sequence[RunSpec],
    rows: Sequence[dict],
    log_dir: Path,
) -> Comparison:
    """Group the batch rows of `specs` by controller and load the first seed's logs."""
    from formation_drake.report.comparison import results_by_controller

    first = min(s.seed for s in specs)
    logs, start = seed_logs(specs, rows, log_dir, first)
    return Comparison(
        out_dir=Path(out_dir),
        controllers=list(controllers),
        specs=list(specs),
        rows=list(rows),
        results=results_by_controller(rows, controllers),
        logs=logs,
        tracking_start=start,
    )


def check_tracking(comp: Comparison, duration: float | None) -> None:
    """UserError if no ok run reached the tracking phase (nothing to tabulate)."""
    ok = [r for r in comp.rows if r.get("status") == STATUS_OK]
    if not ok or any(run.get("mean") for runs in comp.results.values() for run in runs):
        return
    init = max(float(r.get("init_time") or 0.0) for r in ok)
    shown = f"{duration:g} s" if duration is not None else "the scenario's duration"
    raise UserError(
        f"--duration: {shown} ends before the tracking phase starts (initialization takes "
        f"{init:.3f} s); no metrics to compare"
    )


def tune_controllers(
    args: argparse.Namespace, setups: Sequence, seeds: Sequence[int], out: Path, cluster
) -> tuple[list[RunSpec], dict[str, dict], list[str]]:
    """Tune every controller with the same budget
    (`formation_drake.tuning.optuna_study.run_study`), each study in
    ``<out>/tune-<controller>/``; then the paired runs of the tuned controllers on
    `seeds`, the tuned parameters by controller and the settings lines that say what
    each controller got."""
    from formation_drake.tuning import optuna_study as tuner

    client = cluster.client if cluster is not None else None
    tuned: dict[str, dict] = {}
    lines = [
        f"tuning: every controller tuned with the same budget, {args.tune_budget} trials "
        f"on training seeds {tuner.seeds_text(setups[0].train_seeds)} "
        f"(objective {', '.join(o.text for o in setups[0].objectives)}; the compared "
        "seeds held out; docs/tuning.md)",
    ]
    for setup in setups:
        label = setup.label or setup.name
        where = out / f"tune-{label}"
        result = tuner.run_study(
            setup,
            where,
            f"sqlite:///{where / 'study.db'}",
            args.tune_budget,
            tuner.batch_evaluator(where, args.workers, client),
            progress=not args.no_progress,
            held_out=False,
        )
        values = result.best_values() if result.best is not None else setup.default_values()
        tuned[label] = {
            "trial": result.best.number if result.best is not None else None,
            "params": tuner.plain(values),
            "study": str(where),
        }
        got = tuner.params_text(setup, values)
        if result.best is None:
            got = f"no trial completed, defaults kept: {got}"
        lines.append(f"tuned {label} (trial {tuned[label]['trial']}): {got}")
    specs = [
        tuner.trial_run_spec(setup, tuned[setup.label or setup.name]["params"], seed)
        for seed in seeds
        for setup in setups
    ]
    return specs, tuned, lines


def comparison_out_dir(scenario: str) -> Path:
    """runs/compare-<scenario>-<UTC time>/"""
    return atomic_io.default_out_dir("compare", Path(scenario).stem)


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.compare`."""
    args = build_parser().parse_args(argv)
    items = study_items(args.controllers)
    controllers = [item.label for item in items]
    blocks = [item.spec for item in items]
    check_numbers(args.seeds, args.first_seed, args.duration, args.workers, args.scheduler)
    load_scenario(args.scenario)  # an unknown scenario or bad YAML fails here, named
    sets = parse_sets(args.set)
    overrides = comparison_overrides(args.scenario, sets, args.actual_environment)
    if args.plant:
        plant = resolve_option("--plant", "plant", args.plant).spec
        overrides = (("plant.name", plant),) + overrides
    overrides = safety_filter_overrides(args.safety_filter) + overrides
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    from formation_drake.builder import check_blocks

    for item in items:  # every bad value or block fails before any run starts
        own = item_overrides(item.spec, overrides)
        s = prepare_scenario(RunSpec(args.scenario, own, seeds[0], item.spec, args.duration))
        check_blocks(s)
    warning = randomization.check_seeds_differ(s, len(seeds), args.allow_identical_seeds)
    if warning:
        print(warning, file=sys.stderr)
    base = load_scenario(args.scenario)
    for seed in seeds:  # unsafe start poses of any seed, before a cluster starts
        spec = RunSpec(
            args.scenario, item_overrides(blocks[0], overrides), seed, blocks[0], args.duration
        )
        check_scenario(prepare_scenario(spec, base))
    files = file_texts("controller", [b.name for b in blocks])
    if args.plant:
        files += file_texts("plant", [args.plant])
    filters = [v for k, v in overrides if k == "safety_filter.name" and v != NO_SAFETY_FILTER]
    filters += [
        b.safety_filter.name
        for b in blocks
        if b.safety_filter is not None and b.safety_filter.name != NO_SAFETY_FILTER
    ]
    files += file_texts("safety_filter", filters)
    specs = comparison_specs(args.scenario, blocks, seeds, args.duration, overrides, files)
    setups = None
    if args.tune_budget is not None:
        from formation_drake.cli.tune import setups_for_compare
        from formation_drake.registry import spec_text

        setups = setups_for_compare(
            args, [spec_text(item.spec) for item in items], seeds, controllers
        )
    elif args.space is not None:
        raise UserError("--space: searches the studies of --tune-budget; give --tune-budget T")
    out = check_out_dir(args.out if args.out else comparison_out_dir(args.scenario))
    table_path, log_dir = out / "runs.csv", out / "runs"
    table, todo = open_table(table_path, specs)
    where = where_runs(args.workers, args.scheduler, "on a local Dask cluster")
    print(
        f"compare {args.scenario}: {len(controllers)} controllers x {len(seeds)} seeds = "
        f"{len(specs)} runs; {len(specs) - todo} already done in {out}/, {todo} to run "
        f"{where}",
        file=sys.stderr,
    )
    settings = settings_lines(
        args.scenario, controllers, seeds, args.duration, overrides, args.actual_environment, items
    )
    cluster = None
    tuned: dict[str, dict] = {}
    if setups is not None:
        from formation_drake.batch import _Cluster as Cluster

        cluster = None if args.workers == 0 else Cluster(args.scheduler, args.workers, None)
        try:
            specs, tuned, lines = tune_controllers(args, setups, seeds, out, cluster)
        except BaseException:
            if cluster is not None:
                cluster.close()
            raise
        settings += lines
    write_json(
        out / "compare.json",
        {
            "scenario": args.scenario,
            "controllers": controllers,
            "seeds": seeds,
            "duration": args.duration,
            "actual_environment": args.actual_environment,
            "test": args.test,
            "overrides": [list(o) for o in overrides],
            "tuned": tuned,
            "runs": [
                {"run_id": s.run_id, "controller": label, "seed": s.seed}
                for s, label in zip(specs, len(seeds) * controllers, strict=True)
            ],
        },
    )
    try:
        rows = run_many(
            specs,
            table_path,
            scheduler=None if cluster else args.scheduler,
            workers=None if cluster else args.workers,
            progress=not args.no_progress,
            log_dir=str(log_dir),
            client=cluster.client if cluster else None,
        )
    finally:
        if cluster is not None:
            cluster.close()
    comp = collect(out, controllers, specs, rows, log_dir)
    comp.test = args.test
    check_tracking(comp, args.duration)
    plant = Path(str(getattr(s.plant, "name", "") or "wheeled")).stem
    title = f"{Path(args.scenario).stem}: {' vs '.join(controllers)} on the {plant} plant"
    if args.actual_environment:
        title += " (actual environment)"
    write_outputs(comp, title, settings)
    print(comp.markdown)
    # docs/failures.md "What counts as a failed run": crashed, diverged or failed its verdict.
    failed = len(failed_rows(rows))
    print(f"{failure_summary(rows)}; results written to {out}/", file=sys.stderr)
    if failed:
        print(
            failed_runs_line(failed, len(rows), f"{out / 'comparison.md'}", args.allow_failures),
            file=sys.stderr,
        )
    return EXIT_RUN_FAILED if failed and not args.allow_failures else 0


if __name__ == "__main__":
    sys.exit(main())
