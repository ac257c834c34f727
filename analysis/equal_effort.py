"""The paper's comparisons at equal tuning effort: every controller tuned, then compared.

    python -m analysis.equal_effort [--budget 12] [--train-seeds 2] [--test-seeds 5]
                                    [--duration 20] [--workers N] [--work DIR]

Every verdict of REPORT.md compares the controllers at their hand-set defaults. Here
each controller is first tuned by `formation_drake.cli.tune` with the same budget: the same
number of trials, the same training seeds (1000, 1001, ...), the same objective
(mean.ave_c) and the search space its own config declares (docs/tuning.md); then the
tuned controllers are compared on held-out seeds 0.. that no trial saw, paired as in
`compare`, beside their defaults on the same seeds. Three settings, triangle_curve:

* the paper's model (``wheeled``), ideal environment: fsmc, fagntsmc, smc, smc_sat;
* the paper's model, actual environment (compare's --actual-environment): the same four;
* the multibody plant on the high-friction floor with the 10 N m motor limit of
  `analysis.model_mismatch`: fsmc, smc, fagntsmc, tuned on Drake physics.

The paper's claims are judged again by the fixed rules of `analysis.reproduce`
(`claim_verdict`, `chattering_verdict`, `boundary_layer_verdict`). Writes
analysis/report/equal_effort.md and .json, the tuned comparisons' tables
(``tuned_<setting>_comparison.md|csv|json``) and figures, and splices the Markdown into
REPORT.md as its section "At equal tuning effort" (`analysis.reproduce` includes it on
its next run). The same command with the same --work resumes every study.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats as sps

from analysis.model_mismatch import HIGH_FRICTION, TORQUE_LIMIT, robots_spun_out
from analysis.reproduce import (
    PAPER_TABLE2,
    PAPER_TABLE3,
    Experiment,
    boundary_layer_verdict,
    chattering_verdict,
    context_section,
    source_revision,
    table_section,
)
from formation_drake.atomic_io import write_json, write_text

REPORT_DIR = Path(__file__).parent / "report"
SECTION_TITLE = "## At equal tuning effort"
SCENARIO = "triangle_curve"
OBJECTIVE = "mean.ave_c"
PAPER_CONTROLLERS = ("fsmc", "fagntsmc", "smc", "smc_sat")
# Left out of every controller's declared space alike: the Kanayama gains of the shared
# position-loop config act only with position.law = kanayama, not the paper's smc law.
SPACE = "position.kanayama_gains: false\n"
MULTIBODY_CONTROLLERS = ("fsmc", "smc", "fagntsmc")


@dataclass
class Setting:
    """One experiment: a plant and environment, the controllers tuned in it."""

    key: str
    label: str
    controllers: tuple[str, ...]
    environment: str  # "ideal" | "actual", for the verdict rules of analysis.reproduce
    extra: list[str] = field(default_factory=list)  # tune options of every study


SETTINGS = (
    Setting("ideal", "paper's model, ideal environment", PAPER_CONTROLLERS, "ideal"),
    Setting(
        "actual",
        "paper's model, actual environment (Table 3)",
        PAPER_CONTROLLERS,
        "actual",
        ["--actual-environment", "--allow-unsafe"],
    ),
    Setting(
        "multibody",
        f"multibody plant, mu = {list(HIGH_FRICTION)}, {TORQUE_LIMIT:g} N m motor limit",
        MULTIBODY_CONTROLLERS,
        "multibody",
        [
            "--allow-unsafe",
            "--plant",
            "multibody",
            "--set",
            f"environment.torque_limit={TORQUE_LIMIT}",
            "--set",
            f"plant.params.mu_static={HIGH_FRICTION[0]}",
            "--set",
            f"plant.params.mu_dynamic={HIGH_FRICTION[1]}",
        ],
    ),
)


@dataclass
class Outcome:
    """One setting's studies and held-out runs."""

    setting: Setting
    setups: dict[str, object]
    tuned: dict[str, dict]  # controller -> {"trial", "params", "states"}
    tuned_specs: list
    tuned_rows: list[dict]
    default_specs: list
    default_rows: list[dict]
    wall_s: float
    commit: str = ""
    comparison: object = None


def _states(study) -> dict[str, int]:
    """Trials by what happened: COMPLETE, PRUNED (unsafe or a constraint), REFUSED (the
    config refused the combination; no run, not counted) and FAIL."""
    out: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        key = "REFUSED" if t.user_attrs.get("invalid") else t.state.name
        out[key] = out.get(key, 0) + 1
    return out


