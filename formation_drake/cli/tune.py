"""`python -m formation_drake.tune SCENARIO --controller BLOCK`: tune a block's parameters.

An Optuna study (docs/tuning.md) searches the parameters the block's config declares a
range for (or that ``--space FILE.yaml`` gives one) for the best value of one or more
objectives over the training seeds: one objective with TPE, two or more with NSGA-II (a
Pareto front). Each trial runs its training seeds as one batch (`formation_drake.batch`:
a Dask LocalCluster by default, ``--scheduler`` for a running one, ``--workers 0`` in
this process) into ``<out>/runs.csv``. A trial whose run fails or diverges is failed, one
with a safety violation or a constraint that does not hold is pruned; both stay in the
study. The study lives in an Optuna RDB storage (``<out>/study.db`` by default), so the
same command resumes it and Ctrl-C keeps every finished trial. The selected parameters
are then run on the held-out test seeds, which selection never saw, beside the block's
defaults on the same seeds: that is the number reported.

Writes into ``--out``: study.db, runs.csv, best.yaml (a block spec), trials.csv,
tune.json, history.png, importances.png, slices.png, pareto.png (two or more
objectives) and index.html.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from formation_drake.batch import prepare_scenario
from formation_drake.errors import (
    EXIT_RUN_FAILED,
    ArgumentParser,
    UserError,
    cli_entry,
    exit_process,
    failed_runs_line,
    help_epilog,
)
from formation_drake.registry import add_safety_filter_argument
from formation_drake.tuning.optuna_study import (
    HeldOut,
    TuneSetup,
    batch_evaluator,
    number_text,
    run_command,
    run_study,
    seeds_text,
    study_out_dir,
    trial_run_spec,
    tuned_block,
    value_text,
)
from formation_drake.tuning.search_space import (
    parse_constraint,
    parse_objective,
    read_space_file,
    scenario_disturbance_bounds,
    search_space,
    stability_conditions,
)

# Exit status of a study in which no trial completed (every run failed or was unsafe).
EXIT_NO_TRIAL = EXIT_RUN_FAILED
DEFAULT_OBJECTIVE = "mean.ave_c"
# Training seeds start here unless --first-seed: far from compare's 0.., so that the
# held-out seeds can be the seeds every other study reports.
DEFAULT_FIRST_TRAINING_SEED = 1000

EPILOG = """\
seeds: training seeds S..S+K-1 (--seeds K, --first-seed S, default 1000) run every
trial; the held-out test seeds T..T+K2-1 (--test-seeds K2, --first-test-seed T, default
0) run only the selected parameters (and the defaults) and must not overlap them. Seed k
is realisation k of the scenario's randomization section, as in compare and run --seed.

objectives: a metric of metrics.json (mean.ave_c; bare ave_c is mean.ave_c; display
names such as torque_total_variation = mean.tv_torque), or a weighted sum
('ave_c + 1e-4*tv_torque'); 'max:' maximises. Averaged over the training seeds.
constraints: 'EXPR OP NUMBER' (<=, >=, <, >, ==) on every training seed, e.g.
'tv_torque<=3000' or 'formation.min_distance>=0.5'.

examples:
  python -m formation_drake.tune triangle_curve --controller fsmc --trials 20 \\
      --seeds 3 --test-seeds 3 --duration 12
  python -m formation_drake.tune triangle_curve --controller examples/kanayama.py \\
      --objective ave_c --objective tv_torque --trials 40
  python -m formation_drake.tune triangle_line --controller smc --space my_space.yaml \\
      --constraint 'tv_torque<=3000' --actual-environment

