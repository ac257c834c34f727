"""Numbers as people write them (1e12, 2e2, -3E-4, 1E5) are numbers at every YAML entry.

PyYAML reads YAML 1.1, where ``1e12`` is a string; formation_drake.formats.yaml_numbers reads the
YAML 1.2 float forms as floats. Each entry is checked with exact values: a scenario file
(with and without block params: two ways into pydrake's yaml_load_typed), ``--set`` of
`run` and of the studies, a tune space file, and a block spec flow mapping or file. Text
fields keep their text (``name: 1e3``), a quoted number stays a string.
"""

from __future__ import annotations

import pytest
import yaml

from formation_drake.batch.overrides import comparison_overrides, parse_sets
from formation_drake.batch.run_spec import RunSpec, prepare_scenario
from formation_drake.blocks import BlockSpec
from formation_drake.cli import run
from formation_drake.errors import UserError
from formation_drake.formats.yaml_numbers import load_yaml
from formation_drake.registry import config_type, parse_block_spec, spec_text
from formation_drake.scenario import block_settings, load_scenario
from formation_drake.tuning.search_space import read_space_file, search_space


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1e12", 1e12),
        ("2e2", 200.0),
        ("-3E-4", -0.0003),
        ("1E5", 100000.0),
        ("+1.5e3", 1500.0),
        (".5e3", 500.0),
        ("1.e5", 100000.0),
        ("1.0e+12", 1e12),  # YAML 1.1 forms read as before
        ("2.5", 2.5),
        ("1_000", 1000),
        ("[1e3, 2]", [1000.0, 2]),
        ("{kp: 1e3}", {"kp": 1000.0}),
    ],
)
def test_numbers_with_an_exponent_are_floats(text, value):
    loaded = load_yaml(text)
    assert loaded == value
    assert type(loaded) is type(value)  # 1_000 stays an int, 1e3 is a float


@pytest.mark.parametrize("text", ["e5", "1e", "1e5x", "1e-", "fsmc", "'1e12'", '"2e2"', "1.2.3"])
def test_what_is_not_a_number_stays_text(text):
    assert isinstance(load_yaml(text), str)
    assert load_yaml(text) == yaml.safe_load(text)


def test_the_loader_leaves_pyyaml_itself_alone():
    load_yaml("a: 1e3")
    assert yaml.safe_load("a: 1e3") == {"a": "1e3"}


def test_text_paths_keep_what_yaml_1_1_reads():
    raw = load_yaml("{name: 1e3, label: 2E2, params: {name: 1e3, kp: 1.0e+3}}", ("name", "label"))
    assert raw == {"name": "1e3", "label": "2E2", "params": {"name": 1000.0, "kp": 1000.0}}
    assert load_yaml("1e3", ("",)) == "1e3" and load_yaml("1.5", ("",)) == 1.5


# ---------------------------------------------------------------------- scenario files


def test_scenario_file_numbers_with_and_without_block_params(tmp_path):
    with_params = tmp_path / "a.yaml"
    with_params.write_text(
        "name: 1e3\n"
        "description: 2e2\n"
        "simulation: {duration: 1.5e1}\n"
        "environment: {torque_limit: 2E1, sensor_noise: [1e-3, 1e-3, 2e-3, 5E-3, 1e-2]}\n"
        "controller: {name: fsmc, params: {command_filter_hz: 1e1, loop_gains: [5e0, 6, 7e0]}}\n"
    )
    s = load_scenario(str(with_params))
    assert s.name == "1e3" and s.description == "2e2"  # text fields keep their text
    assert s.simulation.duration == 15.0
    assert s.environment.torque_limit == 20.0
    assert s.environment.sensor_noise == [0.001, 0.001, 0.002, 0.005, 0.01]
    config = block_settings(s, "controller")
    assert config.command_filter_hz == 10.0 and config.loop_gains == [5.0, 6.0, 7.0]
    # No block params: the scenario text goes to yaml_load_typed as it is.
    plain = tmp_path / "b.yaml"
    plain.write_text(
        "name: 1e3\nenvironment: {torque_limit: 2E1}\nsimulation: {duration: 1.5e1}\n"
    )
    s = load_scenario(str(plain))
    assert (s.name, s.environment.torque_limit, s.simulation.duration) == ("1e3", 20.0, 15.0)


