"""The safety_filter block kind: contract, registry, scenario key, options, outputs.

What a filter block is and where it sits (docs/safety.md "Safety filter"): between the
controller's wheel torques and the plant, found by name, file or entry point, given by
``safety_filter`` in a scenario, ``--safety-filter`` on the verbs, or a study item's
``safety_filter`` key. The built-in cbf's compiled kernel is exercised in
tests/test_safety_filter_kernel.py; here the plumbing is, with user filters written
for each case and, for cbf's system, a stand-in kernel that passes the torques through.
"""

from __future__ import annotations

import json
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

from formation_drake.blocks import BlockSpec
from formation_drake.errors import UserError
from formation_drake.scenario import apply_block_spec, apply_override, load_scenario

# A filter file: a LeafSystem with the contract's ports that applies ACTION to u_nom.
FILTER_FILE = """
import numpy as np
from pydrake.systems.framework import LeafSystem
from formation_drake.blocks import Block, block

class Filter(LeafSystem):
    def __init__(self, n, out_size):
        super().__init__()
        self.n = n
        self.DeclareVectorInputPort("wheel_torque", 2 * n)
        self.DeclareVectorInputPort("robot_state", 5 * n)
        self.DeclareVectorOutputPort("wheel_torque", out_size, self._calc)

    def _calc(self, context, out):
        u = np.array(self.get_input_port(0).Eval(context))
        t = context.get_time()
        {action}
        out.SetFromVector(u[: out.size()])

@block("safety_filter", name="{name}")
def make(ctx):
    n = ctx.num_robots
    return Block(system=Filter(n, {out_size}))
"""


def filter_file(tmp_path: Path, name: str, action: str = "pass", out_size: str = "2 * n") -> Path:
    path = tmp_path / f"{name}.py"
    path.write_text(
        textwrap.dedent(FILTER_FILE).format(action=action, name=name, out_size=out_size)
    )
    return path


def short(name: str = "triangle_line", duration: float = 1.0):
    s = load_scenario(name)
    s.simulation.duration = duration
    return s


def run_main(capsys, *argv: str) -> tuple[int, str]:
    from formation_drake.cli.run import main

    rc = main([*argv, "--no-meshcat"])
    return rc, capsys.readouterr().err


@pytest.fixture
def standin_kernel(monkeypatch):
    """A stand-in for the compiled kernel: copies u_nom, barrier value 1 everywhere."""
    import formation_drake.kernels
    from formation_drake.kernels import safety_filter as compiled

    module = types.ModuleType("formation_drake.kernels.safety_filter")
    module.PARAMS = compiled.PARAMS
    module.DIAGNOSTICS = ("intervened", "correction", "min_barrier", "infeasible")
    module.calls = []

    def filter_torques(u_nom, state, obstacles, params, u_out, diag_out):
        module.calls.append((obstacles.copy(), params.copy()))
        u_out[:] = u_nom
        diag_out[:] = 0.0
        diag_out[:, 2] = 1.0

    module.filter_torques = filter_torques
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setattr(formation_drake.kernels, "safety_filter", module, raising=False)
    return module


# ----------------------------------------------------------------------- world.obstacles


def test_the_obstacles_are_the_worlds(standin_kernel) -> None:
    from formation_drake.builder import build_diagram

    s = short()
    assert s.world.obstacles == [[-4.6, 2.2, 0.04], [-3.6, -4.3, 0.04]]
    apply_block_spec(s, "safety_filter", BlockSpec("cbf"))
    built = build_diagram(s)
    # The allocator plans around them, the filter is given the same rows.
    assert built.allocator.obstacles == s.world.obstacles
    filt = built.systems["cbf_safety_filter"]
    assert filt.obstacles.tolist() == s.world.obstacles
    with pytest.raises(UserError, match=r"^allocation.obstacles: moved to world.obstacles"):
        apply_override(s, "allocation.obstacles", "[[0, 0, 1]]")


# ------------------------------------------------------------------------ the registry


