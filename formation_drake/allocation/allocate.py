"""The target-point allocation itself: validation, ranking, collision check (Sec. 3.1, Fig. 1).

`allocate` follows the paper's Figure 1: path lengths (Eq. (1)-(2)), assignments in
ascending ||A_k||_F, and the first one whose motions pass the collision check of
Eq. (3); `identity_allocation` is the allocation switched off (robot i takes target i).
Every error a caller can cause is a `UserError` that names the argument.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from formation_drake.allocation.collision import (
    _all_pairs,
    closest_approach,
    detour_collision,
    first_collision,
)
from formation_drake.allocation.paths import _build_geometry, path_length_matrix
from formation_drake.allocation.ranking import _num_assignments, assignments_in_rank_order
from formation_drake.allocation.result import Allocation, Collision
from formation_drake.errors import UserError

METHODS = ("ranked", "enumerate")
TIMINGS = ("constant_speed", "synchronized")
COLLISION_MODELS = ("straight", "paths")
# The paper's enumeration lists every injective assignment; beyond these it is refused.
ENUMERATE_MAX_ROBOTS = 9
ENUMERATE_MAX_ASSIGNMENTS = math.factorial(10)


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
