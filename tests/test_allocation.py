"""Tests of the target-point allocation (Sec. 3.1, Eq. (1)-(3), Fig. 1; docs/allocation.md)."""

from __future__ import annotations

import dataclasses
import itertools
import math
import re

import numpy as np
import pytest

from formation_drake import allocation as al
from formation_drake.allocation import (
    allocate,
    assignments_in_rank_order,
    closest_approach,
    first_collision,
    identity_allocation,
    path_length_matrix,
    path_point,
)
from formation_drake.errors import UserError

# --------------------------------------------------------------- independent references


def _ref_length(s, e, obstacles) -> float:
    """Eq. (1)/(2) written independently: point-to-segment distance < r adds (pi - 2) r."""
    s, e = np.asarray(s, float), np.asarray(e, float)
    length = math.dist(s, e)
    for ox, oy, r in obstacles:
        c = np.array([ox, oy])
        d = e - s
        t = np.clip(np.dot(c - s, d) / np.dot(d, d), 0.0, 1.0) if length > 0 else 0.0
        if np.linalg.norm(s + t * d - c) < r:
            length += (math.pi - 2.0) * r
    return length


def _sampled_positions(starts, ends, speeds, times):
    """(T, N, 2) positions of Eq. (3): straight at constant speed, then stopped."""
    starts, ends = np.asarray(starts, float), np.asarray(ends, float)
    d = ends - starts
    L = np.linalg.norm(d, axis=1)
    u = np.divide(d, L[:, None], out=np.zeros_like(d), where=L[:, None] > 0)
    travelled = np.minimum(np.asarray(speeds, float)[None, :] * times[:, None], L[None, :])
    return starts[None] + travelled[..., None] * u[None]


def _sampled_min_distance(starts, ends, speeds, samples=4001):
    """Minimum pairwise distance over a dense time grid covering every motion."""
    d = np.linalg.norm(np.asarray(ends, float) - np.asarray(starts, float), axis=1)
    t_end = float(np.max(np.divide(d, speeds, out=np.zeros_like(d), where=d > 0))) + 1e-9
    times = np.linspace(0.0, t_end, samples)
    p = _sampled_positions(starts, ends, speeds, times)
    i, j = np.triu_indices(len(starts), 1)
    if i.size == 0:
        return math.inf, t_end / (samples - 1)
    return float(np.linalg.norm(p[:, i] - p[:, j], axis=2).min()), t_end / (samples - 1)


# ------------------------------------------------------------------------ Eq. (1), (2)


def test_eq1_is_the_straight_distance():
    L = path_length_matrix([[0.0, 0.0], [1.0, 1.0]], [[3.0, 4.0], [1.0, 1.0], [-2.0, 5.0]])
    expected = [[5.0, math.sqrt(2), math.sqrt(29)], [math.sqrt(13), 0.0, 5.0]]
    np.testing.assert_allclose(L, expected)


def test_eq2_hand_computed_detour():
    # Segment (0,0) -> (10,0), obstacle at (5,0) with r = 1: l = 10 - 2 + pi.
    L = path_length_matrix([[0.0, 0.0]], [[10.0, 0.0]], [(5.0, 0.0, 1.0)])
    assert L[0, 0] == pytest.approx(10.0 - 2.0 + math.pi, abs=1e-12)
    # Off-centre crossing: the same Eq. (2); a tangent segment does not cross.
    assert path_length_matrix([[0, 0]], [[10, 0]], [(5, 0.5, 1)])[0, 0] == pytest.approx(
        8 + math.pi
    )
    assert path_length_matrix([[0, 0]], [[10, 0]], [(5, 1.0, 1)])[0, 0] == 10.0
    # Beside the segment's ends the circle is not crossed.
    assert path_length_matrix([[0, 0]], [[10, 0]], [(12, 0.0, 1)])[0, 0] == 10.0
    # Two obstacles on one segment: each adds (pi - 2) r.
    two = path_length_matrix([[0, 0]], [[10, 0]], [(3, 0, 1), (7, -0.25, 0.5)])[0, 0]
    assert two == pytest.approx(10 + (math.pi - 2) * 1.5)


