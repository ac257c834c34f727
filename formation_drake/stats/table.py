"""The rows of the paper's Table-2-style comparison table (Sec. 4, Tables 2 and 3).

Input of `comparison_table`: ``results[controller] = [run_0, run_1, ...]`` over seeds,
each run ``{"per_robot": {metric: [f1, ..., fN]}, "mean": {metric: f}, "seed": k}``.
Rows f1..fN compare the per-robot values (the paper's detection points); row f compares
the runs' "mean" entries. Runs are paired by their "seed" (by position where runs carry
no seed). A metric missing from a run (or a None/NaN value) is skipped for that run.

By default (``test="paired"``) each controller is compared with one reference on the
per-seed differences; ``test="welch"`` replaces the paired test by Welch's test on the
two samples, with no Wilcoxon column then (the tests: `formation_drake.stats.inference`).
Holm's correction runs over the family of the table's tests at detection point f (every
index x every controller but the reference).

Rows are flat dicts in SI units, so that CSV and JSON need no nesting:
``metric, label, unit, paper_unit, scale, point, reference``, then per controller ``c``:
``c.mean, c.std, c.n`` and, for every controller but the reference, the test against it:
``c.t, c.dof, c.p`` (p of the chosen test), ``c.diff, c.ci_low, c.ci_high`` (difference
c - reference and its 95 % CI), ``c.ratio``, ``c.p_wilcoxon`` (paired only),
``c.p_holm`` (NaN outside the family), ``c.n_pairs``, ``c.sd_diff``, ``c.mde`` (the
difference detectable with 80 % power), ``c.seeds_10pct`` (seeds for 10 %), ``c.note``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from scipy import stats as _sps

from formation_drake.stats.inference import (
    EFFECT,
    TESTS,
    _finite,
    _ratio,
    describe,
    detectable_difference,
    holm,
    paired,
    seeds_needed,
    welch,
)


@dataclass(frozen=True)
class MetricSpec:
    """How one metric is named and shown in a table.

    Example: ``MetricSpec("ave_x", "Ave_x", "m", 1e3, "10^-3 m")`` shows 0.0046 m as 4.6.
    """

    # Key of the metric in the run dicts.
    name: str
    # Label in the table's Target column (the paper's name).
    label: str
    # SI unit of the stored values.
    unit: str
    # Factor from SI to the paper's unit: shown value = SI value * scale.
    scale: float = 1.0
    # The paper's unit of the shown value; "" means the SI unit.
    paper_unit: str = ""


def _seed_of(run: Mapping[str, Any], k: int) -> Any:
    return run.get("seed", k)


def _samples(runs: Sequence[Mapping[str, Any]], metric: str, point: int | None) -> list[Any]:
    """Values of one metric over runs: per-robot entry ``point`` or, if None, the mean."""
    out = []
    for run in runs:
        if point is None:
            value = (run.get("mean") or {}).get(metric)
            if value is not None:
                out.append(value)
        else:
            values = (run.get("per_robot") or {}).get(metric)
            if values is not None and len(values) > point and values[point] is not None:
                out.append(values[point])
    return out


def _by_seed(runs: Sequence[Mapping[str, Any]], metric: str, point: int | None) -> dict[Any, Any]:
    """seed -> value of one metric (per-robot entry ``point`` or, if None, the mean)."""
    out: dict[Any, Any] = {}
    for k, run in enumerate(runs):
        vals = _samples([run], metric, point)
        if vals:
            out[_seed_of(run, k)] = vals[0]
    return out


def comparison_table(
    results: Mapping[str, Sequence[Mapping[str, Any]]],
    specs: Sequence[MetricSpec],
    reference: str | None = None,
    test: str = "paired",
) -> list[dict[str, Any]]:
    """Rows of the comparison table: per metric, detection points f1..fN and f.

    Args:
        results: controller name -> list over seeds of run metric dicts (with "seed").
        specs: the metrics to tabulate, in order.
        reference: the controller every other one is tested against (default: first).
        test: "paired" (paired t-test, t interval and Wilcoxon on the per-seed
            differences) or "welch" (Welch's unpaired t-test); see the module docstring.

    Returns:
        One flat dict per (metric, detection point); see the module docstring. Metrics
        with no value in any run are left out. ``c.p_holm`` holds Holm's adjustment of
        ``c.p`` over the family of every f row and controller; NaN on the f1..fN rows.

    Raises:
        ValueError: no controllers, ``reference`` is not one of them, or unknown `test`.
    """
    controllers = list(results)
    if not controllers:
        raise ValueError("comparison_table needs at least one controller")
    if test not in TESTS:
        raise ValueError(f"unknown test {test!r} (known: {', '.join(TESTS)})")
    ref = controllers[0] if reference is None else reference
    if ref not in results:
        raise ValueError(f"reference controller {ref!r} is not among {controllers}")
    rows: list[dict[str, Any]] = []
    for spec in specs:
        n_points = 0
        for runs in results.values():
            for run in runs:
                values = (run.get("per_robot") or {}).get(spec.name)
                if values is not None:
                    n_points = max(n_points, len(values))
        points: list[tuple[str, int | None]] = [(f"f{i + 1}", i) for i in range(n_points)]
        points.append(("f", None))
        for label, index in points:
            samples = {c: _by_seed(results[c], spec.name, index) for c in controllers}
            if not any(samples.values()):
                continue
            row: dict[str, Any] = {
                "metric": spec.name,
                "label": spec.label,
                "unit": spec.unit,
                "paper_unit": spec.paper_unit or spec.unit,
                "scale": float(spec.scale),
                "point": label,
                "reference": ref,
                "test": test,
            }
            for c in controllers:
                mean, std, n = describe(samples[c].values())
                row[f"{c}.mean"], row[f"{c}.std"], row[f"{c}.n"] = mean, std, n
            for c in controllers:
                if c != ref:
                    row.update(_test_cells(c, samples[c], samples[ref], test))
            rows.append(row)
    _apply_holm(rows, [c for c in controllers if c != ref])
    return rows


def _test_cells(c: str, mine: dict, theirs: dict, test: str) -> dict[str, Any]:
    """The ``c.*`` test cells of one row: c's values against the reference's."""
    if test == "paired":
        seeds = [s for s in mine if s in theirs]
        r = paired([mine[s] for s in seeds], [theirs[s] for s in seeds])
        ref_mean = describe([theirs[s] for s in seeds])[0]
        cells = {
            "t": r.t,
            "dof": r.dof,
            "p": r.p,
            "diff": r.diff,
            "ci_low": r.ci_low,
            "ci_high": r.ci_high,
            "ratio": r.ratio,
            "p_wilcoxon": r.p_wilcoxon,
            "n_pairs": r.n,
            "sd_diff": r.sd_diff,
            "mde": detectable_difference(r.n, r.sd_diff),
            "seeds_10pct": seeds_needed(EFFECT * ref_mean, r.sd_diff),
            "note": r.note,
        }
    else:
        w = welch(list(mine.values()), list(theirs.values()))
        lo = hi = math.nan
        sd = math.nan
        if math.isfinite(w.dof):
            va, _ = _finite(mine.values())
            vb, _ = _finite(theirs.values())
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ci = _sps.ttest_ind(va, vb, equal_var=False).confidence_interval(0.95)
            lo, hi = float(ci.low), float(ci.high)
        if w.n_a >= 2 and w.n_b >= 2:
            sd = math.sqrt((w.std_a**2 + w.std_b**2) / 2.0)
        n = min(w.n_a, w.n_b)
        cells = {
            "t": w.t,
            "dof": w.dof,
            "p": w.p,
            "diff": w.mean_a - w.mean_b,
            "ci_low": lo,
            "ci_high": hi,
            "ratio": _ratio(w.mean_a, w.mean_b),
            "n_pairs": n,
            "sd_diff": sd,
            "mde": detectable_difference(n, sd, paired_design=False),
            "seeds_10pct": seeds_needed(EFFECT * w.mean_b, sd, paired_design=False),
            "note": w.note,
        }
    cells["p_holm"] = math.nan
    return {f"{c}.{k}": v for k, v in cells.items()}


def _apply_holm(rows: list[dict[str, Any]], others: Sequence[str]) -> None:
    """Holm over the family: every f row x every controller but the reference."""
    family = [(row, c) for row in rows if row["point"] == "f" for c in others]
    adjusted = holm([row.get(f"{c}.p", math.nan) for row, c in family])
    for (row, c), value in zip(family, adjusted, strict=True):
        row[f"{c}.p_holm"] = value


def family_size(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]) -> int:
    """How many tests Holm's correction of the table counts (finite p at the f rows)."""
    ref = rows[0]["reference"] if rows else ""
    return sum(
        1
        for row in rows
        if row["point"] == "f"
        for c in controllers
        if c != ref and math.isfinite(row.get(f"{c}.p", math.nan))
    )
