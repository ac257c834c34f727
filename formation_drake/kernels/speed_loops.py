"""Speed loops (middle and inner loops of Fig. 4): SMC (Eq. (13)-(16)) and FAGNTSMC.

One kernel call is one sample of a speed-loop block (`formation_drake.systems.speed_loops`,
`formation_drake.systems.fagntsmc_speed_loops`) for all N robots: the command rate by a
(filtered) backward difference, the law, the sliding variable [s, s'] and the block's
memory. Each law is written once, as an elemental function of one robot's numbers
(`command_rate`, `smc_speed_law`, `fagntsmc_speed_law`, `wheel_torques`) in operators
and numpy ufuncs, so that the same text runs on scalars inside the compiled loops and on
whole robot vectors in plain numpy. The plain-Python forms (`kernel.py_func`, and the
elemental functions on vectors, as `analysis.numpy_floor` calls them) are the readable
reference.

Memory layout (the block's discrete state "memory", updated in place):
[previous command (N), filtered command rate (N), previous s (N), extra (k N), started].
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.extending import register_jitable

from formation_drake.kernels._types import I8, RO, RW, VOID, Values

# Layout of `timing` (both loops) and `gains` (FAGNTSMC).
TIMING = ("a", "f", "filter_alpha", "period")
FAGNTSMC_GAINS = ("k1", "g1", "k2", "g2", "lam", "gamma", "eps", "leak", "K_min", "K_max")


@register_jitable
def command_rate(
    cmd: Values, prev_cmd: Values, prev_rate: Values, inv_period: float, alpha: float
) -> Values:
    """cmd' by a backward difference over one period, low-pass filtered by alpha.

    ((cmd - previous cmd) / h - previous rate) alpha + previous rate (alpha = 1: the
    plain backward difference); the first sample of a block takes 0.
    """
    return ((cmd - prev_cmd) * inv_period - prev_rate) * alpha + prev_rate


@register_jitable
def switching(s: Values, phi: float) -> Values:
    """sgn(s) (phi = 0; sgn(0) = 0) or the boundary layer sat(s/phi) (phi > 0)."""
    if phi > 0.0:
        return np.minimum(np.maximum(s / phi, -1.0), 1.0)
    return np.sign(s)


@register_jitable
def smc_speed_law(
    s: Values, x: Values, rate: Values, q: Values, gain: float, phi: float, a: float, f: float
) -> Values:
    """The SMC speed law of one channel, Eq. (13)-(16): the torque u_S (or u_D).

    u = (1/a) [cmd' + f x + C s + q switch(s)], s = cmd - x, so that the nominal channel
    x' = a u - f x obeys the reaching law s' = -C s - q switch(s) of Eq. (15)-(16).
    Scalars or equal-length vectors (q too); gain = C, phi, a, f scalars.
    """
    return (s * gain + rate + x * f + switching(s, phi) * q) / a


@njit(VOID(RO, RO, I8, RO, RO, RO, RW, RW, RW), cache=True, nogil=True)
def smc_speed_loop_step(cmd, state, channel, q, law_params, timing, memory, u, sliding):
    """One sample of the SMC speed loop of one channel for all robots, Eq. (13)-(16).

    Per robot: cmd' by `command_rate` (0 at the first sample), s = cmd - x, u by
    `smc_speed_law`, s' by a backward difference of s (0 at the first sample); the
    memory keeps [cmd, cmd', s].

    Args:
        cmd: (N,) v_c or w_c; state: (5N,) robot-major; channel: 3 (v) or 4 (w).
        q: (N,) switching gains; law_params: (2,) [C, phi]; timing: (4,) `TIMING`.
        memory: (3N + 1,) the block's memory, read and updated in place.
        u: (N,) torque output (u_S or u_D); sliding: (2N,) [s (N), s' (N)] output.
    """
    n = cmd.shape[0]
    gain, phi = law_params[0], law_params[1]
    a, f, alpha = timing[0], timing[1], timing[2]
    inv_h = 1.0 / timing[3]
    started = memory[3 * n] > 0.5
    for i in range(n):
        x = state[5 * i + channel]
        c = cmd[i]
        rate = command_rate(c, memory[i], memory[n + i], inv_h, alpha) if started else 0.0
        s = c - x
        u[i] = smc_speed_law(s, x, rate, q[i], gain, phi, a, f)
        sliding[n + i] = (s - memory[2 * n + i]) * inv_h if started else 0.0
        sliding[i] = s
        memory[i] = c
        memory[n + i] = rate
        memory[2 * n + i] = s
    memory[3 * n] = 1.0


@njit(VOID(RO, RO, I8, RO, RW, RW, RW), cache=True, nogil=True)
def fagntsmc_errors_step(cmd, state, channel, memory, e, abs_E, abs_e):
    """e = cmd - x, |E| and |e| (N,) of the FAGNTSMC loop (its first half).

    The caller raises |E| and |e| to the surface's powers with numpy (numpy's vectorized
    pow and the C library's differ in the last bit for some arguments, and the reference
    states were taken with numpy's) and calls `fagntsmc_speed_loop_step`.
    """
    n = cmd.shape[0]
    for i in range(n):
        d = cmd[i] - state[5 * i + channel]
        e[i] = d
        abs_e[i] = abs(d)
        abs_E[i] = abs(memory[3 * n + i])


@register_jitable
def fagntsmc_speed_law(
    e: Values,
    E: Values,
    K: Values,
    x: Values,
    rate: Values,
    p_E: Values,
    p_e: Values,
    p_E1: Values,
    p_e2: Values,
    gains: np.ndarray,
    a: float,
    f: float,
    h: float,
    limit: float,
) -> tuple[Values, Values, Values, Values]:
    """The FAGNTSMC speed law of one channel: (u, s, next E, next K).

    s = E + k1 |E|^g1 sgn E + k2 |e|^g2 sgn e,
    u = (1/a) [cmd' + f x + (1/(k2 g2)) |e|^(2-g2) sgn e (1 + k1 g1 |E|^(g1-1))
               + K sgn s + lam s],
    E <- E + h e (held where |u| > limit: conditional integration), K <- forward-Euler
    step of K' = gamma |s| sgn(|s| - eps) - leak (K - K_min), projected on
    [K_min, K_max]. Only non-negative powers of |e| and |E| appear, so u is finite at
    e = 0 and E = 0. p_E, p_e, p_E1, p_e2 = |E|^g1, |e|^g2, |E|^(g1-1), |e|^(2-g2).
    Scalars or equal-length vectors; gains: (10,) `FAGNTSMC_GAINS`.
    """
    k1, g1, k2, g2 = gains[0], gains[1], gains[2], gains[3]
    lam, gamma, eps, leak = gains[4], gains[5], gains[6], gains[7]
    k_min, k_max = gains[8], gains[9]
    sg_e = np.sign(e)
    s = p_E * np.sign(E) * k1 + E + p_e * sg_e * k2
    v = ((p_E1 * (k1 * g1) + 1.0) * (p_e2 * sg_e)) * (1.0 / (k2 * g2))
    v = (v + K * np.sign(s) + lam * s + rate + f * x) / a
    E_next = e * h * (np.abs(v) <= limit) + E
    abss = np.abs(s)
    K_next = ((np.sign(abss - eps) * abss * gamma) - leak * (K - k_min)) * h + K
    return v, s, E_next, np.minimum(np.maximum(K_next, k_min), k_max)


@njit(VOID(RO, RO, I8, RO, RO, RO, RO, RW, RW, RW, RW), cache=True, nogil=True)
def fagntsmc_speed_loop_step(
    cmd, state, channel, gains, timing, u_max, powers, memory, k_hat, u, sliding
):
    """One sample of the FAGNTSMC speed loop of one channel: `fagntsmc_speed_law`.

    cmd', s' and the memory [cmd, cmd', s, E] as in `smc_speed_loop_step`.

    Args:
        cmd: (N,); state: (5N,); channel: 3 (v) or 4 (w); gains: (10,) `FAGNTSMC_GAINS`;
        timing: (4,) `TIMING`; u_max: (1,) channel torque limit (inf = none).
        powers: (4N,) [|E|^g1, |e|^g2, |E|^(g1-1), |e|^(2-g2)] from numpy.
        memory: (4N + 1,) [cmd, rate, s, E, started], in place; k_hat: (N,) in place.
        u: (N,) torque output; sliding: (2N,) [s, s'] output.
    """
    n = cmd.shape[0]
    a, f, alpha, h = timing[0], timing[1], timing[2], timing[3]
    inv_h = 1.0 / h
    limit = u_max[0]
    started = memory[4 * n] > 0.5
    for i in range(n):
        x = state[5 * i + channel]
        c = cmd[i]
        rate = command_rate(c, memory[i], memory[n + i], inv_h, alpha) if started else 0.0
        v, s, E_next, K_next = fagntsmc_speed_law(
            c - x, memory[3 * n + i], k_hat[i], x, rate, powers[i], powers[n + i],
            powers[2 * n + i], powers[3 * n + i], gains, a, f, h, limit,
        )  # fmt: skip
        u[i] = v
        memory[3 * n + i] = E_next
        k_hat[i] = K_next
        sliding[n + i] = (s - memory[2 * n + i]) * inv_h if started else 0.0
        sliding[i] = s
        memory[i] = c
        memory[n + i] = rate
        memory[2 * n + i] = s
    memory[4 * n] = 1.0


def fagntsmc_sample(
    cmd: np.ndarray,
    state: np.ndarray,
    channel: int,
    gains: np.ndarray,
    timing: np.ndarray,
    u_max: np.ndarray,
    memory: np.ndarray,
    k_hat: np.ndarray,
    u: np.ndarray,
    sliding: np.ndarray,
    scratch: np.ndarray,
    powers: np.ndarray,
    compiled: bool = True,
) -> None:
    """One FAGNTSMC sample: the two kernels with numpy's powers between them.

    Arguments as `fagntsmc_speed_loop_step`; scratch: (3N,) [e, |E|, |e|]; powers: (4N,);
    both preallocated by the caller. `compiled=False` runs the plain-Python reference.
    """
    n = cmd.shape[0]
    errors_step = fagntsmc_errors_step if compiled else fagntsmc_errors_step.py_func
    law_step = fagntsmc_speed_loop_step if compiled else fagntsmc_speed_loop_step.py_func
    e, abs_E, abs_e = scratch[:n], scratch[n : 2 * n], scratch[2 * n :]
    errors_step(cmd, state, channel, memory, e, abs_E, abs_e)
    g1, g2 = gains[1], gains[3]
    np.power(abs_E, g1, out=powers[:n])
    np.power(abs_e, g2, out=powers[n : 2 * n])
    np.power(abs_E, g1 - 1.0, out=powers[2 * n : 3 * n])
    np.power(abs_e, 2.0 - g2, out=powers[3 * n :])
    law_step(cmd, state, channel, gains, timing, u_max, powers, memory, k_hat, u, sliding)


@register_jitable
def wheel_torques(u_S: Values, u_D: Values) -> tuple[Values, Values]:
    """(u_R, u_L) = ((u_S + u_D)/2, (u_S - u_D)/2): the last step of Eq. (16)."""
    return (u_S + u_D) * 0.5, (u_S - u_D) * 0.5


@njit(VOID(RO, RO, RW), cache=True, nogil=True)
def mix_wheel_torques(u_S, u_D, out):
    """Robot-major wheel torques [u_R0, u_L0, u_R1, ...] (2N,) from u_S, u_D: `wheel_torques`."""
    for i in range(u_S.shape[0]):
        out[2 * i], out[2 * i + 1] = wheel_torques(u_S[i], u_D[i])
