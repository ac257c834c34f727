"""Scenario + block names -> Drake Diagram: composes blocks by their contract (SPEC 2).

The diagram reads like the paper's Fig. 4 (three closed loops) and Fig. 6 (fuzzy
sliding-mode structure):

    target_allocator -> virtual_leader -> position_loop -> speed loops (u_S, u_D)
    gain scheduler <-> speed loops (s -> q(t))
    u_S, u_D -> wheel_torque_mix -> plant <- disturbance_source

The controller, the gain scheduler and the plant are blocks (`formation_drake.blocks`)
found by name in `formation_drake.registry`; this module wires them by their contract
ports and knows no block by name. A ``controller`` block replaces the position loop and
the speed loops; a ``speed_loops`` block sits behind the paper's position loop.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.geometry import Meshcat
from pydrake.systems.framework import (
    Context,
    Diagram,
    DiagramBuilder,
    InputPort,
    OutputPort,
    System,
)
from pydrake.systems.primitives import (
    Adder,
    DiscreteTimeDelay,
    Gain,
    Multiplexer,
    RandomSource,
    Saturation,
    VectorLogSink,
)

from formation_drake import randomization
from formation_drake.blocks import LOG_KEYS, Block, BlockSpec, check_ports
from formation_drake.errors import UserError
from formation_drake.formations import formation_slots
from formation_drake.laws.position_loop import PositionLoopConfig
from formation_drake.registry import Entry, block_config, make_block, resolve, resolve_option
from formation_drake.scenario import Scenario, same_block
from formation_drake.systems.disturbance_source import (
    disturbance_phases,
    make_disturbance_source,
)
from formation_drake.systems.formation_visualizer import FormationVisualizer
from formation_drake.systems.position_loop import PositionLoop
from formation_drake.systems.target_allocator import TargetAllocator
from formation_drake.systems.virtual_leader import VirtualLeader
from formation_drake.systems.wheel_torque_mix import (
    DENSE_MIX_MAX_ROBOTS,
    WheelTorqueMix,
    make_dense_mix,
)

SWITCHING_GAINS = ("linear_switching_gain", "angular_switching_gain")
SLIDING_VARIABLES = ("linear_sliding_variable", "angular_sliding_variable")


@dataclass
class BuiltDiagram:
    """The diagram and the handles a simulation and its report need."""

    diagram: Diagram
    scenario: Scenario
    num_robots: int
    slots: np.ndarray  # (M, 2) slot offsets (p, q), formation slots then extra targets
    targets: np.ndarray  # (M, 2) target points at the leader's start pose
    initial_state: np.ndarray  # (5N,)
    disturbance_phases: np.ndarray  # (2N,)
    plant: object  # the plant block's System (None for a block of several systems)
    allocator: TargetAllocator
    leader: VirtualLeader
    loggers: dict[str, VectorLogSink] = field(default_factory=dict)
    systems: dict[str, object] = field(default_factory=dict)
    controller_name: str = ""  # the controller block's name (tables, folders)
    plant_name: str = ""
    gain_scheduler: str | None = None  # the speed loops' gain scheduler block, if any
    gain_scheduler_config: object = None  # its config (its params over its defaults)
    # (log key, width) of the control-rate log's columns, in order.
    control_layout: tuple[tuple[str, int], ...] = ()
    plant_block: object = None  # the placed plant block (`set_initial_state`)
    # Live-tuning sliders the blocks declare: name -> (value, setter(root_context, value)).
    tunables: dict[str, tuple] = field(default_factory=dict)
    # Names of the blocks that are not built-ins (an exception they raise while the
    # simulation runs is reported as one line naming them).
    user_blocks: tuple[str, ...] = ()
    # The controller and plant blocks' configs (their params over their defaults).
    controller_config: object = None
    plant_config: object = None
    # The placed controller block (its kind, systems and contract outputs).
    controller_block: object = None


def scenario_slots(s: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Slots (p, q) and target points (x, y) of all M targets at the leader's start pose.

    The formation's own slots come first; each extra target point of the scenario becomes
    a slot at its offset from the leader's start pose.
    """
    f = s.formation
    slots = formation_slots(f.shape, f.num_robots, f.spacing, f.slots)
    x0, y0, th0 = s.leader.start
    c, sn = np.cos(th0), np.sin(th0)
    targets = np.stack(
        [x0 + slots[:, 0] * c - slots[:, 1] * sn, y0 + slots[:, 0] * sn + slots[:, 1] * c], axis=1
    )
    if s.allocation.extra_targets:
        extra = np.asarray(s.allocation.extra_targets, dtype=float)
        dx, dy = extra[:, 0] - x0, extra[:, 1] - y0
        extra_slots = np.stack([c * dx + sn * dy, -sn * dx + c * dy], axis=1)
        slots = np.vstack([slots, extra_slots])
        targets = np.vstack([targets, extra])
    return slots, targets


