"""`python -m analysis.reproduce`: every table and figure of the paper's Sec. 4, one command.

Runs the paper's experiments as paired comparisons (`formation_drake.cli.compare`): the
triangle formation on the line and on the curve, the paper's fuzzy SMC (`fsmc`) against
its "F algorithm" (`fagntsmc`), with the constant-gain `smc` and the boundary-layer
`smc_sat` for context, in the ideal environment (Table 2, Fig. 8-11) and in the actual
environment (Table 3: noise, delay, torque limit), plus the target allocation of Sec.
3.1. All runs form one Dask batch (`formation_drake.batch.run_many`; a LocalCluster by
default) in ``--work`` (default ``runs/reproduce-<UTC>/``; give an existing folder to
resume). Writes ``analysis/report/REPORT.md`` with the paper's numbers beside ours and a
verdict for each claim, and next to it the figures and tables of every comparison
(``<scenario>_<environment>_*``), the trajectories (``fig7_<scenario>.png``) and the
table of all runs (``runs.csv``).

The verdicts are computed from the numbers by fixed rules (`claim_verdict`), never tuned
toward the paper: the controllers are tuned once by the rule of docs/controllers.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import re
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formation_drake.atomic_io import write_text
from formation_drake.batch import STATUS_OK, run_many
from formation_drake.batch.overrides import ACTUAL_ENVIRONMENT, comparison_overrides
from formation_drake.cli.compare import (
    Comparison,
    collect,
    comparison_specs,
    load_logs,
    settings_lines,
    write_outputs,
)
from formation_drake.errors import UserError, cli_entry
from formation_drake.evaluation.metrics import DISPLAY
from formation_drake.report.comparison import comparison_rows, row_of, velocity_error_peaks
from formation_drake.scenario import RandomizationConfig
from formation_drake.stats import SIGNIFICANCE

SCENARIOS = ("triangle_line", "triangle_curve")
ENVIRONMENTS = ("ideal", "actual")
# fsmc first: every t-test is against the paper's controller.
CONTROLLERS = ("fsmc", "fagntsmc", "smc", "smc_sat")
REPORT_DIR = Path(__file__).parent / "report"
# Torque limits [N m per wheel] of the sensitivity study of Table 3, besides compare's own
# (ACTUAL_ENVIRONMENT); "0" = no limit. fsmc and fagntsmc only.
SENSITIVITY_LIMITS = ("20.0", "60.0", "0.0")
SENSITIVITY_CONTROLLERS = ("fsmc", "fagntsmc")
SENSITIVITY_METRICS = ("ave_x", "ave_theta", "ave_c_pos", "ave_w")
_D = {d.name: d for d in DISPLAY}

# ------------------------------------------------------------------ the paper's numbers

# Table 2 (ideal) and Table 3 (actual): [f1, f2, f3, f] in the paper's units, for its
# algorithm and the F algorithm, and whether the paper marks P < 0.05 (*).
PAPER_TABLE2 = {
    "ave_x": ([4.5, 4.4, 4.8, 4.6], [46.0, 37.0, 47.0, 43.3], True),
    "ave_y": ([3.4, 3.1, 1.8, 2.8], [3.7, 2.5, 3.4, 3.2], False),
    "ave_theta": ([1.4, 2.1, 1.5, 1.7], [302.0, 243.0, 322.0, 289.0], True),
    "ave_c_pos": ([None, None, None, 17.08], [None, None, None, 98.58], True),
}
PAPER_TABLE3 = {
    "ave_x": ([4.7, 4.1, 4.3, 4.4], [47.2, 36.0, 48.1, 42.9], True),
    "ave_y": ([2.9, 2.8, 1.5, 2.6], [3.8, 2.2, 3.3, 2.9], False),
    "ave_theta": ([1.3, 1.9, 1.5, 1.5], [302.6, 242.3, 321.2, 289.5], True),
    "ave_c_pos": ([None, None, None, 16.52], [None, None, None, 99.01], True),
}
# Fig. 10 (no units given in the paper) and Fig. 11: f values only where the text gives
# them; the paper does not mark significance in the figures.
PAPER_FIG10 = {
    "ave_v": ([4.7, 4.6, 5.0, 4.76], [5.1, 3.6, 2.8, 3.83]),
    "ave_w": ([3.4, 3.2, 1.8, 2.8], [53.0, 92.0, 81.0, 75.4]),
    "ave_c_vel": ([None, None, None, 25.2], [None, None, None, 56.8]),
}
PAPER_FIG11_AVE_C = (2.8, 3.26)
PAPER_SETTLE = (5.0, 1.0)  # FSMC: linear within 5 s, angular within 1 s (Fig. 8)
PAPER_RANGES = {"fsmc": (1.0, 2.0), "fagntsmc": (10.0, 10.0)}  # Fig. 8-9 [m/s, rad/s]
PAPER_ALLOCATION = (28.2035, 10.6301, 5.3150)  # total, longest [m], init time [s]


# ------------------------------------------------------------------------- experiments


@dataclass
class Experiment:
    """One paired comparison of the report: a scenario in an environment."""

    scenario: str
    environment: str
    comparison: Comparison | None = None
    log_dir: Path | None = None  # <log_dir>/<run_id>/log.npz

    @property
    def key(self) -> str:
        return f"{self.scenario}_{self.environment}"


def experiment_overrides(scenario: str, environment: str) -> tuple[tuple[str, str], ...]:
    """compare's overrides: pairing defaults, plus the actual environment for Table 3."""
    return comparison_overrides(scenario, (), actual_environment=environment == "actual")


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `analysis.reproduce`."""
    p = argparse.ArgumentParser(
        prog="python -m analysis.reproduce",
        description="Reproduce the paper's Table 2, Table 3, Fig. 7-11, settling times and "
        "allocation numbers with paired controller comparisons; write "
        "analysis/report/REPORT.md with the paper's numbers beside ours.",
    )
    p.add_argument("--seeds", type=int, help="seeds per controller (default 5; --quick: 2)")
    p.add_argument(
        "--duration", type=float, help="simulated seconds per run (default 30; --quick: 8)"
    )
    p.add_argument("--quick", action="store_true", help="a fast smoke run (2 seeds x 8 s)")
    p.add_argument(
        "--work",
        type=Path,
        help="folder of the runs (default runs/reproduce-<UTC>/); an existing one is resumed",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=REPORT_DIR,
        help=f"folder of REPORT.md and its figures (default {REPORT_DIR})",
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="local Dask workers (default: one per core); 0 = in this process",
    )
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run_experiments(
    args: argparse.Namespace, seeds: list[int], duration: float, work: Path, out: Path
) -> tuple[list[Experiment], dict[tuple[str, str], Comparison]]:
    """Every run as one batch, then each experiment's table and figures into `out`.

    Returns the experiments and the torque-limit study ((scenario, limit) -> comparison).
    """
    experiments = [Experiment(s, e) for e in ENVIRONMENTS for s in SCENARIOS]
    specs = {
        x.key: comparison_specs(
            x.scenario,
            CONTROLLERS,
            seeds,
            duration,
            experiment_overrides(x.scenario, x.environment),
        )
        for x in experiments
    }
    sensitivity = {
        (sc, lim): comparison_specs(
            sc,
            SENSITIVITY_CONTROLLERS,
            seeds,
            duration,
            comparison_overrides(sc, [("environment.torque_limit", lim)], True),
        )
        for sc in SCENARIOS
        for lim in SENSITIVITY_LIMITS
    }
    everything = [spec for group in specs.values() for spec in group]
    everything += [spec for group in sensitivity.values() for spec in group]
    print(
        f"reproduce: {len(experiments)} experiments x {len(CONTROLLERS)} controllers x "
        f"{len(seeds)} seeds, and the torque-limit study: {len(everything)} runs of "
        f"{duration:g} s in {work}/",
        file=sys.stderr,
    )
    rows = run_many(
        everything,
        work / "runs.csv",
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not args.no_progress,
        log_dir=str(work / "runs"),
    )
    by_id = {row["run_id"]: row for row in rows}
    for x in experiments:
        group = specs[x.key]
        comp = collect(out, CONTROLLERS, group, [by_id[s.run_id] for s in group], work / "runs")
        overrides = experiment_overrides(x.scenario, x.environment)
        settings = settings_lines(
            x.scenario, CONTROLLERS, seeds, duration, overrides, x.environment == "actual"
        )
        title = f"{x.scenario}, {x.environment} environment"
        x.comparison = write_outputs(comp, title, settings, prefix=f"{x.key}_")
        x.log_dir = work / "runs"
    study: dict[tuple[str, str], Comparison] = {}
    for (sc, lim), group in sensitivity.items():
        comp = collect(
            out, SENSITIVITY_CONTROLLERS, group, [by_id[s.run_id] for s in group], work / "runs"
        )
        comp.table_rows = comparison_rows(comp.results, metrics=SENSITIVITY_METRICS)
        study[(sc, lim)] = comp
    shutil.copyfile(work / "runs.csv", out / "runs.csv")
    return experiments, study


# ---------------------------------------------------------------------------- numbers


def shown(value: float | None, metric: str) -> float:
    """An SI value in the paper's unit of `metric`."""
    if value is None or not math.isfinite(value):
        return math.nan
    return value * _D[metric].scale


