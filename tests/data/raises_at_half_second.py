"""A speed_loops block that raises at t = 0.5 s: a run that fails in the middle.

Zero torques until then. tests/test_faults.py gives it to compare and sweep to check
that a failed run makes their exit status 3.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from formation_drake.blocks import Block, BlockContext, block

FAIL_AT = 0.5  # [s]


class RaisesAtHalfSecond(LeafSystem):
    """v_c, w_c, robot state (5N) -> u_S = u_D = 0 (N each), until FAIL_AT."""

    def __init__(self, n: int, period: float) -> None:
        super().__init__()
        self.DeclareVectorInputPort("linear_velocity_command", n)
        self.DeclareVectorInputPort("angular_velocity_command", n)
        self.DeclareVectorInputPort("robot_state", 5 * n)
        self._u_s = self.DeclareDiscreteState(n)
        self._u_d = self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("torque_sum", self._u_s)
        self.DeclareStateOutputPort("torque_difference", self._u_d)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, discrete_state) -> None:
        if context.get_time() >= FAIL_AT:
            raise RuntimeError(f"this block fails at t = {FAIL_AT} s on purpose")
        discrete_state.set_value(self._u_s, np.zeros(discrete_state.get_vector(0).size()))


@block("speed_loops", name="raises_at_half_second")
def raises_at_half_second(ctx: BlockContext) -> Block:
    """The failing block."""
    return Block(system=RaisesAtHalfSecond(ctx.num_robots, ctx.period))
