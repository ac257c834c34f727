"""Position loop (outer loop of Fig. 4): follower errors (Eq. (10)) + kinematic SMC/Kanayama.

Each law is written once, as an elemental function of one robot's numbers
(`follower_errors`, `position_commands`) in operators and numpy ufuncs, so that the same
text runs on scalars inside the compiled loops and on whole robot vectors in plain numpy.
The plain-Python forms (`kernel.py_func`, `position_loop_step(..., compiled=False)`, and
the elemental functions on vectors, as `analysis.numpy_floor` calls them) are the
readable reference. `position_loop_step` is one sample: the
two kernels with numpy's arctan between them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

from formation_drake.kernels._types import I8, RO, RW, VOID, Values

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


def params_vector(config: object) -> np.ndarray:
    """The `params` vector of `position_loop_step` (layout `PARAMS`) from a position-loop
    config (`formation_drake.laws.position_loop.PositionLoopConfig`; docs/controllers.md).

    Args:
        config: lateral_gain, eps [eps1, eps2], phi [phi1, phi2], max_speed,
            max_yaw_rate, min_denominator and kanayama_gains [K_x, K_y, K_theta].
    """
    c = config
    values = {
        "lateral_gain": c.lateral_gain,
        "eps1": c.eps[0],
        "eps2": c.eps[1],
        "phi1": c.phi[0],
        "phi2": c.phi[1],
        "max_speed": c.max_speed,
        "max_yaw_rate": c.max_yaw_rate,
        "min_denominator": c.min_denominator,
        "kanayama_kx": c.kanayama_gains[0],
        "kanayama_ky": c.kanayama_gains[1],
        "kanayama_kth": c.kanayama_gains[2],
    }
    return np.array([float(values[k]) for k in PARAMS])


@register_jitable
def _clip(x, bound):
    # minimum then maximum: a NaN stays NaN.
    return np.maximum(np.minimum(x, bound), -bound)


@register_jitable
def follower_errors(
    x: Values,
    y: Values,
    th: Values,
    x_d: Values,
    y_d: Values,
    th_d: Values,
    v_d: Values,
    k_y: float,
) -> tuple[Values, Values, Values, Values]:
    """(e_x, e_y, e_th, k_y v_d e_y) of robots at (x, y, th) for references (x_d, y_d, th_d).

    Eq. (10): e_x = cos(th) dx + sin(th) dy, e_y = -sin(th) dx + cos(th) dy,
    e_th = wrap(th_d - th) to [-pi, pi), dx = x_d - x, dy = y_d - y. Scalars or
    equal-length vectors.
    """
    dx = x_d - x
    dy = y_d - y
    c = np.cos(th)
    s = np.sin(th)
    e_y = -s * dx + c * dy
    e_th = (th_d - th + math.pi) % (2.0 * math.pi) - math.pi
    return c * dx + s * dy, e_y, e_th, k_y * v_d * e_y


@register_jitable
def command_constants(c1: float, params: np.ndarray) -> tuple[float, ...]:
    """The constants of `position_commands`: C1 and `PARAMS`, the phis inverted."""
    return (
        c1, params[0], params[1], params[2], 1.0 / params[3], 1.0 / params[4], params[5],
        params[6], params[7], params[8], params[9], params[10],
    )  # fmt: skip


@register_jitable
def position_commands(
    e_x: Values,
    e_y: Values,
    e_th: Values,
    v_d: Values,
    w_d: Values,
    kve: Values,
    atan_kve: Values,
    consts: tuple[float, ...],
    law: int,
) -> tuple[Values, Values]:
    """(v_c, w_c) of the outer loop from the follower errors: kinematic SMC or Kanayama.

    Kinematic sliding mode (`law` = LAW_SMC, c1 = C1, atan_kve = arctan(k_y v_d e_y)):
    s1 = e_x, s2 = e_th + atan(k_y v_d e_y), driven by s' = -R(s), R(s) = C1 s +
    eps sat(s/phi) (Yang & Kim 1999 form),

        w_c = [w_d + (d atan/d e_y) v_d sin e_th + R(s2)] / (1 + (d atan/d e_y) e_x)
        v_c = w_c e_y + v_d cos e_th + R(s1)

    with d atan/d e_y = k_y v_d / (1 + (k_y v_d e_y)^2), the denominator kept
    >= min_denominator. Kanayama et al. (1990) (LAW_KANAYAMA; kve, atan_kve unused):
    v_c = v_d cos e_th + K_x e_x, w_c = w_d + v_d (K_y e_y + K_th sin e_th). Both are
    clipped to the speed bounds. Scalars or equal-length vectors; consts from
    `command_constants`.
    """
    c1, k_y, eps1, eps2, inv_phi1, inv_phi2, max_speed, max_yaw, min_den, kx, kyk, kth = consts
    if law == LAW_KANAYAMA:
        v = _clip(v_d * np.cos(e_th) + kx * e_x, max_speed)
        w = _clip(w_d + v_d * (kyk * e_y + kth * np.sin(e_th)), max_yaw)
        return v, w
    kv = k_y * v_d
    s2 = atan_kve + e_th
    dalpha = kv / (1.0 + kve * kve)
    r1 = _clip(e_x * inv_phi1, 1.0) * eps1 + c1 * e_x
    r2 = _clip(s2 * inv_phi2, 1.0) * eps2 + c1 * s2
    den = np.maximum(dalpha * e_x + 1.0, min_den)
    w = _clip((dalpha * v_d * np.sin(e_th) + w_d + r2) / den, max_yaw)
    v = _clip(w * e_y + v_d * np.cos(e_th) + r1, max_speed)
    return v, w


@njit(VOID(RO, RO, RO, RW, RW), cache=True, nogil=True)
def follower_errors_step(reference, state, params, errors, kve):
    """errors = [e_x (N), e_y (N), e_th (N)] and kve = k_y v_d e_y (N,): `follower_errors`.

    The first half of the outer loop (Fig. 4); the caller then takes np.arctan(kve) with
    numpy (numpy's vectorized arctan and the C library's differ in the last bit for some
    arguments, and the reference states were taken with numpy's) and calls
    `position_commands_step`.

    Args:
        reference: (5N,) robot-major [x_d, y_d, theta_d, v_d, w_d].
        state: (5N,) robot-major [x, y, theta, v, w].
        params: (11,) in the order of `PARAMS`.
        errors: (3N,) output; kve: (N,) output.
    """
    n = kve.shape[0]
    k_y = params[0]
    for i in range(n):
        j = 5 * i
        e_x, e_y, e_th, kv = follower_errors(
            state[j], state[j + 1], state[j + 2], reference[j], reference[j + 1],
            reference[j + 2], reference[j + 3], k_y,
        )  # fmt: skip
        errors[i] = e_x
        errors[n + i] = e_y
        errors[2 * n + i] = e_th
        kve[i] = kv


@njit(VOID(RO, RO, RO, I8, RO, RO, RO, RW, RW), cache=True, nogil=True)
def position_commands_step(reference, gain, params, law, errors, kve, atan_kve, v_c, w_c):
    """v_c, w_c (N,) of the outer loop from the errors: `position_commands` (gain = [C1])."""
    n = v_c.shape[0]
    consts = command_constants(gain[0], params)
    for i in range(n):
        v_c[i], w_c[i] = position_commands(
            errors[i], errors[n + i], errors[2 * n + i], reference[5 * i + 3],
            reference[5 * i + 4], kve[i], atan_kve[i], consts, law,
        )  # fmt: skip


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
