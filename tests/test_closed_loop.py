"""Short closed-loop runs of the whole diagram (README "Architecture"; docs/equations.md)."""

import json

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import EventStatus

from formation_drake.blocks import BlockSpec
from formation_drake.builder import build_diagram
from formation_drake.errors import DivergenceError, UserError
from formation_drake.evaluation.metrics import tracking_errors
from formation_drake.report.diagram_render import diagram_dot
from formation_drake.scenario import apply_block_spec
from formation_drake.simulate import simulate

COMPONENTS = (
    "target_allocator",
    "virtual_leader",
    "position_loop",
    "linear_speed_loop",
    "angular_speed_loop",
    "fuzzy_gain_scheduler",
    "disturbance_source",
    "wheeled_robot_plant",
)


@pytest.mark.parametrize("controller", ["fsmc", "smc", "smc_sat", "fagntsmc"])
@pytest.mark.slow
def test_every_controller_converges_on_the_curve(controller, short_scenario):
    # From 0.36 m off the slots, 3 s later every error is small and still shrinking.
    r = simulate(
        build_diagram(short_scenario("triangle_curve", on_slots=True), controller), duration=3.0
    )
    e = np.abs(tracking_errors(r.logs["state"], r.logs["reference"]))
    first, last = e[:10].max(axis=(0, 1)), e[-50:].max(axis=(0, 1))
    assert first[0] > 0.1  # it really started off its slot
    assert last[0] < 2e-3 and last[1] < 2e-3 and last[2] < 1e-2, last
    assert last[3] < 1e-2 and last[4] < 5e-2, last


def test_fuzzy_gain_chatters_less_than_constant_gain(short_scenario):
    s = short_scenario("triangle_line", on_slots=True)
    fsmc = simulate(build_diagram(s, "fsmc"), duration=3.0).metrics["mean"]["tv_torque"]
    smc = simulate(build_diagram(s, "smc"), duration=3.0).metrics["mean"]["tv_torque"]
    assert fsmc < 0.7 * smc


@pytest.mark.slow
def test_same_seed_same_numbers_with_noise_and_random_phases(short_scenario):
    s = short_scenario("triangle_line", on_slots=True)
    s.environment.sensor_noise = [0.002, 0.002, 0.002, 0.005, 0.005]
    s.randomization.enabled = True
    s.randomization.start_jitter = [0.1, 0.1, 0.05]
    s.simulation.seed = 7
    a = simulate(build_diagram(s), duration=1.0)
    b = simulate(build_diagram(s), duration=1.0)
    assert json.dumps(a.metrics, sort_keys=True) == json.dumps(b.metrics, sort_keys=True)
    np.testing.assert_array_equal(a.logs["torque"], b.logs["torque"])
    s.simulation.seed = 8
    c = simulate(build_diagram(s), duration=1.0)
    assert not np.array_equal(a.logs["state"][0], c.logs["state"][0])


@pytest.mark.parametrize("max_step", [1e-3, 4e-4])
def test_fixed_step_integration_hits_the_control_ticks(max_step, short_scenario):
    """Every integrator step ends on or before the next 1 kHz tick, never across one, and
    the wheel torque that the plant integrates is held constant between two ticks."""
    s = short_scenario("triangle_line", on_slots=True)
    s.simulation.max_step = max_step
    built = build_diagram(s)
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    built.plant.GetMyMutableContextFromRoot(context).SetContinuousState(built.initial_state)
    ApplySimulatorConfig(
        SimulatorConfig(
            integration_scheme=s.simulation.integrator,
            max_step_size=max_step,
            use_error_control=False,
            publish_every_time_step=False,
        ),
        simulator,
    )
    plant_torque = built.plant.GetInputPort("wheel_torque")
    times, torques = [], []

    def monitor(root):
        plant_context = built.plant.GetMyContextFromRoot(root)
        times.append(root.get_time())
        torques.append(plant_torque.Eval(plant_context).copy())
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.AdvanceTo(0.2)
    t, u = np.array(times), np.array(torques)
    period = 1.0 / s.controller.rate_hz
    ticks = np.round(t / period)
    on_tick = np.abs(t - ticks * period) < 1e-12
    # Steps land on every tick, and with a step that does not divide the period the
    # integrator shortens the step before a tick instead of stepping over it.
    assert set(ticks[on_tick].astype(int)) >= set(range(1, 200))
    np.testing.assert_allclose(np.diff(t).max(), max_step, rtol=1e-9)
    if max_step < period:
        assert (~on_tick).sum() > 100
    # The torque seen by the plant inside a control period (t_k, t_k+1] is one value: the
    # one computed at the tick t_k (the monitor runs before the next tick's update).
    interval = np.ceil(t / period - 1e-9).astype(int)
    for k in np.unique(interval[interval > 0]):
        held = u[interval == k]
        np.testing.assert_array_equal(held, np.broadcast_to(held[0], held.shape))
    # ...and it does change from one period to the next (a sliding-mode controller).
    firsts = np.array([u[interval == k][0] for k in range(1, 200)])
    assert (np.abs(np.diff(firsts, axis=0)).max(axis=1) > 0).mean() > 0.9


def test_diagram_names_every_component_of_fig4_and_fig6(short_scenario):
    # Drake's own view names every system; the paper view keeps each one's name as its
    # tooltip (tests/test_diagram_view.py checks the paper layout itself).
    dot = diagram_dot(
        build_diagram(short_scenario("triangle_curve", on_slots=True), "fsmc").diagram,
        style="drake",
    )
    paper = diagram_dot(
        build_diagram(short_scenario("triangle_curve", on_slots=True), "fsmc").diagram
    )
    for name in COMPONENTS:
        assert f"name={name}" in dot, name
        assert f'tooltip="{name}"' in paper, name
    smc = diagram_dot(
        build_diagram(short_scenario("triangle_curve", on_slots=True), "smc").diagram,
        style="drake",
    )
    assert "fuzzy_gain_scheduler" not in smc and "constant_linear_switching_gain" in smc
    fag = diagram_dot(
        build_diagram(short_scenario("triangle_curve", on_slots=True), "fagntsmc").diagram,
        style="drake",
    )
    assert "fagntsmc_linear_speed_loop" in fag and "name=linear_speed_loop" not in fag


def test_a_diverging_run_stops_with_time_and_robot(short_scenario):
    s = short_scenario("triangle_line", on_slots=True)
    # C2 T = 5 > 2: the discrete loop blows up.
    apply_block_spec(s, "controller", BlockSpec("smc", {"loop_gains": [10.0, 5000.0, 10.0]}))
    with pytest.raises(DivergenceError) as err:
        simulate(build_diagram(s), duration=3.0)
    assert 0.0 < err.value.time < 3.0
    assert err.value.robot in (0, 1, 2)
    assert str(err.value).startswith(f"simulation diverged at t = {err.value.time:.4f} s, robot")


def test_unknown_controller_is_a_user_error(short_scenario):
    with pytest.raises(UserError, match=r"^--controller: controller block 'pd': unknown name"):
        build_diagram(short_scenario("triangle_curve", on_slots=True), "pd")
