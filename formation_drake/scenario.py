"""Scenario dataclasses, YAML loading and validation with field names (docs/equations.md).

A scenario is a shipped name (``triangle_curve``) or a path to a YAML file. Files are
loaded with ``pydrake.common.yaml.yaml_load_typed`` into `Scenario`; before that, the raw
YAML is checked against the dataclass schema so an unknown or misspelled key, or a value
of the wrong type, is reported with its dotted path (``controller.rate_hz``).
"""

import copy
import dataclasses
import functools
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from formation_drake.blocks import BlockSpec
from formation_drake.configs import check_mapping, check_value, merge, set_path, text_field_paths
from formation_drake.errors import UserError
from formation_drake.formats.yaml_numbers import load_yaml
from formation_drake.laws.plant import RobotParams
from formation_drake.laws.position_loop import POSITION_LAWS, PositionLoopConfig

__all__ = ["POSITION_LAWS", "PositionLoopConfig"]  # re-exported: the position loop's config

SCENARIO_DIR = Path(__file__).parent / "scenarios"
# The scenario sections that name a block and hold its params as YAML gives them.
BLOCK_SECTIONS = ("controller", "plant", "safety_filter")
# A safety_filter name that means no filter (as an empty name or null does).
NO_SAFETY_FILTER = "none"
DETOURS = ("padded", "paper")


@dataclass
class LeaderConfig:
    """The virtual leader's motion (Fig. 3; docs/equations.md, "Virtual leader and formation")."""

    # Pose [x, y, theta] of the leader when tracking starts [m, m, rad].
    start: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # v_L: constant linear speed [m/s] (paper: 1).
    linear_speed: float = 1.0
    # w_L: constant angular speed [rad/s] (paper: 0 on the line, 0.6 on the curve).
    angular_speed: float = 0.0


@dataclass
class FormationConfig:
    """Slot layout in the leader frame (p forward, q left)."""

    # triangle | wedge | line | column | grid | circle | explicit.
    shape: str = "triangle"
    # N, the number of robots (ignored for "explicit": the number of slots).
    num_robots: int = 3
    # Distance between neighbouring slots [m].
    spacing: float = 1.0
    # For shape "explicit": the [p, q] pairs [m].
    slots: list[list[float]] = field(default_factory=list)


@dataclass
class InitialConfig:
    """Where the robots start (before allocation)."""

    # Explicit start poses, one [x, y, theta] per robot [m, m, rad]. Empty: each robot
    # starts at its slot (at the leader's start pose) shifted by `offset`.
    poses: list[list[float]] = field(default_factory=list)
    # Shift [dx, dy, dtheta] applied to every slot when `poses` is empty [m, m, rad].
    offset: list[float] = field(default_factory=lambda: [-0.3, 0.2, 0.0])
    # (The seeded start jitter is randomization.start_jitter.)


@dataclass
class AllocationConfig:
    """Target-point allocation and the initialization phase (Sec. 3.1, Eq. (1)-(3))."""

    # Off: robot i takes slot i and tracking starts at t = 0.
    enabled: bool = False
    # ranked (Murty k-best, scales) | enumerate (the paper's literal procedure, N <= 9).
    method: str = "ranked"
    # constant_speed (the paper) | synchronized (all arrive together, CAPT).
    timing: str = "constant_speed"
    # v of Eq. (3): the speed of the initialization paths [m/s] (paper: 2).
    speed: float = 2.0
    # Two robots closer than this at the same time collide [m].
    safety_distance: float = 0.3
    # (The obstacles are the world's: world.obstacles.)
    # Eq. (2) detours: padded (around influence radius + robot.footprint_radius +
    # obstacle_margin; a deviation, docs/allocation.md) | paper (Eq. (2) literally: around
    # the influence radius, so the robot's centre grazes the obstacle's edge).
    detour: str = "padded"
    # Clearance a padded detour keeps beyond the footprint, for the tracking error where
    # the path turns onto and off the semicircle [m].
    obstacle_margin: float = 0.3
    # Target points beyond the formation's slots [x, y] [m] (M >= N targets in all).
    extra_targets: list[list[float]] = field(default_factory=list)


