"""Blocks own typed configs; studies take block specs; built-ins register lazily."""

from __future__ import annotations

import dataclasses
import enum
import re
import subprocess
import sys
import typing
from pathlib import Path

import numpy as np
import pytest

from formation_drake import registry
from formation_drake.batch import RunSpec, prepare_scenario
from formation_drake.blocks import BlockSpec, SearchRange
from formation_drake.builder import build_diagram
from formation_drake.cli.compare import main as compare_main
from formation_drake.cli.compare import study_items
from formation_drake.errors import DivergenceError, UserError
from formation_drake.registry import config_type, parse_block_spec
from formation_drake.scenario import (
    apply_block_spec,
    apply_override,
    load_scenario,
    load_scenario_text,
    shipped_scenarios,
    validate_scenario,
)
from formation_drake.simulate import NonFiniteOutputError, simulate

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def _docs_yaml_snippets() -> list[tuple[str, str]]:
    out = []
    for path in sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]:
        text = path.read_text()
        for i, m in enumerate(re.finditer(r"```yaml\n(.*?)```", text, re.S)):
            out.append((f"{path.name}#{i}", m.group(1)))
    return out


@pytest.mark.parametrize("name", shipped_scenarios())
def test_every_shipped_scenario_loads(name: str) -> None:
    s = load_scenario(name)
    validate_scenario(s)
    built = build_diagram(s, with_loggers=False)
    assert built.controller_config.loop_gains == [10.0, 10.0, 10.0]


@pytest.mark.parametrize("where, text", _docs_yaml_snippets())
def test_every_docs_yaml_snippet_loads(where: str, text: str, monkeypatch, tmp_path) -> None:
    """Each YAML snippet of docs/ is a scenario fragment that loads and builds as written."""
    monkeypatch.chdir(tmp_path)
    doc = (ROOT / "docs" / "extending.md").read_text()
    start = doc.index('```python\n"""My speed loops') + len("```python\n")
    Path("my_ctrl.py").write_text(doc[start : doc.index("```", start)])  # the tutorial's file
    s = load_scenario_text(text, where)
    built = build_diagram(s, with_loggers=False)
    assert built.controller_name == Path(s.controller.name).stem


def test_fsmc_params_are_typed_and_nested() -> None:
    s = load_scenario_text(
        "controller: {name: fsmc, params: {loop_gains: [5, 6, 7], "
        "fuzzy: {linear: {q_max: 4}}, position: {law: kanayama}}}"
    )
    built = build_diagram(s, with_loggers=False)
    cfg = built.controller_config
    assert type(cfg).__name__ == "FsmcConfig"
    assert cfg.loop_gains == [5.0, 6.0, 7.0] and all(isinstance(g, float) for g in cfg.loop_gains)
    assert cfg.fuzzy.linear.q_max == 4.0 and cfg.fuzzy.linear.q_min == 0.6  # rest default
    assert cfg.fuzzy.angular.q_max == 20.0 and cfg.position.law == "kanayama"
    assert built.gain_scheduler_config.linear.q_max == 4.0  # reaches the scheduler
    assert built.tunables["C2"][0] == 6.0 and built.tunables["q_max_v"][0] == 4.0


def test_set_reaches_lists_and_nested_fields() -> None:
    s = load_scenario("triangle_curve")
    apply_override(s, "controller.params.loop_gains", "[5,5,5]")
    apply_override(s, "controller.params.fuzzy.linear.q_max", "4")
    validate_scenario(s)
    assert s.controller.params == {"loop_gains": [5, 5, 5], "fuzzy": {"linear": {"q_max": 4}}}
    cfg = build_diagram(s, with_loggers=False).controller_config
    assert cfg.loop_gains == [5.0, 5.0, 5.0] and cfg.fuzzy.linear.q_max == 4.0


@pytest.mark.parametrize(
    "params, message",
    [
        (
            {"loop_gains": [5, "x", 5]},
            "controller.params.loop_gains[1]: expected a number, got 'x'",
        ),
        ({"loop_gains": [5, 5]}, "controller.params.loop_gains: expected 3 values, got 2"),
        ({"fuzzy": {"linear": {"q_min": 5, "q_max": 4}}}, "controller.params.fuzzy.linear"),
        (
            {"constant_gain": [1, 1]},
            "controller.params.constant_gain: block 'fsmc' has no such parameter",
        ),
    ],
)
def test_apply_block_spec_names_the_field(params: dict, message: str) -> None:
    s = load_scenario("triangle_curve")
    with pytest.raises(UserError) as err:
        apply_block_spec(s, "controller", BlockSpec("fsmc", params))
    assert str(err.value).startswith(message), str(err.value)


