"""With and without the cbf safety filter: collisions, clearance and what safety costs.

    python -m analysis.safety_filter_study [--seeds 4] [--controllers fsmc smc ...]
                                           [--work runs/safety-filter] [--report DIR]

For each obstacle scenario (the shipped wedge5_obstacles: a five-robot wedge through
three obstacles; crossing4: four robots whose paths cross; and, with ``--scenarios``,
the N = 100 case analysis/report/grid100_obstacles.yaml: a 10 x 10 grid through six
obstacles) and each controller (the paper's fsmc, smc, smc_sat and fagntsmc and the user
block examples/kanayama.py), one paired comparison
``compare S --controllers C '{name: C, safety_filter: cbf, label: C+cbf}'`` over the
same seeds (seed k: the same start jitter, disturbance phases and noise with and
without the filter; docs/comparison.md). From the runs' table: runs with a collision,
the deepest obstacle overlap, the smallest clearance and robot distance, the tracking
cost (Ave_c, position) with and without and its paired difference (mean, 95 % t
interval, paired t-test), how much the filter acted and the runs' wall time. Writes
analysis/report/safety_filter_study.md and .json, every run's row (without the per-robot
columns) to safety_filter_study_runs.csv, and puts the Markdown into REPORT.md
as its section "Safety filter: with and without". The same command with the same
--work resumes (compare's own resume).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from pathlib import Path

import numpy as np
from scipy import stats as sps

from analysis.equal_effort import splice
from formation_drake.atomic_io import write_json, write_text

REPORT_DIR = Path(__file__).parent / "report"
SCENARIOS = ("wedge5_obstacles", "crossing4")
CONTROLLERS = ("fsmc", "smc", "smc_sat", "fagntsmc", "examples/kanayama.py")
SECTION_TITLE = "## Safety filter: with and without"


def label(controller: str) -> str:
    """The controller's name in tables (a file by its stem)."""
    return Path(controller).stem if controller.endswith(".py") else controller


def scenario_label(scenario: str) -> str:
    """The scenario's name in folders and headings (a YAML path by its stem)."""
    return Path(scenario).stem if scenario.endswith((".yaml", ".yml")) else scenario


def run_pair(scenario: str, controller: str, seeds: int, work: Path) -> Path:
    """One paired compare of `controller` without and with cbf; returns its folder."""
    from formation_drake.cli.compare import main as compare

    name = label(controller)
    out = work / f"{scenario_label(scenario)}-{name}"
    item = f"{{name: {controller}, safety_filter: cbf, label: {name}+cbf}}"
    argv = [scenario, "--controllers", controller, item, "--seeds", str(seeds)]
    argv += ["--workers", "0", "--no-progress", "--allow-failures", "--out", str(out)]
    status = compare(argv)
    if status:  # compare printed its own error line
        raise SystemExit(status)
    return out


def _num(row: dict, key: str) -> float:
    try:
        return float(row.get(key, "nan") or "nan")
    except ValueError:
        return math.nan


def excursion(out: Path, controller: str, seed: int) -> tuple[float, float]:
    """Largest distance of any robot from its slot [m] and top speed |v| [m/s] of a run.

    From the run's logged state and reference (its log.npz): a robot the filter holds in
    front of an obstacle falls behind its slot and then sprints to catch up, which the
    averaged indices blur. NaN when the run kept no log.
    """
    from formation_drake.report.comparison import run_folder_name

    log = out / "runs" / run_folder_name(controller, seed) / "log.npz"
    if not log.is_file():
        return math.nan, math.nan
    with np.load(log) as d:
        state, ref = d["state"], d["reference"]
    n = state.shape[-1] // 5 if state.ndim == 2 else state.shape[1]
    state, ref = state.reshape(len(state), n, 5), ref.reshape(len(ref), n, 5)
    error = np.hypot(state[..., 0] - ref[..., 0], state[..., 1] - ref[..., 1])
    return float(error.max()), float(np.abs(state[..., 3]).max())