def tune_setting(
    setting: Setting, args: argparse.Namespace, work: Path, client, test_seeds: list[int]
) -> Outcome:
    """Tune every controller of `setting` with the same budget, then run the tuned and the
    default controllers on the held-out seeds (one batch, logs kept for the figures)."""
    from formation_drake.batch import read_table, run_many
    from formation_drake.cli import tune
    from formation_drake.tuning import optuna_study as tuner

    t0 = time.perf_counter()
    folder = work / setting.key
    before = len(read_table(folder / "runs.csv")) if (folder / "runs.csv").is_file() else 0
    space = work / "space.yaml"
    write_text(space, SPACE)
    setups, tuned = {}, {}
    for c in setting.controllers:
        argv = [
            SCENARIO,
            "--controller",
            c,
            "--trials",
            str(args.budget),
            "--seeds",
            str(args.train_seeds),
            "--test-seeds",
            str(len(test_seeds)),
            "--objective",
            OBJECTIVE,
            "--duration",
            repr(args.duration),
            "--space",
            str(space),
            *setting.extra,
        ]
        command = "python -m formation_drake.tune " + " ".join(argv)
        setup = tune.prepare(tune.build_parser().parse_args(argv), command)
        where = folder / c
        result = tuner.run_study(
            setup,
            where,
            f"sqlite:///{where / 'study.db'}",
            args.budget,
            tuner.batch_evaluator(folder, None, client),
            progress=False,
            where=f"[{setting.key}]",
            held_out=False,
        )
        values = result.best_values() if result.best is not None else setup.default_values()
        setups[c] = setup
        tuned[c] = {
            "trial": result.best.number if result.best is not None else None,
            "params": tuner.plain(values),
            "states": _states(result.study),
            "training_value": result.best.values[0] if result.best is not None else None,
        }
        print(f"[{setting.key}] {c}: trial {tuned[c]['trial']}, {tuned[c]['states']}", flush=True)
    tuned_specs = [
        tuner.trial_run_spec(setups[c], tuned[c]["params"], s)
        for s in test_seeds
        for c in setting.controllers
    ]
    default_specs = [
        tuner.trial_run_spec(setups[c], setups[c].default_values(), s)
        for s in test_seeds
        for c in setting.controllers
    ]
    rows = run_many(
        tuned_specs + default_specs,
        folder / "runs.csv",
        client=client,
        progress=False,
        log_dir=str(folder / "logs"),
    )
    n = len(tuned_specs)
    wall, commit = _timing(folder, before, time.perf_counter() - t0)
    return Outcome(
        setting, setups, tuned, tuned_specs, rows[:n], default_specs, rows[n:], wall, commit
    )


def _timing(folder: Path, runs_before: int, wall: float) -> tuple[float, str]:
    """The setting's wall time and commit, kept in <folder>/timing.json across resumes.

    A call that ran nothing new (every trial and run was there) keeps the recorded time
    and commit; one that ran more adds its time and records the current commit.
    """
    import json

    from formation_drake.batch import read_table

    path = folder / "timing.json"
    stored = json.loads(path.read_text()) if path.is_file() else None
    if stored is not None and len(read_table(folder / "runs.csv")) == runs_before:
        return float(stored["wall_s"]), str(stored["commit"])
    total = wall + (float(stored["wall_s"]) if stored else 0.0)
    commit = source_revision()
    write_json(path, {"wall_s": total, "commit": commit})
    return total, commit


def write_comparison(
    outcome: Outcome, work: Path, report: Path, budget: int, test_seeds: list[int]
) -> None:
    """The tuned controllers' paired comparison (`compare`'s table and figures)."""
    from formation_drake.cli.compare import collect, write_outputs
    from formation_drake.tuning.optuna_study import params_text

    s = outcome.setting
    comp = collect(
        report, list(s.controllers), outcome.tuned_specs, outcome.tuned_rows, work / s.key / "logs"
    )
    settings = [
        f"scenario: {SCENARIO}, {s.label}",
        f"every controller tuned with the same budget, {budget} trials; held-out seeds "
        f"{test_seeds[0]}..{test_seeds[-1]}",
    ]
    for c, t in outcome.tuned.items():
        got = params_text(outcome.setups[c], t["params"])
        settings.append(f"tuned {c} (trial {t['trial']}): {got}")
    write_outputs(comp, f"{SCENARIO}, {s.label}: tuned controllers", settings, f"tuned_{s.key}_")
    outcome.comparison = comp


