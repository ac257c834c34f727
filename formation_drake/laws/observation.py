"""What a learned policy observes: one vector per robot, robot-major (docs/learning.md).

The one source of the observation: the Gymnasium and PettingZoo environments
(`formation_drake.envs`) and the ``policy`` controller block that runs a trained policy
in run, compare, sweep and tune compute it with `observe`, so a policy sees the same
numbers in training and in a study.

Robot i's features, in this order (units; bounds of the observation space):

====================  =====================================================  ===========
e_x, e_y              tracking errors in robot i's frame, Eq. (10) [m]        +-E
e_theta               heading error wrap(theta_d - theta) [rad]               [-pi, pi]
v, w                  robot i's measured speeds [m/s, rad/s]                  +-V, +-20 V
v_d, w_d              its slot's reference speeds [m/s, rad/s]                +-V, +-20 V
K neighbours          (dx, dy, present) of the K nearest robots [m, m, 1]     +-R, [0, 1]
K obstacles           (dx, dy, clearance, present) [m, m, m, 1]               +-R, [0, 1]
====================  =====================================================  ===========

E = `ObservationConfig.max_tracking_error`, V = ``simulation.divergence_speed`` (beyond
which a run counts as diverged; 20 V for yaw rates, as `simulate` checks), R =
`ObservationConfig.sensing_range`. Neighbour and obstacle offsets are in robot i's frame
(dx ahead, dy to the left), nearest first; an obstacle's clearance is its centre distance
minus its radius and the robot's footprint radius (`formation_drake.evaluation.safety`). A
neighbour or obstacle beyond R, or missing (fewer than K), reads (0, 0[, 0], 0). Every
feature is clipped into its bounds (NaN reads 0), so the vector always lies in the
space. The errors are computed by the position loop's compiled kernel
(`formation_drake.kernels.position_loop.follower_errors_step`), bit for bit the numbers
the paper's position loop sees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_drake.errors import UserError
from formation_drake.kernels.position_loop import follower_errors_step

# The own features of a robot, in order.
OWN_FEATURES = ("e_x", "e_y", "e_theta", "v", "w", "v_d", "w_d")
NEIGHBOUR_FEATURES = ("dx", "dy", "present")
OBSTACLE_FEATURES = ("dx", "dy", "clearance", "present")
# Yaw rates are bounded at this multiple of the speed bound (`simulate._check_divergence`).
YAW_RATE_FACTOR = 20.0


@dataclass
class ObservationConfig:
    """What a policy observes besides its own errors and speeds (docs/learning.md)."""

    # K nearest other robots observed (0: none).
    neighbours: int = 0
    # K nearest obstacles (world.obstacles) observed (0: none).
    obstacles: int = 0
    # Neighbours and obstacles beyond this distance are absent; bound of their offsets [m].
    sensing_range: float = 5.0
    # Bound of e_x and e_y [m]; the environments end an episode as diverged beyond it.
    max_tracking_error: float = 20.0

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        if self.neighbours < 0:
            raise UserError(f"{prefix}.neighbours: must be >= 0, got {self.neighbours}")
        if self.obstacles < 0:
            raise UserError(f"{prefix}.obstacles: must be >= 0, got {self.obstacles}")
        if not self.sensing_range > 0:
            raise UserError(f"{prefix}.sensing_range: must be positive")
        if not self.max_tracking_error > 0:
            raise UserError(f"{prefix}.max_tracking_error: must be positive")


def features_per_robot(config: ObservationConfig) -> int:
    """d, the length of one robot's observation."""
    return (
        len(OWN_FEATURES)
        + config.neighbours * len(NEIGHBOUR_FEATURES)
        + config.obstacles * len(OBSTACLE_FEATURES)
    )


def feature_names(config: ObservationConfig) -> list[str]:
    """The names of one robot's d features (``neighbour0.dx``, ...), in order."""
    names = list(OWN_FEATURES)
    for k in range(config.neighbours):
        names += [f"neighbour{k}.{f}" for f in NEIGHBOUR_FEATURES]
    for k in range(config.obstacles):
        names += [f"obstacle{k}.{f}" for f in OBSTACLE_FEATURES]
    return names


