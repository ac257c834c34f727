"""Checks before simulating: inputs that cannot be run safely are refused (docs/failures.md).

`check_scenario` refuses, with one `UserError` naming the field the user wrote, a
scenario in which

* a target point lies inside an obstacle (its centre closer than the influence radius
  plus the robot's footprint radius): the formation's slots at ``leader.start``, where
  tracking starts, and ``allocation.extra_targets``;
* a robot starts inside an obstacle (the same measure);
* two robots start closer than ``allocation.safety_distance`` (or at the same point);
* two slots of the formation are closer than the safety distance (the formation itself
  would violate it during the whole tracking phase).

A start is named by what produced it: ``initial.poses[i]`` when the user gave the
poses; ``initial.offset`` (obstacles) or ``formation.spacing`` / ``formation.slots[j]``
(pairs) when the poses are the slots shifted by the offset; ``randomization.start_jitter``
with the seed when only the seeded perturbation makes it unsafe. The starts are exactly those of
the simulation (`builder.initial_state` with the seed's generator), so every seed of a
comparison or sweep is checked before a cluster starts. `check_out_dir` refuses an
``--out`` that exists and is not a folder, or where nothing can be written.

The measure of "inside" is that of `formation_drake.evaluation.safety` (docs/safety.md).
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import numpy as np

from formation_drake.errors import UserError

# Up to this many points the close pairs are found among all pairs (numpy); above, by a
# k-d tree (scipy.spatial, whose import alone costs about 0.1 s of CPU).
DENSE_MAX_POINTS = 256


def _pt(p: np.ndarray) -> str:
    return f"({p[0]:.4g}, {p[1]:.4g})"


def _inside_obstacle(points: np.ndarray, obstacles: np.ndarray, footprint: float):
    """(point index, obstacle index, distance) of the first point inside an obstacle."""
    if obstacles.shape[0] == 0 or points.shape[0] == 0:
        return None
    d = np.hypot(
        points[:, None, 0] - obstacles[None, :, 0], points[:, None, 1] - obstacles[None, :, 1]
    )
    inside = d < obstacles[None, :, 2] + footprint
    if not inside.any():
        return None
    i, k = np.argwhere(inside)[0]
    return int(i), int(k), float(d[i, k])


def _obstacle_text(k: int, obstacles: np.ndarray, distance: float, footprint: float) -> str:
    r = obstacles[k, 2]
    return (
        f"{distance:.4g} m from the centre of world.obstacles[{k}], inside its influence "
        f"radius {r:g} m + robot.footprint_radius {footprint:g} m"
    )


def _close_pair(points: np.ndarray, distance: float):
    """(i, j, d), i < j, of the pair closer than `distance` (or coincident) with the
    smallest j, then i; None if there is none."""
    n = points.shape[0]
    if n < 2:
        return None
    if n <= DENSE_MAX_POINTS:  # every pair: cheaper than importing scipy.spatial
        i, j = np.triu_indices(n, 1)
        pairs = np.stack([i, j], axis=1)
    else:
        from scipy.spatial import cKDTree

        pairs = cKDTree(points).query_pairs(max(distance, 0.0), output_type="ndarray")
    if pairs.size == 0:
        return None
    d = np.hypot(*(points[pairs[:, 0]] - points[pairs[:, 1]]).T)
    bad = (d < distance) | (d == 0.0)
    if not bad.any():
        return None
    pairs, d = pairs[bad], d[bad]
    k = int(np.lexsort((pairs[:, 0], pairs[:, 1]))[0])
    return int(pairs[k, 0]), int(pairs[k, 1]), float(d[k])


def _pair_text(i: int, j: int, d: float, what: str, safety: float) -> str:
    if d == 0.0:
        return f"{what} of robots f{i + 1} and f{j + 1} coincide"
    return (
        f"{what} of robots f{i + 1} and f{j + 1} are {d:.4g} m apart, closer than "
        f"allocation.safety_distance {safety:g} m"
    )


def check_scenario(s) -> None:
    """UserError (one line, naming the field) if `s` cannot be run safely (module doc).

    Args:
        s: a validated `Scenario` (seed, jitter and overrides applied).
    """
    from formation_drake.builder import initial_state, scenario_slots

    slots, targets = scenario_slots(s)
    f = s.formation
    n = f.num_robots if f.shape != "explicit" else len(f.slots)
    a = s.allocation
    obs = np.asarray(s.world.obstacles, dtype=float).reshape(-1, 3)
    fp = float(s.robot.footprint_radius)
    D = float(a.safety_distance)

    # Targets: the slots at the leader's start (where tracking starts), then the extras;
    # without allocation only the first n are used.
    used = targets if a.enabled else targets[:n]
    hit = _inside_obstacle(used, obs, fp)
    if hit is not None:
        j, k, d = hit
        where = _obstacle_text(k, obs, d, fp)
        if j >= n:
            e = j - n
            raise UserError(
                f"allocation.extra_targets[{e}]: target point {_pt(used[j])} is {where}"
            )
        raise UserError(
            f"world.obstacles[{k}]: target point {j} at {_pt(used[j])} (slot {j} of the "
            f"formation at leader.start, where tracking starts) is {where}"
        )
    pair = _close_pair(slots[:n], D)
    if pair is not None and D > 0:
        i, j, d = pair
        field = f"formation.slots[{j}]" if f.shape == "explicit" else "formation.spacing"
        raise UserError(
            f"{field}: {_pair_text(i, j, d, 'the slots', D)}, so the formation itself "
            "violates the safety distance while it is tracked"
        )

    given = bool(s.initial.poses)
    nominal_s = dataclasses.replace(
        s, randomization=dataclasses.replace(s.randomization, enabled=False)
    )
    rng_seed = s.simulation.seed
    nominal = initial_state(nominal_s, targets, n, np.random.default_rng(rng_seed))
    nominal = nominal.reshape(-1, 5)[:, :2]
    starts = initial_state(s, targets, n, np.random.default_rng(rng_seed)).reshape(-1, 5)[:, :2]
    jitter = f"randomization.start_jitter: with simulation.seed {rng_seed}"

    hit = _inside_obstacle(nominal, obs, fp)
    if hit is not None:
        i, k, d = hit
        where = _obstacle_text(k, obs, d, fp)
        if given:
            raise UserError(
                f"initial.poses[{i}]: robot f{i + 1} starts at {_pt(nominal[i])}, {where}"
            )
        raise UserError(
            f"initial.offset: robot f{i + 1} starts at its slot shifted by initial.offset, "
            f"{_pt(nominal[i])}, {where}"
        )
    hit = _inside_obstacle(starts, obs, fp)
    if hit is not None:
        i, k, d = hit
        raise UserError(
            f"{jitter} robot f{i + 1} starts at {_pt(starts[i])}, {_obstacle_text(k, obs, d, fp)}"
        )

    pair = _close_pair(nominal, D)
    if pair is not None:
        i, j, d = pair
        if given:
            raise UserError(f"initial.poses[{j}]: {_pair_text(i, j, d, 'the starts', D)}")
        field = f"formation.slots[{j}]" if f.shape == "explicit" else "formation.spacing"
        raise UserError(
            f"{field}: {_pair_text(i, j, d, 'the starts (slots shifted by initial.offset)', D)}"
        )
    pair = _close_pair(starts, D)
    if pair is not None:
        i, j, d = pair
        raise UserError(f"{jitter} {_pair_text(i, j, d, 'the jittered starts', D)}")


def check_out_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """UserError if `path` exists and is not a folder, or if no file can be made there.

    A missing folder is fine when its nearest existing ancestor is a writable folder (it
    is created when the run writes). Writability is tried with a temporary file, which
    also holds for root and for read-only file systems.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"{option}: {out} exists and is not a folder")
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise UserError(f"{option}: {out}: {probe} is a file, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".write-test-", dir=probe)
    except OSError as e:
        raise UserError(f"{option}: cannot write in {probe}: {e.strerror or e}") from None
    os.close(fd)
    os.unlink(tmp)
    return out


def check_fresh_run_dir(
    path: str | os.PathLike, force: bool, own_files: tuple[str, ...], option: str = "--out"
) -> Path:
    """`check_out_dir`, and refuse a folder that already holds files (another run's).

    A run folder holds one run: writing a second one into it would leave the first one's
    files (a replay, a figure) beside the new ones, and the page would show them. With
    `force` the files of `own_files` left by an earlier run are removed first; anything
    else in the folder is left alone.
    """
    out = check_out_dir(path, option)
    if not out.is_dir():
        return out
    present = sorted(p.name for p in out.iterdir())
    if not present:
        return out
    if not force:
        shown = ", ".join(present[:4]) + (" ..." if len(present) > 4 else "")
        raise UserError(
            f"{option}: {out} is not empty ({shown}); choose a new folder, or give --force "
            "to replace the run written there"
        )
    for name in own_files:
        target = out / name
        if target.is_file() or target.is_symlink():
            target.unlink()
    return out
