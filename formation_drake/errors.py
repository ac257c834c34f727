"""User-facing errors and the exit-status contract of every verb (README "Exit statuses").

Every verb's main is wrapped in `cli_entry`, which maps what can go wrong to one line on
stderr and one of the statuses below, never to a traceback:

    0    every run ok
    2    user error (bad option, scenario, value; a folder that cannot be written)
    3    a run crashed, diverged or failed its verdict (formation_drake/evaluation/verdict.py), in
         any verb, after every result is written; --allow-failures makes it 0
    130  interrupted by Ctrl-C (SIGINT)
    143  terminated by SIGTERM (a scheduler, `timeout`, systemd)
    141  stdout closed early (`| head`): nothing more is said, as Unix tools do

`EXIT_STATUS_RULE` says this in one sentence; README "Exit statuses", docs/extending.md,
docs/failures.md and every verb's ``--help`` repeat it word for word (a test checks).
"""

from __future__ import annotations

import argparse
import errno
import functools
import os
import signal
import sys
from collections.abc import Callable
from typing import TypeVar

EXIT_OK = 0
EXIT_USER_ERROR = 2
EXIT_RUN_FAILED = 3
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141
EXIT_TERMINATED = 143

# The exit-status contract in one sentence, repeated word for word by README "Exit
# statuses", docs/extending.md, docs/failures.md and every verb's --help (`help_epilog`).
EXIT_STATUS_RULE = (
    "Exit status: 0 when every run is ok; 2 for a user error (one line starting with "
    "error:); 3 when a run diverged or failed its verdict, or a study's run crashed (in "
    "tune: a held-out run, or no trial completed), once every result is written, and "
    "--allow-failures makes a study's failed runs and run's failed verdict 0; 130 on "
    "Ctrl-C, 143 on SIGTERM and 141 when stdout is closed early."
)

INTERRUPTED_LINE = "interrupted: results written so far are kept"
TERMINATED_LINE = "terminated (SIGTERM): results written so far are kept"

F = TypeVar("F", bound=Callable[..., int | None])


def help_epilog(epilog: str) -> str:
    """A verb's ``--help`` epilog with `EXIT_STATUS_RULE` as its last paragraph.

    The parser must print its epilog as written (``RawDescriptionHelpFormatter``):
    argparse's own wrapping would split ``--allow-failures`` at its hyphens.

    Args:
        epilog: the verb's own epilog (examples, notes).
    """
    import textwrap

    rule = textwrap.fill(EXIT_STATUS_RULE, width=88, break_on_hyphens=False)
    return epilog.rstrip("\n") + "\n\n" + rule + "\n"


def failed_runs_line(failed: int, total: int, where: str, allow_failures: bool) -> str:
    """The last line of a verb whose runs failed: ``error:`` (exit 3) or ``warning:``.

    Args:
        failed: how many runs failed (`formation_drake.evaluation.verdict.run_failure`).
        total: how many runs there were.
        where: where they are listed (``comparison.md``, a table's path).
        allow_failures: --allow-failures was given (exit 0, a warning).
    """
    kind = "warning" if allow_failures else "error"
    return (
        f"{kind}: {failed} of {total} runs failed (listed in {where}; {exit_note(allow_failures)})"
    )


def exit_note(allow_failures: bool) -> str:
    """What a failed run's last line says about the exit status (`EXIT_STATUS_RULE`).

    Args:
        allow_failures: --allow-failures was given.
    """
    if allow_failures:
        return "--allow-failures: exit status 0"
    return "exit status 3; --allow-failures exits 0"


class UserError(Exception):
    """An error the user caused (bad scenario, bad option, bad number).

    The message names the offending field or value; verbs print it on one line and exit
    with status 2, never with a traceback.
    """


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the error contract: a bad option is one ``error:`` line and exit 2.

    Plain argparse prints its whole usage block before the message; the verbs'
    ``cli_entry`` prints the UserError raised here as one line instead.
    """

    def error(self, message: str):  # type: ignore[override]
        raise UserError(f"{message} (see --help)")


class DivergenceError(Exception):
    """The simulation left the finite or physically plausible range.

    Carries the simulated time and the first robot index at which it happened (0-based;
    the message names the robot f1..fN, as every table and figure does).
    """

    def __init__(self, time: float, robot: int, detail: str) -> None:
        super().__init__(f"simulation diverged at t = {time:.4f} s, robot f{robot + 1}: {detail}")
        self.time = time
        self.robot = robot
        self.detail = detail


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived. A KeyboardInterrupt, so that every clean-up written for Ctrl-C
    (temporary files removed, workers and clusters stopped) runs for it too."""


# Set by the SIGTERM handler; read where a lost Terminated must still stop the verb.
_terminated = False


def _raise_terminated(signum: int, frame: object) -> None:
    global _terminated
    _terminated = True
    raise Terminated()


