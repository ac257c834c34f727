"""WheeledRobotPlant and the plant kernel against hand-derived values (Eq. (4), (7)-(9))."""

import math

import numpy as np
import pytest

from formation_drake import RobotParams, WheeledRobotPlant
from formation_drake.errors import UserError
from formation_drake.kernels.plant import plant_derivatives_step
from formation_drake.laws.plant import effective_inertia, effective_mass, plant_coefficients


def plant_derivatives(state, wheel_torque, disturbance, coeffs, com_offset=0.0, compiled=True):
    """The plant kernel (or its plain-Python reference) on fresh arrays."""
    c = np.array([coeffs.a_v, coeffs.f_v, coeffs.g_v, coeffs.a_w, coeffs.f_w, coeffs.g_w,
                  com_offset])  # fmt: skip
    out = np.empty(len(state))
    kernel = plant_derivatives_step if compiled else plant_derivatives_step.py_func
    args = (np.asarray(a, dtype=float) for a in (state, wheel_torque, disturbance))
    kernel(*args, c, out)
    return out


# State x=1, y=2, theta=pi/6, v=0.5, w=0.2; torques u_R=3, u_L=1; disturbances 0.4, -0.2.
STATE = np.array([1.0, 2.0, math.pi / 6, 0.5, 0.2])
TORQUE = np.array([3.0, 1.0])
DIST = np.array([0.4, -0.2])
# By hand, paper parameters: m_e = 20 + 2*0.1/0.1^2 = 40, I_e = 0.162 + 2*0.1*0.135^2/0.01
# = 0.5265. v' = [10*(3+1) - 2*0.5 + (0.4-0.2)/0.1]/40 = 41/40 = 1.025.
# w' = [1.35*(3-1) - 0.03645*0.2 + 1.35*(0.4+0.2)]/0.5265 = 3.50271/0.5265.
EXPECTED = np.array([0.5 * math.cos(math.pi / 6), 0.25, 0.2, 1.025, 3.50271 / 0.5265])


def test_effective_inertias_of_the_paper_robot():
    p = RobotParams()
    assert effective_mass(p) == pytest.approx(40.0)
    assert effective_inertia(p) == pytest.approx(0.5265)


@pytest.mark.parametrize("compiled", [True, False])
def test_derivatives_match_hand_values(compiled):
    d = plant_derivatives(STATE, TORQUE, DIST, plant_coefficients(RobotParams()), 0.0, compiled)
    np.testing.assert_allclose(d, EXPECTED, rtol=1e-12)


@pytest.mark.parametrize("compiled", [True, False])
def test_com_offset_uses_the_signs_of_eq4(compiled):
    p = RobotParams(com_offset=0.1)
    d = plant_derivatives(STATE, TORQUE, DIST, plant_coefficients(p), p.com_offset, compiled)
    # x' = v cos + d w sin, y' = v sin - d w cos (Eq. (4)).
    assert d[0] == pytest.approx(0.5 * math.cos(math.pi / 6) + 0.1 * 0.2 * 0.5)
    assert d[1] == pytest.approx(0.25 - 0.1 * 0.2 * math.cos(math.pi / 6))


def test_drake_plant_ports_and_robot_major_layout():
    plant = WheeledRobotPlant(2, RobotParams())
    assert plant.num_input_ports() == 2
    assert plant.GetInputPort("wheel_torque").size() == 4
    assert plant.GetInputPort("disturbance").size() == 4
    assert plant.GetOutputPort("state").size() == 10
    ctx = plant.CreateDefaultContext()
    # Robot 0 at rest with no input; robot 1 gets the hand-derived case.
    plant.set_initial_state(ctx, np.concatenate([np.zeros(5), STATE]))
    plant.GetInputPort("wheel_torque").FixValue(ctx, np.concatenate([[0, 0], TORQUE]))
    plant.GetInputPort("disturbance").FixValue(ctx, np.concatenate([[0, 0], DIST]))
    d = plant.EvalTimeDerivatives(ctx).CopyToVector()
    np.testing.assert_allclose(d[:5], np.zeros(5), atol=1e-15)
    np.testing.assert_allclose(d[5:], EXPECTED, rtol=1e-12)
    np.testing.assert_array_equal(plant.GetOutputPort("state").Eval(ctx)[5:], STATE)


def test_straight_wheels_give_no_rotation():
    # Equal torques and disturbances: w' = 0 exactly and the heading never changes.
    d = plant_derivatives(
        np.array([0, 0, 0.3, 1.0, 0.0]),
        np.array([2.0, 2.0]),
        np.array([0.1, 0.1]),
        plant_coefficients(RobotParams()),
    )
    assert d[2] == 0.0 and d[4] == 0.0


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("mass", -1.0, "robot.mass: must be positive, got -1.0"),
        ("wheel_radius", 0.0, "robot.wheel_radius: must be positive, got 0.0"),
        ("inertia", float("nan"), "robot.inertia: must be a finite number, got nan"),
        ("damping", -0.1, "robot.damping: must be non-negative, got -0.1"),
    ],
)
def test_bad_parameters_name_the_field(field, value, message):
    with pytest.raises(UserError) as err:
        WheeledRobotPlant(3, RobotParams(**{field: value}))
    assert str(err.value) == message


