"""Tables and figures of a paired controller comparison (Table 2/3, Fig. 8-11; docs/comparison.md).

Pure given the batch rows and the logs: no simulation here. `compare` (and
`analysis/reproduce.py`) run the paired batch, then call `write_comparison`, which
writes, with an optional file-name prefix:

* ``comparison.md``, ``comparison.csv``, ``comparison.json``: the Table-2-style table
  (per robot f1..fN and their mean f, paper units, mean ± std over seeds) and the paired
  statistics of every controller against the first (difference with 95 % CI, ratio,
  paired t and Wilcoxon p, Holm's correction, power; or Welch) from
  `formation_drake.stats`;
* ``velocity_errors.png``: the robot-averaged velocity errors of the first seed, one curve per
  controller (Fig. 8 and 9 in one picture);
* ``position_indices.png``: bars of Ave_x, Ave_y, Ave_theta and their combination with
  the spread over seeds (the position side of Table 2 and Fig. 11);
* ``velocity_indices.png``: bars of Ave_v, Ave_w and the combined indices (Fig. 10, 11);
* ``chattering.png``: torque total variation and >5 Hz energy share per controller, and
  a window of the first seed's wheel torque.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation_drake import colours  # noqa: E402
from formation_drake.atomic_io import write_text  # noqa: E402
from formation_drake.evaluation.metrics import DISPLAY  # noqa: E402
from formation_drake.evaluation.safety import safety_markdown  # noqa: E402
from formation_drake.report.figure_file import save_figure  # noqa: E402
from formation_drake.report.figures import (  # noqa: E402
    DPI,
    mean_velocity_errors,
    plot_velocity_errors,
)
from formation_drake.stats import (  # noqa: E402
    SIGNIFICANCE,
    MetricSpec,
    comparison_table,
    table_markdown,
    write_table_csv,
    write_table_json,
)

# The rows of the comparison table, in order: Table 2 (position), then the velocity
# indices of Fig. 10/11, the speed loops' velocity-command errors (for every block that
# outputs velocity commands; a row is left out where no run has them), the settling
# times of Fig. 8, and chattering.
TABLE_METRICS = (
    "ave_x",
    "ave_y",
    "ave_theta",
    "ave_c_pos",
    "ave_v",
    "ave_w",
    "ave_c_vel",
    "ave_c",
    "ave_sv",
    "ave_sw",
    "settle_v",
    "settle_w",
    "tv_torque",
    "hf_share",
)
POSITION_INDICES = ("ave_x", "ave_y", "ave_theta", "ave_c_pos")
VELOCITY_INDICES = ("ave_v", "ave_w", "ave_c_vel", "ave_c")
CHATTERING_INDICES = ("tv_torque", "hf_share")
# The index bars' panels a row, and each panel's size [in].
INDEX_COLUMNS = 2
INDEX_PANEL = (5.0, 2.9)
# Length of the torque window drawn in chattering.png [s].
TORQUE_WINDOW = 0.25

_DISPLAY = {d.name: d for d in DISPLAY}


def metric_specs(names: Sequence[str] = TABLE_METRICS) -> list[MetricSpec]:
    """`MetricSpec`s in the paper's units from `metrics.DISPLAY`, for the named metrics."""
    out = []
    for name in names:
        d = _DISPLAY[name]
        out.append(MetricSpec(d.name, d.label, d.unit, d.scale, d.paper_unit))
    return out


def results_by_controller(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]
) -> dict[str, list[dict]]:
    """controller -> metric dicts of its ok runs, in seed order (`stats.comparison_table` input).

    Args:
        rows: batch table rows (`formation_drake.batch.run_one`); failed rows are skipped.
        controllers: the controllers, in table column order.
    """
    from formation_drake.batch import STATUS_OK, row_to_metrics

    out: dict[str, list[dict]] = {c: [] for c in controllers}
    ok = [r for r in rows if r.get("status") == STATUS_OK and r.get("controller") in out]
    for row in sorted(ok, key=lambda r: int(r["seed"])):
        run = row_to_metrics(dict(row))
        run["seed"] = int(row["seed"])  # what pairs the runs of two controllers
        out[row["controller"]].append(run)
    return out


