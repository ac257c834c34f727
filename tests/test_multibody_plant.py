"""MultibodyWheeledPlant: the same robot as the simple plant, on Drake physics.

Consistency: on a high-friction floor at low speed the multibody robot's forward speed and
yaw rate under a torque step follow the simple plant's closed-form response. Tolerance
(docs/multibody.md): 0.003 + 1 % for v [m/s] and w [rad/s], after a
0.1 s transient in which v is within 0.015 m/s. The difference
that remains is physics the simple plant leaves out: the chassis pitches onto its rear
caster under the torque's reaction (about 0.1 s, in which part of the torque spins the
chassis instead of the wheels), the tyres sink 1 mm into a compliant floor and creep
under a regularised friction, and the plant is discretised at 1 ms.

Slip: on a floor with mu = 0.05 the same torques exceed the traction, the tyres slide,
and ground speed and rolling speed follow the sliding-friction solution derived by hand.
"""

import math

import numpy as np
import pytest
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator

from formation_drake.errors import UserError
from formation_drake.laws.plant import RobotParams, plant_coefficients
from formation_drake.models.diff_drive import RobotGeometry, mass_distribution
from formation_drake.systems.multibody_wheeled_plant import (
    GRAVITY,
    MultibodyParams,
    MultibodyWheeledPlant,
    multibody_params,
)

# Drake's MultibodyPlant with wheel contact.
pytestmark = pytest.mark.multibody

ROBOT = RobotParams()
# Consistency tolerances (docs/multibody.md): once the chassis rests on its caster,
# |error| <= ATOL + RTOL |value| for v [m/s] and w [rad/s]; before (t < SETTLED s),
# |v error| <= TRANSIENT_TOL m/s.
ATOL, RTOL, SETTLED, TRANSIENT_TOL = 0.003, 0.01, 0.1, 0.015


def _run(plant, x0, torque, times):
    """Simulate `plant` with constant inputs; its state, wheel speeds at each time."""
    ctx = plant.CreateDefaultContext()
    plant.set_initial_state(ctx, x0)
    plant.GetInputPort("wheel_torque").FixValue(ctx, torque)
    plant.GetInputPort("disturbance").FixValue(ctx, np.zeros(2 * plant.num_robots))
    sim = Simulator(plant, ctx)
    sim.Initialize()
    states, speeds = [], []
    for t in times:
        sim.AdvanceTo(t)
        states.append(plant.GetOutputPort("state").Eval(ctx).copy())
        speeds.append(plant.wheel_speeds(ctx))
    return np.array(states), speeds


def test_the_model_has_the_simple_plants_mass_and_inertias():
    plant = MultibodyWheeledPlant(1)
    mbp = plant.plant
    root = plant.CreateDefaultContext()
    ctx = plant.GetSubsystemContext(mbp, root)
    bodies = [mbp.GetBodyByName(b).index() for b in ("chassis", "right_wheel", "left_wheel")]
    assert mbp.CalcTotalMass(ctx) == pytest.approx(ROBOT.mass, rel=1e-12)
    chassis = mbp.GetBodyByName("chassis")
    # The composite inertia about the robot's centre of mass (at C, d = 0), level pose.
    spatial: SpatialInertia = mbp.CalcSpatialInertia(ctx, chassis.body_frame(), bodies)
    com = spatial.get_com()
    yaw = spatial.Shift(com).CalcRotationalInertia().get_moments()[2]
    assert com[0] == pytest.approx(0.0, abs=1e-12) and com[1] == pytest.approx(0.0, abs=1e-12)
    assert yaw == pytest.approx(ROBOT.inertia, rel=1e-12)
    # Spin inertia about each axle: the wheel body's plus the reflected rotor inertia.
    md = mass_distribution(ROBOT, RobotGeometry())
    for side in ("right", "left"):
        actuator = mbp.GetJointActuatorByName(f"{side}_wheel_joint")
        wheel = mbp.GetBodyByName(f"{side}_wheel")
        spin = wheel.default_rotational_inertia().get_moments()[1]
        assert spin == pytest.approx(md.wheel_spin_inertia)
        assert spin + actuator.default_reflected_inertia() == pytest.approx(ROBOT.wheel_inertia)
        assert actuator.joint().default_damping() == ROBOT.damping


