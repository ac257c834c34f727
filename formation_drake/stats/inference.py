"""Statistical tests of paired A/B comparisons: Welch, paired t, Wilcoxon, Holm, power.

The paper (Sec. 4, Tables 2 and 3) marks "P < 0.05" from a t-test between its
controller and the F algorithm. Here every controller is run on the same seeds, and seed
k is the same experiment for all of them (start, disturbance phases, sensor noise), so
the design is paired (docs/comparison.md):

* `paired`: the mean paired difference d_k = x_k - ref_k with its 95 % t confidence
  interval (`scipy.stats.ttest_rel(...).confidence_interval()`), the ratio of the means,
  the paired t-test p-value and the Wilcoxon signed-rank p-value (`scipy.stats.wilcoxon`,
  exact for small samples);
* `welch`: Welch's unequal-variance t-test (`scipy.stats.ttest_ind(equal_var=False)`)
  on the two samples;
* `holm`: Holm's step-down correction of a family of p-values;
* `detectable_difference`, `seeds_needed`: the smallest difference K seeds detect (80 %
  power, two-sided 0.05) and the seeds needed for a given difference, from the observed
  standard deviation (noncentral t, `scipy.stats.nct`).

Degenerate samples (documented choice, never an exception):
- fewer than 2 finite values (pairs) in either sample: t = dof = p = NaN, with a note;
- zero spread (both samples constant for Welch, constant differences for the paired
  test): equal means give t = 0, p = 1; different means give t = +-inf, p = 0 (the
  limit as the spread goes to 0); dof = NaN, with a note;
- all paired differences zero: Wilcoxon p = 1; non-finite values are dropped first and
  counted in the note.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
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
