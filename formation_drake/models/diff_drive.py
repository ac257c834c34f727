"""The differential-drive robot of RobotParams as an SDFormat model (docs/multibody.md).

Pure Python: the mass distribution that makes the multibody robot the same robot as the
simple plant of `formation_drake.laws.plant`, and the SDFormat text rendered from the
template ``diff_drive.sdf.template`` beside this file.

Mass distribution (docs/multibody.md): the wheels are light bodies of mass m_w (solid
discs: spin inertia m_w r^2 / 2); the rest of the paper's wheel inertia J about the axle
is a reflected rotor inertia J - m_w r^2 / 2 on the wheel joint (a motor's rotor, as
Drake models it), so that the wheel's spin inertia is J without the large transverse
inertia a J = 0.1 kg m^2 disc of radius 0.1 m would add to the yaw inertia. The chassis
takes the remaining mass M - 2 m_w and the remaining yaw inertia, so that the robot's
total mass is M and its total yaw inertia about the vertical through its centre of mass
is I. Rolling without slip then gives exactly the simple plant's m_e = M + 2 J / r^2 and
I_e = I + 2 J b^2 / r^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from string import Template

from formation_drake.errors import UserError
from formation_drake.laws.plant import RobotParams

MODEL_DIR = Path(__file__).resolve().parent
ROBOT_TEMPLATE = MODEL_DIR / "diff_drive.sdf.template"
WHEEL_TEMPLATE = MODEL_DIR / "wheel.sdf.template"


@dataclass(frozen=True)
class RobotGeometry:
    """Shape of the multibody robot beyond RobotParams (not in the paper)."""

    # m_w: mass of one wheel body [kg] (the rest of J is rotor inertia).
    wheel_mass: float = 1.0
    # Tyre width (visual only; the collision shape is a sphere of radius r) [m].
    wheel_width: float = 0.04
    # Height of the chassis centre of mass above the axle [m]; below it (heavy batteries
    # low in the chassis) the robot is pendulum-stable in pitch and shifts less load onto
    # a caster when it accelerates.
    chassis_com_height: float = -0.05
    # Radius of the two ball casters, front and back [m].
    caster_radius: float = 0.03
    # Distance of each caster ahead of / behind the axle [m].
    caster_distance: float = 0.15
    # Gap between a caster and the floor with the robot at rest, level [m].
    caster_clearance: float = 0.0005
    # Friction coefficient of the casters (combined with the floor's by Drake's rule
    # 2 mu1 mu2 / (mu1 + mu2), so 0 gives frictionless casters).
    caster_friction: float = 0.0


@dataclass(frozen=True)
class MassDistribution:
    """Bodies' masses and inertias about their own centres of mass (SI units)."""

    chassis_mass: float
    chassis_com_x: float  # in the chassis frame (origin at the axle centre C) [m]
    chassis_com_z: float
    chassis_inertia: tuple[float, float, float]  # ixx, iyy, izz about the chassis COM
    wheel_mass: float
    wheel_spin_inertia: float  # iyy of the wheel body
    wheel_transverse_inertia: float  # ixx = izz of the wheel body
    rotor_inertia: float  # J - wheel_spin_inertia, reflected on each wheel joint


def mass_distribution(p: RobotParams, g: RobotGeometry) -> MassDistribution:
    """Split M, I, J over chassis, wheels and rotors so that totals equal RobotParams.

    Total mass M = m_c + 2 m_w; total yaw inertia about the robot's centre of mass (at
    d = com_offset behind C, Eq. (4)) is I; spin inertia per wheel J = m_w r^2/2 + J_rotor.
    Raises UserError naming the field when the split is impossible.
    """
    r, b, d = p.wheel_radius, p.half_wheelbase, p.com_offset
    m_w = g.wheel_mass
    if not m_w > 0:
        raise UserError(f"plant.params.wheel_mass: must be positive, got {m_w!r}")
    m_c = p.mass - 2.0 * m_w
    if not m_c > 0:
        raise UserError(
            f"plant.params.wheel_mass: two wheels of {m_w} kg leave no mass for the chassis "
            f"(robot.mass = {p.mass})"
        )
    spin = 0.5 * m_w * r**2
    rotor = p.wheel_inertia - spin
    if rotor < 0:
        raise UserError(
            f"plant.params.wheel_mass: a {m_w} kg disc of radius {r} m has spin inertia "
            f"{spin:.4g} > robot.wheel_inertia = {p.wheel_inertia}"
        )
    transverse = m_w * (3.0 * r**2 + g.wheel_width**2) / 12.0
    # Total COM at x = -d in the chassis frame: m_c x_c + 2 m_w * 0 = -M d.
    x_c = -d * p.mass / m_c
    # Yaw inertia about the vertical through the total COM, minus the wheels' share.
    wheels_yaw = 2.0 * (transverse + m_w * (b**2 + d**2))
    izz = p.inertia - wheels_yaw - m_c * (x_c + d) ** 2
    if not izz > 0:
        raise UserError(
            f"robot.inertia: {p.inertia} kg m^2 is less than the wheels' share "
            f"{p.inertia - izz:.4g} kg m^2 (lower plant.params.wheel_mass)"
        )
    # Roll and pitch: the chassis box's proportions, scaled to the yaw inertia.
    length, width, height = _body_size(p, g)
    scale = izz / (length**2 + width**2)
    ixx, iyy = scale * (width**2 + height**2), scale * (length**2 + height**2)
    return MassDistribution(
        chassis_mass=m_c,
        chassis_com_x=x_c,
        chassis_com_z=g.chassis_com_height,
        chassis_inertia=(ixx, iyy, izz),
        wheel_mass=m_w,
        wheel_spin_inertia=spin,
        wheel_transverse_inertia=transverse,
        rotor_inertia=rotor,
    )


