"""The paper's robots behind a first-order actuator lag: a `plant` block (nested Diagram).

    python -m formation_drake.run triangle_curve --plant examples/lagged_plant.py

Each wheel's applied torque follows the command with time constant tau:
tau u_applied' = u_command - u_applied. The applied torque is logged as a signal.
"""

from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import FirstOrderLowPassFilter

from formation_drake import WheeledRobotPlant
from formation_drake.blocks import Block, BlockContext, block


@block("plant", name="lagged_wheeled", params={"tau": 0.02})
def lagged_plant(ctx: BlockContext) -> Block:
    """FirstOrderLowPassFilter(tau) -> WheeledRobotPlant, with the scenario's robot."""
    tau = ctx.params["tau"]
    if not tau > 0:
        raise ctx.error(f"must be positive, got {tau}", param="tau")
    n = ctx.num_robots
    builder = DiagramBuilder()
    lag = builder.AddNamedSystem("actuator_lag", FirstOrderLowPassFilter(tau, 2 * n))
    robots = builder.AddNamedSystem("robots", WheeledRobotPlant(n, ctx.scenario.robot))
    builder.Connect(lag.get_output_port(), robots.GetInputPort("wheel_torque"))
    builder.ExportInput(lag.get_input_port(), "wheel_torque")
    builder.ExportInput(robots.GetInputPort("disturbance"), "disturbance")
    builder.ExportOutput(robots.GetOutputPort("state"), "state")
    builder.ExportOutput(lag.get_output_port(), "applied_torque")
    diagram = builder.Build()
    diagram.set_name("lagged_wheeled_robot_plant")

    def set_initial_state(context, x0) -> None:
        # The diagram has 7N states (robots and filter): start the robots at x0, the
        # filter at zero torque.
        diagram.GetMutableSubsystemContext(robots, context).SetContinuousState(x0)

    return Block(system=diagram, signals=("applied_torque",), set_initial_state=set_initial_state)