@dataclass
class WorldConfig:
    """What the robots move among: the obstacles every part of a run sees (docs/safety.md).

    Allocation plans its Eq. (2) detours around them, the safety metrics measure the
    clearance to them, a safety filter keeps the robots out of them, and the figures and
    the replay draw them.
    """

    # Obstacles [x, y, influence_radius] [m] (paper: influence radius 0.04 m).
    obstacles: list[list[float]] = field(default_factory=list)


@dataclass
class ControllerConfig:
    """The controller block: which one, its parameters and its rate (docs/extending.md)."""

    # The controller block (formation_drake.registry): a built-in, fsmc (fuzzy SMC, the
    # paper) | smc (constant gain) | smc_sat (boundary layer) | fagntsmc (the paper's
    # comparison "F algorithm"); or an entry point name, package.module:factory,
    # path/to/file.py[:factory] (docs/extending.md).
    name: str = "fsmc"
    # The block's parameters, checked against its config dataclass (fsmc's loop_gains,
    # position, command_filter_hz, fuzzy; docs/controllers.md); unset fields keep the
    # block's defaults.
    params: dict = field(default_factory=dict)
    # Sample rate of every controller block [Hz].
    rate_hz: float = 1000.0


@dataclass
class PlantConfig:
    """The plant block: the robots the controller drives (docs/extending.md)."""

    # "wheeled" (the paper's robots, parameters in the top-level robot section) or any
    # plant block name (entry point, package.module:factory, path/to/file.py[:factory]).
    name: str = "wheeled"
    # The plant block's parameters, checked against its config dataclass.
    params: dict = field(default_factory=dict)


@dataclass
class SafetyFilterConfig:
    """The safety filter block between the controller and the plant (docs/safety.md).

    Absent, null or an empty name: no filter, the controller's torques go to the plant.
    """

    # The filter block (formation_drake.registry): the built-in cbf (barrier
    # certificates, docs/safety.md "Safety filter"); or an entry point name,
    # package.module:factory, path/to/file.py[:factory]. "" (or none): no filter.
    name: str = ""
    # The filter's parameters, checked against its config dataclass.
    params: dict = field(default_factory=dict)


@dataclass
class DisturbanceConfig:
    """Wheel disturbance torques (Sec. 4): d_R = sin t + cos t, d_L = sin t - cos t."""

    # Multiplies the paper's disturbance; 0 switches it off.
    scale: float = 1.0
    # Angular frequency of the sinusoids [rad/s] (paper: 1).
    frequency: float = 1.0
    # (The seeded random phase per robot is randomization.disturbance_phase.)


@dataclass
class EnvironmentConfig:
    """The "actual environment" of Table 3: noise, delay, torque limits."""

    # Std of white noise on the measured [x, y, theta, v, w] [m, m, rad, m/s, rad/s].
    sensor_noise: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0, 0.0])
    # Hold the wheel torque one extra control sample before it reaches the wheels.
    actuation_delay: bool = False
    # Per-wheel torque saturation |u| <= torque_limit [N m]; 0 = none.
    torque_limit: float = 0.0


@dataclass
class RandomizationConfig:
    """What a seed changes: the factors drawn from `simulation.seed` (docs/comparison.md).

    Seed k is one realisation of these factors, the same for every controller. The
    section is applied to every seeded run (each seed of `compare` and `sweep`, and
    `run --seed k`: the same realisation k in all three, since they set `enabled`), and
    to `run` without --seed only where the scenario file sets `enabled: true`. Not
    applied (the nominal run): the start poses as given, the paper's disturbance phases
    and, if environment.sensor_noise is on, the noise sequence of generator seed 0.
    The defaults randomise every factor, so that a study's seeds differ in all of them.
    """

    # Apply this section to the run. compare, sweep and run --seed set it; a scenario
    # file sets it to make its plain `run` the realisation simulation.seed.
    enabled: bool = False
    # Std of the Gaussian perturbation of every start pose [m, m, rad] (0: fixed start).
    start_jitter: list[float] = field(default_factory=lambda: [0.2, 0.2, 0.1])
    # Add one uniform phase in [0, 2 pi) per robot to both of its wheel disturbances.
    disturbance_phase: bool = True
    # Draw the sensor-noise sequence (environment.sensor_noise > 0) from the seed;
    # false: every seed sees the same sequence (that of generator seed 0).
    sensor_noise: bool = True


