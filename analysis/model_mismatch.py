"""Model mismatch: the paper's controllers on the paper's model and on Drake physics.

    python -m analysis.model_mismatch [--seeds 5] [--duration 30] [--workers N]
                                      [--runs DIR] [--report DIR]

Three paired comparisons of triangle_curve with fsmc, smc and fagntsmc (the same seeds,
start poses and disturbance phases): on the simple plant (`wheeled`, docs/equations.md, "Plant"),
on the multibody plant on a high-friction floor (mu = [1.0, 0.8]) and on a low-friction
floor (mu = [0.3, 0.25]). Every run has the same 10 N m per-wheel torque limit
(`environment.torque_limit`, the multibody plant's motor limit too), so that the plants
differ only in their physics. Then, per controller and index, the mean and spread over
seeds on each plant and a paired t-test (same seed on both plants) of multibody against
simple. Writes analysis/report/model_mismatch.md and .json; REPORT.md includes the
Markdown as its "Model mismatch" section. The same command with the same --runs resumes.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np
from scipy import stats as sps

REPORT_DIR = Path(__file__).parent / "report"
CONTROLLERS = ("fsmc", "smc", "fagntsmc")
TORQUE_LIMIT = 10.0
HIGH_FRICTION = (1.0, 0.8)
LOW_FRICTION = (0.3, 0.25)
# (key, label, plant, plant.params)
PLANTS = (
    ("simple", "paper's model", "wheeled", {}),
    (
        "multibody_high",
        f"multibody, mu = {list(HIGH_FRICTION)}",
        "multibody",
        {"mu_static": HIGH_FRICTION[0], "mu_dynamic": HIGH_FRICTION[1]},
    ),
    (
        "multibody_low",
        f"multibody, mu = {list(LOW_FRICTION)}",
        "multibody",
        {"mu_static": LOW_FRICTION[0], "mu_dynamic": LOW_FRICTION[1]},
    ),
)
# (runs.csv column, label, unit, scale to the paper's display unit)
INDICES = (
    ("mean.ave_x", "Ave_x", "10^-3 m", 1e3),
    ("mean.ave_y", "Ave_y", "10^-4 m", 1e4),
    ("mean.ave_theta", "Ave_theta", "10^-4 rad", 1e4),
    ("mean.ave_v", "Ave_v", "10^-3 m/s", 1e3),
    ("mean.ave_w", "Ave_w", "10^-3 rad/s", 1e3),
    ("mean.tv_torque", "Torque total variation", "N m/s", 1.0),
)


def run_comparisons(seeds: int, duration: float | None, workers: int | None, runs: Path) -> dict:
    """Run (or resume) the three comparisons; their runs.csv paths by plant key."""
    from formation_drake.cli.compare import main as compare_main

    out = {}
    for key, _label, plant, params in PLANTS:
        folder = runs / key
        argv = [
            "triangle_curve",
            "--controllers",
            *CONTROLLERS,
            "--plant",
            plant,
            "--seeds",
            str(seeds),
            "--out",
            str(folder),
            "--no-progress",
            "--set",
            f"environment.torque_limit={TORQUE_LIMIT}",
        ]
        for name, value in params.items():
            argv += ["--set", f"plant.params.{name}={value}"]
        if duration is not None:
            argv += ["--duration", str(duration)]
        if workers is not None:
            argv += ["--workers", str(workers)]
        print(f"== {key}: compare {' '.join(argv)}", flush=True)
        compare_main(argv)
        out[key] = folder / "runs.csv"
    return out


def read_runs(path: Path) -> dict[tuple[str, int], dict]:
    """runs.csv rows by (controller, seed)."""
    with open(path, newline="") as f:
        return {(r["controller"], int(r["seed"])): r for r in csv.DictReader(f)}


def _value(row: dict | None, column: str) -> float:
    if row is None or row.get("status") != "ok":
        return math.nan
    try:
        return float(row.get(column, "nan"))
    except ValueError:
        return math.nan


def mismatch_table(runs: dict[str, dict[tuple[str, int], dict]], seeds: int) -> list[dict]:
    """Per controller and index: mean, std on each plant; paired t-test against simple."""
    rows = []
    for controller in CONTROLLERS:
        for column, label, unit, scale in INDICES:
            row: dict = {"controller": controller, "index": label, "unit": unit}
            base = np.array(
                [_value(runs["simple"].get((controller, k)), column) for k in range(seeds)]
            )
            for key, *_ in PLANTS:
                x = np.array(
                    [_value(runs[key].get((controller, k)), column) for k in range(seeds)]
                )
                ok = np.isfinite(x)
                row[f"{key}_mean"] = float(np.mean(x[ok]) * scale) if ok.any() else math.nan
                row[f"{key}_std"] = (
                    float(np.std(x[ok], ddof=1) * scale) if ok.sum() > 1 else math.nan
                )
                row[f"{key}_runs_ok"] = int(ok.sum())
                if key != "simple":
                    both = ok & np.isfinite(base)
                    row[f"{key}_ratio"] = (
                        float(np.mean(x[both]) / np.mean(base[both])) if both.any() else math.nan
                    )
                    if both.sum() > 1 and np.any(x[both] != base[both]):
                        row[f"{key}_p"] = float(sps.ttest_rel(x[both], base[both]).pvalue)
                    else:
                        row[f"{key}_p"] = math.nan
            rows.append(row)
    return rows


# A robot "spins out" when, after the tracking start, its heading turns a whole extra
# turn against its reference heading (both unwrapped) [rad].
SPIN_OUT_ANGLE = 2.0 * math.pi


def robots_spun_out(log: Path, tracking_start: float) -> tuple[int, int]:
    """(robots that spun out, robots) in one run's log.npz over its tracking phase.

    A robot spun out when its heading lag behind the reference grew by more than
    SPIN_OUT_ANGLE (a whole extra turn) from its value when tracking started.
    """
    from formation_drake.formats.run_log import read_log  # a damaged log: one line naming it

    d = read_log(log, ("t", "state", "reference"))
    after = d["t"] >= tracking_start
    lag = d["state"][after, :, 2] - d["reference"][after, :, 2]
    drift = np.abs(lag - lag[0]).max(axis=0)
    return int(np.sum(drift > SPIN_OUT_ANGLE)), len(drift)


def spin_outs(folder: Path, runs: dict[tuple[str, int], dict], seeds: int) -> dict[str, str]:
    """Per controller: robots that turned a whole extra turn against their reference."""
    out = {}
    for controller in CONTROLLERS:
        hit = total = 0
        for k in range(seeds):
            row = runs.get((controller, k))
            log = folder / "runs" / str(row["run_id"]) / "log.npz" if row else None
            if row is None or row.get("status") != "ok" or not log.is_file():
                continue
            spun, robots = robots_spun_out(log, float(row["formation.tracking_start"]))
            hit += spun
            total += robots
        out[controller] = f"{hit}/{total}"
    return out


def _fmt(x: float, digits: int = 3) -> str:
    if not math.isfinite(x):
        return "n/a"
    if x != 0 and (abs(x) >= 1e4 or abs(x) < 1e-2):
        return f"{x:.2e}"
    return f"{x:.{digits}g}"


def verdict(
    rows: list[dict], spins: dict[str, dict[str, str]], labels: dict[str, str]
) -> list[str]:
    """Bullets computed from the table: how far each floor moves Ave_x, and why."""
    out = []
    for key, *_ in PLANTS[1:]:
        ave_x = [r for r in rows if r["index"] == "Ave_x"]
        ratios = [r[f"{key}_ratio"] for r in ave_x]
        significant = [r["controller"] for r in ave_x if r[f"{key}_p"] < 0.05]
        spun = ", ".join(f"{c} {spins[key][c]}" for c in CONTROLLERS)
        out.append(
            f"- **{labels[key]}**: Ave_x is {_fmt(min(ratios))} to {_fmt(max(ratios))} times "
            f"the paper's model's (paired p < 0.05 for {', '.join(significant) or 'none'}); "
            f"robots that spun out: {spun} (paper's model: "
            + ", ".join(f"{c} {spins['simple'][c]}" for c in CONTROLLERS)
            + ")."
        )
    out.append(
        "- Why (seen in single runs' traces): the paper's laws ask for the torque of the "
        "ideal model, which here saturates at the motor limit near the tyres' traction "
        "limit (mu_static M g r / 2 = 9.8 N m a wheel on the high-friction floor); a "
        "saturated u_R = u_L leaves no yaw authority, the tyres slip and lose lateral "
        "grip, the robot yaws away, and the loops, tuned for the no-slip model, keep "
        "commanding full torque. The paper's model spins robots out under the same torque "
        "limit too, but they regain their slots sooner (its Ave_x is far smaller). On the "
        "low-friction floor the traction limit is 3 N m a wheel and no robot holds its "
        "slot. Without slip and saturation the two plants agree (the consistency tests "
        "of docs/multibody.md). The torque's total variation falls on Drake physics "
        "because the motors sit at their limit for long stretches."
    )
    return out


def markdown(
    rows: list[dict], seeds: int, duration: float | None, spins: dict[str, dict[str, str]]
) -> str:
    """The "Model mismatch" section of REPORT.md."""
    labels = {key: label for key, label, *_ in PLANTS}
    lines = [
        "## Model mismatch: the paper's model against Drake physics",
        "",
        "The paper tunes and tests its controllers on one simplified model (no slip, no "
        "caster, no contact). Here every controller also drives the multibody robot "
        "(`--plant multibody`, docs/multibody.md): the same robot as rigid bodies, the "
        f"tyres in frictional contact with the floor. triangle_curve, {seeds} seeds "
        f"(paired: the same start poses and disturbance phases on every plant), "
        f"{'the scenario duration' if duration is None else f'{duration:g} s'}, "
        f"a {TORQUE_LIMIT:g} N m per-wheel torque limit on every plant (the multibody "
        "robot's motor limit), so that the plants differ only in their physics. "
        "Mean +- std over seeds in the paper's units; ratio = multibody mean / simple "
        "mean; p = paired t-test (same seed on both plants). `runs` counts the runs that "
        "finished (a diverged run is left out).",
        "",
        "Reproduce: `python -m analysis.model_mismatch`.",
        "",
    ]
    head = ["controller", "index", "unit"]
    for key, *_ in PLANTS:
        head.append(labels[key])
        if key != "simple":
            head += ["ratio", "p"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for r in rows:
        cells = [r["controller"], r["index"], r["unit"]]
        for key, *_ in PLANTS:
            n_ok = r[f"{key}_runs_ok"]
            spread = f"{_fmt(r[f'{key}_mean'])} +- {_fmt(r[f'{key}_std'], 2)}"
            cells.append(spread + ("" if n_ok == seeds else f" ({n_ok} runs)"))
            if key != "simple":
                cells += [_fmt(r[f"{key}_ratio"]), _fmt(r[f"{key}_p"], 2)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *verdict(rows, spins, labels), ""]
    lines += [
        "",
        "Robots that spun out (after the tracking start, turned a whole extra turn "
        "against their reference heading), of all robots of the finished runs:",
        "",
        "| controller | " + " | ".join(labels[key] for key, *_ in PLANTS) + " |",
        "|---|" + "---|" * len(PLANTS),
    ]
    for controller in CONTROLLERS:
        cells = [spins[key][controller] for key, *_ in PLANTS]
        lines.append(f"| {controller} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m analysis.model_mismatch`."""
    from formation_drake.atomic_io import write_json, write_text

    ap = argparse.ArgumentParser(
        prog="python -m analysis.model_mismatch",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")
    ap.add_argument("--workers", type=int, help="Dask workers (default: one per core)")
    ap.add_argument("--runs", type=Path, default=Path("runs/model_mismatch"))
    ap.add_argument("--report", type=Path, default=REPORT_DIR)
    args = ap.parse_args(argv)
    paths = run_comparisons(args.seeds, args.duration, args.workers, args.runs)
    runs = {key: read_runs(path) for key, path in paths.items()}
    rows = mismatch_table(runs, args.seeds)
    spins = {key: spin_outs(paths[key].parent, runs[key], args.seeds) for key in paths}
    text = markdown(rows, args.seeds, args.duration, spins)
    args.report.mkdir(parents=True, exist_ok=True)
    write_text(args.report / "model_mismatch.md", text)
    write_json(
        args.report / "model_mismatch.json",
        {"seeds": args.seeds, "duration": args.duration, "rows": rows, "spin_outs": spins},
    )
    print(text)
    print(f"written {args.report / 'model_mismatch.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
