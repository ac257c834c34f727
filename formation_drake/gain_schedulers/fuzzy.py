"""fuzzy: the paper's fuzzy switching-gain scheduler q(t) from s, s s' (Eq. (16), Fig. 6)."""

from __future__ import annotations

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.systems.fuzzy_gain_scheduler import FuzzyGainScheduler


@block("gain_scheduler", description="fuzzy switching gains (the paper, Fig. 6)")
def fuzzy(ctx: BlockContext) -> Block:
    """The FuzzyGainScheduler of controller.fuzzy, at the control rate."""
    system = FuzzyGainScheduler(ctx.num_robots, ctx.period, ctx.scenario.controller.fuzzy)
    return Block(system={"fuzzy_gain_scheduler": system})