def failures(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per failed run (crashed, diverged or failed its verdict; docs/failures.md
    "What counts as a failed run"): controller, seed, how and why (`verdict.failure_lines`)."""
    from formation_drake.evaluation.verdict import failure_lines

    return failure_lines([dict(r) for r in rows])


def comparison_rows(
    results: Mapping[str, Sequence[Mapping[str, Any]]],
    metrics: Sequence[str] = TABLE_METRICS,
    reference: str | None = None,
    test: str = "paired",
) -> list[dict[str, Any]]:
    """The table rows (SI values; `stats.comparison_table`) of the named metrics."""
    return comparison_table(results, metric_specs(metrics), reference=reference, test=test)


def row_of(rows: Sequence[Mapping[str, Any]], metric: str, point: str = "f") -> dict | None:
    """The table row of `metric` at detection point `point` ("f1", ..., "f"), or None."""
    for row in rows:
        if row["metric"] == metric and row["point"] == point:
            return dict(row)
    return None


def index_values(
    rows: Sequence[Mapping[str, Any]], controller: str, metric: str
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(points f1..fN, f), means and stds of one controller's metric, in SI units."""
    sel = [r for r in rows if r["metric"] == metric]
    points = [r["point"] for r in sel]
    mean = np.array([r.get(f"{controller}.mean", math.nan) for r in sel], dtype=float)
    std = np.array([r.get(f"{controller}.std", math.nan) for r in sel], dtype=float)
    return points, mean, std


# ---------------------------------------------------------------------------------- text


def comparison_markdown(
    rows: Sequence[Mapping[str, Any]],
    controllers: Sequence[str],
    title: str,
    settings: Sequence[str] = (),
    failed: Sequence[str] = (),
) -> str:
    """comparison.md: title, the settings as a list, the table, the failed runs."""
    lines = [f"# {title}", ""]
    if settings:
        lines += [f"- {s}" for s in settings] + [""]
    lines.append(table_markdown(rows, controllers).rstrip("\n"))
    if any(r["metric"].startswith("settle_") for r in rows):
        lines += [
            "",
            "Settling times: n/a where the error never stayed inside the band "
            "(metrics.settle_band) before the run ended; such runs are left out of the "
            "mean, so compare the n of those rows in comparison.csv.",
        ]
    if failed:
        lines += [
            "",
            f"Failed runs ({len(failed)}; a run that crashed or diverged is left out of "
            "the table, one that failed its verdict is in it):",
            "",
        ]
        lines += [f"- {f}" for f in failed]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------- figures


def plot_index_bars_spread(
    rows: Sequence[Mapping[str, Any]],
    controllers: Sequence[str],
    metrics: Sequence[str],
    path: str | Path,
    title: str,
) -> Path:
    """Grouped bars per detection point, mean ± std over seeds; * marks p (Holm) < 0.05.

    The bars of Fig. 10/11 in the paper's units, with the spread the paper does not show;
    a star above a bar at f means its test against the reference controller (the table's
    first) gives a Holm-corrected p < 0.05 (the table's family); the per-robot bars get
    no star.
    """
    metrics = [m for m in metrics if any(r["metric"] == m for r in rows)]
    # Two panels a row, so that the figure is about as wide as the page that shows it
    # and its texts stay readable there (docs/visualization.md, "Text in figures").
    cols = min(max(len(metrics), 1), INDEX_COLUMNS)
    nrows = -(-max(len(metrics), 1) // cols)
    fig, axes = plt.subplots(
        nrows, cols, figsize=(INDEX_PANEL[0] * cols, INDEX_PANEL[1] * nrows), squeeze=False
    )
    for ax in axes.ravel()[len(metrics) :]:
        ax.set_axis_off()
    width = 0.8 / max(len(controllers), 1)
    for ax, name in zip(axes.ravel(), metrics, strict=False):
        d = _DISPLAY[name]
        points: list[str] = []
        for k, c in enumerate(controllers):
            points, mean, std = index_values(rows, c, name)
            xs = np.arange(len(points)) + (k - (len(controllers) - 1) / 2) * width
            ax.bar(
                xs,
                mean * d.scale,
                width,
                yerr=np.nan_to_num(std * d.scale),
                capsize=2,
                color=colours.controller_colour(k),
                ecolor=colours.BOUND,
                label=c,
            )
            for x, r, m, s in zip(
                xs, [r for r in rows if r["metric"] == name], mean, std, strict=True
            ):
                p = r.get(f"{c}.p_holm", math.nan)
                if p is not None and math.isfinite(p) and p < SIGNIFICANCE:
                    top = (m + (s if math.isfinite(s) else 0.0)) * d.scale
                    ax.annotate("*", (x, top), ha="center", va="bottom", fontsize=9)
        ax.set_xticks(np.arange(len(points)), points)
        # Two lines: a long index name and unit stays within its panel's height.
        ax.set_ylabel(f"{d.label}\n[{d.paper_unit}]")
        ax.set_xlabel("detection point")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, dpi=DPI, close=True)


def plot_chattering(
    rows: Sequence[Mapping[str, Any]],
    controllers: Sequence[str],
    logs: Mapping[str, Mapping[str, np.ndarray]],
    path: str | Path,
    title: str,
    seed: int = 0,
) -> Path:
    """Torque total variation and >5 Hz share (mean ± std over seeds), and one run's torque.

    Args:
        rows: the comparison table rows (must hold tv_torque and hf_share at point f).
        controllers: bar order.
        logs: controller -> logs of the first seed (t_control, torque); may be empty.
        seed: that seed, for the axis label.
    """
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.9))
    colors = list(colours.CONTROLLER_PALETTE)
    xs = np.arange(len(controllers))
    for ax, name in zip(axes[:2], CHATTERING_INDICES, strict=True):
        d = _DISPLAY[name]
        row = row_of(rows, name) or {}
        mean = np.array([row.get(f"{c}.mean", math.nan) for c in controllers]) * d.scale
        std = np.array([row.get(f"{c}.std", math.nan) for c in controllers]) * d.scale
        ax.bar(
            xs,
            mean,
            0.6,
            yerr=np.nan_to_num(std),
            capsize=3,
            ecolor=colours.BOUND,
            color=[colors[k % len(colors)] for k in range(len(controllers))],
        )
        ax.set_xticks(xs, controllers)
        ax.set_ylabel(f"{d.label} [{d.paper_unit}]")
        ax.set_xlabel("controller (f: mean over robots, ± std over seeds)")
        ax.grid(True, axis="y", alpha=0.3)
    ax = axes[2]
    for k, c in enumerate(controllers):
        lg = logs.get(c)
        if lg is None:
            continue
        t, u = np.asarray(lg["t_control"]), np.asarray(lg["torque"])
        keep = t >= t[-1] - TORQUE_WINDOW
        ax.plot(t[keep], u[keep, 0], lw=0.8, color=colors[k % len(colors)], label=c)
    ax.set_xlabel(f"time [s] (last {TORQUE_WINDOW:.2f} s of seed {seed})")
    ax.set_ylabel("right-wheel torque of f1 [N m]")
    ax.grid(True, alpha=0.3)
    if logs:
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, dpi=DPI, close=True)


