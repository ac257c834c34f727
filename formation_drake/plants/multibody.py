"""multibody: the paper's robots on Drake physics, with wheel contact (docs/multibody.md).

A plant block over `MultibodyWheeledPlant` (docs/multibody.md): the scenario's robot
section gives the physical parameters, `plant.params` the multibody ones (friction,
time step, motor limit, the robot's shape), e.g.

    python -m formation_drake.run triangle_curve --plant multibody \\
        --set plant.params.mu_static=0.1 --set plant.params.mu_dynamic=0.08
"""

from __future__ import annotations

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.errors import UserError
from formation_drake.systems.multibody_wheeled_plant import (
    MultibodyWheeledPlant,
    multibody_params,
    numeric_defaults,
)


@block(
    "plant",
    params=numeric_defaults(),
    description="the paper's robots as rigid bodies with wheel-floor contact (Drake physics)",
    rank=2,
)
def multibody(ctx: BlockContext) -> Block:
    """MultibodyWheeledPlant(N, scenario.robot, plant.params); 3-D robots in Meshcat."""
    try:
        plant = MultibodyWheeledPlant(
            ctx.num_robots, ctx.scenario.robot, multibody_params(ctx.params)
        )
    except UserError as e:
        raise UserError(f"{e} (block {ctx.name!r})") from None
    return Block(system=plant, set_initial_state=plant.set_initial_state)
