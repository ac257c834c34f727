"""Target-point allocation of the formation initialization (Sec. 3.1, Fig. 1 of the paper).

Pure numpy/scipy, no Drake. The pieces, in the order of the paper's Figure 1:

- path lengths from every start to every target: Eq. (1), and Eq. (2) around obstacles
  (`path_length_matrix`);
- assignments ranked by the Frobenius norm of the selected path lengths (the sum of their
  squares), either by the paper's literal enumeration or lazily by Murty's k-best
  assignment algorithm over `scipy.optimize.linear_sum_assignment`
  (`assignments_in_rank_order`);
- the collision check of Eq. (3) with signed cos and sin, exact and vectorized over all
  pairs (`closest_approach`, `first_collision`);
- the first collision-free assignment in rank order (`allocate`) and the reference along
  each robot's allocated path, detour semicircles included (`path_point`).

The decisions where the paper is silent are written down in docs/allocation.md.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from formation_drake.errors import UserError

METHODS = ("ranked", "enumerate")
TIMINGS = ("constant_speed", "synchronized")
COLLISION_MODELS = ("straight", "paths")
# Largest change of a pair's distance between two samples of `detour_collision` [m].
DETOUR_CHECK_RESOLUTION = 0.005
# The paper's enumeration lists every injective assignment; beyond these it is refused.
ENUMERATE_MAX_ROBOTS = 9
ENUMERATE_MAX_ASSIGNMENTS = math.factorial(10)

LINE = 0
ARC = 1


@dataclass(frozen=True)
class PathGeometry:
    """Each robot's allocated path as P padded pieces (lines and arcs), for `path_point`.

    Piece k of robot i starts at arc length `s0[i, k]` (inf for padding) and has length
    `length[i, k]`. A line starts at `origin[i, k]` with unit `direction[i, k]` and heading
    `heading0[i, k]`. An arc has centre `origin[i, k]`, `radius[i, k]`, start angle
    `heading0[i, k]` (the polar angle of its start point about the centre) and `turn[i, k]`
    = +1 (counter-clockwise) or -1 (clockwise). `final_heading[i]` is the tangent at the
    end of the path.
    """

    kind: np.ndarray  # (N, P) int8: LINE = 0, ARC = 1
    s0: np.ndarray  # (N, P) [m]
    length: np.ndarray  # (N, P) [m]
    origin: np.ndarray  # (N, P, 2) [m]
    direction: np.ndarray  # (N, P, 2)
    heading0: np.ndarray  # (N, P) [rad]
    radius: np.ndarray  # (N, P) [m]; 1 for lines
    turn: np.ndarray  # (N, P); 0 for lines
    final_heading: np.ndarray  # (N,) [rad]


@dataclass(frozen=True)
class Collision:
    """The first pair of robots that comes closer than the safety distance (Eq. (3))."""

    i: int  # robot indices, i < j
    j: int
    time: float  # first time their distance is below the safety distance [s]
    min_distance: float  # their closest approach [m]
    min_time: float  # when it happens [s]


@dataclass(frozen=True)
class Allocation:
    """The result of the target-point allocation (Sec. 3.1, Fig. 1). Arrays are read-only.

    `assignment[i]` is the index (into the `targets` given to `allocate`) of robot i's
    target. `rank` is the position of the assignment in the order of the Frobenius norm:
    0 for the best; k when the k assignments before it collided. `candidates_checked` =
    rank + 1 assignments went through the collision check.
    """

    assignment: np.ndarray  # (N,) int
    path_lengths: np.ndarray  # (N,) Eq. (1), or Eq. (2) with detours [m]
    straight_lengths: np.ndarray  # (N,) Eq. (1) straight start -> target distance [m]
    total_path: float  # sum of path_lengths [m] (paper: 28.2035 m)
    longest_path: float  # max of path_lengths [m] (paper: 10.6301 m)
    init_time: float  # longest_path / speed [s] (paper: 5.3150 s at v = 2 m/s)
    speeds: np.ndarray  # (N,) each robot's speed on its path [m/s]
    arrival_times: np.ndarray  # (N,) path_lengths / speeds [s]
    frobenius_norm: float  # ||A_k||_F = sqrt(sum of path_lengths**2) [m]
    rank: int
    candidates_checked: int
    min_separation: float  # closest approach of two robots in the collision model [m]
    starts: np.ndarray  # (N, 2) [m]
    targets_assigned: np.ndarray  # (N, 2) targets[assignment] [m]
    obstacles: np.ndarray  # (K, 3) x, y, influence radius [m]
    detours: tuple[tuple[int, ...], ...]  # per robot: obstacles it goes around, in order
    timing: str  # "constant_speed" | "synchronized"
    method: str  # "ranked" | "enumerate" | "identity"
    speed: float  # v of Eq. (3) [m/s]
    safety_distance: float  # [m]
    geometry: PathGeometry


# ----------------------------------------------------------------------------- validation


def _fmt(x: float) -> str:
    return f"{float(x):g}"


def _fmt_point(p: np.ndarray) -> str:
    return "(" + ", ".join(_fmt(v) for v in p) + ")"


def _as_rows(name: str, value: object, width: int, allow_empty: bool = False) -> np.ndarray:
    """`value` as a float array of shape (n, width), or a UserError naming `name`."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"{name}: expected an array of shape (n, {width}) of numbers") from None
    if a.size == 0 and allow_empty:
        return np.zeros((0, width))
    if a.ndim != 2 or a.shape[1] != width:
        raise UserError(f"{name}: expected an array of shape (n, {width}), got shape {a.shape}")
    if a.shape[0] == 0:
        raise UserError(f"{name}: expected at least one row, got shape {a.shape}")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise UserError(f"{name}[{k}] = {_fmt_point(a[k])} is not finite")
    return a


def _check_number(name: str, value: object, positive: bool) -> float:
    kind = "positive" if positive else "non-negative"
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise UserError(f"{name}: must be a {kind} finite number, got {value!r}") from None
    if not math.isfinite(x) or (x <= 0.0 if positive else x < 0.0):
        raise UserError(f"{name}: must be a {kind} finite number, got {_fmt(x)}")
    return x


def _first_coincident_pair(points: np.ndarray) -> tuple[int, int] | None:
    """The first (i, j), i < j, of exactly equal rows, or None."""
    order = np.lexsort(points.T[::-1])
    p = points[order]
    same = np.flatnonzero((p[1:] == p[:-1]).all(axis=1))
    if same.size == 0:
        return None
    pairs = [tuple(sorted((int(order[k]), int(order[k + 1])))) for k in same]
    return min(pairs)


def _check_outside_obstacles(name: str, points: np.ndarray, obstacles: np.ndarray) -> None:
    for k, (ox, oy, r) in enumerate(obstacles):
        inside = np.flatnonzero(np.hypot(points[:, 0] - ox, points[:, 1] - oy) < r)
        if inside.size:
            i = int(inside[0])
            raise UserError(
                f"{name}[{i}] = {_fmt_point(points[i])} is inside the influence circle of "
                f"obstacles[{k}] (centre ({_fmt(ox)}, {_fmt(oy)}), radius {_fmt(r)})"
            )


