"""Safety over the whole run: obstacle clearance and robot separation. Pure numpy/scipy.

The paper checks collisions only in its allocation model (Eq. (3), straight lines at
constant speed) and ignores the obstacles once tracking starts. This module measures
what the robots actually did, from the logged positions of the whole run
(initialization and tracking):

* **Obstacle clearance** of robot i to obstacle k at time t:
  ``|p_i(t) - c_k| - r_k - rho``, with c_k, r_k the obstacle's centre and influence
  radius and rho the robot's footprint radius (`RobotParams.footprint_radius`, the
  circle around its body). Negative means that the body overlaps the obstacle's
  influence disc: a violation of depth ``-clearance``.
* **Robot separation** of robots i, j: ``|p_i(t) - p_j(t)|`` between centres, against
  ``allocation.safety_distance`` (the same measure as Eq. (3)'s collision check). Closer
  is a violation of depth ``safety_distance - distance``.

Both are evaluated at the logged samples (``simulation.log_period``), so an approach
between two samples is not seen; at 2 m/s and the default 0.01 s that is 2 cm of path.
The time in violation is the number of logged samples in which at least one robot (or
pair) violates, times the log period. The numbers go into ``metrics.json`` under
``"safety"`` (`SAFETY_KEYS`); docs/safety.md has the definitions and the decisions.

Cost: obstacle clearance is O(T N K) in chunks of samples; the nearest neighbour of every
robot at every sample is O(T N^2 / 2) for N <= DENSE_MAX_ROBOTS and, beyond, a compiled
cell list (`formation_drake.kernels.neighbours`, O(T N) for robots spread over the plane;
the numbers of the k-d tree per sample it replaced, to the last digit); the run's
`metrics.min_pairwise_distance` takes its minimum from the same array.
"""

from __future__ import annotations

import math

import numpy as np

from formation_drake.formats.text_tables import markdown_table

# Above this many robots the nearest neighbours come from the compiled cell list.
DENSE_MAX_ROBOTS = 64
# Samples x robots x (robots or obstacles) evaluated at once.
_CHUNK_ELEMENTS = 2_000_000

# The scalar entries of the "safety" group of metrics.json, in the order they are shown.
SAFETY_KEYS = (
    "violation",  # 1 if any kind was violated at any logged sample, else 0
    "footprint_radius",  # rho [m]
    "safety_distance",  # [m]
    "num_obstacles",
    "min_obstacle_clearance",  # over robots, obstacles and the whole run [m]; nan: none
    "min_obstacle_clearance_initialization",  # the same over t < tracking start [m]
    "min_obstacle_clearance_tracking",  # the same over t >= tracking start [m]
    "obstacle_worst_robot",  # index of the robot at the minimum (f = index + 1)
    "obstacle_worst_obstacle",  # index into world.obstacles
    "obstacle_worst_time",  # [s]
    "obstacle_worst_x",  # robot position at the minimum [m]
    "obstacle_worst_y",
    "obstacle_violation_depth",  # max(0, -min_obstacle_clearance) [m]
    "obstacle_violation_time",  # time with at least one robot inside an obstacle [s]
    "obstacle_violating_robots",  # robots that were inside an obstacle at some sample
    "min_robot_distance",  # between two robot centres over the whole run [m]
    "min_robot_distance_initialization",
    "min_robot_distance_tracking",
    "robot_worst_i",  # the pair at the minimum, i < j
    "robot_worst_j",
    "robot_worst_time",  # [s]
    "robot_worst_x",  # midpoint of the pair at the minimum [m]
    "robot_worst_y",
    "robot_violation_depth",  # max(0, safety_distance - min_robot_distance) [m]
    "robot_violation_time",  # time with at least one pair closer than safety_distance [s]
    "robot_violating_robots",  # robots that were too close to another at some sample
)
# Per-robot lists of the "safety" group (N values each; nan where none exists).
SAFETY_LISTS = (
    "robot_min_obstacle_clearance",  # min over obstacles and time [m]
    "robot_obstacle",  # the obstacle at that minimum
    "robot_obstacle_time",  # when [s]
    "robot_obstacle_violation_time",  # time with this robot inside an obstacle [s]
    "robot_min_distance",  # distance to the nearest other robot, min over time [m]
    "robot_nearest",  # that robot
    "robot_nearest_time",  # when [s]
    "robot_distance_violation_time",  # time closer than the safety distance to another [s]
)