@dataclass
class SimulationConfig:
    """Integration, logging and visualisation."""

    # Simulated time [s].
    duration: float = 30.0
    # Seed of the run's random choices: which realisation of the `randomization`
    # section (start jitter, disturbance phases, sensor noise) the run is.
    seed: int = 0
    # Fixed-step integrator of the continuous plant (runge_kutta2 | runge_kutta3 | ...),
    # or fused_rk2: the wheeled plant becomes a discrete system that takes the same RK2
    # step itself once per control period (no continuous state for Drake to integrate;
    # agrees with runge_kutta2 at max_step = the control period to 1e-12). The large
    # scenarios (N > 30, docs/scaling.md) use it.
    integrator: str = "runge_kutta2"
    # Integrator step [s]; at most the control period (fused_rk2: equal to it).
    max_step: float = 0.001
    # Period of the state/reference/command logs [s].
    log_period: float = 0.01
    # Period of the torque, gain and sliding-variable logs [s] (chattering metrics
    # need the control rate; large formations may log slower).
    control_log_period: float = 0.001
    # Meshcat publish period [s]; a multiple of the control period adds no steps.
    meshcat_period: float = 0.04
    # After the results are written, `run` keeps Meshcat showing the recording for at
    # most this long [s] (until Enter or Ctrl-C), when stdin is a terminal; 0 = exit.
    meshcat_wait: float = 600.0
    # A robot whose |v| exceeds this [m/s] (or any non-finite state) stops the run.
    divergence_speed: float = 50.0


@dataclass
class MetricsConfig:
    """How the indices of Table 2 and Fig. 8-11 are computed (docs/equations.md, "Metrics")."""

    # Seconds after the start of tracking that the averages skip (0: whole phase).
    skip_transient: float = 0.0
    # The "steady" means are also reported from this many seconds after the tracking
    # start (the paper's claims: linear speed settled within 5 s, angular within 1 s).
    steady_after: float = 5.0
    # A velocity error is settled once it stays below this band [m/s, rad/s].
    settle_band: list[float] = field(default_factory=lambda: [0.02, 0.05])
    # Chattering: share of torque energy above this frequency [Hz].
    chatter_cutoff_hz: float = 5.0


