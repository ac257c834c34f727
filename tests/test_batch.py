"""The batch machinery of sweep and compare: run ids, rows, failures, the results table."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from formation_drake import batch
from formation_drake.batch import (
    ResultTable,
    RunSpec,
    flatten_metrics,
    read_table,
    row_to_metrics,
    run_many,
    run_one,
)


def test_run_id_is_a_stable_hash_of_every_field():
    spec = RunSpec(
        "triangle_line", (("controller.rate_hz", "500"),), seed=3, controller="smc", duration=2
    )
    # A literal: the id must not change between processes, machines or releases, or a
    # rerun would not find the finished runs of its table.
    assert spec.run_id == "f26b5abff938"
    code = (
        "from formation_drake.batch import RunSpec;"
        "print(RunSpec('triangle_line', (('controller.rate_hz', '500'),), 3, 'smc', 2.0).run_id)"
    )
    other = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONHASHSEED": "123"},
    )
    assert other.stdout.strip() == spec.run_id
    # Same run, other spelling: lists and ints are normalised.
    assert RunSpec("triangle_line", [["controller.rate_hz", "500"]], 3, "smc", 2.0).run_id == (
        spec.run_id
    )
    variants = [
        RunSpec("triangle_curve", spec.overrides, 3, "smc", 2.0),
        RunSpec("triangle_line", (("controller.rate_hz", "501"),), 3, "smc", 2.0),
        RunSpec("triangle_line", spec.overrides, 4, "smc", 2.0),
        RunSpec("triangle_line", spec.overrides, 3, None, 2.0),
        RunSpec("triangle_line", spec.overrides, 3, "smc", None),
    ]
    assert len({v.run_id for v in variants} | {spec.run_id}) == 6


def test_flatten_and_unflatten_are_inverse():
    metrics = {
        "per_robot": {"ave_x": [0.1, 0.2, 0.30000000000000004], "settle_v": [0.0, math.nan, 1.5]},
        "mean": {"ave_x": 0.2, "settle_v": math.nan},
        "formation": {"min_distance": 0.905, "tracking_start": 5.032193394758541},
    }
    flat = flatten_metrics(metrics)
    assert flat["per_robot.ave_x.2"] == 0.30000000000000004
    assert flat["formation.min_distance"] == 0.905
    # Override columns that look like metric groups are not metrics.
    row = {"run_id": "x", "status": "ok", "formation.spacing": 2.0, "wall_time": 1.0, **flat}
    np.testing.assert_equal(row_to_metrics(row), metrics)


def test_rows_round_trip_through_the_table_exactly(tmp_path):
    path = tmp_path / "results.csv"
    row = {
        "run_id": "000123",  # digits: must stay text
        "scenario": "triangle_line",
        "controller": "fsmc",
        "seed": 2,
        "duration": 1.0,
        "controller.rate_hz": "500",
        "status": "ok",
        "error": "",
        "wall_time": 0.1 + 0.2,
        **flatten_metrics({"mean": {"ave_x": 1 / 3, "settle_v": math.nan}}),
    }
    ResultTable(path).append(row)
    (back,) = read_table(path)
    assert back["run_id"] == "000123" and back["seed"] == 2 and back["controller.rate_hz"] == 500
    assert back["wall_time"] == 0.1 + 0.2 and back["mean.ave_x"] == 1 / 3
    assert math.isnan(back["mean.settle_v"])
    assert back["error"] == ""


def test_run_one_records_failures_instead_of_raising():
    unknown = run_one(RunSpec("no_such_scenario"))
    assert unknown["status"] == "failed"
    assert unknown["error"].startswith("UserError: scenario: unknown scenario 'no_such_scenario'")
    bad_key = run_one(RunSpec("triangle_line", (("controller.rte_hz", "5"),)))
    assert bad_key["error"] == "UserError: controller.rte_hz: unknown scenario field"
    # C3 = 3000 at 1 kHz puts the angular loop's discrete pole outside the unit circle.
    diverged = run_one(
        RunSpec(
            "triangle_line", (("controller.params.loop_gains", "[10, 10, 3000]"),), duration=0.1
        )
    )
    assert diverged["status"] == "failed"
    assert diverged["error"].startswith(
        "DivergenceError: simulation diverged at t = 0.0100 s, robot f1:"
    )
    assert (
        diverged["num_robots"] == 3
        and diverged["run_id"]
        == RunSpec(
            "triangle_line", (("controller.params.loop_gains", "[10, 10, 3000]"),), duration=0.1
        ).run_id
    )


def _row(rid: str, status: str = "ok", **extra) -> dict:
    return {
        "run_id": rid,
        "scenario": "s",
        "controller": "fsmc",
        "seed": 0,
        "duration": 1.0,
        "status": status,
        "error": "" if status == "ok" else "UserError: x",
        "wall_time": 0.5,
        **extra,
    }


def test_a_truncated_last_line_is_not_a_row_and_is_cut_off_before_appending(tmp_path):
    path = tmp_path / "results.csv"
    table = ResultTable(path)
    table.append(_row("a", **{"mean.ave_x": 0.25}))
    table.append(_row("b", **{"mean.ave_x": 0.125}))
    data = path.read_bytes()
    # A crash in the middle of writing row b: the line lost its end (and its newline),
    # yet has as many cells as the header.
    path.write_bytes(data[:-3])
    assert [r["run_id"] for r in read_table(path)] == ["a"]
    assert ResultTable(path).completed_run_ids() == {"a"}
    ResultTable(path).append(_row("c", **{"mean.ave_x": 0.5}))
    assert [(r["run_id"], r["mean.ave_x"]) for r in read_table(path)] == [("a", 0.25), ("c", 0.5)]
    assert path.read_text().count("\n") == 3


def test_a_row_with_new_columns_rewrites_the_header(tmp_path):
    path = tmp_path / "results.csv"
    table = ResultTable(path)
    table.append(_row("a", "failed"))  # a failure first: no metric columns yet
    table.append(_row("b", **{"mean.ave_x": 0.25, "per_robot.ave_x.0": 0.25}))
    table.append(_row("c", **{"mean.ave_x": 0.5}))
    rows = read_table(path)
    assert [r["run_id"] for r in rows] == ["a", "b", "c"]
    assert rows[0]["mean.ave_x"] is None and rows[1]["per_robot.ave_x.0"] == 0.25
    assert rows[2]["per_robot.ave_x.0"] is None


def test_run_many_skips_finished_runs_retries_failed_ones_and_keeps_rows_on_ctrl_c(
    tmp_path, monkeypatch
):
    calls = []

    def fake_run_one(spec, log_dir=None):
        calls.append(spec.seed)
        if spec.seed == 3 and fake_run_one.interrupt:
            raise KeyboardInterrupt
        return _row(spec.run_id, "failed" if spec.seed == 1 else "ok", seed=spec.seed)

    fake_run_one.interrupt = True
    monkeypatch.setattr(batch, "run_one", fake_run_one)
    path = tmp_path / "results.csv"
    specs = [RunSpec("s", seed=k) for k in range(5)]
    with pytest.raises(KeyboardInterrupt):
        run_many(specs, path, workers=0, progress=False)
    assert calls == [0, 1, 2, 3]
    assert [r["seed"] for r in read_table(path)] == [0, 1, 2]
    fake_run_one.interrupt = False
    calls.clear()
    rows = run_many([*specs, specs[0]], path, workers=0, progress=False)
    assert calls == [1, 3, 4]  # the failed one again, then the missing ones
    assert [r["seed"] for r in rows] == [0, 1, 2, 3, 4, 0]
    assert [r["status"] for r in rows] == ["ok", "failed", "ok", "ok", "ok", "ok"]
    # The superseded failed row of seed 1 was compacted away.
    assert len(ResultTable(path).read(current_only=False)) == 5
    calls.clear()
    before = path.read_bytes()
    run_many([specs[0], specs[2]], path, workers=0, progress=False)
    assert calls == [] and path.read_bytes() == before
