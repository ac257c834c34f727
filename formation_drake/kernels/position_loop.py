"""Position loop (outer loop of Fig. 4): follower errors (Eq. (10)) + kinematic SMC/Kanayama.

Written once, in whole-vector numpy that numba compiles; the plain-Python form
(`kernel.py_func`, `position_loop_step(..., compiled=False)`) is the readable reference
that the tests and `analysis.numpy_floor` run. `position_loop_step` is one sample: the
two kernels with numpy's arctan between them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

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


@register_jitable
def _clip(x, bound):
    # np.minimum then np.maximum: a NaN stays NaN.
    return np.maximum(np.minimum(x, bound), -bound)


@njit(VOID(RO, RO, RO, RW, RW), cache=True, nogil=True)
def follower_errors_step(reference, state, params, errors, kve):
    """errors = [e_x (N), e_y (N), e_th (N)] of Eq. (10), and kve = k_y v_d e_y (N,).

    e_x = cos(th) dx + sin(th) dy, e_y = -sin(th) dx + cos(th) dy,
    e_th = wrap(th_d - th) to [-pi, pi), dx = x_d - x, dy = y_d - y. The first half of
    the outer loop (Fig. 4); the caller then takes np.arctan(kve) with numpy (numpy's
    vectorized arctan and the C library's differ in the last bit for some arguments, and
    the reference states were taken with numpy's) and calls `position_commands_step`.

    Args:
        reference: (5N,) robot-major [x_d, y_d, theta_d, v_d, w_d].
        state: (5N,) robot-major [x, y, theta, v, w].
        params: (11,) in the order of `PARAMS`.
        errors: (3N,) output; kve: (N,) output.
    """
    n = kve.shape[0]
    k_y = params[0]
    th = state[2::5]
    dx = reference[0::5] - state[0::5]
    dy = reference[1::5] - state[1::5]
    c = np.cos(th)
    s = np.sin(th)
    e_y = -s * dx + c * dy
    errors[:n] = c * dx + s * dy
    errors[n : 2 * n] = e_y
    errors[2 * n :] = (reference[2::5] - th + math.pi) % (2.0 * math.pi) - math.pi
    kve[:] = k_y * reference[3::5] * e_y


@njit(VOID(RO, RO, RO, I8, RO, RO, RO, RW, RW), cache=True, nogil=True)
def position_commands_step(reference, gain, params, law, errors, kve, atan_kve, v_c, w_c):
    """v_c, w_c (N,) of the outer loop from the errors: kinematic SMC or Kanayama.

    Kinematic sliding mode (`law` = LAW_SMC, gain = [C1], atan_kve = arctan(k_y v_d e_y)):
    s1 = e_x, s2 = e_th + atan(k_y v_d e_y), driven by s' = -R(s), R(s) = C1 s +
    eps sat(s/phi) (Yang & Kim 1999 form),

        w_c = [w_d + (d atan/d e_y) v_d sin e_th + R(s2)] / (1 + (d atan/d e_y) e_x)
        v_c = w_c e_y + v_d cos e_th + R(s1)

    with d atan/d e_y = k_y v_d / (1 + (k_y v_d e_y)^2), the denominator kept
    >= min_denominator. Kanayama et al. (1990) (LAW_KANAYAMA; kve, atan_kve unused):
    v_c = v_d cos e_th + K_x e_x, w_c = w_d + v_d (K_y e_y + K_th sin e_th). Both are
    clipped to the speed bounds.
    """
    n = v_c.shape[0]
    c1 = gain[0]
    eps1, eps2 = params[1], params[2]
    inv_phi1, inv_phi2 = 1.0 / params[3], 1.0 / params[4]
    max_speed, max_yaw = params[5], params[6]
    min_den = params[7]
    kx, kyk, kth = params[8], params[9], params[10]
    k_y = params[0]
    e_x, e_y, e_th = errors[:n], errors[n : 2 * n], errors[2 * n :]
    v_d, w_d = reference[3::5], reference[4::5]
    if law == LAW_KANAYAMA:
        v = _clip(v_d * np.cos(e_th) + kx * e_x, max_speed)
        w = _clip(w_d + v_d * (kyk * e_y + kth * np.sin(e_th)), max_yaw)
    else:
        kv = k_y * v_d
        s2 = atan_kve + e_th
        dalpha = kv / (1.0 + kve * kve)
        r1 = _clip(e_x * inv_phi1, 1.0) * eps1 + c1 * e_x
        r2 = _clip(s2 * inv_phi2, 1.0) * eps2 + c1 * s2
        den = np.maximum(dalpha * e_x + 1.0, min_den)
        w = _clip((dalpha * v_d * np.sin(e_th) + w_d + r2) / den, max_yaw)
        v = _clip(w * e_y + v_d * np.cos(e_th) + r1, max_speed)
    v_c[:] = v
    w_c[:] = w


def position_loop_step(
    reference: np.ndarray,
    state: np.ndarray,
    gain: np.ndarray,
    params: np.ndarray,
    law: int,
    v_c: np.ndarray,
    w_c: np.ndarray,
    errors: np.ndarray,
    kve: np.ndarray,
    atan_kve: np.ndarray,
    compiled: bool = True,
) -> None:
    """One sample of the outer loop (Fig. 4, Eq. (10)): errors (3N,), v_c, w_c (N,).

    kve and atan_kve are (N,) scratch arrays (no allocation per sample).
    `compiled=False` runs the plain-Python reference.
    """
    errors_step = follower_errors_step if compiled else follower_errors_step.py_func
    commands_step = position_commands_step if compiled else position_commands_step.py_func
    errors_step(reference, state, params, errors, kve)
    if law == LAW_SMC:
        np.arctan(kve, out=atan_kve)
    commands_step(reference, gain, params, law, errors, kve, atan_kve, v_c, w_c)
