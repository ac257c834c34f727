"""The compiled cell list gives the k-d tree's nearest neighbours to the last digit.

`safety.nearest_neighbours` beyond DENSE_MAX_ROBOTS robots, and through it the run's
min_distance (`metrics.min_pairwise_distance`), used a scipy k-d tree per sample; the cell
list of formation_drake/kernels/neighbours.py replaced it (docs/performance.md, "A run's
outputs"). Each test holds the new numbers equal (==, not approx) to the k-d tree's,
computed here exactly as the replaced code did.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from formation_drake.evaluation import safety
from formation_drake.evaluation.metrics import min_pairwise_distance
from formation_drake.evaluation.safety import nearest_neighbours, safety_summary
from formation_drake.laws.formation_shapes import formation_slots


def k_d_tree_neighbours(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The replaced implementation: one k-d tree query per sample."""
    T, N = xy.shape[:2]
    dist, other = np.empty((T, N)), np.empty((T, N), dtype=np.int64)
    for k in range(T):
        d, j = cKDTree(xy[k]).query(xy[k], k=2)
        self_first = j[:, 0] == np.arange(N)
        dist[k] = np.where(self_first, d[:, 1], d[:, 0])
        other[k] = np.where(self_first, j[:, 1], j[:, 0])
    return dist, other


def wedge_run(n: int, samples: int, seed: int) -> np.ndarray:
    """(T, n, 2): a wedge formation of `n` robots 0.5 m apart, drifting with noise."""
    slots = formation_slots("wedge", n, 0.5)[:, :2]
    rng = np.random.default_rng(seed)
    drift = np.linspace(0.0, 5.0, samples)[:, None, None] * np.array([1.0, 0.1])
    return slots[None] + drift + rng.normal(0.0, 0.05, (samples, n, 2))


CLOUDS = {
    "uniform": lambda rng: rng.uniform(-50.0, 50.0, (30, 500, 2)),
    "wedge": lambda rng: wedge_run(1000, 6, 1),
    "two far clusters": lambda rng: np.concatenate(
        [rng.normal(0.0, 1.0, (10, 60, 2)), rng.normal(1e4, 1.0, (10, 60, 2))], axis=1
    ),
    "a row (no area)": lambda rng: np.stack(
        [rng.uniform(0.0, 10.0, (10, 200)), np.full((10, 200), 3.0)], axis=-1
    ),
    "a few far outliers": lambda rng: np.concatenate(
        [rng.normal(0.0, 0.1, (10, 300, 2)), rng.uniform(-1e5, 1e5, (10, 3, 2))], axis=1
    ),
}


@pytest.mark.parametrize("name", list(CLOUDS))
def test_cell_list_equals_the_k_d_tree(name: str) -> None:
    xy = CLOUDS[name](np.random.default_rng(7))
    assert xy.shape[1] > safety.DENSE_MAX_ROBOTS
    dist, other = nearest_neighbours(xy)
    want_dist, want_other = k_d_tree_neighbours(xy)
    assert np.array_equal(dist, want_dist)  # every digit
    assert np.array_equal(other, want_other)  # no two neighbours at one distance here
    assert min_pairwise_distance(xy) == want_dist.min()


def test_ties_take_the_smallest_index_and_coincident_robots_are_found() -> None:
    # A square lattice: every inner robot has four neighbours at exactly 1 m.
    g = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0)), axis=-1).reshape(1, -1, 2)
    xy = np.concatenate([g, g], axis=0)
    xy[1, 5] = xy[1, 77]  # robots 5 and 77 coincide at sample 1
    dist, other = nearest_neighbours(xy)
    want_dist, _ = k_d_tree_neighbours(xy)
    assert np.array_equal(dist, want_dist)
    full = np.hypot(*(xy[:, :, None, :] - xy[:, None, :, :]).transpose(3, 0, 1, 2))
    full[:, np.arange(144), np.arange(144)] = np.inf
    assert np.array_equal(other, full.argmin(axis=2))  # argmin: the first of equals
    assert (dist[1, 5], other[1, 5], dist[1, 77], other[1, 77]) == (0.0, 77, 0.0, 5)
    # Every robot at one point: distance 0, the smallest other index.
    same = np.zeros((1, 100, 2))
    dist, other = nearest_neighbours(same)
    assert dist.max() == 0.0 and other[0, 0] == 1 and other[0, 1:].max() == 0


def test_a_non_finite_position_is_refused_as_the_k_d_tree_refused_it() -> None:
    # A diverged run stops before its metrics; were a non-finite position to reach the
    # cell list, it would give wrong neighbours silently, so it goes to the k-d tree.
    xy = np.random.default_rng(2).uniform(0.0, 10.0, (3, 100, 2))
    xy[1, 4] = np.nan
    with pytest.raises(ValueError, match="data must be finite"):
        nearest_neighbours(xy)


def test_safety_summary_with_given_neighbours_equals_computing_them() -> None:
    xy = wedge_run(200, 40, 3)
    t = np.arange(40) * 0.02
    args = (t, xy, np.array([[2.0, 1.0, 0.5]]), 0.1, 0.45, 0.3)
    given = safety_summary(*args, neighbours=k_d_tree_neighbours(xy))
    assert safety_summary(*args) == given
    assert given["robot_violating_robots"] > 0  # the 0.45 m distance is violated


def test_a_run_computes_its_neighbours_distances_and_errors_once(monkeypatch) -> None:
    from formation_drake import pipeline
    from formation_drake import simulate as simulate_module
    from formation_drake.batch import RunSpec, prepare_scenario
    from formation_drake.builder import build_diagram
    from formation_drake.evaluation import metrics

    calls: dict[str, int] = {}

    def counted(module, name: str) -> None:
        f = getattr(module, name)

        def wrapper(*a, **k):
            calls[name] = calls.get(name, 0) + 1
            return f(*a, **k)

        monkeypatch.setattr(module, name, wrapper)

    for module in (metrics, safety, simulate_module, pipeline):
        for name in ("tracking_errors", "min_pairwise_distance", "nearest_neighbours"):
            if hasattr(module, name):
                counted(module, name)
    s = prepare_scenario(RunSpec("triangle_curve", (), 0, "fsmc", 14.0))
    result = simulate_module.simulate(build_diagram(s))
    assert "steady" in result.metrics  # both averages were computed (skip and steady)
    assert calls == {"tracking_errors": 1, "min_pairwise_distance": 1, "nearest_neighbours": 1}
    assert np.array_equal(
        result.logs["errors"],
        metrics.tracking_errors(result.logs["state"], result.logs["reference"]),
    )
