"""The results table of a study (`results.csv`): one append-only row per finished run.

The table (`results.csv`) is an append-only log with one row per finished run:

* Columns: ``run_id, scenario, controller, seed, duration``, the override keys (one
  column per dotted scenario field), ``status`` ("ok": the run finished | "failed":
  it crashed or diverged), ``error`` ("<ExceptionType>: message"; for a finished run
  that failed its verdict "verdict failed: <problems>"; empty if ok), ``verdict``
  ("ok" | "failed"; empty without a result; docs/failures.md), ``wall_time``, ``realtime_factor``,
  ``num_robots``, ``init_time``, ``total_path``, ``longest_path``, then every metric as
  ``mean.<name>``, ``formation.<name>`` and ``per_robot.<name>.<i>`` (docs/equations.md "Metrics").
* Each row is one physical line (newlines inside messages become spaces) written with a
  single ``write`` in append mode. A line without its final newline (a crash mid-write)
  is not a row: readers skip it and the next writer cuts it off before appending.
* A row with a column the header lacks (more robots, another override key) makes the
  writer rewrite the file atomically with the union of the columns; older rows get empty
  cells there.
* Every row ends with ``row_check``: a hash of the row's non-empty cells with their
  column names, so a row cut short, merged with another or edited by hand is told from
  a good one. On resume (`ResultTable.repair`) a line that is not valid UTF-8, has
  another number of fields than the header or fails its check is reported in one line
  (``results.csv line 7: malformed, it will be run again``), moved to
  ``results.csv.rejected`` and dropped from the table, so its run is done again. A
  header that is not a results table's is an error: nothing of the file is trusted.
* Rerunning skips every spec whose `run_id` has an "ok" row. Failed runs are run again:
  a failure may come from the machine (a worker killed, memory) or from a bug fixed
  since, and a deterministic failure costs little because it fails again early. When a
  batch ends, rows superseded by a later row of the same run are dropped (atomically).
* Values read back are typed: empty -> None, integers -> int, other numbers (including
  nan, inf) -> float, anything else -> str; the text columns (run_id, scenario,
  controller, status, error) stay str. Floats are written with ``repr``, so they
  round-trip exactly and a table row equals the serial run bit for bit.

If pyarrow is installed, `run_many` also writes the final table as Parquet beside the
CSV (``results.parquet``); it is optional and not a dependency.
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
import sys
from collections.abc import Iterable
from pathlib import Path

from formation_drake.atomic_io import atomic_path
from formation_drake.batch.run_spec import RUN_ID_LENGTH, scenario_field_paths
from formation_drake.errors import UserError

STATUS_OK = "ok"
STATUS_FAILED = "failed"
# Column blocks in table order; the override keys go between the two.
SPEC_COLUMNS = ("run_id", "scenario", "controller", "seed", "duration")
RUN_COLUMNS = (
    "status",
    "error",
    "verdict",
    "wall_time",
    "realtime_factor",
    "num_robots",
    "init_time",
    "total_path",
    "longest_path",
)
TEXT_COLUMNS = frozenset({"run_id", "scenario", "controller", "status", "error", "verdict"})
METRIC_GROUPS = ("mean", "formation", "per_robot")
# The last column of every row: `_row_check` of its other cells.
ROW_CHECK = "row_check"


def flatten_metrics(metrics: dict) -> dict:
    """{"mean": {n: x}, "per_robot": {n: [x0, x1]}} -> {"mean.n": x, "per_robot.n.0": x0}."""
    out: dict = {}
    for group, values in metrics.items():
        if not isinstance(values, dict):
            continue
        for name, value in values.items():
            if isinstance(value, list | tuple):
                for i, item in enumerate(value):
                    out[f"{group}.{name}.{i}"] = float(item)
            else:
                out[f"{group}.{name}"] = float(value)
    return out


def row_to_metrics(row: dict) -> dict:
    """The inverse of the flattening: a table row -> {"per_robot", "mean", "formation"}.

    Override columns (dotted scenario fields such as ``formation.spacing``) and empty
    cells are not metrics and are left out.
    """
    from formation_drake.scenario import MOVED_FIELDS

    # Override columns of older tables (fields that moved) are not metrics either.
    fields = set(scenario_field_paths()) | set(MOVED_FIELDS)
    out: dict = {group: {} for group in METRIC_GROUPS}
    lists: dict = {}
    for key, value in row.items():
        if key in fields or key in SPEC_COLUMNS or key in RUN_COLUMNS or value is None:
            continue
        if value == "":
            continue
        parts = key.split(".")
        if len(parts) == 2:
            out.setdefault(parts[0], {})[parts[1]] = float(value)
        elif len(parts) == 3 and parts[2].isdigit():
            lists.setdefault(parts[0], {}).setdefault(parts[1], {})[int(parts[2])] = float(value)
    for group, names in lists.items():
        for name, items in names.items():
            out.setdefault(group, {})[name] = [items[i] for i in sorted(items)]
    return out


def _encode(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):  # numpy floats too; repr round-trips exactly
        return repr(float(value))
    text = str(value)
    # One row, one physical line: that is what makes a truncated write detectable.
    return text.replace("\r\n", " ").replace("\n", " ").replace("\r", " ")


def _decode(column: str, text: str) -> object:
    if column in TEXT_COLUMNS:
        return text
    if text == "":
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def _row_check(cells: dict[str, str]) -> str:
    """A hash of the row's non-empty cells and their columns (not of the column order,
    so that a rewrite with more columns keeps every row's check)."""
    h = hashlib.sha256()
    for column in sorted(cells):
        value = cells[column]
        if column != ROW_CHECK and value != "":
            h.update(f"{column}\x1e{value}\x1f".encode())
    return h.hexdigest()[:RUN_ID_LENGTH]


