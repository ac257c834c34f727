"""User-facing errors and the exit-status contract of every verb (SPEC section 10)."""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable
from typing import TypeVar

EXIT_USER_ERROR = 2

F = TypeVar("F", bound=Callable[..., int | None])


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

    Carries the simulated time and the first robot index at which it happened.
    """

    def __init__(self, time: float, robot: int, detail: str) -> None:
        super().__init__(f"simulation diverged at t = {time:.4f} s, robot {robot}: {detail}")
        self.time = time
        self.robot = robot
        self.detail = detail


def cli_entry(main: F) -> Callable[..., int]:
    """Wrap a verb's main: a UserError or DivergenceError becomes one line and exit 2/3."""

    @functools.wraps(main)
    def wrapper(*args: object, **kwargs: object) -> int:
        try:
            rc = main(*args, **kwargs)
        except UserError as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_USER_ERROR
        except DivergenceError as e:
            print(f"error: {e}", file=sys.stderr)
            return 3
        except KeyboardInterrupt:
            print("interrupted: results written so far are kept", file=sys.stderr)
            return 130
        return 0 if rc is None else int(rc)

    return wrapper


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
