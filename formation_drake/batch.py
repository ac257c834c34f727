"""Many runs, one table: the shared machinery of `sweep` and `compare` (SPEC section 1).

A `RunSpec` names one run (scenario, overrides, seed, controller, duration); `run_one`
turns it into one flat row of the results table and never raises for a run-level
failure; `run_many` executes specs serially or as Dask tasks and appends every finished
row to a CSV table at once, so an interrupted batch keeps what finished and a rerun into
the same table only runs what is missing.

The table (`results.csv`) is an append-only log with one row per finished run:

* Columns: ``run_id, scenario, controller, seed, duration``, the override keys (one
  column per dotted scenario field), ``status`` ("ok" | "failed"), ``error``
  ("<ExceptionType>: message", empty if ok), ``wall_time``, ``realtime_factor``,
  ``num_robots``, ``init_time``, ``total_path``, ``longest_path``, then every metric as
  ``mean.<name>``, ``formation.<name>`` and ``per_robot.<name>.<i>`` (SPEC section 9).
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

import asyncio
import contextlib
import copy
import csv
import dataclasses
import hashlib
import io
import json
import os
import sys
import time
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from formation_drake.atomic_io import atomic_path
from formation_drake.blocks import BlockSpec
from formation_drake.errors import UserError

STATUS_OK = "ok"
STATUS_FAILED = "failed"
# Column blocks in table order; the override keys go between the two.
SPEC_COLUMNS = ("run_id", "scenario", "controller", "seed", "duration")
RUN_COLUMNS = (
    "status",
    "error",
    "wall_time",
    "realtime_factor",
    "num_robots",
    "init_time",
    "total_path",
    "longest_path",
)
TEXT_COLUMNS = frozenset({"run_id", "scenario", "controller", "status", "error"})
METRIC_GROUPS = ("mean", "formation", "per_robot")
RUN_ID_LENGTH = 12
# The last column of every row: `_row_check` of its other cells.
ROW_CHECK = "row_check"


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch: a scenario with overrides, a seed, a controller, a duration.

    Args:
        scenario: shipped scenario name or YAML path, as given to `load_scenario`.
        overrides: (dotted field, YAML value text) pairs applied in order
            (``("controller.rate_hz", "500")``).
        seed: sets ``simulation.seed`` and applies the scenario's ``randomization``
            section: realisation `seed` of its start jitter, phases and sensor noise
            (`formation_drake.randomization.seeded`; ``run --seed`` gives the same run).
        controller: the controller block: a name (sets ``controller.name``) or a
            `formation_drake.blocks.BlockSpec` (name, params, label;
            `formation_drake.scenario.apply_block_spec`), applied before the overrides;
            None keeps the scenario's.
        duration: sets ``simulation.duration`` [s]; None keeps the scenario's.
        block_files: (absolute path, text) of the block files the run names
            (`registry.file_texts`), so that a worker on another machine can load them.
    """

    scenario: str
    overrides: tuple[tuple[str, str], ...] = ()
    seed: int = 0
    controller: str | BlockSpec | None = None
    duration: float | None = None
    block_files: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        # Normalise so that equal runs get equal ids: lists -> tuples, 1 -> 1.0 s.
        pairs = tuple((str(k), str(v)) for k, v in self.overrides)
        object.__setattr__(self, "overrides", pairs)
        object.__setattr__(self, "scenario", str(self.scenario))
        object.__setattr__(self, "seed", int(self.seed))
        if self.duration is not None:
            object.__setattr__(self, "duration", float(self.duration))
        files = tuple((str(p), str(t)) for p, t in self.block_files)
        object.__setattr__(self, "block_files", files)
        c = self.controller
        if isinstance(c, BlockSpec) and not c.params and c.label is None:
            object.__setattr__(self, "controller", c.name)  # the same run id as the name

    @property
    def label(self) -> str | None:
        """The controller's label in tables and figures (None: the block's own name)."""
        c = self.controller
        if isinstance(c, BlockSpec):
            return c.label
        return None

    @property
    def run_id(self) -> str:
        """A short hash of every field, the same in every process and on every machine.

        A block file counts by its text: an edited file is a new run.
        """
        c = self.controller
        if isinstance(c, BlockSpec):
            c = {"name": c.name, "params": c.params, "label": c.label}
        fields: dict = {
            "scenario": self.scenario,
            "overrides": [list(p) for p in self.overrides],
            "seed": self.seed,
            "controller": c,
            "duration": self.duration,
        }
        if self.block_files:
            fields["block_files"] = [
                [p, hashlib.sha256(t.encode()).hexdigest()] for p, t in self.block_files
            ]
        canonical = json.dumps(
            fields,
            sort_keys=True,
            separators=(",", ":"),
        )
        return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:RUN_ID_LENGTH]


