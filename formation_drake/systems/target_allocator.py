"""TargetAllocator: initial poses, target points, obstacles -> allocation (Sec. 3.1, Fig. 1)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from formation_drake.allocation import (
    Allocation,
    allocate,
    detour_circles,
    identity_allocation,
)
from formation_drake.errors import UserError

if TYPE_CHECKING:  # a config type in signatures only: systems sit below scenario
    from formation_drake.scenario import AllocationConfig


class TargetAllocator(LeafSystem):
    """Computes the target-point allocation once, at initialization, from the start poses.

    Implements Sec. 3.1 of the paper (Eq. (1)-(3), Fig. 1) through
    `formation_drake.allocation.allocate`. With `config.enabled` false robot i takes target
    i and the initialization phase has zero length. With `config.detour` "padded" the
    Eq. (2) detours go around the influence radius plus `footprint_radius` plus
    `config.obstacle_margin` (`allocation.detour_circles`); "paper" keeps Eq. (2) literal.

    Ports:
        initial_robot_state (input, 5N): the robots' state; read at initialization only.
        allocation (output, abstract `Allocation`): the result, constant afterwards.

    Args:
        num_robots: N.
        targets: (M, 2) target points (formation slots at the leader's start, then extras).
        config: method, timing, speed, safety distance, detour, margin.
        footprint_radius: the robots' footprint radius (`RobotParams.footprint_radius`) [m].
        obstacles: the world's obstacles, rows [x, y, influence radius] (``world.obstacles``).
    """

    def __init__(
        self,
        num_robots: int,
        targets: np.ndarray,
        config: AllocationConfig,
        footprint_radius: float,
        obstacles: list[list[float]],
    ) -> None:
        super().__init__()
        self.num_robots = num_robots
        self.targets = np.asarray(targets, dtype=float)
        self.config = config
        self.footprint_radius = float(footprint_radius)
        self.obstacles = [list(map(float, o)) for o in obstacles]
        self._state_port = self.DeclareVectorInputPort("initial_robot_state", 5 * num_robots)
        starts = np.zeros((num_robots, 2))
        placeholder = identity_allocation(starts, self.targets[:num_robots], config.speed)
        self._index = self.DeclareAbstractState(AbstractValue.Make(placeholder))
        self.DeclareStateOutputPort("allocation", self._index)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)

    def compute(self, robot_state: np.ndarray) -> Allocation:
        """The allocation for stacked robot state (5N,) (pure; called at initialization)."""
        starts = np.asarray(robot_state, dtype=float).reshape(-1, 5)[:, :2]
        c = self.config
        if not c.enabled:
            return identity_allocation(starts, self.targets[: self.num_robots], c.speed)
        padding = self.footprint_radius + c.obstacle_margin if c.detour == "padded" else 0.0
        circles = detour_circles(self.obstacles, padding, np.vstack([starts, self.targets]))
        try:
            return allocate(
                starts,
                self.targets,
                speed=c.speed,
                safety_distance=c.safety_distance,
                obstacles=[tuple(o) for o in circles],
                method=c.method,
                timing=c.timing,
                collision_model="paths" if c.detour == "padded" else "straight",
            )
        except UserError as e:
            if padding == 0.0 or not self.obstacles:
                raise
            raise UserError(
                f"{e} (with padded detours: obstacle radii + robot.footprint_radius "
                f"{self.footprint_radius:g} m + allocation.obstacle_margin "
                f"{c.obstacle_margin:g} m; allocation.detour: paper plans around the "
                "influence radii only)"
            ) from None

    def get_allocation(self, context: Context) -> Allocation:
        """The allocation stored in this system's `context` (after Initialize())."""
        return context.get_abstract_state(self._index).get_value()

    def _initialize(self, context: Context, state: State) -> None:
        allocation = self.compute(self._state_port.Eval(context))
        state.get_mutable_abstract_state(self._index).set_value(allocation)
