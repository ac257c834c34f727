"""Compiled nearest neighbour of every robot at every logged sample, by a cell list.

The question of the run's safety summary and its minimum robot distance
(`formation_drake.evaluation.safety.nearest_neighbours`, docs/safety.md "Robot separation"): for
each sample k and robot i, the distance to the nearest other robot and its index. A k-d
tree per sample costs a tree build and N queries from Python (1.1 s at N = 1000 and
1500 samples); here each sample's robots are sorted into a uniform grid of square cells
and each robot searches the rings of cells around its own, outwards, until no farther
ring can hold a closer robot. Cost O(N) per sample for robots spread over the plane,
O(T N) for the run.

The distance is ``sqrt(dx * dx + dy * dy)``, with dx, dy the differences of the
coordinates, in this order, as scipy's k-d tree computes it, so the numbers are those of
`scipy.spatial.cKDTree.query` to the last digit (tests/test_safety.py). Among robots at
exactly the same distance the one of smallest index is taken.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from formation_drake.kernels._types import I8, RO3, RW2, VOID

I8_2W = I8[:, ::1]

# Cells per robot of the grid (about one robot in every few cells when they are spread).
CELLS_PER_ROBOT = 8.0


@njit(cache=True, nogil=True)
def _scan(c, i, xi, yi, px, py, order, start, best, bj):
    """The closest of robot i's candidates in cell c against (best squared distance, bj)."""
    for m in range(start[c], start[c + 1]):
        j = order[m]
        if j != i:
            dx = xi - px[j]
            dy = yi - py[j]
            d2 = dx * dx + dy * dy
            if d2 < best or (d2 == best and j < bj):
                best = d2
                bj = j
    return best, bj


@njit(cache=True, nogil=True)
def _frame(px, py, order, start, count, dist, other, k):
    """Nearest neighbours of one sample's robots (px, py) into dist[k], other[k]."""
    n = px.size
    xmin = px.min()
    xmax = px.max()
    ymin = py.min()
    ymax = py.max()
    wx = xmax - xmin
    wy = ymax - ymin
    # Square cells: about CELLS_PER_ROBOT cells per robot over the bounding box; a row
    # (or a point) of robots gets cells of its length / N.
    area = wx * wy
    h = math.sqrt(area / (CELLS_PER_ROBOT * n)) if area > 0.0 else 0.0
    h = max(h, max(wx, wy) / n)
    if not h > 0.0:  # every robot at one point
        for i in range(n):
            dist[k, i] = 0.0
            other[k, i] = 1 if i == 0 else 0
        return
    nx = int(wx / h) + 1
    ny = int(wy / h) + 1
    cells = nx * ny
    if start.size < cells + 1:
        raise ValueError("cell list: grid larger than its buffer")
    for c in range(cells + 1):
        start[c] = 0
    cx = np.empty(n, dtype=np.int64)
    cy = np.empty(n, dtype=np.int64)
    for i in range(n):
        a = min(int((px[i] - xmin) / h), nx - 1)
        b = min(int((py[i] - ymin) / h), ny - 1)
        cx[i] = a
        cy[i] = b
        start[b * nx + a + 1] += 1
    for c in range(cells):
        start[c + 1] += start[c]
    for c in range(cells):
        count[c] = start[c]
    for i in range(n):  # robots of a cell in increasing index
        c = cy[i] * nx + cx[i]
        order[count[c]] = i
        count[c] += 1
    for i in range(n):
        xi = px[i]
        yi = py[i]
        best = np.inf
        bj = -1
        r = 0
        while True:
            a0 = cx[i] - r
            a1 = cx[i] + r
            b0 = cy[i] - r
            b1 = cy[i] + r
            if a0 < 0 and b0 < 0 and a1 >= nx and b1 >= ny:
                break  # ring r lies outside the grid: every robot has been seen
            for b in range(max(b0, 0), min(b1, ny - 1) + 1):
                if b == b0 or b == b1:  # the ring's first and last row: every column
                    for a in range(max(a0, 0), min(a1, nx - 1) + 1):
                        best, bj = _scan(b * nx + a, i, xi, yi, px, py, order, start, best, bj)
                else:  # the rows between: the ring's first and last column
                    if a0 >= 0:
                        best, bj = _scan(b * nx + a0, i, xi, yi, px, py, order, start, best, bj)
                    if a1 < nx:
                        best, bj = _scan(b * nx + a1, i, xi, yi, px, py, order, start, best, bj)
            # Any robot beyond ring r is at least r * h away in x or y (less a margin for
            # the rounding of the cell index): stop when the best is strictly closer.
            reach = (r - 1e-6) * h
            if r > 0 and best < reach * reach:
                break
            r += 1
        dist[k, i] = math.sqrt(best)
        other[k, i] = bj


@njit(VOID(RO3, RW2, I8_2W), cache=True, nogil=True)
def nearest_neighbours_into(xy, dist, other):
    """dist[k, i], other[k, i]: distance to robot i's nearest other robot at sample k.

    Args:
        xy: (T, N, 2) finite robot centres [m], N >= 2.
        dist: (T, N) output distances [m].
        other: (T, N) output indices of those neighbours.
    """
    T = xy.shape[0]
    n = xy.shape[1]
    cap = int(CELLS_PER_ROBOT * n) + 2 * n + 8
    order = np.empty(n, dtype=np.int64)
    start = np.empty(cap * 2 + 1, dtype=np.int64)
    count = np.empty(cap * 2 + 1, dtype=np.int64)
    px = np.empty(n)
    py = np.empty(n)
    for k in range(T):
        for i in range(n):
            px[i] = xy[k, i, 0]
            py[i] = xy[k, i, 1]
        _frame(px, py, order, start, count, dist, other, k)