# ------------------------------------------------------------------------ scenario fields


def scenario_field_paths() -> list[str]:
    """Every settable dotted field of a scenario (``controller.rate_hz``, ...)."""
    from formation_drake.scenario import Scenario

    out: list[str] = []

    def walk(tp: type, prefix: str) -> None:
        for name, sub in typing.get_type_hints(tp).items():
            path = f"{prefix}{name}"
            if dataclasses.is_dataclass(sub):
                walk(sub, f"{path}.")
            else:
                out.append(path)

    walk(Scenario, "")
    return out


def prepare_scenario(spec: RunSpec, base=None):
    """The validated `Scenario` of `spec`: load, overrides, controller, duration, seed.

    The seed is applied as `randomization.seeded` does (``randomization.enabled`` on), so
    seed k of a batch is ``run --seed k`` of the same scenario and overrides.

    Args:
        spec: the run.
        base: an already loaded scenario of `spec.scenario` to start from (copied), so
            that validating many specs parses the YAML once.

    Raises:
        UserError: naming the bad field or value.
    """
    from formation_drake.scenario import (
        apply_block_spec,
        apply_override,
        load_scenario,
        validate_scenario,
    )

    s = copy.deepcopy(base) if base is not None else load_scenario(spec.scenario)
    if spec.controller is not None:  # first, so that overrides set its params
        c = spec.controller
        apply_block_spec(s, "controller", c if isinstance(c, BlockSpec) else BlockSpec(c))
    for key, value in spec.overrides:
        apply_override(s, key, value)
    if spec.duration is not None:
        s.simulation.duration = spec.duration
    s.simulation.seed = spec.seed
    s.randomization.enabled = True
    validate_scenario(s)
    return s


# ------------------------------------------------------------------------------ one run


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


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def failed_row(spec: RunSpec, exc: BaseException, wall_time: float | None = None) -> dict:
    """The row of a run that raised `exc` before producing a result."""
    row = _spec_row(spec)
    row.update(
        status=STATUS_FAILED,
        error=_error_text(exc),
        wall_time=wall_time,
        realtime_factor=None,
        num_robots=None,
        init_time=None,
        total_path=None,
        longest_path=None,
    )
    return row


def _spec_row(spec: RunSpec) -> dict:
    c = spec.controller
    row: dict = {
        "run_id": spec.run_id,
        "scenario": spec.scenario,
        "controller": spec.label or (c.name if isinstance(c, BlockSpec) else c) or "",
        "seed": spec.seed,
        "duration": spec.duration,
    }
    for key, value in spec.overrides:
        row[key] = value
    return row


