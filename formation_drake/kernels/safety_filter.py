"""The `cbf` safety filter's per-tick law: barrier rows, a cell list and an exact 2-D QP.

docs/safety.md, "The safety filter (cbf)", derives every formula here. One call of
`filter_torques` is one tick of the filter for all N robots: each robot's look-ahead
point, its neighbours from a uniform-grid cell list, one high-order barrier row per
neighbour (its half of the pair condition) and per obstacle in range, the per-wheel
torque limits as a box, and the torque pair closest to the nominal one that satisfies
them all, found by an exact incremental solver (`solve_torque_qp`). When no torque pair
satisfies them (the limits against the barriers), the least-violation fallback
(`least_violation_torques`) is taken and counted. Nothing runs in Python per robot.

The elemental laws (`barrier_row`, `solve_torque_qp`, `least_violation_torques`,
`cell_list`, `obstacle_cells`) are `register_jitable`: compiled into the kernel, plain
Python when called from `filter_torques.py_func`, the readable reference
(tests/test_safety_filter_kernel.py holds the two equal to 1e-12). `solve_torque_qp_step`
(one QP on given rows) and `neighbour_lists` (the cell list's neighbour sets) expose the
same code to the tests. `DEFAULTS` holds suggested values of the filter's own
parameters (docs/safety.md, "Parameters").

Cost per tick: O(N + cells) for the cell list, O(K) per robot when the clipped nominal
satisfies its K rows, O(K^2) at worst per robot whose QP moves (docs/safety.md, "The
solver"); each pair of neighbours is found and its shared terms computed once, for both
robots; no allocation per robot (one row table per tick, a slice per robot).

Interface (the caller builds `params` by name from `PARAMS` and reads `diag_out` by
the names of `DIAGNOSTICS`)::

    filter_torques(u_nom, state, obstacles, params, u_out, diag_out) -> None

    u_nom      (2N,)   nominal wheel torques, robot-major [u_R, u_L] [N m]
    state      (5N,)   robot-major [x, y, theta, v, w] (docs/equations.md, "Plant")
    obstacles  (M, 3)  [x, y, radius] per obstacle [m] (M may be 0)
    params     (P,)    in the order of PARAMS (units there)
    u_out      (2N,)   written: the filtered wheel torques [N m]; may be u_nom itself
    diag_out   (N, len(DIAGNOSTICS)) written: per-robot diagnostics of this tick

All arrays are C-contiguous float64 (`np.ascontiguousarray` a strided view first); no
obstacles is an array of shape (0, 3).

PARAMS (units; the values a caller should refuse):

    a_v, f_v, a_w, f_w  nominal plant coefficients of docs/equations.md [1/(kg m), 1/s,
                        1/(kg m^2), 1/s]; a_v, a_w > 0
    com_offset          d of the plant (0 = Eq. (9)) [m]; lookahead > com_offset
    lookahead           l, distance of the look-ahead point ahead of (x, y) [m], > 0
    footprint_radius    rho, radius of the body around (x, y) [m], >= 0
    obstacle_margin     clearance kept between body and obstacle beyond r_o + rho [m], >= 0
    robot_distance      smallest allowed distance between two robots' centres (x, y)
                        [m], >= 0; the look-ahead points are kept robot_distance + 2 l
                        apart, which implies it
    lam                 barrier rate lambda [1/s], > 0: h'' + 2 lam h' + lam^2 h >= 0
    sensing_radius      robots whose look-ahead points are within it, and obstacles whose
                        edge is within it of the look-ahead point, give rows [m], > 0
    torque_limit        per-wheel limit |u_R|, |u_L| <= torque_limit [N m]; 0 = none
    delta_v_max         bound on |delta_v| of the robust term [m/s^2]; 0 = off
    delta_w_max         bound on |delta_w| of the robust term [rad/s^2]; 0 = off

DIAGNOSTICS, per robot (row i of diag_out):

    intervened   1 if u_out differs from u_nom, else 0
    correction   |u_out - u_nom| (Euclidean, both wheels) [N m]
    min_barrier  smallest barrier value h over the robot's rows [m^2]; inf with no rows
    infeasible   1 if no torque pair satisfied every row (the fallback was used), else 0
    active       number of constraints (barrier rows and torque limits) active at u_out
    constraints  number of barrier rows (neighbours + obstacles in range)
    violation    the fallback's largest distance (in torque space, N m) from u_out to a
                 barrier half-plane; 0 when feasible

A robot whose state or nominal torque is not finite keeps u_nom (NaN stays NaN, for
the caller's check), is left out of the others' neighbours and has infeasible = 1,
min_barrier = NaN.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

from formation_drake.kernels._types import RO, RO2, RW, RW2, VOID

PARAMS = (
    "a_v",
    "f_v",
    "a_w",
    "f_w",
    "com_offset",
    "lookahead",
    "footprint_radius",
    "obstacle_margin",
    "robot_distance",
    "lam",
    "sensing_radius",
    "torque_limit",
    "delta_v_max",
    "delta_w_max",
)
DIAGNOSTICS = (
    "intervened",
    "correction",
    "min_barrier",
    "infeasible",
    "active",
    "constraints",
    "violation",
)

# Suggested values of the filter's own parameters (docs/safety.md, "Parameters"); the
# plant coefficients, com_offset, footprint_radius and torque_limit come from the robot
# and the environment.
DEFAULTS = {
    "lookahead": 0.05,
    "obstacle_margin": 0.05,
    "robot_distance": 0.3,
    "lam": 3.0,
    "sensing_radius": 1.5,
    "delta_v_max": 0.5,
    "delta_w_max": 5.13,
}

# Columns of the per-robot scratch table `robots` in filter_torques.
_PX, _PY, _VX, _VY, _AX, _AY, _COS, _SIN = 0, 1, 2, 3, 4, 5, 6, 7
# Rows of a robot: [a_R, a_L, b, h]: a_R u_R + a_L u_L >= b, h the barrier value.
ROW_WIDTH = 4
# Relative thresholds of the solver (scaled by the torques' size, see solve_torque_qp).
SATISFIED_TOL = 1e-12
PARALLEL_TOL = 1e-12
CROSSING_TOL = 1e-9
ACTIVE_TOL = 1e-9
# Width (relative to 1 + s) at which the fallback's bisection on s stops.
LEAST_VIOLATION_TOL = 1e-9


@register_jitable
def barrier_row(
    rx: float,
    ry: float,
    rvx: float,
    rvy: float,
    distance: float,
    share: float,
    c: float,
    s: float,
    ax: float,
    ay: float,
    a_v: float,
    a_w: float,
    arm: float,
    k1: float,
    k0: float,
    dv: float,
    dw: float,
) -> tuple[float, float, float, float]:
    """One high-order barrier row a_R u_R + a_L u_L >= b of a robot, and its h.

    docs/safety.md, "Barriers" and "The decentralized split": with r = p - p_other,
    r' its rate, h = |r|^2 - D^2, h' = 2 r.r', the robot's share of
    h'' + k1 h' + k0 h >= 0 is
    2 r.p''_u >= -2 r.A - share (2 |r'|^2 + k1 h' + k0 h) + 2 (|q1| dv + arm |q2| dw),
    q = R(theta)^T r, p''_u = R(theta) diag(a_v, arm a_w) [u_R + u_L, u_R - u_L],
    A the input-free part of p'' in the world frame. share = 1 for an obstacle (static),
    1/2 for a robot pair.

    Args:
        rx, ry, rvx, rvy: r and r' [m, m/s].
        distance: D [m]; share: 1 or 0.5.
        c, s: cos and sin of the robot's heading; ax, ay: A [m/s^2].
        a_v, a_w: input gains; arm: l - d [m]; k1, k0: barrier gains [1/s, 1/s^2].
        dv, dw: disturbance bounds of the robust term [m/s^2, rad/s^2].
    """
    h = rx * rx + ry * ry - distance * distance
    hd = 2.0 * (rx * rvx + ry * rvy)
    rest = share * (2.0 * (rvx * rvx + rvy * rvy) + k1 * hd + k0 * h)
    a_r, a_l, b = barrier_row_with(rx, ry, rest, c, s, ax, ay, a_v, a_w, arm, dv, dw)
    return a_r, a_l, b, h


@register_jitable
def barrier_row_with(
    rx: float,
    ry: float,
    rest: float,
    c: float,
    s: float,
    ax: float,
    ay: float,
    a_v: float,
    a_w: float,
    arm: float,
    dv: float,
    dw: float,
) -> tuple[float, float, float]:
    """`barrier_row` given rest = share (2 |r'|^2 + k1 h' + k0 h): (a_R, a_L, b).

    The part of a row that is the robot's own; a pair's rest is the same number for
    both robots (r -> -r leaves it unchanged), so it is computed once per pair.
    """
    q1 = c * rx + s * ry
    q2 = c * ry - s * rx
    g_s = 2.0 * a_v * q1
    g_d = 2.0 * arm * a_w * q2
    b = -2.0 * (rx * ax + ry * ay) - rest + 2.0 * (abs(q1) * dv + arm * abs(q2) * dw)
    return g_s + g_d, g_s - g_d, b


@register_jitable
def _tighten(c: float, r: float, lo: float, hi: float, tol: float) -> tuple[float, float, bool]:
    """[lo, hi] intersected with {t: c t >= r}; False if empty (c ~ 0 and r > tol)."""
    if c > PARALLEL_TOL:
        t = r / c
        if t > lo:
            lo = t
    elif c < -PARALLEL_TOL:
        t = r / c
        if t < hi:
            hi = t
    elif r > tol:
        return lo, hi, False
    return lo, hi, True


@register_jitable
def solve_torque_qp(
    rows: np.ndarray, k: int, un_r: float, un_l: float, limit: float, shift: float
) -> tuple[float, float, bool]:
    """The torque pair closest to (un_r, un_l) with a_j.u >= b_j - shift and the box.

    docs/safety.md, "The solver". min (u_R - un_r)^2 + (u_L - un_l)^2 subject to the k
    rows [a_R, a_L, b] of `rows` (unit-norm a: `_normalize_rows`) relaxed by shift and
    |u_R|, |u_L| <= limit (limit = 0: no box). Incremental and exact: the optimum over
    the box is the clipped nominal; a row that the current optimum satisfies leaves it
    optimal, and one it violates moves the new optimum onto that row's line, where it
    is the 1-D projection of the nominal clamped to the interval the earlier rows and
    the box leave (empty: infeasible). O(K) when the clipped nominal is feasible, O(K)
    per row that moves the optimum, O(K^2) at worst.

    Returns:
        (u_R, u_L, feasible); when not feasible, the u of the last feasible prefix.
    """
    scale = 1.0 + abs(un_r) + abs(un_l) + limit
    tol = SATISFIED_TOL * scale
    cross = CROSSING_TOL * scale
    if limit > 0.0:
        xr = min(max(un_r, -limit), limit)
        xl = min(max(un_l, -limit), limit)
    else:
        xr, xl = un_r, un_l
    for i in range(k):
        ar, al, b = rows[i, 0], rows[i, 1], rows[i, 2] - shift
        if ar * xr + al * xl >= b - tol:
            continue
        e = b - (ar * un_r + al * un_l)
        u0r = un_r + e * ar
        u0l = un_l + e * al
        dr, dl = -al, ar
        lo, hi = -math.inf, math.inf
        ok = True
        if limit > 0.0:
            lo, hi, ok = _tighten(dr, -limit - u0r, lo, hi, tol)
            if ok:
                lo, hi, ok = _tighten(-dr, u0r - limit, lo, hi, tol)
            if ok:
                lo, hi, ok = _tighten(dl, -limit - u0l, lo, hi, tol)
            if ok:
                lo, hi, ok = _tighten(-dl, u0l - limit, lo, hi, tol)
        j = 0
        while ok and j < i:
            cr, cl = rows[j, 0], rows[j, 1]
            lo, hi, ok = _tighten(
                cr * dr + cl * dl, rows[j, 2] - shift - (cr * u0r + cl * u0l), lo, hi, tol
            )
            j += 1
        if not ok or lo > hi + cross:
            return xr, xl, False
        if lo > hi:  # a vertex where three lines meet, split by rounding
            t = 0.5 * (lo + hi)
        else:
            t = min(max(0.0, lo), hi)
        xr = u0r + t * dr
        xl = u0l + t * dl
    return xr, xl, True


@register_jitable
def _normalize_rows(rows: np.ndarray, k: int) -> tuple[int, bool]:
    """Scale the rows to unit |a| in place, dropping those with a = 0 (coincident points).

    Returns the number of rows kept and whether a dropped row was violated (b > 0: it
    cannot be satisfied by any torque). Kept rows stay in their order.
    """
    kept = 0
    bad = False
    for i in range(k):
        ar, al, b = rows[i, 0], rows[i, 1], rows[i, 2]
        norm = math.sqrt(ar * ar + al * al)
        if norm > 0.0:
            inv = 1.0 / norm
            rows[kept, 0] = ar * inv
            rows[kept, 1] = al * inv
            rows[kept, 2] = b * inv
            rows[kept, 3] = rows[i, 3]
            kept += 1
        elif b > 0.0:
            bad = True
    return kept, bad


@register_jitable
def least_violation_torques(
    rows: np.ndarray, k: int, un_r: float, un_l: float, limit: float
) -> tuple[float, float, float]:
    """The fallback of an infeasible QP: the smallest uniform relaxation, then the QP.

    docs/safety.md, "When no torque satisfies the barriers". s* = the smallest s >= 0
    for which some torque pair inside the box is within distance s of every barrier
    half-plane (unit rows: a.u >= b - s), found by bisection on the feasibility of
    `solve_torque_qp` from s = the largest violation of the clipped nominal (feasible
    there) down to a width of 1e-9 (1 + s); the answer is that QP's solution at the
    feasible end. Finite for finite rows.

    Returns:
        (u_R, u_L, s).
    """
    if limit > 0.0:
        xr = min(max(un_r, -limit), limit)
        xl = min(max(un_l, -limit), limit)
    else:
        xr, xl = un_r, un_l
    s_hi = 0.0
    for i in range(k):
        gap = rows[i, 2] - (rows[i, 0] * xr + rows[i, 1] * xl)
        if gap > s_hi:
            s_hi = gap
    s_lo = 0.0
    br, bl, ok = solve_torque_qp(rows, k, un_r, un_l, limit, s_hi)
    if not ok:  # only by rounding: the clipped nominal itself is within s_hi
        return xr, xl, s_hi
    for _ in range(200):
        if s_hi - s_lo <= LEAST_VIOLATION_TOL * (1.0 + s_hi):
            break
        mid = 0.5 * (s_lo + s_hi)
        ur, ul, ok = solve_torque_qp(rows, k, un_r, un_l, limit, mid)
        if ok:
            s_hi = mid
            br, bl = ur, ul
        else:
            s_lo = mid
    return br, bl, s_hi


@register_jitable
def count_active(
    rows: np.ndarray, k: int, ur: float, ul: float, limit: float, shift: float, scale: float
) -> int:
    """The number of unit rows (relaxed by shift) and torque limits active at u."""
    tol = ACTIVE_TOL * scale
    n = 0
    for i in range(k):
        if abs(rows[i, 0] * ur + rows[i, 1] * ul - rows[i, 2] + shift) <= tol:
            n += 1
    if limit > 0.0:
        if abs(abs(ur) - limit) <= tol:
            n += 1
        if abs(abs(ul) - limit) <= tol:
            n += 1
    return n


@register_jitable
def cell_list(
    px: np.ndarray, py: np.ndarray, ok: np.ndarray, radius: float
) -> tuple[float, float, float, int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A uniform grid of the points (px, py) with ok, cell size >= radius, by counting sort.

    docs/safety.md, "Neighbours". Any two points within radius lie in the same or
    adjacent cells. The grid spans the points' bounding box; where it would have more
    than 16 N + 4096 cells (robots far apart) the cell size is doubled until it has
    not, which keeps the memory O(N) and the neighbour tests exact.

    Returns:
        (x0, y0, cell, nx, ny, start, order, ix, iy): the grid's corner, cell size and
        shape; the points of cell c = ix + nx iy are order[start[c]:start[c + 1]];
        ix, iy the cell of each point (-1 for points not ok).
    """
    n = px.shape[0]
    x0, y0 = math.inf, math.inf
    x1, y1 = -math.inf, -math.inf
    for i in range(n):
        if ok[i]:
            x0 = min(x0, px[i])
            x1 = max(x1, px[i])
            y0 = min(y0, py[i])
            y1 = max(y1, py[i])
    if x0 > x1:
        x0, y0, x1, y1 = 0.0, 0.0, 0.0, 0.0
    cell = radius
    fx = (x1 - x0) / cell
    fy = (y1 - y0) / cell
    if math.isfinite(fx) and math.isfinite(fy):
        most = 16.0 * n + 4096.0
        while (math.floor(fx) + 1.0) * (math.floor(fy) + 1.0) > most:
            cell *= 2.0
            fx *= 0.5
            fy *= 0.5
        nx = int(math.floor(fx)) + 1
        ny = int(math.floor(fy)) + 1
    else:  # a span beyond the floats: one cell (every pair is tested, still exact)
        cell = math.inf
        nx, ny = 1, 1
    inv = 1.0 / cell
    ix = np.empty(n, np.int64)
    iy = np.empty(n, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        if ok[i]:
            cx = min(int((px[i] - x0) * inv), nx - 1)
            cy = min(int((py[i] - y0) * inv), ny - 1)
            ix[i] = cx
            iy[i] = cy
            start[cx + nx * cy + 1] += 1
        else:
            ix[i] = -1
            iy[i] = -1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(start[nx * ny], np.int64)
    for i in range(n):
        if ix[i] >= 0:
            c = ix[i] + nx * iy[i]
            order[fill[c]] = i
            fill[c] += 1
    return x0, y0, cell, nx, ny, start, order, ix, iy


@register_jitable
def obstacle_cells(
    obstacles: np.ndarray,
    reach: float,
    x0: float,
    y0: float,
    cell: float,
    nx: int,
    ny: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per cell of `cell_list`'s grid, the obstacles that a point in it may be near.

    Obstacle o is listed in every cell that meets the square of half-side r_o + reach
    around its centre, so a robot needs to test only the obstacles of its own cell
    (the exact distance test follows). Obstacles with a non-finite entry are left out.

    Returns:
        (start, index): the obstacles of cell c are index[start[c]:start[c + 1]].
    """
    m = obstacles.shape[0]
    inv = 1.0 / cell
    span = np.empty((m, 4), np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    for o in range(m):
        ox, oy, r = obstacles[o, 0], obstacles[o, 1], obstacles[o, 2]
        # empty ranges unless it meets the grid
        span[o, 0], span[o, 1], span[o, 2], span[o, 3] = 1, 0, 1, 0
        if not (math.isfinite(ox) and math.isfinite(oy) and math.isfinite(r)):
            continue
        half = r + reach
        fx0 = math.floor((ox - half - x0) * inv)
        fx1 = math.floor((ox + half - x0) * inv)
        fy0 = math.floor((oy - half - y0) * inv)
        fy1 = math.floor((oy + half - y0) * inv)
        if fx1 < 0.0 or fy1 < 0.0 or fx0 > nx - 1.0 or fy0 > ny - 1.0:
            continue
        cx0, cx1 = int(max(fx0, 0.0)), int(min(fx1, nx - 1.0))
        cy0, cy1 = int(max(fy0, 0.0)), int(min(fy1, ny - 1.0))
        span[o, 0], span[o, 1], span[o, 2], span[o, 3] = cx0, cx1, cy0, cy1
        for cy in range(cy0, cy1 + 1):
            for cx in range(cx0, cx1 + 1):
                start[cx + nx * cy + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    index = np.empty(start[nx * ny], np.int64)
    for o in range(m):
        for cy in range(span[o, 2], span[o, 3] + 1):
            for cx in range(span[o, 0], span[o, 1] + 1):
                c = cx + nx * cy
                index[fill[c]] = o
                fill[c] += 1
    return start, index


@njit(VOID(RO, RO, RO2, RO, RW, RW2), cache=True, nogil=True)
def filter_torques(u_nom, state, obstacles, params, u_out, diag_out):
    """u_out = the `cbf` filter's torques of all robots for this tick (docs/safety.md).

    Per robot: the look-ahead point p = (x, y) + l (cos theta, sin theta), its rate
    p' = R(theta) [v, (l - d) w] and the input-free part of p''; the rows of
    `barrier_row` for every other robot whose p is within sensing_radius (share 1/2,
    D = robot_distance + 2 l) and every obstacle whose edge is within sensing_radius
    of p (share 1, D = r_o + rho + l + obstacle_margin). While the rows are made, each
    is checked at the nominal torque clipped to the limits; if none is violated that is
    the answer (O(K), the common case), else `solve_torque_qp` on the unit rows, or
    `least_violation_torques` when it finds no feasible torque pair. The module
    docstring gives the arrays and their layouts.

    Args:
        u_nom: (2N,) robot-major [u_R, u_L] [N m].
        state: (5N,) robot-major [x, y, theta, v, w].
        obstacles: (M, 3) [x, y, radius] [m].
        params: in the order of `PARAMS`.
        u_out: (2N,) written.
        diag_out: (N, len(DIAGNOSTICS)) written.
    """
    n = state.shape[0] // 5
    a_v, f_v, a_w, f_w = params[0], params[1], params[2], params[3]
    com_offset, look = params[4], params[5]
    rho, margin, robot_distance = params[6], params[7], params[8]
    lam, sensing, limit = params[9], params[10], params[11]
    dv, dw = params[12], params[13]
    arm = look - com_offset
    k1 = 2.0 * lam
    k0 = lam * lam
    pair_d = robot_distance + 2.0 * look
    obstacle_d = rho + look + margin
    sensing2 = sensing * sensing

    robots = np.empty((n, 8))
    ok = np.empty(n, np.bool_)
    for i in range(n):
        j = 5 * i
        x, y, th, v, w = state[j], state[j + 1], state[j + 2], state[j + 3], state[j + 4]
        c = math.cos(th)
        s = math.sin(th)
        lw = arm * w
        # p'' without the input, in the body frame: [-f_v v - arm w^2, v w - arm f_w w]
        fwd = -f_v * v - lw * w
        side = v * w - lw * f_w
        robots[i, _PX] = x + look * c
        robots[i, _PY] = y + look * s
        robots[i, _VX] = v * c - lw * s
        robots[i, _VY] = v * s + lw * c
        robots[i, _AX] = fwd * c - side * s
        robots[i, _AY] = fwd * s + side * c
        robots[i, _COS] = c
        robots[i, _SIN] = s
        finite = math.isfinite(u_nom[2 * i]) and math.isfinite(u_nom[2 * i + 1])
        for q in range(8):
            finite = finite and math.isfinite(robots[i, q])
        ok[i] = finite
    x0, y0, cell, nx, ny, start, order, ix, iy = cell_list(
        robots[:, _PX], robots[:, _PY], ok, sensing
    )
    o_start, o_index = obstacle_cells(obstacles, sensing, x0, y0, cell, nx, ny)

    # the robots' rows in the order of their cells, so that the robots of the three
    # cells of a grid row are one contiguous run of `grid`
    n_ok = order.shape[0]
    grid = np.empty((n_ok, 8))
    for t in range(n_ok):
        j = order[t]
        for q in range(8):
            grid[t, q] = robots[j, q]
    for i in range(n):
        if not ok[i]:
            u_out[2 * i] = u_nom[2 * i]
            u_out[2 * i + 1] = u_nom[2 * i + 1]
            diag_out[i, 0] = 0.0
            diag_out[i, 1] = 0.0
            diag_out[i, 2] = math.nan
            diag_out[i, 3] = 1.0
            diag_out[i, 4] = 0.0
            diag_out[i, 5] = 0.0
            diag_out[i, 6] = 0.0

    # Each robot's rows live in its own slice of `table`, sized by its candidates (the
    # robots of its 3 x 3 cells and the obstacles of its cell). A pair is found once, by
    # the robot that comes first in cell order (its later cells: the rest of its own
    # grid row and the row above), which writes both robots' rows; so by the time a
    # robot is solved, every row it has is there. Per robot: the clipped nominal xr, xl
    # (per-robot scratch `nominal`), the count of rows, whether one is violated at the
    # clipped nominal, how many are tight there, and the smallest h.
    base = np.empty(n_ok + 1, np.int64)
    base[0] = 0
    for si in range(n_ok):
        i = order[si]
        cxi, cyi = ix[i], iy[i]
        cx0, cx1 = max(cxi - 1, 0), min(cxi + 1, nx - 1)
        cc = cxi + nx * cyi
        need = o_start[cc + 1] - o_start[cc]
        for cy in range(max(cyi - 1, 0), min(cyi + 2, ny)):
            need += start[cx1 + nx * cy + 1] - start[cx0 + nx * cy]
        base[si + 1] = base[si] + need
    table = np.empty((base[n_ok], ROW_WIDTH))
    count = np.zeros(n_ok, np.int64)
    tight = np.zeros(n_ok, np.int64)
    violated = np.zeros(n_ok, np.bool_)
    h_min = np.full(n_ok, math.inf)
    nominal = np.empty((n_ok, 4))  # xr, xl, satisfied tolerance, active tolerance
    for si in range(n_ok):
        i = order[si]
        un_r, un_l = u_nom[2 * i], u_nom[2 * i + 1]
        scale = 1.0 + abs(un_r) + abs(un_l) + limit
        if limit > 0.0:
            nominal[si, 0] = min(max(un_r, -limit), limit)
            nominal[si, 1] = min(max(un_l, -limit), limit)
        else:
            nominal[si, 0], nominal[si, 1] = un_r, un_l
        nominal[si, 2] = SATISFIED_TOL * scale
        nominal[si, 3] = ACTIVE_TOL * scale

    for si in range(n_ok):
        i = order[si]
        pxi, pyi = grid[si, _PX], grid[si, _PY]
        vxi, vyi = grid[si, _VX], grid[si, _VY]
        cxi, cyi = ix[i], iy[i]
        cx0, cx1 = max(cxi - 1, 0), min(cxi + 1, nx - 1)
        # the pairs this robot finds: later robots of its own grid row, then the row above
        for cy in range(cyi, min(cyi + 2, ny)):
            first = si + 1 if cy == cyi else start[cx0 + nx * cy]
            for t in range(first, start[cx1 + nx * cy + 1]):
                rx = pxi - grid[t, _PX]
                ry = pyi - grid[t, _PY]
                if rx * rx + ry * ry > sensing2:
                    continue
                rvx = vxi - grid[t, _VX]
                rvy = vyi - grid[t, _VY]
                h = rx * rx + ry * ry - pair_d * pair_d
                hd = 2.0 * (rx * rvx + ry * rvy)
                rest = 0.5 * (2.0 * (rvx * rvx + rvy * rvy) + k1 * hd + k0 * h)
                for side in range(2):
                    me = si if side == 0 else t
                    sign = 1.0 if side == 0 else -1.0
                    ar, al, b = barrier_row_with(
                        sign * rx, sign * ry, rest, grid[me, _COS], grid[me, _SIN],
                        grid[me, _AX], grid[me, _AY], a_v, a_w, arm, dv, dw,
                    )  # fmt: skip
                    # append to `me`'s slice and check at its clipped nominal, on the scale
                    # of a unit row (|a|_1 >= |a|_2: at most sqrt(2) looser than the solver)
                    r = base[me] + count[me]
                    table[r, 0], table[r, 1], table[r, 2], table[r, 3] = ar, al, b, h
                    count[me] += 1
                    if h < h_min[me]:
                        h_min[me] = h
                    res = ar * nominal[me, 0] + al * nominal[me, 1] - b
                    size = abs(ar) + abs(al)
                    if res < -nominal[me, 2] * size:
                        violated[me] = True
                    elif res <= nominal[me, 3] * size:
                        tight[me] += 1
        # this robot's obstacles
        cc = cxi + nx * cyi
        c, s = grid[si, _COS], grid[si, _SIN]
        for idx in range(o_start[cc], o_start[cc + 1]):
            o = o_index[idx]
            rx = pxi - obstacles[o, 0]
            ry = pyi - obstacles[o, 1]
            reach = obstacles[o, 2] + sensing
            if rx * rx + ry * ry > reach * reach:
                continue
            ar, al, b, h = barrier_row(
                rx, ry, vxi, vyi, obstacles[o, 2] + obstacle_d, 1.0,
                c, s, grid[si, _AX], grid[si, _AY], a_v, a_w, arm, k1, k0, dv, dw,
            )  # fmt: skip
            r = base[si] + count[si]
            table[r, 0], table[r, 1], table[r, 2], table[r, 3] = ar, al, b, h
            count[si] += 1
            if h < h_min[si]:
                h_min[si] = h
            res = ar * nominal[si, 0] + al * nominal[si, 1] - b
            size = abs(ar) + abs(al)
            if res < -nominal[si, 2] * size:
                violated[si] = True
            elif res <= nominal[si, 3] * size:
                tight[si] += 1

        # every row of this robot is in its slice now: solve
        un_r, un_l = u_nom[2 * i], u_nom[2 * i + 1]
        xr, xl = nominal[si, 0], nominal[si, 1]
        active_tol = nominal[si, 3]
        scale = 1.0 + abs(un_r) + abs(un_l) + limit
        k = count[si]
        bad = False
        feasible = True
        shift = 0.0
        if not violated[si]:  # the clipped nominal satisfies every row: it is the optimum
            ur, ul = xr, xl
            active = tight[si]
            if limit > 0.0:
                active += (abs(abs(ur) - limit) <= active_tol) + (
                    abs(abs(ul) - limit) <= active_tol
                )
        else:
            rows = table[base[si] : base[si] + k]
            k, bad = _normalize_rows(rows, k)
            ur, ul, feasible = solve_torque_qp(rows, k, un_r, un_l, limit, 0.0)
            if not feasible:
                ur, ul, shift = least_violation_torques(rows, k, un_r, un_l, limit)
            if limit > 0.0:  # inside the limits even by rounding
                ur = min(max(ur, -limit), limit)
                ul = min(max(ul, -limit), limit)
            active = count_active(rows, k, ur, ul, limit, shift, scale)
        u_out[2 * i] = ur
        u_out[2 * i + 1] = ul
        diag_out[i, 0] = 1.0 if (ur != un_r or ul != un_l) else 0.0
        diag_out[i, 1] = math.sqrt((ur - un_r) ** 2 + (ul - un_l) ** 2)
        diag_out[i, 2] = h_min[si]
        diag_out[i, 3] = 1.0 if (bad or not feasible) else 0.0
        diag_out[i, 4] = float(active)
        diag_out[i, 5] = float(count[si])
        diag_out[i, 6] = shift


@njit(cache=True, nogil=True)
def solve_torque_qp_step(rows, un_r, un_l, limit):
    """`solve_torque_qp` and its fallback on given rows [a_R, a_L, b] (for the tests).

    Normalizes a copy of the rows, then returns [u_R, u_L, feasible, shift, active].
    """
    work = np.empty((rows.shape[0], ROW_WIDTH))
    work[:, :3] = rows[:, :3]
    work[:, 3] = 0.0
    k, bad = _normalize_rows(work, rows.shape[0])
    ur, ul, feasible = solve_torque_qp(work, k, un_r, un_l, limit, 0.0)
    shift = 0.0
    if not feasible:
        ur, ul, shift = least_violation_torques(work, k, un_r, un_l, limit)
    scale = 1.0 + abs(un_r) + abs(un_l) + limit
    active = count_active(work, k, ur, ul, limit, shift, scale)
    out = np.empty(5)
    out[0], out[1] = ur, ul
    out[2] = 1.0 if (feasible and not bad) else 0.0
    out[3] = shift
    out[4] = active
    return out


@njit(cache=True, nogil=True)
def neighbour_lists(px, py, radius):
    """Every point's neighbours within radius from `cell_list` (offsets, indices; tests).

    The same search as `filter_torques`: neighbours of i are indices[offsets[i]:
    offsets[i + 1]], each j != i with |p_i - p_j|^2 <= radius^2.
    """
    n = px.shape[0]
    ok = np.ones(n, np.bool_)
    _, _, _, nx, ny, start, order, ix, iy = cell_list(px, py, ok, radius)
    r2 = radius * radius
    offsets = np.zeros(n + 1, np.int64)
    found = np.empty(max(n * 8, 1), np.int64)
    count = 0
    for i in range(n):
        for cy in range(max(iy[i] - 1, 0), min(iy[i] + 2, ny)):
            for cx in range(max(ix[i] - 1, 0), min(ix[i] + 2, nx)):
                cc = cx + nx * cy
                for idx in range(start[cc], start[cc + 1]):
                    j = order[idx]
                    if j == i:
                        continue
                    dx = px[i] - px[j]
                    dy = py[i] - py[j]
                    if dx * dx + dy * dy > r2:
                        continue
                    if count == found.shape[0]:
                        bigger = np.empty(2 * count, np.int64)
                        bigger[:count] = found
                        found = bigger
                    found[count] = j
                    count += 1
        offsets[i + 1] = count
    return offsets, found[:count].copy()
