"""Plant derivatives and the fused RK2 step of the wheeled robots: Eq. (4), (7)-(9).

Written once, in whole-vector numpy that numba compiles; `plant_derivatives_step.py_func`
is the readable reference that the tests and `analysis.numpy_floor` run.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from formation_drake.kernels._types import RO, RW, VOID

# Layout of the `coeffs` vector: PlantCoefficients then the centre-of-mass offset d.
COEFFS = ("a_v", "f_v", "g_v", "a_w", "f_w", "g_w", "com_offset")


@njit(VOID(RO, RO, RO, RO, RW), cache=True, nogil=True)
def plant_derivatives_step(state, wheel_torque, disturbance, coeffs, out):
    """out = d/dt of the (5N,) robot-major state [x, y, theta, v, w] (Eq. (4), (7)-(9)).

    x' = v cos(theta) + d w sin(theta), y' = v sin(theta) - d w cos(theta), theta' = w
    (Eq. (4); d = com_offset, 0 gives Eq. (9)), and the wheel dynamics of Eq. (7)-(8)
    with the wheel forces eliminated: v' = a_v u_S - f_v v + g_v d_S,
    w' = a_w u_D - f_w w + g_w d_D, u_S = u_R + u_L, u_D = u_R - u_L (likewise d).

    Args:
        state: (5N,); wheel_torque, disturbance: (2N,) robot-major [right, left] [N m].
        coeffs: (7,) in the order of `COEFFS`.
        out: (5N,) written in place.
    """
    a_v, f_v, g_v = coeffs[0], coeffs[1], coeffs[2]
    a_w, f_w, g_w = coeffs[3], coeffs[4], coeffs[5]
    d = coeffs[6]
    theta, v, w = state[2::5], state[3::5], state[4::5]
    c = np.cos(theta)
    sn = np.sin(theta)
    if d == 0.0:
        out[0::5] = v * c
        out[1::5] = v * sn
    else:
        out[0::5] = v * c + d * w * sn
        out[1::5] = v * sn - d * w * c
    out[2::5] = w
    u_r, u_l = wheel_torque[0::2], wheel_torque[1::2]
    d_r, d_l = disturbance[0::2], disturbance[1::2]
    out[3::5] = a_v * (u_r + u_l) - f_v * v + g_v * (d_r + d_l)
    out[4::5] = a_w * (u_r - u_l) - f_w * w + g_w * (d_r - d_l)