def test_a_com_offset_keeps_total_mass_and_yaw_inertia_about_the_com():
    p = RobotParams(com_offset=0.05)
    md = mass_distribution(p, RobotGeometry())
    m_w, b, d = md.wheel_mass, p.half_wheelbase, p.com_offset
    # By hand: chassis COM at x_c with m_c x_c = -M d; yaw about the total COM at -d.
    assert md.chassis_com_x == pytest.approx(-d * p.mass / md.chassis_mass)
    yaw = (
        md.chassis_inertia[2]
        + md.chassis_mass * (md.chassis_com_x + d) ** 2
        + 2 * (md.wheel_transverse_inertia + m_w * (b**2 + d**2))
    )
    assert yaw == pytest.approx(p.inertia, rel=1e-12)


def test_ports_and_the_start_state_round_trip():
    plant = MultibodyWheeledPlant(2)
    assert plant.GetInputPort("wheel_torque").size() == 4
    assert plant.GetInputPort("disturbance").size() == 4
    assert plant.GetOutputPort("state").size() == 10
    plant.GetOutputPort("geometry_query")  # exists (abstract)
    ctx = plant.CreateDefaultContext()
    # A heading beyond pi stays unwrapped; a moving start rolls without slip.
    x0 = np.array([1.0, -2.0, 7.0, 0.5, 0.0, -3.0, 4.0, -2.5, 0.2, 0.4])
    plant.set_initial_state(ctx, x0)
    np.testing.assert_allclose(plant.GetOutputPort("state").Eval(ctx), x0, atol=1e-12)
    rates = plant.wheel_rates(ctx)
    b, r = ROBOT.half_wheelbase, ROBOT.wheel_radius
    np.testing.assert_allclose(rates[1], [(0.2 + b * 0.4) / r, (0.2 - b * 0.4) / r])
    # At rest the tyres sit at their static penetration: nothing moves.
    rest = np.zeros(5)
    states, _ = _run(MultibodyWheeledPlant(1), rest, np.zeros(2), [0.2])
    np.testing.assert_allclose(states[0], rest, atol=1e-6)


def test_high_friction_torque_step_follows_the_simple_plant():
    # Two robots, different poses, the step [u_R, u_L] = [1.0, 0.6] N m and its mirror.
    torque = np.array([1.0, 0.6, 0.6, 1.0])
    x0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 3.0, 2.0, 0.0, 0.0])
    times = np.arange(0.01, 1.0001, 0.01)
    states, _ = _run(MultibodyWheeledPlant(2), x0, torque, times)
    c = plant_coefficients(ROBOT)
    settled = times >= SETTLED
    for i, (u_r, u_l) in enumerate(torque.reshape(2, 2)):
        v = c.a_v * (u_r + u_l) / c.f_v * (1.0 - np.exp(-c.f_v * times))
        w = c.a_w * (u_r - u_l) / c.f_w * (1.0 - np.exp(-c.f_w * times))
        ev, ew = states[:, 5 * i + 3] - v, states[:, 5 * i + 4] - w
        print(
            f"robot {i}: max |v - v_simple| {np.abs(ev).max():.4f} m/s (settled "
            f"{np.abs(ev[settled]).max():.4f}), max |w - w_simple| {np.abs(ew).max():.4f} rad/s"
        )
        assert np.all(np.abs(ev) <= TRANSIENT_TOL)
        assert np.all(np.abs(ev[settled]) <= ATOL + RTOL * np.abs(v[settled]))
        assert np.all(np.abs(ew) <= ATOL + RTOL * np.abs(w))
    # And the heading is the integral of the yaw rate (pi/2 + ...: starts at 2 rad).
    theta_simple = 2.0 - c.a_w * 0.4 / c.f_w * (1.0 - (1 - math.exp(-c.f_w)) / c.f_w)
    assert states[-1, 7] == pytest.approx(theta_simple, abs=0.01)


