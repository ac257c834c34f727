"""PlanarRobotState: the multibody robots' state as the simple plant's [x, y, theta, v, w]."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from formation_drake.laws.planar_state import planar_state


class PlanarRobotState(LeafSystem):
    """Reads a MultibodyPlant's state and outputs each robot's planar pose and speeds.

    The numerics are `formation_drake.laws.planar_state.planar_state`. A discrete state
    holds the last heading, refreshed every `unwrap_period`, so that theta is unwrapped
    (continuous) as long as no robot turns by pi within one period.

    Ports:
        multibody_state (input): the plant's [q; v].
        state (output, 5N): robot-major [x, y, theta, v, w].

    Args:
        num_positions, num_velocities: sizes of the plant's q and v.
        position_starts: (N,) index in q of each chassis' quaternion.
        velocity_starts: (N,) index in v of each chassis' angular velocity.
        unwrap_period: period of the heading refresh [s].
        com_offset: d of Eq. (4) [m].
    """

    def __init__(
        self,
        num_positions: int,
        num_velocities: int,
        position_starts: np.ndarray,
        velocity_starts: np.ndarray,
        unwrap_period: float,
        com_offset: float = 0.0,
    ) -> None:
        super().__init__()
        self.num_robots = n = len(position_starts)
        self._nq = num_positions
        q0 = np.asarray(position_starts, dtype=int)[:, None]
        v0 = num_positions + np.asarray(velocity_starts, dtype=int)[:, None]
        self._quat = q0 + np.arange(4)
        self._pos = q0 + 4 + np.arange(3)
        self._omega = v0 + np.arange(3)
        self._vel = v0 + 3 + np.arange(3)
        self._com_offset = float(com_offset)
        self._input = self.DeclareVectorInputPort(
            "multibody_state", num_positions + num_velocities
        )
        self._theta = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(unwrap_period, 0.0, self._refresh_heading)
        self.DeclareVectorOutputPort(
            "state",
            5 * n,
            self._calc_state,
            prerequisites_of_calc={
                self.input_port_ticket(self._input.get_index()),
                self.discrete_state_ticket(self._theta),
            },
        )

    def _planar(self, context: Context) -> np.ndarray:
        x = self._input.Eval(context)
        previous = context.get_discrete_state(self._theta).value()
        return planar_state(
            x[self._quat], x[self._pos], x[self._omega], x[self._vel], previous, self._com_offset
        )

    def _calc_state(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._planar(context).reshape(-1))

    def _refresh_heading(self, context: Context, discrete_state: DiscreteValues) -> None:
        discrete_state.set_value(self._theta, self._planar(context)[:, 2])

    def set_heading(self, context: Context, theta: np.ndarray) -> None:
        """Set the unwrapping reference (the start headings) in this system's `context`."""
        context.SetDiscreteState(self._theta, np.asarray(theta, dtype=float))
