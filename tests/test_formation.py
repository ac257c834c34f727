"""Virtual leader, slot references and follower-frame errors (docs/equations.md)."""

import math

import numpy as np
import pytest

from formation_drake.errors import UserError
from formation_drake.kernels.virtual_leader import leader_pose as kernel_leader_pose
from formation_drake.laws.formation import (
    follower_errors,
    slot_positions,
    slot_reference,
    wrap_angle,
)
from formation_drake.laws.formation_shapes import formation_slots


def leader_pose(t, x0, y0, th0, v_L, w_L):
    """The leader's pose at t (starting at t = 0): the kernel's plain-Python form."""
    return kernel_leader_pose(t, np.array([x0, y0, th0, v_L, w_L, 0.0]))


def test_leader_pose_matches_numerical_integration():
    x, y, th = 0.5, -1.0, 0.3
    dt = 1e-4
    for _ in range(int(2.0 / dt)):  # RK2 of x' = v cos th, y' = v sin th, th' = w
        thm = th + 0.5 * dt * 0.6
        x += dt * 1.0 * math.cos(thm)
        y += dt * 1.0 * math.sin(thm)
        th += dt * 0.6
    np.testing.assert_allclose(leader_pose(2.0, 0.5, -1.0, 0.3, 1.0, 0.6), (x, y, th), atol=1e-8)
    assert leader_pose(2.0, 0, 0, 0, 1.0, 0.0) == pytest.approx((2.0, 0.0, 0.0))


def test_slot_reference_is_admissible_on_a_curve():
    # The slot point's velocity equals v_d (cos theta_d, sin theta_d) and theta_d' = w_d.
    p, q = np.array([0.577, -0.289, -0.289]), np.array([0.0, 0.5, -0.5])
    v_L, w_L, h, t = 1.0, 0.6, 1e-6, 1.3

    def slots_at(tt):
        return slot_positions(*leader_pose(tt, 0, 0, 0, v_L, w_L), p, q)

    xp, yp = slots_at(t + h)
    xm, ym = slots_at(t - h)
    vx, vy = (xp - xm) / (2 * h), (yp - ym) / (2 * h)
    _, _, th_d, v_d, w_d = slot_reference(*leader_pose(t, 0, 0, 0, v_L, w_L), v_L, w_L, p, q)
    np.testing.assert_allclose(vx, v_d * np.cos(th_d), atol=1e-6)
    np.testing.assert_allclose(vy, v_d * np.sin(th_d), atol=1e-6)
    np.testing.assert_allclose(w_d, 0.6)
    # Inner slot (q = +0.5, left on a left turn) is slower than the leader, outer faster.
    assert v_d[1] < 1.0 < v_d[2]


def test_follower_errors_hand_values():
    e = follower_errors(
        np.array([0.0]),
        np.array([0.0]),
        np.array([0.0]),
        np.array([1.0]),
        np.array([2.0]),
        np.array([0.5]),
    )
    np.testing.assert_allclose(np.ravel(e), [1.0, 2.0, 0.5])
    e = follower_errors(
        np.array([0.0]),
        np.array([0.0]),
        np.array([math.pi / 2]),
        np.array([1.0]),
        np.array([2.0]),
        np.array([0.0]),
    )
    np.testing.assert_allclose(np.ravel(e), [2.0, -1.0, -math.pi / 2])


def test_wrap_angle():
    np.testing.assert_allclose(
        wrap_angle(np.array([3 * math.pi / 2, -3 * math.pi / 2, 0.1])),
        [-math.pi / 2, math.pi / 2, 0.1],
    )


def test_triangle_is_equilateral_and_centred():
    s = formation_slots("triangle", 3, 1.0)
    d = [np.linalg.norm(s[i] - s[j]) for i, j in [(0, 1), (1, 2), (0, 2)]]
    np.testing.assert_allclose(d, 1.0)
    np.testing.assert_allclose(s.mean(axis=0), 0.0, atol=1e-12)


@pytest.mark.parametrize("shape", ["wedge", "line", "column", "grid", "circle"])
def test_generated_shapes_keep_spacing(shape):
    s = formation_slots(shape, 30, 1.5)
    assert s.shape == (30, 2)
    dist = np.linalg.norm(s[:, None] - s[None], axis=-1) + np.eye(30) * 1e9
    assert dist.min() == pytest.approx(1.5, rel=1e-9)


def test_unknown_shape_names_the_field():
    with pytest.raises(UserError, match=r"^formation.shape: unknown shape 'star'"):
        formation_slots("star", 3, 1.0)
