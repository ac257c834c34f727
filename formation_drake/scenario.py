"""Scenario dataclasses, YAML loading and validation with field names (SPEC sections 1, 10).

A scenario is a shipped name (``triangle_curve``) or a path to a YAML file. Files are
loaded with ``pydrake.common.yaml.yaml_load_typed`` into `Scenario`; before that, the raw
YAML is checked against the dataclass schema so an unknown or misspelled key, or a value
of the wrong type, is reported with its dotted path (``controller.rate_hz``).
"""

import dataclasses
import difflib
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from formation_drake.errors import UserError
from formation_drake.laws.fagntsmc import FagntsmcConfig
from formation_drake.laws.fuzzy import FuzzyGainConfig
from formation_drake.laws.plant import RobotParams

SCENARIO_DIR = Path(__file__).parent / "scenarios"
POSITION_LAWS = ("smc", "kanayama")
DETOURS = ("padded", "paper")


@dataclass
class LeaderConfig:
    """The virtual leader's motion (Fig. 3; SPEC section 4)."""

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
    # Obstacles [x, y, influence_radius] [m] (paper: influence radius 0.04 m).
    obstacles: list[list[float]] = field(default_factory=list)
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
class PositionLoopConfig:
    """Outer loop (Fig. 4): kinematic sliding mode or Kanayama law (SPEC section 5)."""

    # smc: s1 = e_x, s2 = e_th + atan(k_y v_d e_y), s' = -C1 s - eps sat(s/phi); kanayama.
    law: str = "smc"
    # k_y of s2: the lateral error decays at about k_y v_d^2 per second on s2 = 0 [1/m]
    # (Yang & Kim's original form is k_y = 1).
    lateral_gain: float = 4.0
    # eps1 of the reaching law for [s1, s2].
    eps: list[float] = field(default_factory=lambda: [0.05, 0.05])
    # phi1, the boundary layer of sat(s/phi) for [s1, s2].
    phi: list[float] = field(default_factory=lambda: [0.05, 0.05])
    # Kanayama gains [K_x, K_y, K_theta] [1/s, 1/m^2, 1/m].
    kanayama_gains: list[float] = field(default_factory=lambda: [3.0, 25.0, 10.0])
    # Commands are clipped to |v_c| <= max_speed and |w_c| <= max_yaw_rate.
    max_speed: float = 3.0
    max_yaw_rate: float = 6.0
    # Guard of the w_c denominator 1 + e_x v_d / (1 + (v_d e_y)^2).
    min_denominator: float = 0.2


@dataclass
class ControllerConfig:
    """The three closed loops and the switching gain (Fig. 4, 6; Eq. (13)-(16))."""

    # The controller block (formation_drake.registry): a built-in, fsmc (fuzzy SMC, the
    # paper) | smc (constant gain) | smc_sat (boundary layer) | fagntsmc (the paper's
    # comparison "F algorithm"); or an entry point name, package.module:factory,
    # path/to/file.py[:factory] (docs/extending.md).
    name: str = "fsmc"
    # Numeric parameters passed to the block's factory (the built-ins take none: they
    # read the fields below).
    params: dict[str, float] = field(default_factory=dict)
    # Sample rate of every controller block [Hz].
    rate_hz: float = 1000.0
    # C = [C1, C2, C3]: outer, middle (linear speed) and inner (angular speed) loop gains
    # (paper: C = [10, 10, 10]).
    loop_gains: list[float] = field(default_factory=lambda: [10.0, 10.0, 10.0])
    position: PositionLoopConfig = field(default_factory=PositionLoopConfig)
    # Constant switching gains [q_v, q_w] of smc and smc_sat; empty: the fuzzy q_max of
    # each channel (the worst-case gain the fuzzy rules may reach; docs/controllers.md).
    constant_gain: list[float] = field(default_factory=list)
    # Boundary layers [phi_v, phi_w] of smc_sat [m/s, rad/s].
    boundary_layer: list[float] = field(default_factory=lambda: [0.02, 0.05])
    # Cut-off of the first-order filter on the backward-differenced command rate
    # v_c', w_c' [Hz]; 0 = plain backward difference.
    command_filter_hz: float = 0.0
    fuzzy: FuzzyGainConfig = field(default_factory=FuzzyGainConfig)
    fagntsmc: FagntsmcConfig = field(default_factory=FagntsmcConfig)