Rerunning the same command (or with the same --out or --storage) resumes the study up to
--trials trials. The best parameters: <out>/best.yaml, usable as --controller best.yaml.
"""


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `tune` (docs/tuning.md)."""
    p = ArgumentParser(
        prog="python -m formation_drake.tune",
        description="Tune a block's parameters with Optuna: each trial runs the training "
        "seeds on Dask; the selected parameters are reported on held-out seeds.",
        epilog=help_epilog(EPILOG),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", help="shipped scenario name (e.g. triangle_curve) or YAML path")
    p.add_argument(
        "--controller",
        required=True,
        metavar="SPEC",
        help="controller block to tune: fsmc | smc | smc_sat | fagntsmc, an entry point "
        "name, package.module:factory, path/to/file.py[:factory], or a block spec",
    )
    p.add_argument("--plant", metavar="BLOCK", help="plant block of every run")
    add_safety_filter_argument(p)
    p.add_argument("--trials", type=int, default=20, metavar="T", help="trials (default 20)")
    p.add_argument("--seeds", type=int, default=3, metavar="K", help="training seeds (default 3)")
    p.add_argument(
        "--first-seed",
        type=int,
        default=DEFAULT_FIRST_TRAINING_SEED,
        metavar="S",
        help=f"first training seed (default {DEFAULT_FIRST_TRAINING_SEED})",
    )
    p.add_argument(
        "--test-seeds", type=int, default=3, metavar="K2", help="held-out seeds (default 3)"
    )
    p.add_argument(
        "--first-test-seed", type=int, default=0, metavar="T", help="first held-out seed (0)"
    )
    p.add_argument(
        "--objective",
        action="append",
        default=[],
        metavar="METRIC",
        help=f"objective (repeatable; two or more: a Pareto front); default {DEFAULT_OBJECTIVE}",
    )
    p.add_argument(
        "--constraint",
        action="append",
        default=[],
        metavar="EXPR",
        help="a constraint on every training seed, e.g. 'tv_torque<=3000' (repeatable)",
    )
    p.add_argument("--space", type=Path, metavar="FILE", help="YAML ranges over the declared")
    p.add_argument(
        "--storage",
        metavar="URL",
        help="Optuna RDB storage (SQLAlchemy URL; default sqlite:///<out>/study.db)",
    )
    p.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://host:8786)"
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of the local cluster (default: one per core); 0 = serial",
    )
    p.add_argument("--out", type=Path, help="output folder (default runs/tune-<...>)")
    p.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field of every run (repeatable)",
    )
    p.add_argument(
        "--actual-environment",
        action="store_true",
        help="noise, delay and torque limit of the paper's Table 3 (as compare's)",
    )
    p.add_argument(
        "--allow-unsafe",
        action="store_true",
        help="a run with a safety violation does not prune its trial (docs/safety.md)",
    )
    p.add_argument(
        "--sampler-seed", type=int, default=0, metavar="S", help="seed of the sampler (0)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--allow-failures",
        action="store_true",
        help="exit 0 even when a held-out run failed or no trial completed (by default "
        "exit status 3, after every file is written; docs/failures.md)",
    )
    return p


# --------------------------------------------------------------------------- the setup


def _seed_range(first: int, count: int) -> list[int]:
    return list(range(first, first + count))


def check_seeds(args: argparse.Namespace) -> tuple[list[int], list[int]]:
    """The training and test seeds; UserError naming a bad or overlapping option."""
    if args.trials < 1:
        raise UserError(f"--trials: the budget must be at least 1 trial, got {args.trials}")
    if args.seeds < 1:
        raise UserError(f"--seeds: must be at least 1, got {args.seeds}")
    if args.test_seeds < 1:
        raise UserError(f"--test-seeds: must be at least 1, got {args.test_seeds}")
    if args.first_seed < 0:
        raise UserError(f"--first-seed: must be >= 0, got {args.first_seed}")
    if args.first_test_seed < 0:
        raise UserError(f"--first-test-seed: must be >= 0, got {args.first_test_seed}")
    train = _seed_range(args.first_seed, args.seeds)
    test = _seed_range(args.first_test_seed, args.test_seeds)
    common = sorted(set(train) & set(test))
    if common:
        raise UserError(
            f"--test-seeds: the held-out seeds {seeds_text(test)} overlap the training seeds "
            f"{seeds_text(train)} (seed {common[0]}); move them with --first-test-seed"
        )
    return train, test


def initialization_time(s) -> float:
    """When a scenario's initialization phase ends and tracking starts [s]: the target
    allocation of its start poses, as the run computes it (`TargetAllocator`) but
    without building the diagram.

    Args:
        s: a validated `Scenario` (seed, overrides and duration applied).
    """
    import numpy as np

    from formation_drake.builder import initial_state, scenario_slots
    from formation_drake.systems.target_allocator import TargetAllocator

    slots, targets = scenario_slots(s)
    f = s.formation
    n = f.num_robots if f.shape != "explicit" else len(f.slots)
    x0 = initial_state(s, targets, n, np.random.default_rng(s.simulation.seed))
    allocator = TargetAllocator(
        n, targets, s.allocation, s.robot.footprint_radius, s.world.obstacles
    )
    return float(allocator.compute(x0).init_time)


def check_duration(scenarios: Sequence[tuple[int, object]], given: float | None) -> None:
    """UserError naming --duration if a run would end before its tracking phase starts
    (no metric to score a trial by), before any trial runs.

    Args:
        scenarios: (seed, validated scenario) of every training and held-out run.
        given: the --duration (None: the scenario's simulation.duration).
    """
    for seed, s in scenarios:
        init = initialization_time(s)
        duration = float(s.simulation.duration)
        if duration <= init:
            option = "--duration" if given is not None else "simulation.duration"
            raise UserError(
                f"{option}: {duration:g} s ends before the tracking phase starts "
                f"(initialization takes {init:.3f} s on seed {seed}); no metric to score "
                "a trial by"
            )