def initial_state(
    s: Scenario, targets: np.ndarray, num_robots: int, rng: np.random.Generator
) -> np.ndarray:
    """(5N,) start state: the scenario's poses, or slot i shifted by `initial.offset`.

    Robots start at rest. Without allocation robot i takes slot i (the assignment is the
    identity); the seeded jitter (`randomization.start_jitter`, zero in a nominal run) is
    drawn first from `rng`, so every controller of a paired study gets the same start.
    """
    n = num_robots
    poses = np.zeros((n, 3))
    if s.initial.poses:
        if len(s.initial.poses) != n:
            raise UserError(
                f"initial.poses: {len(s.initial.poses)} poses for {n} robots (need one each)"
            )
        poses[:] = np.asarray(s.initial.poses, dtype=float)
    else:
        poses[:, :2] = targets[:n] + np.asarray(s.initial.offset[:2])
        poses[:, 2] = s.leader.start[2] + s.initial.offset[2]
    noise = rng.standard_normal((n, 3)) * randomization.start_jitter(s)
    poses += noise
    state = np.zeros((n, 5))
    state[:, :3] = poses
    return state.reshape(-1)


# Log keys that are not a block's own signals (a signal may not take one of these names).
RESERVED_LOG_KEYS = frozenset(
    {"t", "state", "reference", "leader", "v_c", "w_c", "t_control", "torque", "errors"}
    | {"q_v", "q_w", "s_v", "s_w", "s_v_dot", "s_w_dot"}
)


@dataclass
class PlacedBlock:
    """A block added to the top-level builder: its contract ports, by name."""

    name: str
    kind: str
    block: Block
    inputs: dict[str, tuple[InputPort, ...]]
    outputs: dict[str, OutputPort]
    systems: dict[str, System]


def _port(system: System, port_name: str, direction: str, block_name: str, where: str):
    has = system.HasInputPort if direction == "input" else system.HasOutputPort
    get = system.GetInputPort if direction == "input" else system.GetOutputPort
    if not has(port_name):
        raise UserError(
            f"block {block_name!r}: {where} names {direction} port {port_name!r}, which "
            f"{system.get_name()!r} does not have"
        )
    return get(port_name)