def fmt(x: float | None, digits: int = 3) -> str:
    """A number with `digits` significant digits; "n/a" for None or NaN."""
    if x is None or not math.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    e = math.floor(math.log10(abs(x)))
    if e >= 6 or e < -3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{max(0, digits - 1 - e)}f}"


def fmt_p(p: float | None) -> str:
    if p is None or not math.isfinite(p):
        return "n/a"
    return fmt(p, 2) + ("*" if p < SIGNIFICANCE else "")


@dataclass
class Contrast:
    """fsmc against fagntsmc on one metric at one detection point of one experiment."""

    fsmc: float  # mean over seeds, paper units
    fsmc_std: float
    other: float
    other_std: float
    p: float  # paired t-test p of other vs fsmc (stats.comparison_table)

    @property
    def ratio(self) -> float:
        """other / fsmc: > 1 means the paper's controller has the smaller error."""
        return self.other / self.fsmc if self.fsmc else math.nan

    @property
    def outcome(self) -> str:
        """'fsmc*', 'fsmc', 'other*', 'other' or 'tie': who is lower, * if p < 0.05."""
        if not (math.isfinite(self.fsmc) and math.isfinite(self.other)):
            return "n/a"
        if self.fsmc == self.other:
            return "tie"
        who = "fsmc" if self.fsmc < self.other else "other"
        sig = math.isfinite(self.p) and self.p < SIGNIFICANCE
        return who + ("*" if sig else "")


def contrast(x: Experiment, metric: str, point: str = "f", other: str = "fagntsmc") -> Contrast:
    row = row_of(x.comparison.table_rows, metric, point) or {}
    return Contrast(
        shown(row.get("fsmc.mean"), metric),
        shown(row.get("fsmc.std"), metric),
        shown(row.get(f"{other}.mean"), metric),
        shown(row.get(f"{other}.std"), metric),
        row.get(f"{other}.p", math.nan),
    )


def _phrase(name: str, c: Contrast) -> str:
    """'curve: F lower, p = 0.14' for one scenario."""
    who = {"fsmc": "FSMC lower", "other": "F lower", "tie": "equal", "n/a": "n/a"}
    return f"{name}: {who[c.outcome.rstrip('*')]}, p = {fmt_p(c.p)}"


