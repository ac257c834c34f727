"""Compiled reference on the allocated initialization paths (Sec. 3.1, Eq. (2), (3)).

The reference is `formation_drake.allocation.path_point`; `path_point` below has its
signature and returns the same numbers, `path_point_into` writes the virtual leader's
(5N,) reference in place (the hot path while t < init_time).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from formation_drake.kernels._types import F8, I8_2, RO, RO2, RO3, RW, VOID

ARC = 1


@njit(
    VOID(F8, RO, RO, RO, RO2, RO2, I8_2, RO3, RO3, RO2, RO2, RO2, RO, RW), cache=True, nogil=True
)
def path_point_step(
    t,
    speeds,
    lengths,
    arrival_times,
    targets,
    s0,
    kind,
    origin,
    direction,
    heading0,
    radius,
    turn,
    final_heading,
    out,
):
    """out (5N,) robot-major [x, y, heading, speed, yaw_rate] on the paths at time t.

    Arguments are the fields of `Allocation` and its `PathGeometry` (see there).
    """
    n = speeds.shape[0]
    pieces = s0.shape[1]
    if t < 0.0:
        t = 0.0
    two_pi = 2.0 * math.pi
    for i in range(n):
        v = speeds[i]
        s = v * t
        if lengths[i] < s:
            s = lengths[i]
        k = -1
        for j in range(pieces):
            if s0[i, j] <= s:
                k += 1
        if t >= arrival_times[i]:
            out[5 * i] = targets[i, 0]
            out[5 * i + 1] = targets[i, 1]
            out[5 * i + 2] = final_heading[i]
            out[5 * i + 3] = 0.0
            out[5 * i + 4] = 0.0
            continue
        ds = s - s0[i, k]
        h0 = heading0[i, k]
        if kind[i, k] == ARC:
            r = radius[i, k]
            tr = turn[i, k]
            phi = h0 + tr * ds / r
            out[5 * i] = origin[i, k, 0] + r * math.cos(phi)
            out[5 * i + 1] = origin[i, k, 1] + r * math.sin(phi)
            out[5 * i + 2] = (phi + tr * (math.pi / 2.0) + math.pi) % two_pi - math.pi
            out[5 * i + 4] = tr * v / r
        else:
            out[5 * i] = origin[i, k, 0] + ds * direction[i, k, 0]
            out[5 * i + 1] = origin[i, k, 1] + ds * direction[i, k, 1]
            out[5 * i + 2] = h0
            out[5 * i + 4] = 0.0
        out[5 * i + 3] = v


def path_arrays(allocation) -> tuple:
    """The arguments of `path_point_step` after t, as C-contiguous arrays of `allocation`."""
    g = allocation.geometry

    def c(a, dtype=np.float64):
        return np.ascontiguousarray(a, dtype=dtype)

    return (
        c(allocation.speeds),
        c(allocation.path_lengths),
        c(allocation.arrival_times),
        c(allocation.targets_assigned),
        c(g.s0),
        c(g.kind, np.int8),
        c(g.origin),
        c(g.direction),
        c(g.heading0),
        c(g.radius),
        c(g.turn),
        c(g.final_heading),
    )


def path_point_into(arrays: tuple, t: float, out: np.ndarray) -> None:
    """Write the (5N,) reference at time t into `out`; `arrays` from `path_arrays`."""
    path_point_step(float(t), *arrays, out)


def path_point(allocation, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`formation_drake.allocation.path_point` compiled: (xy (N, 2), heading, speed, yaw)."""
    out = np.empty(5 * allocation.speeds.shape[0])
    path_point_into(path_arrays(allocation), t, out)
    r = out.reshape(-1, 5)
    return r[:, 0:2].copy(), r[:, 2].copy(), r[:, 3].copy(), r[:, 4].copy()
