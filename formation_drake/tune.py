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
import contextlib
import dataclasses
import hashlib
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from formation_drake.atomic_io import write_json, write_text
from formation_drake.batch import STATUS_OK, RunSpec, prepare_scenario, run_many
from formation_drake.errors import ArgumentParser, UserError, cli_entry, exit_process
from formation_drake.tuning import (
    COMPLETE,
    FAIL,
    PRUNED,
    Constraint,
    Objective,
    Parameter,
    TrialScore,
    flat_values,
    knee_point,
    params_tree,
    parse_constraint,
    parse_objective,
    read_space_file,
    score_trial,
    search_space,
)

# Exit status of a study in which no trial completed (every run failed or was unsafe).
EXIT_NO_TRIAL = 3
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
        epilog=EPILOG,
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
        "--sampler-seed", type=int, default=0, metavar="S", help="seed of the sampler (0)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


# --------------------------------------------------------------------------- the setup


@dataclass
class TuneSetup:
    """Everything a study needs, validated before any file is written.

    Args:
        scenario: the scenario name or path.
        block: the block as every process resolves it (`registry.shippable`).
        name: the block's display name.
        defaults: the block's parameters as a nested mapping (its config's defaults,
            updated by the params the --controller spec gives).
        parameters: the searched parameters.
        objectives, constraints: what a trial is scored by.
        train_seeds, test_seeds: disjoint seed lists.
        duration: simulated seconds (None: the scenario's).
        overrides: scenario overrides of every run (environment, --set, plant).
        block_files: block files shipped with every run (`registry.file_texts`).
        command: the command line, for the outputs.
    """

    scenario: str
    block: str
    name: str
    defaults: dict
    parameters: list[Parameter]
    objectives: list[Objective]
    constraints: list[Constraint]
    train_seeds: list[int]
    test_seeds: list[int]
    duration: float | None
    overrides: tuple[tuple[str, str], ...]
    block_files: tuple[tuple[str, str], ...] = ()
    command: str = ""
    given_params: dict = field(default_factory=dict)

    def settings(self) -> dict:
        """What makes two studies the same study (checked when one is resumed)."""
        return {
            "scenario": self.scenario,
            "controller": self.name,
            "block": self.block,
            "params": self.given_params,
            "space": [
                [p.path, dataclasses.asdict(p.range) | {"choices": list(p.range.choices)}]
                for p in self.parameters
            ],
            "objectives": [o.text for o in self.objectives],
            "constraints": [c.text for c in self.constraints],
            "train_seeds": self.train_seeds,
            "duration": self.duration,
            "overrides": [list(o) for o in self.overrides],
        }

    def fingerprint(self) -> str:
        """A short hash of `settings`: names the default folder and the study."""
        text = json.dumps(self.settings(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    def study_name(self) -> str:
        """``tune-<scenario>-<block>-<fingerprint>``."""
        return f"tune-{Path(self.scenario).stem}-{self.name}-{self.fingerprint()}"

    def default_values(self) -> dict[str, object]:
        """The searched parameters at the block's defaults (path -> value)."""
        flat = flat_values(self.defaults)
        return {p.path: flat.get(p.path, p.default) for p in self.parameters}


def block_config(option: str, controller: str) -> tuple[str, str, type, dict, dict]:
    """The block of `controller`: (shippable spec, name, config type, defaults, given params).

    The one place that knows how a block declares its config (docs/extending.md).
    """
    from formation_drake.registry import resolve_option

    entry = resolve_option(option, "controller", controller)
    params = dict(entry.info.params) if entry.info is not None else {}
    fields = [(k, float, dataclasses.field(default=float(v))) for k, v in params.items()]
    config = dataclasses.make_dataclass(f"{entry.name}_params", fields)
    return entry.spec, entry.name, config, dataclasses.asdict(config()), {}


def run_spec(setup: TuneSetup, values: dict[str, object], seed: int) -> RunSpec:
    """The run of one seed with the searched parameters at `values` (path -> value)."""
    extra = tuple(
        (f"controller.params.{path}", _yaml_value(value))
        for path, value in _dotted(params_tree(values, setup.defaults))
    )
    return RunSpec(
        setup.scenario,
        setup.overrides + extra,
        seed,
        setup.block,
        setup.duration,
        setup.block_files,
    )


def _dotted(tree: dict, prefix: str = "") -> list[tuple[str, object]]:
    """A nested params mapping as (dotted path, value) pairs; lists stay whole."""
    out: list[tuple[str, object]] = []
    for key, value in tree.items():
        if isinstance(value, dict):
            out += _dotted(value, f"{prefix}{key}.")
        else:
            out.append((f"{prefix}{key}", value))
    return out


def _yaml_value(value: object) -> str:
    """A value as one line of YAML (what a scenario override parses back exactly)."""
    text = yaml.safe_dump(_plain(value), default_flow_style=True, width=10**6).strip()
    return text.removesuffix("...").strip()  # a scalar's document end marker


def block_spec_text(setup: TuneSetup, values: dict[str, object], label: str = "") -> str:
    """The block spec of `values` as one YAML flow mapping ``{name, params, label}``."""
    tree = params_tree(values, setup.defaults)
    spec: dict = {"name": setup.block, "params": _plain(tree)}
    if label:
        spec["label"] = label
    return yaml.safe_dump(spec, default_flow_style=True, sort_keys=False, width=10**6).strip()


def _plain(value: object) -> object:
    """Numbers as plain floats/ints (no numpy scalars) for YAML and JSON."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "item"):
        return value.item()
    return value


def _seed_range(first: int, count: int) -> list[int]:
    return list(range(first, first + count))


def _seeds_text(seeds: Sequence[int]) -> str:
    return f"{seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])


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
            f"--test-seeds: the held-out seeds {_seeds_text(test)} overlap the training seeds "
            f"{_seeds_text(train)} (seed {common[0]}); move them with --first-test-seed"
        )
    return train, test


def prepare(args: argparse.Namespace, command: str = "") -> TuneSetup:
    """Validate every option and build the `TuneSetup`; writes nothing.

    Raises:
        UserError: one line naming the bad option or field.
    """
    from formation_drake.builder import check_blocks
    from formation_drake.compare import comparison_overrides, parse_sets
    from formation_drake.preflight import check_scenario
    from formation_drake.registry import file_texts, resolve_option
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
    block, name, config, defaults, given = block_config("--controller", args.controller)
    space = read_space_file(args.space) if args.space is not None else None
    where = f"--space {args.space}" if args.space is not None else "--space"
    parameters = search_space(config, space, _instance(config, defaults), where, name)
    overrides = comparison_overrides(args.scenario, parse_sets(args.set), args.actual_environment)
    files = file_texts("controller", [args.controller])
    if args.plant:
        plant = resolve_option("--plant", "plant", args.plant).spec
        overrides = (("plant.name", plant), *overrides)
        files += file_texts("plant", [args.plant])
    setup = TuneSetup(
        scenario=args.scenario,
        block=block,
        name=name,
        defaults=defaults,
        parameters=parameters,
        objectives=objectives,
        constraints=constraints,
        train_seeds=train,
        test_seeds=test,
        duration=args.duration,
        overrides=tuple(overrides),
        block_files=files,
        command=command,
        given_params=given,
    )
    # The block is built once at its defaults and at each range's ends, so that a bad
    # value or block fails here, not in every trial.
    for values in _corner_values(setup):
        s = prepare_scenario(run_spec(setup, values, train[0]))
        try:
            check_blocks(s)
        except UserError as e:
            raise UserError(f"{where}: {e}") from None
    for seed in train + test:  # unsafe start poses of any seed, before a cluster starts
        check_scenario(prepare_scenario(run_spec(setup, setup.default_values(), seed)))
    return setup


def _instance(config: type, defaults: dict) -> object:
    """An instance of `config` holding `defaults` (for the list lengths)."""
    try:
        return config(**defaults)
    except TypeError:
        return None


def _corner_values(setup: TuneSetup) -> list[dict[str, object]]:
    """The defaults, then every parameter at its low and its high end (others default)."""
    base = setup.default_values()
    low, high = dict(base), dict(base)
    for p in setup.parameters:
        r = p.range
        low[p.path] = r.choices[0] if r.choices else (int(r.low) if r.integer else r.low)
        high[p.path] = r.choices[-1] if r.choices else (int(r.high) if r.integer else r.high)
    return [base, low, high]


# ------------------------------------------------------------------------- the study


def default_out_dir(setup: TuneSetup) -> Path:
    """runs/tune-<scenario>-<block>-<fingerprint>/: the same command finds its study again."""
    return Path("runs") / setup.study_name()


def _sqlite_file(url: str) -> Path | None:
    prefix = "sqlite:///"
    return Path(url[len(prefix) :]) if url.startswith(prefix) else None


def open_study(setup: TuneSetup, url: str, sampler_seed: int, trials: int):
    """Create or load the study in `url`; UserError naming --storage if it cannot.

    A SQLite file this call created is removed again if the study cannot be made in it,
    so a bad storage leaves no half-made file. A study made with other settings is
    refused rather than mixed.
    """
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sqlite = _sqlite_file(url)
    existed = sqlite is not None and sqlite.exists()
    try:
        if sqlite is not None and not existed:
            sqlite.parent.mkdir(parents=True, exist_ok=True)
        storage = optuna.storages.RDBStorage(url, engine_kwargs=_engine_kwargs(url))
        names = {s.study_name for s in optuna.get_all_study_summaries(storage)}
        resumed = setup.study_name() in names
        study = optuna.create_study(
            storage=storage,
            study_name=setup.study_name(),
            directions=[o.direction for o in setup.objectives],
            sampler=make_sampler(setup, sampler_seed, trials, 0),
            load_if_exists=True,
        )
    except Exception as e:  # SQLAlchemy and driver errors have no common base we can name
        if sqlite is not None and not existed:
            with contextlib.suppress(OSError):
                sqlite.unlink()
        first = " ".join(str(e).split())[:300]
        raise UserError(f"--storage: cannot open {url!r}: {type(e).__name__}: {first}") from None
    if resumed:
        stored = study.user_attrs.get("settings")
        if stored is not None and stored != json.loads(json.dumps(setup.settings())):
            raise UserError(
                f"--storage: study {setup.study_name()!r} in {url} was made with other settings"
            )
    else:
        study.set_user_attr("settings", json.loads(json.dumps(setup.settings())))
        defaults = setup.default_values()
        if all(p.contains(defaults[p.path]) for p in setup.parameters):
            study.enqueue_trial(defaults, user_attrs={"default": True})
    # A new sampler seed per session: a resumed study does not redraw the same points.
    study.sampler = make_sampler(setup, sampler_seed, trials, len(study.trials))
    return study, resumed


def _engine_kwargs(url: str) -> dict:
    # SQLite: wait for a lock instead of failing when two processes write at once.
    return {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {}


def make_sampler(setup: TuneSetup, seed: int, trials: int, offset: int):
    """TPE for one objective, NSGA-II (population about a quarter of the budget) for more."""
    import optuna

    if len(setup.objectives) == 1:
        startup = max(2, min(10, trials // 3))
        return optuna.samplers.TPESampler(seed=seed + offset, n_startup_trials=startup)
    population = max(4, min(50, trials // 4))
    return optuna.samplers.NSGAIISampler(seed=seed + offset, population_size=population)


def counted(trial) -> bool:
    """Whether a trial counts against the budget (finished, not interrupted)."""
    import optuna

    state = trial.state
    if state == optuna.trial.TrialState.FAIL and trial.user_attrs.get("interrupted"):
        return False
    return state in (
        optuna.trial.TrialState.COMPLETE,
        optuna.trial.TrialState.PRUNED,
        optuna.trial.TrialState.FAIL,
    )


def recover_interrupted(study) -> int:
    """Fail trials left running by a killed session and queue their params again.

    Returns how many trials were queued again. Their finished runs are in runs.csv, so
    the repeated trial runs only what is missing.
    """
    import optuna

    requeued = set(study.user_attrs.get("requeued", []))
    again = 0
    for t in study.get_trials(deepcopy=False):
        if t.state == optuna.trial.TrialState.RUNNING:
            study._storage.set_trial_user_attr(t._trial_id, "interrupted", True)
            study.tell(t.number, state=optuna.trial.TrialState.FAIL)
        elif not (t.state == optuna.trial.TrialState.FAIL and t.user_attrs.get("interrupted")):
            continue
        if t.number in requeued or not t.params:
            continue
        study.enqueue_trial(dict(t.params), user_attrs={"repeats": t.number})
        requeued.add(t.number)
        again += 1
    if again:
        study.set_user_attr("requeued", sorted(requeued))
    return again


Evaluator = Callable[[list[RunSpec]], list[dict]]


def batch_evaluator(out: Path, workers: int | None, client) -> Evaluator:
    """Run specs through `batch.run_many` into ``<out>/runs.csv`` on the given cluster."""

    def evaluate(specs: list[RunSpec]) -> list[dict]:
        return run_many(
            specs,
            out / "runs.csv",
            workers=0 if client is None else None,
            client=client,
            progress=False,
        )

    return evaluate


def _state(name: str):
    import optuna

    return {
        COMPLETE: optuna.trial.TrialState.COMPLETE,
        PRUNED: optuna.trial.TrialState.PRUNED,
        FAIL: optuna.trial.TrialState.FAIL,
    }[name]


def _finite(values: Sequence[float]) -> list[float | None]:
    return [v if math.isfinite(v) else None for v in values]


def optimize(
    setup: TuneSetup,
    study,
    trials: int,
    evaluate: Evaluator,
    progress: bool = True,
) -> int:
    """Run trials until the study has `trials` counted ones; returns how many ran now.

    Each trial asks the sampler, runs the training seeds with `evaluate`, scores them
    (`tuning.score_trial`) and tells the study at once, so that a finished trial is in
    the storage before the next starts. Ctrl-C marks the running trial as interrupted
    (failed, queued again on resume) and re-raises.
    """
    from tqdm import tqdm

    distributions = {p.path: p.distribution() for p in setup.parameters}
    done = sum(counted(t) for t in study.get_trials(deepcopy=False))
    todo = max(0, trials - done)
    bar = tqdm(
        total=trials,
        initial=done,
        unit="trial",
        file=sys.stderr,
        disable=not progress or None,
        dynamic_ncols=True,
    )
    ran = 0
    try:
        _show_best(bar, setup, study)
        for _ in range(todo):
            trial = study.ask(distributions)
            values = {p.path: trial.params[p.path] for p in setup.parameters}
            specs = [run_spec(setup, values, seed) for seed in setup.train_seeds]
            t0 = time.perf_counter()
            try:
                rows = evaluate(specs)
            except BaseException:
                trial.set_user_attr("interrupted", True)
                study.tell(trial, state=_state(FAIL))
                raise
            score = score_trial(rows, setup.objectives, setup.constraints)
            _record(trial, score, specs, time.perf_counter() - t0)
            if score.state == COMPLETE:
                study.tell(trial, values=score.values)
            else:
                study.tell(trial, state=_state(score.state))
            ran += 1
            bar.update(1)
            _show_best(bar, setup, study)
    finally:
        bar.close()
    return ran


def _record(trial, score: TrialScore, specs: Sequence[RunSpec], wall: float) -> None:
    trial.set_user_attr("values", _finite(score.values))
    trial.set_user_attr(
        "per_seed", {str(k): _finite(v) for k, v in sorted(score.per_seed.items())}
    )
    trial.set_user_attr("run_ids", [s.run_id for s in specs])
    trial.set_user_attr("wall_time", wall)
    if score.reason:
        trial.set_user_attr("reason", score.reason)


def _show_best(bar, setup: TuneSetup, study) -> None:
    best = select_best(setup, study)
    if best is None:
        bar.set_postfix_str("best: none yet", refresh=False)
    elif len(setup.objectives) == 1:
        bar.set_postfix_str(f"best {best.values[0]:.6g} (trial {best.number})", refresh=False)
    else:
        front = len(study.best_trials)
        bar.set_postfix_str(f"Pareto front: {front} trial(s)", refresh=False)


def complete_trials(study) -> list:
    """The study's complete trials, in order."""
    import optuna

    return [
        t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE
    ]


def select_best(setup: TuneSetup, study):
    """The selected trial: the best complete one (one objective), else the Pareto
    trial nearest the ideal point (`tuning.knee_point`); None if none completed."""
    trials = complete_trials(study)
    if not trials:
        return None
    maximize = [o.maximize for o in setup.objectives]
    if len(setup.objectives) == 1:
        sign = -1.0 if maximize[0] else 1.0
        return min(trials, key=lambda t: (sign * t.values[0], t.number))
    return trials[knee_point([t.values for t in trials], maximize)]


# --------------------------------------------------------------------------- held-out


@dataclass
class HeldOut:
    """The selected and the default parameters on the held-out seeds.

    Args:
        seeds: the test seeds.
        tuned, default: objective values per seed (None where the run failed).
        tuned_rows, default_rows: the runs' rows, in seed order.
    """

    seeds: list[int]
    tuned: list[list[float | None]]
    default: list[list[float | None]]
    tuned_rows: list[dict]
    default_rows: list[dict]

    def mean(self, which: str, k: int) -> float | None:
        """Mean of objective k over the seeds where every run of `which` succeeded."""
        values = [v[k] for v in getattr(self, which)]
        if any(v is None for v in values):
            return None
        return math.fsum(values) / len(values)


def _objective_values(setup: TuneSetup, row: dict) -> list[float | None]:
    if row.get("status") != STATUS_OK:
        return [None] * len(setup.objectives)
    return _finite([o.expression.evaluate(row) for o in setup.objectives])


def evaluate_held_out(setup: TuneSetup, values: dict, evaluate: Evaluator) -> HeldOut:
    """Run `values` and the defaults on the test seeds (one batch) and score them."""
    tuned = [run_spec(setup, values, s) for s in setup.test_seeds]
    default = [run_spec(setup, setup.default_values(), s) for s in setup.test_seeds]
    rows = evaluate(tuned + default)
    t_rows, d_rows = rows[: len(tuned)], rows[len(tuned) :]
    return HeldOut(
        seeds=list(setup.test_seeds),
        tuned=[_objective_values(setup, r) for r in t_rows],
        default=[_objective_values(setup, r) for r in d_rows],
        tuned_rows=t_rows,
        default_rows=d_rows,
    )


# ---------------------------------------------------------------------------- outputs


def trial_rows(setup: TuneSetup, study) -> list[dict]:
    """One row per trial for trials.csv: state, objective means, params, reason."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        values = t.values if t.values is not None else t.user_attrs.get("values") or []
        row: dict = {"trial": t.number, "state": t.state.name}
        row["default"] = bool(t.user_attrs.get("default"))
        padded = (list(values) + [None] * len(setup.objectives))[: len(setup.objectives)]
        for o, v in zip(setup.objectives, padded, strict=True):
            row[o.text] = v
        for p in setup.parameters:
            row[p.path] = t.params.get(p.path)
        row["interrupted"] = bool(t.user_attrs.get("interrupted"))
        row["reason"] = t.user_attrs.get("reason", "")
        row["wall_time"] = t.user_attrs.get("wall_time")
        rows.append(row)
    return rows


def write_trials_csv(path: Path, rows: list[dict]) -> None:
    """trials.csv, atomically (floats with repr, empty for missing)."""
    import csv
    import io

    if not rows:
        write_text(path, "")
        return
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    columns = list(rows[0])
    writer.writerow(columns)
    for r in rows:
        writer.writerow(["" if r.get(c) is None else r.get(c) for c in columns])
    write_text(path, buf.getvalue())


def best_yaml(setup: TuneSetup, best, held: HeldOut | None, total: int) -> str:
    """best.yaml: comment lines on where it came from, then the block spec (one line)."""
    values = {p.path: best.params[p.path] for p in setup.parameters}
    lines = [f"# {setup.command}"] if setup.command else []
    lines.append(
        f"# trial {best.number} of {total}; training seeds {_seeds_text(setup.train_seeds)}: "
        + ", ".join(
            f"{o.text} = {v:.6g}" for o, v in zip(setup.objectives, best.values, strict=True)
        )
    )
    if held is not None:
        for k, o in enumerate(setup.objectives):
            tuned, default = held.mean("tuned", k), held.mean("default", k)
            lines.append(
                f"# held-out seeds {_seeds_text(held.seeds)}: {o.text} = {_num(tuned)} "
                f"(defaults: {_num(default)}); per seed: "
                + ", ".join(
                    f"{s}: {_num(v[k])}" for s, v in zip(held.seeds, held.tuned, strict=True)
                )
            )
    lines.append(
        "# use: python -m formation_drake.run SCENARIO --controller best.yaml --seed K, or "
        "give the mapping below to compare --controllers"
    )
    lines.append(block_spec_text(setup, values, label=f"{setup.name}_tuned"))
    return "\n".join(lines) + "\n"


def _value_text(v: object) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _num(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.6g}"


def summary(setup: TuneSetup, study, best, held: HeldOut | None) -> dict:
    """tune.json: the settings, the selected trial and the held-out numbers."""
    counts: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        counts[t.state.name] = counts.get(t.state.name, 0) + 1
    out: dict = {
        "settings": setup.settings(),
        "test_seeds": setup.test_seeds,
        "study": setup.study_name(),
        "trials": counts,
        "defaults": _plain(setup.default_values()),
    }
    if best is not None:
        values = {p.path: best.params[p.path] for p in setup.parameters}
        out["best"] = {
            "trial": best.number,
            "params": _plain(values),
            "block_spec": block_spec_text(setup, values, label=f"{setup.name}_tuned"),
            "training": dict(zip([o.text for o in setup.objectives], best.values, strict=True)),
        }
    if held is not None:
        out["held_out"] = {
            "seeds": held.seeds,
            "tuned": held.tuned,
            "default": held.default,
            "tuned_mean": [held.mean("tuned", k) for k in range(len(setup.objectives))],
            "default_mean": [held.mean("default", k) for k in range(len(setup.objectives))],
            "tuned_run_ids": [r["run_id"] for r in held.tuned_rows],
            "default_run_ids": [r["run_id"] for r in held.default_rows],
            "errors": [r.get("error") for r in held.tuned_rows if r.get("status") != STATUS_OK],
        }
    return out


def write_outputs(setup: TuneSetup, study, out: Path, best, held: HeldOut | None) -> dict:
    """best.yaml, trials.csv, tune.json, the figures and index.html into `out`."""
    from formation_drake.report.tuning import write_tuning_figures, write_tuning_page

    total = sum(counted(t) for t in study.get_trials(deepcopy=False))
    rows = trial_rows(setup, study)
    write_trials_csv(out / "trials.csv", rows)
    info = summary(setup, study, best, held)
    write_json(out / "tune.json", info)
    if best is not None:
        write_text(out / "best.yaml", best_yaml(setup, best, held, total))
    figures = write_tuning_figures(setup, study, out, best)
    write_tuning_page(setup, study, out, best, held, figures)
    return info


def _where(args: argparse.Namespace) -> str:
    if args.workers == 0:
        return "in this process"
    return f"on {args.scheduler}" if args.scheduler else "on a local Dask cluster"


@dataclass
class StudyResult:
    """A finished study: the study, the selected trial (None if none completed), its
    held-out evaluation and tune.json's content."""

    study: object
    best: object
    held: HeldOut | None
    info: dict

    def best_values(self) -> dict[str, object]:
        """The selected trial's params (path -> value)."""
        return dict(self.best.params) if self.best is not None else {}


def run_study(
    setup: TuneSetup,
    out: Path,
    url: str,
    trials: int,
    evaluate: Evaluator,
    sampler_seed: int = 0,
    progress: bool = True,
    where: str = "",
    held_out: bool = True,
) -> StudyResult:
    """Open (or resume) the study, run it to `trials`, evaluate the selection on the
    held-out seeds (unless not `held_out`: a caller that runs them itself) and write
    every output into `out`.

    Ctrl-C keeps the finished trials in the storage, writes trials.csv and re-raises.
    """
    study, resumed = open_study(setup, url, sampler_seed, trials)
    again = recover_interrupted(study)
    done = sum(counted(t) for t in study.get_trials(deepcopy=False))
    print(
        f"tune {setup.scenario} --controller {setup.name}: {len(setup.parameters)} "
        f"parameter(s), {len(setup.objectives)} objective(s); {trials} trials x "
        f"{len(setup.train_seeds)} training seed(s){' ' + where if where else ''}; study "
        f"{'resumed' if resumed else 'created'} in {url} ({done} done"
        + (f", {again} interrupted trial(s) queued again" if again else "")
        + ")",
        file=sys.stderr,
    )
    try:
        optimize(setup, study, trials, evaluate, progress=progress)
    except KeyboardInterrupt:
        write_trials_csv(out / "trials.csv", trial_rows(setup, study))
        raise
    best = select_best(setup, study)
    held = None
    if best is not None and held_out:
        held = evaluate_held_out(setup, dict(best.params), evaluate)
    info = write_outputs(setup, study, out, best, held)
    return StudyResult(study, best, held, info)


# compare --tune-* options -> the tune options they stand for, for error messages.
COMPARE_OPTIONS = {
    "--trials": "--tune-budget",
    "--seeds": "--tune-seeds",
    "--first-seed": "--tune-first-seed",
    "--objective": "--tune-objective",
    "--test-seeds": "--seeds",
    "--first-test-seed": "--first-seed",
}


def setups_for_compare(
    args: argparse.Namespace, controllers: Sequence[str], seeds: Sequence[int]
) -> list[TuneSetup]:
    """One `TuneSetup` per controller of ``compare --tune-budget``: the same budget,
    training seeds, objective and runs, the comparison's seeds held out.

    Raises:
        UserError: naming the compare option (``--tune-budget: ...``).
    """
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
    setups = []
    for c in controllers:
        argv = [args.scenario, "--controller", c, *argv_common]
        try:
            setups.append(prepare(build_parser().parse_args(argv), ""))
        except UserError as e:
            text = str(e)
            option, sep, rest = text.partition(":")
            if sep and option in COMPARE_OPTIONS:
                text = f"{COMPARE_OPTIONS[option]}:{rest}"
            raise UserError(text) from None
    return setups


def params_text(setup: TuneSetup, values: dict[str, object]) -> str:
    """``loop_gains[0] = 12.3, ...``: the tuned parameters of one controller."""
    return ", ".join(f"{k} = {_value_text(v)}" for k, v in values.items()) or "none"


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.tune`."""
    from formation_drake.batch import _Cluster as Cluster
    from formation_drake.preflight import check_out_dir

    args = build_parser().parse_args(argv)
    command = "python -m formation_drake.tune " + " ".join(sys.argv[1:] if argv is None else argv)
    setup = prepare(args, command)
    out = check_out_dir(args.out) if args.out else default_out_dir(setup)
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
        print(
            f"error: no trial completed ({counts}); reasons in {out / 'trials.csv'}",
            file=sys.stderr,
        )
        return EXIT_NO_TRIAL
    print(held_out_text(setup, result.best, result.held))
    print(f"best parameters: {out / 'best.yaml'}; page: {out / 'index.html'}", file=sys.stderr)
    return 0


def held_out_text(setup: TuneSetup, best, held: HeldOut) -> str:
    """The reported numbers: the selected trial on the training and the held-out seeds."""
    values = {p.path: best.params[p.path] for p in setup.parameters}
    lines = [
        f"selected trial {best.number}: "
        + ", ".join(f"{k} = {_value_text(v)}" for k, v in values.items()),
    ]
    for k, o in enumerate(setup.objectives):
        lines.append(
            f"{o.text}: training seeds {_seeds_text(setup.train_seeds)} {_num(best.values[k])}; "
            f"held-out seeds {_seeds_text(held.seeds)} {_num(held.mean('tuned', k))} "
            f"(defaults {_num(held.mean('default', k))})"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    exit_process(main())
