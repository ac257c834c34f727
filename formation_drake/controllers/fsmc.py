"""fsmc: the paper's fuzzy sliding-mode speed loops (Eq. (13)-(16), Fig. 4 and 6)."""

from __future__ import annotations

from dataclasses import dataclass, field

from formation_drake.blocks import Block, BlockContext, BlockSpec, block
from formation_drake.controllers.smc import SlidingModeConfig, sliding_mode_speed_loops
from formation_drake.laws.fuzzy_rules import FuzzyGainConfig


@dataclass
class FsmcConfig(SlidingModeConfig):
    """fsmc: C, the position loop and the fuzzy switching gain (docs/fuzzy_gain.md)."""

    # The fuzzy scheduler of q_v(t), q_w(t): rule base and the two channels' scales and
    # gain bounds [q_min, q_max].
    fuzzy: FuzzyGainConfig = field(default_factory=FuzzyGainConfig)

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        super().validate(prefix)
        self.fuzzy.validate(f"{prefix}.fuzzy")


@block(
    "speed_loops",
    config=FsmcConfig,
    description="fuzzy sliding-mode speed loops (the paper)",
    rank=1,
)
def fsmc(ctx: BlockContext) -> Block:
    """fsmc: sgn switching with q_v(t), q_w(t) from the fuzzy gain scheduler (Eq. (16))."""
    scheduler = BlockSpec("fuzzy", config=ctx.config.fuzzy)
    return sliding_mode_speed_loops(ctx, (0.0, 0.0), scheduler)