def _objective(row: dict) -> float:
    v = row.get(OBJECTIVE) if row.get("status") == "ok" else None
    return float(v) if isinstance(v, int | float) else math.nan


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    if x != 0 and (abs(x) >= 1e4 or abs(x) < 1e-2):
        return f"{x:.2e}"
    return f"{x:.{digits}g}"


def _mean_std(values: list[float], scale: float = 1.0) -> str:
    v = np.array([x for x in values if math.isfinite(x)]) * scale
    if v.size == 0:
        return "n/a"
    return (
        f"{_fmt(float(v.mean()))} ± {_fmt(float(v.std(ddof=1)), 2)}" if v.size > 1 else _fmt(v[0])
    )


def tuned_vs_default(outcome: Outcome) -> tuple[list[str], list[dict]]:
    """Per controller: the objective on the held-out seeds, defaults against tuned."""
    lines = [
        "| controller | tuned trial | trials (complete / pruned / failed; refused) | "
        "Ave_c defaults [10^-3 (m + m/s)] | Ave_c tuned [10^-3 (m + m/s)] | tuned / defaults "
        "| paired p |",
        "|---|---|---|---|---|---|---|",
    ]
    data = []
    for c in outcome.setting.controllers:
        d = [
            _objective(r)
            for s, r in zip(outcome.default_specs, outcome.default_rows, strict=True)
            if _ctrl(s) == c
        ]
        t = [
            _objective(r)
            for s, r in zip(outcome.tuned_specs, outcome.tuned_rows, strict=True)
            if _ctrl(s) == c
        ]
        both = [(a, b) for a, b in zip(d, t, strict=True) if math.isfinite(a) and math.isfinite(b)]
        ratio = (
            float(np.mean([b for _, b in both]) / np.mean([a for a, _ in both]))
            if both
            else math.nan
        )
        p = (
            float(sps.ttest_rel([b for _, b in both], [a for a, _ in both]).pvalue)
            if len(both) > 1 and any(a != b for a, b in both)
            else math.nan
        )
        states = outcome.tuned[c]["states"]
        counts = " / ".join(str(states.get(k, 0)) for k in ("COMPLETE", "PRUNED", "FAIL"))
        counts += f"; {states.get('REFUSED', 0)}"
        lines.append(
            f"| {c} | {outcome.tuned[c]['trial']} | {counts} | {_mean_std(d, 1e3)} | "
            f"{_mean_std(t, 1e3)} | {_fmt(ratio)} | {_fmt(p)} |"
        )
        data.append({"controller": c, "default": d, "tuned": t, "ratio": ratio, "p": p})
    return lines, data


def _ctrl(spec) -> str:
    from formation_drake.registry import block_name

    c = spec.controller
    return block_name("controller", c if isinstance(c, str) else c.name)


def spin_outs(specs: list, rows: list[dict], log_dir: Path, controller: str) -> tuple[int, int]:
    """(robots that spun out, robots) over the ok runs of `controller` (model_mismatch's rule)."""
    hit = total = 0
    for spec, row in zip(specs, rows, strict=True):
        if _ctrl(spec) != controller or row.get("status") != "ok":
            continue
        log = log_dir / row["run_id"] / "log.npz"
        if not log.is_file():
            continue
        spun, robots = robots_spun_out(log, float(row["formation.tracking_start"]))
        hit += spun
        total += robots
    return hit, total


def _column(specs: list, rows: list[dict], controller: str, name: str) -> list[float]:
    """One metric of `controller`'s runs, NaN where a run failed."""
    return [
        float(r[name]) if r.get("status") == "ok" and r.get(name) is not None else math.nan
        for s, r in zip(specs, rows, strict=True)
        if _ctrl(s) == controller
    ]


