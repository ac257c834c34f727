"""Statistics of paired A/B comparisons and the paper's Table-2-style tables (Sec. 4).

- `inference`: the statistical tests (paired t with Wilcoxon, Welch, Holm, power);
- `table`: the rows of the comparison table, per metric and detection point f1..fN, f;
- `markdown`: the rows printed as Markdown in the paper's units;
- `table_files`: the rows written to CSV and JSON atomically, and read back.

The public names of all four are importable from `formation_drake.stats`; the design of
the comparison is in docs/comparison.md.
"""

from __future__ import annotations

from formation_drake.stats.inference import (
    EFFECT,
    MAX_SEEDS,
    POWER,
    SIGNIFICANCE,
    TESTS,
    PairedResult,
    WelchResult,
    describe,
    detectable_difference,
    holm,
    paired,
    seeds_needed,
    welch,
)
from formation_drake.stats.markdown import (
    means_markdown,
    point_label,
    table_markdown,
    tests_markdown,
)
from formation_drake.stats.table import MetricSpec, comparison_table, family_size
from formation_drake.stats.table_files import (
    read_table_csv,
    read_table_json,
    write_table_csv,
    write_table_json,
)

__all__ = [
    "EFFECT",
    "MAX_SEEDS",
    "POWER",
    "SIGNIFICANCE",
    "TESTS",
    "MetricSpec",
    "PairedResult",
    "WelchResult",
    "comparison_table",
    "describe",
    "detectable_difference",
    "family_size",
    "holm",
    "means_markdown",
    "paired",
    "point_label",
    "read_table_csv",
    "read_table_json",
    "seeds_needed",
    "table_markdown",
    "tests_markdown",
    "welch",
    "write_table_csv",
    "write_table_json",
]
