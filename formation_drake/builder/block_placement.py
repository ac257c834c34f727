"""One block into a DiagramBuilder: its systems, its own wires, its contract ports.

`builder.build_diagram` places every block (plant, controller, speed loops, gain
scheduler) through `place_block`, which names the block at fault in every error
(docs/extending.md says what a block declares).
"""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort, System

from formation_drake.blocks import Block, check_ports
from formation_drake.errors import UserError
from formation_drake.registry import Entry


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
