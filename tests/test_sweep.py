"""`sweep` on a real 2-process Dask cluster: rows equal serial runs, failures, reruns, CLI."""

import re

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
    ("randomization.start_jitter", "[0.05, 0.05, 0.02]"),
    ("randomization.disturbance_phase", "false"),
)
DURATION = 1.0
OK_SPECS = [
    RunSpec("triangle_line", BASE, seed=0, duration=DURATION),
    RunSpec("triangle_line", BASE, seed=1, duration=DURATION),
    RunSpec("triangle_line", BASE, seed=0, controller="smc", duration=DURATION),
]
# Passes validation, fails at run time: C3 = 3000 at 1 kHz makes the inner loop unstable.
FAILING = RunSpec(
    "triangle_line", (*BASE, ("controller.params.loop_gains", "[10, 10, 3000]")), duration=DURATION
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


@pytest.mark.dask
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
@pytest.mark.slow
def test_bad_grid_is_one_line_and_exit_2(tmp_path, grid, message, run_verb):
    proc = run_verb("sweep", "triangle_line", "--grid", grid, "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert proc.stderr == message + "\n"
    assert "Traceback" not in proc.stdout + proc.stderr
    assert not (tmp_path / "out").exists()  # validated before anything starts


@pytest.mark.dask
def test_sweep_cli_end_to_end_on_its_own_local_cluster(tmp_path, run_verb):
    out = tmp_path / "sweep"
    args = ["triangle_line", *[a for k, v in BASE for a in ("--grid", f"{k}={v}")]]
    args += ["--grid", "controller.name=fsmc,smc", "--duration", "0.3", "--workers", "2"]
    args += ["--allow-failures"]  # 0.3 s cannot settle: verdict failures, not the point
    proc = run_verb("sweep", *args, "--out", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    rows = read_table(out / "results.csv")
    assert sorted(r["controller.name"] for r in rows) == ["fsmc", "smc"]
    assert all(r["status"] == "ok" and r["duration"] == 0.3 for r in rows)
    assert "every point: allocation.enabled=false" in proc.stdout
    assert "controller.name=smc" in proc.stdout
    assert "0 of 2 runs ok, 2 failed (2 failed their verdict); table: " in proc.stdout
    assert (out / "summary.txt").read_text().startswith("every point:")
    rerun = run_verb("sweep", *args, "--out", str(out), "--no-progress")
    assert "2 already done" in rerun.stdout and "0 to run" in rerun.stdout


# ------------------------------------------- seeds: one meaning in sweep, compare and run


def _sweep_main(*args: str) -> int:
    from formation_drake.cli.sweep import main

    return main([*args, "--workers", "0", "--no-progress"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            [
                "--grid",
                "randomization.start_jitter=[0, 0, 0]",
                "--grid",
                "randomization.disturbance_phase=false",
                "--seeds",
                "2",
            ],
            "error: --seeds: the 2 seeds at randomization.start_jitter=[0, 0, 0], "
            "randomization.disturbance_phase=false would be 2 identical runs: "
            "randomization.start_jitter is [0, 0, 0], randomization.disturbance_phase is "
            "false, environment.sensor_noise is all 0; set a randomization field "
            "(docs/comparison.md) or pass --allow-identical-seeds",
        ),
        (
            ["--grid", "randomization.enabled=false", "--seeds", "2"],
            "error: --grid: randomization.enabled: every seed of a sweep applies the "
            "randomization; grid its factors (randomization.start_jitter, ...) instead",
        ),
        (
            ["--grid", "disturbance.random_phase=true,false"],
            "error: --grid: disturbance.random_phase: moved to "
            "randomization.disturbance_phase (applied to seeded runs; docs/comparison.md)",
        ),
    ],
)
def test_sweep_refuses_identical_seeds_and_reserved_keys(tmp_path, capsys, args, message):
    assert _sweep_main("triangle_curve", *args, "--out", str(tmp_path / "o")) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [message]
    assert not (tmp_path / "o").exists()


def test_sweep_allows_identical_seeds_when_asked_and_says_so(tmp_path, capsys):
    off = [
        "--grid",
        "randomization.start_jitter=[0,0,0]",
        "--grid",
        "randomization.disturbance_phase=false",
    ]
    args = ["triangle_line", *[a for k, v in BASE[:2] for a in ("--grid", f"{k}={v}")], *off]
    assert (
        _sweep_main(
            *args,
            "--seeds",
            "2",
            "--duration",
            "0.2",
            "--allow-identical-seeds",
            "--allow-failures",  # 0.2 s cannot settle: a verdict failure, not the point
            "--out",
            str(tmp_path),
        )
        == 0
    )
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("warning: --seeds: the 2 seeds at ")
    assert err[0].endswith("(--allow-identical-seeds)")
    rows = read_table(tmp_path / "results.csv")
    assert rows[0]["mean.ave_x"] == rows[1]["mean.ave_x"]  # the warning was right


def test_sweep_duration_before_tracking_is_refused_like_compare(tmp_path, capsys):
    rc = _sweep_main("triangle_curve", "--duration", "2", "--out", str(tmp_path))
    assert rc == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1
    assert re.fullmatch(
        r"error: --duration: 2 s ends before the tracking phase starts \(initialization "
        r"takes [45]\.\d{3} s\); no metrics to summarize \(runs kept in results.csv\)",
        err[0],
    )
    assert len(read_table(tmp_path / "results.csv")) == 1  # the run is kept


@pytest.mark.slow
def test_sweep_of_two_controllers_and_five_seeds_has_spread_and_equals_compare(tmp_path, capsys):
    """The issue's done-when: seeds differ in sweep, and sweep seed k is compare seed k."""
    from formation_drake.cli.compare import main as compare_main
    from formation_drake.report.comparison import TABLE_METRICS

    duration = "7"  # the initialization ends at about 5 s: 2 s of tracking
    sweep_dir, compare_dir = tmp_path / "sweep", tmp_path / "compare"
    assert (
        _sweep_main(
            "triangle_curve",
            "--grid",
            "controller.name=fsmc,smc",
            "--seeds",
            "5",
            "--duration",
            duration,
            "--out",
            str(sweep_dir),
        )
        == 0
    )
    summary = capsys.readouterr().out
    rows = read_table(sweep_dir / "results.csv")
    assert len(rows) == 10 and all(r["status"] == "ok" for r in rows)
    # Every printed metric column has a spread over the seeds at both grid points.
    lines = [line for line in summary.splitlines() if line.startswith("controller.name=")]
    assert len(lines) == 2
    for line in lines:
        cells = [c.strip() for c in line.split("|")[3:9]]  # the metrics (then safety)
        assert len(cells) == 6 and all("+-" in c for c in cells), line
        assert all(float(c.split("+-")[1]) > 0 for c in cells), line
    # ... and so has every index of the table, mean and per robot, where it is defined.
    # (A robot whose velocity error starts inside the band settles at 0 s in every seed,
    # so the per-robot settling times may tie at 0; their f of the mean error must vary.)
    for name in ("fsmc", "smc"):
        mine = [r for r in rows if r["controller.name"] == name]
        for key in [k for k in mine[0] if k.startswith(("mean.", "per_robot."))]:
            group, metric = key.split(".")[:2]
            if metric not in TABLE_METRICS or (group == "per_robot" and "settle" in metric):
                continue
            values = [r[key] for r in mine]
            if all(np.isfinite(values)):
                assert np.std(values) > 0, (name, key)
    assert (
        compare_main(
            [
                "triangle_curve",
                "--controllers",
                "fsmc",
                "smc",
                "--seeds",
                "5",
                "--duration",
                duration,
                "--workers",
                "0",
                "--no-progress",
                "--out",
                str(compare_dir),
            ]
        )
        == 0
    )
    compared = read_table(compare_dir / "runs.csv")
    key = {(r["controller"], r["seed"]): r for r in compared}
    for row in rows:
        other = key[(row["controller.name"], row["seed"])]
        np.testing.assert_equal(row_to_metrics(row), row_to_metrics(other))
        assert row["init_time"] == other["init_time"]
    # The seeds also change the allocation's start: init times differ between seeds.
    assert len({r["init_time"] for r in rows}) == 5