def _format_line(cells: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


def order_columns(keys: Iterable[str]) -> list[str]:
    """Table order: spec columns, override keys, run columns, metrics (first-seen order).

    Per-robot columns are grouped by metric, robots in index order.
    """
    keys = list(dict.fromkeys(keys))
    fields = set(scenario_field_paths())
    front = [k for k in SPEC_COLUMNS if k in keys]
    run = [k for k in RUN_COLUMNS if k in keys]
    overrides = [k for k in keys if k in fields and k not in SPEC_COLUMNS]
    placed = set(front) | set(run) | set(overrides)
    groups: dict[str, list[str]] = {}
    for k in keys:
        if k not in placed:
            groups.setdefault(k.split(".")[0], []).append(k)
    names: dict[str, int] = {}

    def robot_key(k: str) -> tuple[int, int]:
        parts = k.split(".")
        index = int(parts[2]) if len(parts) == 3 and parts[2].isdigit() else -1
        return names.setdefault(parts[1] if len(parts) > 1 else k, len(names)), index

    if "per_robot" in groups:
        groups["per_robot"].sort(key=robot_key)
    ordered = [g for g in METRIC_GROUPS if g in groups]
    ordered += [g for g in groups if g not in METRIC_GROUPS]
    columns = [*front, *overrides, *run, *[k for g in ordered for k in groups[g]]]
    return [k for k in columns if k != ROW_CHECK] + ([ROW_CHECK] if ROW_CHECK in keys else [])


def _current(body: list[list[str]], header: list[str]) -> list[int]:
    """Indices of the current row of each run: its last ok row, else its last row."""
    rid_col, status_col = header.index("run_id"), header.index("status")
    chosen: dict[str, int] = {}
    for i, rec in enumerate(body):
        old = chosen.get(rec[rid_col])
        if old is None or rec[status_col] == STATUS_OK or body[old][status_col] != STATUS_OK:
            chosen[rec[rid_col]] = i
    return sorted(chosen.values())


class ResultTable:
    """The append-only CSV table of a batch (format in the module docstring).

    Args:
        path: the CSV file; created (with its folder) on the first append.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._columns: list[str] | None = None

    def _parse(self) -> tuple[list[str], list[list[str]], list[tuple[int, bytes, str]]]:
        """Header, valid records and the rejected lines (line number, bytes, reason).

        A last line without its newline (a crash mid-write) is neither: it is cut off by
        the next writer.

        Raises:
            UserError: the first line is not the header of a results table.
        """
        if not self.path.exists():
            return [], [], []
        lines = self.path.read_bytes().split(b"\n")[:-1]  # last: "" or unfinished
        if not lines:
            return [], [], []
        try:
            header = next(csv.reader([lines[0].decode("utf-8")]), [])
        except UnicodeDecodeError:
            header = []
        if "run_id" not in header or "status" not in header:
            raise UserError(
                f"{self.path} line 1: not the header of a results table; move the file "
                "aside or choose another --out"
            )
        checked = ROW_CHECK in header
        body, rejected = [], []
        for number, raw in enumerate(lines[1:], start=2):
            try:
                record = next(csv.reader([raw.decode("utf-8")]), [])
            except UnicodeDecodeError:
                rejected.append((number, raw, "not UTF-8 text"))
                continue
            except csv.Error:
                record = []
            cells = dict(zip(header, record, strict=False))
            if len(record) != len(header) or (checked and cells[ROW_CHECK] != _row_check(cells)):
                rejected.append((number, raw, "malformed"))
                continue
            body.append(record)
        return header, body, rejected

    def _raw(self) -> tuple[list[str], list[list[str]]]:
        """Header and valid records (see `_parse`)."""
        header, body, _ = self._parse()
        return header, body

    def repair(self) -> list[str]:
        """Move the lines that do not validate to ``<table>.rejected``; one line each.

        The table is rewritten atomically with the valid rows only, the current row of
        each run once. Returns the report lines (already printed on stderr).
        """
        header, body, rejected = self._parse()
        if not rejected:
            return []
        report = [
            f"{self.path.name} line {number}: {reason}, it will be run again"
            for number, _, reason in rejected
        ]
        aside = self.path.with_name(self.path.name + ".rejected")
        with open(aside, "ab") as f:
            for _, raw, _ in rejected:
                f.write(raw + b"\n")
        keep = _current(body, header) if body else []
        self._rewrite(header, [dict(zip(header, body[i], strict=True)) for i in keep])
        for line in report:
            print(f"warning: {line} (moved to {aside.name})", file=sys.stderr)
        return report

    def read(self, current_only: bool = True) -> list[dict]:
        """The rows, typed, in file order: the current row of each run, or all of them."""
        header, body = self._raw()
        keep = _current(body, header) if current_only and header else range(len(body))
        return [
            {c: _decode(c, v) for c, v in zip(header, body[i], strict=True) if c != ROW_CHECK}
            for i in keep
        ]

    def latest(self) -> dict[str, dict]:
        """run_id -> its current row."""
        return {row["run_id"]: row for row in self.read()}

    def completed_run_ids(self) -> set[str]:
        """Run ids with an ok row (what a rerun skips)."""
        return {rid for rid, row in self.latest().items() if row["status"] == STATUS_OK}

    def _repair_tail(self) -> None:
        """Cut off an unfinished last line (a crash mid-write) before appending."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(self.path, "r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)

    def _rewrite(self, columns: list[str], rows: list[dict[str, str]]) -> None:
        with atomic_path(self.path) as tmp:
            with open(tmp, "w", encoding="utf-8", newline="") as f:
                f.write(_format_line(columns))
                for row in rows:
                    if ROW_CHECK in columns:
                        row = {**row, ROW_CHECK: _row_check(row)}
                    f.write(_format_line([row.get(c, "") for c in columns]))
        self._columns = columns

    def append(self, row: dict) -> None:
        """Add one finished run: one write in append mode (or an atomic rewrite)."""
        cells = {k: _encode(v) for k, v in row.items() if k != ROW_CHECK}
        cells[ROW_CHECK] = _row_check(cells)
        if self._columns is None:
            self._repair_tail()
            self._columns = self._raw()[0] or None
        if self._columns is None or any(k not in self._columns for k in cells):
            header, body = self._raw()
            rows = [dict(zip(header, r, strict=True)) for r in body]
            self._rewrite(order_columns([*header, *cells]), [*rows, cells])
            return
        data = _format_line([cells.get(c, "") for c in self._columns]).encode("utf-8")
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            while data:
                data = data[os.write(fd, data) :]
        finally:
            os.close(fd)

    def compact(self) -> None:
        """Drop rows superseded by a later row of the same run (atomic; no-op if none)."""
        header, body = self._raw()
        if not header:
            return
        keep = _current(body, header)
        if len(keep) == len(body):
            return
        self._rewrite(header, [dict(zip(header, body[i], strict=True)) for i in keep])


def read_table(path: str | os.PathLike) -> list[dict]:
    """The current row of every run in a results table, typed, in file order."""
    return ResultTable(path).read()


def export_parquet(table_path: Path, rows: list[dict]) -> None:
    """results.parquet beside the CSV if pyarrow is installed (optional)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return
    data = {}
    for c in order_columns(k for row in rows for k in row):
        values = [row.get(c) for row in rows]
        types = {type(v) for v in values if v is not None}
        if str in types and len(types) > 1:  # Parquet needs one type per column
            values = [None if v is None else str(v) for v in values]
        data[c] = values
    try:
        with atomic_path(table_path.with_suffix(".parquet")) as tmp:
            pq.write_table(pa.table(data), tmp)
    except (pa.ArrowException, OSError) as e:
        print(f"warning: {table_path.with_suffix('.parquet')} not written: {e}", file=sys.stderr)