def test_eq2_matches_an_independent_implementation():
    rng = np.random.default_rng(7)
    for _ in range(20):
        S = rng.uniform(0, 10, (6, 2))
        T = rng.uniform(0, 10, (7, 2))
        obs = [
            (x, y, r)
            for x, y, r in np.c_[rng.uniform(0, 10, (6, 2)), rng.uniform(0.2, 0.8, 6)]
            if min(np.hypot(*(np.r_[S, T] - [x, y]).T)) > r
        ]
        L = path_length_matrix(S, T, obs)
        ref = [[_ref_length(s, t, obs) for t in T] for s in S]
        finite = np.isfinite(L)
        np.testing.assert_allclose(L[finite], np.asarray(ref)[finite], rtol=1e-12)


def test_pruned_crossing_search_equals_the_dense_one(monkeypatch):
    rng = np.random.default_rng(3)
    S = rng.uniform(0, 30, (40, 2))
    T = rng.uniform(0, 30, (45, 2))
    obs = np.c_[rng.uniform(0, 30, (60, 2)), rng.uniform(0.1, 1.5, 60)]
    inside = [(np.hypot(*(np.r_[S, T] - o[:2]).T) < o[2]).any() for o in obs]
    obs = obs[~np.asarray(inside)]
    monkeypatch.setattr(al, "_DENSE_CROSSING_LIMIT", 10**12)
    dense = path_length_matrix(S, T, obs)
    monkeypatch.setattr(al, "_DENSE_CROSSING_LIMIT", 0)
    pruned = path_length_matrix(S, T, obs)
    assert np.array_equal(dense, pruned)
    assert (dense > np.hypot(*(T[None] - S[:, None]).transpose(2, 0, 1))).sum() > 50


def test_a_detour_that_does_not_fit_is_not_admissible():
    # (0,0) -> (1,0) enters the circle of radius 1 at (0.5, 0.9): the 2 m chord cannot fit.
    assert path_length_matrix([[0, 0]], [[1, 0]], [(0.5, 0.9, 1.0)])[0, 0] == math.inf
    with pytest.raises(UserError) as e:
        allocate([[0, 0]], [[1, 0]], speed=1, safety_distance=0, obstacles=[(0.5, 0.9, 1.0)])
    assert str(e.value) == (
        "starts[0] = (0, 0): every straight path to a target crosses obstacles whose detour "
        "semicircles (Eq. (2)) do not fit on it"
    )
    # With a second target the robot takes that one.
    a = allocate(
        [[0, 0]], [[1, 0], [0, -3]], speed=1, safety_distance=0, obstacles=[(0.5, 0.9, 1)]
    )
    assert a.assignment.tolist() == [1]


# ------------------------------------------------------------- Eq. (3): closest approach


def test_closest_approach_hand_computed_cases():
    # One stopped: robot 0 stops at (1,0) at t = 1; robot 1 passes above it at t = 4.
    d, t = closest_approach([[0, 0], [5, 1]], [[1, 0], [-5, 1]], [1.0, 1.0])
    assert d[0] == pytest.approx(1.0) and t[0] == pytest.approx(4.0)
    # Both stopped before meeting: 1 m apart from t = 1 on.
    d, t = closest_approach([[0, 0], [3, 0]], [[1, 0], [2, 0]], [1.0, 1.0])
    assert d[0] == pytest.approx(1.0) and t[0] == pytest.approx(1.0)
    # Both moving head-on, 0.5 m apart laterally: closest at t = 5.
    d, t = closest_approach([[0, 0], [10, 0.5]], [[10, 0], [0, 0.5]], [1.0, 1.0])
    assert d[0] == pytest.approx(0.5) and t[0] == pytest.approx(5.0)
    # Signed cos/sin (not |cos|, |sin| of the paper's Eq. (3)): moving left and down.
    d, t = closest_approach([[0, 0], [-4, -4]], [[-4, -4], [0, 0]], [1.0, 1.0])
    assert d[0] == pytest.approx(0.0, abs=1e-12) and t[0] == pytest.approx(math.sqrt(32) / 2)


