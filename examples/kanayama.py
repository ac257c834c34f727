"""Kanayama et al. (1990) kinematic tracking law with PI speed loops: a `controller` block.

    python -m formation_drake.run triangle_curve --controller examples/kanayama.py

Kinematic law (errors in the robot frame, e_x ahead, e_y to the left):
    v_c = v_r cos(e_theta) + K_x e_x,  w_c = w_r + v_r (K_y e_y + K_theta sin(e_theta));
then u_S, u_D from PI loops on v_c - v and w_c - w, and u_R, u_L = (u_S +- u_D) / 2.
v_c and w_c are outputs too, so they are logged (and Ave |v_c - v| is computed).
"""

from dataclasses import asdict, dataclass, field

import numpy as np
from pydrake.systems.framework import LeafSystem

from formation_drake.blocks import Block, BlockContext, block, searchable


@dataclass
class KanayamaConfig:
    """The block's parameters: its config type, with the ranges a tuner may search."""

    # Longitudinal gain K_x of v_c = v_r cos(e_theta) + K_x e_x [1/s].
    k_x: float = field(default=3.0, metadata=searchable(0.3, 30.0, log=True))
    # Lateral gain K_y of w_c [1/m^2].
    k_y: float = field(default=25.0, metadata=searchable(1.0, 200.0, log=True))
    # Heading gain K_theta of w_c [1/m].
    k_theta: float = field(default=10.0, metadata=searchable(0.5, 50.0, log=True))
    # PI gains of the linear speed loop on v_c - v [N m s/m, N m/m].
    kp_v: float = field(default=40.0, metadata=searchable(1.0, 400.0, log=True))
    ki_v: float = field(default=200.0, metadata=searchable(1.0, 2000.0, log=True))
    # PI gains of the angular speed loop on w_c - w [N m s/rad, N m/rad].
    kp_w: float = field(default=4.0, metadata=searchable(0.1, 40.0, log=True))
    ki_w: float = field(default=20.0, metadata=searchable(0.1, 200.0, log=True))


DEFAULTS = asdict(KanayamaConfig())


class KanayamaController(LeafSystem):
    """reference (5N), robot_state (5N) -> wheel_torque (2N) and v_c, w_c (N each)."""

    def __init__(self, n: int, period: float, p: dict) -> None:
        super().__init__()
        self._n, self._dt, self._p = n, period, p
        self._ref = self.DeclareVectorInputPort("reference", 5 * n)
        self._state = self.DeclareVectorInputPort("robot_state", 5 * n)
        self._integral = self.DeclareDiscreteState(2 * n)
        self._torque = self.DeclareDiscreteState(2 * n)
        self._v_c, self._w_c = self.DeclareDiscreteState(n), self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("wheel_torque", self._torque)
        self.DeclareStateOutputPort("linear_velocity_command", self._v_c)
        self.DeclareStateOutputPort("angular_velocity_command", self._w_c)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, out) -> None:
        p, n = self._p, self._n
        r = self._ref.Eval(context).reshape(n, 5)
        x = self._state.Eval(context).reshape(n, 5)
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        dx, dy = r[:, 0] - x[:, 0], r[:, 1] - x[:, 1]
        e_x, e_y = c * dx + s * dy, -s * dx + c * dy
        e_th = np.arctan2(np.sin(r[:, 2] - x[:, 2]), np.cos(r[:, 2] - x[:, 2]))
        v_c = r[:, 3] * np.cos(e_th) + p["k_x"] * e_x
        w_c = r[:, 4] + r[:, 3] * (p["k_y"] * e_y + p["k_theta"] * np.sin(e_th))
        e = np.concatenate([v_c - x[:, 3], w_c - x[:, 4]])
        integral = context.get_discrete_state(self._integral).get_value() + self._dt * e
        kp = np.repeat([p["kp_v"], p["kp_w"]], n)
        ki = np.repeat([p["ki_v"], p["ki_w"]], n)
        u = kp * e + ki * integral
        u_s, u_d = u[:n], u[n:]
        torque = np.stack([(u_s + u_d) / 2, (u_s - u_d) / 2], axis=1).reshape(-1)
        out.set_value(self._integral, integral)
        out.set_value(self._torque, torque)
        out.set_value(self._v_c, v_c)
        out.set_value(self._w_c, w_c)


@block("controller", name="kanayama", config=KanayamaConfig)
def kanayama(ctx: BlockContext) -> Block:
    """The whole controller; controller.params update KanayamaConfig (all must be >= 0)."""
    for key, value in ctx.params.items():
        if value < 0:
            raise ctx.error(f"must be >= 0, got {value}", param=key)
    return Block(system=KanayamaController(ctx.num_robots, ctx.period, dict(ctx.params)))
