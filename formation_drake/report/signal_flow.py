"""The signal flow of a built Drake Diagram, sorted into the stages of the paper's Fig. 4/6.

`signal_flow(diagram)` reads the top-level systems, their ports and the connection map
of a built `Diagram` (nested Diagrams stay one block) and sorts every block into one
of four stages, left to right:

    1 reference   target allocation and the virtual leader (Sec. 3.1)
    2 outer       the outer position loop (Fig. 4)
    3 speed       the middle/inner speed loops and their gain scheduler (Fig. 6)
    4 plant       torque mix, actuator effects, the plant, disturbance and sensing

With a safety filter (a block with a ``wheel_torque`` input and a ``wheel_torque``
output on the way back from the plant's torque input, docs/safety.md) the filter is
stage 4 of its own and the plant's side stage 5, so the filter's cluster sits between
the controller and the plant.

The stages come from each block's place in the signal flow, not from its name, so the
picture is right for a user's block (a LeafSystem or a nested Diagram with any name):

* the plant is the block with a `wheel_torque` input (else: the block whose `state`
  output feeds back, else the one with the most continuous states);
* sensing is what sits between the plant's state and the controllers: a block fed by
  the measured state, with an output of the state's size, whose other inputs are
  exogenous (e.g. noise added to the state, or a state estimator);
* disturbance is the exogenous sources (and their chains) that feed the plant;
* walking back from the plant's `wheel_torque` input, every block that does not read
  the measured state is torque mixing / actuation (stage 4), and the first blocks that
  do read it are the speed loops (stage 3);
* the gain scheduler is what closes a loop with the speed loops without passing the
  plant (s -> q(t) -> speed loop), or feeds a speed loop's `*gain*` input, or is a
  source feeding a speed loop directly (a constant gain);
* upstream of the speed loops, a block that compares the measured state with another
  upstream signal (the reference) is the outer position loop, and so is everything
  between it and the speed loops; the rest upstream (allocation, virtual leader) is
  stage 1.

Logging sinks, visualizers (blocks without outputs) and blocks that only feed them
are hidden. Edges out of the measured state into stages 1-3 are the feedback.
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass, field

from pydrake.systems.framework import Diagram, PortDataType, System

STAGES = {
    1: "allocation and virtual leader",
    2: "outer position loop",
    3: "speed loops and gain scheduler",
    4: "torque mix, plant and disturbance",
}
# Port names of the plant contract (README "Architecture"): the plant reads the wheel
# torques and the disturbance and outputs the stacked robot state.
TORQUE_INPUT = "wheel_torque"
STATE_OUTPUT = "state"
# Drake's primitives name their ports u0, y0, ...: not worth printing on an edge.
_GENERIC_PORT = re.compile(r"^(u|y|u\d+|y\d+|input|output|data|sum)$")
# Systems that record or show signals without feeding anything back.
_SINK_TYPES = ("VectorLogSink", "MeshcatVisualizer", "FormationVisualizer")


@dataclass(frozen=True)
class Block:
    """One top-level system of the diagram."""

    name: str
    type_name: str  # the class name, without its module path
    num_inputs: int
    num_outputs: int
    num_subsystems: int  # > 0 for a nested Diagram (drawn as one block)


@dataclass(frozen=True)
class Signal:
    """One connection: `src.src_port` -> `dst.dst_port` of `size` elements (None: abstract)."""

    src: str
    src_port: str
    dst: str
    dst_port: str
    size: int | None


@dataclass
class SignalFlow:
    """The visible blocks and signals of a diagram and the stage of each block."""

    blocks: dict[str, Block]
    signals: list[Signal]  # visible signals, forward ones in signal order, feedback last
    stage: dict[str, int]  # block -> 1..4 (STAGES)
    role: dict[str, str]  # block -> a key of ROLES
    order: list[str]  # visible blocks, left to right (stage, then signal order)
    plant: str | None
    feedback: set[Signal] = field(default_factory=set)
    hidden: list[str] = field(default_factory=list)  # log sinks, visualizers
    num_robots: int | None = None
    titles: dict[int, str] = field(default_factory=lambda: dict(STAGES))  # cluster titles
    plant_stage: int = 4  # the plant's side, the last stage (5 behind a safety filter)

    def blocks_in(self, stage: int) -> list[str]:
        """The visible blocks of `stage`, left to right."""
        return [b for b in self.order if self.stage[b] == stage]

    def size_text(self, size: int | None) -> str:
        """A signal size as a multiple of N when it is one (`5N`, `N`), else the number."""
        n = self.num_robots
        if size is None:
            return ""
        if n and n > 1 and size % n == 0 and size > 0:
            k = size // n
            return "N" if k == 1 else f"{k}N"
        return str(size)


def _type_name(system: System) -> str:
    return type(system).__name__


def _port_size(port) -> int | None:
    if port.get_data_type() != PortDataType.kVectorValued:
        return None
    return int(port.size())


def edge_port_name(sig: Signal) -> str:
    """The port name printed on an edge: the source's, or the destination's if generic."""
    src, dst = sig.src_port, sig.dst_port
    if _GENERIC_PORT.match(src) and not _GENERIC_PORT.match(dst):
        return dst
    if _GENERIC_PORT.match(dst) or src == dst or src in dst or dst in src:
        return src if not _GENERIC_PORT.match(src) else ""
    return f"{src} → {dst}"


def _read_graph(diagram: Diagram) -> tuple[dict[str, Block], list[Signal], list[str]]:
    systems = list(diagram.GetSystems())
    blocks: dict[str, Block] = {}
    for s in systems:
        sub = len(s.GetSystems()) if isinstance(s, Diagram) else 0
        blocks[s.get_name()] = Block(
            s.get_name(), _type_name(s), s.num_input_ports(), s.num_output_ports(), sub
        )
    signals = []
    for (dst, iidx), (src, oidx) in diagram.connection_map().items():
        oport = src.get_output_port(int(oidx))
        iport = dst.get_input_port(int(iidx))
        signals.append(
            Signal(src.get_name(), oport.get_name(), dst.get_name(), iport.get_name(),
                   _port_size(oport))
        )  # fmt: skip
    added = {name: k for k, name in enumerate(blocks)}
    signals.sort(key=lambda g: (added[g.src], g.src_port, added[g.dst], g.dst_port))
    return blocks, signals, list(blocks)


def _hidden(blocks: dict[str, Block], signals: list[Signal]) -> set[str]:
    """Log sinks and visualizers, and the blocks (log muxes) that only feed them."""
    hidden = {b.name for b in blocks.values() if b.num_outputs == 0 or b.type_name in _SINK_TYPES}
    changed = True
    while changed:
        changed = False
        for b in blocks.values():
            if b.name in hidden:
                continue
            outs = [g for g in signals if g.src == b.name]
            if outs and all(g.dst in hidden for g in outs):
                hidden.add(b.name)
                changed = True
    return hidden


def _find_plant(
    blocks: dict[str, Block], signals: list[Signal], diagram: Diagram
) -> tuple[str | None, set[str]]:
    """The plant block and the names of its output ports that carry the state."""
    by_name = {s.get_name(): s for s in diagram.GetSystems()}
    fed = {(g.dst, g.dst_port) for g in signals}
    with_torque = [b for b in blocks if (b, TORQUE_INPUT) in fed]
    if len(with_torque) == 1:
        plant = with_torque[0]
    else:
        state_out = [
            b for b in blocks if any(g.src == b and g.src_port == STATE_OUTPUT for g in signals)
        ]
        pool = state_out or [b for b in blocks if by_name[b].num_continuous_states() > 0]
        if not pool:
            return None, set()
        plant = max(pool, key=lambda b: by_name[b].num_continuous_states())
    outs = {g.src_port for g in signals if g.src == plant}
    state = {STATE_OUTPUT} & outs or outs
    return plant, state


def _reach(start: set[str], step: dict[str, set[str]], blocked: set[str]) -> set[str]:
    seen: set[str] = set()
    todo = [s for s in start if s not in blocked]
    while todo:
        x = todo.pop()
        if x in seen:
            continue
        seen.add(x)
        todo.extend(y for y in step[x] if y not in seen and y not in blocked)
    return seen


ROLES = {
    # role: (stage, what it is)
    "reference": (1, "allocation / virtual leader"),
    "position_loop": (2, "outer position loop"),
    "controller": (2, "whole controller"),
    "speed_loop": (3, "speed loop"),
    "gain_scheduler": (3, "switching-gain scheduler"),
    "safety_filter": (4, "safety filter"),
    "actuation": (4, "torque mix / actuation"),
    "plant": (4, "plant"),
    "sensing": (4, "measured state"),
    "environment": (4, "disturbance / noise source"),
}


def classify(
    blocks: dict[str, Block], signals: list[Signal], plant: str | None, state_ports: set[str]
) -> tuple[dict[str, str], set[Signal]]:
    """Role (ROLES) of every block in `blocks` and the feedback signals (module doc)."""
    names = set(blocks)
    succ: dict[str, set[str]] = defaultdict(set)
    pred: dict[str, set[str]] = defaultdict(set)
    for g in signals:
        succ[g.src].add(g.dst)
        pred[g.dst].add(g.src)
    if plant is None:
        return dict.fromkeys(names, "reference"), set()
    role: dict[str, str] = {plant: "plant"}
    # Exogenous blocks: not reachable from the plant (sources and their chains).
    downstream = _reach(succ[plant], succ, set())
    exogenous = names - downstream - {plant}
    # Sensing: fed by the measured state, same size out, other inputs exogenous.
    state_size = next(
        (g.size for g in signals if g.src == plant and g.src_port in state_ports), None
    )
    measured_src = {(plant, p) for p in state_ports}
    sensing: set[str] = set()
    changed = state_size is not None
    while changed:
        changed = False
        for b in sorted(downstream - sensing - {plant}):
            ins = [g for g in signals if g.dst == b]
            outs = [g for g in signals if g.src == b]
            reads = [g for g in ins if (g.src, g.src_port) in measured_src]
            if not reads or not outs or not all(g.size == state_size for g in outs):
                continue
            if all(g in reads or g.src in exogenous for g in ins):
                sensing.add(b)
                measured_src |= {(b, g.src_port) for g in outs}
                changed = True
    for b in sensing:
        role[b] = "sensing"
        for a in _reach(pred[b], pred, names - exogenous):
            role[a] = "environment"  # e.g. the noise added to the state

    def reads_state(b: str) -> bool:
        return any(g.dst == b and (g.src, g.src_port) in measured_src for g in signals)

    # Disturbance: exogenous chains into the plant.
    for a in _reach(pred[plant] & exogenous, pred, names - exogenous):
        role[a] = "environment"
    # Actuation back from the torque input; the speed loops are where the state is read.
    torque_in = [g for g in signals if g.dst == plant and g.dst_port == TORQUE_INPUT]
    if not torque_in:
        torque_in = [g for g in signals if g.dst == plant and g.src not in exogenous]
    todo = [g.src for g in torque_in]
    filters = {
        g.dst
        for g in signals
        if g.dst_port == TORQUE_INPUT
        and g.dst != plant
        and any(h.src == g.dst and h.src_port == TORQUE_INPUT for h in signals)
    }
    while todo:
        b = todo.pop()
        if b in role:
            continue
        if b in filters:
            role[b] = "safety_filter"
            todo.extend(g.src for g in signals if g.dst == b and g.dst_port == TORQUE_INPUT)
            continue
        if reads_state(b):
            role[b] = "speed_loop"
            continue
        role[b] = "actuation"
        todo.extend(pred[b])
    speed = {b for b, r in role.items() if r == "speed_loop"}
    # Gain scheduler: loops with the speed loops that avoid the plant side, blocks that
    # feed a speed loop's `*gain*` input, and sources that feed a speed loop directly.
    inner = {b for b, r in role.items() if ROLES[r][0] == 4}
    after = _reach(_union(succ, speed), succ, inner)
    before = _reach(_union(pred, speed), pred, inner)
    for b in (after & before) - speed:
        role[b] = "gain_scheduler"
    for g in signals:
        if g.dst not in speed or g.src in role:
            continue
        if "gain" in g.dst_port or (not pred[g.src] and "command" not in g.dst_port):
            role[g.src] = "gain_scheduler"
            for a in _reach(pred[g.src], pred, set(role) | (names - exogenous)):
                role[a] = "gain_scheduler"
    # Upstream of the speed loops: the position loop compares the state with a
    # reference; so is everything between it and the speed loops. The rest is stage 1.
    up = _reach(_union(pred, speed), pred, set(role))
    outer = {b for b in up if reads_state(b) and pred[b] & up}
    outer = _reach(outer, succ, set(role) | (names - up))
    for b in up:
        role[b] = "position_loop" if b in outer else "reference"
    # Anything left (e.g. a source feeding the allocator): the stage of its neighbours.
    rest = sorted(names - set(role))
    while rest:
        placed = False
        for b in rest:
            near = [role[x] for x in succ[b] if x in role] or [
                role[x] for x in pred[b] if x in role
            ]
            if near:
                near_stage = min(ROLES[r][0] for r in near)
                role[b] = next(r for r, (k, _) in ROLES.items() if k == near_stage)
                if near_stage == 4:
                    role[b] = "environment" if b in exogenous else "actuation"
                placed = True
        rest = sorted(names - set(role))
        if not placed:
            role.update(dict.fromkeys(rest, "reference"))
            break
    feedback = {
        g
        for g in signals
        if (g.src, g.src_port) in measured_src
        and (ROLES[role.get(g.dst, "plant")][0] < 4 or role.get(g.dst) == "safety_filter")
    }
    return role, feedback


def _union(step: dict[str, set[str]], nodes: set[str]) -> set[str]:
    out: set[str] = set()
    for b in nodes:
        out |= step[b]
    return out


def _signal_order(
    names: list[str], signals: list[Signal], stage: dict[str, int], feedback: set[Signal]
) -> list[str]:
    """Blocks by stage, then topologically along the forward signals inside the stage.

    A cycle inside a stage (s -> q(t) -> s) is cut at the block added first.
    """
    added = {b: k for k, b in enumerate(names)}
    order: list[str] = []
    for k in sorted(set(stage.values())):
        members = [b for b in names if stage[b] == k]
        preds = {
            b: {
                g.src
                for g in signals
                if g.dst == b and g not in feedback and g.src != b and stage[g.src] == k
            }
            for b in members
        }
        left = set(members)
        while left:
            ready = [b for b in left if not (preds[b] & left)]
            b = min(ready or left, key=added.__getitem__)
            order.append(b)
            left.remove(b)
    return order


def signal_flow(diagram: Diagram, num_robots: int | None = None) -> SignalFlow:
    """Read `diagram` (a built Diagram) and sort its blocks into the stages of Fig. 4/6.

    Args:
        diagram: the closed loop; its direct subsystems are the blocks.
        num_robots: N, to print signal sizes as multiples of N (default: from the
            plant's state, 5 per robot).
    """
    blocks, signals, _ = _read_graph(diagram)
    hidden = _hidden(blocks, signals)
    visible = {k: v for k, v in blocks.items() if k not in hidden}
    shown = [g for g in signals if g.src in visible and g.dst in visible]
    plant, state_ports = _find_plant(visible, shown, diagram)
    role, feedback = classify(visible, shown, plant, state_ports)
    titles = dict(STAGES)
    if "position_loop" not in role.values():
        # A block that reads the reference and the state and drives the torque itself is
        # a whole controller (a `controller` block): its own cluster, not "speed loops".
        for b in sorted(role):
            if role[b] == "speed_loop" and any(
                g.dst == b and role.get(g.src) == "reference" for g in shown
            ):
                role[b] = "controller"
                titles[ROLES["controller"][0]] = ROLES["controller"][1]
    stage = {b: ROLES[r][0] for b, r in role.items()}
    plant_stage = 4
    if "safety_filter" in role.values():
        # The filter's cluster holds it and the torque mixing ahead of it; the plant's
        # side moves to stage 5.
        plant_stage = 5
        succ: dict[str, set[str]] = defaultdict(set)
        for g in shown:
            succ[g.src].add(g.dst)
        ahead = {
            b
            for b, r in role.items()
            if r == "actuation"
            and any(role[x] == "safety_filter" for x in _reach(succ[b], succ, {plant}))
        }
        stage = {
            b: 5 if k == 4 and role[b] != "safety_filter" and b not in ahead else k
            for b, k in stage.items()
        }
        titles[4], titles[5] = "torque mix and safety filter", "actuation, plant and disturbance"
    if num_robots is None and plant is not None:
        sizes = [g.size for g in shown if g.src == plant and g.src_port in state_ports]
        if sizes and sizes[0] and sizes[0] % 5 == 0:
            num_robots = sizes[0] // 5
    order = _signal_order(list(visible), shown, stage, feedback)
    pos = {b: k for k, b in enumerate(order)}
    shown.sort(key=lambda g: (g in feedback, pos[g.src], pos[g.dst], g.src_port, g.dst_port))
    return SignalFlow(
        blocks=visible,
        signals=shown,
        stage=stage,
        role=role,
        order=order,
        plant=plant,
        feedback=feedback,
        hidden=sorted(hidden),
        titles=titles,
        num_robots=num_robots,
        plant_stage=plant_stage,
    )