def _run(scenario: str, integrator: str, duration: float, **changes):
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario, validate_scenario
    from formation_drake.simulate import simulate

    s = load_scenario(scenario)
    s.simulation.duration = duration
    s.simulation.integrator = integrator
    for name, value in changes.items():
        section, field = name.split("__")
        setattr(getattr(s, section), field, value)
    validate_scenario(s)
    return simulate(build_diagram(s))


@pytest.mark.slow
def test_fused_rk2_agrees_with_runge_kutta2_over_30_s():
    """The fused plant takes Drake's RK2 step itself, with the torque and the disturbance
    sampled at the same instants: the two modes agree to 1e-12 in state over 30 s."""
    continuous = _run("triangle_curve", "runge_kutta2", 30.0)
    fused = _run("triangle_curve", "fused_rk2", 30.0)
    a, b = continuous.logs, fused.logs
    np.testing.assert_array_equal(a["t"], b["t"])
    np.testing.assert_array_equal(a["t_control"], b["t_control"])
    assert np.abs(a["state"] - b["state"]).max() <= 1e-12
    assert np.abs(a["torque"] - b["torque"]).max() <= 1e-12 * np.abs(a["torque"]).max()
    assert np.abs(a["state"][-1] - a["state"][0]).max() > 10.0  # the robots did travel


@pytest.mark.slow
def test_fused_rk2_with_com_offset_torque_limit_and_noise():
    # The disturbance enters both stages, the saturated torque is held, the noise is
    # sampled at the control instants: all as under runge_kutta2.
    changes = dict(
        robot__com_offset=0.05,
        environment__torque_limit=3.0,
        environment__sensor_noise=[0.001, 0.001, 0.001, 0.01, 0.01],
    )
    a = _run("triangle_line", "runge_kutta2", 4.0, **changes).logs
    b = _run("triangle_line", "fused_rk2", 4.0, **changes).logs
    assert np.abs(a["state"] - b["state"]).max() <= 1e-12


def test_fused_plant_holds_its_state_and_steps_between_samples():
    from pydrake.systems.analysis import Simulator

    from formation_drake.systems.wheeled_robot_plant import FusedWheeledRobotPlant

    h = 1e-3
    plant = FusedWheeledRobotPlant(1, h)
    assert plant.num_continuous_states() == 0
    ctx = plant.CreateDefaultContext()
    plant.set_initial_state(ctx, STATE)
    plant.GetInputPort("wheel_torque").FixValue(ctx, TORQUE)
    plant.GetInputPort("disturbance").FixValue(ctx, DIST)
    state = plant.GetOutputPort("state")
    np.testing.assert_array_equal(state.Eval(ctx), STATE)  # at the sample: the held state
    sim = Simulator(plant, ctx)
    sim.AdvanceTo(h)  # the update at t = 0 keeps x(0); the output at h is one RK2 step
    x1 = state.Eval(ctx)
    k0 = EXPECTED
    xa = STATE + k0 * h
    ka = plant_derivatives(xa, TORQUE, DIST, plant_coefficients(RobotParams()))
    np.testing.assert_allclose(x1, xa + (ka * (h / 2) + k0 * (-h / 2)), rtol=0, atol=1e-15)


def test_fused_rk2_steps_once_per_control_period():
    from formation_drake.scenario import load_scenario, validate_scenario

    s = load_scenario("triangle_curve")
    s.simulation.integrator = "fused_rk2"
    s.simulation.max_step = 0.0005
    with pytest.raises(UserError, match="simulation.max_step: fused_rk2 steps once per"):
        validate_scenario(s)


def test_large_scenarios_use_the_fused_plant_and_the_paper_scenarios_do_not():
    from formation_drake.builder import build_diagram
    from formation_drake.scenario import load_scenario

    for name in ("triangle_line", "triangle_curve", "wedge_30"):
        assert load_scenario(name).simulation.integrator == "runge_kutta2"
    for name in ("grid_300", "wedge_1000"):
        s = load_scenario(name)
        assert s.simulation.integrator == "fused_rk2"
    s = load_scenario("grid_300")
    s.formation.num_robots = 12  # a small grid builds quickly: the plant is the fused one
    built = build_diagram(s, with_loggers=False)
    assert type(built.plant).__name__ == "FusedWheeledRobotPlant"
    assert built.diagram.CreateDefaultContext().num_continuous_states() == 0
