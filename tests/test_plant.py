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