def test_low_friction_the_wheels_slip_as_derived_by_hand():
    mu = 0.05
    plant = MultibodyWheeledPlant(1, params=MultibodyParams(mu_static=0.06, mu_dynamic=mu))
    u, times = 2.0, np.array([0.5, 1.0])
    states, speeds = _run(plant, np.zeros(5), np.array([u, u]), times)
    M, r, J, c = ROBOT.mass, ROBOT.wheel_radius, ROBOT.wheel_inertia, ROBOT.damping
    # The tyres' forward friction F tips the robot onto its rear caster (frictionless, a
    # behind the axle); moments about the rear contact line give the load it takes,
    # N_c = F h / a with h the height of the centre of mass, and F = mu (M g - N_c).
    geo = RobotGeometry()
    a = geo.caster_distance
    h = r + mass_distribution(ROBOT, geo).chassis_mass * geo.chassis_com_height / M
    n_caster = mu * M * GRAVITY * h / (a + mu * h)
    friction = mu * (M * GRAVITY - n_caster)  # both tyres sliding forward-driven
    ground = friction / M * times
    # Each wheel: J phi'' = u - c phi' - r F/2, from rest.
    drive = u - r * friction / 2
    rolling = r * drive / c * (1.0 - np.exp(-c * times / J))
    for k in range(len(times)):
        g, rl = speeds[k]
        np.testing.assert_allclose(g[0], ground[k], rtol=0.01)
        np.testing.assert_allclose(rl[0], rolling[k], rtol=0.01)
        assert states[k, 3] == pytest.approx(ground[k], rel=0.01)
    # The simple plant (no slip) would be at v = 2 u a_v / f_v (1 - e^{-f_v t}), twice as fast.
    co = plant_coefficients(ROBOT)
    v_simple = co.a_v * 2 * u / co.f_v * (1.0 - math.exp(-co.f_v * 1.0))
    assert states[-1, 3] < 0.5 * v_simple
    slip = speeds[-1][1] - speeds[-1][0]
    assert np.all(slip > 0.9)  # [m/s] at t = 1 s


def test_bad_parameters_name_the_field():
    with pytest.raises(UserError, match=r"^plant\.params\.mu_statc: .*did you mean 'mu_static'"):
        multibody_params({"mu_statc": 0.5})
    with pytest.raises(UserError, match=r"^plant\.params\.mu_static: 0.5 is less than mu_dynamic"):
        MultibodyWheeledPlant(1, params=multibody_params({"mu_static": 0.5, "mu_dynamic": 0.6}))
    with pytest.raises(UserError, match=r"^plant\.params\.time_step: must be a positive"):
        MultibodyWheeledPlant(1, params=multibody_params({"time_step": 0.0}))
    with pytest.raises(UserError, match=r"^plant\.params\.wheel_mass: two wheels of 10.0 kg"):
        MultibodyWheeledPlant(1, params=multibody_params({"wheel_mass": 10.0}))
    with pytest.raises(UserError, match=r"^plant\.params\.wheel_mass: a 1.0 kg disc .* 0.005 >"):
        MultibodyWheeledPlant(1, RobotParams(wheel_inertia=0.001))
    with pytest.raises(
        UserError, match=r"^plant\.params\.discrete_contact_approximation: unknown"
    ):
        MultibodyWheeledPlant(1, params=MultibodyParams(discrete_contact_approximation="x"))


def test_the_motor_torque_limit_caps_the_joint_torque():
    times = [0.3]
    capped, _ = _run(MultibodyWheeledPlant(1), np.zeros(5), np.array([50.0, -50.0]), times)
    at_limit, _ = _run(MultibodyWheeledPlant(1), np.zeros(5), np.array([10.0, -10.0]), times)
    np.testing.assert_array_equal(capped, at_limit)
    free = MultibodyWheeledPlant(1, params=MultibodyParams(motor_torque_limit=0.0))
    uncapped, _ = _run(free, np.zeros(5), np.array([12.0, -12.0]), times)
    assert abs(uncapped[0, 4]) > abs(at_limit[0, 4]) * 1.1
