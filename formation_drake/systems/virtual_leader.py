"""VirtualLeader: per-robot reference pose and speeds from the virtual leader (Fig. 3)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from formation_drake.allocation import Allocation
from formation_drake.kernels.allocation import path_arrays, path_point_into
from formation_drake.kernels.virtual_leader import leader_pose, tracking_reference
from formation_drake.laws.formation import slot_reference
from formation_drake.systems.drake_views import KeptViews, numpy_view, releases_views

REFERENCE_SIZE = 5  # x_d, y_d, theta_d, v_d, w_d


class VirtualLeader(LeafSystem, KeptViews):
    """Reference (x_d, y_d, theta_d, v_d, w_d) of every robot at the current time.

    Implements Fig. 3 and Eq. (5)-(6), (10) of the paper (docs/equations.md, "Virtual leader
    and formation"): while
    t < init_time each robot's reference moves along its allocated initialization path
    (Sec. 3.1); afterwards the leader moves with constant v_L, w_L from `leader_start`
    and robot i tracks slot ``assignment[i]``. The output port runs the compiled
    `formation_drake.kernels` (`path_point_into`, `tracking_reference`) into a view of
    the port's vector.

    Ports:
        allocation (input, abstract `Allocation`): from the TargetAllocator.
        reference (output, 5N): robot-major [x_d, y_d, theta_d, v_d, w_d] per robot.
        leader_pose (output, 3): [x_L, y_L, th_L].

    Args:
        slots: (M, 2) slot offsets (p, q) in the leader frame, one per target point.
        leader_start: [x, y, theta] of the leader when tracking starts.
        linear_speed, angular_speed: v_L [m/s], w_L [rad/s].
        num_robots: N.
    """

    def __init__(
        self,
        slots: np.ndarray,
        leader_start: list[float],
        linear_speed: float,
        angular_speed: float,
        num_robots: int,
    ) -> None:
        super().__init__()
        self._slots = np.asarray(slots, dtype=float)
        self._start = tuple(float(v) for v in leader_start)
        self._v_L = float(linear_speed)
        self._w_L = float(angular_speed)
        self.num_robots = num_robots
        self._cache_key: int | None = None
        self._cache: tuple = ()
        self._alloc_port = self.DeclareAbstractInputPort(
            "allocation", AbstractValue.Make(Allocation.__new__(Allocation))
        )
        deps = {self.time_ticket(), self._alloc_port.ticket()}
        self.DeclareVectorOutputPort(
            "reference", REFERENCE_SIZE * num_robots, self._calc_reference, deps
        )
        self.DeclareVectorOutputPort("leader_pose", 3, self._calc_leader, deps)
        self._kernel_key: int | None = None
        # [x0, y0, th0, v_L, w_L, init_time] of the compiled tracking_reference.
        self._leader = np.array([*self._start, self._v_L, self._w_L, 0.0])
        self._kernel_args: tuple = ()
        self._out_vector = None
        self._out_view: np.ndarray | None = None
        self.DeclareInitializationPublishEvent(self._forget_views)

    def _forget_views(self, context: Context) -> None:
        self._out_vector = None
        self._out_view = None

    def _kernel_constants(self, allocation: Allocation) -> tuple:
        """(path arrays, p, q, heading offsets, [v_d; w_d]) of `allocation`, kept per object."""
        if self._kernel_key != id(allocation) or self._kernel_args[0] is not allocation:
            pq, dth, buf = self._tracking_constants(allocation)
            self._kernel_args = (
                allocation,
                path_arrays(allocation),
                np.ascontiguousarray(pq[:, 0]),
                np.ascontiguousarray(pq[:, 1]),
                np.ascontiguousarray(dth, dtype=float),
                np.concatenate([buf[:, 3], buf[:, 4]]),
            )
            self._kernel_key = id(allocation)
        return self._kernel_args

    def leader_pose_at(self, t: float, init_time: float) -> tuple[float, float, float]:
        """The leader pose at time t, standing at its start until init_time."""
        leader = np.array([*self._start, self._v_L, self._w_L, init_time], dtype=float)
        return leader_pose(t, leader)

    def _tracking_constants(self, allocation: Allocation) -> tuple[np.ndarray, np.ndarray]:
        """Per-robot slot offsets (N, 2) and a reference buffer (N, 5) whose speed
        columns and heading offsets are constant while the leader moves at v_L, w_L."""
        key = id(allocation)
        if self._cache_key != key:
            pq = self._slots[allocation.assignment]
            _, _, dth, v_d, w_d = slot_reference(
                0.0, 0.0, 0.0, self._v_L, self._w_L, pq[:, 0], pq[:, 1]
            )
            buf = np.empty((self.num_robots, REFERENCE_SIZE))
            buf[:, 3], buf[:, 4] = v_d, w_d
            self._cache = (pq, dth, buf)
            self._cache_key = key
        return self._cache

    @releases_views
    def _calc_reference(self, context: Context, output: BasicVector) -> None:
        if not self._views_trusted or output is not self._out_vector:
            self._out_vector = output
            self._out_view = numpy_view(output.get_mutable_value())
        allocation = self._alloc_port.Eval(context)
        _, paths, p, q, dth, speed = self._kernel_constants(allocation)
        t = context.get_time()
        if t < allocation.init_time:
            path_point_into(paths, t, self._out_view)
            return
        self._leader[5] = allocation.init_time
        tracking_reference(t, self._leader, p, q, dth, speed, self._out_view)

    def _calc_leader(self, context: Context, output: BasicVector) -> None:
        allocation = self._alloc_port.Eval(context)
        output.SetFromVector(self.leader_pose_at(context.get_time(), allocation.init_time))