def claim_verdict(
    contrasts: Sequence[tuple[str, Contrast]], paper_significant: bool, paper_ratio: float
) -> str:
    """The verdict on the paper's "FSMC has the smaller error than F" over the scenarios.

    Fixed rules: where the paper marks P < 0.05, *reproduced* if FSMC is lower with
    p < 0.05 in every scenario, *partly* if FSMC is lower (significantly or not) in some,
    *not reproduced* otherwise; where the paper marks no significance, *reproduced* if
    no scenario shows p < 0.05. The size of the gap (F/FSMC) is reported beside it.
    """
    outcomes = [c.outcome for _, c in contrasts]
    if paper_significant:
        if all(o == "fsmc*" for o in outcomes):
            verdict = "reproduced"
        elif any(o.startswith("fsmc") for o in outcomes):
            verdict = "partly"
        else:
            verdict = "not reproduced"
    else:
        verdict = "not reproduced" if any(o.endswith("*") for o in outcomes) else "reproduced"
    why = "; ".join(_phrase(n, c) for n, c in contrasts)
    ratios = [c.ratio for _, c in contrasts]
    size = f"F/FSMC = {', '.join(fmt(r, 2) + 'x' for r in ratios)} (paper {fmt(paper_ratio, 2)}x)"
    if (
        paper_significant
        and paper_ratio > 3
        and all(math.isfinite(r) and r < paper_ratio / 3 for r in ratios)
    ):
        size += "; the paper's order-of-magnitude gap is absent"
    return f"**{verdict}** ({why}); {size}"


# ------------------------------------------------------------------------------ report


def _short(x: Experiment) -> str:
    return x.scenario.replace("triangle_", "")


def table_section(
    experiments: list[Experiment], environment: str, paper: dict, title: str
) -> list[str]:
    """Our numbers beside the paper's for Table 2 or 3, with a verdict per index."""
    xs = [x for x in experiments if x.environment == environment]
    head = ["Index", "Unit", "Point", "paper FSMC", "paper F"]
    for x in xs:
        head += [f"{_short(x)}: fsmc", f"{_short(x)}: fagntsmc", f"{_short(x)}: p"]
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    verdicts = []
    for metric, (ours_paper, f_paper, sig) in paper.items():
        d = _D[metric]
        for k, point in enumerate(["f1", "f2", "f3", "f"]):
            if ours_paper[k] is None and point != "f":
                continue
            star = "*" if sig else ""
            cells = [
                d.label if k == 0 or ours_paper[0] is None else "",
                d.paper_unit if k == 0 or ours_paper[0] is None else "",
                point,
                f"{fmt(ours_paper[k])}{star}",
                f"{fmt(f_paper[k])}{star}",
            ]
            for x in xs:
                c = contrast(x, metric, point)
                cells += [
                    f"{fmt(c.fsmc)} ± {fmt(c.fsmc_std, 2)}",
                    f"{fmt(c.other)} ± {fmt(c.other_std, 2)}",
                    fmt_p(c.p),
                ]
            lines.append("| " + " | ".join(cells) + " |")
        cs = [(_short(x), contrast(x, metric)) for x in xs]
        verdicts.append(f"- {d.label} (f): " + claim_verdict(cs, sig, f_paper[3] / ours_paper[3]))
    lines += ["", *verdicts]
    return lines


def context_section(experiments: list[Experiment]) -> list[str]:
    """All four controllers on the headline indices (f), for context."""
    metrics = ("ave_x", "ave_y", "ave_theta", "ave_v", "ave_w", "ave_c", "tv_torque", "hf_share")
    head = ["Experiment", "Controller", *[f"{_D[m].label} [{_D[m].paper_unit}]" for m in metrics]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for x in experiments:
        for c in CONTROLLERS:
            cells = [x.key if c == CONTROLLERS[0] else "", c]
            for m in metrics:
                row = row_of(x.comparison.table_rows, m) or {}
                text = f"{fmt(shown(row.get(f'{c}.mean'), m))}"
                if c != "fsmc":
                    p = row.get(f"{c}.p", math.nan)
                    if p is not None and math.isfinite(p) and p < SIGNIFICANCE:
                        text += "*"
                cells.append(text)
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "\\* paired t-test p < 0.05 against fsmc in the same experiment (uncorrected)."]
    return lines


def seed_values(x: Experiment, controller: str, fn) -> list[float]:
    """fn(logs, tracking_start) over the ok runs of one controller, in seed order."""
    comp = x.comparison
    out = []
    for spec, row in zip(comp.specs, comp.rows, strict=True):
        if spec.controller != controller or row.get("status") != STATUS_OK:
            continue
        logs = load_logs(x.log_dir, spec.run_id)
        if logs is not None:
            out.append(fn(logs, float(row.get("init_time") or 0.0)))
    return out


def mean_std(values: Sequence[float]) -> str:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return "n/a"
    if v.size == 1:
        return fmt(float(v[0]))
    return f"{fmt(float(v.mean()))} ± {fmt(float(v.std(ddof=1)), 2)}"


