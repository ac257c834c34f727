"""One definition of a failed run, its exit status in every verb, and Ctrl-C to a verb's
process group (docs/failures.md "What counts as a failed run" and "Signals").

A failed run crashed, diverged or failed its verdict (formation_drake/evaluation/verdict.py). The
short runs here fail their verdict on purpose: triangle_line without allocation starts
metres from the slots, and 1 s cannot settle.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from formation_drake.batch import ResultTable
from formation_drake.errors import (
    EXIT_INTERRUPTED,
    EXIT_RUN_FAILED,
    EXIT_STATUS_RULE,
    INTERRUPTED_LINE,
)
from formation_drake.evaluation.verdict import (
    CRASHED,
    DIVERGED,
    VERDICT_FAILED,
    failure_lines,
    failure_summary,
    run_failure,
)

REPO = Path(__file__).resolve().parents[1]
FAILING_BLOCK = REPO / "tests" / "data" / "raises_at_half_second.py"
KANAYAMA = REPO / "examples" / "kanayama.py"
# 1 s without allocation: the robots start metres from their slots and cannot settle.
UNSETTLED = ["--set", "allocation.enabled=false", "--duration", "1"]
NOT_SETTLED = (
    "tracking did not settle: the robots' mean |e_v| never stayed inside 0.02 and |e_w| "
    "never stayed inside 0.05 (the settle band, metrics.settle_band)"
)
VERBS = ("run", "compare", "sweep", "tune", "fuzzy", "diagram", "movie")


def _words(text: str) -> str:
    return " ".join(text.split())


# ------------------------------------------------------------------ the one definition


def _row(status: str, error: str = "", verdict: str = "ok", **extra) -> dict:
    return {"status": status, "error": error, "verdict": verdict, **extra}


def test_a_row_is_failed_when_it_crashed_diverged_or_failed_its_verdict() -> None:
    assert run_failure(_row("ok")) is None
    assert run_failure(_row("ok", verdict="")) is None  # a table written before verdicts
    assert run_failure(_row("failed", "UserError: block 'x': raised", "")) == CRASHED
    assert run_failure(_row("failed", "DivergenceError: simulation diverged", "")) == DIVERGED
    assert run_failure(_row("failed", "NonFiniteOutputError: block 'x'", "")) == DIVERGED
    assert (
        run_failure(_row("ok", "verdict failed: position errors stayed large", "failed"))
        == VERDICT_FAILED
    )


def test_a_study_counts_each_kind_and_lists_every_failed_run() -> None:
    rows = [
        _row("ok", controller="fsmc", seed=0),
        _row(
            "failed", "DivergenceError: simulation diverged at t = 1 s", "", controller="a", seed=0
        ),
        _row("ok", "verdict failed: p1; p2", "failed", controller="fsmc", seed=1),
        _row("ok", "verdict failed: p3", "failed", controller="a", seed=1),
    ]
    assert failure_summary(rows) == "1 of 4 runs ok, 3 failed (1 diverged, 2 failed their verdict)"
    assert failure_summary(rows[:1]) == "1 of 1 runs ok"
    rows[1]["seed"] = 0
    assert failure_lines(rows) == [
        "a seed 0: diverged: DivergenceError: simulation diverged at t = 1 s",
        "fsmc seed 1: failed its verdict: p1; p2",
        "a seed 1: failed its verdict: p3",
    ]


# ---------------------------------------------------------------- the exit-status rule


def _help(verb: str) -> str:
    import importlib

    return importlib.import_module(f"formation_drake.cli.{verb}").build_parser().format_help()


def test_the_exit_status_rule_is_one_sentence_repeated_word_for_word() -> None:
    rule = _words(EXIT_STATUS_RULE)
    assert rule.count(". ") == 0 and rule.endswith(".")  # one sentence
    for doc in ("README.md", "docs/extending.md", "docs/failures.md"):
        assert rule in _words((REPO / doc).read_text()), doc
    for verb in VERBS:
        assert rule in _words(_help(verb)), verb


# ------------------------------------------------------------------- run, compare, sweep


def test_run_that_fails_its_verdict_writes_everything_then_exits_3(tmp_path: Path, capsys):
    from formation_drake.cli import run

    out = tmp_path / "run"
    args = ["triangle_line", *UNSETTLED, "--no-meshcat", "--no-wait", "--out", str(out)]
    assert run.main(args) == EXIT_RUN_FAILED
    err = capsys.readouterr().err.splitlines()
    assert f"warning: {NOT_SETTLED}" in err
    assert err[-1] == (
        "error: the run failed its verdict (2 problems above; every file is written; exit "
        "status 3; --allow-failures exits 0)"
    )
    assert (out / "index.html").is_file() and (out / "metrics.json").is_file()
    assert run.main([*args, "--force", "--allow-failures"]) == 0
    assert (
        capsys.readouterr().err.splitlines()[-1].startswith("warning: the run failed its verdict")
    )


def test_compare_counts_verdict_failures_beside_crashes_and_exits_3(tmp_path: Path, capsys):
    from formation_drake.cli.compare import main

    out = tmp_path / "cmp"
    args = ["triangle_line", "--controllers", "fsmc", str(FAILING_BLOCK), "--seeds", "1"]
    args += [*UNSETTLED, "--workers", "0", "--no-progress", "--out", str(out)]
    assert main(args) == EXIT_RUN_FAILED
    err = capsys.readouterr().err.splitlines()
    assert err[-2] == (
        f"0 of 2 runs ok, 2 failed (1 crashed, 1 failed its verdict); results written to {out}/"
    )
    assert err[-1] == (
        f"error: 2 of 2 runs failed (listed in {out / 'comparison.md'}; exit status 3; "
        "--allow-failures exits 0)"
    )
    rows = {r["controller"]: r for r in ResultTable(out / "runs.csv").read()}
    # The file block's failed run keeps its name, as an ok run has it, not the file's path.
    assert sorted(rows) == ["fsmc", "raises_at_half_second"]
    assert rows["fsmc"]["status"] == "ok" and rows["fsmc"]["verdict"] == "failed"
    assert rows["fsmc"]["error"].startswith(f"verdict failed: {NOT_SETTLED}; ")
    assert rows["raises_at_half_second"]["status"] == "failed"
    md = (out / "comparison.md").read_text()
    assert f"- fsmc seed 0: failed its verdict: {NOT_SETTLED}; " in md
    assert "- raises_at_half_second seed 0: crashed: UserError: block " in md
    assert "0 of 2 runs ok, 2 failed" in (out / "index.html").read_text()
    assert main([*args, "--allow-failures"]) == 0
    assert capsys.readouterr().err.splitlines()[-1] == (
        f"warning: 2 of 2 runs failed (listed in {out / 'comparison.md'}; --allow-failures: "
        "exit status 0)"
    )


def test_sweep_counts_verdict_failures_per_grid_point_and_exits_3(tmp_path: Path, capsys):
    from formation_drake.cli.sweep import main

    out = tmp_path / "sweep"
    args = ["triangle_line", "--grid", "allocation.enabled=false"]
    args += ["--grid", "disturbance.scale=0,1", "--duration", "1"]
    args += ["--workers", "0", "--no-progress", "--out", str(out)]
    assert main(args) == EXIT_RUN_FAILED
    captured = capsys.readouterr()
    table = [ln.split(" | ") for ln in captured.out.splitlines() if " | " in ln]
    assert [c.strip() for c in table[0][:3]] == ["grid point", "ok", "failed"]
    assert [[c.strip() for c in r[:3]] for r in table[1:]] == [
        ["disturbance.scale=0", "0", "1"],
        ["disturbance.scale=1", "0", "1"],
    ]
    assert "failures: 0 of 2 runs ok, 2 failed (2 failed their verdict)" in captured.out
    assert (
        f"  allocation.enabled=false, disturbance.scale=0, seed 0: failed its verdict: "
        f"{NOT_SETTLED}"
    ) in captured.out
    assert captured.err.splitlines()[-1] == (
        f"error: 2 of 2 runs failed (listed in {out / 'results.csv'}; exit status 3; "
        "--allow-failures exits 0)"
    )
    assert [r["verdict"] for r in ResultTable(out / "results.csv").read()] == ["failed"] * 2


def test_tune_exits_3_when_a_held_out_run_failed(tmp_path: Path, capsys) -> None:
    from formation_drake.cli.tune import held_out_status

    ok = {"run_id": "a", "controller": "fsmc", "seed": 0, "status": "ok", "verdict": "ok"}
    bad = {**ok, "run_id": "b", "seed": 1, "verdict": "failed", "error": "verdict failed: p"}
    held = SimpleNamespace(tuned_rows=[ok, bad], default_rows=[ok])  # "a" is both: once
    assert held_out_status(held, tmp_path, False) == EXIT_RUN_FAILED
    assert capsys.readouterr().err.splitlines() == [
        "held-out runs: 1 of 2 runs ok, 1 failed (1 failed its verdict)",
        "  fsmc seed 1: failed its verdict: p",
        f"error: 1 of 2 runs failed (listed in {tmp_path / 'runs.csv'}; exit status 3; "
        "--allow-failures exits 0)",
    ]
    assert held_out_status(held, tmp_path, True) == 0
    assert held_out_status(SimpleNamespace(tuned_rows=[ok], default_rows=[]), tmp_path, False) == 0


def test_the_settings_line_names_the_multibody_plants_motor_limit() -> None:
    from formation_drake.cli.compare import settings_lines

    def environment(overrides) -> str:
        lines = settings_lines("triangle_line", ["fsmc", "smc"], [0], 1.0, overrides, False)
        return next(ln for ln in lines if ln.startswith("environment:"))

    assert environment([("plant.name", "multibody")]).endswith(
        "torque limits: plant's motor limit 10 N m (plant.params.motor_torque_limit)"
    )
    both = [("plant.name", "multibody"), ("environment.torque_limit", "30")]
    assert environment(both).endswith(
        "torque limits: torque limit 30 N m (environment.torque_limit); plant's motor limit "
        "10 N m (plant.params.motor_torque_limit)"
    )
    assert environment([]).endswith("torque limits: none")


# ----------------------------------------------------------------- multibody divergence

DIVERGED_LINE = re.compile(
    r"error: simulation diverged at t = \d+\.\d{4} s, robot f\d+: Drake stopped the plant "
    r"\(multibody\): Detected NaN in the actuation input port"
)


@pytest.mark.multibody
def test_a_diverging_multibody_run_is_one_line_and_exit_3(tmp_path: Path, run_verb) -> None:
    # Unlimited motor torque: the user block's demands tip the robots until Drake's
    # actuation port sees a NaN (at about 1.3 s). Before, a user block made that exit 2.
    args = ["triangle_curve", "--controller", str(KANAYAMA), "--plant", "multibody"]
    args += ["--set", "plant.params.motor_torque_limit=0", "--duration", "3"]
    proc = run_verb("run", *args, "--no-meshcat", "--no-wait", "--out", str(tmp_path / "r"))
    assert proc.returncode == EXIT_RUN_FAILED, proc.stderr
    assert "Traceback" not in proc.stderr
    assert DIVERGED_LINE.match(proc.stderr.strip().splitlines()[-1]), proc.stderr


@pytest.mark.multibody
def test_a_diverging_multibody_run_is_a_counted_failure_of_a_study(tmp_path: Path, capsys):
    from formation_drake.cli.sweep import main

    out = tmp_path / "sweep"
    args = ["triangle_curve", "--controller", str(KANAYAMA), "--plant", "multibody"]
    args += ["--grid", "plant.params.motor_torque_limit=0", "--duration", "2"]
    assert main([*args, "--workers", "0", "--no-progress", "--out", str(out)]) == 3
    (row,) = ResultTable(out / "results.csv").read()
    assert row["status"] == "failed" and row["controller"] == "kanayama"
    assert row["error"].startswith("DivergenceError: simulation diverged at t = ")
    assert "Detected NaN in the actuation input port" in row["error"]
    assert "failures: 0 of 1 runs ok, 1 failed (1 diverged)" in capsys.readouterr().out


# --------------------------------------------------------- Ctrl-C to the process group


def _children(pid: int) -> list[tuple[int, str]]:
    """(pid, command line) of the live child processes of `pid` (Linux /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            status = Path(f"/proc/{entry}/status").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if f"\nPPid:\t{pid}\n" in status:
            out.append((int(entry), cmd))
    return out


def _interrupt_group_when(args: list[str], ready, settle: float, env: dict | None = None):
    """Start ``python -m formation_drake.<args>`` in its own session, wait until
    `ready(children)` holds, then `settle` s more, and send SIGINT to its whole process
    group, as a terminal's Ctrl-C does. Returns (status, stderr)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", *args],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1", **(env or {})),
        start_new_session=True,
    )
    try:
        while not ready(_children(proc.pid)):
            assert proc.poll() is None, "the verb ended before it was interrupted"
            time.sleep(0.005)
        time.sleep(settle)
        assert proc.poll() is None, "the verb ended before it was interrupted"
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, err


def _dask_worker(children: list[tuple[int, str]]) -> bool:
    return any("multiprocessing.spawn" in cmd for _, cmd in children)


def _assert_one_clean_line(status: int, err: str) -> None:
    assert status == EXIT_INTERRUPTED, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip().splitlines()[-1] == INTERRUPTED_LINE


# Long runs on one Dask worker: the group's SIGINT reaches the worker inside a run (or
# still importing: any moment must do).
LONG = ["triangle_line", "--set", "allocation.enabled=false", "--duration", "60"]
STUDY = ["--workers", "1", "--no-progress"]


@pytest.mark.dask
@pytest.mark.parametrize("settle", [0.0, 3.0])
def test_ctrl_c_to_a_sweeps_process_group_leaves_no_worker_traceback(
    tmp_path: Path, settle: float
) -> None:
    args = ["formation_drake.cli.sweep", *LONG[:1], "--grid", "allocation.enabled=false"]
    args += ["--grid", "disturbance.scale=0,1", "--duration", "60", *STUDY]
    status, err = _interrupt_group_when([*args, "--out", str(tmp_path)], _dask_worker, settle)
    _assert_one_clean_line(status, err)


@pytest.mark.dask
def test_ctrl_c_to_a_compares_process_group_leaves_no_worker_traceback(tmp_path: Path) -> None:
    args = ["formation_drake.cli.compare", *LONG, "--controllers", "fsmc", "smc", "--seeds", "1"]
    status, err = _interrupt_group_when([*args, *STUDY, "--out", str(tmp_path)], _dask_worker, 3.0)
    _assert_one_clean_line(status, err)


@pytest.mark.dask
def test_ctrl_c_to_a_tunes_process_group_leaves_no_worker_traceback(tmp_path: Path) -> None:
    args = ["formation_drake.cli.tune", *LONG, "--controller", "fsmc", "--trials", "2"]
    args += ["--seeds", "1", "--test-seeds", "1", *STUDY, "--out", str(tmp_path)]
    status, err = _interrupt_group_when(args, _dask_worker, 3.0)
    _assert_one_clean_line(status, err)


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2,
    reason="figure workers are forked on Linux with 2 CPUs",
)
def test_ctrl_c_to_a_runs_process_group_while_figure_workers_draw(tmp_path: Path) -> None:
    # The figure workers are the run's only children (no Meshcat, no Dask); forced on
    # whatever the load, so that the signal finds them drawing.
    args = ["formation_drake.cli.run", "triangle_line", "--set", "allocation.enabled=false"]
    args += ["--duration", "4", "--no-meshcat", "--no-wait", "--out", str(tmp_path / "r")]
    status, err = _interrupt_group_when(
        args, lambda children: bool(children), 0.05, {"FORMATION_DRAKE_FIGURE_WORKERS": "1"}
    )
    _assert_one_clean_line(status, err)
    assert not [p.name for p in (tmp_path / "r").iterdir() if p.name.startswith(".")]


fork_only = pytest.mark.skipif(
    not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2,
    reason="figure workers are forked on Linux with 2 CPUs",
)


@fork_only
def test_a_figure_worker_ignores_sigint_and_finishes_its_figure() -> None:
    import multiprocessing

    from formation_drake.report.figure_workers import run_concurrently

    def interrupt_the_workers() -> None:
        for child in multiprocessing.active_children():
            os.kill(child.pid, signal.SIGINT)

    out = run_concurrently(
        {"a.png": lambda: (time.sleep(1.0), "drawn")[1]},
        parent_work=interrupt_the_workers,
        parallel=True,
    )
    assert out == {"a.png": "drawn"}  # the parent alone decides to stop


@fork_only
def test_an_interrupted_parent_stops_its_figure_workers(tmp_path: Path) -> None:
    import multiprocessing

    from formation_drake.report.figure_workers import run_concurrently

    late = tmp_path / "late.png"

    def draw_slowly() -> None:
        time.sleep(10.0)
        late.write_text("drawn after the interruption")

    def ctrl_c() -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_concurrently({"late.png": draw_slowly}, parent_work=ctrl_c, parallel=True)
    assert multiprocessing.active_children() == []  # waited for, not left running
    assert not late.exists()  # stopped, not waited for until it finished
