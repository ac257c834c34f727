"""Many runs, one table: the shared machinery of `sweep` and `compare` (README "The verbs").

A `RunSpec` names one run (scenario, overrides, seed, controller, duration); `run_one`
turns it into one flat row of the results table and never raises for a run-level
failure; `run_many` executes specs serially or as Dask tasks and appends every finished
row to a CSV table at once, so an interrupted batch keeps what finished and a rerun into
the same table only runs what is missing.

The table itself (`results.csv`, its columns and `row_check`) is
formation_drake/batch/result_table.py; a run's spec is formation_drake/batch/run_spec.py.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from formation_drake.batch.result_table import (  # noqa: F401 - the table's names, re-exported
    METRIC_GROUPS,
    ROW_CHECK,
    RUN_COLUMNS,
    SPEC_COLUMNS,
    STATUS_FAILED,
    STATUS_OK,
    TEXT_COLUMNS,
    ResultTable,
    export_parquet,
    flatten_metrics,
    order_columns,
    read_table,
    row_to_metrics,
)
from formation_drake.batch.run_spec import (  # noqa: F401 - re-exported for the studies
    RunSpec,
    prepare_scenario,
    scenario_field_paths,
)
from formation_drake.blocks import BlockSpec
from formation_drake.errors import UserError
from formation_drake.evaluation.verdict import (
    applied_torque,
    run_failure,
    run_verdict,
    torque_limits,
    verdict_cells,
)

if TYPE_CHECKING:
    from formation_drake.builder import BuiltDiagram
    from formation_drake.scenario import Scenario
    from formation_drake.simulate import RunResult


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def failed_row(
    spec: RunSpec, exc: BaseException, wall_time: float | None = None, name: str | None = None
) -> dict:
    """The row of a run that raised `exc` before producing a result.

    Args:
        spec: the run.
        exc: what it raised.
        wall_time: the time until the failure [s].
        name: the controller block's name, if the diagram was built (the name an ok
            run's row has; otherwise it is resolved from the spec, `controller_name`).
    """
    row = _spec_row(spec)
    row.update(
        controller=spec.label or name or controller_name(spec),
        status=STATUS_FAILED,
        error=_error_text(exc),
        verdict="",
        wall_time=wall_time,
        realtime_factor=None,
        num_robots=None,
        init_time=None,
        total_path=None,
        longest_path=None,
    )
    return row


def controller_name(spec: RunSpec) -> str:
    """The name a row gives the spec's controller: its label, or the block's own name.

    A file block is named as an ok run names it (``my_block`` for ``/path/my_block.py``),
    not by its path; a block that cannot be resolved (the reason its run failed) keeps
    the name as given.

    Args:
        spec: the run.
    """
    c = spec.controller
    if spec.label:
        return spec.label
    text = c.name if isinstance(c, BlockSpec) else c
    if not text:
        return ""
    from formation_drake.registry import block_name

    try:
        return block_name("controller", text)
    except Exception:  # noqa: BLE001 - the row must still be written
        return Path(str(text).partition(":")[0]).stem if ".py" in str(text) else str(text)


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
    "failed" and error "<ExceptionType>: message". A run that finished has status "ok"
    and its verdict (`formation_drake.evaluation.verdict.run_verdict`) in the ``verdict`` column,
    "ok" or "failed" with the problems in ``error`` (``verdict failed: ...``); whether a
    row's run failed is `verdict.run_failure` (docs/failures.md "What counts as a failed
    run"). The controller is named by its label or the block's own name (``my_ctrl``),
    never by a file's path, whether the run failed or not. `wall_time` is the simulation's
    (initialization, allocation and integration; `RunResult.wall_time`) for an ok run,
    the time until the failure for a failed one.

    Args:
        spec: the run.
        log_dir: if given, the run's logs are written atomically to
            ``<log_dir>/<run_id>/log.npz`` (the format of `run`, for figures).
    """
    from formation_drake.pipeline import simulate_spec

    t0 = time.perf_counter()
    seen: dict = {}
    try:
        s, built, result = simulate_spec(
            spec,
            log_dir,
            on_built=lambda b: seen.update(num_robots=b.num_robots, name=b.controller_name),
        )
        problems = result_verdict(s, built, result)
    except Exception as exc:  # a run-level failure is data, not a crash of the batch
        row = failed_row(spec, exc, wall_time=time.perf_counter() - t0, name=seen.get("name"))
        row["num_robots"] = seen.get("num_robots")
        return row
    a = result.allocation
    row = _spec_row(spec)
    row.update(
        # The label, or the block's own name (``my_ctrl``), not its path.
        controller=spec.label or result.controller,
        duration=float(result.duration),
        status=STATUS_OK,
        **verdict_cells(problems),
        wall_time=float(result.wall_time),
        realtime_factor=float(result.realtime_factor),
        num_robots=int(result.num_robots),
        init_time=float(a.init_time),
        total_path=float(a.total_path),
        longest_path=float(a.longest_path),
    )
    row.update(flatten_metrics(result.metrics))
    return row


def result_verdict(s: Scenario, built: BuiltDiagram, result: RunResult) -> list[str]:
    """The verdict's problem lines of a finished study run, as `run` prints them
    (docs/failures.md "A failed run says so").

    Args:
        s: the run's scenario.
        built: its diagram (the plant's own torque limit).
        result: the finished run.
    """
    limits = torque_limits(s, built.plant)
    torque = applied_torque(result.logs, limits, result.tracking_start)
    return run_verdict(result.metrics, torque, tuple(s.metrics.settle_band))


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
        """A LocalCluster of `workers` processes on 127.0.0.1 and its client.

        Its worker processes never see SIGINT (docs/failures.md "Signals"): a Ctrl-C in a
        terminal reaches the whole process group, and a worker would print its own
        KeyboardInterrupt traceback; the parent alone decides and closes the cluster.
        The cluster's event-loop thread, which starts (and restarts) the workers, is
        created with SIGINT blocked, and a process inherits the signal mask of the
        thread that started it (across exec too). This thread blocks SIGINT only while
        the cluster starts; a Ctrl-C meanwhile is held and raised right after. The
        multiprocessing resource tracker is started first, here: started by the first
        worker's spawn, it would unblock SIGINT in the event-loop thread.
        """
        import logging
        import signal
        from multiprocessing import resource_tracker

        from distributed import Client, LocalCluster

        resource_tracker.ensure_running()
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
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
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        self._own_client = Client(self._cluster)

    def close(self) -> None:
        """Close the client and the local cluster this object started (not a given one)."""
        if self._own_client is not None:
            self._own_client.close()
        if self._cluster is not None:
            self._cluster.close()


def open_table(path: Path, specs: Iterable[RunSpec]) -> tuple[ResultTable, int]:
    """The results table at `path`, repaired, and how many of `specs` it still lacks."""
    table = ResultTable(path)
    table.repair()
    done = table.completed_run_ids()
    return table, len({s.run_id for s in specs} - done)


def where_runs(workers: int | None, scheduler: str | None, local: str) -> str:
    """Where a study's runs execute, for its first line ("on a local cluster", ...)."""
    if workers == 0:
        return "in this process"
    return f"on {scheduler}" if scheduler else local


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
            failed += run_failure(row) is not None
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
        export_parquet(table.path, rows)
    latest = {row["run_id"]: row for row in rows}
    return [latest[s.run_id] for s in specs]
