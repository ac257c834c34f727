"""Dynamics of the differential-drive robot: corrected Eq. (4), (7)-(9) of the paper.

The robot's parameters and the coefficients of its reduced dynamics; the per-tick
derivatives are the kernel `formation_drake.kernels.plant.plant_derivatives_step`, the
Drake wrapper `formation_drake.systems.wheeled_robot_plant`. State per robot is
``[x, y, theta, v, w]``, wheel inputs are robot-major ``[u_R0, u_L0, u_R1, u_L1, ...]``.
"""

import math
from dataclasses import dataclass

STATE_SIZE = 5  # x, y, theta, v, w
WHEELS = 2  # right, left


@dataclass
class RobotParams:
    """Physical parameters of one robot (paper Sec. 4 values as defaults).

    The model they enter: docs/equations.md, "Plant".
    """

    # M: robot mass [kg].
    mass: float = 20.0
    # I (the paper's j): moment of inertia of the robot about its vertical axis [kg m^2].
    inertia: float = 0.162
    # J: moment of inertia of one wheel about its axle [kg m^2].
    wheel_inertia: float = 0.1
    # r: wheel radius [m].
    wheel_radius: float = 0.1
    # b: HALF the wheelbase (paper: l = 0.27 m, so b = 0.135 m) [m].
    half_wheelbase: float = 0.135
    # k: motor amplification factor (torque per unit command) [-].
    motor_gain: float = 1.0
    # c: viscous damping of a wheel [N m s/rad].
    damping: float = 0.01
    # d: distance between the centre of mass and the axle centre C, Eq. (4); with the paper's
    # signs (d sin, -d cos) the tracked point sits d BEHIND C. 0 gives Eq. (9) [m].
    com_offset: float = 0.0
    # rho: radius of the circle around the robot's body, for the obstacle clearance and the
    # padded Eq. (2) detours (formation_drake/evaluation/safety.py). Default: half the
    # diagonal of the 0.36 m x 0.27 m chassis the replay draws (length x wheelbase 2b) [m].
    footprint_radius: float = 0.225


def effective_mass(p: RobotParams) -> float:
    """m_e = M + 2 J / r^2, the translational inertia seen by the wheels (Eq. (7)-(8)).

    Derived in docs/equations.md, "Plant".
    """
    return p.mass + 2.0 * p.wheel_inertia / p.wheel_radius**2


def effective_inertia(p: RobotParams) -> float:
    """I_e = I + 2 J b^2 / r^2, the rotational inertia seen by the wheels (Eq. (7)-(8)).

    Derived in docs/equations.md, "Plant".
    """
    return p.inertia + 2.0 * p.wheel_inertia * p.half_wheelbase**2 / p.wheel_radius**2


@dataclass(frozen=True)
class PlantCoefficients:
    """Constants of v' = a_v u_S - f_v v + g_v d_S and w' = a_w u_D - f_w w + g_w d_D.

    u_S = u_R + u_L, u_D = u_R - u_L and likewise d_S, d_D for the disturbance torques
    (eliminating the wheel forces F_i from Eq. (7)-(8), docs/equations.md, "Plant").
    """

    a_v: float
    f_v: float
    g_v: float
    a_w: float
    f_w: float
    g_w: float


def plant_coefficients(p: RobotParams) -> PlantCoefficients:
    """Coefficients of the reduced speed dynamics derived from Eq. (7)-(8).

    Derived in docs/equations.md, "Plant".
    """
    r, b = p.wheel_radius, p.half_wheelbase
    m_e, i_e = effective_mass(p), effective_inertia(p)
    return PlantCoefficients(
        a_v=p.motor_gain / (r * m_e),
        f_v=2.0 * p.damping / (r**2 * m_e),
        g_v=1.0 / (r * m_e),
        a_w=p.motor_gain * b / (r * i_e),
        f_w=2.0 * p.damping * b**2 / (r**2 * i_e),
        g_w=b / (r * i_e),
    )


def validate_robot_params(p: RobotParams, prefix: str = "robot") -> None:
    """Raise UserError naming the field if a parameter is non-finite or non-physical."""
    from formation_drake.errors import UserError

    positive = ("mass", "inertia", "wheel_radius", "half_wheelbase", "motor_gain")
    non_negative = ("wheel_inertia", "damping", "footprint_radius")
    for name in (*positive, *non_negative, "com_offset"):
        value = getattr(p, name)
        if not isinstance(value, int | float) or not math.isfinite(value):
            raise UserError(f"{prefix}.{name}: must be a finite number, got {value!r}")
    for name in positive:
        if getattr(p, name) <= 0.0:
            raise UserError(f"{prefix}.{name}: must be positive, got {getattr(p, name)!r}")
    for name in non_negative:
        if getattr(p, name) < 0.0:
            raise UserError(f"{prefix}.{name}: must be non-negative, got {getattr(p, name)!r}")