def _validate_obstacles(obstacles: object) -> np.ndarray:
    obs = _as_rows("obstacles", obstacles, 3, allow_empty=True)
    bad = np.flatnonzero(obs[:, 2] <= 0.0)
    if bad.size:
        k = int(bad[0])
        r = _fmt(obs[k, 2])
        raise UserError(f"obstacles[{k}]: influence radius must be positive, got {r}")
    return obs


# ------------------------------------------------------------------- Eq. (1), (2): lengths


def _crossing(sx, sy, ex, ey, ox: float, oy: float, r: float):
    """Whether segments s -> e pass through the influence circle (ox, oy, r) (broadcast).

    Returns (crossed, tau, side_offset, L): tau is the arc length of the foot point of the
    centre along the segment, side_offset the signed distance of the centre from the line
    (positive: on the left), L the segment length. Assumes both ends are not inside the
    circle (checked by `allocate`), so the segment enters the circle iff the foot point
    lies on the segment and is closer than r to the centre.
    """
    dx = ex - sx
    dy = ey - sy
    L = np.hypot(dx, dy)
    safe = np.where(L > 0.0, L, 1.0)
    cx = ox - sx
    cy = oy - sy
    tau = (cx * dx + cy * dy) / safe
    side = (dx * cy - dy * cx) / safe
    crossed = (L > 0.0) & (tau > 0.0) & (tau < L) & (np.abs(side) < r)
    return crossed, tau, side, L


def path_length_matrix(
    starts: np.ndarray, targets: np.ndarray, obstacles: Sequence[Sequence[float]] = ()
) -> np.ndarray:
    """Path length from every start to every target. Implements Eq. (1) and (2) of the paper.

    l_ij is the straight distance (Eq. (1)) plus (pi - 2) r for every obstacle whose
    influence circle the straight segment passes through (Eq. (2): the chord 2r is replaced
    by a semicircle of length pi r; several obstacles on one segment add up). When the
    detour semicircles of a segment do not fit on it (the sum of their diameters exceeds
    the segment length), the pair is not admissible and its entry is inf.

    Args:
        starts: (N, 2) robot start points [m].
        targets: (M, 2) target points [m].
        obstacles: (K, 3) rows x, y, influence radius [m].

    Returns:
        (N, M) path lengths [m], inf where not admissible.
    """
    S = np.asarray(starts, dtype=float).reshape(-1, 2)
    T = np.asarray(targets, dtype=float).reshape(-1, 2)
    obs = np.asarray(list(obstacles), dtype=float).reshape(-1, 3)
    N, M, K = S.shape[0], T.shape[0], obs.shape[0]
    lengths = np.hypot(T[None, :, 0] - S[:, 0:1], T[None, :, 1] - S[:, 1:2])
    extra = np.zeros(N * M)
    chords = np.zeros(N * M)
    if N * M * K <= _DENSE_CROSSING_LIMIT:
        sx, sy = S[:, 0:1], S[:, 1:2]
        ex, ey = T[None, :, 0], T[None, :, 1]
        for ox, oy, r in obs:
            crossed, _, _, _ = _crossing(sx, sy, ex, ey, ox, oy, r)
            extra += np.where(crossed, (math.pi - 2.0) * r, 0.0).ravel()
            chords += np.where(crossed, 2.0 * r, 0.0).ravel()
    else:
        for i, j, k in _crossing_candidates(S, T, obs):
            r = obs[k, 2]
            crossed, _, _, _ = _crossing(
                S[i, 0], S[i, 1], T[j, 0], T[j, 1], obs[k, 0], obs[k, 1], r
            )
            flat = (i * M + j)[crossed]
            extra += np.bincount(flat, (math.pi - 2.0) * r[crossed], N * M)
            chords += np.bincount(flat, 2.0 * r[crossed], N * M)
    out = lengths + extra.reshape(N, M)
    out[chords.reshape(N, M) > lengths] = np.inf
    return out


def detour_circles(
    obstacles: Sequence[Sequence[float]], padding: float, points: np.ndarray
) -> np.ndarray:
    """The circles the Eq. (2) detours go around: each influence radius plus `padding`.

    A deviation from the paper (docs/allocation.md, "Padded detours"): Eq. (2) detours
    around the influence radius r, so the robot's centre grazes the obstacle's edge and
    its body and any tracking error enter it. Here the detour radius is r + padding
    (padding = footprint radius + margin), shrunk where needed so that no start or
    target lies inside it (the detour geometry needs both ends outside the circle),
    but never below r. padding = 0 gives the paper's circles unchanged.

    Args:
        obstacles: (K, 3) rows x, y, influence radius [m].
        padding: added to every radius [m], >= 0.
        points: (P, 2) starts and targets that must stay outside the circles [m].

    Returns:
        (K, 3) rows x, y, detour radius [m].
    """
    obs = np.array(obstacles, dtype=float).reshape(-1, 3)
    if padding <= 0.0 or obs.shape[0] == 0:
        return obs
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    radius = obs[:, 2] + padding
    if p.shape[0]:
        nearest = np.hypot(p[None, :, 0] - obs[:, 0:1], p[None, :, 1] - obs[:, 1:2]).min(axis=1)
        radius = np.maximum(obs[:, 2], np.minimum(radius, nearest))
    obs[:, 2] = radius
    return obs


# Above this many (start, target, obstacle) triples the crossings are pruned by angle.
_DENSE_CROSSING_LIMIT = 4_000_000


