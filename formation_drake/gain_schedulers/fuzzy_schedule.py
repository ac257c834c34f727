"""fuzzy: the paper's fuzzy switching-gain scheduler q(t) from s, s s' (Eq. (16), Fig. 6)."""

from __future__ import annotations

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.laws.fuzzy_rules import FuzzyGainConfig
from formation_drake.systems.fuzzy_gain_scheduler import FuzzyGainScheduler


@block(
    "gain_scheduler",
    config=FuzzyGainConfig,
    description="fuzzy switching gains (the paper, Fig. 6)",
    rank=1,
)
def fuzzy(ctx: BlockContext) -> Block:
    """The FuzzyGainScheduler of its config, at the control rate.

    Offers q_min and q_max of both channels to live tuning; a q_max below its channel's
    q_min is raised to it.
    """
    config = ctx.config
    system = FuzzyGainScheduler(ctx.num_robots, ctx.period, config)
    bounds = {
        "q_min_v": config.linear.q_min,
        "q_max_v": config.linear.q_max,
        "q_min_w": config.angular.q_min,
        "q_max_w": config.angular.q_max,
    }

    def setter(key: str):
        def write(root, value: float) -> None:
            bounds[key] = float(value)
            lin = (bounds["q_min_v"], max(bounds["q_max_v"], bounds["q_min_v"]))
            ang = (bounds["q_min_w"], max(bounds["q_max_w"], bounds["q_min_w"]))
            system.set_gain_bounds(system.GetMyMutableContextFromRoot(root), lin, ang)

        return write

    return Block(
        system={"fuzzy_gain_scheduler": system},
        tunables={key: (float(value), setter(key)) for key, value in bounds.items()},
    )
