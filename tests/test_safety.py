"""Safety over the whole run: clearance, separation, padded detours
(formation_drake.evaluation.safety)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from formation_drake.allocation import allocate, detour_circles, detour_collision, path_point
from formation_drake.evaluation import safety
from formation_drake.evaluation.safety import (
    SAFETY_KEYS,
    nearest_neighbours,
    obstacle_clearance,
    safety_markdown,
    safety_summary,
    violation_lines,
    worst_cases,
)
from formation_drake.laws.plant import RobotParams
from formation_drake.systems.formation_visualizer import ROBOT_BODY

REPO = Path(__file__).resolve().parents[1]


# Two robots, three samples 0.1 s apart, tracking from t = 0.15 s. Robot 0 drives through
# obstacle 0 (centre (0, 0), r = 0.5); robot 1 starts 0.2 m from robot 0, then jumps
# away to (10, 0), 1 m below obstacle 1 (centre (10, 1), r = 0.2). Footprint 0.1 m,
# safety distance 0.3 m.
T3 = np.array([0.0, 0.1, 0.2])
XY = np.array(
    [
        [[2.0, 0.0], [2.2, 0.0]],
        [[0.5, 0.0], [10.0, 0.0]],
        [[-2.0, 0.0], [10.0, 0.0]],
    ]
)
OBSTACLES = np.array([[0.0, 0.0, 0.5], [10.0, 1.0, 0.2]])


def summary() -> dict:
    return safety_summary(T3, XY, OBSTACLES, 0.1, 0.3, tracking_start=0.15)


def test_footprint_default_is_the_half_diagonal_of_the_drawn_body() -> None:
    length, width, _ = ROBOT_BODY
    assert RobotParams().footprint_radius == pytest.approx(math.hypot(length, width) / 2)
    assert RobotParams().footprint_radius == pytest.approx(0.225)


def test_summary_against_hand_derived_values() -> None:
    s = summary()
    assert list(s)[: len(SAFETY_KEYS)] == list(SAFETY_KEYS)
    # Clearance of robot 0: |x| - 0.5 - 0.1 = 1.4, -0.1, 1.4; robot 1: 1.6, then
    # obstacle 1 at 1 - 0.2 - 0.1 = 0.7.
    assert s["min_obstacle_clearance"] == pytest.approx(-0.1)
    assert s["obstacle_violation_depth"] == pytest.approx(0.1)
    assert (s["obstacle_worst_robot"], s["obstacle_worst_obstacle"]) == (0, 0)
    assert s["obstacle_worst_time"] == pytest.approx(0.1)
    assert (s["obstacle_worst_x"], s["obstacle_worst_y"]) == pytest.approx((0.5, 0.0))
    assert s["min_obstacle_clearance_initialization"] == pytest.approx(-0.1)
    assert s["min_obstacle_clearance_tracking"] == pytest.approx(0.7)
    assert s["obstacle_violation_time"] == pytest.approx(0.1)  # one sample
    assert s["obstacle_violating_robots"] == 1
    assert s["robot_min_obstacle_clearance"] == pytest.approx([-0.1, 0.7])
    assert s["robot_obstacle"] == [0, 1] and s["robot_obstacle_time"] == [0.1, 0.1]
    assert s["robot_obstacle_violation_time"] == pytest.approx([0.1, 0.0])
    # Distances between the robots: 0.2, 9.5, 12.
    assert s["min_robot_distance"] == pytest.approx(0.2)
    assert (s["robot_worst_i"], s["robot_worst_j"]) == (0, 1)
    assert s["robot_worst_time"] == 0.0
    assert (s["robot_worst_x"], s["robot_worst_y"]) == pytest.approx((2.1, 0.0))
    assert s["robot_violation_depth"] == pytest.approx(0.1)
    assert s["robot_violation_time"] == pytest.approx(0.1)
    assert s["robot_violating_robots"] == 2
    assert s["min_robot_distance_initialization"] == pytest.approx(0.2)
    assert s["min_robot_distance_tracking"] == pytest.approx(12.0)
    assert s["robot_min_distance"] == pytest.approx([0.2, 0.2])
    assert s["robot_nearest"] == [1, 0] and s["robot_nearest_time"] == [0.0, 0.0]
    assert s["robot_distance_violation_time"] == pytest.approx([0.1, 0.1])
    # Robot 0 to obstacles 0, 1: -0.1 and |(-2, 0) - (10, 1)| - 0.3; robot 1: 1.6, 0.7.
    by_obstacle = safety.clearance_by_obstacle(XY, OBSTACLES, 0.1)
    np.testing.assert_allclose(by_obstacle, [[-0.1, math.hypot(8, 1) - 0.3], [1.6, 0.7]])
    assert s["violation"] == 1
    json.dumps(s, allow_nan=True)  # plain numbers and lists only


def test_a_safe_run_and_one_without_obstacles_or_neighbours() -> None:
    far = XY + np.array([[0.0, 5.0], [0.0, -5.0]])  # robot 0 at y = 5, robot 1 at y = -5
    s = safety_summary(T3, far, OBSTACLES, 0.1, 0.3, tracking_start=0.15)
    assert s["violation"] == 0 and violation_lines(s, 0.15) == [] and worst_cases(s) == []
    lone = safety_summary(T3, XY[:, :1], np.zeros((0, 3)), 0.1, 0.3, tracking_start=0.0)
    assert lone["violation"] == 0
    assert math.isnan(lone["min_obstacle_clearance"]) and math.isnan(lone["min_robot_distance"])
    assert lone["num_obstacles"] == 0 and lone["obstacle_violation_time"] == 0.0


def test_violation_lines_name_robot_obstacle_pair_time_and_depth() -> None:
    assert violation_lines(summary(), tracking_start=0.15) == [
        "obstacle clearance violated: robot f1 (footprint radius 0.1 m) overlapped "
        "world.obstacles[0] by 0.100 m at t = 0.10 s, during initialization; "
        "1 robot(s) inside an obstacle for 0.10 s in all",
        "safety distance violated: robots f1 and f2 came within 0.200 m, 0.100 m inside "
        "allocation.safety_distance 0.3 m, at t = 0.00 s, during initialization; "
        "2 robot(s) too close for 0.10 s in all",
    ]
    (x0, y0, _), (x1, y1, _) = worst_cases(summary())
    assert (x0, y0, x1, y1) == pytest.approx((0.5, 0.0, 2.1, 0.0))


def test_nearest_neighbours_k_d_tree_and_dense_agree_with_brute_force() -> None:
    rng = np.random.default_rng(3)
    for n in (5, safety.DENSE_MAX_ROBOTS + 16):
        xy = rng.uniform(-10, 10, size=(4, n, 2))
        xy[2, 1] = xy[2, 0]  # two coincident robots
        d, j = nearest_neighbours(xy)
        full = np.hypot(*(xy[:, :, None, :] - xy[:, None, :, :]).transpose(3, 0, 1, 2))
        full[:, np.arange(n), np.arange(n)] = np.inf
        assert d == pytest.approx(full.min(axis=2), abs=1e-12)
        assert np.take_along_axis(full, j[..., None], axis=2)[..., 0] == pytest.approx(d)
        assert d[2, 0] == 0.0 and d[2, 1] == 0.0


def test_obstacle_clearance_is_the_same_in_small_chunks(monkeypatch) -> None:
    rng = np.random.default_rng(4)
    xy = rng.uniform(-5, 5, size=(50, 7, 2))
    obs = np.column_stack([rng.uniform(-5, 5, (4, 2)), rng.uniform(0.1, 1, 4)])
    whole = obstacle_clearance(xy, obs, 0.2)
    monkeypatch.setattr(safety, "_CHUNK_ELEMENTS", 10)
    chunked = obstacle_clearance(xy, obs, 0.2)
    brute = np.hypot(xy[..., None, 0] - obs[:, 0], xy[..., None, 1] - obs[:, 1]) - obs[:, 2] - 0.2
    assert all(np.array_equal(a, b) for a, b in zip(whole, chunked, strict=True))
    assert whole[0] == pytest.approx(brute.min(axis=2))
    assert np.array_equal(whole[1], brute.argmin(axis=2))
    assert whole[2] == pytest.approx(brute.min(axis=0))  # (N, K): per robot and obstacle


def test_safety_markdown_counts_runs_with_a_violation_per_controller(unpadded) -> None:
    bad, good = summary(), safety_summary(T3, XY + [[0, 5], [0, -5]], OBSTACLES, 0.1, 0.3, 0.15)
    md = unpadded(
        safety_markdown(
            {
                "fsmc": [{"safety": good}, {"safety": good}],
                "smc": [{"safety": bad}, {"safety": good}],
            },
            ["fsmc", "smc"],
        )
    )
    assert "| fsmc | 2 | 0 | 0 | 0 |" in md
    assert "| smc | 2 | 1 | 1 | 1 | -0.100 | 0.200 |" in md


# ------------------------------------------------------------------ the padded planner


def test_detour_circles_pad_shrink_to_the_nearest_point_and_never_below_r() -> None:
    obs = [[0.0, 0.0, 0.5], [10.0, 0.0, 0.5]]
    points = np.array([[0.7, 0.0], [10.3, 0.0], [20.0, 0.0]])
    out = detour_circles(obs, 0.4, points)
    # Obstacle 0: 0.5 + 0.4 = 0.9 shrinks to the point 0.7 m away; obstacle 1: the point
    # 0.3 m away is inside r already (refused later by allocate), so r stays.
    assert out[:, 2] == pytest.approx([0.7, 0.5])
    assert detour_circles(obs, 0.4, points[2:])[:, 2] == pytest.approx([0.9, 0.9])
    assert np.array_equal(detour_circles(obs, 0.0, points), np.array(obs))


def _arc_distance(phi: np.ndarray) -> np.ndarray:
    """Distance of the pair of `test_detour_collision_*` at arc angle phi (hand-derived).

    Robot 0 (speed 1) drives (0, 0) -> (4, 0), then the semicircle of radius 1 around
    (5, 0), bulging left: (5 - cos phi, sin phi) at t = 4 + phi. Robot 1 drives along
    y = 1.6 at the same speed: (4 + phi, 1.6).
    """
    return np.hypot(4.0 + phi - (5.0 - np.cos(phi)), 1.6 - np.sin(phi))


@pytest.mark.slow
def test_detour_collision_sees_a_meeting_on_the_semicircle() -> None:
    starts, targets = [[0.0, 0.0], [0.0, 1.6]], [[10.0, 0.0], [10.0, 1.6]]
    a = allocate(starts, targets, speed=1.0, safety_distance=1.0, obstacles=[(5, 0, 1)])
    assert a.detours == ((0,), ()) and a.min_separation == pytest.approx(1.6)  # Eq. (3)
    c = detour_collision(a, 1.0)
    phi = np.linspace(0.0, math.pi, 200_001)
    d = _arc_distance(phi)
    assert (c.i, c.j) == (0, 1)
    assert c.min_distance == pytest.approx(d.min(), abs=0.005)
    assert c.min_time == pytest.approx(4.0 + phi[d.argmin()], abs=0.01)
    assert c.time == pytest.approx(4.0 + phi[np.argmax(d < 1.0)], abs=0.003)
    assert detour_collision(a, 0.8) is None  # the closest approach is 0.828 m
    with pytest.raises(Exception, match="robots 0 and 1 come within 0.8"):
        allocate(
            starts,
            targets,
            speed=1.0,
            safety_distance=1.0,
            obstacles=[(5, 0, 1)],
            collision_model="paths",
        )


# ------------------------------------------------- a 5-robot circle behind an obstacle

# A 5-robot circle starts behind an obstacle of influence radius 0.4 m; robot
# f5's straight path runs through the obstacle's centre, so its Eq. (2) semicircle keeps
# exactly 0.400 m from the centre, and the tracking controller cuts the corners.
CIRCLE5 = """
name: circle5_obstacle
formation: {shape: circle, num_robots: 5, spacing: 1.0}
initial: {offset: [-4.0, -2.0, 0.0]}
allocation:
  enabled: true
  speed: 2.0
  safety_distance: 0.3