def test_closest_approach_against_dense_sampling():
    rng = np.random.default_rng(11)
    N = 24
    starts = rng.uniform(0, 10, (N, 2))
    ends = rng.uniform(0, 10, (N, 2))
    ends[:4] = starts[:4]  # never move: both-stopped and one-stopped pairs
    ends[4:10] = starts[4:10] + rng.uniform(-1, 1, (6, 2))  # stop early
    speeds = rng.uniform(0.5, 2.0, N)
    dmin, tmin = closest_approach(starts, ends, speeds)
    t_end = float((np.linalg.norm(ends - starts, axis=1) / speeds).max()) + 1.0
    times = np.linspace(0.0, t_end, 30001)
    p = _sampled_positions(starts, ends, speeds, times)
    i, j = np.triu_indices(N, 1)
    sampled = np.linalg.norm(p[:, i] - p[:, j], axis=2)
    dt = times[1] - times[0]
    assert np.all(sampled.min(axis=0) >= dmin - 1e-9)
    assert np.all(sampled.min(axis=0) <= dmin + 2 * speeds.max() * dt)
    at = _sampled_positions(starts, ends, speeds, tmin)  # (P, N, 2)
    np.testing.assert_allclose(
        np.linalg.norm(at[np.arange(i.size), i] - at[np.arange(i.size), j], axis=1), dmin
    )
    T = np.linalg.norm(ends - starts, axis=1) / speeds
    one_stopped = (tmin > np.minimum(T[i], T[j]) + 1e-6) & (tmin < np.maximum(T[i], T[j]))
    assert one_stopped.sum() >= 10
    both = (T[i] == 0) & (T[j] == 0)
    assert both.sum() == 6
    np.testing.assert_allclose(dmin[both], np.linalg.norm(starts[i] - starts[j], axis=1)[both])


def test_first_collision_entry_time():
    c = first_collision([[0, 0], [10, 0.5]], [[10, 0], [0, 0.5]], [1.0, 1.0], 1.0)
    assert (c.i, c.j) == (0, 1)
    assert c.time == pytest.approx((10 - math.sqrt(0.75)) / 2)
    assert c.min_distance == pytest.approx(0.5) and c.min_time == pytest.approx(5.0)
    assert first_collision([[0, 0], [10, 0.5]], [[10, 0], [0, 0.5]], [1.0, 1.0], 0.5) is None
    # A robot stopping on another's path: entry after the first one stopped.
    c = first_collision([[0, 0], [5, 0.2]], [[1, 0], [-5, 0.2]], [1.0, 1.0], 0.5)
    assert c.time == pytest.approx(4.0 - math.sqrt(0.25 - 0.04))


# ---------------------------------------------------------------------------- ranking


@pytest.fixture
def murty(monkeypatch):
    """Method "ranked" by Murty's algorithm whatever the size (by default it enumerates small
    problems, which yields the same sequence): these tests compare the two methods."""
    from formation_drake.allocation import ranking

    monkeypatch.setattr(ranking, "RANKED_ENUMERATES", 0)


def _brute_force_order(sq: np.ndarray) -> list[tuple[int, ...]]:
    N, M = sq.shape
    rows = list(range(N))
    perms = [p for p in itertools.permutations(range(M), N) if np.isfinite(sq[rows, p]).all()]
    return sorted(perms, key=lambda p: (sq[rows, p].sum(), p))


@pytest.mark.parametrize("seed", range(4))
def test_ranked_order_equals_enumeration_with_many_exact_ties(seed, murty):
    # Small integer costs: many exact ties, so the tie-breaking rule is exercised.
    rng = np.random.default_rng(seed)
    for _ in range(40):
        N = int(rng.integers(1, 5))
        M = N + int(rng.integers(0, 3))
        sq = rng.integers(0, int(rng.choice([2, 3, 10, 10**6])), (N, M)).astype(float)
        if rng.random() < 0.3:
            sq[rng.random((N, M)) < 0.2] = np.inf
        ranked = [tuple(a.tolist()) for a in assignments_in_rank_order(sq, "ranked")]
        listed = [tuple(a.tolist()) for a in assignments_in_rank_order(sq, "enumerate")]
        assert ranked == listed == _brute_force_order(sq)


