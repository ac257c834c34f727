"""verdict.applied_torque takes max |applied| as min(max |commanded|, limit), without a
clipped copy of the run's torques: the numbers of clipping, to the last digit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_drake.evaluation.verdict import applied_torque


def _clipped_max(u: np.ndarray, limit: float) -> float:
    return float(np.abs(np.clip(u, -limit, limit)).max())


@pytest.mark.parametrize("limit", [math.inf, 0.5, 2.0])
def test_the_applied_maximum_is_that_of_the_clipped_torques(limit: float) -> None:
    u = np.random.default_rng(1).normal(size=(400, 6)) * 1.3
    limits = [] if math.isinf(limit) else [("a limit", limit)]
    t = np.arange(400) * 0.01
    got = applied_torque({"torque": u, "t_control": t}, limits, 1.0)
    assert got["max_abs_applied"] == _clipped_max(u, limit)
    assert got["max_abs_commanded"] == float(np.abs(u).max())
    # Both limits are below the largest torque (about 4.9 N m): they clip it.
    assert (got["max_abs_applied"] < got["max_abs_commanded"]) == math.isfinite(limit)


def test_a_non_finite_torque_stays_nan_and_no_torque_is_nan() -> None:
    u = np.array([[np.nan, 1.0], [0.5, -0.2]])
    got = applied_torque({"torque": u, "t_control": np.arange(2.0)}, [("l", 0.8)], 0.0)
    assert math.isnan(got["max_abs_applied"]) and math.isnan(got["max_abs_commanded"])
    empty = applied_torque({"torque": np.zeros((0, 0)), "t_control": np.zeros(0)}, [], 0.0)
    assert math.isnan(empty["max_abs_applied"]) and math.isnan(empty["max_abs_commanded"])
