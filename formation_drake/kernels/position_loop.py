"""Compiled position loop (outer loop of Fig. 4): follower errors + kinematic SMC/Kanayama.

The reference is `formation_drake.laws.formation.follower_errors` (Eq. (10)) followed by
`formation_drake.laws.position_loop.kinematic_smc` or `kanayama`; the operations below
are the same, in the same order, one robot at a time.
"""

from __future__ import annotations

import math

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


@njit(VOID(RO, RO, RO, RO, I8, RW, RW, RW), cache=True, nogil=True)
def position_loop_step(reference, state, gain, params, law, v_c, w_c, errors):
    """v_c, w_c (N,) and errors [e_x (N), e_y (N), e_th (N)] of the outer loop (Fig. 4).

    Eq. (10) follower-frame errors, then the kinematic sliding-mode law of SPEC section 5
    (`law` = LAW_SMC, gain = [C1]) or the Kanayama law (LAW_KANAYAMA).

    Args:
        reference: (5N,) robot-major [x_d, y_d, theta_d, v_d, w_d].
        state: (5N,) robot-major [x, y, theta, v, w].
        gain: (1,) C1 (a numeric parameter of the block).
        params: (11,) in the order of `PARAMS`.
        law: LAW_SMC or LAW_KANAYAMA.
        v_c, w_c, errors: outputs, written in place.
    """
    n = v_c.shape[0]
    c1 = gain[0]
    k_y = params[0]
    eps1, eps2 = params[1], params[2]
    inv_phi1, inv_phi2 = 1.0 / params[3], 1.0 / params[4]
    max_speed, max_yaw = params[5], params[6]
    min_den = params[7]
    kx, kyk, kth = params[8], params[9], params[10]
    two_pi = 2.0 * math.pi
    for i in range(n):
        x, y, th = state[5 * i], state[5 * i + 1], state[5 * i + 2]
        x_d, y_d, th_d = reference[5 * i], reference[5 * i + 1], reference[5 * i + 2]
        v_d, w_d = reference[5 * i + 3], reference[5 * i + 4]
        dx = x_d - x
        dy = y_d - y
        c = math.cos(th)
        s = math.sin(th)
        e_x = c * dx + s * dy
        e_y = -s * dx + c * dy
        e_th = (th_d - th + math.pi) % two_pi - math.pi
        errors[i] = e_x
        errors[n + i] = e_y
        errors[2 * n + i] = e_th
        if law == LAW_KANAYAMA:
            v = _clip(v_d * math.cos(e_th) + kx * e_x, max_speed)
            w = _clip(w_d + v_d * (kyk * e_y + kth * math.sin(e_th)), max_yaw)
        else:
            kv = k_y * v_d
            kve = kv * e_y
            s2 = math.atan(kve) + e_th
            dalpha = kv / (1.0 + kve * kve)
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