def run_one(spec: RunSpec, log_dir: str | None = None) -> dict:
    """Simulate one spec (no Meshcat) and return its table row; never raises for the run.

    A UserError, DivergenceError or any other Exception becomes a row with status
    "failed" and error "<ExceptionType>: message". `wall_time` is the simulation's
    (initialization, allocation and integration; `RunResult.wall_time`) for an ok run,
    the time until the failure for a failed one.

    Args:
        spec: the run.
        log_dir: if given, the run's logs are written atomically to
            ``<log_dir>/<run_id>/log.npz`` (the format of `run`, for figures).
    """
    t0 = time.perf_counter()
    num_robots = None
    try:
        from formation_drake.builder import build_diagram
        from formation_drake.simulate import simulate

        if spec.block_files:
            from formation_drake.registry import ship_files

            ship_files(spec.block_files)
        s = prepare_scenario(spec)
        built = build_diagram(s)
        num_robots = built.num_robots
        result = simulate(built)
        if log_dir is not None:
            from formation_drake.run import save_logs

            save_logs(Path(log_dir) / spec.run_id / "log.npz", result.logs)
    except Exception as exc:  # a run-level failure is data, not a crash of the batch
        row = failed_row(spec, exc, wall_time=time.perf_counter() - t0)
        row["num_robots"] = num_robots
        return row
    a = result.allocation
    row = _spec_row(spec)
    row.update(
        # The label, or the block's own name (``my_ctrl``), not its path.
        controller=spec.label or result.controller,
        duration=float(result.duration),
        status=STATUS_OK,
        error="",
        wall_time=float(result.wall_time),
        realtime_factor=float(result.realtime_factor),
        num_robots=int(result.num_robots),
        init_time=float(a.init_time),
        total_path=float(a.total_path),
        longest_path=float(a.longest_path),
    )
    row.update(flatten_metrics(result.metrics))
    return row


# -------------------------------------------------------------------------------- table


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


def _export_parquet(table_path: Path, rows: list[dict]) -> None:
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


# ---------------------------------------------------------------------------- execution


def _progress_bar(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total, unit="run", file=sys.stderr, disable=not enabled or None, dynamic_ncols=True
    )


def _run_serial(specs: list[RunSpec], on_row: Callable[[dict], None], log_dir) -> None:
    for spec in specs:
        on_row(run_one(spec, log_dir))


def _run_on_dask(specs: list[RunSpec], on_row: Callable[[dict], None], client, log_dir) -> None:
    """Keep a few tasks per worker thread in flight, so that Ctrl-C stops early."""
    from distributed import as_completed

    window = max(2 * sum(client.nthreads().values()), 2)
    todo = iter(specs)
    running: dict = {}
    completed = as_completed()

    def submit_next() -> None:
        spec = next(todo, None)
        if spec is not None:
            future = client.submit(run_one, spec, log_dir, pure=False)
            running[future] = spec
            completed.add(future)

    for _ in range(window):
        submit_next()
    try:
        for future in completed:
            spec = running.pop(future)
            try:
                row = future.result()
            except (Exception, asyncio.CancelledError) as exc:  # the task itself failed:
                row = failed_row(spec, exc)  # worker died, cancelled elsewhere, pickling
            future.release()
            on_row(row)
            submit_next()
    finally:
        if running:  # interrupted: nothing more runs
            with _quiet_dask():
                client.cancel(list(running))


