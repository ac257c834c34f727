"""Faults a run survives (docs/failures.md): broken tools, signals, corrupted tables, a full
disk, unwritable folders, a closed stdout, an earlier run's folder, failed runs.

Each case checks the exit status, the exact line the user sees and which files are there.
Runs are short (triangle_line without allocation, 2 s or less) to keep the suite fast.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from formation_drake.batch import ROW_CHECK, ResultTable
from formation_drake.errors import (
    EXIT_BROKEN_PIPE,
    EXIT_RUN_FAILED,
    EXIT_TERMINATED,
    EXIT_USER_ERROR,
    TERMINATED_LINE,
    UserError,
    cli_entry,
)

# Each test runs a verb in a subprocess and signals, fills or cuts it.
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
FAILING_BLOCK = REPO / "tests" / "data" / "raises_at_half_second.py"
# Short runs fail their verdict (they cannot settle); the faults here are others, so
# --allow-failures keeps their exit status 0 (test_failed_runs.py checks the 3).
UNSETTLED_RUN = ("triangle_line", "--set", "allocation.enabled=false", "--no-meshcat", "--no-wait")
SHORT = (*UNSETTLED_RUN, "--allow-failures")


def _env(**extra: str) -> dict[str, str]:
    return dict(os.environ, PYTHONUNBUFFERED="1", **extra)


def _last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# ----------------------------------------------------------- results first, decorations after


def test_a_failing_dot_is_one_warning_and_the_run_keeps_its_results(
    tmp_path: Path, run_verb
) -> None:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "dot"
    fake.write_text('#!/bin/sh\necho "dot: broken install" >&2\nexit 1\n')
    fake.chmod(0o755)
    out = tmp_path / "run"
    env = _env(PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    proc = run_verb("run", *SHORT, "--duration", "2", "--out", str(out), env=env)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    warning = (
        f"warning: diagram.svg: not drawn, Graphviz's {fake} exited with status 1 "
        "(dot: broken install); check the Graphviz install (`dot -V`, "
        "`apt-get install --reinstall graphviz`); diagram.dot is there"
    )
    assert warning in proc.stderr.splitlines()
    for name in ("log.npz", "metrics.json", "diagram.dot", "trajectory.png", "index.html"):
        assert (out / name).is_file(), name
    assert not (out / "diagram.svg").exists()
    assert _temporaries(out) == []
    page = (out / "index.html").read_text()
    assert "Missing outputs:" in page and "exited with status 1" in page
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["formation"]["max_abs_torque"] == metrics["torque"]["max_abs_commanded"]


def test_optional_stage_failure_becomes_a_warning_not_an_error(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    from formation_drake.cli import run
    from formation_drake.report import run_outputs

    def broken(*args, **kwargs):
        raise ValueError("no such colormap\nsecond line")

    monkeypatch.setattr(run_outputs, "plot_trajectory", broken)
    monkeypatch.setenv("FORMATION_DRAKE_FIGURE_WORKERS", "0")
    out = tmp_path / "run"
    assert run.main([*SHORT, "--duration", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert (
        "warning: trajectory.png: not written (ValueError: no such colormap; check the "
        "installed matplotlib and Drake)"
    ) in err
    assert (out / "metrics.json").is_file() and (out / "velocity_errors.png").is_file()
    assert not (out / "trajectory.png").exists()
    assert "trajectory.png: not written" in (out / "index.html").read_text()


# ----------------------------------------------------------------------------------- signals


def _start(*args: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "formation_drake.run", *args],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env or _env(),
    )


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120) -> None:
    t_end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < t_end, f"{path} never appeared"
        time.sleep(0.005)


def test_sigterm_during_simulate_is_one_line_and_exit_143(tmp_path: Path) -> None:
    out = tmp_path / "run"
    # Real-time pacing keeps the simulation going long enough to be signalled inside it.
    proc = _start(*SHORT, "--duration", "30", "--realtime", "--out", str(out))
    _wait_for(out, proc)
    time.sleep(5.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_TERMINATED, err
    assert _last_line(err) == TERMINATED_LINE
    assert "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == []


def test_sigterm_while_outputs_are_written_keeps_finished_files_only(tmp_path: Path) -> None:
    out = tmp_path / "run"
    # Forked figure workers: the temporaries of the figures they draw must go too.
    env = _env(FORMATION_DRAKE_FIGURE_WORKERS="1")
    proc = _start(*SHORT, "--duration", "2", "--out", str(out), env=env)
    _wait_for(out / "metrics.json", proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_TERMINATED, err
    assert _last_line(err) == TERMINATED_LINE
    assert _temporaries(out) == []
    assert json.loads((out / "metrics.json").read_text())["scenario"] == "triangle_line"
    assert np.load(out / "log.npz")["t"].size > 0
    assert not (out / "index.html").exists()  # the page is the last file


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_sigterm_whose_exception_a_callback_dropped_still_exits_143(capsys) -> None:
    # The handler's Terminated raised inside a finalizer is dropped by Python ("Exception
    # ignored in"), as in a fork hook or logging's lock release; the verb must still stop.
    class SignalsWhenFreed:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10_000):  # the handler runs here, inside __del__
                pass

    steps = []

    @cli_entry
    def verb() -> int:
        obj = SignalsWhenFreed()
        del obj
        steps.append("went on")
        return 0

    assert verb() == EXIT_TERMINATED
    assert steps == ["went on"]  # the exception really was dropped
    assert capsys.readouterr().err.strip().splitlines()[-1] == TERMINATED_LINE


# ------------------------------------------------------------------- a table that checks itself


def _table_with_rows(path: Path, n: int = 3) -> ResultTable:
    table = ResultTable(path)
    for k in range(n):
        table.append({"run_id": f"run{k}", "status": "ok", "error": "", "wall_time": 0.5 + k})
    return table


def _lines(path: Path) -> list[bytes]:
    return path.read_bytes().split(b"\n")[:-1]


@pytest.mark.parametrize(
    ("corrupt", "line", "reason"),
    [
        # a garbage line appended
        (lambda lines: [*lines, b"garbage,,"], 5, "malformed"),
        # a row cut in the middle and closed with a newline, more rows after it
        (lambda lines: [lines[0], lines[1][:9], *lines[2:]], 2, "malformed"),
        # a cell edited: the field count is right, the row's check is not
        (lambda lines: [lines[0], lines[1], lines[2].replace(b"1.5", b"9.5"), lines[3]], 3,
         "malformed"),
        # bytes that are not UTF-8
        (lambda lines: [lines[0], lines[1], lines[2], b"run2,ok,\xff\xfe"], 4, "not UTF-8 text"),
    ],
)  # fmt: skip
def test_a_row_that_does_not_validate_is_reported_moved_aside_and_run_again(
    tmp_path: Path, capsys, corrupt, line: int, reason: str
) -> None:
    path = tmp_path / "results.csv"
    _table_with_rows(path)
    assert _lines(path)[0].endswith(ROW_CHECK.encode())
    good = _lines(path)
    bad = corrupt(good)
    path.write_bytes(b"\n".join(bad) + b"\n")
    table = ResultTable(path)
    message = f"results.csv line {line}: {reason}, it will be run again"
    assert table.repair() == [message]
    assert capsys.readouterr().err == f"warning: {message} (moved to results.csv.rejected)\n"
    assert _lines(tmp_path / "results.csv.rejected") == [bad[line - 1]]
    rows = table.read(current_only=False)
    kept = {r["run_id"] for r in rows}
    assert len(rows) == len(kept)  # each once
    assert kept == {"run0", "run1", "run2"} - ({f"run{line - 2}"} if line <= 4 else set())
    assert all(ROW_CHECK not in r for r in rows)
    assert table.repair() == []  # the rewritten table validates


def test_a_table_whose_header_is_not_a_results_header_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    path.write_bytes(b"\xff\xfegarbage\nrun0,ok\n")
    with pytest.raises(UserError, match=r"results\.csv line 1: not the header of a results"):
        ResultTable(path).repair()


SWEEP = (
    "--grid",
    "allocation.enabled=false",
    "--grid",
    "initial.poses=[]",
    "--grid",
    "randomization.start_jitter=[0.05, 0.05, 0.02]",
    "--grid",
    "randomization.disturbance_phase=false",
    "--workers",
    "0",
    "--no-progress",
)


def test_sweep_resume_redoes_a_corrupted_row_and_a_failed_run_is_exit_3(
    tmp_path: Path, run_verb
) -> None:
    out = tmp_path / "sweep"
    grid = ("--grid", f"controller.name=fsmc,{FAILING_BLOCK}")
    proc = run_verb("sweep", "triangle_line", *SWEEP, *grid, "--duration", "1", "--out", str(out))
    assert proc.returncode == EXIT_RUN_FAILED, proc.stderr
    # fsmc's 1 s from off-slot starts does not settle: it failed its verdict.
    assert "0 of 2 runs ok, 2 failed (1 crashed, 1 failed its verdict)" in proc.stdout
    assert _last_line(proc.stderr) == (
        f"error: 2 of 2 runs failed (listed in {out / 'results.csv'}; exit status 3; "
        "--allow-failures exits 0)"
    )
    table = out / "results.csv"
    lines = _lines(table)
    ok_line = next(i for i, ln in enumerate(lines) if b",ok," in ln)
    lines[ok_line] = lines[ok_line][: len(lines[ok_line]) // 2]  # cut, closed with a newline
    table.write_bytes(b"\n".join(lines) + b"\n")
    again = run_verb(
        "sweep", "triangle_line", *SWEEP, *grid, "--duration", "1", "--out", str(out),
        "--allow-failures",
    )  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert (
        f"warning: results.csv line {ok_line + 1}: malformed, it will be run again "
        "(moved to results.csv.rejected)"
    ) in again.stderr.splitlines()
    assert "0 already done" in again.stdout and "2 to run" in again.stdout
    rows = ResultTable(table).read(current_only=False)
    assert sorted(r["status"] for r in rows) == ["failed", "ok"]
    assert _lines(out / "results.csv.rejected") == [lines[ok_line]]


# ----------------------------------------------------------------------- OS errors, one line


def test_a_full_disk_is_one_error_line_and_no_half_written_file(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    from formation_drake.cli import run

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np.lib.format, "write_array", full)
    out = tmp_path / "run"
    assert run.main([*SHORT, "--duration", "1", "--out", str(out)]) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert _last_line(err) == (
        f"error: cannot write {out / 'log.npz'}: No space left on device (free some space "
        "or write elsewhere with --out)"
    )
    assert "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == []  # no log.npz, no temporary


def test_an_unwritable_cwd_without_out_is_one_error_line(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    import tempfile

    from formation_drake.cli import preflight, run

    real = tempfile.mkstemp

    def refuse(*args, dir=None, **kwargs):  # noqa: A002 - mkstemp's own name
        if Path(dir).resolve() == tmp_path.resolve():
            raise PermissionError(errno.EACCES, "Permission denied")
        return real(*args, dir=dir, **kwargs)

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(preflight.tempfile, "mkstemp", refuse)
    assert run.main([*SHORT, "--duration", "1"]) == EXIT_USER_ERROR
    assert capsys.readouterr().err == (
        "error: runs/ (the default output folder; give --out): cannot write in .: "
        "Permission denied\n"
    )
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a mode-555 folder anyway")
def test_an_unwritable_cwd_for_real(tmp_path: Path, run_verb) -> None:
    tmp_path.chmod(0o555)
    try:
        proc = run_verb("run", *SHORT, "--duration", "1", cwd=tmp_path)
    finally:
        tmp_path.chmod(0o755)
    assert proc.returncode == EXIT_USER_ERROR
    assert _last_line(proc.stderr).startswith("error: runs/ (the default output folder")


def test_stdout_closed_early_exits_quietly_and_writes_everything(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "formation_drake.run", *SHORT, "--duration", "1"]
        + ["--out", str(out)],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=_env(),
    )
    first = proc.stdout.readline()  # what `| head -1` reads, then it exits
    proc.stdout.close()
    err = proc.stderr.read().decode()
    proc.stderr.close()
    proc.wait(timeout=120)
    # The summary line, with the params the scenario file gives (triangle_line's gains).
    assert first.startswith(
        b"triangle_line with fsmc (loop_gains = [10, 10, 10]) on wheeled: 3 robots, "
        b"1 s simulated in "
    )
    assert proc.returncode == EXIT_BROKEN_PIPE, err
    assert "Traceback" not in err and "BrokenPipe" not in err
    assert (out / "metrics.json").is_file() and (out / "index.html").is_file()


def test_an_existing_out_folder_is_refused_unless_force(tmp_path: Path, capsys) -> None:
    from formation_drake.cli import run

    out = tmp_path / "run"
    out.mkdir()
    (out / "replay.html").write_text("an earlier run's replay")
    (out / "notes.txt").write_text("the user's own file")
    assert run.main([*SHORT, "--duration", "1", "--out", str(out)]) == EXIT_USER_ERROR
    assert capsys.readouterr().err == (
        f"error: --out: {out} is not empty (notes.txt, replay.html); choose a new folder, "
        "or give --force to replace the run written there\n"
    )
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "replay.html"]
    assert run.main([*SHORT, "--duration", "1", "--out", str(out), "--force"]) == 0
    assert not (out / "replay.html").exists()  # never mixed into the new run's page
    assert (out / "notes.txt").is_file() and (out / "metrics.json").is_file()
    assert 'href="replay.html"' not in (out / "index.html").read_text()


# ------------------------------------------------------------------------ failed runs count


def test_compare_with_a_failing_block_is_exit_3(tmp_path: Path, capsys) -> None:
    from formation_drake.cli.compare import main

    out = tmp_path / "cmp"
    args = ["triangle_line", "--controllers", "fsmc", str(FAILING_BLOCK), "--seeds", "1"]
    args += ["--duration", "1", "--workers", "0", "--no-progress", "--out", str(out)]
    args += ["--set", "allocation.enabled=false"]
    assert main(args) == EXIT_RUN_FAILED
    err = capsys.readouterr().err.splitlines()
    # fsmc runs, but 1 s without allocation cannot settle: it fails its verdict.
    assert err[-2] == (
        f"0 of 2 runs ok, 2 failed (1 crashed, 1 failed its verdict); results written to {out}/"
    )
    assert err[-1] == (
        f"error: 2 of 2 runs failed (listed in {out / 'comparison.md'}; exit status 3; "
        "--allow-failures exits 0)"
    )
    rows = ResultTable(out / "runs.csv").read()
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 1
    assert all("this block fails at t = 0.5 s on purpose" in r["error"] for r in failed)
    assert main([*args, "--allow-failures"]) == 0


def test_a_run_that_does_not_settle_says_so(tmp_path: Path, capsys) -> None:
    from formation_drake.cli import run

    out = tmp_path / "run"
    # Without allocation the robots start metres from their slots: 1 s cannot settle.
    assert run.main([*UNSETTLED_RUN, "--duration", "1", "--out", str(out)]) == EXIT_RUN_FAILED
    err = capsys.readouterr().err.splitlines()
    assert (
        "warning: tracking did not settle: the robots' mean |e_v| never stayed inside 0.02 "
        "and |e_w| never stayed inside 0.05 (the settle band, metrics.settle_band)"
    ) in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["verdict"]["ok"] is False
    assert "Verdict: this run failed." in (out / "index.html").read_text()


@pytest.mark.parametrize(
    ("signum", "delay", "status", "line"),
    [
        # while the cluster starts (on a busy machine: maybe later; any moment must do)
        (signal.SIGINT, 1.5, 130, "interrupted: results written so far are kept"),
        # the cluster is up and its worker inside a run
        (signal.SIGTERM, 6.0, EXIT_TERMINATED, TERMINATED_LINE),
    ],
)
@pytest.mark.dask
def test_a_signalled_sweep_on_dask_is_one_line_without_a_dask_traceback(
    tmp_path: Path, signum: int, delay: float, status: int, line: str
) -> None:
    out = tmp_path / "sweep"
    args = ["triangle_line", "--grid", "allocation.enabled=false", "--grid", "initial.poses=[]"]
    # Eight 60 s runs on one worker: far more work than the signal's delay on any machine.
    args += ["--grid", "controller.rate_hz=500,1000", "--grid", "disturbance.scale=0.5,1,1.5,2"]
    args += ["--duration", "60", "--workers", "1"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "formation_drake.sweep", *args, "--no-progress"]
        + ["--out", str(out)],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    assert "to run on a local cluster" in proc.stdout.readline()
    time.sleep(delay)
    assert proc.poll() is None, "the sweep ended before it was signalled"
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    assert _last_line(err) == line
    for noise in ("Traceback", "CancelledError", "Exception ignored", "distributed."):
        assert noise not in err, err
    if (out / "results.csv").exists():  # a run finished before the signal: its row is whole
        assert ResultTable(out / "results.csv").repair() == []
