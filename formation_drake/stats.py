"""Statistics of paired A/B comparisons and the paper's Table-2-style tables (SPEC 1, 9).

The paper (Sec. 4, Tables 2 and 3) marks "P < 0.05" from a t-test between its
controller and the F algorithm. Here every controller is run on the same seeds, and seed
k is the same experiment for all of them (start, disturbance phases, sensor noise), so
the design is paired. By default (``test="paired"``) each controller is compared with
one reference on the per-seed differences d_k = x_k - ref_k (docs/comparison.md):

* the mean paired difference with its 95 % t confidence interval
  (`scipy.stats.ttest_rel(...).confidence_interval()`),
* the ratio of the means (controller / reference, over the paired seeds),
* the paired t-test p-value (`scipy.stats.ttest_rel`) and the Wilcoxon signed-rank
  p-value (`scipy.stats.wilcoxon`, exact for small samples),
* Holm's step-down correction of the paired t p-values over the family of the table's
  tests at detection point f (every index x every controller but the reference),
* a power note: the smallest difference K seeds detect (80 % power, two-sided 0.05)
  and the seeds needed for a difference of 10 % of the reference mean, from the
  observed standard deviation of the differences (noncentral t, `scipy.stats.nct`).

``test="welch"`` replaces the paired test by Welch's unequal-variance t-test
(`scipy.stats.ttest_ind(equal_var=False)`) on the two samples, its confidence interval
and two-sample power; there is no Wilcoxon column then.

Input of `comparison_table`: ``results[controller] = [run_0, run_1, ...]`` over seeds,
each run ``{"per_robot": {metric: [f1, ..., fN]}, "mean": {metric: f}, "seed": k}``.
Rows f1..fN compare the per-robot values (the paper's detection points); row f compares
the runs' "mean" entries. Runs are paired by their "seed" (by position where runs carry
no seed). A metric missing from a run (or a None/NaN value) is skipped for that run.

Rows are flat dicts in SI units, so that CSV and JSON need no nesting:
``metric, label, unit, paper_unit, scale, point, reference``, then per controller ``c``:
``c.mean, c.std, c.n`` and, for every controller but the reference, the test against it:
``c.t, c.dof, c.p`` (p of the chosen test), ``c.diff, c.ci_low, c.ci_high`` (difference
c - reference and its 95 % CI), ``c.ratio``, ``c.p_wilcoxon`` (paired only),
``c.p_holm`` (NaN outside the family), ``c.n_pairs``, ``c.sd_diff``, ``c.mde`` (the
difference detectable with 80 % power), ``c.seeds_10pct`` (seeds for 10 %), ``c.note``.

Degenerate samples (documented choice, never an exception):
- fewer than 2 finite values (pairs) in either sample: t = dof = p = NaN, with a note;
- zero spread (both samples constant for Welch, constant differences for the paired
  test): equal means give t = 0, p = 1; different means give t = +-inf, p = 0 (the
  limit as the spread goes to 0); dof = NaN, with a note;
- all paired differences zero: Wilcoxon p = 1; non-finite values are dropped first and
  counted in the note.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy import stats as _sps

SIGNIFICANCE = 0.05
# The tests `compare --test` offers: paired (t-test and Wilcoxon on per-seed differences),
# welch (unpaired, unequal variances).
TESTS = ("paired", "welch")
# Power of the note: two-sided level, power, and the relative effect whose seed count is given.
POWER = 0.8
EFFECT = 0.10
# Seed counts beyond this are reported as "> MAX_SEEDS".
MAX_SEEDS = 10_000
_FLOAT_SUFFIXES = frozenset(
    {
        "mean",
        "std",
        "t",
        "dof",
        "p",
        "diff",
        "ci_low",
        "ci_high",
        "ratio",
        "p_wilcoxon",
        "p_holm",
        "sd_diff",
        "mde",
        "seeds_10pct",
    }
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


class WelchResult(NamedTuple):
    """Welch's t-test of sample a against sample b (two-sided)."""

    t: float  # t statistic of mean_a - mean_b
    p: float  # two-sided p-value
    dof: float  # Welch-Satterthwaite degrees of freedom
    mean_a: float
    mean_b: float
    std_a: float  # sample standard deviation (ddof = 1)
    std_b: float
    n_a: int  # number of finite values used
    n_b: int
    note: str = ""  # why the test is degenerate or what was dropped, else ""


