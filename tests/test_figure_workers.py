"""The figure workers (report/figure_workers.py) and log.npz (atomic_io.write_npz)."""

from __future__ import annotations

import os
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from formation_drake.atomic_io import write_npz
from formation_drake.errors import UserError
from formation_drake.report import figure_workers
from formation_drake.report.figure_workers import FigureWorkerError, run_concurrently

fork_only = pytest.mark.skipif(
    not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2,
    reason="figure workers need Linux and 2 CPUs",
)


@fork_only
def test_tasks_run_in_other_processes_while_the_parent_works() -> None:
    parent = os.getpid()
    done = []
    out = run_concurrently(
        {"a.png": lambda: ("a", os.getpid()), "b.png": lambda: ("b", os.getpid())},
        parent_work=lambda: done.append(os.getpid()),
        parallel=True,
    )
    assert list(out) == ["a.png", "b.png"]
    assert [v[0] for v in out.values()] == ["a", "b"]
    pids = {v[1] for v in out.values()}
    assert parent not in pids and len(pids) == 2
    assert done == [parent]


def test_without_workers_the_same_results_in_this_process() -> None:
    done = []
    out = run_concurrently(
        {"a.png": lambda: os.getpid(), "b.png": lambda: 7},
        parent_work=lambda: done.append(1),
        parallel=False,
    )
    assert out == {"a.png": os.getpid(), "b.png": 7} and done == [1]


def test_switch_turns_the_workers_off(monkeypatch) -> None:
    monkeypatch.setenv(figure_workers.ENV_SWITCH, "0")
    assert not figure_workers.workers_enabled()


@fork_only
def test_workers_only_when_a_cpu_is_free_unless_forced(monkeypatch) -> None:
    cpus = len(os.sched_getaffinity(0))
    monkeypatch.delenv(figure_workers.ENV_SWITCH, raising=False)
    monkeypatch.setattr(os, "getloadavg", lambda: (cpus - 0.1, 0.0, 0.0))
    assert figure_workers.workers_enabled()
    monkeypatch.setattr(os, "getloadavg", lambda: (float(cpus), 0.0, 0.0))
    assert not figure_workers.workers_enabled()
    monkeypatch.setenv(figure_workers.ENV_SWITCH, "1")
    assert figure_workers.workers_enabled()


@fork_only
def test_a_user_error_in_a_worker_is_the_same_error_after_all_ended(tmp_path: Path) -> None:
    def slow_ok() -> str:
        import time

        time.sleep(0.3)
        (tmp_path / "ok.png").write_text("drawn")
        return "ok"

    def bad() -> None:
        raise UserError("controller.params.kp: the figure cannot use NaN gains")

    done = []
    with pytest.raises(UserError) as info:
        run_concurrently(
            {"ok.png": slow_ok, "bad.png": bad}, parent_work=lambda: done.append(1), parallel=True
        )
    assert str(info.value) == "controller.params.kp: the figure cannot use NaN gains"
    assert "bad.png" in info.value.__notes__[0]  # the worker's traceback, as a note
    # The parent waited for the slow worker and did its own work before raising.
    assert (tmp_path / "ok.png").read_text() == "drawn" and done == [1]


@fork_only
def test_a_worker_that_dies_is_named_not_waited_for_forever() -> None:
    def dies() -> None:
        os._exit(3)

    with pytest.raises(FigureWorkerError, match=r"^x\.png: the figure worker died \(status 3\)"):
        run_concurrently({"x.png": dies}, parallel=True)


@fork_only
def test_an_exception_that_cannot_travel_becomes_one_line() -> None:
    class LocalError(Exception):  # a local class cannot be pickled
        pass

    def bad() -> None:
        raise LocalError("tick labels overflowed")

    with pytest.raises(FigureWorkerError) as info:
        run_concurrently({"y.png": bad}, parallel=True)
    assert str(info.value) == "y.png: LocalError: tick labels overflowed"


@fork_only
def test_first_failed_task_in_order_is_raised() -> None:
    def fail(msg: str):
        def f() -> None:
            raise ValueError(msg)

        return f

    with pytest.raises(ValueError) as info:
        run_concurrently({"1.png": fail("first"), "2.png": fail("second")}, parallel=True)
    assert str(info.value) == "first"


def test_write_npz_is_a_valid_npz_with_every_array(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    arrays = {
        "t": np.arange(5) * 0.1,
        "state": rng.normal(size=(5, 3, 5)),
        "flags": np.array([True, False]),
        "count": np.int64(4),
    }
    path = write_npz(tmp_path / "log.npz", arrays)
    with np.load(path) as z:
        assert sorted(z.files) == sorted(arrays)
        for k, v in arrays.items():
            assert z[k].dtype == np.asarray(v).dtype
            np.testing.assert_array_equal(z[k], v)
    with zipfile.ZipFile(path) as zf:
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_DEFLATED}


def test_write_npz_that_fails_leaves_no_file(tmp_path: Path) -> None:
    class Unpicklable:
        def __reduce__(self):
            raise TypeError("cannot pickle this log")

    target = tmp_path / "log.npz"
    target.write_bytes(b"old")
    bad = np.empty(1, dtype=object)
    bad[0] = Unpicklable()
    with pytest.raises(TypeError, match="cannot pickle this log"):
        write_npz(target, {"t": np.zeros(3), "bad": bad})
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["log.npz"]


@fork_only
def test_a_failing_figure_in_a_run_is_one_warning_line_and_the_page_says_so(
    tmp_path: Path, monkeypatch, capsys, assert_drawn_png
) -> None:
    from formation_drake.cli import run
    from formation_drake.report import run_outputs

    def broken(*args, **kwargs):
        raise UserError("obstacles: cannot draw an obstacle of radius -1")

    monkeypatch.setattr(run_outputs, "plot_trajectory", broken)  # the fork inherits it
    monkeypatch.setenv(figure_workers.ENV_SWITCH, "1")  # workers whatever the load
    out = tmp_path / "r"
    rc = run.main(["triangle_line", "--duration", "0.3", "--no-meshcat", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    # A figure is optional (docs/failures.md): the run keeps its results and says what is
    # missing, on stderr and on its page.
    assert rc == 0
    # One line for the figure; a machine without Graphviz adds its own diagram.svg warning.
    figure_lines = [line for line in err if "trajectory.png" in line]
    assert figure_lines == [
        "warning: trajectory.png: not written (obstacles: cannot draw an obstacle of radius -1)"
    ]
    assert not (out / "trajectory.png").exists()
    assert "trajectory.png: not written" in (out / "index.html").read_text()
    assert_drawn_png(out / "velocity_errors.png")
    with np.load(out / "log.npz") as z:
        assert z["t"][-1] == pytest.approx(0.3)
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no temp file