def velocity_error_peaks(
    logs: Mapping[str, np.ndarray], tracking_start: float, after: float = 0.0
) -> tuple[float, float]:
    """Max over the tracking phase of the robot-averaged |v_d - v| and |w_d - w| (Fig. 8/9).

    Args:
        logs: one run's logs (t, state, reference).
        tracking_start: end of the initialization [s].
        after: seconds after the tracking start to skip.
    """
    ev, ew = mean_velocity_errors(dict(logs))
    keep = np.asarray(logs["t"]) >= tracking_start + after - 1e-12
    if not np.any(keep):
        return math.nan, math.nan
    return float(ev[keep].max()), float(ew[keep].max())


# --------------------------------------------------------------------------------- files


@dataclass
class ComparisonFiles:
    """What `write_comparison` produced."""

    rows: list[dict[str, Any]]
    markdown: str
    paths: dict[str, Path] = field(default_factory=dict)


def write_comparison(
    out_dir: str | Path,
    results: Mapping[str, Sequence[Mapping[str, Any]]],
    controllers: Sequence[str],
    logs: Mapping[str, Mapping[str, np.ndarray]],
    tracking_start: float,
    title: str,
    settings: Sequence[str] = (),
    failed: Sequence[str] = (),
    prefix: str = "",
    seed: int = 0,
    test: str = "paired",
) -> ComparisonFiles:
    """Write the table (md, csv, json) and the four figures of one comparison.

    Args:
        out_dir: folder for the files.
        results: controller -> metric dicts over seeds (`results_by_controller`).
        controllers: column order; the first is the reference of the t-tests.
        logs: controller -> logs of the first seed for the curves (controllers without are
            skipped).
        tracking_start: end of the initialization in that seed [s].
        title: heading of comparison.md and of the figures.
        settings: lines describing the runs (scenario, seeds, environment, ...).
        failed: lines naming failed runs.
        prefix: prepended to every file name (``triangle_curve_ideal_``).
        seed: the seed of `logs`, for the figure titles.
        test: "paired" (default) or "welch" (`stats.comparison_table`).
    """
    out = Path(out_dir)
    rows = comparison_rows(results, reference=controllers[0], test=test)
    md = comparison_markdown(rows, controllers, title, settings, failed)
    md += "\n" + safety_markdown(results, list(controllers))
    paths = {
        "md": out / f"{prefix}comparison.md",
        "csv": out / f"{prefix}comparison.csv",
        "json": out / f"{prefix}comparison.json",
        "velocity_errors": out / f"{prefix}velocity_errors.png",
        "position_indices": out / f"{prefix}position_indices.png",
        "velocity_indices": out / f"{prefix}velocity_indices.png",
        "chattering": out / f"{prefix}chattering.png",
    }
    write_text(paths["md"], md)
    write_table_csv(rows, paths["csv"])
    write_table_json(rows, paths["json"])
    # Runs that ended before the tracking phase have no curve to draw.
    curves = {
        c: dict(logs[c])
        for c in controllers
        if c in logs and np.asarray(logs[c]["t"])[-1] > tracking_start
    }
    settle = {}
    for c in curves:
        seed0 = results[c][0]["mean"] if results.get(c) else {}
        settle[c] = (seed0.get("settle_v", math.nan), seed0.get("settle_w", math.nan))
    if curves:
        plot_velocity_errors(
            curves,
            tracking_start,
            paths["velocity_errors"],
            settle=settle,
            title=f"{title}: average velocity errors, seed {seed} (Fig. 8, 9)",
        )
    else:
        paths.pop("velocity_errors")
    plot_index_bars_spread(
        rows,
        controllers,
        POSITION_INDICES,
        paths["position_indices"],
        f"{title}: position indices (Table 2, Fig. 11)",
    )
    plot_index_bars_spread(
        rows,
        controllers,
        VELOCITY_INDICES,
        paths["velocity_indices"],
        f"{title}: velocity and combined indices (Fig. 10, 11)",
    )
    plot_chattering(
        rows, controllers, curves, paths["chattering"], f"{title}: chattering", seed=seed
    )
    return ComparisonFiles(rows=rows, markdown=md, paths=paths)