def _finite(x: Iterable[Any]) -> tuple[np.ndarray, int]:
    """Finite float values of x and the number of dropped (None, NaN, inf) values."""
    arr = np.array([np.nan if v is None else v for v in x], dtype=np.float64).ravel()
    keep = np.isfinite(arr)
    return arr[keep], int(arr.size - keep.sum())


def describe(x: Iterable[Any]) -> tuple[float, float, int]:
    """(mean, sample std with ddof = 1, n) over the finite values; NaN where undefined."""
    v, _ = _finite(x)
    n = int(v.size)
    if n and np.ptp(v) == 0.0:
        # Exactly constant: report the value and zero spread, not rounding residue.
        return float(v[0]), (0.0 if n >= 2 else math.nan), n
    mean = float(v.mean()) if n else math.nan
    std = float(v.std(ddof=1)) if n >= 2 else math.nan
    return mean, std, n


def welch(a: Iterable[Any], b: Iterable[Any]) -> WelchResult:
    """Welch's unequal-variance t-test of a against b, robust to degenerate samples.

    Uses `scipy.stats.ttest_ind(a, b, equal_var=False)`; see the module docstring for
    n < 2, zero variance and non-finite values.

    Args:
        a: first sample (e.g. a metric over seeds for one controller).
        b: second sample (the reference controller).
    """
    va, drop_a = _finite(a)
    vb, drop_b = _finite(b)
    mean_a, std_a, n_a = describe(va)
    mean_b, std_b, n_b = describe(vb)
    notes = []
    if drop_a or drop_b:
        notes.append(f"dropped {drop_a} + {drop_b} non-finite values")
    nan = math.nan
    if n_a < 2 or n_b < 2:
        notes.append(f"n = {n_a}, {n_b}: a t-test needs at least 2 values per sample")
        return WelchResult(nan, nan, nan, mean_a, mean_b, std_a, std_b, n_a, n_b, "; ".join(notes))
    if np.ptp(va) == 0.0 and np.ptp(vb) == 0.0:
        if mean_a == mean_b:
            notes.append("both samples constant and equal: p = 1")
            t, p = 0.0, 1.0
        else:
            notes.append("both samples constant and different: p = 0")
            t, p = math.copysign(math.inf, mean_a - mean_b), 0.0
        return WelchResult(t, p, nan, mean_a, mean_b, std_a, std_b, n_a, n_b, "; ".join(notes))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = _sps.ttest_ind(va, vb, equal_var=False)
    notes.extend(str(w.message) for w in caught)
    return WelchResult(
        float(res.statistic),
        float(res.pvalue),
        float(res.df),
        mean_a,
        mean_b,
        std_a,
        std_b,
        n_a,
        n_b,
        "; ".join(notes),
    )


class PairedResult(NamedTuple):
    """Paired comparison of a against b over the same seeds (d_k = a_k - b_k)."""

    n: int  # finite pairs used
    diff: float  # mean paired difference, mean(a - b)
    ci_low: float  # 95 % t confidence interval of the mean difference
    ci_high: float
    ratio: float  # mean(a) / mean(b) over the pairs
    t: float  # paired t statistic
    dof: float  # n - 1
    p: float  # two-sided paired t-test p-value
    p_wilcoxon: float  # two-sided Wilcoxon signed-rank p-value
    sd_diff: float  # sample std of the differences (ddof = 1)
    note: str = ""


def _ratio(num: float, den: float) -> float:
    if not (math.isfinite(num) and math.isfinite(den)) or den == 0.0:
        return math.nan
    return num / den