@pytest.mark.parametrize(
    "group, name, message",
    [
        (
            "controller",
            "cbf",
            "controller block 'cbf': is a safety filter, not a controller (give it with "
            "--safety-filter)",
        ),
        (
            "safety_filter",
            "fsmc",
            "safety filter block 'fsmc': is a controller, not a safety filter (give it "
            "with --controller)",
        ),
        ("safety_filter", "cbx", "safety filter block 'cbx': unknown name (did you mean 'cbf'?)"),
    ],
)
def test_a_block_in_the_wrong_place_is_named(group: str, name: str, message: str) -> None:
    from formation_drake.registry import resolve

    with pytest.raises(UserError) as e:
        resolve(group, name)
    assert str(e.value).startswith(message), str(e.value)


def test_a_filter_file_is_not_a_controller(tmp_path: Path) -> None:
    from formation_drake.registry import resolve

    path = filter_file(tmp_path, "halve")
    assert resolve("safety_filter", str(path)).name == "halve"
    with pytest.raises(UserError, match="is a safety_filter block, expected controller or"):
        resolve("controller", str(path))


def test_an_entry_point_filter_is_found(monkeypatch, tmp_path: Path) -> None:
    import importlib.metadata

    from formation_drake import registry

    path = filter_file(tmp_path, "entry_filter")
    monkeypatch.syspath_prepend(str(tmp_path))
    point = importlib.metadata.EntryPoint(
        "my_filter", "entry_filter:make", "formation_drake.safety_filters"
    )
    real = importlib.metadata.entry_points

    def entry_points(group: str):
        return [point] if group == "formation_drake.safety_filters" else real(group=group)

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    assert path.exists()
    assert registry.resolve("safety_filter", "my_filter").info.kind == "safety_filter"


# ------------------------------------------------------------------------ the scenario


def test_the_scenario_key(standin_kernel) -> None:
    from formation_drake.scenario import load_scenario_text

    assert load_scenario_text("safety_filter: null").safety_filter.name == ""
    s = load_scenario_text("safety_filter: {name: cbf, params: {lookahead: 0.2}}")
    assert (s.safety_filter.name, s.safety_filter.params) == ("cbf", {"lookahead": 0.2})
    for text, message in [
        ("safety_filter: {params: {lookahead: 0.2}}", "safety_filter.params: given without"),
        (
            "safety_filter: {name: cbf, params: {lookahead: -0.1}}",
            "safety_filter.params.lookahead: must be positive, got -0.1",
        ),
        (
            "safety_filter: {name: cbf, params: {obstacle_margin: -1}}",
            "safety_filter.params.obstacle_margin: must be >= 0, got -1",
        ),
        (
            "safety_filter: {name: cbf, params: {barrier_rate: 0}}",
            "safety_filter.params.barrier_rate: must be positive, got 0",
        ),
        (
            "safety_filter: {name: cbf, params: {lookahed: 0.2}}",
            "safety_filter.params.lookahed: block 'cbf' has no such parameter",
        ),
    ]:
        with pytest.raises(UserError) as e:
            load_scenario_text(text)
        assert str(e.value).startswith(message), str(e.value)


def test_none_removes_the_filter() -> None:
    from formation_drake.scenario import load_scenario_text

    s = load_scenario_text("safety_filter: {name: cbf, params: {lookahead: 0.2}}")
    apply_override(s, "safety_filter.name", "none")
    assert (s.safety_filter.name, s.safety_filter.params) == ("", {})


