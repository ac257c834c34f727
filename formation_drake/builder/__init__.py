"""Scenario + block names -> Drake Diagram: composes blocks by their contract.

README "Architecture" and docs/visualization.md show the result.

The diagram reads like the paper's Fig. 4 (three closed loops) and Fig. 6 (fuzzy
sliding-mode structure):

    target_allocator -> virtual_leader -> position_loop -> speed loops (u_S, u_D)
    gain scheduler <-> speed loops (s -> q(t))
    u_S, u_D -> wheel_torque_mix -> [safety filter] -> [delay, torque limit] -> plant
    plant <- disturbance_source

The controller, the gain scheduler, the safety filter and the plant are blocks
(`formation_drake.blocks`)
found by name in `formation_drake.registry`; this module wires them by their contract
ports and knows no block by name. A ``controller`` block replaces the position loop and
the speed loops; a ``speed_loops`` block sits behind the paper's position loop.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.systems.framework import (
    Context,
    Diagram,
    DiagramBuilder,
    OutputPort,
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

from formation_drake.blocks import LOG_KEYS, Block, BlockSpec, SpeedLoopsConfig
from formation_drake.builder import randomization
from formation_drake.builder.block_placement import PlacedBlock, place_block
from formation_drake.errors import UserError
from formation_drake.laws.formation_shapes import formation_slots
from formation_drake.laws.position_loop import PositionLoopConfig
from formation_drake.registry import (
    Entry,
    ResolvedBlock,
    make_block,
    resolve,
    resolve_block,
    resolve_option,
)
from formation_drake.scenario import Scenario, same_block
from formation_drake.systems.disturbance_source import (
    disturbance_phases,
    make_disturbance_source,
)
from formation_drake.systems.position_loop import PositionLoop
from formation_drake.systems.target_allocator import TargetAllocator
from formation_drake.systems.virtual_leader import VirtualLeader
from formation_drake.systems.wheel_torque_mix import (
    DENSE_MIX_MAX_ROBOTS,
    WheelTorqueMix,
    make_dense_mix,
)

if TYPE_CHECKING:  # the live view is imported when a run shows one (pydrake.geometry)
    from pydrake.geometry import Meshcat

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
    # The placed safety filter block (None without one), its name and config.
    safety_filter_block: object = None
    safety_filter_name: str | None = None
    safety_filter_config: object = None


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
    | {"nominal_torque", "filtered_torque"}
)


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


@dataclass
class _Wiring:
    """What the stages of `build_diagram` share: the builder and the run's sizes."""

    builder: DiagramBuilder
    n: int  # robots
    period: float  # control period [s]
    systems: dict[str, object] = field(default_factory=dict)
    tunables: dict[str, tuple] = field(default_factory=dict)


@dataclass
class _Controller:
    """The controller stage's outputs: its placed block and the signals it provides."""

    block: object  # the Block the registry made
    config: object  # its config (params over defaults)
    placed: PlacedBlock
    commands: dict[str, OutputPort]  # v_c, w_c as logged
    gains: dict[str, OutputPort]  # the switching gains q_v, q_w
    scheduler: str | None = None
    scheduler_config: object = None


def _resolved_blocks(
    s: Scenario, controller: str | None, plant: str | None
) -> tuple[Scenario, ResolvedBlock, ResolvedBlock, ResolvedBlock | None]:
    """The scenario with the chosen blocks, and the controller, the plant and the safety
    filter resolved once (entry + typed config), which every later stage of the build
    receives.

    Another block than the scenario's starts from its own defaults (its params belong to
    the block the scenario names; `scenario.apply_block_spec`).
    """
    ctrl_spec = controller or s.controller.name
    plant_spec = plant or s.plant.name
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
    filter_block = None
    if s.safety_filter.name:
        filter_entry = resolve_option("safety_filter.name", "safety_filter", s.safety_filter.name)
        filter_block = resolve_block(filter_entry, s.safety_filter.params, "safety_filter.params")
    plant_block = resolve_block(plant_entry, s.plant.params, "plant.params")
    ctrl_block = resolve_block(ctrl_entry, s.controller.params, "controller.params")
    return s, ctrl_block, plant_block, filter_block


def _add_plant(w: _Wiring, s: Scenario, plant: ResolvedBlock) -> tuple[Block, PlacedBlock]:
    """The plant block (docs/equations.md "Plant"), from ``plant``."""
    block, kind = make_block(plant, s, w.n, w.period)
    return block, place_block(w.builder, plant.entry, block, kind, w.n)


