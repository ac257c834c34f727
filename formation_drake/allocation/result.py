"""The allocation's result: `Allocation`, its path geometry and a `Collision` (Sec. 3.1).

Plain frozen dataclasses shared by the path, collision and allocation modules of the
package; they hold no behaviour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LINE = 0
ARC = 1


@dataclass(frozen=True)
class PathGeometry:
    """Each robot's allocated path as P padded pieces (lines and arcs), for `path_point`.

    Piece k of robot i starts at arc length `s0[i, k]` (inf for padding) and has length
    `length[i, k]`. A line starts at `origin[i, k]` with unit `direction[i, k]` and heading
    `heading0[i, k]`. An arc has centre `origin[i, k]`, `radius[i, k]`, start angle
    `heading0[i, k]` (the polar angle of its start point about the centre) and `turn[i, k]`
    = +1 (counter-clockwise) or -1 (clockwise). `final_heading[i]` is the tangent at the
    end of the path.
    """

    kind: np.ndarray  # (N, P) int8: LINE = 0, ARC = 1
    s0: np.ndarray  # (N, P) [m]
    length: np.ndarray  # (N, P) [m]
    origin: np.ndarray  # (N, P, 2) [m]
    direction: np.ndarray  # (N, P, 2)
    heading0: np.ndarray  # (N, P) [rad]
    radius: np.ndarray  # (N, P) [m]; 1 for lines
    turn: np.ndarray  # (N, P); 0 for lines
    final_heading: np.ndarray  # (N,) [rad]


@dataclass(frozen=True)
class Collision:
    """The first pair of robots that comes closer than the safety distance (Eq. (3))."""

    i: int  # robot indices, i < j
    j: int
    time: float  # first time their distance is below the safety distance [s]
    min_distance: float  # their closest approach [m]
    min_time: float  # when it happens [s]


@dataclass(frozen=True)
class Allocation:
    """The result of the target-point allocation (Sec. 3.1, Fig. 1). Arrays are read-only.

    `assignment[i]` is the index (into the `targets` given to `allocate`) of robot i's
    target. `rank` is the position of the assignment in the order of the Frobenius norm:
    0 for the best; k when the k assignments before it collided. `candidates_checked` =
    rank + 1 assignments went through the collision check.
    """

    assignment: np.ndarray  # (N,) int
    path_lengths: np.ndarray  # (N,) Eq. (1), or Eq. (2) with detours [m]
    straight_lengths: np.ndarray  # (N,) Eq. (1) straight start -> target distance [m]
    total_path: float  # sum of path_lengths [m] (paper: 28.2035 m)
    longest_path: float  # max of path_lengths [m] (paper: 10.6301 m)
    init_time: float  # longest_path / speed [s] (paper: 5.3150 s at v = 2 m/s)
    speeds: np.ndarray  # (N,) each robot's speed on its path [m/s]
    arrival_times: np.ndarray  # (N,) path_lengths / speeds [s]
    frobenius_norm: float  # ||A_k||_F = sqrt(sum of path_lengths**2) [m]
    rank: int
    candidates_checked: int
    min_separation: float  # closest approach of two robots in the collision model [m]
    starts: np.ndarray  # (N, 2) [m]
    targets_assigned: np.ndarray  # (N, 2) targets[assignment] [m]
    obstacles: np.ndarray  # (K, 3) x, y, influence radius [m]
    detours: tuple[tuple[int, ...], ...]  # per robot: obstacles it goes around, in order
    timing: str  # "constant_speed" | "synchronized"
    method: str  # "ranked" | "enumerate" | "identity"
    speed: float  # v of Eq. (3) [m/s]
    safety_distance: float  # [m]
    geometry: PathGeometry