def prepare(
    args: argparse.Namespace,
    command: str = "",
    space: tuple[str, dict] | None = None,
    option: str = "--controller",
    space_advice: str = "give ranges with --space FILE.yaml",
) -> TuneSetup:
    """Validate every option and build the `TuneSetup`; writes nothing.

    Args:
        args: the parsed tune options.
        command: the command line, for the outputs.
        space: (where, mapping) of a space given otherwise than by ``args.space``
            (``compare --space``: the item's part of the file).
        option, space_advice: the option that names the block and how to give it a space
            file, for the error of a block with nothing to search.

    Raises:
        UserError: one line naming the bad option or field.
    """
    from formation_drake.batch.overrides import comparison_overrides, item_overrides, parse_sets
    from formation_drake.batch.run_spec import RunSpec
    from formation_drake.blocks import BlockSpec
    from formation_drake.builder import check_blocks
    from formation_drake.cli.preflight import check_scenario
    from formation_drake.configs import to_raw
    from formation_drake.registry import block_config as build_config
    from formation_drake.registry import file_texts, resolve_option, safety_filter_overrides
    from formation_drake.scenario import load_scenario

    train, test = check_seeds(args)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration: must be a positive number of seconds, got {args.duration}")
    if args.workers is not None and args.workers < 0:
        raise UserError(f"--workers: must be >= 0 (0 = serial), got {args.workers}")
    if args.workers == 0 and args.scheduler:
        raise UserError("--workers: 0 runs serially in this process; it excludes --scheduler")
    objectives = [parse_objective(o) for o in (args.objective or [DEFAULT_OBJECTIVE])]
    if len({o.expression.text for o in objectives}) != len(objectives):
        raise UserError("--objective: the same objective is given twice")
    constraints = [parse_constraint(c) for c in args.constraint]
    load_scenario(args.scenario)  # an unknown scenario or bad YAML fails here, named
    tuned = tuned_block("--controller", args.controller, args.scenario)
    if space is not None:
        where, mapping = space
    else:
        mapping = read_space_file(args.space) if args.space is not None else None
        where = f"--space {args.space}" if args.space is not None else "--space"
    overrides = comparison_overrides(args.scenario, parse_sets(args.set), args.actual_environment)
    overrides = item_overrides(tuned.spec, overrides)
    files = file_texts("controller", [tuned.spec])
    if args.plant:
        plant = resolve_option("--plant", "plant", args.plant).spec
        overrides = (("plant.name", plant), *overrides)
        files += file_texts("plant", [args.plant])
    filters = safety_filter_overrides(args.safety_filter)
    overrides = (*filters, *overrides)
    files += file_texts(
        "safety_filter", [v for k, v in filters if k == "safety_filter.name" and v != "none"]
    )
    # The disturbance bounds of the scenario as every run has it (robot, disturbance
    # scale and overrides): the stability conditions of the search ranges.
    probe = RunSpec(
        args.scenario,
        tuple(overrides),
        args.first_seed,
        BlockSpec(tuned.spec, dict(tuned.given), tuned.label),
        args.duration,
        files,
    )
    try:
        probed = prepare_scenario(probe)
        # The block's params as every run has them (--set and --actual-environment too).
        entry = resolve_option("--controller", "controller", tuned.spec)
        as_run = to_raw(build_config(entry, probed.controller.params, "controller.params"))
    except UserError as e:
        raise UserError(f"--controller: {e}") from None
    bounds = scenario_disturbance_bounds(probed)
    parameters = search_space(
        tuned.config, mapping, tuned.instance, where, tuned.name, bounds, option, space_advice
    )
    parameters = [p for p in parameters if not _fixed(p.path, overrides)]
    if not parameters:
        raise UserError(
            "--set: every searched parameter is fixed by an override; nothing to search"
        )
    setup = TuneSetup(
        scenario=args.scenario,
        block=tuned.spec,
        name=tuned.name,
        defaults=to_raw(tuned.instance),
        parameters=parameters,
        objectives=objectives,
        constraints=constraints,
        train_seeds=train,
        test_seeds=test,
        duration=args.duration,
        overrides=tuple(overrides),
        block_files=files,
        command=command,
        given_params=tuned.given,
        label=tuned.label,
        allow_unsafe=args.allow_unsafe,
        conditions=stability_conditions(tuned.config, tuned.instance, bounds),
        run_params=as_run,
    )
    # The block is built once at its defaults, so that a bad block fails here, not in
    # every trial. A sampled combination the block refuses (q_min above q_max, say)
    # fails only its trial, with the block's message as the reason.
    try:
        check_blocks(prepare_scenario(trial_run_spec(setup, setup.default_values(), train[0])))
    except UserError as e:
        raise UserError(f"--controller: {e}") from None
    runs = []
    for seed in train + test:  # unsafe start poses of any seed, before a cluster starts
        s = prepare_scenario(trial_run_spec(setup, setup.default_values(), seed))
        check_scenario(s)
        runs.append((seed, s))
    check_duration(runs, args.duration)
    return setup