@dataclass
class Scenario:
    """One experiment: robots, formation, leader, controller, disturbances, simulation."""

    name: str = "unnamed"
    description: str = ""
    robot: RobotParams = field(default_factory=RobotParams)
    world: WorldConfig = field(default_factory=WorldConfig)
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    allocation: AllocationConfig = field(default_factory=AllocationConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    safety_filter: SafetyFilterConfig = field(default_factory=SafetyFilterConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)

    def obstacle_ring_margin(self) -> float | None:
        """Margin of the ring around each obstacle in the replay [m]: the robot's footprint
        radius when the scenario has one (None: the visualizer's default footprint)."""
        r = getattr(self.robot, "footprint_radius", None)
        return None if r is None else float(r)


# Fields that moved: a scenario or --set naming the old key (or a key inside it) gets an
# error that says where it went.
MOVED_FIELDS = {
    "initial.jitter": "randomization.start_jitter",
    "disturbance.random_phase": "randomization.disturbance_phase",
    # The built-in controllers' settings live in their own config types (controller.params).
    "controller.loop_gains": "controller.params.loop_gains",
    "controller.position": "controller.params.position",
    "controller.constant_gain": "controller.params.constant_gain",
    "controller.boundary_layer": "controller.params.boundary_layer",
    "controller.command_filter_hz": "controller.params.command_filter_hz",
    "controller.fuzzy": "controller.params.fuzzy",
    "controller.fagntsmc": "controller.params.fagntsmc",
    # The obstacles belong to the whole run, not to the allocation alone.
    "allocation.obstacles": "world.obstacles",
}
_MOVED_WHY = {
    "randomization": "applied to seeded runs; docs/comparison.md",
    "controller": "a setting of the block controller.name; docs/extending.md",
    "world": "allocation, safety metrics, safety filter and figures all see them; docs/safety.md",
}


def moved_field_message(dotted: str) -> str | None:
    """ "<old>: moved to <new> ..." for a field of `MOVED_FIELDS` or one inside it, else None."""
    for old, new in MOVED_FIELDS.items():
        if dotted == old or dotted.startswith(old + "."):
            where = new + dotted[len(old) :]
            why = _MOVED_WHY[new.split(".")[0]]
            return f"{dotted}: moved to {where} ({why})"
    return None


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped in formation_drake/scenarios/."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _check_value(value: object, tp: object, path: str) -> None:
    """Check raw YAML `value` against type `tp`; raise UserError naming `path`."""
    check_value(value, tp, path, moved_field_message)


def _check_mapping(data: dict, schema: type, path: str) -> None:
    check_mapping(data, schema, path, moved_field_message)


def resolve_scenario_path(name_or_path: str) -> Path:
    """A shipped scenario name or a YAML path -> the file; UserError if neither exists."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        if not candidate.is_file():
            raise UserError(f"scenario: no such file {name_or_path!r}")
        return candidate
    shipped = SCENARIO_DIR / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    raise UserError(
        f"scenario: unknown scenario {name_or_path!r}; shipped: {', '.join(shipped_scenarios())}"
        " (or give a path to a .yaml file)"
    )


def load_scenario_text(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario YAML text; UserError names the bad field.

    Numbers as people write them (``1e12``) are numbers, the text fields keep their text
    (`formation_drake.formats.yaml_numbers`); pydrake's ``yaml_load_typed`` reads the same values.
    """
    try:
        raw = load_yaml(text, _text_fields())
    except yaml.YAMLError as e:
        raise UserError(f"{source}: not valid YAML: {str(e).splitlines()[0]}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise UserError(f"{source}: a scenario must be a YAML mapping of fields")
    if "safety_filter" in raw and raw["safety_filter"] is None:
        del raw["safety_filter"]  # null: no filter
        text = yaml.safe_dump(raw, sort_keys=False)
    _check_mapping(raw, Scenario, "")
    # A block's params are checked against the block's own config type (validate_scenario),
    # not the scenario's schema: they are kept as YAML gives them.
    params = {}
    for group in BLOCK_SECTIONS:
        section = raw.get(group)
        if isinstance(section, dict) and "params" in section:
            section = dict(section)
            params[group] = section.pop("params") or {}
            raw[group] = section
    try:
        data = text if not params else yaml.safe_dump(raw, sort_keys=False)
        scenario = yaml_load_typed(schema=Scenario, data=data, defaults=Scenario())
    except (RuntimeError, ValueError, TypeError) as e:  # schema check should prevent these
        raise UserError(f"{source}: {e}") from None
    for group, value in params.items():
        getattr(scenario, group).params = value
    validate_scenario(scenario)
    return scenario


@functools.cache
def _text_fields() -> frozenset[str]:
    """The scenario's text fields by dotted path (name, controller.name, ...)."""
    return text_field_paths(Scenario)


def load_scenario(name_or_path: str) -> Scenario:
    """Load a shipped scenario by name or a YAML file by path (README, "The verbs")."""
    path = resolve_scenario_path(name_or_path)
    scenario = load_scenario_text(path.read_text(), source=str(path))
    if scenario.name == "unnamed":
        scenario.name = path.stem
    return scenario


def _require(cond: bool, message: str) -> None:
    if not cond:
        raise UserError(message)


def _require_len(values: list, n: int, path: str) -> None:
    _require(len(values) == n, f"{path}: expected {n} values, got {len(values)}")


def validate_scenario(s: Scenario) -> None:
    """Semantic checks beyond types: positivity, lengths, names, the blocks' params."""
    from formation_drake.laws.plant import validate_robot_params

    validate_robot_params(s.robot, "robot")
    _require_len(s.leader.start, 3, "leader.start")
    _require(s.formation.num_robots >= 1, "formation.num_robots: must be at least 1")
    _require(s.formation.spacing > 0, "formation.spacing: must be positive")
    for i, pose in enumerate(s.initial.poses):
        _require_len(pose, 3, f"initial.poses[{i}]")
    _require_len(s.initial.offset, 3, "initial.offset")
    a = s.allocation
    _require(a.method in ("ranked", "enumerate"), f"allocation.method: unknown {a.method!r}")
    _require(
        a.timing in ("constant_speed", "synchronized"), f"allocation.timing: unknown {a.timing!r}"
    )
    _require(a.speed > 0, f"allocation.speed: must be positive, got {a.speed}")
    _require(a.safety_distance >= 0, "allocation.safety_distance: must be >= 0")
    for i, ob in enumerate(s.world.obstacles):
        _require(
            len(ob) == 3,
            f"world.obstacles[{i}]: expected [x, y, influence_radius], got {len(ob)} values",
        )
        _require(
            ob[2] > 0,
            f"world.obstacles[{i}]: influence radius must be positive, got {ob[2]:g}",
        )
    _require(
        a.detour in DETOURS,
        f"allocation.detour: unknown {a.detour!r} (known: {', '.join(DETOURS)})",
    )
    _require(a.obstacle_margin >= 0, "allocation.obstacle_margin: must be >= 0")
    for i, tg in enumerate(a.extra_targets):
        _require_len(tg, 2, f"allocation.extra_targets[{i}]")
    c = s.controller
    # Resolving a name finds (imports) the block and checks its params against its config
    # type; its ports are checked by the builder, which calls its factory.
    block_settings(s, "controller")
    block_settings(s, "plant")
    if s.safety_filter.name:
        block_settings(s, "safety_filter")
    else:
        _require(not s.safety_filter.params, "safety_filter.params: given without a name")
    _require(c.rate_hz > 0, f"controller.rate_hz: must be positive, got {c.rate_hz}")
    _require(s.disturbance.scale >= 0, "disturbance.scale: must be >= 0")
    e = s.environment
    _require_len(e.sensor_noise, 5, "environment.sensor_noise")
    _require(min(e.sensor_noise) >= 0, "environment.sensor_noise: std must be >= 0")
    _require(e.torque_limit >= 0, "environment.torque_limit: must be >= 0 (0 = none)")
    r = s.randomization
    _require_len(r.start_jitter, 3, "randomization.start_jitter")
    _require(
        min(r.start_jitter) >= 0, "randomization.start_jitter: standard deviations must be >= 0"
    )
    m = s.simulation
    _require(m.duration > 0, f"simulation.duration: must be positive, got {m.duration}")
    _require(m.seed >= 0, "simulation.seed: must be >= 0")
    period = 1.0 / c.rate_hz
    _require(
        0 < m.max_step <= period * (1 + 1e-9),
        f"simulation.max_step: must be in (0, control period {period:g} s], got {m.max_step}",
    )
    _require(
        m.integrator != "fused_rk2" or abs(m.max_step - period) <= 1e-9 * period,
        f"simulation.max_step: fused_rk2 steps once per control period ({period:g} s), "
        f"got {m.max_step}",
    )
    _require(m.log_period > 0, "simulation.log_period: must be positive")
    _require(m.control_log_period > 0, "simulation.control_log_period: must be positive")
    _require(m.meshcat_period > 0, "simulation.meshcat_period: must be positive")
    _require(m.meshcat_wait >= 0, "simulation.meshcat_wait: must be >= 0 s (0 = do not wait)")
    _require(m.divergence_speed > 0, "simulation.divergence_speed: must be positive")
    _require_len(s.metrics.settle_band, 2, "metrics.settle_band")
    _require(s.metrics.skip_transient >= 0, "metrics.skip_transient: must be >= 0")
    _require(s.metrics.steady_after >= 0, "metrics.steady_after: must be >= 0")


def block_settings(s: Scenario, group: str) -> object:
    """The config of the scenario's controller (or plant) block: its params, checked.

    Args:
        s: the scenario.
        group: "controller", "plant" or "safety_filter".

    Raises:
        UserError: naming ``controller.name`` or ``controller.params.<field>``.
    """
    from formation_drake.registry import block_config, resolve_option

    section = getattr(s, group)
    entry = resolve_option(f"{group}.name", group, section.name)
    return block_config(entry, section.params, f"{group}.params")


def same_block(group: str, a: str, b: str) -> bool:
    """Whether the names `a` and `b` resolve to the same block (a file by its path)."""
    from formation_drake.registry import resolve

    if a == b:
        return True
    try:
        return resolve(group, a).spec == resolve(group, b).spec
    except UserError:
        return False


def apply_block_spec(scenario: Scenario, group: str, spec: BlockSpec) -> None:
    """Make `spec` the scenario's controller (or plant): its name and its params.

    The params a scenario gives belong to its block: when `spec` names the same block
    they are updated by ``spec.params``, otherwise the block starts from its defaults
    and ``spec.params``. The result is checked against the block's config type.

    Args:
        scenario: changed in place.
        group: "controller" or "plant".
        spec: the block, its params (as YAML gives them) and label (not used here).

    Raises:
        UserError: naming ``controller.name`` or ``controller.params.<field>``.
    """
    section = getattr(scenario, group)
    if group == "safety_filter" and spec.name == NO_SAFETY_FILTER:
        section.name, section.params = "", {}
        return
    base = section.params if same_block(group, section.name, spec.name) else {}
    section.name = spec.name
    section.params = merge(copy.deepcopy(base), copy.deepcopy(dict(spec.params)))
    block_settings(scenario, group)


def apply_override(s: Scenario, dotted: str, value: str) -> None:
    """Set a scenario field by dotted path from a string (``controller.rate_hz=500``).

    The value is parsed as YAML, type-checked against the field, then the whole scenario is
    re-validated by the caller. Used by ``--duration``-style options and by ``sweep``.
    Setting ``controller.name`` (``plant.name``) to another block clears its params:
    they belong to the block that was named.
    """
    moved = moved_field_message(dotted)
    if moved:
        raise UserError(moved)
    parts = dotted.split(".")
    obj: object = s
    if dotted in tuple(f"{g}.name" for g in BLOCK_SECTIONS):
        # Another block starts from its own defaults: the params belong to the old one.
        section = getattr(s, parts[0])
        try:
            name = load_yaml(value, ("",))
        except yaml.YAMLError:
            raise UserError(f"{dotted}: cannot parse value {value!r}") from None
        if parts[0] == "safety_filter" and name in (None, NO_SAFETY_FILTER):
            section.name, section.params = "", {}
            return
        _check_value(name, str, dotted)
        if not section.name or not same_block(parts[0], section.name, name):
            section.params = {}
        section.name = name
        return
    if len(parts) >= 3 and parts[0] in BLOCK_SECTIONS and parts[1] == "params":
        # A block's parameters are kept as YAML gives them, at any depth
        # (controller.params.fuzzy.linear.q_max); validate_scenario checks them against
        # the block's config type.
        try:
            parsed = load_yaml(value)
        except yaml.YAMLError:
            raise UserError(f"{dotted}: cannot parse value {value!r}") from None
        section = getattr(s, parts[0])
        section.params = copy.deepcopy(section.params)
        set_path(section.params, parts[2:], parsed)
        return
    for i, part in enumerate(parts[:-1]):
        if not dataclasses.is_dataclass(obj) or not hasattr(obj, part):
            raise UserError(f"{'.'.join(parts[: i + 1])}: unknown scenario field")
        obj = getattr(obj, part)
    last = parts[-1]
    if not dataclasses.is_dataclass(obj) or last not in typing.get_type_hints(type(obj)):
        raise UserError(f"{dotted}: unknown scenario field")
    tp = typing.get_type_hints(type(obj))[last]
    try:
        parsed = load_yaml(value, ("",) if tp in (str, str | None) else ())
    except yaml.YAMLError:
        raise UserError(f"{dotted}: cannot parse value {value!r}") from None
    if tp is float and isinstance(parsed, int) and not isinstance(parsed, bool):
        parsed = float(parsed)
    if dataclasses.is_dataclass(tp):
        raise UserError(f"{dotted}: is a group of fields; set one of its fields instead")
    _check_value(parsed, tp, dotted)
    if typing.get_origin(tp) is list:
        parsed = _coerce_floats(parsed, tp)
    setattr(obj, last, parsed)


def _coerce_floats(value: object, tp: object) -> object:
    if typing.get_origin(tp) is list:
        (item_tp,) = typing.get_args(tp)
        return [_coerce_floats(v, item_tp) for v in value]  # type: ignore[union-attr]
    if tp is float:
        return float(value)  # type: ignore[arg-type]
    return value