def summarize(out: Path, controller: str) -> dict:
    """The study's numbers of one compare folder (its runs.csv)."""
    name = label(controller)
    with (out / "runs.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("status") == "ok"]
    by = {name: {}, f"{name}+cbf": {}}
    for r in rows:
        if r["controller"] in by:
            by[r["controller"]][int(r["seed"])] = r
    seeds = sorted(set(by[name]) & set(by[f"{name}+cbf"]))
    result: dict = {"controller": name, "seeds": seeds}
    for key, runs in (("without", by[name]), ("with", by[f"{name}+cbf"])):
        rs = [runs[s] for s in seeds]
        result[key] = {
            "collisions": int(sum(_num(r, "safety.violation") > 0 for r in rs)),
            "max_obstacle_depth": max(
                (_num(r, "safety.obstacle_violation_depth") for r in rs), default=math.nan
            ),  # fmt: skip
            "min_obstacle_clearance": min(
                (_num(r, "safety.min_obstacle_clearance") for r in rs), default=math.nan
            ),
            "min_robot_distance": min(
                (_num(r, "safety.min_robot_distance") for r in rs), default=math.nan
            ),
            "ave_c_pos": [_num(r, "mean.ave_c_pos") for r in rs],
            "intervened_share": [_num(r, "safety_filter.intervened_share") for r in rs],
            "intervened_robot_share": [
                _num(r, "safety_filter.intervened_robot_share") for r in rs
            ],
            "infeasible_samples": [_num(r, "safety_filter.infeasible_samples") for r in rs],
            "time_per_tick_us": [_num(r, "safety_filter.time_per_tick_us") for r in rs],
            "wall_time": [_num(r, "wall_time") for r in rs],
            "max_slot_error": [excursion(out, runs[s]["controller"], s)[0] for s in seeds],
            "top_speed": [excursion(out, runs[s]["controller"], s)[1] for s in seeds],
            "verdict_failed": int(sum(r.get("verdict", "ok") != "ok" for r in rs)),
        }
    diff = np.array(result["with"]["ave_c_pos"]) - np.array(result["without"]["ave_c_pos"])
    n = len(diff)
    if n >= 2 and np.all(np.isfinite(diff)):
        sd = float(np.std(diff, ddof=1))
        half = float(sps.t.ppf(0.975, n - 1) * sd / math.sqrt(n)) if sd > 0 else 0.0
        p = float(sps.ttest_rel(result["with"]["ave_c_pos"], result["without"]["ave_c_pos"])[1])
        result["ave_c_pos_difference"] = {"mean": float(diff.mean()), "ci95": half, "p": p}
    return result


def run_rows(out: Path, scenario: str) -> list[dict]:
    """The runs of one compare folder without their per-robot columns, for the data file.

    Every column of its runs.csv whose name does not end in a robot index (``.0``,
    ``.1``, ...), with the scenario's name first.
    """
    with (out / "runs.csv").open() as f:
        rows = list(csv.DictReader(f))
    keep = [k for k in (rows[0] if rows else {}) if not k.rsplit(".", 1)[-1].isdigit()]
    return [{"scenario": scenario, **{k: r[k] for k in keep if k != "scenario"}} for r in rows]


def runs_csv(rows: list[dict]) -> str:
    """The study's runs as one CSV text (the union of the columns, in first-seen order)."""
    columns: dict[str, None] = {}
    for r in rows:
        columns.update(dict.fromkeys(r))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def _fmt(x: float, spec: str = ".3g") -> str:
    return "n/a" if x is None or not math.isfinite(x) else format(x, spec)


def markdown(results: dict[str, list[dict]], seeds: int) -> str:
    """The section of REPORT.md."""
    ran = sorted({r["controller"] for rows in results.values() for r in rows})
    lines = [
        SECTION_TITLE,
        "",
        '`python -m analysis.safety_filter_study` (docs/safety.md "Safety filter"): each '
        "controller without and with the built-in `cbf` filter (its defaults) on the "
        f"obstacle scenarios below, {seeds} seeds each, paired by seed (seed k is the "
        "same start jitter and disturbance phases with and without the filter). "
        "Collisions: runs with any safety violation (a body inside an obstacle's influence "
        "disc, or two centres closer than allocation.safety_distance = 0.3 m) over the "
        "whole run; clearance and robot distance are the worst over the seeds; Ave_c "
        "(position) is the paper's comprehensive position index (10^-4 m, mean over "
        "robots, mean over seeds), and the difference is with minus without, its 95 % t "
        "interval and the paired t-test's p.",
        "",
        f"Controllers in this run: {', '.join(ran)} (the command's default is fsmc, smc, "
        "smc_sat, fagntsmc and the user block examples/kanayama.py; `--controllers` "
        "chooses). Largest slot error and top speed: the largest distance of any robot "
        "from its slot and the largest |v| of any robot at any logged sample, over the "
        "seeds (a robot held in front of an obstacle falls behind and then sprints). Wall: "
        "the mean wall time of one run (simulation, metrics and its files), on the shared "
        "2-core host of the run. Verdict failed: runs that ended but "
        "did not work: position errors that stayed large, the time against a torque limit, "
        'no settling (docs/failures.md, "A failed run says so"); they stay in the numbers.',
        "",
    ]
    for scenario, rows in results.items():
        lines += [
            f"### {scenario}",
            "",
            "| controller | filter | runs with a collision | deepest overlap [m] | min "
            "clearance [m] | min robot distance [m] | Ave_c position [10^-4 m] | with - "
            "without [10^-4 m] (95 % CI) | p (paired t) | filter acted in: any robot / "
            "per robot | infeasible samples | largest slot error [m] | top speed [m/s] | verdict "
            "failed | wall [s] |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in rows:
            n = len(r["seeds"])
            d = r.get("ave_c_pos_difference")
            for key in ("without", "with"):
                g = r[key]
                ave = np.mean(g["ave_c_pos"]) * 1e4 if g["ave_c_pos"] else math.nan
                acted = np.nanmean(g["intervened_share"]) if key == "with" else math.nan
                acted_text = ""
                if key == "with":
                    robot = np.nanmean(g["intervened_robot_share"])
                    acted_text = f"{_fmt(100 * acted, '.1f')} % / {_fmt(100 * robot, '.1f')} %"
                infeasible = np.nansum(g["infeasible_samples"]) if key == "with" else math.nan
                diff = (
                    f"{_fmt(d['mean'] * 1e4)} ({_fmt((d['mean'] - d['ci95']) * 1e4)}, "
                    f"{_fmt((d['mean'] + d['ci95']) * 1e4)})"
                    if key == "with" and d
                    else ""
                )
                lines.append(
                    f"| {r['controller']} | {'cbf' if key == 'with' else 'none'} | "
                    f"{g['collisions']} of {n} | {_fmt(max(g['max_obstacle_depth'], 0.0))} | "
                    f"{_fmt(g['min_obstacle_clearance'])} | {_fmt(g['min_robot_distance'])} | "
                    f"{_fmt(ave)} | {diff} | "
                    f"{_fmt(d['p'], '.2g') if key == 'with' and d else ''} | "
                    f"{acted_text} | "
                    f"{_fmt(infeasible, 'g') if key == 'with' else ''} | "
                    f"{_fmt(np.nanmax(g['max_slot_error']))} | "
                    f"{_fmt(np.nanmax(g['top_speed']))} | "
                    f"{g['verdict_failed']} | {_fmt(np.nanmean(g['wall_time']), '.1f')} |"
                )
        lines.append("")
    lines += [
        "The comparisons' own pages (every index, paired tests with Holm's correction, "
        "figures) are in the --work folder, one per scenario and controller.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.safety_filter_study`."""
    p = argparse.ArgumentParser(prog="python -m analysis.safety_filter_study", description=__doc__)
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    p.add_argument("--work", type=Path, default=Path("runs/safety-filter"))
    p.add_argument("--report", type=Path, default=REPORT_DIR)
    args = p.parse_args(argv)
    results: dict[str, list[dict]] = {}
    every_run: list[dict] = []
    for scenario in args.scenarios:
        for controller in args.controllers:
            out = run_pair(scenario, controller, args.seeds, args.work)
            rows = results.setdefault(scenario_label(scenario), [])
            rows.append(summarize(out, controller))
            every_run += run_rows(out, scenario_label(scenario))
    text = markdown(results, args.seeds)
    write_json(args.report / "safety_filter_study.json", results)
    write_text(args.report / "safety_filter_study.md", text)
    write_text(args.report / "safety_filter_study_runs.csv", runs_csv(every_run))
    splice(args.report / "REPORT.md", text, SECTION_TITLE)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