def test_a_quoted_number_is_still_refused_where_a_number_belongs(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("environment: {torque_limit: '2e1'}\n")
    with pytest.raises(UserError, match=r"environment.torque_limit: expected a number, got '2e1'"):
        load_scenario(str(path))


# ------------------------------------------------------------------------------- --set


def test_run_set_values_with_exponents():
    args = run.build_parser().parse_args(
        [
            "triangle_line",
            "--set",
            "controller.params.command_filter_hz=1e1",
            "--set",
            "environment.torque_limit=2e2",
            "--set",
            "randomization.start_jitter=[1e-2, 1E-2, 2e-3]",
            "--set",
            "name=1e3",
        ]
    )
    s = run.scenario_from_args(args)
    assert block_settings(s, "controller").command_filter_hz == 10.0
    assert s.environment.torque_limit == 200.0
    assert s.randomization.start_jitter == [0.01, 0.01, 0.002]
    assert s.name == "1e3"


def test_study_set_values_with_exponents():
    sets = parse_sets(["controller.params.command_filter_hz=1E1", "simulation.duration=-3E-4"])
    overrides = comparison_overrides("triangle_line", sets)
    with pytest.raises(UserError, match=r"simulation.duration: must be positive, got -0.0003"):
        prepare_scenario(RunSpec("triangle_line", overrides, 0, "fsmc", None))
    sets = parse_sets(["controller.params.command_filter_hz=1E1", "simulation.duration=2.5e0"])
    s = prepare_scenario(RunSpec("triangle_line", comparison_overrides("triangle_line", sets)))
    assert block_settings(s, "controller").command_filter_hz == 10.0
    assert s.simulation.duration == 2.5


# ------------------------------------------------------------------ space files, specs


def test_tune_space_file_with_exponents(tmp_path):
    path = tmp_path / "space.yaml"
    path.write_text(
        "loop_gains[0]: {low: 1e-1, high: 2e2, log: true}\n"
        "position.lateral_gain: [5E-1, 1e1]\n"
        "loop_gains[1]: false\nloop_gains[2]: false\n"
    )
    params = {
        p.path: p for p in search_space(config_type("controller", "fsmc"), read_space_file(path))
    }
    r = params["loop_gains[0]"].range
    assert (r.low, r.high, r.log) == (0.1, 200.0, True)
    r = params["position.lateral_gain"].range
    assert (r.low, r.high) == (0.5, 10.0)


def test_block_spec_flow_mapping_and_file_with_exponents(tmp_path):
    spec = parse_block_spec(
        "{name: fsmc, params: {command_filter_hz: 1e1, loop_gains: [5e0, 2E1, -3E-4]}, "
        "label: 1e3}",
        "--controllers",
    )
    assert spec.name == "fsmc" and spec.label == "1e3"
    assert spec.params == {"command_filter_hz": 10.0, "loop_gains": [5.0, 20.0, -0.0003]}
    path = tmp_path / "best.yaml"
    path.write_text("name: fsmc\nparams:\n  command_filter_hz: 1e1\nlabel: 2e2\n")
    spec = parse_block_spec(str(path), "--controller")
    assert (spec.name, spec.params, spec.label) == ("fsmc", {"command_filter_hz": 10.0}, "2e2")


def test_a_block_spec_written_back_reads_back_equal():
    # compare hands tune its items as text (registry.spec_text): a string that reads as
    # a number is quoted, a number is written so that it reads back as the same float.
    spec = BlockSpec("fsmc", {"mode": "1e3", "kp": 1e12, "eps": [1e-5, 2.0], "on": "true"}, "1e3")
    text = spec_text(spec)
    assert "mode: '1e3'" in text and "label: '1e3'" in text
    assert parse_block_spec(text, "--controllers") == spec
