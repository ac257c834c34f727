"""Compiled speed loops (middle and inner loops of Fig. 4): SMC and FAGNTSMC.

One call is one sample of `formation_drake.systems.sampled_speed_loop.SampledSpeedLoop`
for all N robots: the command rate by a (filtered) backward difference, the law, the
sliding variable [s, s'] and the block's memory. The references are
`formation_drake.laws.speed_loops.smc_speed_law` (Eq. (13)-(16)) and
`formation_drake.laws.fagntsmc.fagntsmc_step` (SPEC section 7); same operations in the
same order, one robot at a time.

Memory layout (the block's discrete state "memory", updated in place):
[previous command (N), filtered command rate (N), previous s (N), extra (k N), started].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from formation_drake.kernels._types import I8, RO, RW, VOID

# Layout of `timing` (both loops) and `gains` (FAGNTSMC).
TIMING = ("a", "f", "filter_alpha", "period")
FAGNTSMC_GAINS = ("k1", "g1", "k2", "g2", "lam", "gamma", "eps", "leak", "K_min", "K_max")


@njit(cache=True, inline="always")
def _sign(x: float) -> float:
    # np.sign: sgn(0) = 0, NaN stays NaN.
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x


@njit(cache=True, inline="always")
def _rate(cmd: float, prev: float, prev_rate: float, inv_period: float, alpha: float) -> float:
    # ((cmd - prev) / h - rate) alpha + rate, in the numpy wrapper's order.
    return ((cmd - prev) * inv_period - prev_rate) * alpha + prev_rate


@njit(VOID(RO, RO, I8, RO, RO, RO, RW, RW, RW), cache=True, nogil=True)
def smc_speed_loop_step(cmd, state, channel, q, law_params, timing, memory, u, sliding):
    """One sample of the SMC speed loop of one channel (Eq. (13)-(16), SPEC section 5).

    u = (1/a) [cmd' + f x + C s + q switch(s)], s = cmd - x, switch = sgn (phi = 0) or
    sat(s/phi) (phi > 0).

    Args:
        cmd: (N,) v_c or w_c; state: (5N,) robot-major; channel: 3 (v) or 4 (w).
        q: (N,) switching gains; law_params: (2,) [C, phi]; timing: (4,) `TIMING`.
        memory: (3N + 1,) the block's memory, read and updated in place.
        u: (N,) torque output; sliding: (2N,) [s (N), s' (N)] output.
    """
    n = cmd.shape[0]
    gain, phi = law_params[0], law_params[1]
    a, f, alpha = timing[0], timing[1], timing[2]
    inv_h = 1.0 / timing[3]
    started = memory[3 * n] > 0.5
    for i in range(n):
        x = state[5 * i + channel]
        c = cmd[i]
        rate = _rate(c, memory[i], memory[n + i], inv_h, alpha) if started else 0.0
        s = c - x
        if phi > 0.0:
            sw = s / phi
            if sw < -1.0:
                sw = -1.0
            elif sw > 1.0:
                sw = 1.0
        else:
            sw = _sign(s)
        u[i] = (s * gain + rate + x * f + sw * q[i]) / a
        sliding[n + i] = (s - memory[2 * n + i]) * inv_h if started else 0.0
        sliding[i] = s
        memory[i] = c
        memory[n + i] = rate
        memory[2 * n + i] = s
    memory[3 * n] = 1.0


@njit(VOID(RO, RO, I8, RO, RW, RW, RW), cache=True, nogil=True)
def fagntsmc_errors_step(cmd, state, channel, memory, e, abs_E, abs_e):
    """e = cmd - x, |E| and |e| (N,) of the FAGNTSMC loop (its first half).

    The caller raises |E| and |e| to the surface's powers with numpy (the same np.power
    as `formation_drake.laws.fagntsmc`: numpy's vectorized pow and the C library's differ
    in the last bit for some arguments) and calls `fagntsmc_speed_loop_step`.
    """
    n = cmd.shape[0]
    for i in range(n):
        d = cmd[i] - state[5 * i + channel]
        e[i] = d
        abs_e[i] = abs(d)
        abs_E[i] = abs(memory[3 * n + i])


@njit(VOID(RO, RO, I8, RO, RO, RO, RO, RW, RW, RW, RW), cache=True, nogil=True)
def fagntsmc_speed_loop_step(
    cmd, state, channel, gains, timing, u_max, powers, memory, k_hat, u, sliding
):
    """One sample of the FAGNTSMC speed loop of one channel (SPEC section 7).

    s = E + k1 |E|^g1 sgn E + k2 |e|^g2 sgn e,
    u = (1/a) [cmd' + f x + (1/(k2 g2)) |e|^(2-g2) sgn e (1 + k1 g1 |E|^(g1-1))
               + K sgn s + lam s],
    E <- E + h e (held where |u| > u_max), K <- projected Euler step of the adaptation.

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
    limited = limit < math.inf
    k1g1 = k1 * g1
    inv_k2g2 = 1.0 / (k2 * g2)
    started = memory[4 * n] > 0.5
    for i in range(n):
        x = state[5 * i + channel]
        c = cmd[i]
        rate = _rate(c, memory[i], memory[n + i], inv_h, alpha) if started else 0.0
        e = c - x
        E = memory[3 * n + i]
        K = k_hat[i]
        sg_E = _sign(E)
        sg_e = _sign(e)
        s = powers[i] * sg_E * k1 + E + powers[n + i] * sg_e * k2
        v = ((powers[2 * n + i] * k1g1 + 1.0) * (powers[3 * n + i] * sg_e)) * inv_k2g2
        v = (v + K * _sign(s) + lam * s + rate + f * x) / a
        u[i] = v
        step = e * h
        if limited and abs(v) > limit:
            step = 0.0
        memory[3 * n + i] = step + E
        abss = abs(s)
        dK = ((_sign(abss - eps) * abss * gamma) - leak * (K - k_min)) * h + K
        if dK < k_min:
            dK = k_min
        if dK > k_max:
            dK = k_max
        k_hat[i] = dK
        sliding[n + i] = (s - memory[2 * n + i]) * inv_h if started else 0.0
        sliding[i] = s
        memory[i] = c
        memory[n + i] = rate
        memory[2 * n + i] = s
    memory[4 * n] = 1.0


def fagntsmc_sample(
    cmd, state, channel, gains, timing, u_max, memory, k_hat, u, sliding, scratch, powers
):
    """One FAGNTSMC sample: the two kernels with numpy's powers between them.

    scratch: (3N,) [e, |E|, |e|]; powers: (4N,); both preallocated by the caller.
    """
    n = cmd.shape[0]
    e, abs_E, abs_e = scratch[:n], scratch[n : 2 * n], scratch[2 * n :]
    fagntsmc_errors_step(cmd, state, channel, memory, e, abs_E, abs_e)
    g1, g2 = gains[1], gains[3]
    np.power(abs_E, g1, out=powers[:n])
    np.power(abs_e, g2, out=powers[n : 2 * n])
    np.power(abs_E, g1 - 1.0, out=powers[2 * n : 3 * n])
    np.power(abs_e, 2.0 - g2, out=powers[3 * n :])
    fagntsmc_speed_loop_step(
        cmd, state, channel, gains, timing, u_max, powers, memory, k_hat, u, sliding
    )
