"""Unsafe inputs are refused before simulating, with one line naming the field (docs/safety.md)."""

from __future__ import annotations

import tempfile

import numpy as np
import pytest

from formation_drake.cli import compare, run, sweep
from formation_drake.cli.preflight import check_out_dir, check_scenario
from formation_drake.errors import UserError
from formation_drake.scenario import apply_override, load_scenario, validate_scenario

POSES = "[[-9, 4, 0], [-8.5, -3.5, 0], [-7, -8, 0]]"


def refused(verb, argv: list[str], capsys) -> str:
    """The one error line of `verb.main(argv)`, which must exit 2."""
    assert verb.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("error: ")
    return err[0][len("error: ") :]


def run_refused(capsys, *sets: str, scenario: str = "triangle_curve", extra=()) -> str:
    argv = [scenario, "--no-meshcat", "--duration", "0.1", *extra]
    for item in sets:
        argv += ["--set", item]
    return refused(run, argv, capsys)


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (
            ["world.obstacles=[[0.0, 0.0, 0.5]]"],
            "world.obstacles[0]: target point 0 at (0.5774, 0) (slot 0 of the formation "
            "at leader.start, where tracking starts) is 0.5774 m from the centre of "
            "world.obstacles[0], inside its influence radius 0.5 m + "
            "robot.footprint_radius 0.225 m",
        ),
        (
            ["initial.poses=[[-9, 4, 0], [-9, 4, 0], [-7, -8, 0]]"],
            "initial.poses[1]: the starts of robots f1 and f2 coincide",
        ),
        (
            ["initial.poses=[[-9, 4, 0], [-9, 4.25, 0], [-7, -8, 0]]"],
            "initial.poses[1]: the starts of robots f1 and f2 are 0.25 m apart, closer than "
            "allocation.safety_distance 0.3 m",
        ),
        (
            ["initial.poses=[[-9, 4, 0], [-3.7, -4.3, 0], [-7, -8, 0]]"],
            "initial.poses[1]: robot f2 starts at (-3.7, -4.3), 0.1 m from the centre of "
            "world.obstacles[1], inside its influence radius 0.04 m + "
            "robot.footprint_radius 0.225 m",
        ),
        (
            ["world.obstacles=[[0, 0]]"],
            "world.obstacles[0]: expected [x, y, influence_radius], got 2 values",
        ),
        (
            ["world.obstacles=[[0, 0, 0]]"],
            "world.obstacles[0]: influence radius must be positive, got 0",
        ),
        (["world.obstacles=[[0, 0, .nan]]"], "world.obstacles[0][2]: must be a finite"),
        (
            ["allocation.extra_targets=[[-4.6, 2.3]]"],
            "allocation.extra_targets[0]: target point (-4.6, 2.3) is 0.1 m from the centre of "
            "world.obstacles[0], inside its influence radius 0.04 m + "
            "robot.footprint_radius 0.225 m",
        ),
        (
            ["formation.spacing=0.25"],
            "formation.spacing: the slots of robots f1 and f2 are 0.25 m apart, closer than "
            "allocation.safety_distance 0.3 m, so the formation itself violates the safety "
            "distance while it is tracked",
        ),
    ],
)
def test_run_refuses_unsafe_scenarios(capsys, sets, message) -> None:
    assert run_refused(capsys, *sets).startswith(message)


def test_derived_starts_name_what_produced_them(capsys) -> None:
    # wedge_30: robot i starts at slot i shifted by initial.offset [-3, 0, 0], jittered.
    from formation_drake.builder import scenario_slots

    x, y = scenario_slots(load_scenario("wedge_30"))[1][0] + [-3.0, 0.0]
    text = run_refused(
        capsys, f"world.obstacles=[[{x}, {y}, 0.1]]", "randomization.start_jitter=[0, 0, 0]",
        scenario="wedge_30",
    )  # fmt: skip
    assert text.startswith(
        "initial.offset: robot f1 starts at its slot shifted by initial.offset, "
    )
    text = run_refused(capsys, "randomization.start_jitter=[0.5, 0.5, 0]", scenario="wedge_30")
    assert text.startswith(
        "randomization.start_jitter: with simulation.seed 0 the jittered starts of robots"
    )
    assert text.endswith("closer than allocation.safety_distance 0.3 m")
    text = run_refused(
        capsys,
        "formation.shape=explicit",
        "formation.slots=[[0, 0], [0, 1], [0, 1.1]]",
        scenario="wedge_30",
    )
    assert text.startswith("formation.slots[2]: the slots of robots f2 and f3 are 0.1 m apart")


