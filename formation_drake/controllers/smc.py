"""smc: the sliding-mode speed loops with a constant switching gain (Eq. (13)-(15)).

Also the config every sliding-mode built-in shares (`SlidingModeConfig`) and the
Drake wiring of the two loops that fsmc and smc_sat reuse.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from formation_drake.blocks import (
    Block,
    BlockContext,
    BlockSpec,
    SpeedLoopsConfig,
    block,
    searchable,
)
from formation_drake.errors import UserError
from formation_drake.gain_schedulers.constant import DEFAULT_GAINS
from formation_drake.laws.plant import plant_coefficients
from formation_drake.systems.speed_loops import AngularSpeedLoop, LinearSpeedLoop


@dataclass
class SlidingModeConfig(SpeedLoopsConfig):
    """What every built-in speed-loops block configures: C and the position loop ahead
    (`formation_drake.blocks.SpeedLoopsConfig`: loop_gains, position) and the command
    filter."""

    # Cut-off of the first-order filter on the backward-differenced command rate
    # v_c', w_c' [Hz]; 0 = plain backward difference.
    command_filter_hz: float = field(default=0.0, metadata=searchable(0.0, 50.0))

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        if len(self.loop_gains) != 3:
            raise UserError(f"{prefix}.loop_gains: expected 3 values, got {len(self.loop_gains)}")
        if min(self.loop_gains) <= 0:
            raise UserError(f"{prefix}.loop_gains: gains must be positive")
        if self.command_filter_hz < 0:
            raise UserError(f"{prefix}.command_filter_hz: must be >= 0")
        self.position.validate(f"{prefix}.position")


@dataclass
class SmcConfig(SlidingModeConfig):
    """smc: C, the position loop and the constant switching gains."""

    # Constant switching gains [q_v, q_w] [m/s^2, rad/s^2]; the defaults are the fuzzy
    # scheduler's q_max of each channel (the worst-case gain its rules may reach).
    constant_gain: list[float] = field(
        default_factory=lambda: list(DEFAULT_GAINS),
        metadata=searchable(0.1, 100.0, log=True, above="disturbance_bound"),
    )

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        super().validate(prefix)
        if len(self.constant_gain) != 2:
            raise UserError(
                f"{prefix}.constant_gain: expected 2 values, got {len(self.constant_gain)}"
            )
        if min(self.constant_gain) < 0:
            raise UserError(f"{prefix}.constant_gain: must be >= 0")


def sliding_mode_speed_loops(
    ctx: BlockContext,
    boundary_layer: tuple[float, float],
    gain_scheduler: str | BlockSpec,
) -> Block:
    """The middle (linear) and inner (angular) loops of Fig. 4 as one speed_loops block.

    u_S, u_D by Eq. (13)-(15) with sgn, or sat(s/phi) for a positive boundary layer;
    their switching gains q_v, q_w come from the block `gain_scheduler`. C2 and C3 are
    offered to live tuning (`Block.tunables`).

    Args:
        ctx: the block context; ``ctx.config`` is a `SlidingModeConfig`.
        boundary_layer: [phi_v, phi_w]; (0, 0) for sgn.
        gain_scheduler: the scheduler block ("fuzzy" for fsmc, "constant" for smc,
            smc_sat), with its parameters.
    """
    s, n, period, c = ctx.scenario, ctx.num_robots, ctx.period, ctx.config
    k = plant_coefficients(s.robot)
    phi_v, phi_w = boundary_layer
    lin = LinearSpeedLoop(n, period, k.a_v, k.f_v, c.loop_gains[1], phi_v, c.command_filter_hz)
    ang = AngularSpeedLoop(n, period, k.a_w, k.f_w, c.loop_gains[2], phi_w, c.command_filter_hz)

    def setter(loop):
        return lambda root, value: loop.set_gain(loop.GetMyMutableContextFromRoot(root), value)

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
        tunables={
            "C2": (float(c.loop_gains[1]), setter(lin)),
            "C3": (float(c.loop_gains[2]), setter(ang)),
        },
    )


def constant_scheduler(config: SmcConfig) -> BlockSpec:
    """The constant gain scheduler with the config's [q_v, q_w]."""
    return BlockSpec("constant", {"gains": [float(q) for q in config.constant_gain]})


@block(
    "speed_loops",
    config=SmcConfig,
    description="sliding-mode speed loops, constant switching gain",
    rank=2,
)
def smc(ctx: BlockContext) -> Block:
    """smc: sgn switching with the constant gains `SmcConfig.constant_gain`."""
    return sliding_mode_speed_loops(ctx, (0.0, 0.0), constant_scheduler(ctx.config))
