"""smc_sat: constant-gain sliding-mode speed loops with a boundary layer sat(s/phi)."""

from __future__ import annotations

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.controllers.smc import sliding_mode_speed_loops


@block("speed_loops", description="sliding-mode speed loops, constant gain, boundary layer")
def smc_sat(ctx: BlockContext) -> Block:
    """smc_sat: Eq. (13)-(15) with sat(s/phi), phi = controller.boundary_layer."""
    phi_v, phi_w = ctx.scenario.controller.boundary_layer
    return sliding_mode_speed_loops(ctx, (phi_v, phi_w), "constant")
