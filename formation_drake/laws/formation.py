"""Formation slots and follower-frame errors: Eq. (5), (6), (10), corrected.

Pure numpy; the Drake wrapper is `formation_drake.systems.virtual_leader`. The virtual
leader's pose is `formation_drake.kernels.virtual_leader.leader_pose` (one definition: the
kernel's, whose plain-Python form is the reference; docs/equations.md, "Virtual leader and
formation").
"""

from __future__ import annotations

import numpy as np


def slot_positions(
    x_L: float, y_L: float, th_L: float, p: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the slots (p forward, q left in the leader frame).

    The rotation of docs/equations.md, "Virtual leader and formation".
    """
    c, s = np.cos(th_L), np.sin(th_L)
    return x_L + p * c - q * s, y_L + p * s + q * c


def slot_reference(
    x_L: float,
    y_L: float,
    th_L: float,
    v_L: float,
    w_L: float,
    p: np.ndarray,
    q: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Admissible reference (x_d, y_d, theta_d, v_d, w_d) of each slot, Eq. (5)-(6) corrected.

    A slot rigidly attached to a leader that turns at w_L moves with speed
    v_d = sqrt((v_L - w_L q)^2 + (w_L p)^2) along heading th_L + atan2(w_L p, v_L - w_L q);
    using theta_d = th_L on a curve would ask for a non-holonomic violation
    (docs/equations.md, "Virtual leader and formation").
    """
    x_d, y_d = slot_positions(x_L, y_L, th_L, p, q)
    vx = v_L - w_L * q
    vy = w_L * p
    v_d = np.hypot(vx, vy)
    th_d = th_L + np.arctan2(vy, vx)
    w_d = np.full_like(v_d, w_L)
    return x_d, y_d, th_d, v_d, w_d


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def follower_errors(
    x: np.ndarray,
    y: np.ndarray,
    theta: np.ndarray,
    x_d: np.ndarray,
    y_d: np.ndarray,
    theta_d: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Follower-frame tracking errors (e_x, e_y, e_theta): Eq. (6) and (10), corrected.

    e_x = cos(theta) dx + sin(theta) dy, e_y = -sin(theta) dx + cos(theta) dy,
    e_theta = wrap(theta_d - theta), with dx = x_d - x, dy = y_d - y.
    """
    dx = x_d - x
    dy = y_d - y
    c, s = np.cos(theta), np.sin(theta)
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(theta_d - theta)