def place_block(
    builder: DiagramBuilder, entry: Entry, block: Block, kind: str, num_robots: int
) -> PlacedBlock:
    """Add the block's systems to `builder`, wire its internal wires, check its ports.

    A single System is added under its own name (or the block's name); a dict of systems
    is added under the dict's names, so that the built-ins keep the paper's system names.
    """
    name = entry.name
    if isinstance(block.system, dict):
        parts = dict(block.system)
    elif isinstance(block.system, System):
        parts = {block.system.get_name() or name: block.system}
    else:
        raise UserError(
            f"block {name!r}: Block.system must be a Drake System or a dict of them, got "
            f"{type(block.system).__name__}"
        )
    for part_name, system in parts.items():
        if not isinstance(system, System):
            raise UserError(f"block {name!r}: system {part_name!r} is not a Drake System")
        if builder.HasSubsystemNamed(part_name):
            raise UserError(
                f"block {name!r}: system name {part_name!r} is already used in the diagram"
            )
        builder.AddNamedSystem(part_name, system)

    def lookup(ref: str, direction: str, where: str):
        part_name, dot, port_name = ref.rpartition(".")
        if not dot:
            if len(parts) != 1:
                raise UserError(f"block {name!r}: {where}: write SYSTEM.PORT, got {ref!r}")
            part_name = next(iter(parts))
        if part_name not in parts:
            raise UserError(f"block {name!r}: {where}: no system {part_name!r} in the block")
        return _port(parts[part_name], port_name, direction, name, where)

    internal: set[tuple[int, int]] = set()  # inputs fed by the block's own wires
    for src, dst in block.wires:
        dst_port = lookup(dst, "input", f"wire {dst!r}")
        builder.Connect(lookup(src, "output", f"wire {src!r}"), dst_port)
        internal.add((id(dst_port.get_system()), int(dst_port.get_index())))
    inputs: dict[str, tuple[InputPort, ...]] = {}
    outputs: dict[str, OutputPort] = {}
    if block.ports:
        for port_name, ref in block.ports.items():
            refs = ref if isinstance(ref, tuple) else (ref,)
            part_name, _, leaf = refs[0].rpartition(".")
            part = parts.get(part_name or next(iter(parts)))
            if len(refs) == 1 and part is not None and part.HasOutputPort(leaf):
                outputs[port_name] = lookup(refs[0], "output", f"ports[{port_name!r}]")
            else:
                where = f"ports[{port_name!r}]"
                inputs[port_name] = tuple(lookup(r, "input", where) for r in refs)
    elif len(parts) == 1:
        (system,) = parts.values()
        for i in range(system.num_input_ports()):
            port = system.get_input_port(i)
            if (id(system), i) not in internal:
                inputs[port.get_name()] = (port,)
        for i in range(system.num_output_ports()):
            port = system.get_output_port(i)
            outputs[port.get_name()] = port
    else:
        raise UserError(
            f"block {name!r}: a Block of several systems needs ports= mapping its contract "
            "ports to SYSTEM.PORT"
        )
    check_ports(name, kind, num_robots, inputs, outputs, tuple(block.signals))
    return PlacedBlock(name, kind, block, inputs, outputs, parts)


def _stack(builder: DiagramBuilder, name: str, ports: list[OutputPort]) -> OutputPort:
    mux = builder.AddNamedSystem(f"log_{name}_mux", Multiplexer([p.size() for p in ports]))
    for i, port in enumerate(ports):
        builder.Connect(port, mux.get_input_port(i))
    return mux.get_output_port(0)


def _log(builder: DiagramBuilder, port: OutputPort, period: float, name: str) -> VectorLogSink:
    logger = builder.AddNamedSystem(f"log_{name}", VectorLogSink(port.size(), period))
    builder.Connect(port, logger.get_input_port())
    return logger


def _connect(builder: DiagramBuilder, src: OutputPort, placed: PlacedBlock, port: str) -> None:
    for dst in placed.inputs.get(port, ()):
        builder.Connect(src, dst)