# ------------------------------------------------------------------------------- the page

# What each figure of a comparison shows and how to read it, by file name (no prefix).
FIGURE_CAPTIONS = {
    "velocity_indices.png": "Which controller tracks better: bars of Ave_v, Ave_w and the "
    "combined indices per detection point f1..fN and their mean f (lower is better), one "
    "colour per controller (not the robots' colours); a bar is the mean over seeds, its "
    "grey error bar ± one standard deviation over seeds; a * above a bar at f marks a "
    "Holm-corrected p < 0.05 against the first controller (paper Fig. 10, 11).",
    "position_indices.png": "Position side: bars of Ave_x, Ave_y, Ave_theta and Ave_c "
    "(position) per detection point, mean ± std over seeds, * as above (Table 2, Fig. 11).",
    "velocity_errors.png": "The robot-averaged |v_d - v| and |w_d - w| of the first seed, "
    "one curve per controller on a log axis, against the time since tracking started; a "
    "dashed vertical line in the controller's colour marks when its error settled "
    "(paper Fig. 8, 9).",
    "chattering.png": "Chattering: the wheel torques' total variation and their energy "
    "share above 5 Hz (f: mean over robots; bars mean ± std over seeds, lower is "
    "smoother), and the last 0.25 s of robot f1's right-wheel torque in the first seed.",
}
# The figures of a comparison page, the one that answers "which is better" first.
PAGE_FIGURES = (
    "velocity_indices.png",
    "position_indices.png",
    "velocity_errors.png",
    "chattering.png",
)
# The index the verdict line names: the first of these in the table (the paper's
# combined index first).
VERDICT_METRICS = ("ave_c", "ave_c_pos", "ave_c_vel", "ave_x", "ave_v")


