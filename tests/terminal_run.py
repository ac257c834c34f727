"""`python -m formation_drake.run` with a pseudo-terminal on stdin, as a user's shell runs it.

Used by tests/test_run_cli.py and tests/test_browser.py (the Meshcat URL can be
opened while `run` waits). stdout is a pipe that the test reads; stdin is the slave side
of a pty, so `run` sees a terminal; writing to the master side types into it.
"""

from __future__ import annotations

import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
WAIT_RE = re.compile(
    r"Meshcat is showing the recording at (http://\S+) \u2014 press Enter to exit"
)


class TerminalRun:
    """A `run` child process with a pty on stdin; use as a context manager (always killed)."""

    def __init__(self, *args: str) -> None:
        self._master, slave = os.openpty()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "formation_drake.run", *args],
            cwd=REPO,
            env=env,
            stdin=slave,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # Ctrl-C of the test runner does not reach it
        )
        os.close(slave)
        self.output = b""

    def __enter__(self) -> TerminalRun:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self.proc.stdout.close()
        os.close(self._master)

    @property
    def text(self) -> str:
        return self.output.decode(errors="replace")

    def read_until(self, pattern: re.Pattern, timeout: float) -> re.Match | None:
        """Read stdout until `pattern` matches (returned), end of output or `timeout` (None)."""
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout
        while (m := pattern.search(self.text)) is None:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                chunk = os.read(fd, 65536)
                if not chunk:
                    return None
                self.output += chunk
        return m

    def type(self, data: bytes) -> None:
        """Type `data` into the terminal (b"\\n" is Enter)."""
        os.write(self._master, data)

    def finish(self, timeout: float) -> int:
        """Wait for the exit status, reading the rest of stdout."""
        self.proc.wait(timeout=timeout)
        self.read_until(re.compile(r"(?!)"), timeout=1.0)
        return self.proc.returncode
