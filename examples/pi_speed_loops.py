"""PI speed loops behind the paper's position loop: a `speed_loops` block.

    python -m formation_drake.run triangle_curve --controller examples/pi_speed_loops.py

u_S = kp_v e_v + ki_v int(e_v), u_D = kp_w e_w + ki_w int(e_w), with e_v = v_c - v and
e_w = w_c - w, sampled at the controller rate (forward-Euler integral). The four gains
are numeric parameters of the context, so `run --interactive` offers them as sliders.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from formation_drake.blocks import Block, BlockContext, block

GAINS = ("kp_v", "kp_w", "ki_v", "ki_w")


class PiSpeedLoops(LeafSystem):
    """v_c, w_c, robot state (5N) -> torque sum u_S (N), torque difference u_D (N)."""

    def __init__(self, n: int, period: float, gains: dict) -> None:
        super().__init__()
        self._n, self._period = n, period
        self._gains = self.DeclareNumericParameter(BasicVector([gains[k] for k in GAINS]))
        self._v_c = self.DeclareVectorInputPort("linear_velocity_command", n)
        self._w_c = self.DeclareVectorInputPort("angular_velocity_command", n)
        self._state = self.DeclareVectorInputPort("robot_state", 5 * n)
        self._integral = self.DeclareDiscreteState(2 * n)  # [int e_v (N), int e_w (N)]
        self._u_s = self.DeclareDiscreteState(n)
        self._u_d = self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("torque_sum", self._u_s)
        self.DeclareStateOutputPort("torque_difference", self._u_d)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def set_gain(self, context, name: str, value: float) -> None:
        """Write one of GAINS into `context` (this system's context)."""
        context.get_mutable_numeric_parameter(self._gains).SetAtIndex(GAINS.index(name), value)

    def _update(self, context, discrete_state) -> None:
        kp_v, kp_w, ki_v, ki_w = context.get_numeric_parameter(self._gains).get_value()
        x = self._state.Eval(context).reshape(self._n, 5)
        e = np.concatenate([self._v_c.Eval(context) - x[:, 3], self._w_c.Eval(context) - x[:, 4]])
        integral = context.get_discrete_state(self._integral).get_value() + self._period * e
        kp, ki = np.repeat([kp_v, kp_w], self._n), np.repeat([ki_v, ki_w], self._n)
        u = kp * e + ki * integral
        discrete_state.set_value(self._integral, integral)
        discrete_state.set_value(self._u_s, u[: self._n])
        discrete_state.set_value(self._u_d, u[self._n :])


@block("speed_loops", name="pi", params={"kp_v": 40.0, "ki_v": 200.0, "kp_w": 4.0, "ki_w": 20.0})
def pi_speed_loops(ctx: BlockContext) -> Block:
    """The PI loops with the scenario's controller.params over the defaults above."""
    for key, value in ctx.params.items():
        if value < 0:
            raise ctx.error(f"must be >= 0, got {value}", param=key)
    loops = PiSpeedLoops(ctx.num_robots, ctx.period, ctx.params)

    def setter(name):
        return lambda root, value: loops.set_gain(
            loops.GetMyMutableContextFromRoot(root), name, value
        )

    tunables = {name: (ctx.params[name], setter(name)) for name in GAINS}
    return Block(system=loops, tunables=tunables)
