"""Formation shapes: slot offsets (p forward, q left) in the virtual leader's frame (Fig. 3)."""

from __future__ import annotations

import math

import numpy as np

from formation_drake.errors import UserError

SHAPES = ("triangle", "wedge", "line", "column", "grid", "circle", "explicit")


def formation_slots(
    shape: str, num_robots: int, spacing: float, explicit: list[list[float]] | None = None
) -> np.ndarray:
    """Slot offsets (N, 2) as (p, q) in the leader frame, centred on the leader.

    Args:
        shape: one of SHAPES. "triangle" is the paper's 3-robot triangle (Sec. 4, Fig. 7);
            "wedge" a V opening backwards; "line" abreast (side by side); "column" one
            behind the other; "grid" a near-square block; "circle" a ring.
        num_robots: N >= 1.
        spacing: distance between neighbouring slots [m].
        explicit: for shape "explicit", the list of [p, q] pairs.
    """
    if shape not in SHAPES:
        raise UserError(f"formation.shape: unknown shape {shape!r} (known: {', '.join(SHAPES)})")
    if shape != "explicit":
        if num_robots < 1:
            raise UserError(f"formation.num_robots: must be at least 1, got {num_robots}")
        if not (math.isfinite(spacing) and spacing > 0):
            raise UserError(f"formation.spacing: must be a positive number, got {spacing!r}")
    n = num_robots
    if shape == "explicit":
        pts = np.asarray(explicit or [], dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
            raise UserError("formation.slots: need a list of [p, q] pairs for shape 'explicit'")
        if not np.all(np.isfinite(pts)):
            bad = int(np.argwhere(~np.isfinite(pts))[0, 0])
            raise UserError(f"formation.slots[{bad}]: must be finite numbers")
        return pts
    if shape == "triangle":
        if n != 3:
            raise UserError(f"formation.num_robots: the triangle has 3 robots, got {n}")
        # An equilateral triangle with side `spacing`, apex forward, centroid on the leader.
        h = spacing * math.sqrt(3.0) / 2.0
        pts = np.array([[2 * h / 3, 0.0], [-h / 3, spacing / 2], [-h / 3, -spacing / 2]])
        return pts
    if shape == "wedge":
        # Apex robot, then pairs on both arms at 45 degrees behind it.
        k = np.arange(n)
        rank = (k + 1) // 2
        side = np.where(k % 2 == 1, 1.0, -1.0)
        side[0] = 0.0
        step = spacing / math.sqrt(2.0)
        pts = np.stack([-rank * step, side * rank * step], axis=1)
    elif shape == "line":
        pts = np.stack([np.zeros(n), (np.arange(n) - (n - 1) / 2) * spacing], axis=1)
    elif shape == "column":
        pts = np.stack([-(np.arange(n) - (n - 1) / 2) * spacing, np.zeros(n)], axis=1)
    elif shape == "grid":
        cols = math.ceil(math.sqrt(n))
        k = np.arange(n)
        pts = np.stack([-(k // cols) * spacing, (k % cols) * spacing], axis=1)
    else:  # circle
        ang = 2 * np.pi * np.arange(n) / n
        radius = spacing / (2 * math.sin(math.pi / n)) if n > 1 else 0.0
        pts = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    return pts - pts.mean(axis=0)


def outline_edges(points: np.ndarray) -> list[tuple[int, int]]:
    """Edges (i, j) of the formation's outline: its convex hull, in order around it.

    Args:
        points: (N, 2) positions of the robots' slots [m] (any rigid motion of the
            formation gives the same edges).

    Returns:
        The hull's edges as index pairs, closed (the last one returns to the first);
        for collinear points (a line or a column) the open chain along the line; for
        fewer than two points, none.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = len(p)
    if n < 2:
        return []
    centred = p - p.mean(axis=0)
    # Principal direction; if the points span no area, they are a chain along it.
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    scale = max(float(sv[0]), 1e-12)
    if len(sv) < 2 or sv[1] <= 1e-9 * scale:
        axis = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])  # a fixed sign: +x or +y
        order = np.argsort(centred @ axis, kind="stable")
        return [(int(a), int(b)) for a, b in zip(order[:-1], order[1:], strict=True)]
    # Andrew's monotone chain (counter-clockwise), collinear hull points dropped.
    idx = sorted(range(n), key=lambda k: (p[k, 0], p[k, 1]))

    def cross(o: int, a: int, b: int) -> float:
        return float(
            (p[a, 0] - p[o, 0]) * (p[b, 1] - p[o, 1]) - (p[a, 1] - p[o, 1]) * (p[b, 0] - p[o, 0])
        )

    lower: list[int] = []
    for k in idx:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], k) <= 1e-12 * scale**2:
            lower.pop()
        lower.append(k)
    upper: list[int] = []
    for k in reversed(idx):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], k) <= 1e-12 * scale**2:
            upper.pop()
        upper.append(k)
    hull = lower[:-1] + upper[:-1]
    return [(hull[k], hull[(k + 1) % len(hull)]) for k in range(len(hull))]


def min_slot_spacing(slots: np.ndarray) -> float:
    """The smallest distance between two formation slots [m] (inf for one robot)."""
    if len(slots) < 2:
        return float("inf")
    d = np.hypot(*(slots[:, None, :] - slots[None, :, :]).transpose(2, 0, 1))
    d[np.diag_indices_from(d)] = np.inf
    return float(d.min())