def test_cbf_gets_the_plant_model_robot_and_limits(standin_kernel) -> None:
    from formation_drake.builder import build_diagram
    from formation_drake.laws.plant import plant_coefficients

    s = short()
    s.environment.torque_limit = 3.5
    s.disturbance.scale = 0.5
    apply_block_spec(s, "safety_filter", BlockSpec("cbf", {"barrier_rate": 3.0}))
    system = build_diagram(s).systems["cbf_safety_filter"]
    values = dict(zip(standin_kernel.PARAMS, system.params, strict=True))
    k = plant_coefficients(s.robot)
    assert values["a_v"] == k.a_v and values["f_w"] == k.f_w
    assert values["footprint_radius"] == 0.225
    assert values["torque_limit"] == 3.5
    assert values["lam"] == 3.0 and values["com_offset"] == s.robot.com_offset
    # |d_R + d_L| <= 2 scale, |d_R - d_L| <= 2 scale: delta = 2 scale g.
    assert values["delta_v_max"] == pytest.approx(2 * 0.5 * k.g_v, rel=1e-15)
    assert values["delta_w_max"] == pytest.approx(2 * 0.5 * k.g_w, rel=1e-15)
    # Centres kept the safety distance 0.3 m + robot_margin 0.05 m apart.
    assert values["robot_distance"] == pytest.approx(0.35, rel=1e-15)


# -------------------------------------------------------------------- in the closed loop


def test_a_filter_that_never_acts_changes_no_number(standin_kernel) -> None:
    from formation_drake.builder import build_diagram
    from formation_drake.simulate import simulate

    s = short(duration=0.5)
    plain = simulate(build_diagram(s))
    apply_block_spec(s, "safety_filter", BlockSpec("cbf"))
    built = build_diagram(s)
    filtered = simulate(built)
    assert np.array_equal(plain.logs["state"], filtered.logs["state"])
    assert np.array_equal(plain.logs["torque"], filtered.logs["torque"])
    assert np.array_equal(filtered.logs["nominal_torque"], filtered.logs["filtered_torque"])
    sf = filtered.metrics["safety_filter"]
    assert sf["intervened_share"] == 0.0 and sf["max_correction"] == 0.0
    assert sf["min_barrier"] == 1.0 and sf["infeasible_samples"] == 0
    # One kernel call per control tick (0.5 s at 1 kHz), not one per Drake evaluation.
    assert built.systems["cbf_safety_filter"].ticks in (500, 501)
    assert "safety_filter" not in plain.metrics


def test_the_filter_sits_before_the_delay_and_the_limit(tmp_path: Path) -> None:
    from formation_drake.builder import build_diagram
    from formation_drake.simulate import simulate

    # Robot f1's torques doubled: the limit after the filter still holds them.
    path = filter_file(tmp_path, "double_f1", "u[:2] *= 2.0")
    s = short(duration=0.3)
    s.environment.torque_limit = 1.0
    s.environment.actuation_delay = True
    apply_block_spec(s, "safety_filter", BlockSpec(str(path)))
    lg = simulate(build_diagram(s)).logs
    assert np.array_equal(lg["filtered_torque"][:, :2], 2.0 * lg["nominal_torque"][:, :2])
    assert np.abs(lg["torque"]).max() <= 1.0
    # The delay then the limit act on the filtered torque: the log shows the applied
    # torque two control samples behind the filter's (as it shows it behind the
    # controller's without a filter), clipped.
    expected = np.clip(lg["filtered_torque"][:-2], -1.0, 1.0)
    assert np.array_equal(lg["torque"][2:], expected)
    assert not np.array_equal(lg["torque"][1:], np.clip(lg["filtered_torque"][:-1], -1, 1))


def test_the_metrics_of_a_filter_that_acts_on_one_robot(tmp_path: Path) -> None:
    from formation_drake.builder import build_diagram
    from formation_drake.simulate import simulate

    # u_R, u_L of f1 become 0: |u - u_nom| = |u_nom of f1|; f2, f3 untouched.
    path = filter_file(tmp_path, "stop_f1", "u[:2] = 0.0")
    s = short(duration=0.3)
    apply_block_spec(s, "safety_filter", BlockSpec(str(path)))
    r = simulate(build_diagram(s))
    sf = r.metrics["safety_filter"]
    u_nom = r.logs["nominal_torque"]
    acts = np.any(u_nom[:, :2] != 0.0, axis=1)
    assert sf["intervened_share"] == pytest.approx(acts.mean(), abs=1e-15)
    assert sf["intervened_robot_share"] == pytest.approx(acts.mean() / 3, abs=1e-15)
    norm = np.hypot(u_nom[:, 0], u_nom[:, 1])
    assert sf["max_correction"] == pytest.approx(norm.max(), rel=1e-12)
    assert sf["mean_correction"] == pytest.approx(norm.sum() / (3 * len(norm)), rel=1e-12)
    # A filter that logs no barrier, no infeasibility and measures no time says so.
    assert np.isnan(sf["min_barrier"]) and np.isnan(sf["infeasible_samples"])
    assert np.isnan(sf["time_per_tick_us"])


