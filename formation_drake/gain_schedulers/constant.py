"""constant: fixed switching gains q_v, q_w (smc, smc_sat)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.primitives import ConstantVectorSource

from formation_drake.blocks import Block, BlockContext, block


def constant_gains(s: object) -> tuple[float, float]:
    """[q_v, q_w] of smc/smc_sat: controller.constant_gain, or the fuzzy q_max of each channel."""
    c = s.controller
    if c.constant_gain:
        return float(c.constant_gain[0]), float(c.constant_gain[1])
    return c.fuzzy.linear.q_max, c.fuzzy.angular.q_max


@block("gain_scheduler", description="constant switching gains")
def constant(ctx: BlockContext) -> Block:
    """Two ConstantVectorSources; live tuning writes their values."""
    q_v, q_w = constant_gains(ctx.scenario)
    n = ctx.num_robots
    lname, aname = "constant_linear_switching_gain", "constant_angular_switching_gain"
    return Block(
        system={
            lname: ConstantVectorSource(np.full(n, q_v)),
            aname: ConstantVectorSource(np.full(n, q_w)),
        },
        ports={"linear_switching_gain": f"{lname}.y0", "angular_switching_gain": f"{aname}.y0"},
    )
