"""fagntsmc: the paper's comparison "F algorithm", adaptive fast nonsingular terminal SMC."""

from __future__ import annotations

from dataclasses import dataclass, field

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.controllers.smc import SlidingModeConfig
from formation_drake.laws.fagntsmc import FagntsmcConfig
from formation_drake.laws.plant import plant_coefficients
from formation_drake.systems.fagntsmc_speed_loops import (
    FagntsmcAngularSpeedLoop,
    FagntsmcLinearSpeedLoop,
)


@dataclass
class FagntsmcBlockConfig(SlidingModeConfig):
    """fagntsmc: the position loop (C1 = loop_gains[0]; C2, C3 unused) and its gains."""

    # FAGNTSMC gains of both speed channels (docs/controllers.md).
    fagntsmc: FagntsmcConfig = field(default_factory=FagntsmcConfig)

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        super().validate(prefix)
        self.fagntsmc.validate(f"{prefix}.fagntsmc")


@block(
    "speed_loops",
    config=FagntsmcBlockConfig,
    description="adaptive fast nonsingular terminal SMC speed loops",
    rank=4,
)
def fagntsmc(ctx: BlockContext) -> Block:
    """Both speed loops of FAGNTSMC; each adapts its own switching gain (logged as q)."""
    s, n, period, c = ctx.scenario, ctx.num_robots, ctx.period, ctx.config
    k = plant_coefficients(s.robot)
    lim = s.environment.torque_limit
    lin = FagntsmcLinearSpeedLoop(
        n, period, k.a_v, k.f_v, c.fagntsmc.linear, c.command_filter_hz, lim
    )
    ang = FagntsmcAngularSpeedLoop(
        n, period, k.a_w, k.f_w, c.fagntsmc.angular, c.command_filter_hz, lim
    )
    lname, aname = "fagntsmc_linear_speed_loop", "fagntsmc_angular_speed_loop"
    return Block(
        system={lname: lin, aname: ang},
        ports={
            "linear_velocity_command": f"{lname}.linear_velocity_command",
            "angular_velocity_command": f"{aname}.angular_velocity_command",
            "robot_state": (f"{lname}.robot_state", f"{aname}.robot_state"),
            "torque_sum": f"{lname}.torque_sum",
            "torque_difference": f"{aname}.torque_difference",
            "linear_switching_gain": f"{lname}.switching_gain",
            "angular_switching_gain": f"{aname}.switching_gain",
            "linear_sliding_variable": f"{lname}.sliding_variable",
            "angular_sliding_variable": f"{aname}.sliding_variable",
        },
    )