def _fixed(path: str, overrides: Sequence[tuple[str, str]]) -> bool:
    """Whether an override (--set, --actual-environment) sets the parameter at `path`
    (``loop_gains[1]`` is set by ``controller.params.loop_gains``): it is not searched,
    since the override would replace every sampled value."""
    field = "controller.params." + path.split("[")[0]
    return any(key == field or field.startswith(key + ".") for key, _ in overrides)


def _where(args: argparse.Namespace) -> str:
    if args.workers == 0:
        return "in this process"
    return f"on {args.scheduler}" if args.scheduler else "on a local Dask cluster"


# compare --tune-* options -> the tune options they stand for, for error messages.
COMPARE_OPTIONS = {
    "--controller": "--controllers",
    "--trials": "--tune-budget",
    "--seeds": "--tune-seeds",
    "--first-seed": "--tune-first-seed",
    "--objective": "--tune-objective",
    "--test-seeds": "--seeds",
    "--first-test-seed": "--first-seed",
}


def compare_spaces(path: Path | None, labels: Sequence[str]) -> dict[str, tuple[str, dict | None]]:
    """``compare --space FILE``: each item's space by its label (where, mapping or None).

    The file maps a label of --controllers to that item's space, written as tune's
    --space file (docs/tuning.md, "Equal effort in compare"); an item it does not name
    is searched over its declared ranges.

    Raises:
        UserError: naming --space: an unreadable file, a key that is no label, or a
            label whose entry is not a mapping.
    """
    import difflib

    if path is None:
        return {label: ("--space", None) for label in labels}
    where = f"--space {path}"
    data = read_space_file(path)
    for key, value in data.items():
        if str(key) not in labels:
            close = difflib.get_close_matches(str(key), list(labels), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UserError(
                f"{where}: {key}: not a label of --controllers{hint} (labels: "
                f"{', '.join(labels)}); the file maps each label to its space"
            )
        if value is not None and not isinstance(value, dict):
            raise UserError(
                f"{where}: {key}: expected a mapping of parameter -> range, got {value!r}"
            )
    return {label: (f"{where}: {label}", data.get(label)) for label in labels}


def setups_for_compare(
    args: argparse.Namespace,
    controllers: Sequence[str],
    seeds: Sequence[int],
    labels: Sequence[str] | None = None,
) -> list[TuneSetup]:
    """One `TuneSetup` per controller of ``compare --tune-budget``: the same budget,
    training seeds, objective and runs, the comparison's seeds held out; each item's
    space from ``args.space`` by its label (`compare_spaces`).

    Args:
        args: compare's parsed options.
        controllers: the items as block specs (`registry.spec_text`).
        seeds: the compared seeds (held out).
        labels: the items' labels (default: each spec's label or block name).

    Raises:
        UserError: naming the compare option (``--tune-budget: ...``).
    """
    train = range(args.tune_first_seed, args.tune_first_seed + max(args.tune_seeds, 0))
    if set(train) & set(seeds):
        raise UserError(
            f"--tune-first-seed: the training seeds {seeds_text(list(train))} overlap the "
            f"compared seeds {seeds_text(list(seeds))}; move one with --tune-first-seed or "
            "--first-seed"
        )
    argv_common = [
        "--trials",
        str(args.tune_budget),
        "--seeds",
        str(args.tune_seeds),
        "--first-seed",
        str(args.tune_first_seed),
        "--test-seeds",
        str(len(seeds)),
        "--first-test-seed",
        str(seeds[0]),
    ]
    for o in args.tune_objective or []:
        argv_common += ["--objective", o]
    if args.duration is not None:
        argv_common += ["--duration", repr(args.duration)]
    for item in args.set:
        argv_common += ["--set", item]
    if args.actual_environment:
        argv_common.append("--actual-environment")
    if args.plant:
        argv_common += ["--plant", args.plant]
    if args.safety_filter:
        argv_common += ["--safety-filter", args.safety_filter]
    if labels is None:
        from formation_drake.registry import parse_block_spec

        labels = []
        for c in controllers:
            spec = parse_block_spec(c, "--controllers")
            labels.append(spec.label or tuned_block("--controllers", c, args.scenario).name)
    spaces = compare_spaces(getattr(args, "space", None), labels)
    setups = []
    for c, label in zip(controllers, labels, strict=True):
        argv = [args.scenario, "--controller", c, *argv_common]
        advice = f"give ranges with --space FILE.yaml under its label {label!r}"
        try:
            setups.append(
                prepare(
                    build_parser().parse_args(argv),
                    "",
                    space=spaces[label] if spaces[label][1] is not None else None,
                    option="--controllers",
                    space_advice=advice,
                )
            )
        except UserError as e:
            text = str(e)
            option, sep, rest = text.partition(":")
            if sep and option in COMPARE_OPTIONS:
                text = f"{COMPARE_OPTIONS[option]}:{rest}"
            raise UserError(text) from None
    return setups


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.tune`."""
    from formation_drake.batch import _Cluster as Cluster
    from formation_drake.cli.preflight import check_out_dir

    args = build_parser().parse_args(argv)
    command = "python -m formation_drake.tune " + " ".join(sys.argv[1:] if argv is None else argv)
    setup = prepare(args, command)
    out = check_out_dir(args.out) if args.out else study_out_dir(setup)
    url = args.storage or f"sqlite:///{out / 'study.db'}"
    cluster = None if args.workers == 0 else Cluster(args.scheduler, args.workers, None)
    try:
        evaluate = batch_evaluator(out, args.workers, cluster.client if cluster else None)
        result = run_study(
            setup,
            out,
            url,
            args.trials,
            evaluate,
            args.sampler_seed,
            progress=not args.no_progress,
            where=_where(args),
        )
    finally:
        if cluster is not None:
            cluster.close()
    if result.best is None:
        counts = ", ".join(f"{v} {k.lower()}" for k, v in result.info["trials"].items())
        kind = "warning" if args.allow_failures else "error"
        print(
            f"{kind}: no trial completed ({counts}); reasons in {out / 'trials.csv'}",
            file=sys.stderr,
        )
        return 0 if args.allow_failures else EXIT_NO_TRIAL
    print(held_out_text(setup, result.best, result.held))
    print(f"best parameters: {out / 'best.yaml'}; page: {out / 'index.html'}", file=sys.stderr)
    seed = setup.test_seeds[0]
    print(f"held-out seed {seed} again: {run_command(setup, seed, str(out / 'best.yaml'))}")
    return held_out_status(result.held, out, args.allow_failures)


def held_out_status(held, out: Path, allow_failures: bool) -> int:
    """Exit status of a finished study: 3 if a held-out run (of the selected parameters
    or of the defaults) crashed, diverged or failed its verdict (docs/failures.md "What
    counts as a failed run"), unless `allow_failures`; the runs are listed first.

    Args:
        held: the held-out runs (`tuner.HeldOut`: tuned_rows, default_rows).
        out: the study's folder (its runs.csv holds them).
        allow_failures: --allow-failures was given (exit 0, a warning).
    """
    from formation_drake.evaluation.verdict import failure_lines, failure_summary

    rows = list({r["run_id"]: r for r in [*held.tuned_rows, *held.default_rows]}.values())
    lines = failure_lines(rows)
    if not lines:
        return 0
    print(f"held-out runs: {failure_summary(rows)}", file=sys.stderr)
    for line in lines:
        print(f"  {line}", file=sys.stderr)
    print(
        failed_runs_line(len(lines), len(rows), str(out / "runs.csv"), allow_failures),
        file=sys.stderr,
    )
    return 0 if allow_failures else EXIT_RUN_FAILED


def held_out_text(setup: TuneSetup, best, held: HeldOut) -> str:
    """The reported numbers: the selected trial on the training and the held-out seeds."""
    values = {p.path: best.params[p.path] for p in setup.parameters}
    lines = [
        f"selected trial {best.number}: "
        + ", ".join(f"{k} = {value_text(v)}" for k, v in values.items()),
    ]
    for k, o in enumerate(setup.objectives):
        lines.append(
            f"{o.text}: training seeds {seeds_text(setup.train_seeds)} "
            f"{number_text(best.values[k])}; "
            f"held-out seeds {seeds_text(held.seeds)} {number_text(held.mean('tuned', k))} "
            f"(defaults {number_text(held.mean('default', k))})"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    exit_process(main())