def _add_disturbance(w: _Wiring, robots: PlacedBlock, config: object, phases: np.ndarray) -> None:
    """The disturbance source at the plant's ``disturbance`` input, from ``disturbance``."""
    if "disturbance" in robots.inputs:
        source = w.builder.AddNamedSystem(
            "disturbance_source", make_disturbance_source(config, phases)
        )
        _connect(w.builder, source.get_output_port(0), robots, "disturbance")


def _add_reference(
    w: _Wiring, s: Scenario, state: OutputPort, slots: np.ndarray, targets: np.ndarray
) -> tuple[TargetAllocator, VirtualLeader]:
    """Allocation and virtual leader (docs/allocation.md; docs/equations.md "Virtual
    leader and formation"), from ``allocation``, ``world`` and ``leader``."""
    b = w.builder
    allocator = b.AddNamedSystem(
        "target_allocator",
        TargetAllocator(w.n, targets, s.allocation, s.robot.footprint_radius, s.world.obstacles),
    )
    b.Connect(state, allocator.GetInputPort("initial_robot_state"))
    sl = s.leader
    leader = b.AddNamedSystem(
        "virtual_leader",
        VirtualLeader(slots, sl.start, sl.linear_speed, sl.angular_speed, w.n),
    )
    b.Connect(allocator.GetOutputPort("allocation"), leader.GetInputPort("allocation"))
    return allocator, leader


def _add_sensing(w: _Wiring, state: OutputPort, sensor_noise: object) -> OutputPort:
    """What the controllers see: the true state, or the state plus seeded sensor noise
    (``environment.sensor_noise``)."""
    noise_std = np.tile(np.asarray(sensor_noise, dtype=float), w.n)
    if not np.any(noise_std > 0):
        return state
    b, size = w.builder, 5 * w.n
    noise = b.AddNamedSystem(
        "sensor_noise", RandomSource(RandomDistribution.kGaussian, size, w.period)
    )
    scale = b.AddNamedSystem("sensor_noise_std", Gain(noise_std))
    adder = b.AddNamedSystem("measured_state", Adder(2, size))
    b.Connect(noise.get_output_port(0), scale.get_input_port())
    b.Connect(state, adder.get_input_port(0))
    b.Connect(scale.get_output_port(), adder.get_input_port(1))
    return adder.get_output_port()


def _add_gain_scheduler(
    w: _Wiring, s: Scenario, ctrl_entry: Entry, block: Block, loops: PlacedBlock
) -> tuple[dict[str, OutputPort], str, object]:
    """The speed loops' gain scheduler block (docs/fuzzy_gain.md): its gains, name and
    config."""
    sched = block.gain_scheduler
    sched = sched if isinstance(sched, BlockSpec) else BlockSpec(str(sched))
    entry = resolve("gain_scheduler", sched.name)
    resolved = resolve_block(
        entry, dict(sched.params), f"{ctrl_entry.name}.gain_scheduler.params", sched.config
    )
    made, sched_kind = make_block(resolved, s, w.n, w.period)
    scheduler = place_block(w.builder, entry, made, sched_kind, w.n)
    w.tunables.update(made.tunables)
    config = resolved.config
    w.systems.update(scheduler.systems)
    for port in SLIDING_VARIABLES:
        if port in loops.outputs:
            _connect(w.builder, loops.outputs[port], scheduler, port)
        elif port in scheduler.inputs:
            raise UserError(
                f"block {scheduler.name!r}: needs input {port!r}, which the speed "
                f"loops {loops.name!r} do not output"
            )
    return {k: scheduler.outputs[k] for k in SWITCHING_GAINS}, entry.name, config


