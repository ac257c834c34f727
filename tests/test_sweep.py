"""`sweep` on a real 2-process Dask cluster: rows equal serial runs, failures, reruns, CLI."""

import subprocess
import sys

import distributed
import numpy as np
import pytest

from formation_drake.batch import (
    ResultTable,
    RunSpec,
    read_table,
    row_to_metrics,
    run_many,
    run_one,
)

# Short runs of the paper's 3-robot line: no allocation phase (tracking from t = 0), the
# robots near their slots with a seeded jitter, so that the seeds give different runs.
BASE = (
    ("allocation.enabled", "false"),
    ("initial.poses", "[]"),
    ("initial.jitter", "[0.05, 0.05, 0.02]"),
)
DURATION = 1.0
OK_SPECS = [
    RunSpec("triangle_line", BASE, seed=0, duration=DURATION),
    RunSpec("triangle_line", BASE, seed=1, duration=DURATION),
    RunSpec("triangle_line", BASE, seed=0, controller="smc", duration=DURATION),
]
# Passes validation, fails at run time: C3 = 3000 at 1 kHz makes the inner loop unstable.
FAILING = RunSpec(
    "triangle_line", (*BASE, ("controller.loop_gains", "[10, 10, 3000]")), duration=DURATION
)
RUN_COLUMNS = ("controller", "seed", "duration", "num_robots", "init_time", "total_path")


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
    )
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_sweep_on_a_cluster_equals_serial_runs_and_reruns_nothing(tmp_path, client):
    path = tmp_path / "results.csv"
    specs = [OK_SPECS[0], FAILING, *OK_SPECS[1:]]
    rows = run_many(specs, path, client=client, progress=False)
    assert [r["run_id"] for r in rows] == [s.run_id for s in specs]
    assert [r["status"] for r in rows] == ["ok", "failed", "ok", "ok"]
    assert rows[1]["error"].startswith("DivergenceError: simulation diverged at t = 0.0100 s")
    assert sorted(r["run_id"] for r in read_table(path)) == sorted(s.run_id for s in specs)

    serial = [run_one(s) for s in OK_SPECS]
    for row, ref in zip([rows[0], rows[2], rows[3]], serial, strict=True):
        assert ref["status"] == "ok"
        np.testing.assert_equal(row_to_metrics(row), row_to_metrics(ref))
        assert {k: row[k] for k in RUN_COLUMNS} == {k: ref[k] for k in RUN_COLUMNS}
    # The seeds and the controller really gave different runs.
    assert len({r["mean.ave_x"] for r in rows if r["status"] == "ok"}) == 3

    # Rerun of the finished runs into the same folder: nothing runs, nothing is written.
    before = path.read_bytes()
    again = run_many(OK_SPECS, path, client=client, progress=False)
    assert path.read_bytes() == before
    np.testing.assert_equal(again, [rows[0], rows[2], rows[3]])
    # With the failed one: only it runs again (and fails again); the ok rows stay.
    ok_lines = [line for line in before.decode().splitlines() if ",ok," in line]
    again = run_many(specs, path, client=client, progress=False)
    assert [r["status"] for r in again] == ["ok", "failed", "ok", "ok"]
    assert len(ResultTable(path).read(current_only=False)) == 4
    after = path.read_text().splitlines()
    assert all(line in after for line in ok_lines)


def _sweep(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "formation_drake.sweep", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ("controller.rate_hz", "error: --grid: expected KEY=V1,V2,..., got 'controller.rate_hz'"),
        (
            "controller.rte_hz=500,1000",
            "error: --grid: controller.rte_hz: unknown scenario field "
            "(did you mean 'controller.rate_hz'?)",
        ),
        (
            "controller.rate_hz=500,,1000",
            "error: --grid controller.rate_hz: empty value in '500,,1000'",
        ),
        (
            "controller.rate_hz=fast",
            "error: --grid controller.rate_hz=fast: controller.rate_hz: expected a number, "
            "got 'fast'",
        ),
    ],
)
def test_bad_grid_is_one_line_and_exit_2(tmp_path, grid, message):
    proc = _sweep("triangle_line", "--grid", grid, "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert proc.stderr == message + "\n"
    assert "Traceback" not in proc.stdout + proc.stderr
    assert not (tmp_path / "out").exists()  # validated before anything starts


def test_sweep_cli_end_to_end_on_its_own_local_cluster(tmp_path):
    out = tmp_path / "sweep"
    args = ["triangle_line", *[a for k, v in BASE for a in ("--grid", f"{k}={v}")]]
    args += ["--grid", "controller.name=fsmc,smc", "--duration", "0.3", "--workers", "2"]
    proc = _sweep(*args, "--out", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    rows = read_table(out / "results.csv")
    assert sorted(r["controller.name"] for r in rows) == ["fsmc", "smc"]
    assert all(r["status"] == "ok" and r["duration"] == 0.3 for r in rows)
    assert "every point: allocation.enabled=false" in proc.stdout
    assert "controller.name=smc" in proc.stdout and "2 ok, 0 failed" in proc.stdout
    assert (out / "summary.txt").read_text().startswith("every point:")
    rerun = _sweep(*args, "--out", str(out), "--no-progress")
    assert "2 already done" in rerun.stdout and "0 to run" in rerun.stdout
