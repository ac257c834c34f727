"""The comparison table's rows as CSV and JSON files, written atomically and read back.

SI values at full precision; the writes go through `formation_drake.atomic_io`, so an
interrupted run never leaves a half-written table (docs/failures.md).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formation_drake.atomic_io import write_text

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
    write_text(path, buf.getvalue())


def _json_safe(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_table_json(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> None:
    """Write the rows as strict JSON (non-finite numbers as null), atomically."""
    data = [{k: _json_safe(v) for k, v in row.items()} for row in rows]
    write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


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