def build_diagram(
    scenario: Scenario,
    controller: str | None = None,
    meshcat: Meshcat | None = None,
    with_loggers: bool = True,
    plant: str | None = None,
) -> BuiltDiagram:
    """Assemble the closed loop of Fig. 4/6 for `scenario` with its blocks.

    Args:
        scenario: a validated scenario.
        controller: overrides scenario.controller.name (any block name, see
            `formation_drake.registry`).
        meshcat: if given, a FormationVisualizer publishes to it (and Drake's
            MeshcatVisualizer, for a plant with a ``geometry_query`` port).
        with_loggers: add the VectorLogSinks a simulation needs; the picture of the
            diagram is drawn without them so that it reads like Fig. 4 and 6.
        plant: overrides scenario.plant.name.
    """
    s = scenario
    ctrl_spec = controller or s.controller.name
    plant_spec = plant or s.plant.name
    # Another block than the scenario's starts from its own defaults (its params belong
    # to the block the scenario names; `scenario.apply_block_spec`).
    ctrl_params = (
        s.controller.params if same_block("controller", s.controller.name, ctrl_spec) else {}
    )
    plant_params = s.plant.params if same_block("plant", s.plant.name, plant_spec) else {}
    s = dataclasses.replace(
        s,
        controller=dataclasses.replace(s.controller, name=ctrl_spec, params=ctrl_params),
        plant=dataclasses.replace(s.plant, name=plant_spec, params=plant_params),
    )
    ctrl_entry = resolve_option(
        "--controller" if controller else "controller.name", "controller", ctrl_spec
    )
    plant_entry = resolve_option("--plant" if plant else "plant.name", "plant", plant_spec)
    rng = np.random.default_rng(s.simulation.seed)
    slots, targets = scenario_slots(s)
    n = s.formation.num_robots if s.formation.shape != "explicit" else len(s.formation.slots)
    if len(slots) < n:
        raise UserError(f"allocation: {len(slots)} target points for {n} robots")
    x0 = initial_state(s, targets, n, rng)
    period = 1.0 / s.controller.rate_hz
    c = s.controller

    builder = DiagramBuilder()
    plant_block, kind = make_block(plant_entry, s, n, period, s.plant.params, "plant.params")
    robots = place_block(builder, plant_entry, plant_block, kind, n)
    phases = disturbance_phases(s.disturbance, n, rng, randomization.random_phase(s))
    if "disturbance" in robots.inputs:
        disturbance = builder.AddNamedSystem(
            "disturbance_source", make_disturbance_source(s.disturbance, phases)
        )
        _connect(builder, disturbance.get_output_port(0), robots, "disturbance")
    state = robots.outputs["state"]

    allocator = builder.AddNamedSystem(
        "target_allocator", TargetAllocator(n, targets, s.allocation, s.robot.footprint_radius)
    )
    builder.Connect(state, allocator.GetInputPort("initial_robot_state"))
    leader = builder.AddNamedSystem(
        "virtual_leader",
        VirtualLeader(slots, s.leader.start, s.leader.linear_speed, s.leader.angular_speed, n),
    )
    builder.Connect(allocator.GetOutputPort("allocation"), leader.GetInputPort("allocation"))
    reference = leader.GetOutputPort("reference")

    # What the controllers see: the true state, or the state plus seeded sensor noise.
    measured = state
    noise_std = np.tile(np.asarray(s.environment.sensor_noise, dtype=float), n)
    if np.any(noise_std > 0):
        noise = builder.AddNamedSystem(
            "sensor_noise", RandomSource(RandomDistribution.kGaussian, 5 * n, period)
        )
        scale = builder.AddNamedSystem("sensor_noise_std", Gain(noise_std))
        adder = builder.AddNamedSystem("measured_state", Adder(2, 5 * n))
        builder.Connect(noise.get_output_port(0), scale.get_input_port())
        builder.Connect(measured, adder.get_input_port(0))
        builder.Connect(scale.get_output_port(), adder.get_input_port(1))
        measured = adder.get_output_port()

    systems: dict[str, object] = {}
    ctrl_block, ctrl_kind = make_block(ctrl_entry, s, n, period, c.params, "controller.params")
    ctrl_config = block_config(ctrl_entry, c.params, "controller.params")
    tunables: dict[str, tuple] = {}
    sched_name, sched_config = None, None
    commands: dict[str, OutputPort] = {}  # v_c, w_c as logged
    if ctrl_kind == "speed_loops":
        gain, pl_config = position_loop_settings(ctrl_config)
        position = builder.AddNamedSystem(
            "position_loop", PositionLoop(n, period, gain, pl_config)
        )
        builder.Connect(reference, position.GetInputPort("reference"))
        builder.Connect(measured, position.GetInputPort("robot_state"))
        systems["position_loop"] = position
        if pl_config.law == "smc":
            tunables["C1"] = (
                gain,
                lambda root, v: position.set_gain(position.GetMyMutableContextFromRoot(root), v),
            )
        loops = place_block(builder, ctrl_entry, ctrl_block, ctrl_kind, n)
        for port in ("linear_velocity_command", "angular_velocity_command"):
            commands[port] = position.GetOutputPort(port)
            _connect(builder, commands[port], loops, port)
        _connect(builder, measured, loops, "robot_state")
        gains = {k: loops.outputs[k] for k in SWITCHING_GAINS if k in loops.outputs}
        needs = [k for k in SWITCHING_GAINS if k in loops.inputs]
        if ctrl_block.gain_scheduler is not None:
            sched = ctrl_block.gain_scheduler
            sched = sched if isinstance(sched, BlockSpec) else BlockSpec(str(sched))
            entry = resolve("gain_scheduler", sched.name)
            made, sched_kind = make_block(
                entry, s, n, period, dict(sched.params), f"{ctrl_entry.name}.gain_scheduler.params"
            )
            scheduler = place_block(builder, entry, made, sched_kind, n)
            tunables.update(made.tunables)
            sched_name = entry.name
            sched_config = block_config(entry, dict(sched.params), "gain_scheduler.params")
            systems.update(scheduler.systems)
            for port in SLIDING_VARIABLES:
                if port in loops.outputs:
                    _connect(builder, loops.outputs[port], scheduler, port)
                elif port in scheduler.inputs:
                    raise UserError(
                        f"block {scheduler.name!r}: needs input {port!r}, which the speed "
                        f"loops {loops.name!r} do not output"
                    )
            gains = {k: scheduler.outputs[k] for k in SWITCHING_GAINS}
        for port in needs:
            if port not in gains or port in loops.outputs:
                raise UserError(
                    f"block {loops.name!r}: input port {port!r} needs a gain scheduler "
                    "(set Block(gain_scheduler=...))"
                )
            _connect(builder, gains[port], loops, port)
        ctrl = loops
    else:
        ctrl = place_block(builder, ctrl_entry, ctrl_block, ctrl_kind, n)
        _connect(builder, reference, ctrl, "reference")
        _connect(builder, measured, ctrl, "robot_state")
        for port in ("linear_velocity_command", "angular_velocity_command"):
            if port in ctrl.outputs:
                commands[port] = ctrl.outputs[port]
        gains = {k: ctrl.outputs[k] for k in SWITCHING_GAINS if k in ctrl.outputs}
    systems.update(ctrl.systems)

    if "wheel_torque" in ctrl.outputs:
        torque = ctrl.outputs["wheel_torque"]
    elif n <= DENSE_MIX_MAX_ROBOTS:
        # u_R = (u_S + u_D)/2, u_L = (u_S - u_D)/2 (SPEC section 5).
        mux = builder.AddNamedSystem("torque_sum_difference", Multiplexer([n, n]))
        builder.Connect(ctrl.outputs["torque_sum"], mux.get_input_port(0))
        builder.Connect(ctrl.outputs["torque_difference"], mux.get_input_port(1))
        mix = builder.AddNamedSystem("wheel_torque_mix", make_dense_mix(n))
        builder.Connect(mux.get_output_port(0), mix.get_input_port())
        torque = mix.get_output_port()
    else:
        mix = builder.AddNamedSystem("wheel_torque_mix", WheelTorqueMix(n))
        builder.Connect(ctrl.outputs["torque_sum"], mix.GetInputPort("torque_sum"))
        builder.Connect(ctrl.outputs["torque_difference"], mix.GetInputPort("torque_difference"))
        torque = mix.GetOutputPort("wheel_torque")
    if s.environment.actuation_delay:
        delay = builder.AddNamedSystem("actuation_delay", DiscreteTimeDelay(period, 1, 2 * n))
        builder.Connect(torque, delay.get_input_port())
        torque = delay.get_output_port()
    if s.environment.torque_limit > 0:
        lim = s.environment.torque_limit
        sat = builder.AddNamedSystem(
            "torque_limit", Saturation(np.full(2 * n, -lim), np.full(2 * n, lim))
        )
        builder.Connect(torque, sat.get_input_port())
        torque = sat.get_output_port()
    _connect(builder, torque, robots, "wheel_torque")

    # The control-rate log: the applied torque, then whichever of q_v, q_w, s_v, s_w the
    # blocks provide, then the blocks' own signals under their port names.
    control_ports: list[tuple[str, OutputPort]] = [("torque", torque)]
    for port, key in LOG_KEYS.items():
        if port in gains and port in SWITCHING_GAINS:
            control_ports.append((key, gains[port]))
        elif port in ctrl.outputs and port in SLIDING_VARIABLES:
            control_ports.append((key, ctrl.outputs[port]))
    for placed in (ctrl, robots):
        for sig in placed.block.signals:
            if sig in RESERVED_LOG_KEYS or any(k == sig for k, _ in control_ports):
                raise UserError(
                    f"block {placed.name!r}: signal {sig!r} clashes with a logged signal "
                    "of the same name; rename the port"
                )
            control_ports.append((sig, placed.outputs[sig]))
    control_layout = tuple((key, port.size()) for key, port in control_ports)

    sim = s.simulation
    loggers: dict[str, VectorLogSink] = {}
    if with_loggers:
        # One sink at the control rate for all control signals: each sink is one more
        # event per control tick.
        control = _stack(builder, "control_signals", [p for _, p in control_ports])
        loggers = {
            "state": _log(builder, state, sim.log_period, "state"),
            "reference": _log(builder, reference, sim.log_period, "reference"),
            "leader": _log(builder, leader.GetOutputPort("leader_pose"), sim.log_period, "leader"),
            "control": _log(builder, control, sim.control_log_period, "control_signals"),
        }
        if len(commands) == 2:
            stacked = _stack(builder, "velocity_commands", list(commands.values()))
            loggers["commands"] = _log(builder, stacked, sim.log_period, "velocity_commands")
    if meshcat is not None:
        viz = builder.AddNamedSystem(
            "meshcat_visualizer", FormationVisualizer(meshcat, n, sim.meshcat_period)
        )
        builder.Connect(state, viz.GetInputPort("robot_state"))
        builder.Connect(reference, viz.GetInputPort("reference"))
        builder.Connect(leader.GetOutputPort("leader_pose"), viz.GetInputPort("leader_pose"))
        systems["meshcat_visualizer"] = viz
        if "geometry_query" in robots.outputs:
            from pydrake.geometry import MeshcatVisualizer

            MeshcatVisualizer.AddToBuilder(builder, robots.outputs["geometry_query"], meshcat)
            viz.use_oblique_camera()  # 3-D robots: a view that can be orbited

    diagram = builder.Build()
    diagram.set_name(f"formation_{s.name}_{ctrl_entry.name}")
    (plant_system,) = robots.systems.values() if len(robots.systems) == 1 else (None,)
    return BuiltDiagram(
        diagram=diagram,
        scenario=s,
        num_robots=n,
        slots=slots,
        targets=targets,
        initial_state=x0,
        disturbance_phases=phases,
        plant=plant_system,
        allocator=allocator,
        leader=leader,
        loggers=loggers,
        systems={k: v for k, v in systems.items() if v is not None},
        controller_name=ctrl_entry.name,
        plant_name=plant_entry.name,
        gain_scheduler=sched_name,
        gain_scheduler_config=sched_config,
        control_layout=control_layout,
        plant_block=robots,
        tunables={**tunables, **ctrl_block.tunables, **plant_block.tunables},
        user_blocks=tuple(e.name for e in (ctrl_entry, plant_entry) if not e.builtin),
        controller_config=ctrl_config,
        plant_config=block_config(plant_entry, s.plant.params, "plant.params"),
        controller_block=ctrl,
    )


