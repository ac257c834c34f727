"""The metrics table printed by `run`: per robot f1..fN and their mean f (Table 2 layout).

Two blocks: the indices, whose f is the mean of f1..fN ("f (robot mean)"), then the
settling times, whose f is the settling time of the robot-averaged error ("f (of the
mean error)", the paper's Fig. 8), which is not the mean of f1..fN. Both are laid out
by `formation_drake.formats.text_tables.terminal_table`, whose escaped cells keep a row name
such as ``Ave |v_c - v|`` in one column.
"""

from __future__ import annotations

import math

from formation_drake.evaluation.metrics import (
    DISPLAY,
    F_OF_MEAN_ERROR,
    F_ROBOT_MEAN,
    OF_MEAN_ERROR,
)
from formation_drake.formats.text_tables import terminal_table

MAX_COLUMNS = 6  # beyond this many robots, print min / max over robots instead


def _fmt(x: float) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    if x == 0:
        return "0"
    if abs(x) >= 1000 or abs(x) < 0.01:
        return f"{x:.3g}"
    return f"{x:.3f}".rstrip("0").rstrip(".") if abs(x) < 100 else f"{x:.1f}"


def si_text(value: float, unit: str) -> str:
    """A value in SI with its unit; a unit of 1 is written as "(fraction)"."""
    return f"{_fmt(value)} (fraction)" if unit == "1" else f"{_fmt(value)} {unit}"


def metrics_table(metrics: dict, title: str = "") -> str:
    """Format a run's metrics: paper units per detection point, and the mean in SI."""
    per, mean = metrics.get("per_robot", {}), metrics.get("mean", {})
    if not per:
        return "no tracking phase in the simulated time: no metrics"
    n = len(next(iter(per.values())))
    wide = n > MAX_COLUMNS
    cols = ["min over robots", "max over robots"] if wide else [f"f{i + 1}" for i in range(n)]
    groups: dict[bool, list[list[str]]] = {False: [], True: []}
    for d in DISPLAY:
        if d.name not in per:
            continue
        vals = per[d.name]
        shown = [min(vals), max(vals)] if wide else vals
        m = mean.get(d.name, float("nan"))
        groups[d.name in OF_MEAN_ERROR].append(
            [
                d.label,
                d.paper_unit,
                *[_fmt(v * d.scale) for v in shown],
                _fmt(m * d.scale),
                si_text(m, d.unit),
            ]
        )
    form = metrics.get("formation", {})
    out = [title] if title else []
    for of_mean_error, rows in groups.items():
        if rows:
            f_col = F_OF_MEAN_ERROR if of_mean_error else F_ROBOT_MEAN
            name = "Settling time" if of_mean_error else "Index"
            if of_mean_error:
                out.append("")
            out += terminal_table([name, "Paper unit", *cols, f_col, "f in SI units"], rows)
    steady = metrics.get("steady")
    if steady:
        shown = [d for d in DISPLAY if d.name in steady and d.name not in ("tv_torque",)]
        out.append(
            f"steady state (from t = {_fmt(form.get('steady_from', float('nan')))} s), "
            "f in paper units: "
            + ", ".join(
                f"{d.label} {_fmt(steady[d.name] * d.scale)} {d.paper_unit}" for d in shown[:6]
            )
        )
    out.append(
        f"min robot distance, tracking: {_fmt(form.get('min_distance', float('nan')))} m; "
        f"tracking from t = {_fmt(form.get('tracking_start', 0.0))} s for "
        f"{_fmt(form.get('duration', float('nan')))} s"
    )
    return "\n".join(out)
