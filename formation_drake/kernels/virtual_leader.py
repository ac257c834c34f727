"""Compiled reference of the virtual leader's slots while the leader moves (Fig. 3).

The reference is `formation_drake.laws.formation.slot_reference` (Eq. (5)-(6), (10),
SPEC section 4) with the per-slot constants (heading offset, v_d, w_d) precomputed.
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

    The leader pose is `formation_drake.laws.formation.leader_pose` at max(t - init_time,
    0) (Fig. 3, closed-form constant-twist motion); then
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
    for i in range(n):
        out[5 * i] = (p[i] * c + q[i] * -s) + x_L
        out[5 * i + 1] = (p[i] * s + q[i] * c) + y_L
        out[5 * i + 2] = heading_offset[i] + th_L
        out[5 * i + 3] = speed[i]
        out[5 * i + 4] = speed[n + i]
