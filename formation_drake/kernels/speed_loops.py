"""Speed loops (middle and inner loops of Fig. 4): SMC (Eq. (13)-(16)) and FAGNTSMC.

One call is one sample of a speed-loop block (`formation_drake.systems.speed_loops`,
`formation_drake.systems.fagntsmc_speed_loops`) for all N robots: the command rate by a
(filtered) backward difference, the law, the sliding variable [s, s'] and the block's
memory. Each law is written once, in whole-vector numpy that numba compiles; the
plain-Python form (`kernel.py_func`) is the readable reference that the tests and
`analysis.numpy_floor` run. `command_rate` and `remember` are shared by both loops.

Memory layout (the block's discrete state "memory", updated in place):
[previous command (N), filtered command rate (N), previous s (N), extra (k N), started].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

from formation_drake.kernels._types import I8, RO, RW, VOID

# Layout of `timing` (both loops) and `gains` (FAGNTSMC).
TIMING = ("a", "f", "filter_alpha", "period")
FAGNTSMC_GAINS = ("k1", "g1", "k2", "g2", "lam", "gamma", "eps", "leak", "K_min", "K_max")


@register_jitable
def command_rate(cmd, memory, inv_period, alpha, started):
    """cmd' (N,) by a backward difference over one period, low-pass filtered by alpha.

    ((cmd - previous cmd) / h - previous rate) alpha + previous rate; 0 at the first
    sample. `memory` starts with [previous cmd (N), previous rate (N)].
    """
    n = cmd.shape[0]
    if started:
        return ((cmd - memory[:n]) * inv_period - memory[n : 2 * n]) * alpha + memory[n : 2 * n]
    return np.zeros(n)


@register_jitable
def remember(memory, cmd, rate, s, sliding, inv_period, started):
    """Write the outputs [s, s'] and the memory [cmd, rate, s, ..., started = 1].

    s' is the backward difference of s over one period (0 at the first sample).
    """
    n = cmd.shape[0]
    if started:
        sliding[n:] = (s - memory[2 * n : 3 * n]) * inv_period
    else:
        sliding[n:] = 0.0
    sliding[:n] = s
    memory[:n] = cmd
    memory[n : 2 * n] = rate
    memory[2 * n : 3 * n] = s
    memory[memory.shape[0] - 1] = 1.0


@njit(VOID(RO, RO, I8, RO, RO, RO, RW, RW, RW), cache=True, nogil=True)
def smc_speed_loop_step(cmd, state, channel, q, law_params, timing, memory, u, sliding):
    """One sample of the SMC speed loop of one channel for all robots, Eq. (13)-(16).

    s = cmd - x, u = (1/a) [cmd' + f x + C s + q switch(s)], so that the nominal channel
    x' = a u - f x obeys the reaching law s' = -C s - q switch(s) of Eq. (15)-(16);
    switch = sgn (phi = 0: ``smc``, ``fsmc``; sgn(0) = 0) or sat(s/phi) (phi > 0:
    ``smc_sat``). cmd' by `command_rate`.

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
    x = state[channel::5]
    rate = command_rate(cmd, memory, inv_h, alpha, started)
    s = cmd - x
    if phi > 0.0:
        sw = np.minimum(np.maximum(s / phi, -1.0), 1.0)
    else:
        sw = np.sign(s)
    u[:] = (s * gain + rate + x * f + sw * q) / a
    remember(memory, cmd, rate, s, sliding, inv_h, started)


@njit(VOID(RO, RO, I8, RO, RW, RW, RW), cache=True, nogil=True)
def fagntsmc_errors_step(cmd, state, channel, memory, e, abs_E, abs_e):
    """e = cmd - x, |E| and |e| (N,) of the FAGNTSMC loop (its first half).

    The caller raises |E| and |e| to the surface's powers with numpy (numpy's vectorized
    pow and the C library's differ in the last bit for some arguments, and the reference
    states were taken with numpy's) and calls `fagntsmc_speed_loop_step`.
    """
    n = cmd.shape[0]
    e[:] = cmd - state[channel::5]
    abs_e[:] = np.abs(e)
    abs_E[:] = np.abs(memory[3 * n : 4 * n])


@njit(VOID(RO, RO, I8, RO, RO, RO, RO, RW, RW, RW, RW), cache=True, nogil=True)
def fagntsmc_speed_loop_step(
    cmd, state, channel, gains, timing, u_max, powers, memory, k_hat, u, sliding
):
    """One sample of the FAGNTSMC speed loop of one channel (the comparison controller).

    s = E + k1 |E|^g1 sgn E + k2 |e|^g2 sgn e,
    u = (1/a) [cmd' + f x + (1/(k2 g2)) |e|^(2-g2) sgn e (1 + k1 g1 |E|^(g1-1))
               + K sgn s + lam s],
    E <- E + h e (held where |u| > u_max: conditional integration), K <- forward-Euler
    step of K' = gamma |s| sgn(|s| - eps) - leak (K - K_min), projected on
    [K_min, K_max]. Only non-negative powers of |e| and |E| appear, so u is finite at
    e = 0 and E = 0.

    Args:
        cmd: (N,); state: (5N,); channel: 3 (v) or 4 (w); gains: (10,) `FAGNTSMC_GAINS`;
        timing: (4,) `TIMING`; u_max: (1,) channel torque limit (inf = none).
        powers: (4N,) [|E|^g1, |e|^g2, |E|^(g1-1), |e|^(2-g2)] from numpy.
        memory: (4N + 1,) [cmd, rate, s, E, started], in place; k_hat: (N,) in place.
        u: (N,) torque output; sliding: (2N,) [s, s'] output.
    """
    n = cmd.shape[0]
    k1, g1, k2, g2 = gains[0], gains[1], gains[2], gains[3]
    lam, gamma, eps, leak = gains[4], gains[5], gains[6], gains[7]
    k_min, k_max = gains[8], gains[9]
    a, f, alpha, h = timing[0], timing[1], timing[2], timing[3]
    inv_h = 1.0 / h
    limit = u_max[0]
    k1g1 = k1 * g1
    inv_k2g2 = 1.0 / (k2 * g2)
    started = memory[4 * n] > 0.5
    x = state[channel::5]
    rate = command_rate(cmd, memory, inv_h, alpha, started)
    e = cmd - x
    E = memory[3 * n : 4 * n]
    sg_e = np.sign(e)
    s = powers[:n] * np.sign(E) * k1 + E + powers[n : 2 * n] * sg_e * k2
    v = ((powers[2 * n : 3 * n] * k1g1 + 1.0) * (powers[3 * n :] * sg_e)) * inv_k2g2
    v = (v + k_hat * np.sign(s) + lam * s + rate + f * x) / a
    u[:] = v
    step = e * h
    if limit < math.inf:
        step[np.abs(v) > limit] = 0.0
    memory[3 * n : 4 * n] = step + E
    abss = np.abs(s)
    k_next = ((np.sign(abss - eps) * abss * gamma) - leak * (k_hat - k_min)) * h + k_hat
    k_hat[:] = np.minimum(np.maximum(k_next, k_min), k_max)
    remember(memory, cmd, rate, s, sliding, inv_h, started)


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


@njit(VOID(RO, RO, RW), cache=True, nogil=True)
def mix_wheel_torques(u_S, u_D, out):
    """Wheel torques from sum and difference, the last step of Eq. (16).

    u_R = (u_S + u_D)/2, u_L = (u_S - u_D)/2, written robot-major into `out` (2N,):
    [u_R0, u_L0, u_R1, u_L1, ...].
    """
    out[0::2] = (u_S + u_D) * 0.5
    out[1::2] = (u_S - u_D) * 0.5