def test_a_filter_output_of_the_wrong_size_is_one_line(tmp_path: Path, capsys) -> None:
    path = filter_file(tmp_path, "short_out", out_size="2 * n - 1")
    rc, err = run_main(
        capsys, "triangle_line", "--safety-filter", str(path), "--out", str(tmp_path / "o")
    )
    assert rc == 2 and err.strip().splitlines() == [
        "error: block 'short_out': output port 'wheel_torque': expected size 6 (2 x N, "
        "N = 3), found 5"
    ]
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_filter_that_returns_nan_fails_the_run_naming_it(tmp_path: Path, capsys) -> None:
    path = filter_file(tmp_path, "nan_filter", "u[3] = np.nan if t >= 0.1 else u[3]")
    rc, err = run_main(
        capsys, "triangle_line", "--safety-filter", str(path), "--duration", "0.5",
        "--out", str(tmp_path / "o"),
    )  # fmt: skip
    lines = err.strip().splitlines()
    assert rc == 3 and len(lines) == 1, err
    assert lines[0].startswith(
        "error: block 'nan_filter': output 'wheel_torque' is not finite at t = 0.1"
    ), lines[0]
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_a_filter_that_raises_is_one_line(tmp_path: Path, capsys) -> None:
    path = filter_file(tmp_path, "raiser", "if t > 0.05: raise ValueError('no map')")
    rc, err = run_main(
        capsys, "triangle_line", "--safety-filter", str(path), "--duration", "0.2",
        "--out", str(tmp_path / "o"),
    )  # fmt: skip
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert lines[0].startswith("error: block 'raiser': raised ValueError at t = 0.05")
    assert lines[0].endswith("raiser.py:17: no map"), lines[0]
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_an_unknown_filter_on_the_command_line(capsys, tmp_path: Path) -> None:
    rc, err = run_main(capsys, "triangle_line", "--safety-filter", "cbx")
    assert rc == 2
    assert err.startswith(
        "error: --safety-filter: safety filter block 'cbx': unknown name (did you mean 'cbf'?)"
    ), err


def test_run_with_a_filter_writes_its_numbers_and_figure(tmp_path: Path, capsys) -> None:
    path = filter_file(tmp_path, "stop_f1", "u[:2] = 0.0")
    out = tmp_path / "run"
    rc, err = run_main(
        capsys, "triangle_line", "--safety-filter", str(path), "--duration", "0.3",
        "--out", str(out),
    )  # fmt: skip
    assert rc == 0, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["safety_filter"]["intervened_share"] > 0
    # Numbers only, so that a study's table holds the group (the name is the run's).
    assert all(v is None or isinstance(v, int | float) for v in metrics["safety_filter"].values())
    assert (out / "safety_filter.png").stat().st_size > 0
    assert "safety_filter.png" in (out / "index.html").read_text()
    with np.load(out / "log.npz") as log:
        assert log["nominal_torque"].shape == log["filtered_torque"].shape
        assert log["filtered_torque"].shape == log["torque"].shape


# ---------------------------------------------------------------------------- studies