@contextlib.contextmanager
def _quiet_dask():
    """While an interrupted batch stops its cluster: no Dask log lines or tracebacks.

    Cancelling and closing a cluster that Ctrl-C or SIGTERM interrupted can raise
    CancelledError from inside Dask and log its pending tasks; the user asked to stop,
    so only the verb's one "interrupted" line is shown.
    """
    import logging

    loggers = [logging.getLogger(name) for name in ("distributed", "asyncio", "tornado")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    except (Exception, asyncio.CancelledError):  # noqa: BLE001 - stopping anyway
        pass
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _abandon_clusters() -> None:
    """Stop the clusters of this process that an interruption caught half started.

    Without this, Dask's own exit hook closes them later and prints the traceback of a
    worker that never finished starting ("AssertionError: Status.init").
    """
    import atexit

    from distributed.deploy import spec

    with _quiet_dask():
        for cluster in list(spec.SpecCluster._instances):
            with _quiet_dask():
                cluster.close(timeout=5)
    atexit.unregister(spec.close_clusters)


class _Cluster:
    """The Dask client of a batch: given, by address, or a LocalCluster on loopback."""

    def __init__(self, scheduler: str | None, workers: int | None, client) -> None:
        self.client = client
        self._own_client = None
        self._cluster = None
        if client is not None:
            return
        from distributed import Client

        if scheduler is not None:
            try:
                self._own_client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as e:
                raise UserError(f"--scheduler: cannot connect to {scheduler!r}: {e}") from None
        else:
            try:
                self._start_local(workers)
            except BaseException:  # Ctrl-C or SIGTERM while the cluster starts
                _abandon_clusters()
                raise
        self.client = self._own_client

    def _start_local(self, workers: int | None) -> None:
        """A LocalCluster of `workers` processes on 127.0.0.1 and its client."""
        import logging

        from distributed import Client, LocalCluster

        self._cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            # Without a dashboard the scheduler still serves /health; on a random
            # loopback port it never clashes with another cluster's 8787.
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.ERROR,
        )
        self._own_client = Client(self._cluster)

    def close(self) -> None:
        if self._own_client is not None:
            self._own_client.close()
        if self._cluster is not None:
            self._cluster.close()


def run_many(
    specs: Iterable[RunSpec],
    table_path: str | os.PathLike,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    log_dir: str | None = None,
    client=None,
) -> list[dict]:
    """Run every spec without an ok row in `table_path`; return all rows in spec order.

    Each finished row is appended to the table at once. A run that raises is a "failed"
    row and the others go on; failed runs of an earlier batch are run again (module
    docstring). Ctrl-C stops submitting, keeps every finished row, closes the cluster
    and re-raises KeyboardInterrupt. Results equal serial runs: each run is
    deterministic for its seed.

    Args:
        specs: the runs (duplicates run once).
        table_path: the CSV table (created if missing).
        scheduler: address of a running Dask scheduler (``tcp://host:8786``).
        workers: 0 runs in this process, one after the other; otherwise the number of
            worker processes of a LocalCluster on 127.0.0.1 (default: one per core).
        progress: show a tqdm progress bar on stderr.
        log_dir: write each ok run's log.npz to ``<log_dir>/<run_id>/`` (a path on the
            workers' machine for a remote cluster).
        client: an existing `distributed.Client` to use (not closed here).

    Returns:
        The current row of every spec (typed as read back from the table).
    """
    specs = list(specs)
    if workers == 0 and (scheduler is not None or client is not None):
        raise UserError("--workers: 0 runs serially in this process; it excludes --scheduler")
    if workers is not None and workers < 0:
        raise UserError(f"--workers: must be >= 0, got {workers}")
    table = ResultTable(table_path)
    table.repair()
    done = table.completed_run_ids()
    pending = list({s.run_id: s for s in specs if s.run_id not in done}.values())
    if pending:
        bar = _progress_bar(len(pending), progress)
        failed = 0

        def on_row(row: dict) -> None:
            nonlocal failed
            table.append(row)
            failed += row["status"] != STATUS_OK
            bar.set_postfix(failed=failed, refresh=False)
            bar.update(1)

        cluster = None
        try:
            if workers == 0 and client is None and scheduler is None:
                _run_serial(pending, on_row, log_dir)
            else:
                cluster = _Cluster(scheduler, workers, client)
                _run_on_dask(pending, on_row, cluster.client, log_dir)
        except BaseException:
            bar.close()
            if cluster is not None:
                with _quiet_dask():
                    cluster.close()
            raise
        bar.close()
        if cluster is not None:
            cluster.close()
        table.compact()
    rows = table.read()
    if pending:
        _export_parquet(table.path, rows)
    latest = {row["run_id"]: row for row in rows}
    return [latest[s.run_id] for s in specs]
