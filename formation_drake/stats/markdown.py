"""Markdown rendering of the comparison table: means, tests and the paper's layout.

`table_markdown` prints the rows of `formation_drake.stats.table.comparison_table` in
the paper's units (Tables 2 and 3 of the paper), `means_markdown` and `tests_markdown`
its two halves; nothing here computes a statistic. The tables are written by
`formation_drake.formats.text_tables.markdown_table`: cells escaped (a row name such as
``Ave |v_c - v|`` stays one cell) and padded so the raw text lines up in a terminal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from formation_drake.formats.text_tables import markdown_table
from formation_drake.stats.inference import EFFECT, MAX_SEEDS, SIGNIFICANCE
from formation_drake.stats.table import family_size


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
    from formation_drake.evaluation.metrics import f_label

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
    body: list[list[str]] = []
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
        body.append(cells)
    return markdown_table(header, body)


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
    body: list[list[str]] = []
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
            body.append(cells)
    return markdown_table(header, body)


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