def _body_size(p: RobotParams, g: RobotGeometry) -> tuple[float, float, float]:
    """Length, width, height of the chassis box (visual, and its inertia's proportions)."""
    length = 2.0 * (g.caster_distance + g.caster_radius)
    width = max(2.0 * p.half_wheelbase - g.wheel_width - 0.01, 0.02)
    height = 0.6 * p.wheel_radius
    return length, width, height


def validate_geometry(p: RobotParams, g: RobotGeometry) -> None:
    """Raise UserError naming the field if the robot's shape is not buildable."""
    for name in ("wheel_mass", "wheel_width", "caster_radius", "caster_distance"):
        value = getattr(g, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise UserError(f"plant.params.{name}: must be a positive number, got {value!r}")
    for name in ("chassis_com_height", "caster_clearance", "caster_friction"):
        value = getattr(g, name)
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise UserError(f"plant.params.{name}: must be a finite number, got {value!r}")
    if g.caster_clearance < 0:
        raise UserError(
            f"plant.params.caster_clearance: must be non-negative, got {g.caster_clearance!r}"
        )
    if g.caster_friction < 0:
        raise UserError(
            f"plant.params.caster_friction: must be non-negative, got {g.caster_friction!r}"
        )
    if g.caster_radius > p.wheel_radius:
        raise UserError(
            f"plant.params.caster_radius: {g.caster_radius} m is larger than "
            f"robot.wheel_radius = {p.wheel_radius} m"
        )
    mass_distribution(p, g)


def diff_drive_sdf(
    p: RobotParams,
    g: RobotGeometry,
    friction: tuple[float, float],
    stiffness: float,
    penetration: float,
    name: str = "robot",
    color: tuple[float, float, float, float] = (0.8, 0.2, 0.2, 1.0),
) -> str:
    """SDFormat text of one robot named `name`, tyre friction [mu_static, mu_dynamic].

    `stiffness` is the point-contact stiffness of tyres and casters [N/m]; `penetration`
    the static sinking of a tyre into the floor at rest [m]. The tyre's collision sphere
    has radius r + penetration / 2: Drake's point contact acts midway through the
    overlap, so the rolling radius at rest is exactly r (a sphere of radius r would roll
    at r - penetration / 2, 0.5 % slower at 1 mm).

    The chassis frame's origin is the axle centre C, at height `rest_height` above the
    floor when the robot rests level.
    """
    validate_geometry(p, g)
    md = mass_distribution(p, g)
    r, b = p.wheel_radius, p.half_wheelbase
    length, width, height = _body_size(p, g)
    wheel_template = Template(WHEEL_TEMPLATE.read_text())
    wheels = []
    for side, sign in (("right", -1.0), ("left", 1.0)):
        wheels.append(
            wheel_template.substitute(
                side=side,
                wheel_y=_f(sign * b),
                wheel_mass=_f(md.wheel_mass),
                wheel_ixx=_f(md.wheel_transverse_inertia),
                wheel_iyy=_f(md.wheel_spin_inertia),
                wheel_radius=_f(r),
                collision_radius=_f(r + penetration / 2),
                wheel_width=_f(g.wheel_width),
                spoke_y=_f(sign * (g.wheel_width / 2 + 0.001)),
                spoke_length=_f(1.8 * r),
                spoke_height=_f(0.25 * r),
                mu_static=_f(friction[0]),
                mu_dynamic=_f(friction[1]),
                damping=_f(p.damping),
                rotor_inertia=_f(md.rotor_inertia),
                stiffness=_f(stiffness),
            )
        )
    ixx, iyy, izz = md.chassis_inertia
    caster_z = g.caster_clearance + g.caster_radius - rest_height(p, penetration)
    return Template(ROBOT_TEMPLATE.read_text()).substitute(
        model_name=name,
        chassis_com_x=_f(md.chassis_com_x),
        chassis_com_z=_f(md.chassis_com_z),
        chassis_mass=_f(md.chassis_mass),
        chassis_ixx=_f(ixx),
        chassis_iyy=_f(iyy),
        chassis_izz=_f(izz),
        body_z=_f(-0.2 * r),
        body_length=_f(length),
        body_width=_f(width),
        body_height=_f(height),
        nose_x=_f(length / 2),
        nose_z=_f(-0.2 * r + height / 2),
        nose_radius=_f(width / 6),
        caster_x=_f(g.caster_distance),
        neg_caster_x=_f(-g.caster_distance),
        caster_z=_f(caster_z),
        caster_radius=_f(g.caster_radius),
        caster_mu=_f(g.caster_friction),
        stiffness=_f(stiffness),
        color=" ".join(_f(c) for c in color),
        wheels="".join(wheels),
    )


def rest_height(p: RobotParams, penetration: float) -> float:
    """Height of the axle centre above the floor at rest: r - penetration / 2."""
    return p.wheel_radius - penetration / 2


def _f(x: float) -> str:
    """A float in full precision (repr round-trips), for the SDFormat text."""
    return repr(float(x))
