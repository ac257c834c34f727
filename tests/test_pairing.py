"""Pairing of `compare`: seed k gives every controller the same conditions (docs/comparison.md).

What must be identical across controllers at one seed: the start poses (jitter), the
disturbance phases and the disturbance torques over time, the virtual leader's
reference (open loop), and the sensor-noise sequence the controllers see. What must
differ between seeds: all of these, as the scenario's randomization section says.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator

from formation_drake.batch import RunSpec, prepare_scenario
from formation_drake.batch.overrides import ACTUAL_ENVIRONMENT, comparison_overrides
from formation_drake.builder import build_diagram, randomization
from formation_drake.builder.randomization import seeded
from formation_drake.scenario import load_scenario
from formation_drake.simulate import simulate

SCENARIO = "triangle_curve"


CONTROLLERS = ("fsmc", "smc", "smc_sat", "fagntsmc")


def paired_scenario(seed: int, controller: str, actual: bool = False, extra=()):
    """The scenario of one run of `compare SCENARIO` (its own override logic)."""
    overrides = comparison_overrides(SCENARIO, list(extra), actual_environment=actual)
    return prepare_scenario(RunSpec(SCENARIO, overrides, seed, controller))


def test_compare_overrides_are_only_the_actual_environment_and_set():
    assert comparison_overrides(SCENARIO) == ()
    mine = comparison_overrides(SCENARIO, [("randomization.start_jitter", "[0, 0, 0]")])
    assert mine == (("randomization.start_jitter", "[0, 0, 0]"),)
    assert dict(comparison_overrides(SCENARIO, actual_environment=True)) == dict(
        ACTUAL_ENVIRONMENT
    )


def test_scenario_file_keys_win_over_the_actual_environment(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("environment:\n  torque_limit: 5.0\n")
    overrides = dict(comparison_overrides(str(path), actual_environment=True))
    assert "environment.torque_limit" not in overrides
    assert overrides["environment.actuation_delay"] == "true"


def test_a_study_seed_is_run_seed_and_the_nominal_run_is_unchanged():
    # compare/sweep seed k (batch.prepare_scenario) == run --seed k (randomization.seeded)
    base = load_scenario(SCENARIO)
    for seed in (0, 4):
        study = prepare_scenario(RunSpec(SCENARIO, (), seed, "fsmc"))
        assert study == seeded(base, seed)
        assert study.randomization.enabled and study.simulation.seed == seed
    # The plain scenario is the nominal run: its start poses exactly as in the file.
    nominal = build_diagram(base)
    np.testing.assert_array_equal(
        nominal.initial_state.reshape(-1, 5)[:, :3], np.asarray(base.initial.poses)
    )
    assert not base.randomization.enabled
    assert randomization.start_jitter(base).tolist() == [0.0, 0.0, 0.0]
    assert randomization.noise_seed(seeded(base, 5)) == 5
    assert randomization.noise_seed(base) == 0


@pytest.mark.parametrize("seed", [0, 3])
def test_same_seed_same_initial_state_and_phases_for_every_controller(seed):
    built = {c: build_diagram(paired_scenario(seed, c)) for c in CONTROLLERS}
    first = built[CONTROLLERS[0]]
    for c, b in built.items():
        assert b.scenario.controller.name == c
        np.testing.assert_array_equal(b.initial_state, first.initial_state)
        np.testing.assert_array_equal(b.disturbance_phases, first.disturbance_phases)
    # The jitter and the random phases are really on: not the scenario's plain values.
    plain = build_diagram(load_scenario(SCENARIO))
    assert not np.array_equal(first.initial_state, plain.initial_state)
    assert not np.array_equal(first.disturbance_phases, plain.disturbance_phases)


def test_different_seeds_differ_with_jitter_and_random_phase():
    a = build_diagram(paired_scenario(0, "fsmc"))
    b = build_diagram(paired_scenario(1, "fsmc"))
    assert not np.allclose(a.initial_state, b.initial_state)
    assert not np.allclose(a.disturbance_phases, b.disturbance_phases)
    # Start poses move by about the jitter std, not wildly.
    d = np.abs(a.initial_state - b.initial_state).reshape(-1, 5)
    assert d[:, :2].max() < 2.0 and d[:, 3:].max() == 0.0


def test_without_randomization_seeds_are_the_same_run():
    # What the identical-seeds check guards against: nothing left for the seed to change.
    off = (
        ("randomization.start_jitter", "[0, 0, 0]"),
        ("randomization.disturbance_phase", "false"),
    )
    a = build_diagram(prepare_scenario(RunSpec(SCENARIO, off, 0, "fsmc")))
    b = build_diagram(prepare_scenario(RunSpec(SCENARIO, off, 1, "fsmc")))
    np.testing.assert_array_equal(a.initial_state, b.initial_state)
    np.testing.assert_array_equal(a.disturbance_phases, b.disturbance_phases)
    assert randomization.seed_effects(a.scenario) == []


def disturbance_torques(built, times) -> np.ndarray:
    """The disturbance source's output (2N,) at the given times."""
    src = built.diagram.GetSubsystemByName("disturbance_source")
    ctx = src.CreateDefaultContext()
    out = []
    for t in times:
        ctx.SetTime(t)
        out.append(src.get_output_port(0).Eval(ctx).copy())
    return np.array(out)


