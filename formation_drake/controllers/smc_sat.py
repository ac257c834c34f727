"""smc_sat: constant-gain sliding-mode speed loops with a boundary layer sat(s/phi)."""

from __future__ import annotations

from dataclasses import dataclass, field

from formation_drake.blocks import Block, BlockContext, block, searchable
from formation_drake.controllers.smc import SmcConfig, constant_scheduler, sliding_mode_speed_loops
from formation_drake.errors import UserError


@dataclass
class SmcSatConfig(SmcConfig):
    """smc_sat: smc's settings and the boundary layers."""

    # Boundary layers [phi_v, phi_w] of sat(s/phi) [m/s, rad/s].
    boundary_layer: list[float] = field(
        default_factory=lambda: [0.02, 0.05], metadata=searchable(0.001, 1.0, log=True)
    )

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        super().validate(prefix)
        if len(self.boundary_layer) != 2:
            raise UserError(
                f"{prefix}.boundary_layer: expected 2 values, got {len(self.boundary_layer)}"
            )
        if min(self.boundary_layer) <= 0:
            raise UserError(f"{prefix}.boundary_layer: must be positive")


@block(
    "speed_loops",
    config=SmcSatConfig,
    description="sliding-mode speed loops, constant gain, boundary layer",
    rank=3,
)
def smc_sat(ctx: BlockContext) -> Block:
    """smc_sat: Eq. (13)-(15) with sat(s/phi), phi = boundary_layer."""
    phi_v, phi_w = ctx.config.boundary_layer
    return sliding_mode_speed_loops(ctx, (phi_v, phi_w), constant_scheduler(ctx.config))