def multibody_section(outcome: Outcome, work: Path) -> list[str]:
    """Does tuning on Drake physics bring the robots back to their slots; who recovers most."""
    log_dir = work / outcome.setting.key / "logs"
    lines = [
        "| controller | Ave_x defaults [10^-3 m] | Ave_x tuned [10^-3 m] | tuned / defaults | "
        "spun out, defaults | spun out, tuned |",
        "|---|---|---|---|---|---|",
    ]
    recovery = {}
    back = []
    for c in outcome.setting.controllers:
        d = _column(outcome.default_specs, outcome.default_rows, c, "mean.ave_x")
        t = _column(outcome.tuned_specs, outcome.tuned_rows, c, "mean.ave_x")
        sd = spin_outs(outcome.default_specs, outcome.default_rows, log_dir, c)
        st = spin_outs(outcome.tuned_specs, outcome.tuned_rows, log_dir, c)
        dm, tm = np.nanmean(d) if d else math.nan, np.nanmean(t) if t else math.nan
        recovery[c] = dm / tm if tm else math.nan
        if st[1] and st[0] == 0:
            back.append(c)
        ratio = _fmt(tm / dm if dm else math.nan)
        lines.append(
            f"| {c} | {_mean_std(d, 1e3)} | {_mean_std(t, 1e3)} | {ratio} | "
            f"{sd[0]}/{sd[1]} | {st[0]}/{st[1]} |"
        )
    best = max(recovery, key=lambda k: recovery[k] if math.isfinite(recovery[k]) else -1)
    most = (
        f"**{best}** ({_fmt(recovery[best])}x)"
        if math.isfinite(recovery[best]) and recovery[best] > 1
        else "**none** (no controller's Ave_x fell)"
    )
    lines += [
        "",
        "- No robot of the held-out runs spun out once tuned: "
        f"**{', '.join(back) or 'none'}**. Recovers most (defaults' Ave_x / tuned Ave_x): "
        f"{most}; " + ", ".join(f"{c} {_fmt(v)}x" for c, v in recovery.items()) + ".",
    ]
    return lines


def markdown(outcomes: list[Outcome], args, test_seeds: list[int], wall: float) -> str:
    """The section of REPORT.md."""
    train = list(range(1000, 1000 + args.train_seeds))
    lines = [
        SECTION_TITLE,
        "",
        "Every verdict above compares the controllers at their defaults. Here each is first "
        f"tuned by `formation_drake.cli.tune` with the **same budget: {args.budget} trials** "
        f"(TPE, sampler seed 0; trial 0 = the defaults), the same training seeds "
        f"{train[0]}..{train[-1]}, the same objective `{OBJECTIVE}` (Ave_c, the mean of "
        "the five tracking indices over the robots, averaged over the training seeds) and "
        "the search space each controller's config declares (docs/tuning.md; the position "
        "loop's Kanayama gains left out for all, as the paper's position law does not use "
        "them). A run that fails or diverges fails its trial; a combination a controller's "
        "config refuses (q_min above q_max, say) is pruned without a run and does not count. "
        "A safety violation prunes a trial in the ideal environment; in the actual "
        "environment and on the multibody plant it is allowed (`--allow-unsafe`), since "
        "there the defaults of every controller already graze obstacle 0 during the "
        "allocation phase (compare's safety tables count every violation). Then the tuned "
        f"controllers are compared on the held-out seeds {test_seeds[0]}..{test_seeds[-1]} "
        "(paired, as `compare`), which no trial saw, beside their defaults on the same "
        f"seeds; {SCENARIO}, {args.duration:g} s per run. The budget is small (this box has "
        "2 shared cores), so the tuned values are a lower bound on what tuning gives.",
        "",
        f"Reproduce: `python -m analysis.equal_effort --budget {args.budget} --train-seeds "
        f"{args.train_seeds} --test-seeds {args.test_seeds} --duration {args.duration:g}` "
        f"(ran at commit {', '.join(sorted({o.commit for o in outcomes}))}, "
        f"{sum(o.wall_s for o in outcomes) / 60:.1f} min wall on 2 shared cores: "
        + ", ".join(f"{o.setting.key} {o.wall_s / 60:.1f} min" for o in outcomes)
        + ").",
        "",
    ]
    for o in outcomes:
        lines += [f"### {o.setting.label}: tuned against defaults (held-out seeds)", ""]
        table, _ = tuned_vs_default(o)
        lines += table + [""]
        lines.append("Tuned parameters:")
        lines.append("")
        from formation_drake.tuning.optuna_study import params_text

        for c, t in o.tuned.items():
            lines.append(f"- {c}: {params_text(o.setups[c], t['params'])}")
        lines.append("")
    experiments = [
        Experiment(SCENARIO, o.setting.environment, o.comparison)
        for o in outcomes
        if o.setting.environment in ("ideal", "actual")
    ]
    if any(x.environment == "ideal" for x in experiments):
        lines += table_section(
            experiments,
            "ideal",
            PAPER_TABLE2,
            "Table 2 at equal effort: tuned controllers, ideal environment",
        )
        lines.append("")
    if any(x.environment == "actual" for x in experiments):
        lines += table_section(
            experiments,
            "actual",
            PAPER_TABLE3,
            "Table 3 at equal effort: tuned controllers, actual environment",
        )
        lines.append("")
    if experiments:
        lines += [
            "### Chattering and the boundary layer at equal effort",
            "",
            f"- {chattering_verdict(experiments)}.",
            boundary_layer_verdict(experiments) + ".",
            "",
            "### Context at equal effort: all four tuned controllers (f, means over seeds)",
            "",
            *context_section(experiments),
            "",
        ]
    for o in outcomes:
        if o.setting.key == "multibody":
            lines += [
                "### Model mismatch at equal effort: tuned on the multibody plant",
                "",
                *multibody_section(o, Path(args.work)),
                "",
            ]
    lines.append(
        "Files: `equal_effort.json`, `tuned_<setting>_comparison.md|csv|json`, the figures "
        "`tuned_<setting>_*.png` and every study's trials in "
        "`equal_effort_trials/<setting>_<controller>.csv`."
    )
    return "\n".join(lines) + "\n"