world:
  obstacles: [[-1.737, -1.809, 0.4]]
simulation: {duration: 4.0}
"""


def _circle5(**allocation):
    from formation_drake.scenario import load_scenario_text

    s = load_scenario_text(CIRCLE5)
    for key, value in allocation.items():
        setattr(s.allocation, key, value)
    return s


def test_paper_literal_detour_grazes_the_obstacle_edge() -> None:
    from formation_drake.builder import build_diagram

    built = build_diagram(_circle5(detour="paper"))
    a = built.allocator.compute(built.initial_state)
    assert a.detours[4] == (0,)
    t = np.linspace(0.0, a.init_time, 4001)
    xy = np.stack([path_point(a, float(tt))[0][4] for tt in t])
    assert np.hypot(xy[:, 0] + 1.737, xy[:, 1] + 1.809).min() == pytest.approx(0.4, abs=2e-3)


@pytest.mark.slow
def test_paper_literal_mode_reports_the_violation(tmp_path, run_verb) -> None:
    path = tmp_path / "circle5.yaml"
    path.write_text(CIRCLE5)
    out = tmp_path / "run"
    proc = run_verb(
        "run", str(path), "--set", "allocation.detour=paper", "--duration", "2.5", "--no-meshcat",
        "--allow-failures", "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    # Safety warnings (a 2.5 s run also gets the verdict that it did not settle).
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("warning: obstacle")]
    assert len(warnings) == 1, proc.stderr
    assert warnings[0].startswith(
        "warning: obstacle clearance violated: robot f5 (footprint radius 0.225 m) "
        "overlapped world.obstacles[0] by 0.4"
    )
    assert "during initialization" in warnings[0]
    assert "min obstacle clearance, whole run: -0.4" in proc.stdout
    m = json.loads((out / "metrics.json").read_text())["safety"]
    # The centre came within 0.4 + 0.225 - 0.41 = 0.215 m of the obstacle's centre.
    assert m["violation"] == 1 and m["obstacle_worst_robot"] == 4
    assert 0.35 < m["obstacle_violation_depth"] < 0.5
    tracking_start = json.loads((out / "metrics.json").read_text())["formation"]["tracking_start"]
    assert m["obstacle_worst_time"] < tracking_start
    assert "Warning:" in (out / "index.html").read_text()


@pytest.mark.slow
def test_padded_detours_make_the_case_collision_free() -> None:
    from formation_drake.builder import build_diagram
    from formation_drake.simulate import simulate

    result = simulate(build_diagram(_circle5()))
    assert result.tracking_start < 4.0 - 0.5  # half a second of tracking at least
    m = result.metrics["safety"]
    assert m["violation"] == 0, violation_lines(m, result.tracking_start)
    assert m["min_obstacle_clearance"] > 0.05
    assert m["min_robot_distance"] >= 0.3


def test_paper_mode_allocates_exactly_as_eq_2() -> None:
    """detour: paper gives the allocation of the unpadded obstacles, bit for bit."""
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario

    s = load_scenario("triangle_curve")
    s.allocation.detour = "paper"
    built = build_diagram(s)
    a = built.allocator.compute(built.initial_state)
    starts = built.initial_state.reshape(-1, 5)[:, :2]
    b = allocate(
        starts, built.targets, speed=2.0, safety_distance=0.3, obstacles=s.world.obstacles
    )
    assert np.array_equal(a.path_lengths, b.path_lengths)
    assert np.array_equal(a.assignment, b.assignment) and a.init_time == b.init_time


def test_sweep_summary_counts_violations_per_grid_point() -> None:
    from formation_drake.batch import RunSpec
    from formation_drake.cli.sweep import summary_table

    points = [(("disturbance.scale", "0"),), (("disturbance.scale", "1"),)]
    specs = [RunSpec("triangle_line", p, seed) for p in points for seed in (0, 1)]
    values = [(0, 0.5, 0.9), (0, 0.4, 0.8), (1, -0.2, 0.7), (0, 0.1, 0.25)]
    rows = [
        {
            "status": "ok",
            "error": "",
            "safety.violation": v,
            "safety.min_obstacle_clearance": c,
            "safety.min_robot_distance": d,
        }
        for v, c, d in values
    ]
    lines = summary_table(points, specs, rows).splitlines()
    assert lines[0].split(" | ")[-3:] == ["violations", "min clearance [m]", "min robot dist [m]"]
    cells = [[c.strip() for c in line.split(" | ")] for line in lines[2:]]
    assert cells[0][0] == "disturbance.scale=0" and cells[0][-3:] == ["0", "0.400", "0.800"]
    # The violation flag counts, and the worst values over the point's seeds are shown.
    assert cells[1][-3:] == ["1", "-0.200", "0.250"]


def test_replay_marks_the_violation_point() -> None:
    from formation_drake.systems.formation_visualizer import FormationVisualizer, start_meshcat

    mc = start_meshcat()
    viz = FormationVisualizer(mc, 2, 0.04)
    for k, (x, y, _) in enumerate(worst_cases(summary())):
        viz.mark_violation(k, x, y)
    assert mc.HasPath("formation/safety/violation_0")  # the obstacle case
    assert mc.HasPath("formation/safety/violation_1")  # the pair case
    assert not mc.HasPath("formation/safety/violation_2")


def test_a_padded_detour_that_does_not_fit_names_the_padding() -> None:
    from formation_drake.errors import UserError
    from formation_drake.scenario import AllocationConfig
    from formation_drake.systems.target_allocator import TargetAllocator

    # Start (0, 0), target (1, 0), obstacle r = 0.1 at (0.5, 0.3): Eq. (2) passes it by,
    # but the padded circle (0.1 + 0.225 + 0.3, shrunk to the start's 0.583 m) needs a
    # chord of 1.17 m on a 1 m segment.
    config = AllocationConfig(enabled=True, safety_distance=0.0)
    obstacles = [[0.5, 0.3, 0.1]]
    state = np.zeros(5)
    paper = AllocationConfig(**{**vars(config), "detour": "paper"})
    assert TargetAllocator(1, [[1.0, 0.0]], paper, 0.225, obstacles).compute(state).detours == (
        (),
    )
    with pytest.raises(UserError, match=r"do not fit on it \(with padded detours: .*0\.3 m"):
        TargetAllocator(1, [[1.0, 0.0]], config, 0.225, obstacles).compute(state)
