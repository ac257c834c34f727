"""analysis.safety_filter_study: pairing by seed, the counts, the excursion, the data file."""

import csv
import math

import numpy as np
import pytest
from scipy import stats

from analysis.safety_filter_study import (
    excursion,
    run_pair,
    run_rows,
    runs_csv,
    scenario_label,
    summarize,
)

COLUMNS = [
    "run_id",
    "scenario",
    "controller",
    "seed",
    "status",
    "verdict",
    "wall_time",
    "mean.ave_c_pos",
    "safety.violation",
    "safety.obstacle_violation_depth",
    "safety.min_obstacle_clearance",
    "safety.min_robot_distance",
    "safety.robot_min_distance.0",
    "safety.robot_min_distance.1",
]


def _compare_folder(tmp_path, rows):
    """A compare folder holding only a runs.csv of the given rows."""
    with (tmp_path / "runs.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return tmp_path


def _row(controller, seed, ave, violation=0.0, status="ok", verdict="ok", clearance=0.1):
    return {
        "run_id": f"{controller}-{seed}",
        "scenario": "s",
        "controller": controller,
        "seed": seed,
        "status": status,
        "verdict": verdict,
        "wall_time": 2.0,
        "mean.ave_c_pos": ave,
        "safety.violation": violation,
        "safety.obstacle_violation_depth": -clearance,
        "safety.min_obstacle_clearance": clearance,
        "safety.min_robot_distance": 0.5 + seed,
        "safety.robot_min_distance.0": 0.5,
        "safety.robot_min_distance.1": 0.6,
    }


def test_summary_pairs_by_seed_and_counts_collisions_and_verdicts(tmp_path):
    without = [0.010, 0.012, 0.011, 0.013]
    with_ = [0.030, 0.035, math.nan, 0.031]
    rows = [_row("fsmc", k, x, violation=1.0, clearance=-0.4) for k, x in enumerate(without)]
    rows += [
        _row("fsmc+cbf", 0, with_[0], verdict="failed"),
        _row("fsmc+cbf", 1, with_[1]),
        _row("fsmc+cbf", 2, with_[2], status="diverged"),  # left out, and its pair too
        _row("fsmc+cbf", 3, with_[3]),
    ]
    result = summarize(_compare_folder(tmp_path, rows), "fsmc")
    assert result["seeds"] == [0, 1, 3]
    assert result["without"]["collisions"] == 3 and result["with"]["collisions"] == 0
    assert result["with"]["verdict_failed"] == 1 and result["without"]["verdict_failed"] == 0
    assert result["without"]["min_obstacle_clearance"] == pytest.approx(-0.4)
    assert result["with"]["min_robot_distance"] == pytest.approx(0.5)
    paired_with, paired_without = [0.030, 0.035, 0.031], [0.010, 0.012, 0.013]
    d = result["ave_c_pos_difference"]
    assert d["mean"] == pytest.approx(np.mean(np.subtract(paired_with, paired_without)))
    assert d["p"] == pytest.approx(stats.ttest_rel(paired_with, paired_without).pvalue)
    sd = np.std(np.subtract(paired_with, paired_without), ddof=1)
    assert d["ci95"] == pytest.approx(stats.t.ppf(0.975, 2) * sd / math.sqrt(3))


def test_excursion_is_the_largest_slot_distance_and_speed_of_any_robot(tmp_path):
    state = np.zeros((3, 2, 5))
    ref = np.zeros((3, 2, 5))
    state[1, 1, :2] = [3.0, 4.0]  # robot 1 at t1: 5 m from its slot
    state[2, 0, 3] = -7.0  # robot 0 backwards at 7 m/s
    folder = tmp_path / "runs" / "kanayama_cbf-seed2"
    folder.mkdir(parents=True)
    np.savez(folder / "log.npz", state=state, reference=ref)
    assert excursion(tmp_path, "kanayama+cbf", 2) == pytest.approx((5.0, 7.0))
    assert all(math.isnan(x) for x in excursion(tmp_path, "kanayama+cbf", 0))


def test_data_file_drops_per_robot_columns_and_unites_the_rest(tmp_path):
    (tmp_path / "a").mkdir()
    rows = run_rows(_compare_folder(tmp_path / "a", [_row("smc", 0, 0.01)]), "grid100")
    assert rows[0]["scenario"] == "grid100"
    assert "safety.robot_min_distance.0" not in rows[0] and "mean.ave_c_pos" in rows[0]
    text = runs_csv(rows + [{"scenario": "x", "extra": "1"}])
    header, first, second = text.splitlines()
    assert header.split(",")[0] == "scenario" and header.split(",")[-1] == "extra"
    assert second.startswith("x,") and second.endswith(",1")


def test_scenario_label_names_a_yaml_path_by_its_stem():
    assert scenario_label("analysis/report/grid100_obstacles.yaml") == "grid100_obstacles"
    assert scenario_label("crossing4") == "crossing4"


def test_a_failed_compare_stops_the_study_with_its_status(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        run_pair("no_such_scenario", "fsmc", 2, tmp_path)
    assert exc.value.code == 2
    assert capsys.readouterr().err.startswith("error: ")
