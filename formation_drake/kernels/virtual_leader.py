"""Compiled reference of the virtual leader's slots while the leader moves (Fig. 3).

The reference is `formation_drake.laws.formation.slot_reference` (Eq. (5)-(6), (10),
SPEC section 4) with the per-slot constants (heading offset, v_d, w_d) precomputed.
"""

from __future__ import annotations

import math

from numba import njit

from formation_drake.kernels._types import F8, RO, RW, VOID


@njit(VOID(RO, RO, RO, RO, F8, F8, F8, RW), cache=True, nogil=True)
def tracking_reference(p, q, heading_offset, speed, x_L, y_L, th_L, out):
    """out (5N,) robot-major [x_d, y_d, theta_d, v_d, w_d] of the slots (p, q) of a leader.

    x_d = x_L + p cos th_L - q sin th_L, y_d = y_L + p sin th_L + q cos th_L,
    theta_d = th_L + heading_offset; speed = [v_d (N), w_d (N)] (constant per slot).
    """
    n = p.shape[0]
    c = math.cos(th_L)
    s = math.sin(th_L)
    for i in range(n):
        out[5 * i] = (p[i] * c + q[i] * -s) + x_L
        out[5 * i + 1] = (p[i] * s + q[i] * c) + y_L
        out[5 * i + 2] = heading_offset[i] + th_L
        out[5 * i + 3] = speed[i]
        out[5 * i + 4] = speed[n + i]