def _add_controller(
    w: _Wiring, s: Scenario, ctrl: ResolvedBlock, reference: OutputPort, measured: OutputPort
) -> _Controller:
    """The controller block (docs/controllers.md; docs/equations.md "Three closed
    loops"), from ``controller``: a whole controller, or the paper's position loop with a
    ``speed_loops`` block (and its gain scheduler) behind it."""
    b, entry, config = w.builder, ctrl.entry, ctrl.config
    block, kind = make_block(ctrl, s, w.n, w.period)
    commands: dict[str, OutputPort] = {}
    sched_name, sched_config = None, None
    if kind == "speed_loops":
        gain, pl_config = position_loop_settings(config)
        position = b.AddNamedSystem("position_loop", PositionLoop(w.n, w.period, gain, pl_config))
        b.Connect(reference, position.GetInputPort("reference"))
        b.Connect(measured, position.GetInputPort("robot_state"))
        w.systems["position_loop"] = position
        if pl_config.law == "smc":
            w.tunables["C1"] = (
                gain,
                lambda root, v: position.set_gain(position.GetMyMutableContextFromRoot(root), v),
            )
        placed = place_block(b, entry, block, kind, w.n)
        for port in ("linear_velocity_command", "angular_velocity_command"):
            commands[port] = position.GetOutputPort(port)
            _connect(b, commands[port], placed, port)
        _connect(b, measured, placed, "robot_state")
        gains = {k: placed.outputs[k] for k in SWITCHING_GAINS if k in placed.outputs}
        needs = [k for k in SWITCHING_GAINS if k in placed.inputs]
        if block.gain_scheduler is not None:
            gains, sched_name, sched_config = _add_gain_scheduler(w, s, entry, block, placed)
        for port in needs:
            if port not in gains or port in placed.outputs:
                raise UserError(
                    f"block {placed.name!r}: input port {port!r} needs a gain scheduler "
                    "(set Block(gain_scheduler=...))"
                )
            _connect(b, gains[port], placed, port)
    else:
        placed = place_block(b, entry, block, kind, w.n)
        _connect(b, reference, placed, "reference")
        _connect(b, measured, placed, "robot_state")
        for port in ("linear_velocity_command", "angular_velocity_command"):
            if port in placed.outputs:
                commands[port] = placed.outputs[port]
        gains = {k: placed.outputs[k] for k in SWITCHING_GAINS if k in placed.outputs}
    w.systems.update(placed.systems)
    return _Controller(block, config, placed, commands, gains, sched_name, sched_config)


def _controller_torque(w: _Wiring, ctrl: PlacedBlock) -> OutputPort:
    """The controller's wheel torques: its ``wheel_torque``, or u_S, u_D mixed."""
    b, n = w.builder, w.n
    if "wheel_torque" in ctrl.outputs:
        torque = ctrl.outputs["wheel_torque"]
    elif n <= DENSE_MIX_MAX_ROBOTS:
        # u_R = (u_S + u_D)/2, u_L = (u_S - u_D)/2 (docs/equations.md "Three closed loops").
        mux = b.AddNamedSystem("torque_sum_difference", Multiplexer([n, n]))
        b.Connect(ctrl.outputs["torque_sum"], mux.get_input_port(0))
        b.Connect(ctrl.outputs["torque_difference"], mux.get_input_port(1))
        mix = b.AddNamedSystem("wheel_torque_mix", make_dense_mix(n))
        b.Connect(mux.get_output_port(0), mix.get_input_port())
        torque = mix.get_output_port()
    else:
        mix = b.AddNamedSystem("wheel_torque_mix", WheelTorqueMix(n))
        b.Connect(ctrl.outputs["torque_sum"], mix.GetInputPort("torque_sum"))
        b.Connect(ctrl.outputs["torque_difference"], mix.GetInputPort("torque_difference"))
        torque = mix.GetOutputPort("wheel_torque")
    return torque


@dataclass
class _SafetyFilter:
    """The safety filter stage: its placed block, config and the torques around it."""

    placed: PlacedBlock
    config: object
    nominal: OutputPort  # u_nom, the controller's torques
    filtered: OutputPort  # u, the filter's output


def _add_safety_filter(
    w: _Wiring, s: Scenario, sf: ResolvedBlock, nominal: OutputPort, measured: OutputPort
) -> _SafetyFilter:
    """The safety filter block (docs/safety.md "Safety filter"), from ``safety_filter``:
    between the controller's torques and the actuation delay and torque limit."""
    block, kind = make_block(sf, s, w.n, w.period)
    placed = place_block(w.builder, sf.entry, block, kind, w.n)
    _connect(w.builder, nominal, placed, "wheel_torque")
    _connect(w.builder, measured, placed, "robot_state")
    w.systems.update(placed.systems)
    w.tunables.update(block.tunables)
    return _SafetyFilter(placed, sf.config, nominal, placed.outputs["wheel_torque"])