def test_ranked_order_on_symmetric_geometry(murty):
    # A square of robots and the midpoints of its sides: exact geometric ties.
    starts = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    targets = np.array([[0, 2], [-2, 0], [0, -2], [2, 0], [0, 0]], float)
    sq = path_length_matrix(starts, targets) ** 2
    ranked = [tuple(a.tolist()) for a in assignments_in_rank_order(sq, "ranked")]
    listed = [tuple(a.tolist()) for a in assignments_in_rank_order(sq, "enumerate")]
    assert ranked == listed
    assert len(ranked) == math.perm(5, 4)
    assert ranked[0] == (0, 1, 2, 3)  # the lexicographically first of the tied optima


def test_ranked_enumerates_small_problems_with_murtys_sequence(monkeypatch):
    # At most RANKED_ENUMERATES assignments: "ranked" lists them by the enumeration, and
    # the sequence is the one Murty's algorithm gives (forced by a threshold of 0).
    from formation_drake.allocation import ranking

    rng = np.random.default_rng(7)
    for N, M in ((3, 3), (4, 6), (7, 7)):
        assert math.perm(M, N) <= ranking.RANKED_ENUMERATES
        sq = rng.integers(0, 4, (N, M)).astype(float)  # many exact ties
        small = [tuple(a.tolist()) for a in assignments_in_rank_order(sq, "ranked")]
        with monkeypatch.context() as m:
            m.setattr(ranking, "RANKED_ENUMERATES", 0)
            by_murty = [tuple(a.tolist()) for a in assignments_in_rank_order(sq, "ranked")]
        assert small == by_murty
        assert len(small) == math.perm(M, N)
    # One more assignment than the threshold goes to Murty's lazy search: its first
    # element comes without listing the others (a generator, not a sorted list).
    sq = rng.random((8, 8))
    assert math.perm(8, 8) > ranking.RANKED_ENUMERATES
    it = assignments_in_rank_order(sq, "ranked")
    assert it.gi_code is ranking._murty.__code__


