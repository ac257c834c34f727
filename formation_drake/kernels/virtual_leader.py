"""Reference of the virtual leader's slots while the leader moves (Fig. 3, Eq. (5)-(6)).

Written once, as `leader_pose` and the elemental `slot_pose` (operators only, so that the
same text runs on one slot inside the compiled loop and on all slots in plain numpy);
the per-slot constants (heading offset, v_d, w_d) are those of
`formation_drake.laws.formation.slot_reference`, computed once by the block.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

from formation_drake.kernels._types import F8, RO, RW, VOID, Values

# Layout of `leader`: start pose, speeds and the start of tracking.
LEADER = ("x0", "y0", "th0", "v_L", "w_L", "init_time")


@register_jitable
def leader_pose(t: float, leader: np.ndarray) -> tuple[float, float, float]:
    """(x_L, y_L, th_L) of the virtual leader at time t (Fig. 3), standing until init_time.

    The closed-form constant-twist motion at tau = max(t - init_time, 0):
    th_L = th0 + w_L tau, and x_L, y_L on the arc of radius v_L / w_L (a line when
    w_L = 0). leader: (6,) in the order of `LEADER`.
    """
    x0, y0, th0, v_L, w_L = leader[0], leader[1], leader[2], leader[3], leader[4]
    tau = t - leader[5]
    if tau < 0.0:
        tau = 0.0
    th_L = th0 + w_L * tau
    if abs(w_L) < 1e-12:
        return x0 + v_L * tau * math.cos(th0), y0 + v_L * tau * math.sin(th0), th_L
    radius = v_L / w_L
    return (
        x0 + radius * (math.sin(th_L) - math.sin(th0)),
        y0 - radius * (math.cos(th_L) - math.cos(th0)),
        th_L,
    )


@register_jitable
def slot_pose(
    p: Values,
    q: Values,
    heading_offset: Values,
    x_L: float,
    y_L: float,
    th_L: float,
    c: float,
    s: float,
) -> tuple[Values, Values, Values]:
    """(x_d, y_d, theta_d) of slots (p forward, q left) of the leader at (x_L, y_L, th_L).

    x_d = x_L + p cos th_L - q sin th_L, y_d = y_L + p sin th_L + q cos th_L,
    theta_d = th_L + heading_offset (Eq. (5)-(6)); c, s = cos th_L, sin th_L. Scalars or
    equal-length vectors.
    """
    return (p * c + q * -s) + x_L, (p * s + q * c) + y_L, heading_offset + th_L


@njit(VOID(F8, RO, RO, RO, RO, RO, RW), cache=True, nogil=True)
def tracking_reference(t, leader, p, q, heading_offset, speed, out):
    """out (5N) robot-major [x_d, y_d, theta_d, v_d, w_d] of the slots (p, q) at time t.

    `leader_pose`, then `slot_pose` per slot; speed = [v_d (N), w_d (N)] (constant per
    slot while the leader moves at constant v_L, w_L).
    """
    x_L, y_L, th_L = leader_pose(t, leader)
    n = p.shape[0]
    c = math.cos(th_L)
    s = math.sin(th_L)
    for i in range(n):
        j = 5 * i
        out[j], out[j + 1], out[j + 2] = slot_pose(
            p[i], q[i], heading_offset[i], x_L, y_L, th_L, c, s
        )
        out[j + 3] = speed[i]
        out[j + 4] = speed[n + i]