def _crossing_candidates(
    S: np.ndarray, T: np.ndarray, obs: np.ndarray, chunk: int = 64
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(start, target, obstacle) index triples that may cross, in chunks of starts.

    A segment from s can only pass through a circle that s sees under the half-angle
    asin(r / |c - s|) around the direction of its centre; the targets in that angular
    window are found by one searchsorted over all starts' angle-sorted targets (rows
    offset by 10 rad so the flattened array stays sorted). Conservative by 1e-9 rad; the
    exact test of `_crossing` decides.
    """
    N, M = S.shape[0], T.shape[0]
    for lo_row in range(0, N, chunk):
        rows = np.arange(lo_row, min(N, lo_row + chunk))
        n = rows.size
        theta = np.arctan2(T[None, :, 1] - S[rows, 1:2], T[None, :, 0] - S[rows, 0:1])
        order = np.argsort(theta, axis=1)
        offset = 10.0 * np.arange(n)[:, None]
        flat = (np.take_along_axis(theta, order, axis=1) + offset).ravel()
        cx = obs[None, :, 0] - S[rows, 0:1]
        cy = obs[None, :, 1] - S[rows, 1:2]
        rho = np.hypot(cx, cy)
        alpha = np.arctan2(cy, cx)
        with np.errstate(divide="ignore"):
            beta = np.arcsin(np.clip(obs[None, :, 2] / rho, 0.0, 1.0)) + 1e-9
        lo = alpha - beta
        hi = alpha + beta
        # Split windows that wrap around +-pi into two inside [-pi, pi].
        parts_lo = [np.maximum(lo, -np.pi), np.where(lo < -np.pi, lo + 2 * np.pi, np.inf)]
        parts_hi = [np.minimum(hi, np.pi), np.where(lo < -np.pi, np.pi, -np.inf)]
        parts_lo.append(np.where(hi > np.pi, -np.pi, np.inf))
        parts_hi.append(np.where(hi > np.pi, hi - 2 * np.pi, -np.inf))
        kk = np.broadcast_to(np.arange(obs.shape[0])[None, :], lo.shape)
        for plo, phi in zip(parts_lo, parts_hi, strict=True):
            a = np.searchsorted(flat, (plo + offset).ravel(), side="left")
            b = np.searchsorted(flat, (phi + offset).ravel(), side="right")
            count = np.maximum(b - a, 0)
            total = int(count.sum())
            if total == 0:
                continue
            start = np.cumsum(count) - count
            pos = np.repeat(a, count) + (np.arange(total) - np.repeat(start, count))
            i = rows[pos // M]
            j = order.ravel()[pos]
            yield i, j, np.repeat(kk.ravel(), count)


# --------------------------------------------------------------------------- the ranking


def _quantize(squared: np.ndarray) -> tuple[np.ndarray, int]:
    """Squared lengths as exact integers (float64), inf kept; and the tie-break factor K.

    Integers make assignment costs exact sums, so geometrically tied assignments are tied
    exactly and both methods break the tie the same way; scipy's solver then works in
    exact arithmetic (all values stay below 2^53 even after scaling by K).
    """
    N, M = squared.shape
    K = max(N, M) + 1
    q_max = float(2**53 // (8 * N * K))
    finite = squared[np.isfinite(squared)]
    top = float(finite.max()) if finite.size else 0.0
    # A power of two: the scaling is exact, so costs that are already integers (or share a
    # binary scale) keep their exact ties; only bits below the unit are rounded away.
    unit = 2.0 ** math.ceil(math.log2(top / q_max)) if top > 0.0 else 1.0
    with np.errstate(invalid="ignore"):
        q = np.rint(squared / unit)
    return q, K


def _lsa(cost: np.ndarray) -> np.ndarray | None:
    """Column of each row in an optimal assignment, or None when every one is forbidden."""
    try:
        _, cols = linear_sum_assignment(cost)
    except ValueError:
        return None
    return cols


def _normalize_duals(u: np.ndarray, v: np.ndarray, n: int) -> None:
    """Shift (u, v) in place so that v <= 0 with v = 0 on the unused columns (if any)."""
    if v.size > n:
        top = v.max()
        v -= top
        u += top


def _bf_duals(
    C: np.ndarray, X: np.ndarray, max_rounds: int = 200
) -> tuple[np.ndarray, np.ndarray] | None:
    """Optimal dual potentials (u, v) for the optimal assignment X of integer costs C.

    v are shortest-path distances in X's exchange graph (Bellman-Ford in vectorized
    rounds): an edge X_i -> j of weight c_ij - c_iX_i for every row i, and weight 0 from
    an unused column to any column (the zero-cost dummy rows that make C square). Then
    u_i = c_iX_i - v_Xi, every reduced cost c_ij - u_i - v_j is >= 0 and 0 on X, v <= 0
    and v = 0 on the unused columns. None when more than `max_rounds` rounds are needed.
    """
    n, m = C.shape
    rows = np.arange(n)
    own = C[rows, X]
    W = C - own[:, None]
    free = np.ones(m, dtype=bool)
    free[X] = False
    d = np.zeros(m)
    for _ in range(max_rounds):
        cand = (d[X][:, None] + W).min(axis=0)
        if free.any():
            cand = np.minimum(cand, d[free].min())
        new = np.minimum(d, cand)
        if np.array_equal(new, d):
            break
        d = new
    else:
        return None
    u = own - d[X]
    _normalize_duals(u, d, n)
    return u, d


def _is_unique_given_duals(C: np.ndarray, X: np.ndarray, u: np.ndarray, v: np.ndarray) -> bool:
    """Whether X is the only optimal assignment of C, given optimal duals (u, v).

    Every optimum uses only tight edges (zero reduced cost) and leaves unused only columns
    of v = 0, so a second optimum exists iff the graph of tight exchanges (column X_i ->
    column j for a tight edge (i, j); an unused column -> a hub -> a used column with
    v = 0) has a directed cycle, i.e. a strongly connected component of size > 1.
    """
    n, m = C.shape
    rows = np.arange(n)
    tight = (C - u[:, None] - v[None, :]) == 0.0
    tight[rows, X] = False
    src, dst = np.nonzero(tight)
    src = X[src]
    free = np.ones(m, dtype=bool)
    free[X] = False
    if free.any():
        hub = m  # stands for the interchangeable unused columns
        top = np.flatnonzero((v == 0.0) & ~free)
        unused = np.flatnonzero(free)
        src = np.concatenate([src, unused, np.full(top.size, hub)])
        dst = np.concatenate([dst, np.full(unused.size, hub), top])
    return not _has_cycle(m + 1, src, dst)


def _has_cycle(n_nodes: int, src: np.ndarray, dst: np.ndarray) -> bool:
    """Whether the directed graph with edges src -> dst has a cycle."""
    if src.size == 0:
        return False
    if src.size > 20_000:
        graph = coo_matrix((np.ones(src.size), (src, dst)), shape=(n_nodes, n_nodes)).tocsr()
        count, _ = connected_components(graph, directed=True, connection="strong")
        return count < n_nodes
    adj: dict[int, list[int]] = {}
    for a, b in zip(src.tolist(), dst.tolist(), strict=True):
        adj.setdefault(a, []).append(b)
    color = dict.fromkeys(adj, 0)  # 0 new, 1 on the DFS stack, 2 finished
    for root in adj:
        if color[root]:
            continue
        color[root] = 1
        stack = [(root, iter(adj[root]))]
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                color[node] = 2
                stack.pop()
            elif color.get(nxt, 2) == 1:
                return True
            elif color.get(nxt, 2) == 0:
                color[nxt] = 1
                stack.append((nxt, iter(adj[nxt])))
    return False


def _is_unique_optimum(C: np.ndarray, X: np.ndarray) -> bool:
    """Whether the optimal assignment X of C is the only optimum (False if undecided)."""
    duals = _bf_duals(C, X)
    return duals is not None and _is_unique_given_duals(C, X, *duals)


def _lexmin_from(C: np.ndarray, X: np.ndarray, K: int) -> np.ndarray:
    """The lexicographically smallest optimal assignment of C, given an optimal X.

    C is (n, m), n <= m, integer-valued with inf for forbidden entries; K > m. A solve
    with +1 on every entry at or right of X's column in its row (scaled by K so that it
    only breaks ties) proves X smallest when no optimum puts any row further left; if one
    does, the first undecided row is moved to its leftmost optimal column (+column index
    on that row, scaled likewise) and fixed, and the check repeats on the remaining rows
    (skipped when they have a unique optimum). Only reached with exact ties.
    """
    n, m = C.shape
    CK = C * float(K)
    result = X.copy()
    cols_free = np.ones(m, dtype=bool)
    col_index = np.arange(m)
    for row in range(n):
        avail = col_index[cols_free]
        sub = CK[row:][:, avail]
        rest = np.searchsorted(avail, result[row:])
        if row > 0 and _is_unique_optimum(C[row:][:, avail], rest):
            return result
        right = (np.arange(avail.size)[None, :] >= rest[:, None]).astype(float)
        check = _lsa(sub + right)
        if right[np.arange(n - row), check].sum() == n - row:
            return result
        first = sub.copy()
        first[0] += np.arange(avail.size)
        Y = _lsa(first)
        result[row:] = avail[Y]
        cols_free[result[row]] = False
    return result


def _solve_lexmin(
    C: np.ndarray, K: int
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None] | None:
    """Lexicographically smallest optimal assignment of C and its duals (None if unknown).

    None when every assignment uses a forbidden (inf) entry. One `linear_sum_assignment`
    solve and a uniqueness certificate in the generic case; see `_lexmin_from` for ties.
    """
    X = _lsa(C)
    if X is None:
        return None
    duals = _bf_duals(C, X)
    if duals is not None and _is_unique_given_duals(C, X, *duals):
        return X, duals
    X = _lexmin_from(C, X, K)
    return X, _bf_duals(C, X)


@dataclass
class _Node:
    """A subproblem of Murty's partition: robots < k fixed, `forbidden` pairs excluded."""

    k: int
    forbidden: tuple[tuple[int, int], ...]
    assignment: np.ndarray | None = None  # (N,) its lexicographically smallest optimum
    cost: int = 0
    u: np.ndarray | None = None  # optimal duals over all rows / columns (or None)
    v: np.ndarray | None = None
    parent: _Node | None = None