def position_loop_settings(config: object) -> tuple[float, PositionLoopConfig]:
    """C1 and the position-loop config ahead of a speed_loops block, from its config.

    A config with ``loop_gains`` (C1 = loop_gains[0]) and ``position`` (a
    `PositionLoopConfig`) sets them; without, the paper's C1 = 10 and the defaults.
    """
    gains = getattr(config, "loop_gains", None)
    gain = float(gains[0]) if gains else 10.0
    position = getattr(config, "position", None)
    if not isinstance(position, PositionLoopConfig):
        position = PositionLoopConfig()
    return gain, position


def check_blocks(scenario: Scenario) -> None:
    """Resolve and build the scenario's blocks once, so a bad block fails before any run.

    Raises:
        UserError: one line naming the block (and port and size) at fault.
    """
    build_diagram(scenario, with_loggers=False)


def set_initial_state(built: BuiltDiagram, root_context: Context) -> None:
    """Write `built.initial_state` into the plant block's part of `root_context`.

    The block's own `set_initial_state` gets its system's context (the root context for
    a block of several systems); by default, the plant's 5N continuous states are set.
    """
    placed = built.plant_block
    block = placed.block
    x0 = built.initial_state
    systems = list(placed.systems.values())
    if block.set_initial_state is not None:
        ctx = (
            systems[0].GetMyMutableContextFromRoot(root_context)
            if len(systems) == 1
            else (root_context)
        )
        block.set_initial_state(ctx, x0.copy())
        return
    for system in systems:
        ctx = system.GetMyMutableContextFromRoot(root_context)
        if ctx.num_continuous_states() == x0.size:
            ctx.SetContinuousState(x0)
            return
    raise UserError(
        f"block {placed.name!r}: no system with {x0.size} continuous states to start from; "
        "give the plant Block a set_initial_state(context, x0)"
    )