def test_allocating_three_robots_imports_no_scipy_optimizer():
    # The paper's triangle (3 robots, 3 targets) is enumerated: a run that allocates it
    # does not pay for importing scipy.optimize (docs/performance.md).
    import subprocess
    import sys

    code = (
        "import sys; from formation_drake.allocation import allocate; "
        "a = allocate([[0, 0], [1, 0], [0, 1]], [[5, 5], [6, 5], [5, 6]], speed=1.0, "
        "safety_distance=0.2); print(a.assignment.tolist(), a.method, "
        "'scipy.optimize' in sys.modules, 'scipy.sparse' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[-3:] == ["ranked", "False", "False"]


def _instance(rng, obstacles: bool):
    N = int(rng.integers(1, 7))
    M = N + int(rng.integers(0, 3))
    D = 1.0
    while True:
        S = rng.uniform(0, 8, (N, 2))
        T = rng.uniform(0, 8, (M, 2))
        if (
            N > 1
            and np.min(np.linalg.norm(S[:, None] - S[None], axis=2)[np.triu_indices(N, 1)]) < D
        ):
            continue
        obs = []
        if obstacles:
            for _ in range(int(rng.integers(1, 3))):
                o = (*rng.uniform(1, 7, 2), float(rng.uniform(0.3, 1.2)))
                if np.min(np.hypot(*(np.r_[S, T] - o[:2]).T)) > o[2] + 0.05:
                    obs.append(o)
        return S, T, obs, D


def test_ranked_equals_enumerate_and_the_independent_rank_order(murty):
    rng = np.random.default_rng(2024)
    checked = ranks = 0
    margin = 0.02
    while checked < 70:
        obstacles = checked % 2 == 1
        timing = "synchronized" if checked % 3 == 2 else "constant_speed"
        S, T, obs, D = _instance(rng, obstacles)
        N, M = len(S), len(T)
        # Independent order: Eq. (1)/(2) by hand, sorted by (sum of squares, tuple).
        L = np.array([[_ref_length(s, t, obs) for t in T] for s in S])
        perms = np.array(list(itertools.permutations(range(M), N)))
        sq_cost = (L[np.arange(N), perms] ** 2).sum(axis=1)
        idx = np.lexsort(tuple(perms[:, c] for c in range(N - 1, -1, -1)) + (sq_cost,))
        order = [tuple(p) for p in perms[idx].tolist()]
        costs = sq_cost[idx]
        rows = list(range(N))
        expected, near_tie, near_margin = None, False, False
        for k, p in enumerate(order[:300]):
            lengths = L[rows, p]
            speeds = np.ones(N) if timing == "constant_speed" else lengths / lengths.max()
            dmin, dt = _sampled_min_distance(S, T[list(p)], speeds, samples=1501)
            assert 2 * dt < margin
            if abs(dmin - D) < margin:
                near_margin = True
            if k + 1 < len(order) and costs[k + 1] - costs[k] < 1e-9 * costs[k]:
                near_tie = True
            if dmin >= D:
                expected = k
                break
        if near_margin or near_tie or (expected is None and len(order) > 300):
            continue
        results = []
        for method in ("ranked", "enumerate"):
            try:
                a = allocate(
                    S, T, speed=1.0, safety_distance=D, obstacles=obs, method=method, timing=timing
                )
                results.append((a.assignment.tolist(), a.rank, a.candidates_checked))
            except UserError as e:
                results.append(str(e))
        assert results[0] == results[1]
        if expected is None:
            assert "no collision-free assignment was found" in results[0]
        else:
            assert results[0] == (list(order[expected]), expected, expected + 1)
            ranks += expected > 0
        checked += 1
    assert ranks >= 5  # the instances do exercise discarding colliding assignments


# ----------------------------------------------------------------------------- allocate


def test_allocation_fields_and_read_only_arrays():
    S = [[0, 0], [0, 2], [0, 4]]
    T = [[10, 0], [10, 2], [10, 4], [5, 9]]
    a = allocate(S, T, speed=2.0, safety_distance=0.5, obstacles=[(5, 0, 1)])
    assert a.assignment.dtype.kind == "i"
    np.testing.assert_allclose(a.targets_assigned, np.asarray(T, float)[a.assignment])
    assert a.total_path == pytest.approx(a.path_lengths.sum())
    assert a.longest_path == pytest.approx(a.path_lengths.max())
    assert a.init_time == pytest.approx(a.longest_path / 2.0)
    assert a.frobenius_norm == pytest.approx(math.sqrt((a.path_lengths**2).sum()))
    np.testing.assert_allclose(a.speeds, 2.0)
    assert a.candidates_checked == a.rank + 1
    assert a.detours[0] == (0,) and a.path_lengths[0] == pytest.approx(8 + math.pi)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.rank = 3  # type: ignore[misc]
    with pytest.raises(ValueError):
        a.assignment[0] = 1


def test_synchronized_speeds_arrive_together():
    S = [[0, 0], [0, 3], [0, 6]]
    T = [[4, 0], [8, 3], [2, 6]]
    a = allocate(S, T, speed=2.0, safety_distance=0.5, timing="synchronized")
    assert a.init_time == pytest.approx(a.longest_path / 2.0)
    np.testing.assert_allclose(a.arrival_times, a.init_time)
    np.testing.assert_allclose(a.speeds, a.path_lengths / a.init_time)
    assert a.speeds.max() == pytest.approx(2.0)


def test_max_candidates_exhausted_names_the_collision():
    S = [[1.5, 1.0], [2.5, 2.0]]
    T = [[3.5, 1.0], [3.5, 0.5], [3.0, 3.5]]
    assert allocate(S, T, speed=1, safety_distance=1.0).rank == 1
    with pytest.raises(UserError) as e:
        allocate(S, T, speed=1, safety_distance=1.0, max_candidates=1)
    assert re.fullmatch(
        r"max_candidates: no collision-free assignment was found among 1 candidates; the best "
        r"one collides: robots 0 and 1 come within 0\.485071 m at t = 1\.9402\d* s; raise "
        r"max_candidates or lower safety_distance \(1 m\)",
        str(e.value),
    )


def test_no_collision_free_assignment_at_all():
    # Both targets lie 1 m apart: whoever goes where, the robots end closer than 1.5 m.
    with pytest.raises(UserError) as e:
        allocate([[0, 0], [3, 0]], [[1.5, 0.5], [1.5, -0.5]], speed=1, safety_distance=1.5)
    assert str(e.value) == (
        "safety_distance: no collision-free assignment was found among 2 candidates "
        "(all assignments); the best one collides: robots 0 and 1 come within 0.948683 m at "
        "t = 1.42302 s; lower safety_distance (1.5 m)"
    )


def test_paper_scale_example_runs_with_both_methods():
    S = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    T = [[4.0, 3.0], [5.0, 4.0], [6.0, 3.0], [5.0, 6.0]]
    a = allocate(S, T, speed=2.0, safety_distance=0.3, obstacles=[(3.0, 1.5, 0.04)])
    b = allocate(
        S, T, speed=2.0, safety_distance=0.3, obstacles=[(3.0, 1.5, 0.04)], method="enumerate"
    )
    assert a.assignment.tolist() == b.assignment.tolist()
    assert a.init_time == pytest.approx(a.longest_path / 2.0)


def test_identity_allocation_has_no_initialization_phase():
    a = identity_allocation([[0, 0], [1, 1]], [[3, 0], [4, 1]], 2.0)
    assert a.assignment.tolist() == [0, 1] and a.init_time == 0.0 and a.method == "identity"
    xy, heading, speed, yaw = path_point(a, 0.0)
    np.testing.assert_allclose(xy, [[3, 0], [4, 1]])
    assert np.all(speed == 0) and np.all(yaw == 0)
    np.testing.assert_allclose(a.starts, [[0, 0], [1, 1]])
    np.testing.assert_allclose(a.straight_lengths, [3, 3])


def test_thousand_robots_run_vectorized():
    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(np.arange(25), np.arange(40)), -1).reshape(-1, 2) * 2.0
    S = g + rng.uniform(-0.3, 0.3, g.shape)
    T = g + [3.0, 1.0] + rng.uniform(-0.3, 0.3, g.shape)
    a = allocate(S, T, speed=1.0, safety_distance=0.5, timing="synchronized")
    assert a.rank == 0 and a.min_separation > 0.5
    xy, *_ = path_point(a, 0.5 * a.init_time)
    assert xy.shape == (1000, 2)