def test_a_study_item_takes_a_safety_filter(standin_kernel) -> None:
    from formation_drake.batch.run_spec import RunSpec, prepare_scenario
    from formation_drake.cli.compare import study_items
    from formation_drake.registry import parse_block_spec, spec_text

    spec = parse_block_spec("{name: fsmc, safety_filter: cbf}", "--controllers")
    assert spec.safety_filter == BlockSpec("cbf")
    assert parse_block_spec(spec_text(spec), "--controllers") == spec
    items = study_items(
        ["fsmc", "{name: fsmc, safety_filter: {name: cbf, params: {lookahead: 0.2}}}"]
    )
    assert [i.label for i in items] == ["fsmc", "fsmc+cbf"]
    s = prepare_scenario(RunSpec("triangle_line", controller=items[1].spec))
    assert (s.safety_filter.name, s.safety_filter.params) == ("cbf", {"lookahead": 0.2})
    assert (
        prepare_scenario(RunSpec("triangle_line", controller=items[0].spec)).safety_filter.name
        == ""
    )
    # A study without filters keeps its run ids.
    assert (
        RunSpec("triangle_line", controller=items[0].spec).run_id
        == RunSpec("triangle_line", controller="fsmc").run_id
    )
    assert (
        RunSpec("triangle_line", controller=items[1].spec).run_id
        != RunSpec("triangle_line", controller="fsmc").run_id
    )
    with pytest.raises(UserError, match=r"safety_filter must be a filter name or"):
        parse_block_spec("{name: fsmc, safety_filter: [cbf]}", "--controllers")
    with pytest.raises(UserError, match=r"^--controllers: .*safety filter block 'fsmcc'"):
        study_items(["fsmc", "{name: fsmc, safety_filter: fsmcc}"])


def test_the_option_is_an_override() -> None:
    from formation_drake.registry import safety_filter_overrides

    assert safety_filter_overrides(None) == ()
    assert safety_filter_overrides("none") == (("safety_filter.name", "none"),)
    assert safety_filter_overrides("{name: cbf, params: {lookahead: 0.2, robust: false}}") == (
        ("safety_filter.name", "cbf"),
        ("safety_filter.params.lookahead", "0.2"),
        ("safety_filter.params.robust", "false"),
    )
    with pytest.raises(UserError, match="^--safety-filter: safety filter block 'fsmc': is a"):
        safety_filter_overrides("fsmc")


@pytest.mark.parametrize("verb", ["run", "compare", "sweep", "tune", "diagram"])
def test_every_verb_takes_the_option(verb: str) -> None:
    import importlib

    parser = importlib.import_module(f"formation_drake.cli.{verb}").build_parser()
    assert any("--safety-filter" in a.option_strings for a in parser._actions)


# ---------------------------------------------------------------------- diagram, verdict


def test_the_diagram_draws_the_filter_between_controller_and_plant(standin_kernel) -> None:
    from formation_drake.builder import build_diagram
    from formation_drake.report.signal_flow import signal_flow

    s = short()
    plain = signal_flow(build_diagram(s, with_loggers=False).diagram)
    apply_block_spec(s, "safety_filter", BlockSpec("cbf"))
    flow = signal_flow(build_diagram(s, with_loggers=False).diagram)
    assert plain.stage["wheeled_robot_plant"] == 4 and plain.plant_stage == 4
    assert flow.stage["linear_speed_loop"] == 3
    assert flow.role["cbf_safety_filter"] == "safety_filter"
    assert flow.stage["cbf_safety_filter"] == flow.stage["wheel_torque_mix"] == 4
    assert flow.stage["wheeled_robot_plant"] == flow.plant_stage == 5
    assert flow.titles[4] == "torque mix and safety filter"
    # The state into the filter is feedback, drawn as the other red edges.
    assert any(g.dst == "cbf_safety_filter" for g in flow.feedback)


def test_a_collision_with_the_filter_on_is_its_failure() -> None:
    from formation_drake.evaluation.verdict import safety_filter_verdict

    safety = {
        "violation": 1,
        "obstacle_violation_depth": 0.12,
        "min_robot_distance": 0.8,
        "safety_distance": 0.3,
    }
    sf = {"infeasible_samples": 4}
    assert safety_filter_verdict({"safety": safety, "safety_filter": sf}, "cbf") == [
        "safety filter 'cbf' failed: a robot overlapped an obstacle by 0.12 m with the filter "
        "on; its QP was infeasible in 4 control samples"
    ]
    assert safety_filter_verdict({"safety": safety}) == []  # no filter: a warning only
    assert safety_filter_verdict({"safety": {"violation": 0}, "safety_filter": sf}) == []


