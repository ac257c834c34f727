"""Coefficients of the middle (linear speed) and inner (angular speed) loops of Fig. 4.

Each speed channel of the nominal model is first order,

    v' = a_v u_S - f_v v + (disturbance),   u_S = u_R + u_L
    w' = a_w u_D - f_w w + (disturbance),   u_D = u_R - u_L

and the sliding-mode law of Eq. (13)-(16) on it is the kernel
`formation_drake.kernels.speed_loops.smc_speed_loop_step`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def channel_coefficients(
    mass: float,
    inertia: float,
    wheel_inertia: float,
    wheel_radius: float,
    half_wheelbase: float,
    motor_gain: float,
    damping: float,
) -> tuple[float, float, float, float]:
    """Coefficients (a_v, f_v, a_w, f_w) of the two speed channels (Eq. (13)-(16)).

    Defined in docs/equations.md, "Plant" and "Three closed loops".

    From Eq. (7)-(8) with the wheel forces eliminated:
    m_e = M + 2J/r^2, a_v = k/(r m_e), f_v = 2c/(r^2 m_e);
    I_e = I + 2J b^2/r^2, a_w = k b/(r I_e), f_w = 2c b^2/(r^2 I_e).

    Args:
        mass: M, robot mass [kg].
        inertia: I (the paper's j), robot yaw inertia [kg m^2].
        wheel_inertia: J, inertia of one wheel about its axle [kg m^2].
        wheel_radius: r [m].
        half_wheelbase: b, HALF the distance between the wheels [m].
        motor_gain: k, torque per unit command [-].
        damping: c, viscous damping of a wheel [N m s/rad].

    Raises:
        ValueError: r, b, m_e or I_e not positive, or k zero (the law divides by a).
    """
    r, b, k, c, J = (
        float(wheel_radius),
        float(half_wheelbase),
        float(motor_gain),
        float(damping),
        float(wheel_inertia),
    )
    if not r > 0.0 or not b > 0.0:
        raise ValueError(f"wheel_radius and half_wheelbase must be positive, got r={r}, b={b}")
    m_e = float(mass) + 2.0 * J / r**2
    i_e = float(inertia) + 2.0 * J * b**2 / r**2
    if not m_e > 0.0 or not i_e > 0.0:
        raise ValueError(f"effective mass and inertia must be positive, got {m_e}, {i_e}")
    if k == 0.0:
        raise ValueError("motor_gain must be non-zero")
    a_v = k / (r * m_e)
    f_v = 2.0 * c / (r**2 * m_e)
    a_w = k * b / (r * i_e)
    f_w = 2.0 * c * b**2 / (r**2 * i_e)
    return a_v, f_v, a_w, f_w
