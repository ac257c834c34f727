"""The block contract: what a swappable layer of Fig. 4/6 is, and how the builder checks it.

A *block* is a Drake System (a LeafSystem or a Diagram, or a few named systems wired
together) whose ports follow one of five contracts. N is the number of robots; every
per-robot vector is robot-major (robot 0's entries first), exactly as the built-ins'.

``controller``: the whole controller.
    inputs  ``reference`` 5N (x_r, y_r, theta_r, v_r, w_r per robot),
            ``robot_state`` 5N (x, y, theta, v, w per robot; the measured state);
    output  ``wheel_torque`` 2N ([u_R, u_L] per robot) [N m].
``speed_loops``: the middle and inner loops of Fig. 4, behind the paper's position loop.
    inputs  ``linear_velocity_command`` N (v_c), ``angular_velocity_command`` N (w_c),
            ``robot_state`` 5N; optional ``linear_switching_gain`` N and
            ``angular_switching_gain`` N, fed by the block's `gain_scheduler`;
    outputs ``wheel_torque`` 2N, or ``torque_sum`` N (u_S) and ``torque_difference`` N
            (u_D) that the builder mixes into u_R = (u_S + u_D)/2, u_L = (u_S - u_D)/2;
            optional ``linear_sliding_variable`` 2N and ``angular_sliding_variable`` 2N
            ([s (N), s' (N)]) for a gain scheduler and the logs.
``gain_scheduler``: the switching-gain scheduler of Fig. 6.
    inputs  optional ``linear_sliding_variable`` 2N, ``angular_sliding_variable`` 2N;
    outputs ``linear_switching_gain`` N (q_v), ``angular_switching_gain`` N (q_w).
``safety_filter``: between whatever makes the wheel torques and the plant (docs/safety.md).
    inputs  ``wheel_torque`` 2N (the nominal torques u_nom), ``robot_state`` 5N;
    output  ``wheel_torque`` 2N (the filtered torques u); further outputs listed in
            `Block.signals` are logged (the built-in ``cbf`` logs its diagnostics).
``plant``: the robots.
    inputs  ``wheel_torque`` 2N, optional ``disturbance`` 2N ([d_R, d_L] per robot);
    outputs ``state`` 5N; optional ``geometry_query`` (a SceneGraph QueryObject: the
            builder then adds Drake's MeshcatVisualizer on it when Meshcat is on).

A block never has to declare a port it does not use: an optional port it lacks is simply
not wired (and its signal not logged). A port it has that the contract does not know is
an error, as is a port of the wrong size: `check_ports` raises one line naming the
block, the port, the size expected and the size found.

Logged signals: the contract ports above that a block has are logged under their usual
names (q_v, q_w, s_v, s_w, v_c, w_c). A block names further output ports in
`Block.signals`; they are logged at the control log rate into log.npz under the port's
own name.

A factory makes a block: ``factory(ctx: BlockContext) -> Block``. Mark it with
`block` so that a file or module can be named on the command line. A block owns its
configuration: a dataclass of its parameters (numbers, lists, strings, enums, nested
dataclasses, each with its default and a comment), which the scenario's
``controller.params`` (``plant.params``) updates, checked field by field
(`formation_drake.configs`)::

    @dataclass
    class PiConfig:
        # Proportional gains [kp_v, kp_w].
        kp: list[float] = field(default_factory=lambda: [2.0, 2.0])

    @block("speed_loops", config=PiConfig)
    def pi_speed_loops(ctx: BlockContext) -> Block:
        cfg = ctx.config          # a PiConfig: its defaults updated by controller.params
        ...

The short form ``@block("speed_loops", params={"kp": 2.0, "ki": 5.0})`` declares numeric
parameters only; it is a config dataclass of float fields made for them, and
``ctx.params["kp"]`` reads one. A value written as a tuple ``(default, low, high)`` also
declares the range a tuner searches (``(default, low, high, "log")``: on a log scale;
docs/tuning.md, "What is searched")::

    @block("speed_loops", params={"kp": (2.0, 0.1, 10.0), "ki": (5.0, 0.5, 50.0, "log")})
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from pydrake.systems.framework import Context, System

from formation_drake.errors import UserError
from formation_drake.laws.position_loop import PositionLoopConfig
from formation_drake.search_range import (  # noqa: F401 - block authors import them here
    SEARCH_METADATA,
    SearchRange,
    searchable,
)

KINDS = ("controller", "speed_loops", "gain_scheduler", "plant", "safety_filter")


@dataclass(frozen=True)
class PortSpec:
    """One contract port: its name, its size in multiples of N (None: abstract), required."""

    name: str
    per_robot: int | None
    required: bool = False


# The contract of each kind: (inputs, outputs). Sizes in multiples of N.
CONTRACT: dict[str, tuple[tuple[PortSpec, ...], tuple[PortSpec, ...]]] = {
    "controller": (
        (PortSpec("reference", 5), PortSpec("robot_state", 5)),
        (
            PortSpec("wheel_torque", 2, required=True),
            PortSpec("linear_velocity_command", 1),
            PortSpec("angular_velocity_command", 1),
            PortSpec("linear_switching_gain", 1),
            PortSpec("angular_switching_gain", 1),
            PortSpec("linear_sliding_variable", 2),
            PortSpec("angular_sliding_variable", 2),
        ),
    ),
    "speed_loops": (
        (
            PortSpec("linear_velocity_command", 1),
            PortSpec("angular_velocity_command", 1),
            PortSpec("robot_state", 5),
            PortSpec("linear_switching_gain", 1),
            PortSpec("angular_switching_gain", 1),
        ),
        (
            PortSpec("wheel_torque", 2),
            PortSpec("torque_sum", 1),
            PortSpec("torque_difference", 1),
            PortSpec("linear_switching_gain", 1),
            PortSpec("angular_switching_gain", 1),
            PortSpec("linear_sliding_variable", 2),
            PortSpec("angular_sliding_variable", 2),
        ),
    ),
    "gain_scheduler": (
        (PortSpec("linear_sliding_variable", 2), PortSpec("angular_sliding_variable", 2)),
        (
            PortSpec("linear_switching_gain", 1, required=True),
            PortSpec("angular_switching_gain", 1, required=True),
        ),
    ),
    "safety_filter": (
        (PortSpec("wheel_torque", 2, required=True), PortSpec("robot_state", 5)),
        (PortSpec("wheel_torque", 2, required=True),),
    ),
    "plant": (
        (PortSpec("wheel_torque", 2, required=True), PortSpec("disturbance", 2)),
        (PortSpec("state", 5, required=True), PortSpec("geometry_query", None)),
    ),
}

# Contract outputs that are logged, and the key they get in log.npz.
LOG_KEYS = {
    "linear_switching_gain": "q_v",
    "angular_switching_gain": "q_w",
    "linear_sliding_variable": "s_v",
    "angular_sliding_variable": "s_w",
}


@dataclass(frozen=True)
class BlockContext:
    """What a factory is given to build its block for one scenario.

    Args:
        name: the block's name (for error messages: ``BlockError(ctx.name, ...)``).
        scenario: the validated `formation_drake.scenario.Scenario` of the run.
        num_robots: N.
        period: the control period 1/controller.rate_hz [s]; discrete blocks sample at it.
        params: the block's parameters as a plain mapping (nested mappings for nested
            configs): its declared defaults updated by the scenario's
            ``controller.params`` (``plant.params`` for a plant, ``safety_filter.params``
            for a safety filter).
        field: where the parameters come from in the scenario (``controller.params``).
        config: the same parameters as an instance of the block's config dataclass.
    """

    name: str
    scenario: Any
    num_robots: int
    period: float
    params: Mapping[str, Any]
    field: str = "controller.params"
    config: Any = None

    def error(self, message: str, param: str | None = None) -> UserError:
        """A one-line UserError naming this block (and parameter), for a factory to raise."""
        where = f"{self.field}.{param}: " if param else ""
        return UserError(f"{where}block {self.name!r}: {message}")


@dataclass
class Block:
    """A swappable block: a Drake System (or several named ones) with contract ports.

    Args:
        system: a LeafSystem or Diagram whose port names follow the contract of `kind`;
            or a dict {name: System} of systems that the builder adds to the top-level
            diagram under those names, wired by `wires`, with contract ports mapped by
            `ports`.
        kind: overrides the kind given to `block` (rarely needed).
        ports: for a dict `system`: contract port -> "system_name.port_name" (an input
            may map to a tuple of several inputs, all fed by the same signal). For a
            single System, a port of a different name can be mapped the same way
            ("port_name").
        wires: for a dict `system`: ("a.output", "b.input") connections between them.
        signals: further output ports to log at the control log rate, under their names.
        tunables: numeric parameters offered as live-tuning sliders: name -> (value,
            setter(root_context, value)).
        set_initial_state: plants only: writes the (5N,) start state into the block's
            context (the root context for a dict `system`); default: SetContinuousState,
            when the system has exactly 5N continuous states.
        gain_scheduler: speed_loops only: the switching-gain scheduler that feeds the
            linear/angular_switching_gain inputs: a block name ("fuzzy") or a
            `BlockSpec` with its parameters.
        name: the name a block declares for itself (tables, folders, figures).
    """

    system: System | dict[str, System]
    kind: str | None = None
    ports: dict[str, str | tuple[str, ...]] = field(default_factory=dict)
    wires: tuple[tuple[str, str], ...] = ()
    signals: tuple[str, ...] = ()
    tunables: dict[str, tuple[float, Callable[[Context, float], None]]] = field(
        default_factory=dict
    )
    set_initial_state: Callable[[Context, Any], None] | None = None
    gain_scheduler: str | BlockSpec | None = None
    name: str | None = None


@dataclass
class SpeedLoopsConfig:
    """What a ``speed_loops`` block's config offers the paper's position loop ahead of it.

    The builder puts the position loop of Fig. 4 ahead of every speed_loops block; a
    block whose config dataclass derives from this one sets that loop's gain C1
    (``loop_gains[0]``) and its law (``position``, docs/equations.md "Three closed
    loops"). A config that does not derive from it gets the paper's C1 = 10 and the
    default `PositionLoopConfig` (docs/extending.md, "Speed loops behind the position
    loop").
    """

    # C = [C1, C2, C3]: outer (position), middle (linear speed) and inner (angular speed)
    # loop gains [1/s] (paper: C = [10, 10, 10]).
    loop_gains: list[float] = field(
        default_factory=lambda: [10.0, 10.0, 10.0], metadata=searchable(1.0, 100.0, log=True)
    )
    # The outer loop of Fig. 4 (kinematic sliding mode or Kanayama) ahead of the block.
    position: PositionLoopConfig = field(default_factory=PositionLoopConfig)

    def position_loop(self) -> tuple[float, PositionLoopConfig]:
        """C1 and the position-loop config the builder puts ahead of the block."""
        return float(self.loop_gains[0]), self.position


@dataclass(frozen=True)
class BlockSpec:
    """One block of a study: its name, its parameters and the label it is shown under.

    Written on the command line as a name (``fsmc``, ``./my_ctrl.py``) or a YAML flow
    mapping ``{name: fsmc, params: {loop_gains: [5, 5, 5]}, label: fsmc_c5}``
    (`formation_drake.registry.parse_block_spec`).

    Args:
        name: the block, as `formation_drake.registry.resolve` takes it.
        params: its parameters as YAML gives them (a nested mapping), checked against
            the block's config dataclass when applied.
        label: the name of its rows, folders, figures and legends (default: the
            block's name, made unique within a study).
        safety_filter: a controller's safety filter in a study item
            (``{name: fsmc, safety_filter: cbf}``): the filter's name, or a `BlockSpec` of
            it with its params; ``"none"`` removes the scenario's; None keeps it.
        config: the typed config instead of `params` (see the field's comment).
    """

    name: str
    params: dict = field(default_factory=dict, hash=False)
    label: str | None = None
    safety_filter: BlockSpec | None = None
    # The block's typed config (an instance of its config dataclass) where the code that
    # names the block already has it (a speed-loops block's gain scheduler): used as
    # is, instead of typing `params` again. Not part of a study's identity.
    config: Any = field(default=None, compare=False, hash=False, repr=False)


@dataclass(frozen=True)
class BlockInfo:
    """What `block` attaches to a factory: its kind, declared name and configuration.

    Args:
        kind, name, description: as given to `block`.
        params: the numeric defaults of the short form ``params={...}`` ({} otherwise).
        config: the block's config dataclass (for the short form, the one made for it).
        rank: a built-in's place in listings (None: not a built-in).
    """

    kind: str
    name: str | None
    params: Mapping[str, float]
    description: str = ""
    config: type | None = None
    rank: int | None = None


Factory = Callable[[BlockContext], Block]
BLOCK_ATTRIBUTE = "__formation_block__"


@dataclass
class NoParams:
    """The configuration of a block that declares no parameters."""


ShortParam = float | tuple


def short_param(key: str, value: ShortParam) -> tuple[float, SearchRange | None]:
    """One parameter of the short form: ``2.0`` (a default) or ``(2.0, 0.1, 10.0)`` /
    ``(2.0, 0.1, 10.0, "log")`` (a default and the range a tuner searches, linear or on
    a log scale; docs/tuning.md, "What is searched").

    Args:
        key: the parameter's name (for the error message).
        value: a number, or the tuple.

    Raises:
        ValueError: naming the parameter, for anything else (a bad tuple, low >= high).
    """
    form = "a number or (default, low, high[, 'log'])"
    if isinstance(value, tuple | list):
        items = list(value)
        scale = items.pop() if len(items) == 4 else "linear"
        if len(items) != 3 or scale not in ("log", "linear"):
            raise ValueError(f"block parameter {key!r}: expected {form}, got {value!r}")
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in items):
            raise ValueError(f"block parameter {key!r}: expected {form}, got {value!r}")
        default, low, high = (float(v) for v in items)
        try:
            return default, SearchRange(low, high, log=scale == "log")
        except ValueError as e:
            raise ValueError(f"block parameter {key!r}: {e}") from None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"block parameter {key!r}: expected {form}, got {value!r}")
    return float(value), None


def params_config(name: str, params: Mapping[str, ShortParam]) -> type:
    """A config dataclass of float fields with the defaults `params` (the short form);
    a ``(default, low, high[, "log"])`` value also declares its search range
    (`short_param`)."""
    fields = []
    for key, value in params.items():
        if not isinstance(key, str) or not key.isidentifier():
            raise ValueError(f"block parameter name {key!r} is not an identifier")
        default, search = short_param(key, value)
        metadata = {SEARCH_METADATA: search} if search is not None else {}
        fields.append((key, float, field(default=default, metadata=metadata)))
    class_name = re.sub(r"\W", "_", f"{name}_params") or "Params"
    return dataclasses.make_dataclass(class_name, fields)


def block(
    kind: str,
    name: str | None = None,
    params: Mapping[str, ShortParam] | None = None,
    description: str = "",
    config: type | None = None,
    rank: int | None = None,
) -> Callable[[Factory], Factory]:
    """Mark `factory(ctx) -> Block` as a block factory of `kind`.

    Args:
        kind: one of KINDS ("controller", "speed_loops", "gain_scheduler", "plant",
            "safety_filter").
        name: the block's name in tables and folders (default: the file's or function's).
        params: the short form: numeric parameters and their defaults (a config
            dataclass of float fields is made for them); a value ``(default, low,
            high)`` or ``(default, low, high, "log")`` also declares the range a tuner
            searches (`short_param`); not with `config`.
        description: one line for listings.
        config: the block's config dataclass (every field with a default); the
            scenario's ``controller.params`` (``plant.params``) updates it, checked
            against its field types; the factory reads it as ``ctx.config``.
        rank: a built-in's place in listings (formation_drake's own blocks, in the
            modules of controllers/, plants/, gain_schedulers/: the registry finds them
            by this mark; docs/extending.md, "A new built-in block"). None for your own.
    """
    if kind not in KINDS:
        raise ValueError(f"block kind {kind!r} unknown (known: {', '.join(KINDS)})")
    if params and config is not None:
        raise ValueError("block: give config= or params=, not both")
    if config is not None and not dataclasses.is_dataclass(config):
        raise ValueError(f"block: config must be a dataclass type, got {config!r}")

    def mark(factory: Factory) -> Factory:
        made = config
        if made is None:
            made = params_config(name or getattr(factory, "__name__", "block"), params or {})
        defaults = {k: short_param(k, v)[0] for k, v in (params or {}).items()}
        info = BlockInfo(kind, name, defaults, description, made, rank)
        setattr(factory, BLOCK_ATTRIBUTE, info)
        return factory

    return mark


def block_info(factory: object) -> BlockInfo | None:
    """The `BlockInfo` of a factory marked by `block`, else None."""
    info = getattr(factory, BLOCK_ATTRIBUTE, None)
    return info if isinstance(info, BlockInfo) else None


def check_ports(
    name: str,
    kind: str,
    num_robots: int,
    inputs: Mapping[str, Any],
    outputs: Mapping[str, Any],
    signals: tuple[str, ...] = (),
) -> None:
    """Check a block's ports against the contract of `kind`; UserError in one line.

    Args:
        name: the block's name; kind: its kind; num_robots: N.
        inputs, outputs: port name -> a Drake port (or a tuple of input ports).
        signals: extra output ports the block logs (any size, must exist, vector-valued).
    """
    ins, outs = CONTRACT[kind]
    for direction, have, specs, extra in (
        ("input", inputs, ins, ()),
        ("output", outputs, outs, signals),
    ):
        known = {p.name: p for p in specs}
        for port_name, port in have.items():
            if port_name not in known:
                if port_name in extra:
                    continue
                raise UserError(
                    f"block {name!r}: {direction} port {port_name!r} is not in the {kind} "
                    f"contract (known: {', '.join(known)})"
                    + ("; list it in Block.signals to log it" if direction == "output" else "")
                )
            spec = known[port_name]
            for p in port if isinstance(port, tuple) else (port,):
                _check_size(name, direction, port_name, p, spec, num_robots)
        for spec in specs:
            if spec.required and spec.name not in have:
                size = f"{spec.per_robot * num_robots}" if spec.per_robot else "abstract"
                raise UserError(
                    f"block {name!r}: missing required {direction} port {spec.name!r} "
                    f"(expected size {size})"
                )
    for sig in signals:
        if sig not in outputs:
            raise UserError(f"block {name!r}: signal {sig!r} is not one of its output ports")
    if kind == "speed_loops":
        if "wheel_torque" not in outputs and not (
            "torque_sum" in outputs and "torque_difference" in outputs
        ):
            raise UserError(
                f"block {name!r}: missing output port 'wheel_torque' (expected size "
                f"{2 * num_robots}), or both 'torque_sum' and 'torque_difference' "
                f"(expected size {num_robots} each)"
            )


def _check_size(
    name: str, direction: str, port_name: str, port: Any, spec: PortSpec, n: int
) -> None:
    from pydrake.systems.framework import PortDataType

    vector = port.get_data_type() == PortDataType.kVectorValued
    if spec.per_robot is None:
        if vector:
            raise UserError(
                f"block {name!r}: {direction} port {port_name!r} must be abstract-valued "
                f"(found a vector of size {port.size()})"
            )
        return
    expected = spec.per_robot * n
    if not vector:
        raise UserError(
            f"block {name!r}: {direction} port {port_name!r}: expected a vector of size "
            f"{expected}, found an abstract-valued port"
        )
    if port.size() != expected:
        raise UserError(
            f"block {name!r}: {direction} port {port_name!r}: expected size {expected} "
            f"({spec.per_robot} x N, N = {n}), found {port.size()}"
        )