def test_apply_block_spec_keeps_params_of_the_same_block_only() -> None:
    s = load_scenario_text("controller: {name: fsmc, params: {loop_gains: [5, 5, 5]}}")
    apply_block_spec(s, "controller", BlockSpec("fsmc", {"command_filter_hz": 10}))
    assert s.controller.params == {"loop_gains": [5, 5, 5], "command_filter_hz": 10}
    apply_block_spec(s, "controller", BlockSpec(str(EXAMPLES / "kanayama.py")))
    assert s.controller.params == {}  # another block starts from its own defaults


def test_config_types_and_search_ranges() -> None:
    fsmc = config_type("controller", "fsmc")
    assert fsmc.__name__ == "FsmcConfig"
    ranges = {f.name: f.metadata.get("search") for f in dataclasses.fields(fsmc)}
    assert isinstance(ranges["loop_gains"], SearchRange) and ranges["loop_gains"].log
    assert config_type("controller", "smc_sat").__name__ == "SmcSatConfig"
    pi = config_type("controller", str(EXAMPLES / "pi_speed_loops.py"))  # params={...} form
    assert {f.name: f.type for f in dataclasses.fields(pi)} == {
        "kp_v": float,
        "kp_w": float,
        "ki_v": float,
        "ki_w": float,
    }
    kanayama = config_type("controller", str(EXAMPLES / "kanayama.py"))
    assert all("search" in f.metadata for f in dataclasses.fields(kanayama))


@pytest.mark.slow
def test_registry_imports_no_block_at_import() -> None:
    code = (
        "import sys, formation_drake.registry as r\n"
        "assert r.builtin_names('controller') == "
        "['fsmc', 'smc', 'smc_sat', 'fagntsmc', 'policy']\n"
        "assert not [m for m in sys.modules if m.startswith(('formation_drake.controllers',"
        " 'formation_drake.plants', 'formation_drake.gain_schedulers'))]\n"
        "assert r.resolve('controller', 'smc').builtin\n"
        "assert 'formation_drake.controllers.smc' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_register_a_lazy_module_factory() -> None:
    registry.register("lazy_pi", "formation_drake_lazy_pi:pi_speed_loops", kind="speed_loops")
    sys.path.insert(0, str(EXAMPLES))
    try:
        import importlib

        mod = importlib.import_module("pi_speed_loops")
        sys.modules["formation_drake_lazy_pi"] = mod
        entry = registry.resolve("controller", "lazy_pi")
        assert entry.name == "lazy_pi" and entry.factory is mod.pi_speed_loops
    finally:
        sys.path.remove(str(EXAMPLES))
        sys.modules.pop("formation_drake_lazy_pi", None)
        registry._registry["controller"].pop("lazy_pi", None)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("fsmc", BlockSpec("fsmc")),
        ("{name: fsmc, params: {loop_gains: [5, 5, 5]}, label: c5}",
         BlockSpec("fsmc", {"loop_gains": [5, 5, 5]}, "c5")),
        (" ./my.py ", BlockSpec("./my.py")),
    ],
)  # fmt: skip
def test_parse_block_spec(text: str, expected: BlockSpec) -> None:
    assert parse_block_spec(text, "--controllers") == expected


def test_study_items_label_and_reference() -> None:
    items = study_items(
        [str(EXAMPLES / "kanayama.py"), "fsmc", "{name: fsmc, params: {loop_gains: [5, 5, 5]}}"]
    )
    assert [i.label for i in items] == ["kanayama", "fsmc", "fsmc_2"]
    assert items[0].spec.name == str(EXAMPLES / "kanayama.py")