# --------------------------------------------------------------------------- CAPT


def _separated(rng, n, spacing, box):
    pts = []
    while len(pts) < n:
        p = rng.uniform(0, box, 2)
        if all(math.dist(p, q) >= spacing for q in pts):
            pts.append(p)
    return np.array(pts)


def test_capt_synchronized_straight_lines_are_collision_free():
    # Turpin, Michael & Kumar (2014): starts and goals pairwise >= 2 sqrt(2) R apart, the
    # sum-of-squares assignment with synchronized straight lines keeps every pair > 2R.
    R = 0.25
    rng = np.random.default_rng(99)
    constant_speed_collided = 0
    for _ in range(25):
        n = int(rng.integers(5, 30))
        S = _separated(rng, n, 2 * math.sqrt(2) * R, 6.0)
        T = _separated(rng, n, 2 * math.sqrt(2) * R, 6.0) + rng.uniform(-2, 2, 2)
        a = allocate(S, T, speed=1.0, safety_distance=2 * R, timing="synchronized")
        assert a.rank == 0 and a.min_separation > 2 * R
        dmin, _ = _sampled_min_distance(S, a.targets_assigned, a.speeds)
        assert dmin > 2 * R
        try:
            constant_speed_collided += (
                allocate(S, T, speed=1.0, safety_distance=2 * R, max_candidates=3).rank > 0
            )
        except UserError:
            constant_speed_collided += 1
    assert constant_speed_collided > 0  # the guarantee is specific to synchronized timing


# ------------------------------------------------------------------------- path_point


def _dense_path(a, n=8001):
    times = np.linspace(0.0, a.init_time * 1.05, n)
    out = [path_point(a, t) for t in times]
    xy = np.stack([o[0] for o in out])
    return times, xy, np.stack([o[1] for o in out]), np.stack([o[3] for o in out])


