"""`run` waiting with Meshcat after the results are written, on a pseudo-terminal."""

from __future__ import annotations

import io
import os
import signal
import threading
import time

import pytest

from formation_drake.pipeline.meshcat_wait import WAIT_LINE, can_wait, wait_for_exit

# Each test runs `run` on a pseudo-terminal and waits for Meshcat.
pytestmark = pytest.mark.slow

URL = "http://localhost:7000"


@pytest.fixture
def terminal():
    """(master fd, slave side opened as a text file): a terminal to wait on and type into."""
    master, slave = os.openpty()
    with os.fdopen(slave, "r") as tty:
        yield master, tty
    os.close(master)


def test_no_terminal_no_wait(tmp_path) -> None:
    out = io.StringIO()
    with open(os.devnull) as devnull:
        t0 = time.monotonic()
        assert wait_for_exit(URL, 30.0, stdin=devnull, out=out) == "skipped"
    r, w = os.pipe()
    with os.fdopen(r) as pipe:
        assert not can_wait(pipe)
    os.close(w)
    assert not can_wait(None) and not can_wait(io.StringIO())
    assert time.monotonic() - t0 < 1.0 and out.getvalue() == ""


def test_zero_timeout_does_not_wait(terminal) -> None:
    _, tty = terminal
    out = io.StringIO()
    assert can_wait(tty)
    assert wait_for_exit(URL, 0.0, stdin=tty, out=out) == "skipped" and out.getvalue() == ""


@pytest.mark.parametrize(("key", "why"), [(b"\n", "enter"), (b"\x04", "eof")])
def test_enter_or_ctrl_d_ends_the_wait(terminal, key: bytes, why: str) -> None:
    master, tty = terminal
    out = io.StringIO()
    threading.Timer(0.2, os.write, (master, key)).start()
    t0 = time.monotonic()
    assert wait_for_exit(URL, 30.0, stdin=tty, out=out) == why
    assert 0.15 < time.monotonic() - t0 < 10.0
    assert out.getvalue() == WAIT_LINE.format(url=URL) + "\n"
    assert out.getvalue().startswith(f"Meshcat is showing the recording at {URL} ")


def test_idle_timeout_ends_the_wait(terminal) -> None:
    _, tty = terminal
    out = io.StringIO()
    t0 = time.monotonic()
    assert wait_for_exit(URL, 0.3, stdin=tty, out=out) == "timeout"
    assert time.monotonic() - t0 >= 0.3
    assert "no key pressed for 0.3 s (simulation.meshcat_wait): exiting" in out.getvalue()


def test_ctrl_c_ends_the_wait(terminal) -> None:
    _, tty = terminal
    out = io.StringIO()
    threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)).start()
    assert wait_for_exit(URL, 30.0, stdin=tty, out=out) == "interrupt"


@pytest.mark.parametrize(("how", "waits"), [("stop", True), ("ctrl_c", False)])
def test_interactive_run_waits_after_stop_not_after_ctrl_c(
    how: str, waits: bool, tmp_path, monkeypatch
) -> None:
    """`run --interactive`: the Stop button leaves the recording on show, Ctrl-C quits."""
    from test_live_tuning import press

    import formation_drake.pipeline.meshcat_wait as meshcat_wait
    from formation_drake.cli.run import execute_run
    from formation_drake.scenario import load_scenario

    calls = []
    monkeypatch.setattr(meshcat_wait, "wait_for_exit", lambda *a: calls.append(a))

    def hook(tuner) -> None:
        if how == "stop":
            press(tuner._meshcat)
        else:  # Ctrl-C during the first chunk
            apply = tuner.apply
            tuner.apply = lambda ctx: (os.kill(os.getpid(), signal.SIGINT), apply(ctx))[1]

    s = load_scenario("triangle_line")
    s.simulation.meshcat_wait = 42.0
    result = execute_run(
        s,
        tmp_path,
        interactive=True,
        quiet=True,
        browser_wait=0.0,
        tuner_hook=hook,
        keep_serving=True,
    )
    assert result.duration == pytest.approx(0.05)  # stopped after the first chunk
    assert (tmp_path / "index.html").is_file()
    if waits:
        assert len(calls) == 1 and calls[0][0].startswith("http://localhost:")
        assert calls[0][1] == 42.0
    else:
        assert calls == []
