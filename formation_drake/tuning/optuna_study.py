"""The study behind `tune` and `compare --tune-budget`: Optuna over batches of runs.

`TuneSetup` holds a validated study (block, search space, objectives, seeds, runs);
`run_spec` is the one place that turns a trial's sampled values into a run
(``controller.params.<path>`` overrides of `formation_drake.batch.RunSpec`). `run_study`
opens or resumes the study in its RDB storage, runs trials until the budget is spent
(each trial's training seeds as one `batch.run_many` batch, told to the study as soon as
it ends), selects the best trial, runs it and the defaults on the held-out seeds and
writes the outputs (docs/tuning.md).
"""

from __future__ import annotations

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
from formation_drake.batch import STATUS_OK, RunSpec, run_many
from formation_drake.errors import UserError
from formation_drake.tuning.search_space import (  # noqa: F401 (trial helpers used as tuner.<name>)
    COMPLETE,
    FAIL,
    PRUNED,
    Constraint,
    Objective,
    Parameter,
    StabilityCondition,
    TrialScore,
    broken_conditions,
    complete_trials,
    counted,
    flat_values,
    is_default_selection,
    knee_point,
    params_tree,
    score_trial,
    selected_values,
    trial_counts,
)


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
        conditions: the block's stability conditions with the scenario's bounds
            (`tuning.stability_conditions`), searched parameters or not: the page warns
            when the selection breaks one.
        run_params: the block's params as every run has them before the sampled values
            (`defaults` with the overrides applied; {}: `defaults`).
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
    label: str | None = None
    allow_unsafe: bool = False
    conditions: list[StabilityCondition] = field(default_factory=list)
    run_params: dict = field(default_factory=dict)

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
            "allow_unsafe": self.allow_unsafe,
        }

    def fingerprint(self) -> str:
        """A short hash of `settings`: names the default folder and the study."""
        text = json.dumps(self.settings(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    def study_name(self) -> str:
        """``tune-<scenario>-<block>-<fingerprint>``."""
        return f"tune-{Path(self.scenario).stem}-{self.name}-{self.fingerprint()}"

    def tuned_label(self) -> str:
        """The label best.yaml gives the tuned block: ``<label or name>_tuned``."""
        return f"{self.label or self.name}_tuned"

    def default_values(self) -> dict[str, object]:
        """The searched parameters at the block's defaults (path -> value)."""
        flat = flat_values(self.defaults)
        return {p.path: flat.get(p.path, p.default) for p in self.parameters}


@dataclass(frozen=True)
class TunedBlock:
    """The block a study tunes, as `tuned_block` finds it.

    Args:
        spec: the block's name as every process resolves it (`registry.shippable`).
        name: its display name.
        label: the label the --controller spec gives (None: the name).
        config: its config dataclass.
        instance: its config in the scenario (the scenario's params for it, then the
            spec's), for the defaults and list lengths.
        given: the params the --controller spec gives.
    """

    spec: str
    name: str
    label: str | None
    config: type
    instance: object
    given: dict


def tuned_block(option: str, controller: str, scenario: str) -> TunedBlock:
    """The block `controller` names (a name, path or block spec) and its config in
    `scenario`; UserError naming `option`.

    The one place that knows how a block declares its config (docs/extending.md).
    """
    from formation_drake.blocks import BlockSpec
    from formation_drake.registry import block_config as build_config
    from formation_drake.registry import parse_block_spec, resolve_option
    from formation_drake.scenario import apply_block_spec, load_scenario

    spec = parse_block_spec(controller, option)
    entry = resolve_option(option, "controller", spec.name)
    s = load_scenario(scenario)
    try:
        apply_block_spec(s, "controller", BlockSpec(spec.name, dict(spec.params)))
        instance = build_config(entry, s.controller.params, "controller.params")
    except UserError as e:
        raise UserError(f"{option}: {e}") from None
    given = dict(spec.params)
    return TunedBlock(entry.spec, entry.name, spec.label, entry.config, instance, given)


def trial_run_spec(setup: TuneSetup, values: dict[str, object], seed: int) -> RunSpec:
    """The run of one seed with the searched parameters at `values` (path -> value):
    the block spec of the --controller option with `values` over its params."""
    from formation_drake.blocks import BlockSpec
    from formation_drake.configs import merge

    params = merge(setup.given_params, plain(params_tree(values, setup.defaults)))
    return RunSpec(
        setup.scenario,
        setup.overrides,
        seed,
        BlockSpec(setup.block, params, setup.label),
        setup.duration,
        setup.block_files,
    )


def block_spec_text(setup: TuneSetup, values: dict[str, object], label: str = "") -> str:
    """The block spec of `values` as one YAML flow mapping ``{name, params, label}``."""
    tree = params_tree(values, setup.defaults)
    from formation_drake.configs import merge

    spec: dict = {"name": setup.block, "params": merge(setup.given_params, plain(tree))}
    if label:
        spec["label"] = label
    return yaml.safe_dump(spec, default_flow_style=True, sort_keys=False, width=10**6).strip()


def plain(value: object) -> object:
    """Numbers as plain floats/ints (no numpy scalars) for YAML and JSON."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if hasattr(value, "item"):
        return value.item()
    return value


def seeds_text(seeds: Sequence[int]) -> str:
    return f"{seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])


def study_out_dir(setup: TuneSetup) -> Path:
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
            # Optuna's public API sets attributes only on a Trial of this process; a
            # trial left running by a killed process is reachable through the storage.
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

    A sampled set of parameters that an earlier trial already ran (NSGA-II repeats
    parents) reuses that trial's result: it is told to the study with the same state and
    values, marked ``duplicate_of``, and neither runs nor counts against the budget
    (docs/tuning.md, "Repeated parameters"). After MAX_REPEATED repeats in a row the
    sampler is taken to have nothing new to offer and the study ends early.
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
    ran = refused = repeated = 0
    seen = {params_key(t.params): t for t in study.get_trials(deepcopy=False) if counted(t)}
    try:
        _show_best(bar, setup, study)
        while ran < todo:
            trial = study.ask(distributions)
            values = {p.path: trial.params[p.path] for p in setup.parameters}
            earlier = seen.get(params_key(values))
            if earlier is not None:
                _reuse(study, trial, earlier)
                repeated += 1
                if repeated >= MAX_REPEATED:
                    print(
                        f"note: the sampler proposed {repeated} already evaluated parameter "
                        f"sets in a row; the study ends after {done + ran} of {trials} trials "
                        "(a small or exhausted space)",
                        file=sys.stderr,
                    )
                    break
                continue
            repeated = 0
            reason = invalid_reason(setup, values)
            if reason is not None:
                # Refused by the block's own checks (q_min above q_max, ...): no run, no
                # budget; pruned, so that the sampler learns to avoid the region.
                trial.set_user_attr("invalid", True)
                trial.set_user_attr("reason", reason)
                study.tell(trial, state=_state(PRUNED))
                refused += 1
                if refused >= MAX_REFUSED:
                    raise UserError(
                        f"--space: {refused} sampled combinations in a row were refused by "
                        f"block {setup.name!r} (last: {reason}); narrow the ranges"
                    )
                continue
            refused = 0
            specs = [trial_run_spec(setup, values, seed) for seed in setup.train_seeds]
            t0 = time.perf_counter()
            try:
                rows = evaluate(specs)
            except BaseException:
                trial.set_user_attr("interrupted", True)
                study.tell(trial, state=_state(FAIL))
                raise
            score = score_trial(
                rows, setup.objectives, setup.constraints, prune_unsafe=not setup.allow_unsafe
            )
            _record(trial, score, specs, time.perf_counter() - t0)
            if score.state == COMPLETE:
                study.tell(trial, values=score.values)
            else:
                study.tell(trial, state=_state(score.state))
            seen[params_key(values)] = study.get_trials(deepcopy=False)[trial.number]
            ran += 1
            bar.update(1)
            _show_best(bar, setup, study)
    finally:
        bar.close()
    return ran


# Sampled combinations in a row that the block may refuse before the study gives up.
MAX_REFUSED = 500
# Repeats of evaluated parameter sets in a row after which a study ends early.
MAX_REPEATED = 100


def params_key(values: dict[str, object]) -> str:
    """A trial's parameters as a text that is equal exactly when the values are."""
    return json.dumps({k: repr(v) for k, v in sorted(values.items())})


def _reuse(study, trial, earlier) -> None:
    """Tell `trial` (the parameters of `earlier` again) with `earlier`'s result, no run."""
    import optuna

    trial.set_user_attr("duplicate_of", earlier.number)
    for key in ("values", "per_seed", "run_ids"):
        if key in earlier.user_attrs:
            trial.set_user_attr(key, earlier.user_attrs[key])
    why = earlier.user_attrs.get("reason", "")
    trial.set_user_attr(
        "reason",
        f"the parameters of trial {earlier.number} again: its result reused, no run"
        + (f" ({why})" if why else ""),
    )
    if earlier.state == optuna.trial.TrialState.COMPLETE:
        study.tell(trial, values=list(earlier.values))
    else:
        study.tell(trial, state=earlier.state)


def invalid_reason(setup: TuneSetup, values: dict[str, object]) -> str | None:
    """The block's own message if its config refuses `values`, else None (no run)."""
    from formation_drake.configs import merge
    from formation_drake.registry import block_config as build_config
    from formation_drake.registry import resolve

    params = merge(setup.defaults, plain(params_tree(values, setup.defaults)))
    try:
        build_config(resolve("controller", setup.block), params, "controller.params")
    except UserError as e:
        return str(e)
    return None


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
    tuned = [trial_run_spec(setup, values, s) for s in setup.test_seeds]
    default = [trial_run_spec(setup, setup.default_values(), s) for s in setup.test_seeds]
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
        row["refused"] = bool(t.user_attrs.get("invalid"))  # no run; not counted
        row["duplicate_of"] = t.user_attrs.get("duplicate_of")  # no run; not counted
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
        f"# selected trial {best.number} ({total} trials ran; combinations the block "
        "refused and repeated parameter sets do not count); training seeds "
        f"{seeds_text(setup.train_seeds)}: "
        + ", ".join(
            f"{o.text} = {v:.6g}" for o, v in zip(setup.objectives, best.values, strict=True)
        )
    )
    if held is not None:
        for k, o in enumerate(setup.objectives):
            tuned, default = held.mean("tuned", k), held.mean("default", k)
            lines.append(
                f"# held-out seeds {seeds_text(held.seeds)}: {o.text} = {number_text(tuned)} "
                f"(defaults: {number_text(default)}); per seed: "
                + ", ".join(
                    f"{s}: {number_text(v[k])}"
                    for s, v in zip(held.seeds, held.tuned, strict=True)
                )
            )
    lines.append(
        f"# held-out seed {setup.test_seeds[0]} again: {run_command(setup, setup.test_seeds[0])}"
    )
    lines.append("# or give this file (or the mapping below) to compare --controllers")
    lines.append(block_spec_text(setup, values, label=setup.tuned_label()))
    return "\n".join(lines) + "\n"


def value_text(v: object) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def run_command(setup: TuneSetup, seed: int, spec: str = "best.yaml") -> str:
    """The `run` command that repeats one seed's run of the selected parameters."""
    import shlex

    parts = ["python -m formation_drake.run", shlex.quote(setup.scenario)]
    parts += ["--controller", shlex.quote(spec), "--seed", str(seed)]
    if setup.duration is not None:
        parts += ["--duration", f"{setup.duration:g}"]
    for key, value in setup.overrides:
        if key == "plant.name":
            parts += ["--plant", shlex.quote(value)]
        elif key == "safety_filter.name":
            parts += ["--safety-filter", shlex.quote(value)]
        else:
            parts += ["--set", shlex.quote(f"{key}={value}")]
    return " ".join(parts)


def number_text(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.6g}"


def summary(setup: TuneSetup, study, best, held: HeldOut | None) -> dict:
    """tune.json: the settings, the selected trial and the held-out numbers."""
    counts = trial_counts(study)
    out: dict = {
        "settings": setup.settings(),
        "test_seeds": setup.test_seeds,
        "study": setup.study_name(),
        "trials": counts,
        "defaults": plain(setup.default_values()),
    }
    if best is not None:
        values = {p.path: best.params[p.path] for p in setup.parameters}
        out["best"] = {
            "trial": best.number,
            "params": plain(values),
            "block_spec": block_spec_text(setup, values, label=setup.tuned_label()),
            "training": dict(zip([o.text for o in setup.objectives], best.values, strict=True)),
            "is_default": is_default_selection(setup, best),
            "broken_conditions": [
                {"condition": c.text(), "value": plain(v)}
                for c, v in broken_conditions(setup, best)
            ],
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
    from formation_drake.report.tune_page import write_tuning_figures, write_tuning_page

    total = sum(counted(t) for t in study.get_trials(deepcopy=False))
    rows = trial_rows(setup, study)
    write_trials_csv(out / "trials.csv", rows)
    info = summary(setup, study, best, held)
    write_json(out / "tune.json", info)
    if best is not None:
        write_text(out / "best.yaml", best_yaml(setup, best, held, total))
    figures = write_tuning_figures(setup, study, out, best)
    best_spec = ""
    if best is not None:
        chosen = {p.path: best.params[p.path] for p in setup.parameters}
        best_spec = block_spec_text(setup, chosen, label=setup.tuned_label())
    write_tuning_page(setup, study, out, best, held, figures, best_spec)
    return info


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
    for c, value in broken_conditions(setup, best):
        print(
            f"warning: the selection breaks a stability condition: {c.path} = "
            f"{value_text(value)} does not exceed {c.text().split(' > ', 1)[1]}",
            file=sys.stderr,
        )
    return StudyResult(study, best, held, info)


def params_text(setup: TuneSetup, values: dict[str, object]) -> str:
    """``loop_gains[0] = 12.3, ...``: the tuned parameters of one controller."""
    return ", ".join(f"{k} = {value_text(v)}" for k, v in values.items()) or "none"