def test_disturbance_torques_over_time_are_identical_for_a_seed():
    times = np.linspace(0.0, 20.0, 41)
    ref = disturbance_torques(build_diagram(paired_scenario(2, "fsmc")), times)
    assert np.abs(ref).max() > 1.0  # the paper's sqrt(2)-amplitude sinusoids
    for c in CONTROLLERS[1:]:
        np.testing.assert_array_equal(
            disturbance_torques(build_diagram(paired_scenario(2, c)), times), ref
        )
    other = disturbance_torques(build_diagram(paired_scenario(3, "fsmc")), times)
    assert not np.allclose(other, ref)


def test_logged_start_and_reference_identical_across_controllers():
    # The virtual leader is open loop: its reference (initialization paths included) does
    # not depend on the controller, and the first logged state is the shared start.
    logs = {}
    for c in ("fsmc", "fagntsmc"):
        r = simulate(build_diagram(paired_scenario(1, c)), duration=0.3)
        logs[c] = r.logs
    a, b = logs["fsmc"], logs["fagntsmc"]
    np.testing.assert_array_equal(a["t"], b["t"])
    np.testing.assert_array_equal(a["state"][0], b["state"][0])
    np.testing.assert_array_equal(a["reference"], b["reference"])
    # ... while the controllers do act differently.
    assert not np.array_equal(a["torque"], b["torque"])


def seen_noise(scenario, steps: int = 25) -> np.ndarray:
    """(steps, 5N) measured-minus-true state as the controllers see it, per control step.

    The simulator is set up as `simulate.simulate` does (SetRandomContext with the
    scenario's seed, then the start state), and the measured state is read from the
    diagram's `measured_state` adder, so this is the noise that enters every loop.
    """
    built = build_diagram(scenario)
    diagram = built.diagram
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(scenario.simulation.seed))
    built.plant.GetMyMutableContextFromRoot(context).SetContinuousState(built.initial_state)
    simulator.Initialize()
    adder = diagram.GetSubsystemByName("measured_state")
    plant = built.plant
    period = 1.0 / scenario.controller.rate_hz
    out = []
    for k in range(steps):
        simulator.AdvanceTo((k + 0.5) * period)
        measured = adder.get_output_port().Eval(adder.GetMyContextFromRoot(context))
        true = plant.GetOutputPort("state").Eval(plant.GetMyContextFromRoot(context))
        out.append(np.asarray(measured) - np.asarray(true))
    return np.array(out)


@pytest.mark.slow
def test_sensor_noise_sequence_identical_across_controllers_for_a_seed():
    noise = {c: seen_noise(paired_scenario(4, c, actual=True)) for c in CONTROLLERS}
    ref = noise["fsmc"]
    # Noise of the documented size on every channel, fresh at every control step.
    std = np.array(
        [
            float(x)
            for x in dict(ACTUAL_ENVIRONMENT)["environment.sensor_noise"].strip("[]").split(",")
        ]
    )
    per_channel = ref.reshape(len(ref), -1, 5).std(axis=(0, 1))
    assert np.all(per_channel > 0.4 * std) and np.all(per_channel < 2.0 * std)
    assert not np.allclose(ref[0], ref[1])
    for c in CONTROLLERS[1:]:
        np.testing.assert_allclose(noise[c], ref, rtol=0, atol=1e-12)
    other = seen_noise(paired_scenario(5, "fsmc", actual=True))
    assert not np.allclose(other, ref)
