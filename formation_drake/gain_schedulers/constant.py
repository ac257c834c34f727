"""constant: fixed switching gains q_v, q_w (smc, smc_sat)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.primitives import ConstantVectorSource

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.errors import UserError
from formation_drake.laws.fuzzy_rules import FuzzyGainConfig

# The fuzzy scheduler's default q_max of each channel [m/s^2, rad/s^2].
DEFAULT_GAINS = (FuzzyGainConfig().linear.q_max, FuzzyGainConfig().angular.q_max)


@dataclass
class ConstantGainConfig:
    """The two constant switching gains."""

    # [q_v, q_w] [m/s^2, rad/s^2].
    gains: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS))

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.gains`` unless two gains >= 0."""
        if len(self.gains) != 2 or min(self.gains) < 0:
            raise UserError(f"{prefix}.gains: expected [q_v, q_w] >= 0, got {self.gains}")


@block("gain_scheduler", config=ConstantGainConfig, description="constant switching gains", rank=2)
def constant(ctx: BlockContext) -> Block:
    """Two ConstantVectorSources; live tuning writes their values (q_v, q_w)."""
    q_v, q_w = (float(q) for q in ctx.config.gains)
    n = ctx.num_robots
    lname, aname = "constant_linear_switching_gain", "constant_angular_switching_gain"
    sources = {
        lname: ConstantVectorSource(np.full(n, q_v)),
        aname: ConstantVectorSource(np.full(n, q_w)),
    }

    def setter(source):
        def write(root, value: float) -> None:
            ctx_ = source.GetMyMutableContextFromRoot(root)
            source.get_mutable_source_value(ctx_).SetFromVector(np.full(n, float(value)))

        return write

    return Block(
        system=sources,
        ports={"linear_switching_gain": f"{lname}.y0", "angular_switching_gain": f"{aname}.y0"},
        tunables={"q_v": (q_v, setter(sources[lname])), "q_w": (q_w, setter(sources[aname]))},
    )
