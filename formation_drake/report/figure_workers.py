"""Draw a run's figures in forked worker processes, while the run writes its other files.

Matplotlib's text layout holds the GIL, so the figures of a run cannot overlap in threads;
in forked processes they can (a fork inherits the logs and the imported matplotlib, so
nothing is pickled or imported again). `run_concurrently` forks one worker per task, does
the caller's own work in the parent meanwhile (log.npz, the diagram, metrics.json) and
then collects every worker's return value.

Failure and atomicity: each task writes its files through `atomic_io`, so a task that
fails leaves no half-written file. The parent waits for every worker before it returns or
raises, so nothing is still writing when the run's page is written (last) or the error
is printed. A worker's exception is raised again in the parent, as the same exception
when it can be pickled (a `UserError` stays one line and exit status 2), with the
worker's traceback as a note; a worker that dies without an answer (killed, crashed)
raises `FigureWorkerError` naming its task and exit status. Nothing waits forever on a
dead worker: its end of the pipe closes when it dies.

Signals (docs/failures.md "Signals"): a worker ignores SIGINT, so a Ctrl-C in a terminal,
which reaches the whole process group, interrupts only the parent; the parent then stops
its workers with SIGTERM, on which a worker removes its temporaries and ends without a
word (no traceback of its own), and the parent prints the verb's one ``interrupted:``
line.

Forking is used on Linux when the process may run on two or more CPUs and the machine has
one to spare (1-minute load average below the number of usable CPUs): measured, the
workers shorten the output stage only when a core is free, and on a busy machine they
lengthen it and cost 10-25 % more CPU (docs/performance.md). Elsewhere (macOS, Windows:
no safe fork) or on one CPU the tasks run one after another in the process itself, with
the same files. `FORMATION_DRAKE_FIGURE_WORKERS=1` forks whatever the load, `=0` never.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import traceback
from collections.abc import Callable

# Environment variable: "1" always forks workers (where fork is safe), "0" never; unset:
# fork when a CPU is free.
ENV_SWITCH = "FORMATION_DRAKE_FIGURE_WORKERS"
# Held back while a worker is forked (see run_concurrently).
STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class FigureWorkerError(RuntimeError):
    """A figure worker failed in a way that cannot be raised again as its own exception."""


def workers_enabled() -> bool:
    """Whether `run_concurrently` forks: Linux, two or more usable CPUs and (unless
    FORMATION_DRAKE_FIGURE_WORKERS says 1 or 0) a 1-minute load below their number."""
    switch = os.environ.get(ENV_SWITCH, "").strip()
    if switch == "0" or not sys.platform.startswith("linux"):
        return False
    cpus = len(os.sched_getaffinity(0))
    if cpus < 2:
        return False
    return switch == "1" or os.getloadavg()[0] < cpus


def run_concurrently(
    tasks: dict[str, Callable[[], object]],
    parent_work: Callable[[], None] | None = None,
    parallel: bool | None = None,
) -> dict[str, object]:
    """Run each task in its own forked process and `parent_work` here meanwhile.

    Args:
        tasks: name -> a function without arguments (it is not pickled: the fork
            inherits it); its return value must be picklable. The name labels errors.
        parent_work: what the parent does while the workers draw.
        parallel: fork (True) or run everything in order in this process (False);
            None: `workers_enabled()`.

    Returns:
        name -> the task's return value, in the order of `tasks`.

    Raises:
        The first failed task's exception (in the order of `tasks`), after every worker
        has ended; an exception of `parent_work` likewise, after the workers ended.
    """
    if parallel is None:
        parallel = workers_enabled()
    if not parallel:
        results = {name: task() for name, task in tasks.items()}
        if parent_work is not None:
            parent_work()
        return results
    import gc
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    workers = []
    # Frozen objects are left out of the workers' garbage collections, which would
    # otherwise write to (and so copy) every page of the inherited heap.
    gc.freeze()
    try:
        for name, task in tasks.items():
            receive, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_worker, args=(send, task), name=f"figure {name}")
            # A Ctrl-C or SIGTERM inside fork's own callbacks would be swallowed there
            # ("Exception ignored"); held until the fork is done, it interrupts here.
            signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
            try:
                proc.start()
            finally:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
            send.close()  # the parent keeps only the reading end: EOF when the worker dies
            workers.append((name, proc, receive))
        gc.unfreeze()
        if parent_work is not None:
            parent_work()
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM here: the workers ignore SIGINT, stop them
        _stop(workers)
        raise
    finally:
        gc.unfreeze()
        answers = _collect(workers)
    results: dict[str, object] = {}
    for name, _, _ in workers:
        status, value = answers[name]
        if status != "ok":
            raise _error(name, status, value)
        results[name] = value
    return results


def _worker(send, task: Callable[[], object]) -> None:
    """In the forked child: run the task, send ("ok", value) or ("error", details).

    SIGINT is ignored (set before the signals blocked over the fork are let in, so a
    Ctrl-C that arrived meanwhile is dropped too): the parent decides and stops the
    worker with SIGTERM, which raises `errors.Terminated` here; its temporaries go, and
    nothing is printed, even if the parent no longer listens. Once it has answered, a
    SIGTERM ends it at once.
    """
    from formation_drake.errors import handle_sigterm

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    handle_sigterm()
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # blocked over the fork
    try:
        try:
            value = task()
            answer: tuple = ("ok", value)
        except BaseException as e:  # noqa: BLE001 - everything goes back to the parent
            try:
                exc = pickle.dumps(e)
                pickle.loads(exc)
            except Exception:  # noqa: BLE001 - an exception that does not travel
                exc = None
            answer = ("error", (exc, f"{type(e).__name__}: {e}", traceback.format_exc()))
        send.send(answer)
    except BaseException:  # noqa: BLE001 - stopped while answering, or the parent left
        pass
    finally:
        # Answered: a SIGTERM from now on ends the process at once, quietly (its files
        # are complete), instead of raising in multiprocessing's exit code.
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        try:
            send.close()
        except BaseException:  # noqa: BLE001 - a second signal while closing
            pass


def _stop(workers: list) -> None:
    """Ask every live worker to stop (SIGTERM: each removes its temporaries)."""
    for _, proc, _ in workers:
        if proc.is_alive():
            proc.terminate()


def _collect(workers: list) -> dict[str, tuple[str, object]]:
    """Every worker's answer; waits for all of them (a dead worker answers with EOF)."""
    answers: dict[str, tuple[str, object]] = {}
    try:
        for name, proc, receive in workers:
            try:
                answers[name] = receive.recv()
            except EOFError:
                proc.join()
                answers[name] = ("died", proc.exitcode)
            finally:
                receive.close()
    except BaseException:  # Ctrl-C while waiting: the workers ignore it; stop them
        _stop(workers)
        for _, proc, _ in workers:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        raise
    for _, proc, _ in workers:
        proc.join()
    return answers


def _error(name: str, status: str, value: object) -> BaseException:
    """The exception the parent raises for a failed task."""
    if status == "died":
        how = f"signal {-value}" if isinstance(value, int) and value < 0 else f"status {value}"
        return FigureWorkerError(f"{name}: the figure worker died ({how}) before answering")
    exc_bytes, summary, worker_traceback = value
    if exc_bytes is not None:
        exc = pickle.loads(exc_bytes)
        exc.add_note(f"(raised while drawing {name} in a figure worker:)\n{worker_traceback}")
        return exc
    err = FigureWorkerError(f"{name}: {summary}")
    err.add_note(worker_traceback)
    return err