def test_path_point_ends_and_arc_length():
    S = [[0, 0], [0, 3], [1, -6]]
    T = [[10, 0], [10, 3.2], [6, -6]]
    obs = [(5, 0.3, 1.0), (7, 3.0, 0.5)]
    a = allocate(S, T, speed=1.5, safety_distance=0.5, obstacles=obs)
    assert a.detours == ((0,), (1,), ())
    xy, heading, speed, yaw = path_point(a, 0.0)
    np.testing.assert_allclose(xy, S)
    np.testing.assert_allclose(heading, np.arctan2(*(np.asarray(T) - S).T[::-1]))
    np.testing.assert_allclose(speed, 1.5)
    for t in (a.init_time, a.init_time + 3.0):
        xy, _, speed, yaw = path_point(a, t)
        np.testing.assert_allclose(xy, a.targets_assigned, atol=1e-12)
        assert np.all(speed == 0) and np.all(yaw == 0)
    times, xy, heading, yaw = _dense_path(a)
    travelled = np.linalg.norm(np.diff(xy, axis=0), axis=2).sum(axis=0)
    np.testing.assert_allclose(travelled, a.path_lengths, rtol=1e-4)
    np.testing.assert_allclose(
        a.path_lengths[:2], [10 - 2 + math.pi, 10.002 - 1 + math.pi / 2], rtol=1e-3
    )
    # The detours stay outside the influence circles (the semicircle of Eq. (2)).
    for k, (ox, oy, r) in enumerate(obs):
        assert np.hypot(xy[:, k, 0] - ox, xy[:, k, 1] - oy).min() >= r - 1e-9
    # On an arc the yaw rate is +-speed / r and the heading turns accordingly.
    assert set(np.round(np.unique(yaw[:, 0]), 9)) == {0.0, round(1.5 / 1.0, 9)}
    assert set(np.round(np.unique(yaw[:, 1]), 9)) == {0.0, round(-1.5 / 0.5, 9)}


def test_detour_side_and_heading_follow_the_motion():
    # Centre on the segment: the left side; centre left of it: the right side.
    a = allocate(
        [[0, 0], [0, 5]],
        [[10, 0], [10, 5]],
        speed=1.0,
        safety_distance=0.5,
        obstacles=[(5, 0, 1), (5, 5.4, 1)],
    )
    times, xy, heading, yaw = _dense_path(a)
    assert xy[:, 0, 1].max() == pytest.approx(1.0) and xy[:, 0, 1].min() == 0.0
    assert xy[:, 1, 1].min() == pytest.approx(4.0) and xy[:, 1, 1].max() == 5.0
    moving = (times > 0) & (times < a.init_time - 1e-3)
    v = np.diff(xy, axis=0)
    direction = np.arctan2(v[..., 1], v[..., 0])
    err = np.angle(np.exp(1j * (direction - heading[:-1])))
    # Away from the corners (where the heading steps by 90 deg) they agree.
    assert np.median(np.abs(err[moving[:-1]])) < 1e-3


def test_detour_slides_when_the_start_is_within_r_of_the_foot_point():
    # The start is 1.03 m from the centre (outside), but only 0.5 m from the foot point.
    a = allocate([[0, 0]], [[10, 0]], speed=1.0, safety_distance=0.0, obstacles=[(0.5, 0.9, 1)])
    assert a.path_lengths[0] == pytest.approx(10 - 2 + math.pi)
    times, xy, _, _ = _dense_path(a)
    assert np.hypot(xy[:, 0, 0] - 0.5, xy[:, 0, 1] - 0.9).min() >= 1.0 - 1e-9
    assert xy[:, 0, 0].min() >= -1e-12  # the semicircle slid onto the segment: [0, 2]
    assert xy[:, 0, 1].min() == pytest.approx(-1.0, abs=1e-6)
    travelled = np.linalg.norm(np.diff(xy[:, 0], axis=0), axis=1).sum()
    assert travelled == pytest.approx(a.path_lengths[0], rel=1e-4)


def test_path_point_is_cheap_for_a_thousand_robots():
    import time

    N = 1000
    S = np.stack([np.zeros(N), 2.0 * np.arange(N)], 1)
    obs = [(1.5, 2.0 * i + 0.1 * (i % 3 - 1), 0.5) for i in range(0, N, 40)]
    a = allocate(S, S + [3, 0], speed=2.0, safety_distance=0.5, obstacles=obs)
    assert sum(bool(d) for d in a.detours) == len(obs)
    t0 = time.perf_counter()
    for k in range(200):
        path_point(a, k * a.init_time / 200)
    assert (time.perf_counter() - t0) / 200 < 5e-3


