"""`--plant multibody`: the registered block, its parameters and its 3-D robots."""

from __future__ import annotations

import numpy as np
import pytest

from formation_drake.builder import build_diagram
from formation_drake.scenario import load_scenario
from formation_drake.simulate import simulate

# Drake's MultibodyPlant with wheel contact.
pytestmark = pytest.mark.multibody


def _scenario(duration: float = 0.5, **params: float):
    s = load_scenario("triangle_curve")
    s.plant.name = "multibody"
    s.plant.params = dict(params)
    s.simulation.duration = duration
    return s


def test_the_registered_block_builds_the_multibody_plant_with_the_scenario_params():
    from formation_drake.systems.multibody_wheeled_plant import MultibodyWheeledPlant

    built = build_diagram(_scenario(mu_static=0.3, mu_dynamic=0.2, time_step=0.002))
    assert isinstance(built.plant, MultibodyWheeledPlant)
    assert (built.plant.params.mu_static, built.plant.params.mu_dynamic) == (0.3, 0.2)
    assert built.plant.plant.time_step() == 0.002
    result = simulate(built)
    # The start state reached the multibody robots: the first logged poses are the
    # scenario's start poses, at rest.
    start = result.logs["state"][0]
    np.testing.assert_allclose(start[:, :3], [[-9, 4, 0], [-8.5, -3.5, 0], [-7, -8, 0]], atol=1e-3)


def test_meshcat_draws_the_multibody_robots():
    from formation_drake.systems.formation_visualizer import start_meshcat

    meshcat = start_meshcat()
    built = build_diagram(_scenario(0.1), meshcat=meshcat)
    simulate(built)
    for i in range(3):
        assert meshcat.HasPath(f"/drake/visualizer/robot_{i}/chassis")
        assert meshcat.HasPath(f"/drake/visualizer/robot_{i}/left_wheel")


def test_a_bad_plant_param_is_one_line_naming_it(capsys):
    from formation_drake.cli.run import main

    rc = main(["triangle_curve", "--plant", "multibody", "--set", "plant.params.mu_statik=1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.count("\n") == 0
    assert err.startswith("error: plant.params.mu_statik:")
    assert "did you mean 'mu_static'" in err
    rc = main(["triangle_curve", "--plant", "multibody", "--set", "plant.params.time_step=-1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "plant.params.time_step: must be a positive number" in err


def test_the_block_is_listed_as_a_built_in_plant():
    from formation_drake.registry import registered

    assert registered("plant")[:2] == ["wheeled", "multibody"]
