"""Plant derivatives and the fused RK2 step of the wheeled robots: Eq. (4), (7)-(9).

Each law is written once, as an elemental function of one robot's numbers
(`robot_rates`, `robot_rk2_step`) in operators and numpy ufuncs, so that the same text
runs on scalars inside the compiled loops and on whole robot vectors in plain numpy; the
kernels loop over the robots and call it. The plain-Python forms (`kernel.py_func` and
the elemental functions on vectors, as `analysis.numpy_floor` calls them) are the
readable reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.extending import register_jitable

from formation_drake.kernels._types import F8, RO, RW, VOID, Values

# Layout of the `coeffs` vector: PlantCoefficients then the centre-of-mass offset d.
COEFFS = ("a_v", "f_v", "g_v", "a_w", "f_w", "g_w", "com_offset")


@register_jitable
def robot_rates(
    theta: Values,
    v: Values,
    w: Values,
    u_r: Values,
    u_l: Values,
    d_r: Values,
    d_l: Values,
    coeffs: np.ndarray,
) -> tuple[Values, Values, Values, Values, Values]:
    """(x', y', theta', v', w') of robots with heading theta, speeds v, w (Eq. (4), (7)-(9)).

    x' = v cos(theta) + d w sin(theta), y' = v sin(theta) - d w cos(theta), theta' = w
    (Eq. (4); d = com_offset, 0 gives Eq. (9)), and the wheel dynamics of Eq. (7)-(8)
    with the wheel forces eliminated: v' = a_v u_S - f_v v + g_v d_S,
    w' = a_w u_D - f_w w + g_w d_D, u_S = u_R + u_L, u_D = u_R - u_L (likewise d).
    Scalars or equal-length vectors; coeffs: (7,) in the order of `COEFFS`.
    """
    a_v, f_v, g_v = coeffs[0], coeffs[1], coeffs[2]
    a_w, f_w, g_w = coeffs[3], coeffs[4], coeffs[5]
    d = coeffs[6]
    c = np.cos(theta)
    sn = np.sin(theta)
    if d == 0.0:
        dx = v * c
        dy = v * sn
    else:
        dx = v * c + d * w * sn
        dy = v * sn - d * w * c
    dv = a_v * (u_r + u_l) - f_v * v + g_v * (d_r + d_l)
    dw = a_w * (u_r - u_l) - f_w * w + g_w * (d_r - d_l)
    return dx, dy, w, dv, dw


@njit(VOID(RO, RO, RO, RO, RW), cache=True, nogil=True)
def plant_derivatives_step(state, wheel_torque, disturbance, coeffs, out):
    """out = d/dt of the (5N,) robot-major state [x, y, theta, v, w]: `robot_rates`.

    Args:
        state: (5N,); wheel_torque, disturbance: (2N,) robot-major [right, left] [N m].
        coeffs: (7,) in the order of `COEFFS`.
        out: (5N,) written in place.
    """
    for i in range(state.shape[0] // 5):
        j, k = 5 * i, 2 * i
        r = robot_rates(
            state[j + 2], state[j + 3], state[j + 4], wheel_torque[k], wheel_torque[k + 1],
            disturbance[k], disturbance[k + 1], coeffs,
        )  # fmt: skip
        out[j], out[j + 1], out[j + 2], out[j + 3], out[j + 4] = r


@register_jitable
def robot_rk2_step(
    x: Values,
    y: Values,
    theta: Values,
    v: Values,
    w: Values,
    u_r: Values,
    u_l: Values,
    d0_r: Values,
    d0_l: Values,
    d1_r: Values,
    d1_l: Values,
    coeffs: np.ndarray,
    h: float,
) -> tuple[Values, Values, Values, Values, Values]:
    """The state after one RK2 step of `robot_rates` over h, in Drake's order of operations.

    The RungeKutta2Integrator's step: k0 = f(x, u, d0), x_a = x + h k0,
    k_a = f(x_a, u, d1), x_1 = x_a + (h/2 k_a - h/2 k0), with the wheel torque u held
    and the disturbance d0 at the start of the step, d1 at its end.
    """
    k0 = robot_rates(theta, v, w, u_r, u_l, d0_r, d0_l, coeffs)
    xa = x + k0[0] * h
    ya = y + k0[1] * h
    tha = theta + k0[2] * h
    va = v + k0[3] * h
    wa = w + k0[4] * h
    ka = robot_rates(tha, va, wa, u_r, u_l, d1_r, d1_l, coeffs)
    half, minus_half = h / 2, -h / 2
    return (
        xa + (ka[0] * half + k0[0] * minus_half),
        ya + (ka[1] * half + k0[1] * minus_half),
        tha + (ka[2] * half + k0[2] * minus_half),
        va + (ka[3] * half + k0[3] * minus_half),
        wa + (ka[4] * half + k0[4] * minus_half),
    )


@njit(VOID(F8, RO, RO, RO, RO, RW), cache=True, nogil=True)
def fused_rk2_state(t, memory, wheel_torque, disturbance, coeffs, out):
    """out = the (5N,) state at time t: one `robot_rk2_step` from the held state.

    `memory` is the fused plant's discrete state [x (5N), t_last, d(t_last) (2N)]: the
    state at the last sample t_last and the disturbance there. For t > t_last it is the
    step over h = t - t_last with the wheel torque at t (held over the step: it comes
    from discrete blocks) and the disturbance sampled at both stage times, as the
    continuous plant under runge_kutta2 sees them; for t == t_last it is the held state.

    Args:
        t: the time of the evaluation [s].
        memory: (7N + 1,) as above.
        wheel_torque, disturbance: (2N,) robot-major [right, left] at time t [N m].
        coeffs: (7,) in the order of `COEFFS`.
        out: (5N,) written in place.
    """
    m = out.shape[0]
    h = t - memory[m]
    if not h > 0.0:
        out[:] = memory[:m]
        return
    d0 = m + 1
    for i in range(m // 5):
        j, k = 5 * i, 2 * i
        r = robot_rk2_step(
            memory[j], memory[j + 1], memory[j + 2], memory[j + 3], memory[j + 4],
            wheel_torque[k], wheel_torque[k + 1], memory[d0 + k], memory[d0 + k + 1],
            disturbance[k], disturbance[k + 1], coeffs, h,
        )  # fmt: skip
        out[j], out[j + 1], out[j + 2], out[j + 3], out[j + 4] = r


@njit(VOID(F8, RO, RO, RW), cache=True, nogil=True)
def fused_rk2_hold(t, state, disturbance, memory):
    """memory <- [x(t), t, d(t)]: the fused plant's sample at t (see `fused_rk2_state`)."""
    m = state.shape[0]
    memory[:m] = state
    memory[m] = t
    memory[m + 1 :] = disturbance