def test_the_checked_starts_are_the_simulated_ones() -> None:
    """Every seed's jittered starts are those of the simulation (same generator draws)."""
    from formation_drake.builder import build_diagram

    s = load_scenario("wedge_30")
    apply_override(s, "randomization.start_jitter", "[0.3, 0.3, 0]")
    bad = []
    for seed in range(6):
        s.simulation.seed = seed
        validate_scenario(s)
        try:
            check_scenario(s)
        except UserError:
            bad.append(seed)
            continue
        x = build_diagram(s).initial_state.reshape(-1, 5)[:, :2]
        d = ((x[:, None] - x[None]) ** 2).sum(axis=2) ** 0.5
        d[range(len(x)), range(len(x))] = 9.0
        assert d.min() >= 0.3
    assert bad, "a jitter of 0.3 m on 0.8 m spacing should make some seed unsafe"


def test_out_must_be_a_writable_folder(capsys, tmp_path, monkeypatch) -> None:
    afile = tmp_path / "a_file"
    afile.write_text("x")
    extra = ["--out", str(afile)]
    assert run_refused(capsys, extra=extra) == f"--out: {afile} exists and is not a folder"
    extra = ["--out", str(afile / "sub")]
    assert (
        run_refused(capsys, extra=extra)
        == f"--out: {afile / 'sub'}: {afile} is a file, not a folder"
    )
    assert check_out_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # checking creates nothing

    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    with pytest.raises(UserError, match=f"^--out: cannot write in {tmp_path}: Permission denied$"):
        check_out_dir(tmp_path / "run")


def test_compare_and_sweep_check_before_a_cluster_starts(capsys, tmp_path) -> None:
    out = tmp_path / "never"
    text = refused(
        compare,
        ["triangle_curve", "--controllers", "fsmc", "smc", "--seeds", "2", "--out", str(out),
         "--set", "world.obstacles=[[0.0, 0.0, 0.5]]"],
        capsys,
    )  # fmt: skip
    assert text.startswith("world.obstacles[0]: target point 0 at (0.5774, 0)")
    # A jitter of 0.3 m on the 0.8 m wedge puts two robots of some seed closer than the
    # safety distance: named with its seed.
    text = refused(
        compare,
        ["wedge_30", "--controllers", "fsmc", "smc", "--seeds", "6", "--out", str(out),
         "--set", "randomization.start_jitter=[0.3, 0.3, 0]"],
        capsys,
    )  # fmt: skip
    assert text.startswith("randomization.start_jitter: with simulation.seed ")
    text = refused(
        sweep,
        ["triangle_line", "--grid", "formation.spacing=1.0,0.2", "--out", str(out)],
        capsys,
    )
    assert text.startswith("--grid formation.spacing=0.2: formation.spacing: the slots of")
    assert not out.exists()


def test_close_pair_is_the_same_among_all_pairs_and_by_kd_tree(monkeypatch):
    # Up to DENSE_MAX_POINTS points every pair is checked (no scipy import); above, a
    # k-d tree finds the candidates. Both must name the same pair: smallest j, then i.
    from formation_drake.cli import preflight

    rng = np.random.default_rng(3)
    found = 0
    for _ in range(30):
        n = int(rng.integers(2, 40))
        pts = rng.uniform(0, 5, (n, 2))
        if rng.random() < 0.3:
            pts[int(rng.integers(1, n))] = pts[0]  # a coincident pair
        distance = float(rng.uniform(0.0, 1.0))
        dense = preflight._close_pair(pts, distance)
        with monkeypatch.context() as m:
            m.setattr(preflight, "DENSE_MAX_POINTS", 0)
            by_tree = preflight._close_pair(pts, distance)
        assert dense == by_tree
        found += dense is not None
    assert found >= 10
    assert preflight._close_pair(np.array([[0.0, 0.0], [3.0, 4.0]]), 5.0) is None
    assert preflight._close_pair(np.array([[0.0, 0.0], [3.0, 4.0]]), 5.0001) == (0, 1, 5.0)
