"""The simple plant's state [x, y, theta, v, w] of free-floating robot chassis.

Pure numpy; the Drake wrapper is `formation_drake.systems.planar_robot_state`. Drake's
free body has positions [q_w, q_x, q_y, q_z, p_x, p_y, p_z] (the unit quaternion of its
frame in the world, then its origin) and velocities [w_x, w_y, w_z, v_x, v_y, v_z] (its
angular velocity and its origin's velocity, both in the world frame).
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def planar_state(
    quaternion: np.ndarray,
    position: np.ndarray,
    angular_velocity: np.ndarray,
    velocity: np.ndarray,
    previous_theta: np.ndarray,
    com_offset: float = 0.0,
) -> np.ndarray:
    """(N, 5) [x, y, theta, v, w] of N chassis frames with origin at the axle centre C.

    theta is the heading of the chassis x axis projected on the floor, unwrapped to lie
    within pi of `previous_theta` (so that it is continuous like the simple plant's);
    v is the forward speed of C along that heading, w the world yaw rate. x, y are those
    of the simple plant's tracked point, d = `com_offset` behind C (Eq. (4)).

    Args:
        quaternion: (N, 4) [q_w, q_x, q_y, q_z].
        position: (N, 3) of C in the world [m].
        angular_velocity: (N, 3) in the world [rad/s].
        velocity: (N, 3) of C in the world [m/s].
        previous_theta: (N,) a recent heading [rad].
        com_offset: d of Eq. (4) [m].
    """
    qw, qx, qy, qz = quaternion.T
    # First column of the rotation matrix: the chassis x axis in the world.
    hx = 1.0 - 2.0 * (qy * qy + qz * qz)
    hy = 2.0 * (qx * qy + qw * qz)
    yaw = np.arctan2(hy, hx)
    theta = previous_theta + np.remainder(yaw - previous_theta + np.pi, TWO_PI) - np.pi
    norm = np.hypot(hx, hy)
    cx, cy = hx / norm, hy / norm
    out = np.empty((len(yaw), 5))
    out[:, 0] = position[:, 0] - com_offset * cx
    out[:, 1] = position[:, 1] - com_offset * cy
    out[:, 2] = theta
    out[:, 3] = velocity[:, 0] * cx + velocity[:, 1] * cy
    out[:, 4] = angular_velocity[:, 2]
    return out
