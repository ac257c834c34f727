"""MultibodyWheeledPlant: N differential-drive robots on Drake physics with wheel contact.

The swappable alternative to `WheeledRobotPlant` (docs/multibody.md): the same ports, but the
robots are rigid bodies (chassis, two wheels on revolute joints, two ball casters) in
one discrete-time MultibodyPlant with SceneGraph, rolling on a floor through frictional
contact, so that wheels can slip and the chassis can pitch. Models are rendered from
RobotParams (`formation_drake.models.diff_drive`), so both plants describe the same robot.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import AddContactMaterial, Box, ProximityProperties
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, Gain, Saturation

from formation_drake.errors import UserError
from formation_drake.laws.plant import WHEELS, RobotParams, validate_robot_params
from formation_drake.models.diff_drive import (
    RobotGeometry,
    diff_drive_sdf,
    rest_height,
    validate_geometry,
)
from formation_drake.systems.formation_visualizer import robot_color
from formation_drake.systems.planar_robot_state import PlanarRobotState

GRAVITY = 9.81  # Drake's default gravity [m/s^2]
FLOOR_SIZE = (2000.0, 2000.0, 10.0)  # [m]: wider than any formation run
CONTACT_MODELS = ("point", "hydroelastic_with_fallback", "hydroelastic")
DISCRETE_APPROXIMATIONS = ("lagged", "similar", "sap", "tamsi")


@dataclass
class MultibodyParams:
    """Parameters of the multibody plant (scenario `plant.params`, docs/multibody.md)."""

    # Time step of the discrete MultibodyPlant [s] (Drake recommends discrete for contact).
    time_step: float = 0.001
    # Coulomb friction of tyre on floor, static and dynamic (mu_static >= mu_dynamic).
    mu_static: float = 1.0
    mu_dynamic: float = 0.8
    # Drake's contact model: point | hydroelastic_with_fallback | hydroelastic.
    contact_model: str = "point"
    # Drake's discrete contact solver approximation: lagged | similar | sap | tamsi.
    discrete_contact_approximation: str = "lagged"
    # Static penetration of a tyre into the floor under the robot's weight [m]; it sets
    # the point-contact stiffness of tyres, casters and floor (docs/multibody.md).
    penetration_allowance: float = 0.001
    # Slip speed below which friction acts as stiction (regularisation) [m/s].
    stiction_tolerance: float = 0.0001
    # Peak torque of a wheel motor, |k u| <= motor_torque_limit [N m]; 0 = unlimited.
    # The paper gives none; 10 N m is about the traction limit on the default floor
    # (mu_static M g r / 2 = 9.8 N m). Unlimited, the paper's controllers ask for
    # thousands of N m at the start of tracking, which tips the robot over its caster.
    motor_torque_limit: float = 10.0
    # Period of the heading unwrapping of the state output [s] (turn less than pi in it).
    unwrap_period: float = 0.01
    # The robot's shape beyond RobotParams: wheel mass, casters, chassis centre of mass.
    geometry: RobotGeometry = field(default_factory=RobotGeometry)


def validate_multibody_params(p: MultibodyParams, robot: RobotParams) -> None:
    """Raise UserError naming the `plant.params` field that is invalid."""
    pre = "plant.params"
    positive = (
        "time_step",
        "mu_static",
        "mu_dynamic",
        "penetration_allowance",
        "stiction_tolerance",
        "unwrap_period",
    )
    for name in positive:
        value = getattr(p, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise UserError(f"{pre}.{name}: must be a positive number, got {value!r}")
    limit = p.motor_torque_limit
    if not (isinstance(limit, int | float) and math.isfinite(limit) and limit >= 0):
        raise UserError(
            f"{pre}.motor_torque_limit: must be a non-negative number (0 = none), got {limit!r}"
        )
    if p.mu_static < p.mu_dynamic:
        raise UserError(f"{pre}.mu_static: {p.mu_static} is less than mu_dynamic {p.mu_dynamic}")
    if p.contact_model not in CONTACT_MODELS:
        raise UserError(
            f"{pre}.contact_model: unknown {p.contact_model!r} "
            f"(known: {', '.join(CONTACT_MODELS)})"
        )
    if p.discrete_contact_approximation not in DISCRETE_APPROXIMATIONS:
        raise UserError(
            f"{pre}.discrete_contact_approximation: unknown "
            f"{p.discrete_contact_approximation!r} (known: {', '.join(DISCRETE_APPROXIMATIONS)})"
        )
    if p.unwrap_period < p.time_step:
        raise UserError(
            f"{pre}.unwrap_period: {p.unwrap_period} s is shorter than time_step {p.time_step} s"
        )
    validate_geometry(robot, p.geometry)


def multibody_params(values: Mapping[str, object]) -> MultibodyParams:
    """MultibodyParams from the flat `plant.params` of a scenario; UserError on a bad key.

    Keys are MultibodyParams' fields and RobotGeometry's (``wheel_mass``, ...), e.g.
    ``{mu_static: 0.1, mu_dynamic: 0.05, time_step: 0.001}``.
    """
    own = {f.name for f in dataclasses.fields(MultibodyParams)} - {"geometry"}
    shape = {f.name for f in dataclasses.fields(RobotGeometry)}
    top: dict[str, object] = {}
    geo: dict[str, object] = {}
    for key, value in values.items():
        if key in own:
            top[key] = value
        elif key in shape:
            geo[key] = value
        else:
            known = sorted(own | shape)
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UserError(
                f"plant.params.{key}: the multibody plant has no such parameter{hint} "
                f"(known: {', '.join(known)})"
            )
    return MultibodyParams(geometry=RobotGeometry(**geo), **top)


def numeric_defaults() -> dict[str, float]:
    """The numeric parameters of `multibody_params` and their defaults (flat)."""
    out: dict[str, float] = {}
    for obj in (MultibodyParams(), RobotGeometry()):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if isinstance(value, int | float) and not isinstance(value, bool):
                out[f.name] = float(value)
    return out


class MultibodyWheeledPlant(Diagram):
    """N multibody differential-drive robots with wheel torques and disturbances as inputs.

    Inside: `wheel_torque` -> motor_gain (k) -> motor_torque_limit -> actuation_sum
    (+ `disturbance`) ->
    the MultibodyPlant's wheel-joint actuation; its state -> PlanarRobotState -> `state`.
    Viscous wheel friction c is the wheel joints' damping; J is split between the wheel
    bodies and a rotor inertia (`formation_drake.models.diff_drive.mass_distribution`).

    Ports:
        wheel_torque (input, 2N): robot-major [u_R0, u_L0, u_R1, u_L1, ...] [N m].
        disturbance (input, 2N): robot-major [d_R0, d_L0, ...] [N m], joint torques.
        state (output, 5N): robot-major [x, y, theta, v, w] from the multibody state.
        geometry_query (output): SceneGraph's query object, for MeshcatVisualizer.

    Args:
        num_robots: N >= 1.
        robot: the physical parameters, shared by all robots.
        params: the multibody plant's parameters.
    """

    def __init__(
        self,
        num_robots: int,
        robot: RobotParams | None = None,
        params: MultibodyParams | None = None,
    ) -> None:
        super().__init__()
        if num_robots < 1:
            raise UserError(f"num_robots: must be at least 1, got {num_robots}")
        self.robot = robot if robot is not None else RobotParams()
        self.params = params if params is not None else MultibodyParams()
        validate_robot_params(self.robot)
        validate_multibody_params(self.params, self.robot)
        self.num_robots = n = num_robots
        p, rp = self.params, self.robot

        builder = DiagramBuilder()
        config = MultibodyPlantConfig(
            time_step=p.time_step,
            penetration_allowance=p.penetration_allowance,
            stiction_tolerance=p.stiction_tolerance,
            contact_model=p.contact_model,
            discrete_contact_approximation=p.discrete_contact_approximation,
        )
        plant, scene_graph = AddMultibodyPlant(config, builder)
        plant.set_name("multibody_plant")
        scene_graph.set_name("scene_graph")
        mu_s, mu_d = float(p.mu_static), float(p.mu_dynamic)
        stiffness = self.contact_stiffness()
        floor = ProximityProperties()
        AddContactMaterial(None, stiffness, CoulombFriction(mu_s, mu_d), floor)
        # A thick box rather than a HalfSpace, which Drake warns about (deformable
        # contact does not support rigid half spaces); its top face is the plane z = 0.
        plant.RegisterCollisionGeometry(
            plant.world_body(),
            RigidTransform([0.0, 0.0, -FLOOR_SIZE[2] / 2]),
            Box(*FLOOR_SIZE),
            "floor",
            floor,
        )
        parser = Parser(plant)
        self._chassis = []
        self._joints = []
        for i in range(n):
            c = robot_color(i, n)
            sdf = diff_drive_sdf(
                rp,
                p.geometry,
                (mu_s, mu_d),
                stiffness,
                p.penetration_allowance,
                f"robot_{i}",
                (c.r(), c.g(), c.b(), 1.0),
            )
            (instance,) = parser.AddModelsFromString(sdf, "sdf")
            self._chassis.append(plant.GetBodyByName("chassis", instance))
            self._joints.append(
                [plant.GetJointByName(f"{s}_wheel_joint", instance) for s in ("right", "left")]
            )
        plant.Finalize()
        self._check_actuation_order(plant)

        gain = builder.AddNamedSystem("motor_gain", Gain(rp.motor_gain, WHEELS * n))
        adder = builder.AddNamedSystem("actuation_sum", Adder(2, WHEELS * n))
        motor = gain.get_output_port()
        if p.motor_torque_limit > 0:
            lim = np.full(WHEELS * n, float(p.motor_torque_limit))
            sat = builder.AddNamedSystem("motor_torque_limit", Saturation(-lim, lim))
            builder.Connect(motor, sat.get_input_port())
            motor = sat.get_output_port()
        builder.Connect(motor, adder.get_input_port(0))
        builder.Connect(adder.get_output_port(), plant.get_actuation_input_port())
        self._state = builder.AddNamedSystem(
            "planar_robot_state",
            PlanarRobotState(
                plant.num_positions(),
                plant.num_velocities(),
                np.array([b.floating_positions_start() for b in self._chassis]),
                np.array([b.floating_velocities_start_in_v() for b in self._chassis]),
                p.unwrap_period,
                rp.com_offset,
            ),
        )
        builder.Connect(plant.get_state_output_port(), self._state.get_input_port())
        builder.ExportInput(gain.get_input_port(), "wheel_torque")
        builder.ExportInput(adder.get_input_port(1), "disturbance")
        builder.ExportOutput(self._state.get_output_port(), "state")
        builder.ExportOutput(scene_graph.get_query_output_port(), "geometry_query")
        builder.BuildInto(self)
        self.plant: MultibodyPlant = plant
        self.scene_graph = scene_graph

    def contact_stiffness(self) -> float:
        """Point-contact stiffness of every geometry [N/m]: M g / penetration_allowance.

        Drake puts two geometries' stiffnesses in series (k/2 for equal k), and each
        tyre carries M g / 2 at rest, so a tyre sinks `penetration_allowance` into the floor.
        """
        return self.robot.mass * GRAVITY / self.params.penetration_allowance

    def rest_height(self) -> float:
        """Height of the axle centre above the floor at rest (`diff_drive.rest_height`)."""
        return rest_height(self.robot, self.params.penetration_allowance)

    def _check_actuation_order(self, plant: MultibodyPlant) -> None:
        """The actuation vector must be robot-major [u_R0, u_L0, ...] like wheel_torque."""
        for i, joints in enumerate(self._joints):
            for k, joint in enumerate(joints):
                (actuator,) = (
                    plant.get_joint_actuator(a)
                    for a in plant.GetJointActuatorIndices()
                    if plant.get_joint_actuator(a).joint().index() == joint.index()
                )
                assert actuator.input_start() == WHEELS * i + k, "actuation order"

    def set_initial_state(self, context: Context, state: np.ndarray) -> None:
        """Place each robot at its (5N,) [x, y, theta, v, w], level on the floor, rolling.

        The chassis rests with its tyres at their static penetration (`rest_height`) and the
        wheels spin at (v +- b w) / r, so that a moving start rolls without slip.

        Args:
            context: this plant's context (from `GetMyMutableContextFromRoot`).
            state: robot-major [x, y, theta, v, w] per robot.
        """
        s = np.asarray(state, dtype=float).reshape(self.num_robots, 5)
        rp = self.robot
        mbp_context = self.GetMutableSubsystemContext(self.plant, context)
        for i in range(self.num_robots):
            x, y, theta, v, w = s[i]
            heading = np.array([math.cos(theta), math.sin(theta), 0.0])
            centre = np.array([x, y, self.rest_height()]) + rp.com_offset * heading
            body = self._chassis[i]
            self.plant.SetFreeBodyPose(
                mbp_context, body, RigidTransform(RotationMatrix.MakeZRotation(theta), centre)
            )
            self.plant.SetFreeBodySpatialVelocity(
                mbp_context, body, SpatialVelocity([0.0, 0.0, w], v * heading)
            )
            right, left = self._joints[i]
            for joint, sign in ((right, 1.0), (left, -1.0)):
                joint.set_angle(mbp_context, 0.0)
                joint.set_angular_rate(
                    mbp_context, (v + sign * rp.half_wheelbase * w) / rp.wheel_radius
                )
        self._state.set_heading(self.GetMutableSubsystemContext(self._state, context), s[:, 2])

    def wheel_rates(self, context: Context) -> np.ndarray:
        """(N, 2) [phi_R', phi_L'] of the wheel joints, relative to the chassis [rad/s]."""
        mbp_context = self.GetSubsystemContext(self.plant, context)
        return np.array(
            [[j.get_angular_rate(mbp_context) for j in joints] for joints in self._joints]
        )

    def wheel_speeds(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        """Each tyre's ground speed and rolling speed, (N, 2) [right, left] each [m/s].

        The ground speed is the forward speed (along the chassis heading) of the wheel's
        centre; the rolling speed is r times the wheel's spin about its axle in the
        world (the joint rate plus the chassis' own pitch rate). Without slip they are
        equal; their difference is the tyre's slip speed at the contact point.
        """
        mbp_context = self.GetSubsystemContext(self.plant, context)
        plant, r = self.plant, self.robot.wheel_radius
        ground = np.empty((self.num_robots, WHEELS))
        rolling = np.empty((self.num_robots, WHEELS))
        for i, joints in enumerate(self._joints):
            R = plant.EvalBodyPoseInWorld(mbp_context, self._chassis[i]).rotation().matrix()
            heading, axle = R[:, 0], R[:, 1]
            for k, joint in enumerate(joints):
                V = plant.EvalBodySpatialVelocityInWorld(mbp_context, joint.child_body())
                ground[i, k] = V.translational() @ heading
                rolling[i, k] = r * (V.rotational() @ axle)
        return ground, rolling
