"""What the run page says first (docs/visualization.md, "The run page"): the outcome and
the plant in the title, the verdict and the commanded vs applied torque with the binding
limit before any figure, and captions and tables that describe only what the run has."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from formation_drake.allocation.summary import allocation_summary
from formation_drake.report.page import (
    metrics_table_html,
    safety_html,
    torque_table_html,
    trajectory_caption,
    write_run_page,
)
from formation_drake.scenario import load_scenario
from formation_drake.simulate import RunResult

PNG = b"\x89PNG\r\n\x1a\n"
MOTOR = ("plant's motor limit 10 N m (plant.params.motor_torque_limit)", 10.0)
ENV = ("torque limit 20 N m (environment.torque_limit)", 20.0)
# A multibody run at its motor limit: what `run --plant multibody` measured.
SATURATED = {
    "limits": [MOTOR[0]],
    "max_abs_commanded": 3750.0,
    "max_abs_applied": 10.0,
    "saturated_share": 1.0,
}


def _metrics(tracked: bool = True) -> dict:
    per = {"ave_x": [1e-3, 2e-3, 3e-3], "settle_v": [0.5] * 3} if tracked else {}
    return {
        "per_robot": per,
        "mean": {"ave_x": 2e-3, "settle_v": 0.5, "settle_w": 0.7} if tracked else {},
        "formation": {"tracking_start": 5.35, "max_abs_torque": 3750.0},
    }


def _page(tmp_path: Path, plant: str, verdict=(), torque=None, limits=(), tracked=True) -> str:
    s = load_scenario("triangle_curve")
    result = RunResult(
        scenario_name=s.name,
        controller="fsmc",
        num_robots=3,
        seed=0,
        duration=8.0,
        logs={},
        allocation=None,
        tracking_start=5.35,
        wall_time=4.0,
        metrics=_metrics(tracked),
        plant=plant,
    )
    (tmp_path / "trajectory.png").write_bytes(PNG)
    path = write_run_page(
        tmp_path,
        s,
        result,
        "allocation: f1->slot 2",
        verdict=list(verdict),
        torque=torque,
        limits=list(limits),
    )
    return path.read_text()


def test_a_failed_multibody_run_says_so_in_its_title(tmp_path: Path) -> None:
    page = _page(
        tmp_path, "multibody", verdict=["the controller saturated"], torque=SATURATED,
        limits=[MOTOR],
    )  # fmt: skip
    assert "<title>triangle_curve: fsmc on the multibody plant: FAILED</title>" in page
    assert re.search(r"<h1>triangle_curve: fsmc on the multibody plant <span class=\"outcome "
                     r"failed\">FAILED</span></h1>", page)  # fmt: skip


def test_a_good_run_and_an_untracked_one_have_other_titles(tmp_path: Path) -> None:
    good = _page(tmp_path, "wheeled")
    assert "<title>triangle_curve: fsmc on the wheeled plant: ok</title>" in good
    assert '<span class="outcome ok">ok</span>' in good
    short = _page(tmp_path, "wheeled", tracked=False)
    assert "<title>triangle_curve: fsmc on the wheeled plant: no tracking phase</title>" in short


def test_verdict_and_torque_come_before_every_figure_and_table(tmp_path: Path) -> None:
    page = _page(
        tmp_path, "multibody", verdict=["the controller saturated"], torque=SATURATED,
        limits=[MOTOR],
    )  # fmt: skip
    body = page[page.index("<body>") :]
    failed = body.index('<div class="verdict">')
    summary = body.index('<p class="verdict">')
    torque = body.index('<table class="torque">')
    figure = body.index("<figure>")
    metrics = body.index('id="metrics"')
    assert failed < summary < torque < figure < metrics


def test_commanded_and_applied_torque_side_by_side_with_the_binding_limit() -> None:
    html = torque_table_html(SATURATED, [ENV, MOTOR])
    heads = re.findall(r"<th>(.*?)</th>", html)
    cells = re.findall(r"<td>(.*?)</td>", html)
    assert heads == [
        "Wheel torque",
        "commanded (controller)",
        "applied (plant)",
        "binding limit",
        "at the limit",
    ]
    assert cells[1:3] == ["3.75e+03 N m", "10 N m"]
    # The tightest limit binds; the other one is named as in force.
    assert cells[3].startswith("10 N m on u: plant&#x27;s motor limit 10 N m")
    assert "also in force: torque limit 20 N m (environment.torque_limit)" in cells[3]
    assert cells[4] == "100 % of the tracking phase"
    free = torque_table_html({**SATURATED, "max_abs_applied": 3750.0, "saturated_share": None})
    assert "none: no torque limit in force" in free and "n/a (no limit)" in free


def test_metrics_name_the_commanded_torque_and_give_the_applied_beside_it() -> None:
    html = metrics_table_html(_metrics(), SATURATED)
    assert "Largest commanded wheel torque, tracking phase (before any limit)" in html
    assert re.search(
        r"<td>Largest wheel torque, whole run: commanded / applied</td>"
        r"<td>3.75e\+03 N m / 10 N m</td>",
        html,
    )
    assert "<td>Largest wheel torque</td>" not in html


def test_safety_without_obstacles_says_so_instead_of_n_a() -> None:
    nan = float("nan")
    safety = {
        "footprint_radius": 0.225,
        "min_obstacle_clearance": nan,
        "obstacle_worst_robot": None,
        "min_robot_distance": 0.93,
        "min_robot_distance_initialization": 0.95,
        "min_robot_distance_tracking": 0.93,
        "robot_worst_i": 4,
        "robot_worst_j": 5,
        "robot_worst_time": 1.2,
        "safety_distance": 0.3,
        "robot_violation_time": 0.0,
        "obstacle_violation_time": 0.0,
    }
    html = safety_html(safety, 1.5)
    assert "n/a m" not in html and "robot n/a" not in html
    assert "<td>Obstacles</td><td>none in this scenario (world.obstacles is empty)</td>" in html
    assert "robots f5, f6" in html


def test_trajectory_caption_names_only_what_the_figure_draws() -> None:
    grid = trajectory_caption(300, 0, True, "final", 0)
    for absent in ("obstacle", "instants", "snapshot", "magenta"):
        assert absent not in grid, absent
    assert "f1..f300" in grid and "colour bar" in grid and "where the run ended" in grid
    curve = trajectory_caption(3, 2, True, "snapshots", 1)
    assert "the 2 obstacles as grey discs" in curve and "at a few instants" in curve
    assert "magenta" in curve


def test_run_captions_of_a_run_without_obstacles(tmp_path: Path) -> None:
    from formation_drake.report.run_outputs import run_captions

    s = load_scenario("grid_300")
    assert not s.world.obstacles
    result = SimpleNamespace(
        num_robots=300,
        logs={"t": np.linspace(0.0, 5.0, 11)},
        allocation=SimpleNamespace(init_time=1.5),
        metrics={"per_robot": {"ave_x": [0.0] * 300}, "mean": {"settle_v": float("nan")}},
    )
    captions = run_captions(s, result, [])
    assert "obstacle" not in captions["trajectory.png"]
    assert "no settling time is marked" in captions["velocity_errors.png"]
    assert "no torque limit is in force" in captions["torque.png"]
    assert "band" in captions["fuzzy_gain.png"]


def test_allocation_names_robots_f1_to_fn_and_slots_from_1() -> None:
    a = SimpleNamespace(
        assignment=np.array([1, 0, 2]),
        total_path=30.4713,
        longest_path=10.7094,
        init_time=5.3547,
        rank=0,
        candidates_checked=1,
    )
    text = allocation_summary(a, True)
    assert text.splitlines()[0] == (
        "allocation (robot f1..fN -> formation slot 1..N): f1->slot 2, f2->slot 1, f3->slot 3"
    )
    assert "robot 0" not in text
    assert allocation_summary(a, False).startswith("allocation: off (robot fi takes slot i")