def _add_actuation(
    w: _Wiring, torque: OutputPort, robots: PlacedBlock, environment: object
) -> OutputPort:
    """The wheel torques into the plant: the actuation delay and the torque limit of
    ``environment`` after the controller (and safety filter); returns the applied torque."""
    b, n = w.builder, w.n
    if environment.actuation_delay:
        delay = b.AddNamedSystem("actuation_delay", DiscreteTimeDelay(w.period, 1, 2 * n))
        b.Connect(torque, delay.get_input_port())
        torque = delay.get_output_port()
    if environment.torque_limit > 0:
        lim = environment.torque_limit
        sat = b.AddNamedSystem(
            "torque_limit", Saturation(np.full(2 * n, -lim), np.full(2 * n, lim))
        )
        b.Connect(torque, sat.get_input_port())
        torque = sat.get_output_port()
    _connect(b, torque, robots, "wheel_torque")
    return torque


def _control_signals(
    torque: OutputPort,
    ctrl: _Controller,
    robots: PlacedBlock,
    safety: _SafetyFilter | None = None,
) -> list[tuple[str, OutputPort]]:
    """The control-rate log's columns: the applied torque, then whichever of q_v, q_w,
    s_v, s_w the blocks provide, then, with a safety filter, its input and output
    (nominal_torque, filtered_torque), then the blocks' own signals under their port
    names."""
    placed = ctrl.placed
    ports: list[tuple[str, OutputPort]] = [("torque", torque)]
    for port, key in LOG_KEYS.items():
        if port in ctrl.gains and port in SWITCHING_GAINS:
            ports.append((key, ctrl.gains[port]))
        elif port in placed.outputs and port in SLIDING_VARIABLES:
            ports.append((key, placed.outputs[port]))
    blocks = [placed, robots]
    if safety is not None:
        ports += [("nominal_torque", safety.nominal), ("filtered_torque", safety.filtered)]
        blocks.append(safety.placed)
    for block in blocks:
        for sig in block.block.signals:
            if sig in RESERVED_LOG_KEYS or any(k == sig for k, _ in ports):
                raise UserError(
                    f"block {block.name!r}: signal {sig!r} clashes with a logged signal "
                    "of the same name; rename the port"
                )
            ports.append((sig, block.outputs[sig]))
    return ports


def _add_logging(
    w: _Wiring,
    sim: object,
    signals: dict[str, OutputPort],
    control: list[tuple[str, OutputPort]],
    commands: dict[str, OutputPort],
) -> dict[str, VectorLogSink]:
    """The VectorLogSinks of ``simulation.log_period`` and ``control_log_period``.

    One sink at the control rate for all control signals: each sink is one more event
    per control tick.
    """
    b = w.builder
    stacked_control = _stack(b, "control_signals", [p for _, p in control])
    loggers = {key: _log(b, port, sim.log_period, key) for key, port in signals.items()}
    loggers["control"] = _log(b, stacked_control, sim.control_log_period, "control_signals")
    if len(commands) == 2:
        stacked = _stack(b, "velocity_commands", list(commands.values()))
        loggers["commands"] = _log(b, stacked, sim.log_period, "velocity_commands")
    return loggers


def _add_visualization(
    w: _Wiring,
    meshcat: Meshcat,
    period: float,
    state: OutputPort,
    reference: OutputPort,
    leader: VirtualLeader,
    robots: PlacedBlock,
) -> None:
    """The live Meshcat view (``simulation.meshcat_period``), and Drake's own
    MeshcatVisualizer for a plant with a ``geometry_query`` port."""
    b = w.builder
    from formation_drake.systems.formation_visualizer import FormationVisualizer

    viz = b.AddNamedSystem("meshcat_visualizer", FormationVisualizer(meshcat, w.n, period))
    b.Connect(state, viz.GetInputPort("robot_state"))
    b.Connect(reference, viz.GetInputPort("reference"))
    b.Connect(leader.GetOutputPort("leader_pose"), viz.GetInputPort("leader_pose"))
    w.systems["meshcat_visualizer"] = viz
    if "geometry_query" in robots.outputs:
        from pydrake.geometry import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(b, robots.outputs["geometry_query"], meshcat)
        viz.use_oblique_camera()  # 3-D robots: a view that can be orbited