def paired(a: Iterable[Any], b: Iterable[Any], level: float = 0.95) -> PairedResult:
    """Paired t-test, t interval and Wilcoxon signed-rank test of a against b.

    `a` and `b` are aligned (a[k] and b[k] come from seed k); a pair with a non-finite
    value on either side is dropped. Uses `scipy.stats.ttest_rel` (statistic, p-value,
    ``confidence_interval(level)``) and `scipy.stats.wilcoxon` (two-sided; zero
    differences dropped, the default "wilcox" rule); see the module docstring for
    degenerate samples.

    Args:
        a: per-seed values of one controller.
        b: per-seed values of the reference, in the same seed order.
        level: confidence level of the interval.
    """
    va = np.array([np.nan if v is None else v for v in a], dtype=np.float64).ravel()
    vb = np.array([np.nan if v is None else v for v in b], dtype=np.float64).ravel()
    if va.size != vb.size:
        raise ValueError(f"paired samples differ in length: {va.size} and {vb.size}")
    keep = np.isfinite(va) & np.isfinite(vb)
    dropped = int(va.size - keep.sum())
    va, vb = va[keep], vb[keep]
    n = int(va.size)
    notes = [f"dropped {dropped} pairs with non-finite values"] if dropped else []
    nan = math.nan
    d = va - vb
    ratio = _ratio(float(va.mean()), float(vb.mean())) if n else nan
    if n < 2:
        notes.append(f"n = {n} pairs: a paired test needs at least 2")
        diff = float(d.mean()) if n else nan
        return PairedResult(n, diff, nan, nan, ratio, nan, nan, nan, nan, nan, "; ".join(notes))
    diff, sd = float(d.mean()), float(d.std(ddof=1))
    if np.ptp(d) == 0.0:
        sd = 0.0
        diff = float(d[0])
        if diff == 0.0:
            notes.append("all differences zero: p = 1")
            return PairedResult(n, 0.0, 0.0, 0.0, ratio, 0.0, nan, 1.0, 1.0, 0.0, "; ".join(notes))
        notes.append("constant nonzero differences: p = 0")
        p_w = _wilcoxon(d, notes)
        t = math.copysign(math.inf, diff)
        return PairedResult(n, diff, diff, diff, ratio, t, nan, 0.0, p_w, 0.0, "; ".join(notes))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = _sps.ttest_rel(va, vb)
        ci = res.confidence_interval(level)
    notes.extend(str(w.message) for w in caught)
    p_w = _wilcoxon(d, notes)
    return PairedResult(
        n,
        diff,
        float(ci.low),
        float(ci.high),
        ratio,
        float(res.statistic),
        float(res.df),
        float(res.pvalue),
        p_w,
        sd,
        "; ".join(notes),
    )