def _node_matrix(Cq: np.ndarray, node: _Node, prefix: np.ndarray) -> tuple:
    """The node's cost matrix: free rows x available columns, forbidden entries inf."""
    M = Cq.shape[1]
    avail = np.ones(M, dtype=bool)
    avail[prefix] = False
    cols = np.flatnonzero(avail)
    sub = Cq[node.k :][:, cols].copy()
    for robot, target in node.forbidden:
        sub[robot - node.k, np.searchsorted(cols, target)] = np.inf
    return sub, cols


def _reassign(Cq: np.ndarray, parent: _Node, node: _Node) -> bool:
    """Solve a child of `parent` by one shortest augmenting path (Miller, Stone, Cox 1997).

    The child fixes robots < k to the parent's targets and forbids (k, X_k) on top of the
    parent's constraints; the parent's duals stay feasible, so the child's optimum is the
    parent's assignment with row k re-matched along a shortest alternating path in the
    reduced costs (Dijkstra, nonnegative weights; an unused column is held by a zero-cost
    dummy row). Fills node.assignment, cost, u, v; False if the child is infeasible.
    """
    X = parent.assignment
    u, v = parent.u, parent.v
    N, M = Cq.shape
    k = node.k
    avail = np.ones(M, dtype=bool)
    avail[X[:k]] = False
    forb: dict[int, list[int]] = {}
    for robot, target in node.forbidden:
        forb.setdefault(robot, []).append(target)
    owner = np.full(M, -1)
    owner[X[k + 1 :]] = np.arange(k + 1, N)
    sink = X[k]

    def reduced(row: int) -> np.ndarray:
        rc = Cq[row] - u[row] - v
        rc[~avail] = np.inf
        for target in forb.get(row, ()):
            rc[target] = np.inf
        return rc

    dist = reduced(k)
    via = np.full(M, -1)  # -1: reached directly from row k
    done = ~avail
    while True:
        j = int(np.argmin(np.where(done, np.inf, dist)))
        if not np.isfinite(dist[j]) or done[j]:
            return False
        if j == sink:
            break
        done[j] = True
        h = owner[j]
        rc = reduced(h) if h >= 0 else v[j] - v  # a dummy row: reduced cost v_f - v_j'
        rc = np.where(avail, rc, np.inf)
        cand = dist[j] + (rc - rc[j])
        better = (cand < dist) & ~done
        dist[better] = cand[better]
        via[better] = j
    delta = dist[sink]
    Y = X.copy()
    col = sink
    while True:
        prev = via[col]
        if prev < 0:
            Y[k] = col
            break
        h = owner[prev]
        if h >= 0:
            Y[h] = col
        col = prev
    scanned = done & avail
    v2 = v.copy()
    v2[scanned] -= delta - dist[scanned]
    rows = np.arange(N)
    u2 = u.copy()
    u2[k:] = Cq[rows[k:], Y[k:]] - v2[Y[k:]]
    if avail.sum() > N - k:
        top = v2[avail].max()
        v2 -= top
        u2 += top
    node.assignment = Y
    node.cost = int(Cq[rows, Y].sum())
    node.u, node.v = u2, v2
    return True


def _solve_node(Cq: np.ndarray, K: int, node: _Node) -> bool:
    """Fill node with its lexicographically smallest optimum; False if infeasible."""
    parent = node.parent
    N, M = Cq.shape
    prefix = parent.assignment[: node.k] if parent is not None else np.zeros(0, dtype=np.int64)
    sub, cols = _node_matrix(Cq, node, prefix)
    if parent is not None and parent.u is not None:
        if not _reassign(Cq, parent, node):
            return False
        X = np.searchsorted(cols, node.assignment[node.k :])
        if _is_unique_given_duals(sub, X, node.u[node.k :], node.v[cols]):
            return True
        X = _lexmin_from(sub, X, K)
        duals = _bf_duals(sub, X)
    else:
        solved = _solve_lexmin(sub, K)
        if solved is None:
            return False
        X, duals = solved
    a = np.concatenate([np.asarray(prefix, dtype=np.int64), cols[X]])
    node.assignment = a
    node.cost = int(Cq[np.arange(N), a].sum())
    node.u = node.v = None
    if duals is not None:
        node.u = np.zeros(N)
        node.v = np.zeros(M)
        node.u[node.k :] = duals[0]
        node.v[cols] = duals[1]
    return True


def _murty(Cq: np.ndarray, K: int) -> Iterator[np.ndarray]:
    """Assignments in ascending (cost, tuple) order, lazily (Murty 1968, partitioning).

    A solved node's children get a lower bound, the parent's cost plus the smallest
    reduced cost left to the newly forbidden robot, and are solved only when that bound
    reaches the top of the heap (bounds sort before solved nodes of equal cost, so ties
    still come out in tuple order).
    """
    N = Cq.shape[0]
    counter = 0
    heap: list = []
    root = _Node(0, ())
    if _solve_node(Cq, K, root):
        heap.append((root.cost, 1, tuple(int(x) for x in root.assignment), root))
    while heap:
        entry = heapq.heappop(heap)
        node = entry[3]
        if entry[1] == 0:
            if _solve_node(Cq, K, node):
                a = tuple(int(x) for x in node.assignment)
                heapq.heappush(heap, (node.cost, 1, a, node))
            continue
        X = node.assignment
        yield X.copy()
        avail = np.ones(Cq.shape[1], dtype=bool)
        avail[X[: node.k]] = False
        for k in range(node.k, N):
            forbidden = tuple(f for f in node.forbidden if f[0] >= k) + ((k, int(X[k])),)
            child = _Node(k, forbidden, parent=node)
            row = Cq[k].copy()
            row[~avail] = np.inf
            for robot, target in forbidden:
                if robot == k:
                    row[target] = np.inf
            if np.isfinite(row).any():
                bound = node.cost
                if node.u is not None:
                    bound += int((row - node.u[k] - node.v).min())
                counter += 1
                heapq.heappush(heap, (bound, 0, counter, child))
            avail[X[k]] = False


