"""wheeled: the paper's differential-drive robots with wheel inertia (docs/extending.md).

Its physical parameters are the scenario's top-level ``robot`` section (`RobotParams`),
not ``plant.params``: the same values size the allocation's footprint, the model-based
speed loops' plant coefficients and the multibody plant, so they belong to the
scenario, not to one block.
"""

from __future__ import annotations

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.systems.wheeled_robot_plant import WheeledRobotPlant


@block("plant", description="the paper's wheeled robots (parameters: the robot section)")
def wheeled(ctx: BlockContext) -> Block:
    """WheeledRobotPlant(N, scenario.robot); its 5N continuous states are the start state."""
    plant = WheeledRobotPlant(ctx.num_robots, ctx.scenario.robot)
    return Block(system={"wheeled_robot_plant": plant})
