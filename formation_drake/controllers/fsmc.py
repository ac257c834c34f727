"""fsmc: the paper's fuzzy sliding-mode speed loops (Eq. (13)-(16), Fig. 4 and 6)."""

from __future__ import annotations

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.controllers.smc import sliding_mode_speed_loops


@block("speed_loops", description="fuzzy sliding-mode speed loops (the paper)")
def fsmc(ctx: BlockContext) -> Block:
    """fsmc: sgn switching with q_v(t), q_w(t) from the fuzzy gain scheduler (Eq. (16))."""
    return sliding_mode_speed_loops(ctx, (0.0, 0.0), "fuzzy")
