"""Assignments of N robots to M targets in ascending cost: the paper's ranking (Sec. 3.1).

Generic k-best assignment, no geometry: `assignments_in_rank_order` yields every
injective assignment in ascending order of the sum of its selected costs, either by the
paper's literal enumeration or lazily by Murty's k-best assignment algorithm over
`scipy.optimize.linear_sum_assignment`. Costs are quantized to exact integers so that
both methods produce the identical sequence, ties included.

Because the sequences are identical, "ranked" lists a small problem (at most
`RANKED_ENUMERATES` assignments, e.g. the paper's 3 robots on 3 targets: 6) by the
enumeration: the same assignments in the same order, without importing scipy's
optimizer (0.3 s of CPU on the project's benchmark machine, more than the allocation
itself; docs/performance.md). scipy is imported where Murty's algorithm first needs it.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from formation_drake.errors import UserError

# "ranked" enumerates problems with at most this many assignments (7! = 5040: every
# assignment of 7 robots to 7 targets, a (5040, 7) array): identical sequence, no scipy.
RANKED_ENUMERATES = math.factorial(7)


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
    from scipy.optimize import linear_sum_assignment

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
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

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
            (Murty's k-best assignment over scipy's linear_sum_assignment, lazily;
            a problem of at most `RANKED_ENUMERATES` assignments is enumerated, which
            yields the same sequence).

    Yields:
        (N,) int arrays, assignment[i] = target of robot i.
    """
    Cq, K = _quantize(np.asarray(squared_lengths, dtype=float))
    if method == "enumerate":
        return _enumerate(Cq)
    if method == "ranked":
        if _num_assignments(*Cq.shape) <= RANKED_ENUMERATES:
            return _enumerate(Cq)
        return _murty(Cq, K)
    raise UserError(f"method: unknown method {method!r}; choose 'ranked' or 'enumerate'")
