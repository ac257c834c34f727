"""Metrics against hand-computed values on small synthetic logs (docs/equations.md, "Metrics")."""

import math

import numpy as np
import pytest

from formation_drake.evaluation.metrics import chattering, compute_metrics, settling_time


def _log():
    # 5 samples, 1 s apart, 2 robots. Robot 0 heads along +x, its slot is 0.1 m ahead:
    # e_x = 0.1, e_y = 0. Robot 1 heads along +y with its slot 0.2 m towards -x, which is
    # its left: e_x = 0, e_y = 0.2, and its slot heading is 0.05 rad more: e_theta = 0.05.
    t = np.arange(5.0)
    state = np.zeros((5, 2, 5))
    ref = np.zeros((5, 2, 5))
    state[:, 1, 2] = math.pi / 2
    ref[:, 0, 0] = 0.1
    ref[:, 1, 0] = -0.2  # to the robot's left when it faces +y
    ref[:, 1, 2] = math.pi / 2 + 0.05
    state[:, 1, 0] = 0.0
    state[:, 1, 1] = 3.0  # robots 3 m apart
    ref[:, 1, 1] = 3.0
    ref[:, 0, 3] = [1.0, 0.5, 0.01, 0.01, 0.01]  # v_d - v for robot 0 (v = 0)
    v_c = np.full((5, 2), 0.02)
    w_c = np.zeros((5, 2))
    return t, state, ref, v_c, w_c


def test_averages_settling_and_distance_by_hand():
    t, state, ref, v_c, w_c = _log()
    tc = np.arange(5.0)
    torque = np.zeros((5, 4))
    torque[:, 0] = [0, 1, 0, 1, 0]  # robot 0, right wheel: |du| sums to 4 over 4 s
    m = compute_metrics(
        t, state, ref, v_c, w_c, tc, torque, tracking_start=0.0, settle_band=(0.02, 0.05)
    )
    per = m["per_robot"]
    np.testing.assert_allclose(per["ave_x"], [0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(per["ave_y"], [0.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(per["ave_theta"], [0.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(per["ave_v"], [(1 + 0.5 + 0.03) / 5, 0.0])
    np.testing.assert_allclose(per["ave_sv"], [0.02, 0.02])
    np.testing.assert_allclose(per["ave_c_pos"], [0.1 / 3, 0.25 / 3])
    assert per["settle_v"] == [2.0, 0.0]  # robot 0 stays inside 0.02 from t = 2 s
    np.testing.assert_allclose(per["tv_torque"], [0.5, 0.0])  # (1 + 0) / 2 wheels
    assert m["mean"]["ave_x"] == pytest.approx(0.05)
    assert m["formation"]["min_distance"] == pytest.approx(3.0)


def test_tracking_phase_excludes_initialization():
    t, state, ref, v_c, w_c = _log()
    m = compute_metrics(t, state, ref, v_c, w_c, t, np.zeros((5, 4)), tracking_start=2.0)
    # Only samples at t = 2, 3, 4 count: robot 0's |v_d - v| is 0.01 there.
    assert m["per_robot"]["ave_v"][0] == pytest.approx(0.01)
    assert m["per_robot"]["settle_v"][0] == 0.0


def test_settling_never_is_nan():
    t = np.arange(4.0)
    assert math.isnan(settling_time(t, np.array([1.0, 1.0, 1.0, 1.0]), 0.1, 0.0))


def test_high_frequency_share_of_two_equal_sines_is_half():
    # 1 s at 100 Hz: a 1 Hz and a 25 Hz sine of equal amplitude, both on FFT bins.
    t = np.arange(100) / 100.0
    u = np.sin(2 * np.pi * 1 * t) + np.sin(2 * np.pi * 25 * t)
    torque = np.stack([u, np.sin(2 * np.pi * 1 * t)], axis=1)  # right: mixed, left: 1 Hz
    tv, share = chattering(t, torque, cutoff_hz=5.0)
    assert share[0] == pytest.approx((0.5 + 0.0) / 2, abs=1e-9)
    assert tv[0] > 0


def test_min_distance_kdtree_path_agrees_with_brute_force():
    from formation_drake.evaluation.metrics import min_pairwise_distance

    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 30.0, (20, 100, 2))  # N > 64 takes the k-d tree path
    i, j = np.triu_indices(100, 1)
    brute = np.sqrt(((xy[:, i] - xy[:, j]) ** 2).sum(axis=-1)).min()
    assert min_pairwise_distance(xy) == pytest.approx(brute, rel=1e-12)