def raise_if_terminated() -> None:
    """Raise `Terminated` if SIGTERM arrived but its exception was lost on the way.

    Python drops an exception raised inside some callbacks ("Exception ignored in": fork
    hooks, finalizers, logging's lock release), so the handler's Terminated can die
    there and the verb would go on and exit 0. The output stages call this between
    stages, and `cli_entry` checks the same flag when the verb returns.
    """
    if _terminated:
        raise Terminated()


def handle_sigterm() -> object:
    """Turn SIGTERM into `Terminated` in this process (and in the processes it forks).

    Returns the previous handler (for `signal.signal`), or None off the main thread,
    where Python allows no handler and nothing is changed.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


def _interruption(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt behind `exc` (itself or its context), if any.

    A Ctrl-C inside a Dask client call can come out as a CancelledError raised while the
    interrupted call unwinds; it is the interruption that the user must see.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__context__ or exc.__cause__
    return None


def os_error_line(e: OSError) -> str:
    """One line for an OS error: what failed, on which path, and what to do."""
    where = f" {e.filename}" if e.filename else ""
    what = e.strerror or str(e)
    hint = {
        errno.ENOSPC: "free some space or write elsewhere with --out",
        errno.EDQUOT: "free some space or write elsewhere with --out",
        errno.EACCES: "choose a folder you can write with --out, or run from one",
        errno.EPERM: "choose a folder you can write with --out, or run from one",
        errno.EROFS: "choose a writable folder with --out",
    }.get(e.errno, "")
    return f"cannot write{where}: {what}" + (f" ({hint})" if hint else "")


_stdout_closed = False


def say(*parts: object, flush: bool = False) -> None:
    """print() to stdout that survives its reader going away (`| head -1`).

    The first broken pipe points stdout at /dev/null and the verb goes on writing its
    files; `cli_entry` then exits with EXIT_BROKEN_PIPE, printing nothing more.
    """
    global _stdout_closed
    if _stdout_closed:
        return
    try:
        print(*parts, flush=flush)
    except BrokenPipeError:
        _stdout_closed = True
        _quiet_stdout()


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the final flush says nothing."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def cli_entry(main: F) -> Callable[..., int]:
    """Wrap a verb's main: every expected failure becomes one line and its exit status.

    UserError -> 2; DivergenceError -> 3; SIGINT -> 130, SIGTERM -> 143 (SIGTERM is
    handled like Ctrl-C while the verb runs); an OSError (full disk, no permission) ->
    one ``error:`` line and 2; stdout closed by its reader -> 141 and nothing printed.
    """

    @functools.wraps(main)
    def wrapper(*args: object, **kwargs: object) -> int:
        global _stdout_closed, _terminated
        _stdout_closed = False
        _terminated = False
        previous = handle_sigterm()
        try:
            return _run(*args, **kwargs)
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)

    def _run(*args: object, **kwargs: object) -> int:
        try:
            rc = main(*args, **kwargs)
        except UserError as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_USER_ERROR
        except DivergenceError as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_RUN_FAILED
        except BrokenPipeError:
            _quiet_stdout()
            return EXIT_BROKEN_PIPE
        except OSError as e:
            if e.errno == errno.EPIPE:
                _quiet_stdout()
                return EXIT_BROKEN_PIPE
            print(f"error: {os_error_line(e)}", file=sys.stderr)
            return EXIT_USER_ERROR
        except BaseException as e:
            stop = _interruption(e)
            if stop is None:
                raise
            return _interrupted(stop)
        if _terminated:  # signalled, but its Terminated was dropped in a callback
            return _interrupted(Terminated())
        rc = EXIT_OK if rc is None else int(rc)
        try:  # what is still buffered: a reader gone now must not fail the exit
            sys.stdout.flush()
        except BrokenPipeError:
            _quiet_stdout()
            return EXIT_BROKEN_PIPE if rc == EXIT_OK else rc
        except (OSError, ValueError):
            pass
        return EXIT_BROKEN_PIPE if _stdout_closed and rc == EXIT_OK else rc

    return wrapper


def _interrupted(stop: KeyboardInterrupt) -> int:
    terminated = isinstance(stop, Terminated)
    try:
        print(TERMINATED_LINE if terminated else INTERRUPTED_LINE, file=sys.stderr)
    except (OSError, ValueError):
        pass
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


def exit_process(rc: int) -> None:
    """End a verb's process with status `rc`, skipping the interpreter's teardown.

    Freeing the loaded modules (numba's compiled kernels, Drake, matplotlib) costs 0.5-1 s
    at exit and writes nothing. The exit handlers (`atexit`: multiprocessing, logging,
    temporary folders) still run and stdout and stderr are flushed; every file a verb
    writes is complete before it returns. With a non-daemon thread still running, the
    normal exit (which waits for it) is used instead.
    """
    import atexit
    import os
    import threading

    if any(
        t.is_alive() and not t.daemon
        for t in threading.enumerate()
        if t is not threading.main_thread()
    ):
        sys.exit(rc)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said
            pass
    os._exit(rc)