def test_the_replay_marks_robots_while_the_filter_acts() -> None:
    from formation_drake.systems.formation_visualizer import FormationVisualizer, start_meshcat

    mc = start_meshcat()
    viz = FormationVisualizer(mc, 3, 0.04)
    viz._times = [0.0, 0.04, 0.08]
    t = np.arange(0.0, 0.081, 0.01)
    acted = np.zeros((len(t), 3), bool)
    acted[5, 1] = True  # f2 at t = 0.05, inside the frame (0.04, 0.08]
    viz.mark_filter_activity(t, acted)
    assert mc.HasPath("formation/robot_1/safety_filter")
    assert not mc.HasPath("formation/robot_0/safety_filter")
    assert "safety filter acting" in viz.legend_html()


# ------------------------------------------------------- the shipped obstacle scenarios


@pytest.mark.slow
@pytest.mark.parametrize("name", ["wedge5_obstacles", "crossing4"])
def test_the_shipped_scenarios_collide_without_the_filter_and_not_with_it(name: str) -> None:
    from formation_drake.builder import build_diagram
    from formation_drake.cli.preflight import check_scenario
    from formation_drake.simulate import simulate

    s = load_scenario(name)
    check_scenario(s)  # a safe start: what goes wrong happens while tracking
    plain = simulate(build_diagram(s)).metrics
    apply_block_spec(s, "safety_filter", BlockSpec("cbf"))
    run = simulate(build_diagram(s))
    filtered = run.metrics
    before, after = plain["safety"], filtered["safety"]
    assert before["violation"] == 1
    if name == "wedge5_obstacles":  # fsmc drives three robots into the obstacles
        assert before["obstacle_violating_robots"] == 3
        assert before["obstacle_violation_depth"] > 0.3
    else:  # the crossing robots touch
        assert before["min_robot_distance"] < 0.05
    assert after["violation"] == 0
    assert after["min_obstacle_clearance"] != after["min_obstacle_clearance"] or (
        after["min_obstacle_clearance"] >= 0.05  # cbf's obstacle_margin
    )
    assert after["min_robot_distance"] >= s.allocation.safety_distance
    assert filtered["safety_filter"]["infeasible_samples"] == 0
    assert 0 < filtered["safety_filter"]["intervened_share"] < 1
    assert filtered["safety_filter"]["min_barrier"] >= 0.0
    # The formation still forms: every robot ends within 5 cm of its slot.
    end = run.logs["state"][-1, :, :2] - run.logs["reference"][-1, :, :2]
    assert np.abs(end).max() < 0.05


def test_sweep_and_tune_carry_the_filter() -> None:
    import argparse

    from formation_drake.cli import sweep
    from formation_drake.tuning import optuna_study as tuner

    args = argparse.Namespace(duration=None, controller=None, plant=None, safety_filter=None)
    sweep._check_key("safety_filter.name", args)  # a field a grid may vary
    sweep._check_key("safety_filter.params.barrier_rate", args)
    assert sweep.shippable_values("safety_filter.name", ["none", "cbf"]) == ["none", "cbf"]
    with pytest.raises(UserError, match="conflicts with --safety-filter"):
        sweep._check_key(
            "safety_filter.name", argparse.Namespace(**{**vars(args), "safety_filter": "cbf"})
        )
    setup = tuner.TuneSetup(
        "triangle_line", "fsmc", "fsmc", {}, [], [], [], [0], [1], None,
        (("safety_filter.name", "cbf"), ("safety_filter.params.lookahead", "0.2")),
    )  # fmt: skip
    assert tuner.run_command(setup, 3) == (
        "python -m formation_drake.run triangle_line --controller best.yaml --seed 3 "
        "--safety-filter cbf --set safety_filter.params.lookahead=0.2"
    )
