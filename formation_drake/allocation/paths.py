"""Path lengths of Eq. (1)-(2) and the allocated paths with their detour semicircles.

`path_length_matrix` gives every start -> target length (Eq. (1), plus (pi - 2) r per
obstacle crossed, Eq. (2)); `detour_circles` pads the obstacles' circles (docs/allocation.md,
"Padded detours"); `path_point` is the reference of every robot along its allocated path,
lines and semicircles, during the initialization (Sec. 3.1 of the paper).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np

from formation_drake.allocation.result import ARC, LINE, Allocation, PathGeometry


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