def splice(report: Path, section: str, title: str = SECTION_TITLE) -> None:
    """Put `section` (headed `title`) into REPORT.md: replace its previous version, else
    before ## Files. The other studies that write a REPORT.md section call it too."""
    if not report.is_file():
        return
    text = report.read_text()
    start = text.find(title)
    if start >= 0:
        end = text.find("\n## ", start + len(title))
        text = text[:start] + section + ("\n" + text[end + 1 :] if end >= 0 else "")
    else:
        head, sep, files = text.partition("\n## Files")
        text = head.rstrip("\n") + "\n\n" + section + sep + files
    write_text(report, text)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.equal_effort`."""
    p = argparse.ArgumentParser(prog="python -m analysis.equal_effort", description=__doc__)
    p.add_argument("--budget", type=int, default=12, help="trials per controller (12)")
    p.add_argument("--train-seeds", type=int, default=2, help="training seeds (2)")
    p.add_argument("--test-seeds", type=int, default=5, help="held-out seeds 0.. (5)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds (20)")
    p.add_argument("--workers", type=int, help="local cluster workers (default: one per core)")
    p.add_argument("--work", type=Path, default=Path("runs/equal-effort"), help="studies, runs")
    p.add_argument(
        "--settings", nargs="+", default=[s.key for s in SETTINGS], help="ideal actual multibody"
    )
    p.add_argument("--report", type=Path, default=REPORT_DIR, help="report folder")
    args = p.parse_args(argv)
    from formation_drake.batch import _Cluster as Cluster

    test_seeds = list(range(args.test_seeds))
    t0 = time.perf_counter()
    cluster = Cluster(None, args.workers, None)
    outcomes: list[Outcome] = []
    try:
        for setting in SETTINGS:
            if setting.key not in args.settings:
                continue
            outcome = tune_setting(setting, args, args.work, cluster.client, test_seeds)
            trials = args.report / "equal_effort_trials"
            for c in setting.controllers:
                source = args.work / setting.key / c / "trials.csv"
                write_text(trials / f"{setting.key}_{c}.csv", source.read_text())
            write_comparison(outcome, args.work, args.report, args.budget, test_seeds)
            outcomes.append(outcome)
            # Written after every setting, so that a stopped study keeps what finished.
            text = write_results(outcomes, args, test_seeds, time.perf_counter() - t0)
    finally:
        cluster.close()
    print(text)
    return 0


def write_results(
    outcomes: list[Outcome], args: argparse.Namespace, test_seeds: list[int], wall: float
) -> str:
    """equal_effort.md and .json, and the section in REPORT.md; returns the Markdown."""
    text = markdown(outcomes, args, test_seeds, wall)
    write_text(args.report / "equal_effort.md", text)
    write_json(
        args.report / "equal_effort.json",
        {
            "budget": args.budget,
            "train_seeds": list(range(1000, 1000 + args.train_seeds)),
            "test_seeds": test_seeds,
            "duration": args.duration,
            "objective": OBJECTIVE,
            "commit": sorted({o.commit for o in outcomes}),
            "wall_s": sum(o.wall_s for o in outcomes),
            "settings": {
                o.setting.key: {
                    "wall_s": o.wall_s,
                    "commit": o.commit,
                    "tuned": o.tuned,
                    "held_out": tuned_vs_default(o)[1],
                }
                for o in outcomes
            },
        },
    )
    splice(args.report / "REPORT.md", text)
    return text


if __name__ == "__main__":
    sys.exit(main())