def settling_section(experiments: list[Experiment]) -> tuple[list[str], str]:
    """Settling times of the robot-averaged velocity errors (Fig. 8)."""
    head = ["Experiment", "Controller", "linear [s]", "angular [s]", "settled runs"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    ok_v, ok_w, n_total = [], [], 0
    for x in experiments:
        for c in CONTROLLERS:
            runs = x.comparison.results[c]
            sv = [r["mean"].get("settle_v", math.nan) for r in runs]
            sw = [r["mean"].get("settle_w", math.nan) for r in runs]
            settled = sum(
                math.isfinite(a) and math.isfinite(b) for a, b in zip(sv, sw, strict=True)
            )
            lines.append(
                f"| {x.key if c == CONTROLLERS[0] else ''} | {c} | {mean_std(sv)} | "
                f"{mean_std(sw)} | {settled} of {len(runs)} |"
            )
            if c == "fsmc" and x.environment == "ideal":
                n_total += len(runs)
                ok_v += [math.isfinite(v) and v <= PAPER_SETTLE[0] for v in sv]
                ok_w += [math.isfinite(w) and w <= PAPER_SETTLE[1] for w in sw]
    nv, nw = sum(ok_v), sum(ok_w)
    if nv == n_total and nw == n_total:
        verdict = "**reproduced**"
    elif nv or nw:
        verdict = "**partly**"
    else:
        verdict = "**not reproduced**"
    text = (
        f"Settling: {verdict}: in the ideal environment (the paper's Fig. 8) fsmc "
        f"settles in linear velocity within 5 s in {nv} of {n_total} runs and in angular "
        f"velocity within 1 s in {nw} of {n_total} runs"
    )
    return lines, text


def peak_time(logs: dict, tracking_start: float) -> float:
    """Seconds after the tracking start of the later peak of the two mean error curves."""
    from formation_drake.report.figures import mean_velocity_errors

    ev, ew = mean_velocity_errors(logs)
    keep = logs["t"] >= tracking_start - 1e-12
    t = logs["t"][keep] - tracking_start
    return float(max(t[np.argmax(ev[keep])], t[np.argmax(ew[keep])]))


def ranges_section(experiments: list[Experiment]) -> tuple[list[str], str]:
    """Max of the robot-averaged velocity error curves (Fig. 8-9 'fluctuation ranges')."""
    head = [
        "Experiment",
        "Controller",
        "max mean \\|e_v\\| [m/s]",
        "max mean \\|e_w\\| [rad/s]",
        "same, after the first 1 s [m/s]",
        "[rad/s]",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    peaks: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for x in experiments:
        for c in CONTROLLERS:
            whole = seed_values(x, c, lambda lg, t0: velocity_error_peaks(lg, t0))
            late = seed_values(x, c, lambda lg, t0: velocity_error_peaks(lg, t0, after=1.0))
            peaks[(x.key, c)] = whole
            lines.append(
                f"| {x.key if c == CONTROLLERS[0] else ''} | {c} | "
                f"{mean_std([a for a, _ in whole])} | {mean_std([b for _, b in whole])} | "
                f"{mean_std([a for a, _ in late])} | {mean_std([b for _, b in late])} |"
            )
    ideal = [x for x in experiments if x.environment == "ideal"]
    when = [t for x in ideal for c in ("fsmc", "fagntsmc") for t in seed_values(x, c, peak_time)]
    fs = [p for x in ideal for p in peaks[(x.key, "fsmc")]]
    fa = [p for x in ideal for p in peaks[(x.key, "fagntsmc")]]
    fs_v, fs_w = max(a for a, _ in fs), max(b for _, b in fs)
    fa_v, fa_w = max(a for a, _ in fa), max(b for _, b in fa)
    within = fs_v <= PAPER_RANGES["fsmc"][0] and fs_w <= PAPER_RANGES["fsmc"][1]
    tenfold = fa_v > 5 * fs_v and fa_w > 5 * fs_w
    if within and tenfold:
        verdict = "**reproduced**"
    elif within:
        verdict = "**partly**"
    else:
        verdict = "**not reproduced**"
    text = (
        f"Fluctuation ranges: {verdict}: in the ideal environment the largest "
        f"robot-averaged error of fsmc is "
        f"{fmt(fs_v)} m/s and {fmt(fs_w)} rad/s (paper: within 1 m/s and 2 rad/s), of "
        f"fagntsmc {fmt(fa_v)} m/s and {fmt(fa_w)} rad/s (paper: up to 10 m/s and 10 rad/s, "
        f"ten times fsmc's); ratio F/FSMC {fmt(fa_v / fs_v, 2)} (linear) and "
        f"{fmt(fa_w / fs_w, 2)} (angular). The peak is the step of the reference when "
        f"tracking starts (the peaks come at most {fmt(max(when), 2)} s after it), which "
        "both controllers see alike"
        + ("" if tenfold else "; the paper's tenfold difference does not appear")
    )
    return lines, text


def velocity_section(experiments: list[Experiment]) -> list[str]:
    """Fig. 10: velocity indices, and Fig. 11: the comprehensive index."""
    ideal = [x for x in experiments if x.environment == "ideal"]
    head = ["Index", "paper FSMC", "paper F"]
    for x in ideal:
        head += [f"{_short(x)}: fsmc", f"{_short(x)}: fagntsmc", f"{_short(x)}: p"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = [(m, v[0][3], v[1][3]) for m, v in PAPER_FIG10.items()]
    rows.append(("ave_c", *PAPER_FIG11_AVE_C))
    verdicts = []
    for metric, pf, pF in rows:
        d = _D[metric]
        cells = [f"{d.label} [{d.paper_unit}]", fmt(pf), fmt(pF)]
        cs = [(_short(x), contrast(x, metric)) for x in ideal]
        for _, c in cs:
            cells += [
                f"{fmt(c.fsmc)} ± {fmt(c.fsmc_std, 2)}",
                f"{fmt(c.other)} ± {fmt(c.other_std, 2)}",
                fmt_p(c.p),
            ]
        lines.append("| " + " | ".join(cells) + " |")
        if pf < pF:  # the paper has FSMC lower
            v = claim_verdict(cs, True, pF / pf)
        else:  # Ave_v: the paper admits F is lower
            agree = [c.outcome.startswith("other") for _, c in cs]
            v = (
                "**reproduced**"
                if all(agree)
                else "**partly**"
                if any(agree)
                else "**not reproduced**"
            )
            v += (
                " (the paper has F lower here; "
                + "; ".join(_phrase(n, c) for n, c in cs)
                + f"); F/FSMC = {', '.join(fmt(c.ratio, 2) + 'x' for _, c in cs)}"
                f" (paper {fmt(pF / pf, 2)}x)"
            )
        verdicts.append(f"- {d.label} (f): {v}")
    lines += [
        "",
        "The paper gives no unit for Fig. 10 and 11; its values are shown as "
        "printed, ours in the unit of the first column. Compare directions and "
        "ratios, not magnitudes.",
        "",
        *verdicts,
    ]
    return lines


def saturated_share(comp: Comparison, controller: str, limit: float, log_dir: Path) -> list[float]:
    """Per run: share of wheel-torque samples at the limit during tracking."""
    out = []
    for spec, row in zip(comp.specs, comp.rows, strict=True):
        if spec.controller != controller or row.get("status") != STATUS_OK or limit <= 0:
            continue
        logs = load_logs(log_dir, spec.run_id)
        if logs is None:
            continue
        keep = logs["t_control"] >= float(row.get("init_time") or 0.0)
        out.append(float(np.mean(np.abs(logs["torque"][keep]) >= limit * (1 - 1e-9))))
    return out


def sensitivity_section(
    experiments: list[Experiment], study: dict[tuple[str, str], Comparison]
) -> tuple[list[str], str]:
    """Table 3 under other torque limits: how much the verdict depends on the choice."""
    main_limit = dict(ACTUAL_ENVIRONMENT)["environment.torque_limit"]
    head = [
        "Scenario",
        "torque limit [N m]",
        "controller",
        *[f"{_D[m].label} [{_D[m].paper_unit}]" for m in SENSITIVITY_METRICS],
        "torque at the limit during tracking [%]",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    order = sorted({*SENSITIVITY_LIMITS, main_limit}, key=lambda v: (float(v) == 0, float(v)))
    fsmc_wins = {}
    for sc in SCENARIOS:
        for lim in order:
            if lim == main_limit:
                x = next(e for e in experiments if e.scenario == sc and e.environment == "actual")
                comp = x.comparison
            else:
                comp = study[(sc, lim)]
            label = f"{float(lim):g}" + (" (compare's)" if lim == main_limit else "")
            if float(lim) == 0:
                label = "none"
            for c in SENSITIVITY_CONTROLLERS:
                cells = [
                    sc if (lim == order[0] and c == "fsmc") else "",
                    label if c == "fsmc" else "",
                    c,
                ]
                for m in SENSITIVITY_METRICS:
                    row = row_of(comp.table_rows, m) or {}
                    text = (
                        f"{fmt(shown(row.get(f'{c}.mean'), m))} ± "
                        f"{fmt(shown(row.get(f'{c}.std'), m), 2)}"
                    )
                    if c != "fsmc":
                        text += f" (p {fmt_p(row.get(f'{c}.p'))})"
                    cells.append(text)
                share = saturated_share(comp, c, float(lim), experiments[0].log_dir)
                cells.append(mean_std([100 * v for v in share]) if share else "-")
                lines.append("| " + " | ".join(cells) + " |")
            row = row_of(comp.table_rows, "ave_x") or {}
            fsmc_wins[(sc, lim)] = row.get("fsmc.mean", math.nan) < row.get(
                "fagntsmc.mean", math.nan
            )

    def label(lim: object) -> str:
        return f"{float(lim):g} N m" if float(lim) else "no limit"

    wins = sorted({k[1] for k, v in fsmc_wins.items() if v}, key=lambda v: (not float(v), v))
    limits = {k[1] for k in fsmc_wins}
    if not wins:
        text = (
            "Torque-limit sensitivity: FAGNTSMC has the lower Ave_x at every limit studied "
            f"({', '.join(label(v) for v in sorted(limits, key=lambda v: (not float(v), v)))}),"
            " so the Table 3 ordering does not depend on the limit"
        )
    elif len(wins) == len(limits):
        text = "Torque-limit sensitivity: FSMC has the lower Ave_x at every limit studied"
    else:
        text = (
            "Torque-limit sensitivity: FSMC has the lower Ave_x only at "
            + ", ".join(label(v) for v in wins)
            + "; the Table 3 comparison depends on the limit, so read it together with "
            "this table"
        )
    return lines, text


def chattering_verdict(experiments: list[Experiment]) -> str:
    """The paper's motivation: the fuzzy gain reduces the chattering of constant-gain SMC."""
    parts, lower = [], 0
    for x in experiments:
        c = contrast(x, "tv_torque", other="smc")
        lower += c.outcome == "fsmc*"
        parts.append(f"{x.key} {fmt(c.fsmc)} vs {fmt(c.other)} N m/s")
    n = len(experiments)
    verdict = "**reproduced**" if lower == n else "**partly**" if lower else "**not reproduced**"
    return (
        f"Fuzzy vs constant gain: {verdict}: torque total variation of fsmc vs smc "
        "(constant gain q_max): "
        + "; ".join(parts)
        + f"; fsmc significantly lower in {lower} of {n}"
    )


def allocation_section(experiments: list[Experiment]) -> tuple[list[str], str]:
    """The allocation of the shipped start poses (both methods) and over the seeds."""
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario

    head = ["Case", "total path [m]", "longest path [m]", "initialization time [s]", "assignment"]
    lines = [
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        f"| paper | {PAPER_ALLOCATION[0]} | {PAPER_ALLOCATION[1]} | "
        f"{PAPER_ALLOCATION[2]} | not published |",
    ]
    found = {}
    for method in ("ranked", "enumerate"):
        s = load_scenario(SCENARIOS[0])
        s.allocation.method = method
        built = build_diagram(s)
        a = built.allocator.compute(built.initial_state)
        found[method] = a
        lines.append(
            f"| ours, shipped start poses, {method} | {a.total_path:.4f} | "
            f"{a.longest_path:.4f} | {a.init_time:.4f} | "
            f"{', '.join(f'{i}->{int(j)}' for i, j in enumerate(a.assignment))} |"
        )
    x = next(e for e in experiments if e.environment == "ideal")
    ok = [
        r
        for r in x.comparison.rows
        if r.get("status") == STATUS_OK and r.get("controller") == "fsmc"
    ]
    lines.append(
        f"| ours, jittered starts of the {len(ok)} seeds | "
        f"{mean_std([r['total_path'] for r in ok])} | "
        f"{mean_std([r['longest_path'] for r in ok])} | "
        f"{mean_std([r['init_time'] for r in ok])} | per seed |"
    )
    ours = found["ranked"]
    agree = list(ours.assignment) == list(found["enumerate"].assignment)
    consistent = abs(PAPER_ALLOCATION[1] / 2.0 - PAPER_ALLOCATION[2]) < 1e-3
    text = (
        "Allocation: **partly**: the procedure is reproduced (Eq. (1)-(3), ranked by the "
        "Frobenius norm, collision-checked; the paper's literal enumeration and Murty's "
        f"ranking {'agree' if agree else 'DISAGREE'}), and "
        f"our initialization time is longest path / v = {ours.longest_path:.4f} / 2 = "
        f"{ours.init_time:.4f} s, the relation the paper's numbers obey "
        f"({PAPER_ALLOCATION[1]} / 2 = {PAPER_ALLOCATION[1] / 2:.4f} s"
        + ("" if consistent else ", which they do not")
        + "). The numbers themselves "
        "cannot be reproduced: the paper does not publish its start positions or targets; "
        "ours were placed to give paths of the paper's scale"
    )
    return lines, text


def holm_summary(experiments: list[Experiment]) -> str:
    """How many fsmc-vs-fagntsmc differences at f survive Holm's correction, and for whom."""
    metrics = ("ave_x", "ave_y", "ave_theta", "ave_c_pos", "ave_v", "ave_w", "ave_c_vel", "ave_c")
    tests = []
    for x in experiments:
        for m in metrics:
            c = contrast(x, m)
            if c.p is not None and math.isfinite(c.p):
                tests.append((c.p, c.fsmc < c.other))
    m = len(tests)
    survivors = []
    for k, (p, fsmc_lower) in enumerate(sorted(tests)):
        if p >= SIGNIFICANCE / (m - k):
            break
        survivors.append(fsmc_lower)
    raw = sum(p < SIGNIFICANCE for p, _ in tests)
    return (
        f"Of the {m} fsmc-vs-fagntsmc tests at f on the eight indices in the four "
        f"experiments, {raw} give p < 0.05 and {len(survivors)} survive Holm's correction "
        f"for {m} tests at family-wise level 0.05: {sum(survivors)} with fsmc lower, "
        f"{len(survivors) - sum(survivors)} with fagntsmc lower."
    )


def magnitude_verdict(experiments: list[Experiment], environment: str, paper: dict) -> str:
    """Our fsmc values (f) against the paper's: within a factor of 2, or not."""
    xs = [x for x in experiments if x.environment == environment]
    parts, inside, total = [], 0, 0
    for metric, (ours_paper, _, _) in paper.items():
        ratios = [contrast(x, metric).fsmc / ours_paper[3] for x in xs]
        inside += sum(0.5 <= r <= 2.0 for r in ratios)
        total += len(ratios)
        parts.append(f"{_D[metric].label} {', '.join(fmt(r, 2) + 'x' for r in ratios)}")
    verdict = "reproduced" if inside == total else "partly" if inside else "not reproduced"
    return (
        f"- Absolute values of FSMC (f), ours / paper ({', '.join(_short(x) for x in xs)}): "
        f"**{verdict}**: {'; '.join(parts)}; {inside} of {total} within a factor of 2. The "
        "paper's start poses, outer-loop gains and averaging window are unpublished, so "
        "magnitudes are not expected to match; the comparisons above do not depend on them"
    )


def boundary_layer_verdict(experiments: list[Experiment]) -> str:
    """Sec. 3.2: a boundary layer 'will affect the stability of the closed-loop system'."""
    runs = [r for x in experiments for r in x.comparison.rows if r.get("controller") == "smc_sat"]
    ok = sum(r.get("status") == STATUS_OK for r in runs)
    ideal = [x for x in experiments if x.environment == "ideal"]
    tv = [contrast(x, "tv_torque", other="smc_sat") for x in ideal]
    ax = [contrast(x, "ave_x", other="smc_sat") for x in ideal]
    verdict = "not reproduced" if ok == len(runs) else "partly"
    return (
        f'- Boundary layer (Sec. 3.2: a saturation function "will affect the stability"): '
        f"**{verdict}**: smc_sat finished {ok} of {len(runs)} runs without divergence, with "
        f"torque total variation {', '.join(fmt(c.other) for c in tv)} N m/s against fsmc's "
        f"{', '.join(fmt(c.fsmc) for c in tv)} (ideal: {', '.join(_short(x) for x in ideal)}); "
        "its price is accuracy, not stability: Ave_x "
        f"{', '.join(fmt(c.ratio, 2) + 'x' for c in ax)} fsmc's (the steady error inside "
        "the layer)"
    )


def trajectory_figures(experiments: list[Experiment], out: Path) -> list[str]:
    """Fig. 7: seed 0 of fsmc in the ideal environment, per scenario."""
    from formation_drake.batch import RunSpec, prepare_scenario
    from formation_drake.builder import build_diagram
    from formation_drake.report.figures import plot_trajectory

    names = []
    for x in experiments:
        if x.environment != "ideal":
            continue
        comp = x.comparison
        spec = next(s for s in comp.specs if s.controller == "fsmc")
        logs = load_logs(x.log_dir, spec.run_id)
        if logs is None:
            continue
        s = prepare_scenario(
            RunSpec(spec.scenario, spec.overrides, spec.seed, "fsmc", spec.duration)
        )
        built = build_diagram(s)
        allocation = built.allocator.compute(built.initial_state)
        name = f"fig7_{x.scenario}.png"
        plot_trajectory(
            logs,
            allocation,
            s.world.obstacles,
            out / name,
            title=f"{x.scenario}: fsmc, seed {spec.seed} (paper Fig. 7)",
        )
        names.append(name)
    return names


def report_body(
    experiments: list[Experiment], study: dict[tuple[str, str], Comparison], fig7: list[str]
) -> list[str]:
    """The verdict sections of REPORT.md from the experiments' current table rows."""
    t2 = table_section(
        experiments, "ideal", PAPER_TABLE2, "Table 2: position tracking errors, ideal environment"
    )
    t3 = table_section(
        experiments, "actual", PAPER_TABLE3, "Table 3: control results in the actual environment"
    )
    settle_lines, settle_text = settling_section(experiments)
    range_lines, range_text = ranges_section(experiments)
    alloc_lines, alloc_text = allocation_section(experiments)
    sens_lines, sens_text = sensitivity_section(experiments, study)
    return [
        *t2,
        magnitude_verdict(experiments, "ideal", PAPER_TABLE2),
        "",
        "Figures: "
        + ", ".join(
            f"![{x.key}]({x.key}_position_indices.png)"
            for x in experiments
            if x.environment == "ideal"
        ),
        "",
        *t3,
        magnitude_verdict(experiments, "actual", PAPER_TABLE3),
        "",
        '- "Control accuracy" columns: **not reproduced**: the paper does not '
        "define the quantity (units, formula or what 'improved by more than 10 %' refers "
        "to), so there is nothing to compute.",
        "",
        "### Table 3 under other torque limits",
        "",
        *sens_lines,
        "",
        f"- {sens_text}.",
        "",
        "### Fig. 8: settling of the velocity errors (paper: linear within 5 s, angular "
        "within 1 s)",
        "",
        *settle_lines,
        "",
        f"- {settle_text}. Band: |e_v| < 0.02 m/s, |e_w| < 0.05 rad/s for good "
        "(`metrics.settle_band`), of the robot-averaged error; times from the start of "
        "tracking.",
        "",
        "### Fig. 8-9: velocity fluctuation ranges (paper: FSMC 0-1 m/s and 0-2 rad/s, "
        "F 0-10 m/s and 0-10 rad/s)",
        "",
        *range_lines,
        "",
        f"- {range_text}.",
        "",
        " ".join(f"![{x.key}]({x.key}_velocity_errors.png)" for x in experiments),
        "",
        "### Fig. 10-11: velocity error indices and the comprehensive index, ideal environment",
        "",
        *velocity_section(experiments),
        "",
        " ".join(
            f"![{x.key}]({x.key}_velocity_indices.png)"
            for x in experiments
            if x.environment == "ideal"
        ),
        "",
        "### Chattering: the paper's motivation for the fuzzy gain",
        "",
        f"- {chattering_verdict(experiments)}. The paper makes no chattering measurement; "
        "its claim is that the fuzzy gain makes the switching smoother than a constant "
        "gain.",
        "",
        boundary_layer_verdict(experiments) + ".",
        "",
        " ".join(f"![{x.key}]({x.key}_chattering.png)" for x in experiments),
        "",
        "### Context: all four controllers (f, means over seeds)",
        "",
        *context_section(experiments),
        "",
        "### Sec. 3.1: target-point allocation",
        "",
        *alloc_lines,
        "",
        f"- {alloc_text}.",
        "",
        "### Fig. 7: formation trajectories",
        "",
        " ".join(f"![{n}]({n})" for n in fig7),
        "",
        "## Files",
        "",
        "Per experiment `<scenario>_<environment>_comparison.md|csv|json` (the full "
        "Table-2-style table, per robot, with t, dof and p), `_velocity_errors.png`, "
        "`_position_indices.png`, `_velocity_indices.png`, `_chattering.png`; "
        "`runs.csv`: one row per run with every metric.",
    ]


def verdict_changes(
    experiments: list[Experiment],
    study: dict[tuple[str, str], Comparison],
    fig7: list[str],
    paired_bullets: list[str],
) -> str:
    """Which verdicts differ when the tables use Welch's test instead of the paired one."""
    comps = [x.comparison for x in experiments] + list(study.values())
    saved = [c.table_rows for c in comps]
    try:
        for c in comps:
            metrics = list(dict.fromkeys(r["metric"] for r in c.table_rows))
            c.table_rows = comparison_rows(c.results, metrics=metrics, test="welch")
        welch_bullets = summary_bullets(report_body(experiments, study, fig7))
    finally:
        for c, rows in zip(comps, saved, strict=True):
            c.table_rows = rows
    changed, crossed = [], []
    for new, old in zip(paired_bullets, welch_bullets, strict=True):
        name = new[2:].split(": **")[0]
        word_new, word_old = _verdict_word(new), _verdict_word(old)
        if word_new != word_old:
            changed.append(f"{name}: **{word_old}** under Welch, **{word_new}** paired")
        sig_new, sig_old = _significant(new), _significant(old)
        if sig_new != sig_old:
            crossed.append(f"{name} ({sig_old} -> {sig_new})")
    text = "; ".join(changed) if changed else "no verdict changes"
    if crossed:
        text += (
            "; the number of scenarios with p < 0.05 changes for "
            + "; ".join(crossed)
            + " (the paired test removes the seed-to-seed variation both controllers share)"
        )
    return text + "."


def _significant(bullet: str) -> int:
    """How many of a verdict bullet's p-values are starred (p < 0.05)."""
    return len(re.findall(r"p = [^;)]*\*", bullet))


def _verdict_word(bullet: str) -> str:
    """The first **bold** word of a verdict bullet."""
    parts = bullet.split("**")
    return parts[1] if len(parts) > 2 else ""


def write_report(
    experiments: list[Experiment],
    study: dict[tuple[str, str], Comparison],
    out: Path,
    seeds: list[int],
    duration: float,
    command: str,
    provenance: str = "",
) -> str:
    """REPORT.md: the paper's claims, our numbers, a verdict each."""
    env = dict(ACTUAL_ENVIRONMENT)
    pairing = RandomizationConfig()
    fig7 = trajectory_figures(experiments, out)
    body = report_body(experiments, study, fig7)
    changes = verdict_changes(experiments, study, fig7, summary_bullets(body))
    lines = [
        "# Reproduction of the paper's Sec. 4 (Tables 2-3, Fig. 7-11)",
        "",
        f"Generated by `{command}`, {provenance} ({len(seeds)} seeds per "
        f"controller, {duration:g} s "
        "simulated per run). Regenerate with the same command; every number below comes "
        "from the runs in `runs.csv`, every verdict from fixed rules in "
        "`analysis/reproduce.py` (`claim_verdict`), never from tuning toward the paper.",
        "",
        "## How the comparison is set up",
        "",
        '- Controllers: `fsmc` (the paper\'s fuzzy SMC), `fagntsmc` (its "F algorithm"), '
        "and for context `smc` (constant gain q_max) and `smc_sat` (boundary layer); all "
        "tuned once by the rule of `docs/controllers.md` (same C = 10, same gain band, "
        "same nominal model), not on these scenarios.",
        "- Pairing: seed k gives every controller the same start poses (jitter "
        f"{pairing.start_jitter} m, m, rad around the scenario's), the same random "
        "disturbance phase per robot and the same sensor-noise sequence "
        "(`docs/comparison.md`, `tests/test_pairing.py`).",
        f"- Actual environment (Table 3): sensor noise std {env['environment.sensor_noise']}"
        " (x, y [m], theta [rad], v [m/s], w [rad/s]), one-sample actuation delay, torque "
        f"limit {env['environment.torque_limit']} N m per wheel, command-rate filter "
        f"{env['controller.params.command_filter_hz']} Hz for every controller. The paper does "
        "not say what its actual environment was.",
        "- Statistics: mean ± sample std over seeds; seed k is the same experiment for "
        "every controller, so each controller is tested against fsmc on the per-seed "
        "differences with the two-sided paired t-test (the verdicts, * marks p < 0.05); "
        "the per-experiment tables add the 95 % CI of the difference, the Wilcoxon "
        "signed-rank p (which cannot go below 2/2^K = "
        f"{2.0 / 2.0 ** len(seeds):.4g} with K = {len(seeds)} seeds), Holm's correction "
        "over each table and a power note (docs/comparison.md). The paper does not say "
        "which t-test it used, over what samples, or how many runs. " + holm_summary(experiments),
        "- Verdicts under Welch's unpaired t-test, which the report used before: " + changes,
        "- Metrics: time means over the tracking phase (after the allocation's "
        "initialization) of the follower-frame errors, in the paper's units "
        "(`formation_drake/evaluation/metrics.py`). "
        "Ave_c (position) = (Ave_x + Ave_y + Ave_theta)/3, "
        "Ave_c (velocity) = (Ave_v + Ave_w)/2, Ave_c = mean of all five: the paper does not "
        "define its Ave_c, and its Table 2 values cannot be recomputed from its own "
        "Ave_x, Ave_y, Ave_theta (for F: (43.3e-3 + 3.2e-4 + 289e-4)/3 = 241.7e-4, not "
        "98.58e-4).",
        "- Detection points: our f1..f3 are our robots 1-3; the paper's start positions "
        "are unpublished, so a per-robot comparison with the paper's f1..f3 is indicative "
        "only. The mean f is comparable in kind. The paper does not say whether Table 2 "
        "is the line or the curve; we give both.",
        "",
        "## Verdicts",
        "",
    ]
    text = "\n".join(lines + summary_bullets(body) + body) + "\n"
    mismatch = model_mismatch_section(out) + equal_effort_section(out)
    if mismatch:
        head, sep, files = text.partition("\n## Files")
        text = head + "\n" + "\n".join(mismatch) + sep + files
    write_text(out / "REPORT.md", text)
    return text


def model_mismatch_section(out: Path) -> list[str]:
    """REPORT.md's model-mismatch section: `analysis.model_mismatch`'s Markdown, if it ran."""
    path = out / "model_mismatch.md"
    return [path.read_text().rstrip("\n"), ""] if path.is_file() else []


def equal_effort_section(out: Path) -> list[str]:
    """REPORT.md's section "At equal tuning effort": `analysis.equal_effort`'s Markdown,
    if it ran (its studies take longer than a reproduction, so it runs on its own)."""
    path = out / "equal_effort.md"
    return [path.read_text().rstrip("\n"), ""] if path.is_file() else []


def summary_bullets(body: list[str]) -> list[str]:
    """The verdict lines of the body, gathered on top under their section titles."""
    out, section = [], ""
    for line in body:
        if line.startswith("### "):
            section = line[4:].split(":")[0]
        elif line.startswith("- ") and "**" in line:
            out.append(f"- {section}, {line[2:]}")
    return [*out, ""]


def source_revision() -> str:
    """The git commit of the code that ran (with "+changes" if the tree differs), or "?"."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", "formation_drake"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return "?"
    return head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.reproduce`."""
    args = build_parser().parse_args(argv)
    seeds_n = args.seeds if args.seeds is not None else (2 if args.quick else 5)
    duration = args.duration if args.duration is not None else (8.0 if args.quick else 30.0)
    if seeds_n < 2:
        raise UserError(f"--seeds: a t-test needs at least 2 seeds, got {seeds_n}")
    if not (math.isfinite(duration) and duration > 0):
        raise UserError(f"--duration: must be a positive number of seconds, got {duration}")
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    work = args.work or Path("runs") / f"reproduce-{stamp}"
    revision = source_revision()
    # The code that computed the runs, recorded when the work folder is first used.
    marker = work / "revision.txt"
    if not marker.is_file():
        write_text(marker, revision + "\n")
    runs_revision = marker.read_text().strip()
    provenance = f"runs at commit `{runs_revision}`"
    if runs_revision != revision:
        provenance += f", report rendered at `{revision}`"
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(seeds_n))
    experiments, study = run_experiments(args, seeds, duration, work, out)
    command = "python -m analysis.reproduce"
    if args.quick:
        command += " --quick"
    if args.seeds is not None:
        command += f" --seeds {args.seeds}"
    if args.duration is not None:
        command += f" --duration {args.duration:g}"
    write_report(experiments, study, out, seeds, duration, command, provenance)
    print(f"report written to {out / 'REPORT.md'} (runs in {work}/)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