def comparison_verdict(
    rows: Sequence[Mapping[str, Any]],
    controllers: Sequence[str],
    num_runs: int,
    failed: Sequence[str] = (),
) -> str:
    """One line: how many runs were ok, each controller's combined index at f (mean ±
    std over seeds, paper units; the first of VERDICT_METRICS in the table) and whether
    it differs from the first controller.

    Args:
        rows: the comparison table rows (`comparison_rows`).
        controllers: the controllers, the first the reference.
        num_runs: how many runs the comparison asked for.
        failed: lines naming the failed runs.
    """
    ok = num_runs - len(failed)
    parts = [f"{ok} of {num_runs} runs ok" + (f", {len(failed)} failed" if failed else "")]
    name = next((m for m in VERDICT_METRICS if row_of(rows, m) is not None), None)
    row = row_of(rows, name) if name else None
    if row is not None:
        d = _DISPLAY[name]

        def num(v: object) -> str:
            v = float("nan") if v is None else float(v)
            return f"{v * d.scale:.3g}" if math.isfinite(v) else "n/a"

        values = ", ".join(
            f"{c} {num(row.get(f'{c}.mean'))} ± {num(row.get(f'{c}.std'))}" for c in controllers
        )
        parts.append(f"{d.label} at f [{d.paper_unit}], lower is better: {values}")
        ref = controllers[0]
        for c in controllers[1:]:
            p = row.get(f"{c}.p_holm")
            if p is None or not math.isfinite(float(p)):
                parts.append(f"{c} vs {ref}: no test")
                continue
            sig = "differs" if float(p) < SIGNIFICANCE else "no significant difference"
            parts.append(f"{c} vs {ref}: {sig} (p Holm = {float(p):.2g})")
    return "; ".join(parts) + "."


def comparison_outcome(num_runs: int, failed: Sequence[str] = ()) -> str:
    """The comparison's outcome for its title: "all 8 runs ok" or "2 of 8 runs FAILED".

    Args:
        num_runs: how many runs the comparison asked for.
        failed: lines naming the failed runs (`failures`).
    """
    if failed:
        return f"{len(failed)} of {num_runs} runs FAILED"
    return f"all {num_runs} runs ok"


def run_folder_name(controller: str, seed: int) -> str:
    """The readable name of one run's folder in a comparison: ``<label>-seed<k>``."""
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in Path(controller).stem)
    return f"{safe}-seed{int(seed)}"


def name_run_folders(
    log_dir: str | Path, runs: Sequence[tuple[str, str, int]]
) -> list[tuple[str, str]]:
    """Give each run's folder under `log_dir` its readable name (`run_folder_name`).

    The folder a batch writes is named by the run's id (a hash, which lets a rerun skip
    finished runs); beside it goes a symbolic link ``<label>-seed<k>`` to it (a copy of
    its log.npz where links are not allowed).

    Args:
        log_dir: the comparison's runs folder.
        runs: (run_id, controller label, seed) of every run.

    Returns:
        (name, path relative to the comparison folder) of each run that has a folder.
    """
    import shutil

    log_dir = Path(log_dir)
    out = []
    for run_id, label, seed in runs:
        target = log_dir / run_id
        if not target.is_dir():
            continue
        name = run_folder_name(label, seed)
        link = log_dir / name
        if link.is_symlink() or link.is_file():
            link.unlink()
        if not link.exists():
            try:
                link.symlink_to(run_id, target_is_directory=True)
            except OSError:
                link.mkdir()
                for f in target.iterdir():
                    shutil.copy2(f, link / f.name)
        out.append((name, f"{log_dir.name}/{name}"))
    return out
