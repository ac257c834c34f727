"""smc: the sliding-mode speed loops with a constant switching gain (Eq. (13)-(15))."""

from __future__ import annotations

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.laws.plant import plant_coefficients
from formation_drake.systems.speed_loops import AngularSpeedLoop, LinearSpeedLoop


def sliding_mode_speed_loops(
    ctx: BlockContext, boundary_layer: tuple[float, float], gain_scheduler: str
) -> Block:
    """The middle (linear) and inner (angular) loops of Fig. 4 as one speed_loops block.

    u_S, u_D by Eq. (13)-(15) with sgn, or sat(s/phi) for a positive boundary layer;
    their switching gains q_v, q_w come from the block `gain_scheduler`.

    Args:
        ctx: the block context (gains from the scenario's controller section).
        boundary_layer: [phi_v, phi_w]; (0, 0) for sgn.
        gain_scheduler: "fuzzy" (fsmc, Fig. 6) or "constant" (smc, smc_sat).
    """
    s, n, period = ctx.scenario, ctx.num_robots, ctx.period
    c = s.controller
    k = plant_coefficients(s.robot)
    phi_v, phi_w = boundary_layer
    lin = LinearSpeedLoop(n, period, k.a_v, k.f_v, c.loop_gains[1], phi_v, c.command_filter_hz)
    ang = AngularSpeedLoop(n, period, k.a_w, k.f_w, c.loop_gains[2], phi_w, c.command_filter_hz)
    return Block(
        system={"linear_speed_loop": lin, "angular_speed_loop": ang},
        ports={
            "linear_velocity_command": "linear_speed_loop.linear_velocity_command",
            "angular_velocity_command": "angular_speed_loop.angular_velocity_command",
            "robot_state": ("linear_speed_loop.robot_state", "angular_speed_loop.robot_state"),
            "linear_switching_gain": "linear_speed_loop.switching_gain",
            "angular_switching_gain": "angular_speed_loop.switching_gain",
            "torque_sum": "linear_speed_loop.torque_sum",
            "torque_difference": "angular_speed_loop.torque_difference",
            "linear_sliding_variable": "linear_speed_loop.sliding_variable",
            "angular_sliding_variable": "angular_speed_loop.sliding_variable",
        },
        gain_scheduler=gain_scheduler,
    )


@block("speed_loops", description="sliding-mode speed loops, constant switching gain")
def smc(ctx: BlockContext) -> Block:
    """smc: sgn switching with the constant gains of `gain_schedulers.constant`."""
    return sliding_mode_speed_loops(ctx, (0.0, 0.0), "constant")
