"""After `run` has written its results: keep Meshcat serving the recording (docs/visualization.md).

A Meshcat server lives only as long as its process. So that the URL that `run` prints
can still be opened once the run is over, `run` (with Meshcat on and a terminal on
stdin) waits here after the results are written. The finished recording has been
published to the live server (`Meshcat.PublishRecording`), so a browser at the URL can
play, pause and scrub it. The wait ends on Enter, on Ctrl-C, at end of input (Ctrl-D) or
after `simulation.meshcat_wait` seconds without a key press; every one of them is a
normal exit (status 0: the results are already written).

Without a terminal on stdin (CI, pipes, `sweep`/`compare` workers, a background job) the
wait is skipped, so scripts are never held up.
"""

from __future__ import annotations

import os
import select
import sys
import time
from typing import TextIO

WAIT_LINE = "Meshcat is showing the recording at {url} \u2014 press Enter to exit"
# The wait looks at stdin in slices of this many seconds: a Ctrl-C whose signal the
# kernel hands to one of Meshcat's server threads (not the main one, whose select() it
# would interrupt) still ends the wait within a slice.
POLL_SLICE = 0.25


def can_wait(stdin: TextIO | None) -> bool:
    """True if `stdin` is a terminal this process may read from without being stopped.

    False for anything that is not a TTY (a pipe, a file, /dev/null, a closed or missing
    stdin) and for a background job of a shell (reading the terminal would stop it with
    SIGTTIN).
    """
    if stdin is None:
        return False
    try:
        fd = stdin.fileno()
    except (AttributeError, OSError, ValueError):
        return False
    if not os.isatty(fd):
        return False
    try:
        return os.tcgetpgrp(fd) == os.getpgrp()
    except OSError:
        # A terminal that is not our controlling terminal: reading it cannot stop us.
        return True


def wait_for_exit(
    url: str, timeout: float, stdin: TextIO | None = None, out: TextIO | None = None
) -> str:
    """Print the one-line prompt and block until the user is done; returns why it ended.

    Args:
        url: the Meshcat URL to show.
        timeout: the longest wait without a key press [s]; 0 (or less) does not wait.
        stdin: the terminal to read (default sys.stdin).
        out: where the prompt goes (default sys.stdout).

    Returns:
        "skipped" (no wait: timeout 0 or stdin not a usable terminal, nothing printed),
        "enter", "eof" (Ctrl-D), "interrupt" (Ctrl-C) or "timeout".
    """
    stdin = sys.stdin if stdin is None else stdin
    out = sys.stdout if out is None else out
    if not timeout > 0 or not can_wait(stdin):
        return "skipped"
    deadline = time.monotonic() + timeout
    try:
        print(WAIT_LINE.format(url=url), file=out, flush=True)
        while (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select([stdin], [], [], min(left, POLL_SLICE))
            if ready:
                return "enter" if stdin.readline() else "eof"
    except KeyboardInterrupt as e:
        from formation_drake.errors import Terminated

        if isinstance(e, Terminated):  # not the user at the keyboard: exit 143 as asked
            raise
        print(file=out, flush=True)
        return "interrupt"
    print(
        f"no key pressed for {timeout:g} s (simulation.meshcat_wait): exiting",
        file=out,
        flush=True,
    )
    return "timeout"