# ----------------------------------------------------------------------------- errors

GOOD = dict(starts=[[0, 0], [0, 2]], targets=[[5, 0], [5, 2], [5, 4]])


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (dict(starts=[0, 0]), "starts: expected an array of shape (n, 2), got shape (2,)"),
        (dict(starts=np.zeros((0, 2))), "starts: expected at least one row, got shape (0, 2)"),
        (dict(targets=[[0, 0], [1]]), "targets: expected an array of shape (n, 2) of numbers"),
        (dict(starts=[[0, 0], [np.nan, 2]]), "starts[1] = (nan, 2) is not finite"),
        (dict(targets=[[np.inf, 0], [5, 2]]), "targets[0] = (inf, 0) is not finite"),
        (dict(obstacles=[(1, np.nan, 0.5)]), "obstacles[0] = (1, nan, 0.5) is not finite"),
        (
            dict(obstacles=[(1, 1)]),
            "obstacles: expected an array of shape (n, 3), got shape (1, 2)",
        ),
        (dict(obstacles=[(1, 1, 0)]), "obstacles[0]: influence radius must be positive, got 0"),
        (dict(speed=0.0), "speed: must be a positive finite number, got 0"),
        (dict(speed=float("nan")), "speed: must be a positive finite number, got nan"),
        (dict(speed="fast"), "speed: must be a positive finite number, got 'fast'"),
        (
            dict(safety_distance=-1),
            "safety_distance: must be a non-negative finite number, got -1",
        ),
        (dict(method="greedy"), "method: unknown method 'greedy'; choose 'ranked' or 'enumerate'"),
        (
            dict(timing="fast"),
            "timing: unknown timing 'fast'; choose 'constant_speed' or 'synchronized'",
        ),
        (dict(max_candidates=0), "max_candidates: must be a positive integer, got 0"),
        (dict(max_candidates=1.5), "max_candidates: must be a positive integer, got 1.5"),
        (
            dict(starts=[[0, 0], [0, 2], [0, 4]], targets=[[5, 0], [5, 2]]),
            "targets: 2 target points for 3 robots; need at least as many targets as robots",
        ),
        (
            dict(targets=[[1, 1], [5, 2], [1, 1]]),
            "targets: target points 0 and 2 coincide at (1, 1)",
        ),
        (
            dict(starts=[[0, 0], [0, 0]]),
            "starts: robots 0 and 1 start at the same point (0, 0)",
        ),
        (
            dict(starts=[[0, 0], [0, 0.5]], safety_distance=1),
            "starts: robots 0 and 1 start 0.5 m apart, closer than safety_distance 1 m, so "
            "every assignment collides at t = 0",
        ),
        (
            dict(obstacles=[(9, 9, 1), (0.5, 2, 1)]),
            "starts[1] = (0, 2) is inside the influence circle of obstacles[1] "
            "(centre (0.5, 2), radius 1)",
        ),
        (
            dict(obstacles=[(5, 3.5, 0.75)]),
            "targets[2] = (5, 4) is inside the influence circle of obstacles[0] "
            "(centre (5, 3.5), radius 0.75)",
        ),
        (
            dict(
                starts=[[0, 2 * i] for i in range(10)],
                targets=[[5, 2 * i] for i in range(10)],
                method="enumerate",
            ),
            "method: 'enumerate' lists every assignment and is limited to 9 robots, got 10; "
            "use method 'ranked'",
        ),
        (
            dict(
                starts=[[0, 2 * i] for i in range(8)],
                targets=[[5, 2 * i] for i in range(12)],
                method="enumerate",
            ),
            "method: 'enumerate' would list 19958400 assignments of 8 robots to 12 targets "
            "(limit 3628800); use method 'ranked'",
        ),
    ],
)
def test_bad_input_is_a_user_error_naming_the_field(changes, message):
    kwargs = dict(GOOD, speed=1.0, safety_distance=0.5) | changes
    with pytest.raises(UserError) as e:
        allocate(**kwargs)
    assert str(e.value) == message