def _wilcoxon(d: np.ndarray, notes: list[str]) -> float:
    """Two-sided Wilcoxon signed-rank p of the differences d (1 if all are zero)."""
    if not np.any(d != 0.0):
        return 1.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = float(_sps.wilcoxon(d).pvalue)
    notes.extend(f"wilcoxon: {w.message}" for w in caught)
    return p


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values; NaN entries stay NaN and are not counted.

    With the m finite p-values sorted, p_(1) <= ... <= p_(m), the adjusted value is
    max over j <= i of min(1, (m - j + 1) p_(j)); a test is rejected at family-wise
    level alpha iff its adjusted p < alpha (Holm 1979).
    """
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(np.isfinite(p))
    m = idx.size
    if m == 0:
        return out.tolist()
    order = idx[np.argsort(p[idx], kind="stable")]
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()


def _power(n: int, effect: float, sd: float, alpha: float, paired_design: bool) -> float:
    """Power of the two-sided t-test with n seeds for a true difference `effect`."""
    if paired_design:
        dof, nc = n - 1, effect * math.sqrt(n) / sd
    else:  # two samples of n, common std sd
        dof, nc = 2 * n - 2, effect / (sd * math.sqrt(2.0 / n))
    crit = _sps.t.ppf(1.0 - alpha / 2.0, dof)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        value = float(_sps.nct.sf(crit, dof, nc) + _sps.nct.cdf(-crit, dof, nc))
    if not math.isfinite(value):  # far in the tail of scipy's nct: power is ~0 or ~1
        return 1.0 if abs(nc) > crit else 0.0
    return min(1.0, value)


def seeds_needed(
    effect: float,
    sd: float,
    alpha: float = SIGNIFICANCE,
    power: float = POWER,
    paired_design: bool = True,
) -> float:
    """The smallest number of seeds whose t-test detects `effect` with `power`.

    Paired design: the one-sample t-test of the differences, whose std is `sd`; else the
    two-sample test with `sd` the common std. Exact noncentral-t power
    (`scipy.stats.nct`), two-sided level `alpha`. NaN if undefined (sd or effect not
    finite, effect 0 with sd > 0 has no finite answer: inf); 2 if sd = 0 and effect != 0;
    inf beyond MAX_SEEDS.
    """
    effect = abs(effect)
    if not (math.isfinite(effect) and math.isfinite(sd)) or sd < 0:
        return math.nan
    if sd == 0.0:
        return 2.0 if effect > 0 else math.nan
    if effect == 0.0:
        return math.inf
    lo, hi = 2, 2
    while _power(hi, effect, sd, alpha, paired_design) < power:
        lo, hi = hi, hi * 2
        if hi > MAX_SEEDS:
            return math.inf
    while lo < hi:  # the smallest n in [lo, hi] with enough power (power grows with n)
        mid = (lo + hi) // 2
        if _power(mid, effect, sd, alpha, paired_design) >= power:
            hi = mid
        else:
            lo = mid + 1
    return float(hi)


def detectable_difference(
    n: int,
    sd: float,
    alpha: float = SIGNIFICANCE,
    power: float = POWER,
    paired_design: bool = True,
) -> float:
    """The true difference that n seeds detect with `power` (two-sided level `alpha`)."""
    if n < 2 or not math.isfinite(sd) or sd < 0:
        return math.nan
    if sd == 0.0:
        return 0.0
    from scipy.optimize import brentq

    hi = sd
    while _power(n, hi, sd, alpha, paired_design) < power:
        hi *= 2.0
    return float(brentq(lambda e: _power(n, e, sd, alpha, paired_design) - power, 0.0, hi))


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


def _num(value: float, digits: int) -> str:
    """``digits`` significant digits, fixed-point between 1e-3 and 1e6 (4.60, 43.3, 2000)."""
    if value == 0.0:
        return "0"
    sci = f"{value:.{digits - 1}e}"
    exponent = int(sci.split("e")[1])  # after rounding: 0.99999 -> 1.0e+00
    if not -3 <= exponent < 6:
        return sci
    return f"{value:.{max(0, digits - 1 - exponent)}f}"


def _cell(row: Mapping[str, Any], c: str, si: bool) -> str:
    mean, std, n = (
        row.get(f"{c}.mean", math.nan),
        row.get(f"{c}.std", math.nan),
        row.get(f"{c}.n", 0),
    )
    if not n or not math.isfinite(mean):
        return "n/a"
    scale = row["scale"]
    text = _num(mean * scale, 3)
    if math.isfinite(std):
        text += f" ± {_num(std * scale, 2)}"
    if si:
        text += f" ({mean:.3e} {row['unit']})"
    return text


def _p_text(p: Any, star: bool = False) -> str:
    if p is None or not math.isfinite(p):
        return "n/a"
    return _num(p, 2) + ("*" if star and p < SIGNIFICANCE else "")


def point_label(row: Mapping[str, Any]) -> str:
    """f1..fN as they are; f as "f (robot mean)" or "f (of the mean error)"."""
    from formation_drake.metrics import f_label

    return f_label(row["metric"]) if row["point"] == "f" else row["point"]


def _shown(value: Any, scale: float, digits: int = 3) -> str:
    if value is None or not math.isfinite(value):
        return "n/a" if value is None or math.isnan(value) else ("inf" if value > 0 else "-inf")
    return _num(value * scale, digits)


def _seeds_text(n: Any) -> str:
    if n is None or math.isnan(n):
        return "n/a"
    return f"> {MAX_SEEDS}" if math.isinf(n) else str(int(n))


def means_markdown(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], si: bool = False
) -> str:
    """The means table in the layout of the paper's Table 2 (no tests).

    Columns: Target, Unit, Detection point (f1..fN, then "f (robot mean)" or, for the
    settling times, "f (of the mean error)"), "mean ± std" per controller in the paper's
    unit; Target and Unit on the first row of each metric only, as in the paper.

    Args:
        rows: output of `comparison_table`.
        controllers: the controllers to show, in column order.
        si: also show each mean in SI units, in parentheses.
    """
    header = ["Target", "Unit", "Detection point", *controllers]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    previous = None
    for row in rows:
        first = row["metric"] != previous
        previous = row["metric"]
        cells = [
            row["label"] if first else "",
            row["paper_unit"] if first else "",
            point_label(row),
            *(_cell(row, c, si) for c in controllers),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tests_markdown(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]) -> str:
    """The test table: every index at f, each controller against the reference.

    Columns (values in the paper's unit of the index): the difference controller -
    reference with its 95 % CI, the ratio of the means, the p-values (paired t and
    Wilcoxon, or Welch), Holm's adjustment (* marks < 0.05), the number of pairs, the
    difference detectable with 80 % power and the seeds needed for 10 %.
    """
    ref = rows[0]["reference"] if rows else (controllers[0] if controllers else "")
    test = rows[0].get("test", "paired") if rows else "paired"
    others = [c for c in controllers if c != ref]
    pcols = ["p (paired t)", "p (Wilcoxon)"] if test == "paired" else ["p (Welch)"]
    n_col = "pairs" if test == "paired" else "n"
    header = [
        "Target",
        "Unit",
        "Controller",
        f"Difference - {ref} (95 % CI)",
        f"Ratio to {ref}",
        *pcols,
        "p (Holm)",
        n_col,
        "Detectable (80 %)",
        f"Seeds for {EFFECT * 100:g} %",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        if row["point"] != "f":
            continue
        for k, c in enumerate(others):
            s = row["scale"]
            diff = row.get(f"{c}.diff", math.nan)
            lo, hi = row.get(f"{c}.ci_low", math.nan), row.get(f"{c}.ci_high", math.nan)
            ci = f"{_shown(diff, s)} [{_shown(lo, s)}, {_shown(hi, s)}]"
            ratio = row.get(f"{c}.ratio", math.nan)
            ps = [_p_text(row.get(f"{c}.p"))]
            if test == "paired":
                ps.append(_p_text(row.get(f"{c}.p_wilcoxon")))
            n = row.get(f"{c}.n_pairs", 0)
            cells = [
                row["label"] if k == 0 else "",
                row["paper_unit"] if k == 0 else "",
                c,
                ci if math.isfinite(diff) else "n/a",
                _num(ratio, 3) if math.isfinite(ratio) else "n/a",
                *ps,
                _p_text(row.get(f"{c}.p_holm"), star=True),
                str(int(n or 0)),
                _shown(row.get(f"{c}.mde", math.nan), s, 2),
                _seeds_text(row.get(f"{c}.seeds_10pct", math.nan)),
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table_markdown(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str], si: bool = False
) -> str:
    """The means table, the test table (`tests_markdown`) and the notes explaining both."""
    ref = rows[0]["reference"] if rows else (controllers[0] if controllers else "")
    test = rows[0].get("test", "paired") if rows else "paired"
    counts = ", ".join(
        f"{c} {max((int(r.get(f'{c}.n', 0)) for r in rows), default=0)}" for c in controllers
    )
    parts = [
        means_markdown(rows, controllers, si).rstrip("\n"),
        "",
        f"Mean ± sample standard deviation (ddof = 1) over seeds (runs: {counts}), in the "
        "unit shown; f1..fN are the robots (detection points); f (robot mean) is each "
        "run's mean over the robots; for the settling times f (of the mean error) is the "
        "settling time of the robot-averaged error (the paper's Fig. 8), not the mean of "
        "f1..fN.",
    ]
    others = [c for c in controllers if c != ref]
    if others:
        m = family_size(rows, controllers)
        indices = len({r["metric"] for r in rows if r["point"] == "f"})
        if test == "paired":
            how = (
                f"Paired comparison against {ref}: seed k is the same experiment for every "
                "controller, so each test uses the per-seed differences (controller - "
                f"{ref}). Difference: their mean with the 95 % t confidence interval; "
                "p (paired t): two-sided paired t-test; p (Wilcoxon): two-sided Wilcoxon "
                "signed-rank test (exact; with n pairs it cannot go below 2/2^n"
            )
            n_pairs = max(
                (int(r.get(f"{c}.n_pairs", 0) or 0) for r in rows for c in others), default=0
            )
            how += f", {_num(2.0 / 2.0**n_pairs, 2)} for n = {n_pairs})." if n_pairs else ")."
        else:
            how = (
                f"Unpaired comparison against {ref} (--test welch): Difference of the means "
                "with Welch's 95 % confidence interval; p (Welch): two-sided Welch t-test "
                "(unequal variances), which ignores the pairing of the seeds."
            )
        parts += [
            "",
            tests_markdown(rows, controllers).rstrip("\n"),
            "",
            how + " Ratio: mean of the controller over mean of the reference. p (Holm): "
            f"Holm's step-down correction of the {'paired t' if test == 'paired' else 'Welch'}"
            f" p-values over the family of the {m} tests in this table ({indices} indices "
            f"x {len(others)} controller{'s' if len(others) > 1 else ''} at f); * marks "
            "p (Holm) < 0.05, the family-wise level. The per-robot tests are in the CSV "
            "and JSON files, uncorrected.",
            "",
            "Power: Detectable (80 %) is the true difference that these seeds detect with "
            "80 % power (two-sided 0.05, uncorrected), from the observed standard "
            f"deviation of the {'paired differences' if test == 'paired' else 'samples'}; "
            f"Seeds for {EFFECT * 100:g} % is how many seeds the same test needs for a "
            f"difference of {EFFECT * 100:g} % of the reference mean (noncentral t). An index "
            "whose spread over seeds is large needs many seeds even for large effects.",
        ]
    return "\n".join(parts) + "\n"


def _atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write text to path atomically: a temporary file in the same folder, then os.replace."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    seen: dict[str, None] = {}
    for row in rows:
        for key in row:
            seen.setdefault(key, None)
    return list(seen)


def write_table_csv(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> None:
    """Write the rows (SI values, full precision) as CSV, atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=_columns(rows), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    _atomic_write_text(path, buf.getvalue())


def _json_safe(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_table_json(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> None:
    """Write the rows as strict JSON (non-finite numbers as null), atomically."""
    data = [{k: _json_safe(v) for k, v in row.items()} for row in rows]
    _atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def _typed(key: str, value: Any) -> Any:
    suffix = key.rsplit(".", 1)[-1]
    if key == "scale" or (suffix in _FLOAT_SUFFIXES and "." in key):
        return math.nan if value in (None, "") else float(value)
    if suffix in ("n", "n_pairs") and "." in key:
        return 0 if value in (None, "") else int(value)
    return "" if value is None else value


def read_table_csv(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read rows written by `write_table_csv`, restoring numbers (NaN included)."""
    with open(path, encoding="utf-8", newline="") as fh:
        return [{k: _typed(k, v) for k, v in row.items()} for row in csv.DictReader(fh)]


def read_table_json(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read rows written by `write_table_json`; null numbers come back as NaN."""
    with open(path, encoding="utf-8") as fh:
        return [{k: _typed(k, v) for k, v in row.items()} for row in json.load(fh)]
