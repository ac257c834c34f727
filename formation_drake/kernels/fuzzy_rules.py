"""Compiled fuzzy gain scheduler (q(t) of Eq. (16), Fig. 6) on its lookup table.

The reference is `formation_drake.laws.fuzzy_rules.FuzzyGainSchedule.__call__` followed by the
map q = q_min + (q_max - q_min) y of `formation_drake.systems.fuzzy_gain_scheduler`:
np.interp on |s| (one input) or the bilinear table read of `_bilinear` (two inputs).
"""

from __future__ import annotations

from numba import njit

from formation_drake.kernels._types import RO, RO2, RW, VOID


@njit(cache=True, inline="always")
def _interp(x: float, xp, fp) -> float:
    """np.interp(x, xp, fp) for increasing xp, numpy's algorithm (edge values outside).

    The cell j with xp[j] <= x < xp[j + 1] is guessed from the (nearly uniform) grid
    spacing and then corrected, so it is the cell numpy's binary search finds.
    """
    m = xp.shape[0]
    if x < xp[0]:
        return fp[0]
    if x >= xp[m - 1]:
        return fp[m - 1]
    j = int((x - xp[0]) * ((m - 1) / (xp[m - 1] - xp[0])))
    if j > m - 2:
        j = m - 2
    while j > 0 and xp[j] > x:
        j -= 1
    while j < m - 2 and xp[j + 1] <= x:
        j += 1
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


@njit(VOID(RO, RO, RO, RO, RO, RO, RO, RW, RW), cache=True, nogil=True)
def one_input_gains(s_v, s_w, grid_v, table_v, grid_w, table_w, bounds, q_v, q_w):
    """q_v, q_w (N,) from the sliding variables [s (N), s' (N)] of both loops (1 input).

    q = lo + (hi - lo) interp(|s|, grid, table), bounds = [lo_v, hi_v, lo_w, hi_w].
    """
    n = q_v.shape[0]
    lo_v, hi_v, lo_w, hi_w = bounds[0], bounds[1], bounds[2], bounds[3]
    for i in range(n):
        q_v[i] = lo_v + (hi_v - lo_v) * _interp(abs(s_v[i]), grid_v, table_v)
        q_w[i] = lo_w + (hi_w - lo_w) * _interp(abs(s_w[i]), grid_w, table_w)


@njit(cache=True, inline="always")
def _bilinear(s: float, sdot: float, cells, consts) -> float:
    # consts = [k1, o1, k2, o2, n1, n2] (FuzzyGainSchedule._k1, _o1, _k2, _o2, _shape).
    k1, o1, k2, o2 = consts[0], consts[1], consts[2], consts[3]
    n1, n2 = consts[4], consts[5]
    u1 = abs(s) * k1
    if o1 != 0.0:
        u1 += o1
        if u1 < 0.0:
            u1 = 0.0
    u2 = s * sdot * k2 + o2
    if u1 > n1 - 1.0:
        u1 = n1 - 1.0
    if u2 > n2 - 1.0:
        u2 = n2 - 1.0
    if u2 < 0.0:
        u2 = 0.0
    i1 = int(u1)
    i2 = int(u2)
    u1 -= i1
    u2 -= i2
    j = i1 * int(n2) + i2
    y = cells[3, j] * u2
    y += cells[2, j]
    y *= u1
    y += cells[0, j]
    y += cells[1, j] * u2
    return y


@njit(VOID(RO, RO, RO2, RO, RO2, RO, RO, RW, RW), cache=True, nogil=True)
def two_input_gains(s_v, s_w, cells_v, consts_v, cells_w, consts_w, bounds, q_v, q_w):
    """q_v, q_w (N,) from [s (N), s' (N)] of both loops (inputs |s| and s s', bilinear).

    cells: (4, n1 n2) `bilinear_cells` of the gain table in physical units.
    """
    n = q_v.shape[0]
    lo_v, hi_v, lo_w, hi_w = bounds[0], bounds[1], bounds[2], bounds[3]
    for i in range(n):
        q_v[i] = lo_v + (hi_v - lo_v) * _bilinear(s_v[i], s_v[n + i], cells_v, consts_v)
        q_w[i] = lo_w + (hi_w - lo_w) * _bilinear(s_w[i], s_w[n + i], cells_w, consts_w)