@pytest.mark.parametrize(
    "items, message",
    [
        (
            ["fsmc", "{name: fsmc, params: {loop_gainz: [5, 5, 5]}}"],
            "error: --controllers: {name: fsmc, params: {loop_gainz: [5, 5, 5]}}: "
            "controller.params.loop_gainz: block 'fsmc' has no such parameter (did you mean "
            "'loop_gains'?) (known: command_filter_hz, fuzzy, loop_gains, position)",
        ),
        (
            ["fsmc", "{name: fsmc, params: {loop_gains: [5, x, 5]}}"],
            "error: --controllers: {name: fsmc, params: {loop_gains: [5, x, 5]}}: "
            "controller.params.loop_gains[1]: expected a number, got 'x'",
        ),
        (
            ["fsmc", "{name: smc, params: {fuzzy: {}}}"],
            "error: --controllers: {name: smc, params: {fuzzy: {}}}: controller.params.fuzzy: "
            "block 'smc' has no such parameter (known: command_filter_hz, constant_gain",
        ),
        (
            ["fsmc", "{name: fsmc, params: {loop_gains: [5, 5, 5]}"],
            "error: --controllers: '{name: fsmc, params: {loop_gains: [5, 5, 5]}' is not a "
            "YAML flow mapping {name: BLOCK, params: {...}, label: TEXT}",
        ),
        (
            ["fsmc", "{name: smc, parms: {}}"],
            "error: --controllers: '{name: smc, parms: {}}': unknown key 'parms' (did you "
            "mean 'params'?); known keys: name, params, label",
        ),
        (
            ["{name: fsmc, label: a}", "{name: smc, label: a}"],
            "error: --controllers: two items have the label 'a'",
        ),
        (["fsmc", "fsmc"], "error: --controllers: 'fsmc' given twice"),
    ],
)
def test_bad_block_specs_one_line_exit_2(items, message, capsys, tmp_path) -> None:
    rc = compare_main(
        ["triangle_curve", "--controllers", *items, "--out", str(tmp_path / "o"), "--workers", "0"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith(message), err


def test_old_key_in_set_names_its_new_place(capsys, tmp_path) -> None:
    rc = compare_main(
        [
            "triangle_curve",
            "--controllers",
            "fsmc",
            "smc",
            "--set",
            "controller.loop_gains=[5,5,5]",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == [
        "error: --set: controller.loop_gains: moved to controller.params.loop_gains (a "
        "setting of the block controller.name; docs/extending.md)"
    ]


@pytest.mark.slow
def test_same_block_twice_is_two_experiments_on_the_same_seed() -> None:
    a = RunSpec("triangle_curve", (), 1, BlockSpec("fsmc", {"loop_gains": [5, 5, 5]}, "c5"), 0.5)
    b = RunSpec("triangle_curve", (), 1, BlockSpec("fsmc", {}, None), 0.5)
    assert b.controller == "fsmc" and a.run_id != b.run_id and a.label == "c5"
    sa, sb = prepare_scenario(a), prepare_scenario(b)
    assert sa.controller.params["loop_gains"] == [5, 5, 5]
    assert sb.controller.params == {"loop_gains": [10.0, 10.0, 10.0]}  # the scenario's
    ra, rb = simulate(build_diagram(sa)), simulate(build_diagram(sb))
    np.testing.assert_array_equal(ra.logs["state"][0], rb.logs["state"][0])  # same start
    assert not np.array_equal(ra.logs["state"][-1], rb.logs["state"][-1])  # other gains


NAN_BLOCK = """
import numpy as np
from pydrake.systems.framework import LeafSystem
from formation_drake.blocks import Block, block


class Nan(LeafSystem):
    def __init__(self, n):
        super().__init__()
        self.DeclareVectorInputPort("reference", 5 * n)
        self.DeclareVectorInputPort("robot_state", 5 * n)
        self.DeclareVectorOutputPort("wheel_torque", 2 * n, self._out)

    def _out(self, context, out):
        t = context.get_time()
        out.SetFromVector(np.full(out.size(), np.nan if t > 0.25 else 0.0))


@block("controller", name="nan_ctrl")
def nan_ctrl(ctx):
    return Block(system=Nan(ctx.num_robots))
"""


def test_non_finite_block_output_names_block_and_port(tmp_path: Path, capsys) -> None:
    path = tmp_path / "nan_ctrl.py"
    path.write_text(NAN_BLOCK)
    s = load_scenario("triangle_line")
    apply_block_spec(s, "controller", BlockSpec(str(path)))
    s.simulation.duration = 2.0
    with pytest.raises(NonFiniteOutputError) as err:
        simulate(build_diagram(s))
    assert isinstance(err.value, DivergenceError)
    assert re.fullmatch(
        r"block 'nan_ctrl': output 'wheel_torque' is not finite at t = 0\.2\d+ s", str(err.value)
    )
    from formation_drake.cli.run import main as run_main

    rc = run_main(
        ["triangle_line", "--controller", str(path), "--duration", "2", "--no-meshcat",
         "--no-wait", "--out", str(tmp_path / "o")]
    )  # fmt: skip
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 3
    assert err_lines[-1].startswith("error: block 'nan_ctrl': output 'wheel_torque' is not")


def test_whole_controller_gets_its_own_cluster_and_diagram_names_its_file(tmp_path) -> None:
    from formation_drake.cli.diagram import main as diagram_main
    from formation_drake.report.signal_flow import signal_flow

    s = load_scenario("triangle_curve")
    apply_block_spec(s, "controller", BlockSpec(str(EXAMPLES / "kanayama.py")))
    flow = signal_flow(build_diagram(s, with_loggers=False).diagram, 3)
    assert flow.role["kanayama"] == "controller" and "speed_loop" not in flow.role.values()
    assert flow.titles[flow.stage["kanayama"]] == "whole controller"
    paper = signal_flow(build_diagram(load_scenario("triangle_curve"), with_loggers=False).diagram)
    assert (
        paper.role["linear_speed_loop"] == "speed_loop" and "controller" not in paper.role.values()
    )
    rc = diagram_main(
        ["triangle_curve", "--controller", "{name: fsmc, label: c10}", "--out", str(tmp_path)]
    )
    assert rc == 0 and (tmp_path / "triangle_curve-c10.dot").is_file()


def test_sweep_grid_splits_yaml_lists_and_sets_typed_params() -> None:
    from formation_drake.cli.sweep import parse_grid

    grid = parse_grid(["controller.params.loop_gains=[5,5,5],[10, 10, 10]"])
    assert grid == [("controller.params.loop_gains", ["[5,5,5]", "[10, 10, 10]"])]
    spec = RunSpec("triangle_curve", (("controller.params.loop_gains", "[5,5,5]"),), 0, "smc")
    cfg = build_diagram(prepare_scenario(spec), with_loggers=False).controller_config
    assert type(cfg).__name__ == "SmcConfig" and cfg.loop_gains == [5.0, 5.0, 5.0]


def test_run_controller_spec_then_set_and_folder_names_label_and_plant() -> None:
    from formation_drake.cli.run import build_parser, run_out_dir
    from formation_drake.cli.run import scenario_from_args as run_prepare

    args = build_parser().parse_args(
        ["triangle_curve", "--controller", "{name: smc, params: {constant_gain: [1, 2]}, "
         "label: smc_low}", "--set", "controller.params.loop_gains=[5,5,5]"]
    )  # fmt: skip
    s = run_prepare(args)
    assert s.controller.name == "smc"
    assert s.controller.params == {"constant_gain": [1, 2], "loop_gains": [5, 5, 5]}
    out = run_out_dir(s, "smc_low")
    assert out.name.startswith("triangle_curve-smc_low-wheeled-")


class _Mode(enum.Enum):
    FAST = "fast"
    SLOW = "slow"


@dataclasses.dataclass
class _Inner:
    # A nested gain.
    gain: float = 1.0


@dataclasses.dataclass
class _Config:
    # A Literal choice, an Enum, a nested config and a list of them.
    law: typing.Literal["pi", "pid"] = "pi"
    mode: _Mode = _Mode.FAST
    inner: _Inner = dataclasses.field(default_factory=_Inner)
    stages: list[_Inner] = dataclasses.field(default_factory=list)
    count: int = 2


def test_build_config_strings_enums_nested_and_errors() -> None:
    from formation_drake.configs import build_config, to_raw

    cfg = build_config(
        _Config,
        {"law": "pid", "mode": "slow", "inner": {"gain": 3}, "stages": [{"gain": 2}, {}]},
        "controller.params",
        owner="demo",
    )
    assert cfg.law == "pid" and cfg.mode is _Mode.SLOW and cfg.inner.gain == 3.0
    assert [s.gain for s in cfg.stages] == [2.0, 1.0] and cfg.count == 2
    assert to_raw(cfg)["mode"] == "slow"
    for raw, message in (
        ({"law": "p"}, "controller.params.law: unknown 'p' (known: pi, pid)"),
        ({"mode": "medium"}, "controller.params.mode: unknown 'medium' (known: fast, slow)"),
        ({"stages": [{"gian": 1}]}, "controller.params.stages[0].gian: block 'demo' has no such"),
        ({"count": 2.5}, "controller.params.count: expected an integer, got 2.5"),
    ):
        with pytest.raises(UserError) as err:
            build_config(_Config, raw, "controller.params", owner="demo")
        assert str(err.value).startswith(message), str(err.value)
