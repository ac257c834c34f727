"""Compiled position loop (outer loop of Fig. 4): follower errors + kinematic SMC/Kanayama.

The reference is `formation_drake.laws.formation.follower_errors` (Eq. (10)) followed by
`formation_drake.laws.position_loop.kinematic_smc` or `kanayama`; the operations below
are the same, in the same order, one robot at a time. `position_loop_step` is one sample:
the two kernels with numpy's arctan between them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from formation_drake.kernels._types import I8, RO, RW, VOID

LAW_SMC, LAW_KANAYAMA = 0, 1

# Layout of the `params` vector of `position_loop_step`.
PARAMS = (
    "lateral_gain",
    "eps1",
    "eps2",
    "phi1",
    "phi2",
    "max_speed",
    "max_yaw_rate",
    "min_denominator",
    "kanayama_kx",
    "kanayama_ky",
    "kanayama_kth",
)


@njit(cache=True, inline="always")
def _clip(x: float, bound: float) -> float:
    # np.minimum then np.maximum: a NaN stays NaN.
    if x > bound:
        x = bound
    if x < -bound:
        x = -bound
    return x


@njit(VOID(RO, RO, RO, RW, RW), cache=True, nogil=True)
def follower_errors_step(reference, state, params, errors, kve):
    """errors = [e_x (N), e_y (N), e_th (N)] of Eq. (10), and kve = k_y v_d e_y (N,).

    The first half of the outer loop (Fig. 4); the caller then takes np.arctan(kve) with
    numpy (the same arctan as `kinematic_smc`: numpy's vectorized arctan and the C
    library's differ in the last bit for some arguments) and calls
    `position_commands_step`.

    Args:
        reference: (5N,) robot-major [x_d, y_d, theta_d, v_d, w_d].
        state: (5N,) robot-major [x, y, theta, v, w].
        params: (11,) in the order of `PARAMS`.
        errors: (3N,) output; kve: (N,) output.
    """
    n = kve.shape[0]
    k_y = params[0]
    two_pi = 2.0 * math.pi
    for i in range(n):
        x, y, th = state[5 * i], state[5 * i + 1], state[5 * i + 2]
        dx = reference[5 * i] - x
        dy = reference[5 * i + 1] - y
        c = math.cos(th)
        s = math.sin(th)
        e_y = -s * dx + c * dy
        errors[i] = c * dx + s * dy
        errors[n + i] = e_y
        errors[2 * n + i] = (reference[5 * i + 2] - th + math.pi) % two_pi - math.pi
        kve[i] = k_y * reference[5 * i + 3] * e_y


@njit(VOID(RO, RO, RO, I8, RO, RO, RO, RW, RW), cache=True, nogil=True)
def position_commands_step(reference, gain, params, law, errors, kve, atan_kve, v_c, w_c):
    """v_c, w_c (N,) of the outer loop from the errors (kinematic SMC or Kanayama).

    The kinematic sliding-mode law of SPEC section 5 (`law` = LAW_SMC, gain = [C1],
    atan_kve = arctan(k_y v_d e_y)) or the Kanayama law (LAW_KANAYAMA; kve and atan_kve
    unused).
    """
    n = v_c.shape[0]
    c1 = gain[0]
    eps1, eps2 = params[1], params[2]
    inv_phi1, inv_phi2 = 1.0 / params[3], 1.0 / params[4]
    max_speed, max_yaw = params[5], params[6]
    min_den = params[7]
    kx, kyk, kth = params[8], params[9], params[10]
    k_y = params[0]
    for i in range(n):
        e_x, e_y, e_th = errors[i], errors[n + i], errors[2 * n + i]
        v_d, w_d = reference[5 * i + 3], reference[5 * i + 4]
        if law == LAW_KANAYAMA:
            v = _clip(v_d * math.cos(e_th) + kx * e_x, max_speed)
            w = _clip(w_d + v_d * (kyk * e_y + kth * math.sin(e_th)), max_yaw)
        else:
            kv = k_y * v_d
            s2 = atan_kve[i] + e_th
            dalpha = kv / (1.0 + kve[i] * kve[i])
            r1 = _clip(e_x * inv_phi1, 1.0) * eps1 + c1 * e_x
            r2 = _clip(s2 * inv_phi2, 1.0) * eps2 + c1 * s2
            den = dalpha * e_x + 1.0
            if den < min_den:
                den = min_den
            w = (dalpha * v_d * math.sin(e_th) + w_d + r2) / den
            w = _clip(w, max_yaw)
            v = _clip(w * e_y + v_d * math.cos(e_th) + r1, max_speed)
        v_c[i] = v
        w_c[i] = w


def position_loop_step(reference, state, gain, params, law, v_c, w_c, errors, kve, atan_kve):
    """One sample of the outer loop: errors (3N,), v_c, w_c (N,) written in place.

    kve and atan_kve are (N,) scratch arrays (no allocation per sample).
    """
    follower_errors_step(reference, state, params, errors, kve)
    if law == LAW_SMC:
        np.arctan(kve, out=atan_kve)
    position_commands_step(reference, gain, params, law, errors, kve, atan_kve, v_c, w_c)
