"""Compiled plant derivatives: Eq. (4), (7)-(9) corrected (SPEC section 3).

The reference is `formation_drake.laws.plant.plant_derivatives`; same operations, same
order, one robot at a time.
"""

from __future__ import annotations

import math

from numba import njit

from formation_drake.kernels._types import RO, RW, VOID

# Layout of the `coeffs` vector: PlantCoefficients then the centre-of-mass offset d.
COEFFS = ("a_v", "f_v", "g_v", "a_w", "f_w", "g_w", "com_offset")


@njit(VOID(RO, RO, RO, RO, RW), cache=True, nogil=True)
def plant_derivatives_step(state, wheel_torque, disturbance, coeffs, out):
    """out = d/dt of the (5N,) robot-major state [x, y, theta, v, w] (Eq. (4), (7)-(9)).

    Args:
        state: (5N,); wheel_torque, disturbance: (2N,) robot-major [right, left] [N m].
        coeffs: (7,) in the order of `COEFFS`.
        out: (5N,) written in place.
    """
    a_v, f_v, g_v = coeffs[0], coeffs[1], coeffs[2]
    a_w, f_w, g_w = coeffs[3], coeffs[4], coeffs[5]
    d = coeffs[6]
    n = state.shape[0] // 5
    for i in range(n):
        theta, v, w = state[5 * i + 2], state[5 * i + 3], state[5 * i + 4]
        c = math.cos(theta)
        sn = math.sin(theta)
        if d == 0.0:
            out[5 * i] = v * c
            out[5 * i + 1] = v * sn
        else:
            out[5 * i] = v * c + d * w * sn
            out[5 * i + 1] = v * sn - d * w * c
        out[5 * i + 2] = w
        u_r, u_l = wheel_torque[2 * i], wheel_torque[2 * i + 1]
        d_r, d_l = disturbance[2 * i], disturbance[2 * i + 1]
        out[5 * i + 3] = a_v * (u_r + u_l) - f_v * v + g_v * (d_r + d_l)
        out[5 * i + 4] = a_w * (u_r - u_l) - f_w * w + g_w * (d_r - d_l)