def build_diagram(
    scenario: Scenario,
    controller: str | None = None,
    meshcat: Meshcat | None = None,
    with_loggers: bool = True,
    plant: str | None = None,
    before_build: Callable[[DiagramBuilder], None] | None = None,
) -> BuiltDiagram:
    """Assemble the closed loop of Fig. 4/6 for `scenario` with its blocks.

    One stage per part of the loop, each reading its own section of the scenario, in
    the order that fixes the systems' order and the seeded draws: plant, disturbance,
    reference, sensing, controller, safety filter, actuation, logging, visualization.

    Args:
        scenario: a validated scenario.
        controller: overrides scenario.controller.name (any block name, see
            `formation_drake.registry`).
        meshcat: if given, a FormationVisualizer publishes to it (and Drake's
            MeshcatVisualizer, for a plant with a ``geometry_query`` port).
        with_loggers: add the VectorLogSinks a simulation needs; the picture of the
            diagram is drawn without them so that it reads like Fig. 4 and 6.
        plant: overrides scenario.plant.name.
        before_build: called with the DiagramBuilder just before it builds, to export
            ports (the learning environments export the policy's action input and
            observation output; docs/learning.md).
    """
    s, ctrl_block, plant_resolved, filter_block = _resolved_blocks(scenario, controller, plant)
    ctrl_entry, plant_entry = ctrl_block.entry, plant_resolved.entry
    filter_entry = filter_block.entry if filter_block is not None else None
    rng = np.random.default_rng(s.simulation.seed)
    slots, targets = scenario_slots(s)
    n = s.formation.num_robots if s.formation.shape != "explicit" else len(s.formation.slots)
    if len(slots) < n:
        raise UserError(f"allocation: {len(slots)} target points for {n} robots")
    x0 = initial_state(s, targets, n, rng)
    w = _Wiring(DiagramBuilder(), n, 1.0 / s.controller.rate_hz)

    plant_block, robots = _add_plant(w, s, plant_resolved)
    phases = disturbance_phases(s.disturbance, n, rng, randomization.random_phase(s))
    _add_disturbance(w, robots, s.disturbance, phases)
    state = robots.outputs["state"]
    allocator, leader = _add_reference(w, s, state, slots, targets)
    reference = leader.GetOutputPort("reference")
    measured = _add_sensing(w, state, s.environment.sensor_noise)
    ctrl = _add_controller(w, s, ctrl_block, reference, measured)
    torque = _controller_torque(w, ctrl.placed)
    safety = None
    if filter_entry is not None:
        safety = _add_safety_filter(w, s, filter_block, torque, measured)
        torque = safety.filtered
    torque = _add_actuation(w, torque, robots, s.environment)
    control_ports = _control_signals(torque, ctrl, robots, safety)
    loggers: dict[str, VectorLogSink] = {}
    if with_loggers:
        signals = {
            "state": state,
            "reference": reference,
            "leader": leader.GetOutputPort("leader_pose"),
        }
        loggers = _add_logging(w, s.simulation, signals, control_ports, ctrl.commands)
    if meshcat is not None:
        _add_visualization(
            w, meshcat, s.simulation.meshcat_period, state, reference, leader, robots
        )

    if before_build is not None:
        before_build(w.builder)
    diagram = w.builder.Build()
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
        systems={k: v for k, v in w.systems.items() if v is not None},
        controller_name=ctrl_entry.name,
        plant_name=plant_entry.name,
        gain_scheduler=ctrl.scheduler,
        gain_scheduler_config=ctrl.scheduler_config,
        control_layout=tuple((key, port.size()) for key, port in control_ports),
        plant_block=robots,
        tunables={**w.tunables, **ctrl.block.tunables, **plant_block.tunables},
        user_blocks=tuple(
            e.name for e in (ctrl_entry, plant_entry, filter_entry) if e and not e.builtin
        ),
        controller_config=ctrl.config,
        plant_config=plant_resolved.config,
        controller_block=ctrl.placed,
        safety_filter_block=safety.placed if safety else None,
        safety_filter_name=filter_entry.name if filter_entry else None,
        safety_filter_config=safety.config if safety else None,
    )


def position_loop_settings(config: object) -> tuple[float, PositionLoopConfig]:
    """C1 and the position-loop config ahead of a speed_loops block, from its config.

    A `SpeedLoopsConfig` (the contract's declaration, blocks.py) sets them
    (`SpeedLoopsConfig.position_loop`); any other config gets the paper's C1 = 10 and
    the default `PositionLoopConfig`.
    """
    if isinstance(config, SpeedLoopsConfig):
        return config.position_loop()
    return 10.0, PositionLoopConfig()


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