def _enumerate(Cq: np.ndarray) -> Iterator[np.ndarray]:
    """All injective assignments sorted by (cost, tuple): the paper's literal procedure."""
    N, M = Cq.shape
    A = np.arange(M, dtype=np.int64)[:, None]  # lexicographic order, kept by construction
    for k in range(1, N):
        used = np.zeros((A.shape[0], M), dtype=bool)
        np.put_along_axis(used, A, True, axis=1)
        rest = np.nonzero(~used)[1].reshape(A.shape[0], M - k)
        A = np.concatenate([np.repeat(A, M - k, axis=0), rest.reshape(-1, 1)], axis=1)
    cost = np.zeros(A.shape[0])
    for i in range(N):
        cost += Cq[i, A[:, i]]
    keep = np.flatnonzero(np.isfinite(cost))
    order = keep[np.argsort(cost[keep], kind="stable")]
    for idx in order:
        yield A[idx].copy()


def _num_assignments(N: int, M: int) -> int:
    return math.perm(M, N)


def assignments_in_rank_order(
    squared_lengths: np.ndarray, method: str = "ranked"
) -> Iterator[np.ndarray]:
    """Assignments of N robots to M targets by ascending ||A_k||_F (Sec. 3.1 of the paper).

    The cost of an assignment is the sum of the selected squared path lengths, i.e. the
    squared Frobenius norm of the paper's allocation matrix A_k. Costs are rounded to
    integer multiples of the smallest power of two u >= max(squared_lengths) / Q,
    Q = floor(2^53 / (8 N (max(N, M) + 1))) (about 1e9 for N = M = 1000), so that sums
    are exact; ties are broken by the assignment tuple, lexicographically. Both methods
    yield the identical sequence.

    Args:
        squared_lengths: (N, M), N <= M, squared path lengths; inf forbids a pair.
        method: "enumerate" (all assignments, sorted: the paper's procedure) or "ranked"
            (Murty's k-best assignment over scipy's linear_sum_assignment, lazily).

    Yields:
        (N,) int arrays, assignment[i] = target of robot i.
    """
    Cq, K = _quantize(np.asarray(squared_lengths, dtype=float))
    if method == "enumerate":
        return _enumerate(Cq)
    if method == "ranked":
        return _murty(Cq, K)
    raise UserError(f"method: unknown method {method!r}; choose 'ranked' or 'enumerate'")


# ---------------------------------------------------------- Eq. (3): the collision check


def _segments(starts: np.ndarray, ends: np.ndarray, speeds: np.ndarray):
    d = ends - starts
    L = np.hypot(d[:, 0], d[:, 1])
    moving = L > 0.0
    safe = np.where(moving, L, 1.0)
    u = d / safe[:, None]
    vel = u * np.where(moving, speeds, 0.0)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        T = np.where(moving, L / np.where(speeds > 0.0, speeds, 1.0), 0.0)
    return vel, T


def _clamped_argmin(rx, ry, wx, wy, tmax):
    """argmin over s in [0, tmax] of |r + w s| (vectorized)."""
    ww = wx * wx + wy * wy
    num = -(rx * wx + ry * wy)
    s = np.divide(num, ww, out=np.zeros_like(num), where=ww > 0.0)
    return np.clip(s, 0.0, tmax)


def _pair_phases(starts, ends, speeds, i, j):
    vel, T = _segments(starts, ends, speeds)
    rx = starts[i, 0] - starts[j, 0]
    ry = starts[i, 1] - starts[j, 1]
    wx = vel[i, 0] - vel[j, 0]
    wy = vel[i, 1] - vel[j, 1]
    t1 = np.minimum(T[i], T[j])
    t2 = np.maximum(T[i], T[j])
    # After t1 only the robot that arrives later moves.
    i_later = T[i] > T[j]
    w2x = np.where(i_later, vel[i, 0], -vel[j, 0])
    w2y = np.where(i_later, vel[i, 1], -vel[j, 1])
    r1x = rx + wx * t1
    r1y = ry + wy * t1
    return (rx, ry, wx, wy, t1), (r1x, r1y, w2x, w2y, t2 - t1)


def _all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, 1)


