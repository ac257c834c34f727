"""wheeled: the paper's differential-drive robots with wheel inertia (docs/extending.md).

Its physical parameters are the scenario's top-level ``robot`` section (`RobotParams`),
not ``plant.params``: the same values size the allocation's footprint, the model-based
speed loops' plant coefficients and the multibody plant, so they belong to the
scenario, not to one block.
"""

from __future__ import annotations

from formation_drake.blocks import Block, BlockContext, block
from formation_drake.systems.wheeled_robot_plant import FusedWheeledRobotPlant, WheeledRobotPlant

# The `simulation.integrator` that makes the plant a discrete system stepping itself.
FUSED_RK2 = "fused_rk2"


@block("plant", description="the paper's wheeled robots (parameters: the robot section)", rank=1)
def wheeled(ctx: BlockContext) -> Block:
    """WheeledRobotPlant(N, scenario.robot); its 5N continuous states are the start state.

    With ``simulation.integrator: fused_rk2`` the same robots as FusedWheeledRobotPlant,
    a discrete system sampled at the control period that takes the RK2 step itself.
    """
    if ctx.scenario.simulation.integrator == FUSED_RK2:
        fused = FusedWheeledRobotPlant(ctx.num_robots, ctx.period, ctx.scenario.robot)
        return Block(
            system={"wheeled_robot_plant": fused}, set_initial_state=fused.set_initial_state
        )
    plant = WheeledRobotPlant(ctx.num_robots, ctx.scenario.robot)
    return Block(system={"wheeled_robot_plant": plant})
