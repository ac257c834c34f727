"""Scenario loading and validation: every user error names its field.

The behaviour on bad input: docs/equations.md, "Failure behaviour".
"""

import pytest

from formation_drake.errors import UserError
from formation_drake.scenario import (
    Scenario,
    apply_override,
    load_scenario,
    load_scenario_text,
    shipped_scenarios,
    validate_scenario,
)


def test_shipped_scenarios_load_and_validate():
    names = shipped_scenarios()
    assert {"triangle_line", "triangle_curve"} <= set(names)
    for name in names:
        s = load_scenario(name)
        assert s.name == name
        validate_scenario(s)
    curve = load_scenario("triangle_curve")
    assert curve.leader.angular_speed == 0.6 and curve.leader.linear_speed == 1.0
    assert curve.controller.params == {"loop_gains": [10.0, 10.0, 10.0]}
    assert load_scenario("triangle_line").leader.angular_speed == 0.0


def test_scenario_by_path(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("simulation: {duration: 3.5}\ncontroller: {name: smc}\n")
    s = load_scenario(str(f))
    assert s.name == "mine" and s.simulation.duration == 3.5 and s.controller.name == "smc"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "controller: {rate_hx: 500}",
            "controller.rate_hx: unknown key (did you mean 'rate_hz'?); known keys: ",
        ),
        ("simulation: {duration: abc}", "simulation.duration: expected a number, got 'abc'"),
        ("robot: {mass: -1}", "robot.mass: must be positive, got -1.0"),
        ("robot: {wheel_radius: 0}", "robot.wheel_radius: must be positive, got 0.0"),
        ("robot: {mass: .nan}", "robot.mass: must be a finite number, got nan"),
        (
            "controller: {name: pid}",
            "controller.name: controller block 'pid': unknown name",
        ),
        (
            "controller: {params: {loop_gains: [10, 10]}}",
            "controller.params.loop_gains: expected 3 values, got 2",
        ),
        (
            "controller: {loop_gains: [10, 10, 10]}",
            "controller.loop_gains: moved to controller.params.loop_gains (a setting of the "
            "block controller.name; docs/extending.md)",
        ),
        (
            "allocation: {obstacles: [[1, 2, 0.3]]}",
            "allocation.obstacles: moved to world.obstacles (allocation, safety metrics, "
            "safety filter and figures all see them; docs/safety.md)",
        ),
        (
            "controller: {params: {loop_gains: [10, x, 10]}}",
            "controller.params.loop_gains[1]: expected a number, got 'x'",
        ),
        (
            "controller: {params: {loop_gainz: [10, 10, 10]}}",
            "controller.params.loop_gainz: block 'fsmc' has no such parameter (did you mean "
            "'loop_gains'?) (known: command_filter_hz, fuzzy, loop_gains, position)",
        ),
        (
            "controller: {params: {fuzzy: {linear: {q_mx: 3}}}}",
            "controller.params.fuzzy.linear.q_mx: block 'fsmc' has no such parameter (did you "
            "mean 'q_max'?)",
        ),
        (
            "controller: {params: {position: {law: pid}}}",
            "controller.params.position.law: unknown 'pid' (known: smc, kanayama)",
        ),
        (
            "world: {obstacles: [[0, 0, -1]]}",
            "world.obstacles[0]: influence radius must be positive",
        ),
        ("initial: {poses: [[0, 0]]}", "initial.poses[0]: expected 3 values, got 2"),
        (
            "simulation: {max_step: 0.01}",
            "simulation.max_step: must be in (0, control period 0.001 s], got 0.01",
        ),
        ("formation: {shape: [1]}", "formation.shape: expected a string, got [1]"),
        (
            "environment: {actuation_delay: 3}",
            "environment.actuation_delay: expected true or false, got 3",
        ),
        ("- 1\n- 2", "<string>: a scenario must be a YAML mapping of fields"),
        ("a: [", "<string>: not valid YAML"),
    ],
)
def test_bad_yaml_names_the_field(text, message):
    with pytest.raises(UserError) as err:
        load_scenario_text(text)
    assert str(err.value).startswith(message)


def test_unknown_scenario_lists_the_shipped_ones():
    with pytest.raises(UserError) as err:
        load_scenario("triangle_curv")
    assert str(err.value).startswith("scenario: unknown scenario 'triangle_curv'; shipped: ")
    assert "triangle_curve" in str(err.value)


def test_overrides_are_typed_and_named():
    s = Scenario()
    apply_override(s, "controller.rate_hz", "500")
    assert s.controller.rate_hz == 500.0 and isinstance(s.controller.rate_hz, float)
    apply_override(s, "environment.sensor_noise", "[0.01, 0, 0, 0, 0]")
    assert s.environment.sensor_noise == [0.01, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(UserError, match=r"^controller\.rate: unknown scenario field$"):
        apply_override(s, "controller.rate", "5")
    with pytest.raises(UserError, match=r"^simulation\.seed: expected an integer, got 1\.5$"):
        apply_override(s, "simulation.seed", "1.5")
    with pytest.raises(UserError, match=r"^controller: is a group of fields"):
        apply_override(s, "controller", "1")
