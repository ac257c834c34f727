"""Reference of the virtual leader's slots while the leader moves (Fig. 3, Eq. (5)-(6)).

Written once, in whole-vector numpy that numba compiles (`tracking_reference.py_func` is
the readable reference); the per-slot constants (heading offset, v_d, w_d) are those of
`formation_drake.laws.formation.slot_reference`, computed once by the block.
"""

from __future__ import annotations

import math

from numba import njit

from formation_drake.kernels._types import F8, RO, RW, VOID

# Layout of `leader`: start pose, speeds and the start of tracking.
LEADER = ("x0", "y0", "th0", "v_L", "w_L", "init_time")


@njit(VOID(F8, RO, RO, RO, RO, RO, RW), cache=True, nogil=True)
def tracking_reference(t, leader, p, q, heading_offset, speed, out):
    """out (5N,) robot-major [x_d, y_d, theta_d, v_d, w_d] of the slots (p, q) at time t.

    The leader pose is the closed-form constant-twist motion of Fig. 3 at
    tau = max(t - init_time, 0): th_L = th0 + w_L tau, and x_L, y_L on the arc of radius
    v_L / w_L (a line when w_L = 0); then
    x_d = x_L + p cos th_L - q sin th_L, y_d = y_L + p sin th_L + q cos th_L,
    theta_d = th_L + heading_offset; speed = [v_d (N), w_d (N)] (constant per slot).
    """
    x0, y0, th0, v_L, w_L = leader[0], leader[1], leader[2], leader[3], leader[4]
    tau = t - leader[5]
    if tau < 0.0:
        tau = 0.0
    th_L = th0 + w_L * tau
    if abs(w_L) < 1e-12:
        x_L = x0 + v_L * tau * math.cos(th0)
        y_L = y0 + v_L * tau * math.sin(th0)
    else:
        radius = v_L / w_L
        x_L = x0 + radius * (math.sin(th_L) - math.sin(th0))
        y_L = y0 - radius * (math.cos(th_L) - math.cos(th0))
    n = p.shape[0]
    c = math.cos(th_L)
    s = math.sin(th_L)
    out[0::5] = (p * c + q * -s) + x_L
    out[1::5] = (p * s + q * c) + y_L
    out[2::5] = heading_offset + th_L
    out[3::5] = speed[:n]
    out[4::5] = speed[n:]