@dataclass
class PlantConfig:
    """The plant block: the robots the controller drives (docs/extending.md)."""

    # "wheeled" (the paper's robots, parameters in the robot section) or any plant block
    # name (entry point, package.module:factory, path/to/file.py[:factory]).
    name: str = "wheeled"
    # Numeric parameters passed to the plant block's factory.
    params: dict[str, float] = field(default_factory=dict)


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
    The defaults are what `compare` applied before this section existed.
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
    """How the indices of Table 2 and Fig. 8-11 are computed (SPEC section 9)."""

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
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    allocation: AllocationConfig = field(default_factory=AllocationConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)


# Fields that moved into the `randomization` section: a scenario or --set naming the old
# key gets an error that says where it went.
MOVED_FIELDS = {
    "initial.jitter": "randomization.start_jitter",
    "disturbance.random_phase": "randomization.disturbance_phase",
}


def moved_field_message(dotted: str) -> str | None:
    """ "<old>: moved to <new> ..." for a field of `MOVED_FIELDS`, else None."""
    new = MOVED_FIELDS.get(dotted)
    if new is None:
        return None
    return f"{dotted}: moved to {new} (applied to seeded runs; docs/comparison.md)"


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped in formation_drake/scenarios/."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _type_name(tp: object) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_value(value: object, tp: object, path: str) -> None:
    """Check raw YAML `value` against type `tp`; raise UserError naming `path`."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise UserError(f"{path}: expected a mapping of {_type_name(tp)} fields")
        _check_mapping(value, tp, path)
    elif origin is list:
        if not isinstance(value, list):
            raise UserError(f"{path}: expected a list, got {value!r}")
        (item_tp,) = typing.get_args(tp)
        for i, item in enumerate(value):
            _check_value(item, item_tp, f"{path}[{i}]")
    elif origin is dict:
        if not isinstance(value, dict):
            raise UserError(f"{path}: expected a mapping of names to values, got {value!r}")
        _, item_tp = typing.get_args(tp)
        for key, item in value.items():
            if not isinstance(key, str):
                raise UserError(f"{path}: keys must be names, got {key!r}")
            _check_value(item, item_tp, f"{path}.{key}")
    elif tp is bool:
        if not isinstance(value, bool):
            raise UserError(f"{path}: expected true or false, got {value!r}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{path}: expected an integer, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise UserError(f"{path}: must be a finite number, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            raise UserError(f"{path}: expected a string, got {value!r}")


def _check_mapping(data: dict, schema: type, path: str) -> None:
    hints = typing.get_type_hints(schema)
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in hints:
            moved = moved_field_message(where)
            if moved:
                raise UserError(moved)
            close = difflib.get_close_matches(str(key), list(hints), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise UserError(f"{where}: unknown key{hint}; known keys: {', '.join(sorted(hints))}")
        _check_value(value, hints[key], where)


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
    """Parse and validate scenario YAML text; UserError names the bad field."""
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise UserError(f"{source}: not valid YAML: {str(e).splitlines()[0]}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise UserError(f"{source}: a scenario must be a YAML mapping of fields")
    _check_mapping(raw, Scenario, "")
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text, defaults=Scenario())
    except (RuntimeError, ValueError, TypeError) as e:  # schema check should prevent these
        raise UserError(f"{source}: {e}") from None
    validate_scenario(scenario)
    return scenario


def load_scenario(name_or_path: str) -> Scenario:
    """Load a shipped scenario by name or a YAML file by path (SPEC section 1)."""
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
    """Semantic checks beyond types: positivity, lengths, names (SPEC section 10)."""
    from formation_drake.laws.fagntsmc import validate_gains
    from formation_drake.laws.fuzzy import validate_config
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
    for i, ob in enumerate(a.obstacles):
        _require(
            len(ob) == 3,
            f"allocation.obstacles[{i}]: expected [x, y, influence_radius], got {len(ob)} values",
        )
        _require(
            ob[2] > 0,
            f"allocation.obstacles[{i}]: influence radius must be positive, got {ob[2]:g}",
        )
    _require(
        a.detour in DETOURS,
        f"allocation.detour: unknown {a.detour!r} (known: {', '.join(DETOURS)})",
    )
    _require(a.obstacle_margin >= 0, "allocation.obstacle_margin: must be >= 0")
    for i, tg in enumerate(a.extra_targets):
        _require_len(tg, 2, f"allocation.extra_targets[{i}]")
    c = s.controller
    # Resolving a name finds (imports) the block; its params and ports are checked by the
    # builder, which calls its factory.
    from formation_drake.registry import resolve_option

    resolve_option("controller.name", "controller", c.name)
    resolve_option("plant.name", "plant", s.plant.name)
    _require(c.rate_hz > 0, f"controller.rate_hz: must be positive, got {c.rate_hz}")
    _require_len(c.loop_gains, 3, "controller.loop_gains")
    _require(min(c.loop_gains) > 0, "controller.loop_gains: gains must be positive")
    pl = c.position
    _require(
        pl.law in POSITION_LAWS,
        f"controller.position.law: unknown {pl.law!r} (known: {', '.join(POSITION_LAWS)})",
    )
    _require_len(pl.eps, 2, "controller.position.eps")
    _require_len(pl.phi, 2, "controller.position.phi")
    _require(min(pl.phi) > 0, "controller.position.phi: boundary layers must be positive")
    _require_len(pl.kanayama_gains, 3, "controller.position.kanayama_gains")
    _require(pl.lateral_gain > 0, "controller.position.lateral_gain: must be positive")
    _require(pl.max_speed > 0, "controller.position.max_speed: must be positive")
    _require(pl.max_yaw_rate > 0, "controller.position.max_yaw_rate: must be positive")
    _require(pl.min_denominator > 0, "controller.position.min_denominator: must be positive")
    if c.constant_gain:
        _require_len(c.constant_gain, 2, "controller.constant_gain")
        _require(min(c.constant_gain) >= 0, "controller.constant_gain: must be >= 0")
    _require_len(c.boundary_layer, 2, "controller.boundary_layer")
    _require(min(c.boundary_layer) > 0, "controller.boundary_layer: must be positive")
    _require(c.command_filter_hz >= 0, "controller.command_filter_hz: must be >= 0")
    validate_config(c.fuzzy, prefix="controller.fuzzy")
    validate_gains(c.fagntsmc.linear, prefix="controller.fagntsmc.linear")
    validate_gains(c.fagntsmc.angular, prefix="controller.fagntsmc.angular")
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


def apply_override(s: Scenario, dotted: str, value: str) -> None:
    """Set a scenario field by dotted path from a string (``controller.rate_hz=500``).

    The value is parsed as YAML, type-checked against the field, then the whole scenario is
    re-validated by the caller. Used by ``--duration``-style options and by ``sweep``.
    """
    moved = moved_field_message(dotted)
    if moved:
        raise UserError(moved)
    parts = dotted.split(".")
    obj: object = s
    if len(parts) == 3 and parts[0] in ("controller", "plant") and parts[1] == "params":
        # A block's parameters are a free mapping; the block's factory checks the names.
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError:
            raise UserError(f"{dotted}: cannot parse value {value!r}") from None
        _check_value(parsed, float, dotted)
        getattr(s, parts[0]).params[parts[2]] = float(parsed)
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
        parsed = yaml.safe_load(value)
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
