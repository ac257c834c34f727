"""The collision check of Eq. (3): robots on straight segments at constant speed.

`closest_approach` gives every pair's exact minimum distance in closed form (signed cos
and sin, each robot stops at its target); `first_collision` the pair that first comes
closer than the safety distance; `detour_collision` samples the pairs whose robots leave
their segments on an Eq. (2) detour (docs/allocation.md, "Padded detours").
"""

from __future__ import annotations

import numpy as np

from formation_drake.allocation.paths import path_point
from formation_drake.allocation.result import Allocation, Collision

# Largest change of a pair's distance between two samples of `detour_collision` [m].
DETOUR_CHECK_RESOLUTION = 0.005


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