def _chunk(n_per_sample: int) -> int:
    return max(1, _CHUNK_ELEMENTS // max(n_per_sample, 1))


def obstacle_clearance(
    xy: np.ndarray, obstacles: np.ndarray, footprint_radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clearance of every robot to its nearest obstacle at every sample.

    clearance = |p_i - c_k| - r_k - rho, minimised over the obstacles k.

    Args:
        xy: (T, N, 2) robot centres [m].
        obstacles: (K, 3) rows x, y, influence radius [m]; K = 0 gives +inf.
        footprint_radius: rho [m].

    Returns:
        (clearance (T, N) [m], index of the obstacle at that clearance (T, N), -1 if
        none, and the minimum over time of each robot's clearance to each obstacle
        (N, K) [m]).
    """
    xy = np.asarray(xy, dtype=float)
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    T, N = xy.shape[:2]
    best = np.full((T, N), np.inf)
    which = np.full((T, N), -1, dtype=np.int64)
    per_obstacle = np.full((N, obs.shape[0]), np.inf)
    step = _chunk(N)
    for k, (ox, oy, r) in enumerate(obs):
        for a in range(0, T, step):
            p = xy[a : a + step]
            c = np.hypot(p[..., 0] - ox, p[..., 1] - oy) - r - footprint_radius
            closer = c < best[a : a + step]
            best[a : a + step][closer] = c[closer]
            which[a : a + step][closer] = k
            if c.size:
                per_obstacle[:, k] = np.minimum(per_obstacle[:, k], c.min(axis=0))
    return best, which, per_obstacle


def nearest_neighbours(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from every robot to its nearest other robot at every sample.

    Args:
        xy: (T, N, 2) robot centres [m].

    Returns:
        (distance (T, N) [m], index of that neighbour (T, N)); +inf and -1 for N < 2.
    """
    xy = np.asarray(xy, dtype=float)
    T, N = xy.shape[:2]
    dist = np.full((T, N), np.inf)
    other = np.full((T, N), -1, dtype=np.int64)
    if N < 2:
        return dist, other
    if N > DENSE_MAX_ROBOTS:
        if np.isfinite(xy).all():
            from formation_drake.kernels.neighbours import nearest_neighbours_into

            nearest_neighbours_into(np.ascontiguousarray(xy), dist, other)
            return dist, other
        # A non-finite position (a diverged run stops before this): the k-d tree refuses it.
        from scipy.spatial import cKDTree

        for k in range(T):
            d, j = cKDTree(xy[k]).query(xy[k], k=2)
            # Coincident robots: the query may return the robot itself second.
            self_first = j[:, 0] == np.arange(N)
            dist[k] = np.where(self_first, d[:, 1], d[:, 0])
            other[k] = np.where(self_first, j[:, 1], j[:, 0])
        return dist, other
    step = _chunk(N * N)
    eye = np.eye(N, dtype=bool)
    for a in range(0, T, step):
        p = xy[a : a + step]
        d = np.hypot(p[:, :, None, 0] - p[:, None, :, 0], p[:, :, None, 1] - p[:, None, :, 1])
        d[:, eye] = np.inf
        j = d.argmin(axis=2)
        dist[a : a + step] = np.take_along_axis(d, j[..., None], axis=2)[..., 0]
        other[a : a + step] = j
    return dist, other


def _phase_min(values: np.ndarray, mask: np.ndarray) -> float:
    return float(values[mask].min()) if mask.any() and values.size else math.nan


def _nan_if_inf(x: float) -> float:
    return x if math.isfinite(x) else math.nan


def safety_summary(
    t: np.ndarray,
    xy: np.ndarray,
    obstacles: np.ndarray,
    footprint_radius: float,
    safety_distance: float,
    tracking_start: float,
    neighbours: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """The "safety" group of metrics.json for one run (module docstring: definitions).

    Args:
        t: (T,) uniformly spaced log times [s].
        xy: (T, N, 2) robot centres [m].
        obstacles: (K, 3) rows x, y, influence radius [m].
        footprint_radius: rho [m].
        safety_distance: the allocation's safety distance [m].
        tracking_start: end of the initialization [s].
        neighbours: `nearest_neighbours(xy)` if already computed; None: computed here.

    Returns:
        {key: number} for every key of `SAFETY_KEYS` and {name: [N numbers]} for
        `SAFETY_LISTS`; nan where a quantity does not exist (no obstacles, one robot, no
        sample in a phase).
    """
    t = np.asarray(t, dtype=float)
    xy = np.asarray(xy, dtype=float)
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    T, N = xy.shape[:2]
    dt = float(t[1] - t[0]) if T > 1 else 0.0
    init = t < tracking_start - 1e-12
    track = ~init
    nan = math.nan
    out: dict = {
        "footprint_radius": float(footprint_radius),
        "safety_distance": float(safety_distance),
        "num_obstacles": int(obs.shape[0]),
    }

    clear, which, _ = obstacle_clearance(xy, obs, footprint_radius)
    rows = np.arange(N)
    lists: dict[str, np.ndarray] = {}
    if obs.shape[0] and T:
        k, i = np.unravel_index(int(np.argmin(clear)), clear.shape)
        worst = float(clear[k, i])
        inside = clear < 0.0
        out.update(
            min_obstacle_clearance=worst,
            min_obstacle_clearance_initialization=_phase_min(clear, init),
            min_obstacle_clearance_tracking=_phase_min(clear, track),
            obstacle_worst_robot=int(i),
            obstacle_worst_obstacle=int(which[k, i]),
            obstacle_worst_time=float(t[k]),
            obstacle_worst_x=float(xy[k, i, 0]),
            obstacle_worst_y=float(xy[k, i, 1]),
            obstacle_violation_depth=max(0.0, -worst),
            obstacle_violation_time=float(inside.any(axis=1).sum()) * dt,
            obstacle_violating_robots=int(inside.any(axis=0).sum()),
        )
        kt = clear.argmin(axis=0)
        lists.update(
            robot_min_obstacle_clearance=clear[kt, rows],
            robot_obstacle=which[kt, rows].astype(float),
            robot_obstacle_time=t[kt],
            robot_obstacle_violation_time=inside.sum(axis=0) * dt,
        )
    else:
        for key in SAFETY_KEYS:
            if key.startswith(("min_obstacle", "obstacle_worst")):
                out[key] = nan
        out.update(obstacle_violation_depth=0.0, obstacle_violation_time=0.0)
        out["obstacle_violating_robots"] = 0

    near, partner = nearest_neighbours(xy) if neighbours is None else neighbours
    if N >= 2 and T:
        k, i = np.unravel_index(int(np.argmin(near)), near.shape)
        j = int(partner[k, i])
        dmin = float(near[k, i])
        close = near < safety_distance
        out.update(
            min_robot_distance=dmin,
            min_robot_distance_initialization=_phase_min(near, init),
            min_robot_distance_tracking=_phase_min(near, track),
            robot_worst_i=min(int(i), j),
            robot_worst_j=max(int(i), j),
            robot_worst_time=float(t[k]),
            robot_worst_x=float((xy[k, i, 0] + xy[k, j, 0]) / 2.0),
            robot_worst_y=float((xy[k, i, 1] + xy[k, j, 1]) / 2.0),
            robot_violation_depth=max(0.0, safety_distance - dmin),
            robot_violation_time=float(close.any(axis=1).sum()) * dt,
            robot_violating_robots=int(close.any(axis=0).sum()),
        )
        kt = near.argmin(axis=0)
        lists.update(
            robot_min_distance=near[kt, rows],
            robot_nearest=partner[kt, rows].astype(float),
            robot_nearest_time=t[kt],
            robot_distance_violation_time=close.sum(axis=0) * dt,
        )
    else:
        for key in SAFETY_KEYS:
            if key.startswith(("min_robot", "robot_worst")):
                out[key] = nan
        out.update(robot_violation_depth=0.0, robot_violation_time=0.0)
        out["robot_violating_robots"] = 0
    out["violation"] = int(
        out["obstacle_violating_robots"] > 0 or out["robot_violating_robots"] > 0
    )
    ordered = {key: out[key] for key in SAFETY_KEYS}
    for name in SAFETY_LISTS:
        values = lists.get(name, np.full(N, nan))
        ordered[name] = [_nan_if_inf(float(v)) for v in values]
    return ordered


def clearance_by_obstacle(
    xy: np.ndarray, obstacles: np.ndarray, footprint_radius: float
) -> list[list[float]]:
    """(N, K) minimum over time of each robot's clearance to each obstacle [m].

    Written to metrics.json as "safety_by_obstacle" beside the "safety" group (a matrix
    does not fit the flat columns of a batch table, which leave it out).
    """
    return obstacle_clearance(xy, obstacles, footprint_radius)[2].tolist()


def _phase(time: float, tracking_start: float) -> str:
    return "initialization" if time < tracking_start - 1e-12 else "tracking"


def _num(x: float) -> str:
    return f"{x:.3f}"


def violation_lines(safety: dict, tracking_start: float) -> list[str]:
    """One line per kind of violation in a "safety" group, naming who, where and when.

    Robots are named f1..fN as in the metrics tables (f = index + 1), obstacles by their
    scenario field ``world.obstacles[k]``. Empty when the run was safe.
    """
    out = []
    if safety.get("obstacle_violating_robots", 0):
        i = int(safety["obstacle_worst_robot"])
        k = int(safety["obstacle_worst_obstacle"])
        t = float(safety["obstacle_worst_time"])
        out.append(
            f"obstacle clearance violated: robot f{i + 1} (footprint radius "
            f"{safety['footprint_radius']:g} m) overlapped world.obstacles[{k}] by "
            f"{_num(safety['obstacle_violation_depth'])} m at t = {t:.2f} s, during "
            f"{_phase(t, tracking_start)}; {safety['obstacle_violating_robots']} robot(s) "
            f"inside an obstacle for {safety['obstacle_violation_time']:.2f} s in all"
        )
    if safety.get("robot_violating_robots", 0):
        i, j = int(safety["robot_worst_i"]), int(safety["robot_worst_j"])
        t = float(safety["robot_worst_time"])
        out.append(
            f"safety distance violated: robots f{i + 1} and f{j + 1} came within "
            f"{_num(safety['min_robot_distance'])} m, "
            f"{_num(safety['robot_violation_depth'])} m inside allocation.safety_distance "
            f"{safety['safety_distance']:g} m, at t = {t:.2f} s, during "
            f"{_phase(t, tracking_start)}; {safety['robot_violating_robots']} robot(s) too "
            f"close for {safety['robot_violation_time']:.2f} s in all"
        )
    return out


def safety_text(safety: dict) -> str:
    """The two summary lines `run` prints below the metrics table."""
    if not safety:
        return ""
    parts = []
    c = safety.get("min_obstacle_clearance")
    if safety.get("num_obstacles", 0) and c is not None and math.isfinite(c):
        robot = int(safety["obstacle_worst_robot"]) + 1
        parts.append(
            f"min obstacle clearance, whole run: {_num(c)} m (robot f{robot}"
            f", world.obstacles[{int(safety['obstacle_worst_obstacle'])}], t = "
            f"{safety['obstacle_worst_time']:.2f} s; footprint radius "
            f"{safety['footprint_radius']:g} m)"
        )
    else:
        parts.append("min obstacle clearance: no obstacles")
    d = safety.get("min_robot_distance")
    if d is not None and math.isfinite(d):
        parts.append(
            f"min robot distance, whole run: {_num(d)} m (f"
            f"{int(safety['robot_worst_i']) + 1}, f{int(safety['robot_worst_j']) + 1}, t = "
            f"{safety['robot_worst_time']:.2f} s; safety distance "
            f"{safety['safety_distance']:g} m)"
        )
    return "\n".join(parts)


def worst_cases(safety: dict) -> list[tuple[float, float, str]]:
    """(x, y, label) of the worst violation of each kind, for the figure and the replay.

    The obstacle case is the robot's centre at its deepest overlap; the pair case the
    midpoint of the two robots at their closest approach. Empty when the run was safe.
    """
    out = []
    if safety.get("obstacle_violating_robots", 0):
        out.append(
            (
                float(safety["obstacle_worst_x"]),
                float(safety["obstacle_worst_y"]),
                f"f{int(safety['obstacle_worst_robot']) + 1} in obstacle "
                f"{int(safety['obstacle_worst_obstacle'])} by "
                f"{safety['obstacle_violation_depth']:.2f} m, t = "
                f"{safety['obstacle_worst_time']:.2f} s",
            )
        )
    if safety.get("robot_violating_robots", 0):
        out.append(
            (
                float(safety["robot_worst_x"]),
                float(safety["robot_worst_y"]),
                f"f{int(safety['robot_worst_i']) + 1}-f{int(safety['robot_worst_j']) + 1} "
                f"{safety['min_robot_distance']:.2f} m apart, t = "
                f"{safety['robot_worst_time']:.2f} s",
            )
        )
    return out


def _worst(values: list) -> float:
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return min(finite) if finite else math.nan


def _cell(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.3f}"


def safety_counts(runs: list[dict]) -> dict:
    """Over the runs' metric dicts: how many ran, how many had a violation of each kind,
    and the worst obstacle clearance and robot distance (nan where none exists)."""
    groups = [r.get("safety") or {} for r in runs]
    return {
        "runs": len(groups),
        "violation": sum(bool(g.get("violation")) for g in groups),
        "obstacle": sum(bool(g.get("obstacle_violating_robots")) for g in groups),
        "robots": sum(bool(g.get("robot_violating_robots")) for g in groups),
        "min_obstacle_clearance": _worst([g.get("min_obstacle_clearance") for g in groups]),
        "min_robot_distance": _worst([g.get("min_robot_distance") for g in groups]),
    }


def safety_markdown(results: dict[str, list[dict]], controllers: list[str]) -> str:
    """The safety table of a comparison: per controller, the runs with a violation.

    Args:
        results: controller -> metric dicts of its ok runs (each with a "safety" group).
        controllers: row order.
    """
    header = [
        "Controller",
        "runs",
        "with a violation",
        "inside an obstacle",
        "closer than the safety distance",
        "min obstacle clearance [m]",
        "min robot distance [m]",
    ]
    body = []
    for c in controllers:
        k = safety_counts(list(results.get(c, [])))
        body.append(
            [c, k["runs"], k["violation"], k["obstacle"], k["robots"]]
            + [_cell(k["min_obstacle_clearance"]), _cell(k["min_robot_distance"])]
        )
    lines = [
        "## Safety over the whole run",
        "",
        markdown_table(header, body, ["left"] + ["right"] * 6).rstrip("\n"),
        "",
        "Clearance = distance to the obstacle's centre - influence radius - robot footprint "
        "radius; robot distance between centres, against allocation.safety_distance; both "
        "the worst over the runs, at the logged samples of initialization and tracking "
        "(docs/safety.md).",
    ]
    return "\n".join(lines) + "\n"