def closest_approach(
    starts: np.ndarray,
    ends: np.ndarray,
    speeds: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimum distance over t >= 0 of every pair of robots. Implements Eq. (3).

    Robot i moves p_i(t) = s_i + v_i t (cos th_i, sin th_i) (signed cos and sin) on the
    straight segment to its end e_i, arrives at T_i = |e_i - s_i| / v_i and stays there.
    The relative position is piecewise linear in t: both moving on [0, min T], one stopped
    on [min T, max T], both stopped afterwards (constant, equal to its value at max T). On
    each piece the squared distance is a quadratic in t, minimized in closed form.

    Args:
        starts: (N, 2) [m].
        ends: (N, 2) [m].
        speeds: (N,) [m/s], positive for robots with ends != starts.
        pairs: (i, j) index arrays; default all pairs i < j in np.triu_indices(N, 1)
            order (the order of scipy's pdist).

    Returns:
        (dmin, tmin): per pair the minimum distance [m] and the earliest time it is reached [s].
    """
    S = np.asarray(starts, dtype=float)
    E = np.asarray(ends, dtype=float)
    v = np.broadcast_to(np.asarray(speeds, dtype=float), (S.shape[0],))
    i, j = _all_pairs(S.shape[0]) if pairs is None else pairs
    (rx, ry, wx, wy, t1), (r1x, r1y, w2x, w2y, dt2) = _pair_phases(S, E, v, i, j)
    sa = _clamped_argmin(rx, ry, wx, wy, t1)
    da = np.hypot(rx + wx * sa, ry + wy * sa)
    sb = _clamped_argmin(r1x, r1y, w2x, w2y, dt2)
    db = np.hypot(r1x + w2x * sb, r1y + w2y * sb)
    first = da <= db
    return np.where(first, da, db), np.where(first, sa, t1 + sb)


def _entry_time(rx, ry, wx, wy, tmax, D):
    """First s in [0, tmax] with |r + w s| < D, nan if none (vectorized)."""
    c = rx * rx + ry * ry - D * D
    a = wx * wx + wy * wy
    b = 2.0 * (rx * wx + ry * wy)
    disc = b * b - 4.0 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    hit = (a > 0.0) & (disc > 0.0) & (root >= 0.0) & (root <= tmax)
    out = np.where(hit, root, np.nan)
    return np.where(c < 0.0, 0.0, out)


def first_collision(
    starts: np.ndarray, ends: np.ndarray, speeds: np.ndarray, safety_distance: float
) -> Collision | None:
    """The pair that first comes closer than `safety_distance`, or None. Implements Eq. (3).

    Uses the motion model of `closest_approach`. Among the colliding pairs the one whose
    distance drops below the safety distance earliest is returned (ties: smallest (i, j)).
    """
    S = np.asarray(starts, dtype=float)
    E = np.asarray(ends, dtype=float)
    v = np.broadcast_to(np.asarray(speeds, dtype=float), (S.shape[0],))
    i, j = _all_pairs(S.shape[0])
    dmin, tmin = closest_approach(S, E, v, (i, j))
    hit = np.flatnonzero(dmin < safety_distance)
    if hit.size == 0:
        return None
    i, j, dmin, tmin = i[hit], j[hit], dmin[hit], tmin[hit]
    (rx, ry, wx, wy, t1), (r1x, r1y, w2x, w2y, dt2) = _pair_phases(S, E, v, i, j)
    ta = _entry_time(rx, ry, wx, wy, t1, safety_distance)
    tb = t1 + _entry_time(r1x, r1y, w2x, w2y, dt2, safety_distance)
    enter = np.where(np.isnan(ta), tb, ta)
    enter = np.where(np.isnan(enter), tmin, enter)  # round-off at a grazing approach
    k = int(np.argmin(enter))
    return Collision(int(i[k]), int(j[k]), float(enter[k]), float(dmin[k]), float(tmin[k]))


def detour_collision(
    allocation: Allocation, safety_distance: float, resolution: float = DETOUR_CHECK_RESOLUTION
) -> Collision | None:
    """The first pair closer than `safety_distance` along the allocated paths, or None.

    Eq. (3) checks straight segments; a robot on an Eq. (2) detour leaves its segment by
    up to the detour radius, so two robots whose segments are safely apart can meet on
    a detour. Every pair with at least one detouring robot is sampled along
    `path_point` every `resolution` / (2 max speed) seconds (so a pair's distance
    changes by at most `resolution` between samples) until every robot has arrived.
    Used by `allocate(collision_model="paths")`, the padded detours of docs/allocation.md.

    Returns:
        The pair that first comes too close (time = its first sample below the safety
        distance; min_distance, min_time = its closest sampled approach), else None.
    """
    movers = np.flatnonzero([len(d) > 0 for d in allocation.detours])
    n = allocation.path_lengths.shape[0]
    vmax = float(np.max(allocation.speeds, initial=0.0))
    if movers.size == 0 or n < 2 or vmax <= 0.0:
        return None
    end = float(np.max(allocation.arrival_times))
    dt = resolution / (2.0 * vmax)
    times = np.append(np.arange(0.0, end, dt), end)
    first: dict[tuple[int, int], float] = {}
    closest: dict[tuple[int, int], tuple[float, float]] = {}
    step = max(1, 2_000_000 // (movers.size * n))
    for a in range(0, times.size, step):
        tc = times[a : a + step]
        xy = np.stack([path_point(allocation, float(tt))[0] for tt in tc])
        rel = xy[:, movers][:, :, None, :] - xy[:, None, :, :]
        d = np.hypot(rel[..., 0], rel[..., 1])
        d[:, np.arange(movers.size), movers] = np.inf
        for k, m, j in zip(*np.nonzero(d < safety_distance), strict=True):
            pair = (min(int(movers[m]), int(j)), max(int(movers[m]), int(j)))
            first.setdefault(pair, float(tc[k]))
        low = d.min(axis=0)
        when = tc[d.argmin(axis=0)]
        for m, j in zip(*np.nonzero(low < safety_distance), strict=True):
            pair = (min(int(movers[m]), int(j)), max(int(movers[m]), int(j)))
            if pair not in closest or low[m, j] < closest[pair][0]:
                closest[pair] = (float(low[m, j]), float(when[m, j]))
    if not first:
        return None
    i, j = min(first, key=lambda p: (first[p], p))
    dmin, tmin = closest[(i, j)]
    return Collision(i, j, first[(i, j)], dmin, tmin)


# ----------------------------------------------------------------------- path geometry


def _layout_chords(tau: np.ndarray, r: np.ndarray, L: float) -> np.ndarray:
    """Start arc lengths of the detour chords [a_k, a_k + 2 r_k], sorted by foot point.

    Each chord is centred on the obstacle's foot point when it fits; otherwise it slides
    along the segment just enough to stay on it and not overlap its neighbours (forward
    pass, then backward pass; feasible because sum(2 r) <= L is checked beforehand).
    """
    w = 2.0 * r
    a = tau - r
    end = 0.0
    for k in range(a.size):
        a[k] = max(a[k], end)
        end = a[k] + w[k]
    end = L
    for k in range(a.size - 1, -1, -1):
        a[k] = min(a[k], end - w[k])
        end = a[k]
    return a


def _robot_pieces(s: np.ndarray, e: np.ndarray, hits: list[tuple[float, int, float, float]]):
    """Pieces (kind, s0, length, origin, direction, heading0, radius, turn) and detours.

    `hits` are the crossed obstacles as (foot point arc length, index, radius, signed
    offset of the centre from the line), decided by `_crossing` exactly as for the cost.
    """
    d = e - s
    L = float(np.hypot(d[0], d[1]))
    u = d / L
    n = np.array([-u[1], u[0]])
    heading = math.atan2(u[1], u[0])
    hits.sort()
    taus = np.array([h[0] for h in hits])
    radii = np.array([h[2] for h in hits])
    a = _layout_chords(taus, radii, L)
    pieces = []
    pos = 0.0
    arc_start_angle = math.atan2(-u[1], -u[0])
    for (_, _, r, side), ak in zip(hits, a, strict=True):
        if ak > pos:
            pieces.append((LINE, pos, ak - pos, s + pos * u, u, heading, 1.0, 0.0))
        bulge = -1.0 if side > 0.0 else 1.0  # away from the centre; left if on the line
        centre = s + (ak + r) * u
        turn = -bulge  # bulging left means turning clockwise around the chord's centre
        pieces.append((ARC, ak, math.pi * r, centre, n, arc_start_angle, r, turn))
        pos = ak + 2.0 * r
    if L > pos or not pieces:
        pieces.append((LINE, pos, L - pos, s + pos * u, u, heading, 1.0, 0.0))
    # Arc lengths along the Eq. (2) path, not along the segment.
    s0 = 0.0
    out = []
    for p in pieces:
        out.append((p[0], s0, *p[2:]))
        s0 += p[2]
    return out, tuple(h[1] for h in hits)


def _build_geometry(
    starts: np.ndarray, ends: np.ndarray, obstacles: np.ndarray
) -> tuple[PathGeometry, tuple[tuple[int, ...], ...]]:
    N = starts.shape[0]
    hits: dict[int, list[tuple[float, int, float, float]]] = {}
    for k, (ox, oy, r) in enumerate(obstacles):
        crossed, tau, side, _ = _crossing(
            starts[:, 0], starts[:, 1], ends[:, 0], ends[:, 1], ox, oy, r
        )
        for i in np.flatnonzero(crossed):
            hits.setdefault(int(i), []).append((float(tau[i]), k, float(r), float(side[i])))
    d = ends - starts
    L = np.hypot(d[:, 0], d[:, 1])
    u = np.where((L > 0.0)[:, None], d / np.where(L > 0.0, L, 1.0)[:, None], [1.0, 0.0])
    per_robot: dict[int, list] = {}
    detours: list[tuple[int, ...]] = [()] * N
    for i, robot_hits in hits.items():
        per_robot[i], detours[i] = _robot_pieces(starts[i], ends[i], robot_hits)
    P = max([1] + [len(p) for p in per_robot.values()])
    kind = np.zeros((N, P), dtype=np.int8)
    s0 = np.full((N, P), np.inf)
    length = np.zeros((N, P))
    origin = np.zeros((N, P, 2))
    direction = np.zeros((N, P, 2))
    heading0 = np.zeros((N, P))
    radius = np.ones((N, P))
    turn = np.zeros((N, P))
    # Straight paths (the common case), vectorized: one line piece.
    s0[:, 0] = 0.0
    length[:, 0] = L
    origin[:, 0] = starts
    direction[:, 0] = u
    heading0[:, 0] = np.arctan2(u[:, 1], u[:, 0])
    final = heading0[:, 0].copy()
    for i, pieces in per_robot.items():
        for k, (kd, a, ln, org, dr, h0, r, tn) in enumerate(pieces):
            kind[i, k] = kd
            s0[i, k] = a
            length[i, k] = ln
            origin[i, k] = org
            direction[i, k] = dr
            heading0[i, k] = h0
            radius[i, k] = r
            turn[i, k] = tn
        kd, _, ln, _, _, h0, r, tn = pieces[-1]
        final[i] = h0 if kd == LINE else _wrap(h0 + tn * ln / r + tn * math.pi / 2.0)
    geometry = PathGeometry(kind, s0, length, origin, direction, heading0, radius, turn, final)
    for value in vars(geometry).values():
        value.setflags(write=False)
    return geometry, tuple(detours)


def _wrap(angle):
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def path_point(
    allocation: Allocation, t: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reference of every robot on its allocated path at time t (Sec. 3.1, Eq. (2), (3)).

    Robot i moves along its path (straight pieces and the detour semicircles of Eq. (2))
    at `allocation.speeds[i]` from its start at t = 0 and stops at its target at
    `allocation.arrival_times[i]` (speed 0, yaw rate 0, heading kept). Times t < 0 are
    treated as t = 0. Vectorized over robots; costs O(N P) with P pieces per robot.

    Args:
        allocation: the result of `allocate`.
        t: time since the start of the initialization [s].

    Returns:
        xy (N, 2) [m], heading (N,) [rad] in [-pi, pi), speed (N,) [m/s], yaw_rate (N,)
        [rad/s] (+-speed/r on an arc, 0 on a line).
    """
    g = allocation.geometry
    t = max(float(t), 0.0)
    v = allocation.speeds
    lengths = allocation.path_lengths
    s = np.minimum(v * t, lengths)
    rows = np.arange(lengths.shape[0])
    idx = np.count_nonzero(g.s0 <= s[:, None], axis=1) - 1
    ds = s - g.s0[rows, idx]
    arc = g.kind[rows, idx] == ARC
    origin = g.origin[rows, idx]
    direction = g.direction[rows, idx]
    h0 = g.heading0[rows, idx]
    radius = g.radius[rows, idx]
    turn = g.turn[rows, idx]
    phi = h0 + turn * ds / radius
    line_xy = origin + ds[:, None] * direction
    arc_xy = origin + radius[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    xy = np.where(arc[:, None], arc_xy, line_xy)
    heading = np.where(arc, _wrap(phi + turn * (np.pi / 2.0)), h0)
    yaw_rate = np.where(arc, turn * v / radius, 0.0)
    arrived = t >= allocation.arrival_times
    xy[arrived] = allocation.targets_assigned[arrived]
    heading = np.where(arrived, g.final_heading, heading)
    speed = np.where(arrived, 0.0, v)
    yaw_rate = np.where(arrived, 0.0, yaw_rate)
    return xy, heading, speed, yaw_rate


# ---------------------------------------------------------------------------- allocate


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


def _make_allocation(
    starts: np.ndarray,
    ends: np.ndarray,
    assignment: np.ndarray,
    lengths: np.ndarray,
    speeds: np.ndarray,
    init_time: float,
    obstacles: np.ndarray,
    *,
    rank: int,
    candidates_checked: int,
    min_separation: float,
    timing: str,
    method: str,
    speed: float,
    safety_distance: float,
) -> Allocation:
    geometry, detours = _build_geometry(starts, ends, obstacles)
    straight = np.hypot(*(ends - starts).T)
    with np.errstate(divide="ignore", invalid="ignore"):
        arrival = np.where(lengths > 0.0, lengths / np.where(speeds > 0, speeds, 1.0), 0.0)
    return Allocation(
        assignment=_readonly(assignment.astype(np.int64)),
        path_lengths=_readonly(lengths),
        straight_lengths=_readonly(straight),
        total_path=float(lengths.sum()),
        longest_path=float(lengths.max()),
        init_time=float(init_time),
        speeds=_readonly(speeds),
        arrival_times=_readonly(arrival),
        frobenius_norm=float(np.sqrt(np.sum(lengths**2))),
        rank=rank,
        candidates_checked=candidates_checked,
        min_separation=min_separation,
        starts=_readonly(starts),
        targets_assigned=_readonly(ends),
        obstacles=_readonly(obstacles),
        detours=detours,
        timing=timing,
        method=method,
        speed=float(speed),
        safety_distance=float(safety_distance),
        geometry=geometry,
    )


def _speeds_for(lengths: np.ndarray, speed: float, timing: str) -> tuple[np.ndarray, float]:
    init_time = float(lengths.max()) / speed
    if timing == "constant_speed":
        return np.full(lengths.shape, speed), init_time
    if init_time == 0.0:
        return np.zeros(lengths.shape), 0.0
    return lengths / init_time, init_time


def allocate(
    starts: np.ndarray,
    targets: np.ndarray,
    *,
    speed: float,
    safety_distance: float,
    obstacles: Sequence[Sequence[float]] = (),
    method: str = "ranked",
    timing: str = "constant_speed",
    max_candidates: int = 100_000,
    collision_model: str = "straight",
) -> Allocation:
    """Assign targets to robots and plan the initialization paths. Implements Sec. 3.1.

    The paper's Figure 1: path lengths by Eq. (1)-(2); assignments in ascending order of
    ||A_k||_F (sum of squared path lengths, ties broken by the assignment tuple); the first
    one whose straight-line motions (Eq. (3), signed cos and sin) keep every pair of
    robots at least `safety_distance` apart at all times is returned.

    Args:
        starts: (N, 2) robot start points [m].
        targets: (M, 2) target points, M >= N, pairwise distinct [m].
        speed: v of Eq. (3) [m/s], > 0.
        safety_distance: two robot centres closer than this at the same time collide [m].
        obstacles: rows (x, y, influence radius) [m]; no start or target inside a circle.
        method: "ranked" (Murty k-best, scales to 1000 robots) or "enumerate" (the paper's
            literal enumeration, N <= 9).
        timing: "constant_speed" (the paper: every robot at `speed`) or "synchronized"
            (robot i at path_length_i / init_time, so all arrive at init_time; CAPT).
        max_candidates: give up after this many colliding assignments.
        collision_model: "straight" (the paper's Eq. (3): straight start -> target
            segments) or "paths": in addition, pairs with a robot on an Eq. (2) detour
            are checked along the allocated paths (`detour_collision`).

    Raises:
        UserError: on bad input (the message names the field) or when no collision-free
            assignment is found.
    """
    S = _as_rows("starts", starts, 2)
    T = _as_rows("targets", targets, 2)
    v = _check_number("speed", speed, positive=True)
    D = _check_number("safety_distance", safety_distance, positive=False)
    obs = _validate_obstacles(obstacles)
    if method not in METHODS:
        raise UserError(f"method: unknown method {method!r}; choose 'ranked' or 'enumerate'")
    if collision_model not in COLLISION_MODELS:
        raise UserError(
            f"collision_model: unknown {collision_model!r}; choose 'straight' or 'paths'"
        )
    if timing not in TIMINGS:
        raise UserError(
            f"timing: unknown timing {timing!r}; choose 'constant_speed' or 'synchronized'"
        )
    if isinstance(max_candidates, bool) or not isinstance(max_candidates, int | np.integer):
        raise UserError(f"max_candidates: must be a positive integer, got {max_candidates!r}")
    if max_candidates < 1:
        raise UserError(f"max_candidates: must be a positive integer, got {max_candidates}")
    N, M = S.shape[0], T.shape[0]
    if M < N:
        raise UserError(
            f"targets: {M} target points for {N} robots; need at least as many targets as robots"
        )
    pair = _first_coincident_pair(T)
    if pair is not None:
        raise UserError(
            f"targets: target points {pair[0]} and {pair[1]} coincide at {_fmt_point(T[pair[0]])}"
        )
    pair = _first_coincident_pair(S)
    if pair is not None:
        raise UserError(
            f"starts: robots {pair[0]} and {pair[1]} start at the same point "
            f"{_fmt_point(S[pair[0]])}"
        )
    _check_outside_obstacles("starts", S, obs)
    _check_outside_obstacles("targets", T, obs)
    if method == "enumerate":
        count = _num_assignments(N, M)
        if N > ENUMERATE_MAX_ROBOTS:
            raise UserError(
                f"method: 'enumerate' lists every assignment and is limited to "
                f"{ENUMERATE_MAX_ROBOTS} robots, got {N}; use method 'ranked'"
            )
        if count > ENUMERATE_MAX_ASSIGNMENTS:
            raise UserError(
                f"method: 'enumerate' would list {count} assignments of {N} robots to {M} "
                f"targets (limit {ENUMERATE_MAX_ASSIGNMENTS}); use method 'ranked'"
            )
    pairs = _all_pairs(N)
    if D > 0.0 and N > 1:
        gap = np.hypot(*(S[pairs[0]] - S[pairs[1]]).T)
        close = np.flatnonzero(gap < D)
        if close.size:
            k = int(close[0])
            raise UserError(
                f"starts: robots {pairs[0][k]} and {pairs[1][k]} start {_fmt(gap[k])} m apart, "
                f"closer than safety_distance {_fmt(D)} m, so every assignment collides at t = 0"
            )

    lengths = path_length_matrix(S, T, obs)
    blocked = np.flatnonzero(~np.isfinite(lengths).any(axis=1))
    if blocked.size:
        i = int(blocked[0])
        raise UserError(
            f"starts[{i}] = {_fmt_point(S[i])}: every straight path to a target crosses "
            "obstacles whose detour semicircles (Eq. (2)) do not fit on it"
        )
    rows = np.arange(N)
    checked = 0
    exhausted = True
    best_collision: Collision | None = None
    for a in assignments_in_rank_order(lengths**2, method):
        checked += 1
        ends = T[a]
        l_sel = lengths[rows, a]
        speeds, init_time = _speeds_for(l_sel, v, timing)
        dmin, _ = closest_approach(S, ends, speeds, pairs)
        if not (dmin < D).any():
            candidate = _make_allocation(
                S,
                ends,
                a,
                l_sel,
                speeds,
                init_time,
                obs,
                rank=checked - 1,
                candidates_checked=checked,
                min_separation=float(dmin.min()) if dmin.size else math.inf,
                timing=timing,
                method=method,
                speed=v,
                safety_distance=D,
            )
            if collision_model == "straight" or not any(candidate.detours):
                return candidate
            along = detour_collision(candidate, D)
            if along is None:
                return candidate
            if best_collision is None:
                best_collision = along
        elif best_collision is None:
            best_collision = first_collision(S, ends, speeds, D)
        if checked >= max_candidates:
            exhausted = False
            break
    if checked == 0:
        raise UserError(
            "obstacles: no assignment of the robots to distinct targets has only paths whose "
            "detour semicircles (Eq. (2)) fit on their segments"
        )
    c = best_collision
    assert c is not None
    detail = (
        f"the best one collides: robots {c.i} and {c.j} come within {_fmt(c.min_distance)} m "
        f"at t = {_fmt(c.min_time)} s"
    )
    if not exhausted:
        raise UserError(
            f"max_candidates: no collision-free assignment was found among {checked} "
            f"candidates; {detail}; raise max_candidates or lower safety_distance "
            f"({_fmt(D)} m)"
        )
    raise UserError(
        f"safety_distance: no collision-free assignment was found among {checked} "
        f"candidates (all assignments); {detail}; lower safety_distance ({_fmt(D)} m)"
    )


def identity_allocation(starts: np.ndarray, targets: np.ndarray, speed: float) -> Allocation:
    """Robot i takes target i with no initialization phase (allocation switched off).

    The paths have zero length: `path_point` returns the targets with speed 0 and heading
    0, `init_time` is 0, so tracking of the formation starts at t = 0 from the starts.
    `straight_lengths` still hold the start -> target distances.
    """
    S = _as_rows("starts", starts, 2)
    T = _as_rows("targets", targets, 2)
    if T.shape[0] != S.shape[0]:
        raise UserError(
            f"targets: {T.shape[0]} target points for {S.shape[0]} robots; "
            "the identity allocation needs one target per robot"
        )
    N = S.shape[0]
    zeros = np.zeros(N)
    alloc = _make_allocation(
        T,
        T,
        np.arange(N),
        zeros,
        zeros,
        0.0,
        np.zeros((0, 3)),
        rank=0,
        candidates_checked=0,
        min_separation=math.inf,
        timing="constant_speed",
        method="identity",
        speed=float(speed),
        safety_distance=0.0,
    )
    straight = _readonly(np.hypot(*(T - S).T))
    return replace(alloc, starts=_readonly(S), straight_lengths=straight)