def robot_bounds(config: ObservationConfig, speed_bound: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), each (d,): the bounds of one robot's features (module table).

    Args:
        config: the observation settings.
        speed_bound: V, ``simulation.divergence_speed`` [m/s].
    """
    e, r, v = config.max_tracking_error, config.sensing_range, speed_bound
    w = YAW_RATE_FACTOR * speed_bound
    high = [e, e, np.pi, v, w, v, w]
    low = [-e, -e, -np.pi, -v, -w, -v, -w]
    for _ in range(config.neighbours):
        high += [r, r, 1.0]
        low += [-r, -r, 0.0]
    for _ in range(config.obstacles):
        high += [r, r, r, 1.0]
        low += [-r, -r, -r, 0.0]
    return np.array(low), np.array(high)


def _nearest(
    offsets: np.ndarray, distance: np.ndarray, k: int, sensing_range: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The k nearest of each robot's candidates: (indices (N, k), distances, present)."""
    n, m = distance.shape
    take = min(k, m)
    if take < m:
        idx = np.argpartition(distance, take - 1, axis=1)[:, :take]
    else:
        idx = np.broadcast_to(np.arange(m), (n, m)).copy()
    d = np.take_along_axis(distance, idx, axis=1)
    order = np.argsort(d, axis=1, kind="stable")
    idx = np.take_along_axis(idx, order, axis=1)
    d = np.take_along_axis(d, order, axis=1)
    present = np.isfinite(d) & (d <= sensing_range)
    return idx, d, present


def _in_robot_frame(dx: np.ndarray, dy: np.ndarray, theta: np.ndarray) -> tuple:
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    return c * dx + s * dy, -s * dx + c * dy


def observe(
    reference: np.ndarray,
    state: np.ndarray,
    config: ObservationConfig,
    speed_bound: float,
    obstacles: np.ndarray | None = None,
    footprint_radius: float = 0.0,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """The (N, d) observation of N robots (module table), clipped into its bounds.

    Args:
        reference: (5N,) robot-major [x_d, y_d, theta_d, v_d, w_d].
        state: (5N,) robot-major measured [x, y, theta, v, w].
        config: neighbours, obstacles, bounds.
        speed_bound: V [m/s] (``simulation.divergence_speed``).
        obstacles: (M, 3) [x, y, radius] (``world.obstacles``), or None.
        footprint_radius: the robots' footprint radius rho [m] (clearances).
        bounds: `robot_bounds` of (config, speed_bound), if the caller keeps them.
    """
    reference = np.ascontiguousarray(reference, dtype=float)
    state = np.ascontiguousarray(state, dtype=float)
    n = state.size // 5
    errors = np.empty(3 * n)
    follower_errors_step(reference, state, np.zeros(1), errors, np.empty(n))
    x = state.reshape(n, 5)
    ref = reference.reshape(n, 5)
    out = np.zeros((n, features_per_robot(config)))
    out[:, 0], out[:, 1], out[:, 2] = errors[:n], errors[n : 2 * n], errors[2 * n :]
    out[:, 3:5] = x[:, 3:5]
    out[:, 5:7] = ref[:, 3:5]
    col = len(OWN_FEATURES)
    xy, theta = x[:, :2], x[:, 2]
    r = config.sensing_range
    if config.neighbours:
        k = config.neighbours
        dx = xy[None, :, 0] - xy[:, None, 0]
        dy = xy[None, :, 1] - xy[:, None, 1]
        dist = np.hypot(dx, dy)
        np.fill_diagonal(dist, np.inf)
        if n > 1:
            idx, _, present = _nearest(dx, dist, k, r)
            bx, by = _in_robot_frame(
                np.take_along_axis(dx, idx, axis=1), np.take_along_axis(dy, idx, axis=1), theta
            )
            block = np.zeros((n, k, 3))
            kk = idx.shape[1]
            block[:, :kk, 0] = np.where(present, bx, 0.0)
            block[:, :kk, 1] = np.where(present, by, 0.0)
            block[:, :kk, 2] = present
            out[:, col : col + 3 * k] = block.reshape(n, 3 * k)
        col += 3 * k
    if config.obstacles:
        k = config.obstacles
        obs = np.zeros((0, 3)) if obstacles is None else np.asarray(obstacles, float)
        obs = obs.reshape(-1, 3)
        if len(obs):
            dx = obs[None, :, 0] - xy[:, None, 0]
            dy = obs[None, :, 1] - xy[:, None, 1]
            dist = np.hypot(dx, dy)
            idx, d, _ = _nearest(dx, dist, k, np.inf)
            clearance = d - obs[idx, 2] - footprint_radius
            present = clearance <= r
            bx, by = _in_robot_frame(
                np.take_along_axis(dx, idx, axis=1), np.take_along_axis(dy, idx, axis=1), theta
            )
            block = np.zeros((n, k, 4))
            kk = idx.shape[1]
            block[:, :kk, 0] = np.where(present, bx, 0.0)
            block[:, :kk, 1] = np.where(present, by, 0.0)
            block[:, :kk, 2] = np.where(present, clearance, 0.0)
            block[:, :kk, 3] = present
            out[:, col : col + 4 * k] = block.reshape(n, 4 * k)
    low, high = bounds if bounds is not None else robot_bounds(config, speed_bound)
    nan = np.isnan(out)
    if nan.any():
        out[nan] = 0.0
    return np.clip(out, low, high, out=out)
