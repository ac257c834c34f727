"""Target-point allocation of the formation initialization (Sec. 3.1, Fig. 1 of the paper).

Pure numpy/scipy, no Drake. The modules, in the order of the paper's Figure 1:

- `paths`: path lengths from every start to every target, Eq. (1), and Eq. (2) around
  obstacles (`path_length_matrix`); the reference along each robot's allocated path,
  detour semicircles included (`path_point`);
- `ranking`: assignments ranked by the Frobenius norm of the selected path lengths (the
  sum of their squares), by the paper's literal enumeration or lazily by Murty's k-best
  assignment algorithm over `scipy.optimize.linear_sum_assignment`
  (`assignments_in_rank_order`);
- `collision`: the collision check of Eq. (3) with signed cos and sin, exact and
  vectorized over all pairs (`closest_approach`, `first_collision`, `detour_collision`);
- `allocate`: the first collision-free assignment in rank order (`allocate`);
- `result`: the dataclasses they exchange (`Allocation`, `PathGeometry`, `Collision`).

The public names of all five are importable from `formation_drake.allocation`. The
decisions where the paper is silent are written down in docs/allocation.md.
"""

from __future__ import annotations

import sys
import types

import formation_drake.allocation.paths as paths
from formation_drake.allocation.allocate import (
    COLLISION_MODELS,
    ENUMERATE_MAX_ASSIGNMENTS,
    ENUMERATE_MAX_ROBOTS,
    METHODS,
    TIMINGS,
    allocate,
    identity_allocation,
)
from formation_drake.allocation.collision import (
    DETOUR_CHECK_RESOLUTION,
    closest_approach,
    detour_collision,
    first_collision,
)
from formation_drake.allocation.paths import (
    detour_circles,
    path_length_matrix,
    path_point,
)
from formation_drake.allocation.ranking import assignments_in_rank_order
from formation_drake.allocation.result import ARC, LINE, Allocation, Collision, PathGeometry

__all__ = [
    "ARC",
    "COLLISION_MODELS",
    "DETOUR_CHECK_RESOLUTION",
    "ENUMERATE_MAX_ASSIGNMENTS",
    "ENUMERATE_MAX_ROBOTS",
    "LINE",
    "METHODS",
    "TIMINGS",
    "Allocation",
    "Collision",
    "PathGeometry",
    "allocate",
    "assignments_in_rank_order",
    "closest_approach",
    "detour_circles",
    "detour_collision",
    "first_collision",
    "identity_allocation",
    "path_length_matrix",
    "path_point",
]

# Settings that live in a submodule but are set on the package (tests switch the dense
# and the pruned crossing search of `path_length_matrix` by `_DENSE_CROSSING_LIMIT`).
_FORWARDED = {"_DENSE_CROSSING_LIMIT": paths}
_DENSE_CROSSING_LIMIT = paths._DENSE_CROSSING_LIMIT


class _Package(types.ModuleType):
    """The package module; a write to a forwarded setting reaches the module that reads it."""

    def __setattr__(self, name: str, value: object) -> None:
        if name in _FORWARDED:
            setattr(_FORWARDED[name], name, value)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
