"""policy: a user's Python policy (observation -> action) as a controller block.

    python -m formation_drake.run triangle_line --controller \\
        '{name: policy, params: {callable: my_policies:track, rate_hz: 50}}'

The block samples the policy every 1/rate_hz seconds on the control ticks and holds its
action in between (docs/learning.md, "The policy block"). The observation is computed by
the same code as the environments' (`formation_drake.laws.observation`), so a policy
trained in `formation_drake.envs` enters run, compare, sweep and tune like fsmc. With
``action: velocity`` (the default) the action [v_c, w_c] per robot feeds the paper's speed
loops (``speed_loops``, default fsmc with its fuzzy gain scheduler) in place of the
position loop; with ``action: torque`` it is [u_R, u_L] per robot into the plant.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.primitives import Multiplexer

from formation_drake.atomic_io import atomic_path
from formation_drake.blocks import Block, BlockContext, BlockSpec, SpeedLoopsConfig, block
from formation_drake.errors import UserError
from formation_drake.kernels.position_loop import (
    LAW_KANAYAMA,
    LAW_SMC,
    params_vector,
    position_commands_step,
)
from formation_drake.laws.observation import ObservationConfig, features_per_robot
from formation_drake.laws.position_loop import PositionLoopConfig
from formation_drake.registry import make_block, resolve_block, resolve_option
from formation_drake.systems.policy_sampler import ACTION_MODES, PolicyObservation, PolicySampler
from formation_drake.systems.wheel_torque_mix import (
    DENSE_MIX_MAX_ROBOTS,
    WheelTorqueMix,
    make_dense_mix,
)

# `callable` of the block the environments build: the action is the diagram's input port.
ACTION_PORT = "@action_port"
# Names of the block's own systems in the diagram.
OBSERVATION_SYSTEM = "policy_observation"
SAMPLER_SYSTEM = "policy"


@dataclass
class PolicyConfig:
    """policy: the callable, its rate, its action and what it observes."""

    # The policy: 'package.module:attr', 'path/to/file.py:attr' or 'path/to/file.py'
    # (attr 'policy'): a callable observation (N d,) -> action (2N,) or (N, 2).
    callable: str = ""
    # If set, `callable` names a factory called once as factory(load) that returns the
    # policy (a trained model's file, e.g. the .npz of `linear_policy`).
    load: str = ""
    # The policy's rate [Hz]; controller.rate_hz must be a whole multiple of it.
    rate_hz: float = 50.0
    # 'velocity': [v_c, w_c] per robot into the speed loops; 'torque': [u_R, u_L] per robot.
    action: str = "velocity"
    # The speed_loops block behind a velocity policy, with its defaults (fsmc: the paper's).
    speed_loops: str = "fsmc"
    # Bound of each wheel torque of a torque policy [N m]; environment.torque_limit wins.
    max_torque: float = 100.0
    # Clip the policy's action into the action space (otherwise one outside is an error).
    clip: bool = False
    # What the policy observes (docs/learning.md, "Observation").
    observation: ObservationConfig = field(default_factory=ObservationConfig)

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        if not self.callable.strip():
            raise UserError(
                f"{prefix}.callable: name the policy as 'package.module:attr' or "
                "'path/to/file.py[:attr]' (docs/learning.md)"
            )
        if not self.rate_hz > 0:
            raise UserError(f"{prefix}.rate_hz: must be positive, got {self.rate_hz}")
        if self.action not in ACTION_MODES:
            raise UserError(
                f"{prefix}.action: unknown {self.action!r} (known: {', '.join(ACTION_MODES)})"
            )
        if not self.max_torque > 0:
            raise UserError(f"{prefix}.max_torque: must be positive, got {self.max_torque}")
        self.observation.validate(f"{prefix}.observation")


def policy_every(rate_hz: float, control_rate_hz: float, field_name: str) -> int:
    """k = control rate / policy rate, a whole number; UserError naming `field_name`."""
    ratio = control_rate_hz / rate_hz
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > 1e-9 * ratio:
        raise UserError(
            f"{field_name}: {rate_hz:g} Hz does not divide the control rate "
            f"controller.rate_hz = {control_rate_hz:g} Hz (the policy acts every k-th "
            "control tick, k a whole number)"
        )
    return k


def speed_bounds(speed_loops_config: object) -> tuple[float, float]:
    """(max |v_c|, max |w_c|): the position loop's clipping bounds of the speed loops'
    config (`PositionLoopConfig` defaults when it has none)."""
    position = (
        speed_loops_config.position
        if isinstance(speed_loops_config, SpeedLoopsConfig)
        else PositionLoopConfig()
    )
    return float(position.max_speed), float(position.max_yaw_rate)


def action_bounds(
    mode: str, num_robots: int, speed: tuple[float, float], torque: float
) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), each (2N,), robot-major: [+-v_max, +-w_max] or [+-u_max, +-u_max]."""
    per = np.array(speed if mode == "velocity" else (torque, torque), dtype=float)
    high = np.tile(per, num_robots)
    return -high, high


def torque_bound(config: PolicyConfig, scenario: object) -> float:
    """The wheel-torque bound of a torque policy: environment.torque_limit, or max_torque."""
    limit = float(scenario.environment.torque_limit)
    return limit if limit > 0 else float(config.max_torque)


_file_policies: dict[str, object] = {}


def load_callable(spec: str, field_name: str) -> Callable:
    """The object `spec` names: 'module:attr', 'file.py:attr' or 'file.py' (attr policy).

    Raises:
        UserError: one line naming `field_name`: no such module, file or attribute, an
            import that raised, or an attribute that is not callable.
    """
    spec = spec.strip()
    head, _, attr = spec.rpartition(":") if ":" in spec else (spec, "", "")
    if spec.endswith(".py"):
        head, attr = spec, ""
    try:
        if head.endswith(".py"):
            path = Path(head).expanduser().resolve()
            if not path.is_file():
                raise UserError(f"{field_name}: no such file {str(path)!r}")
            module = _file_policies.get(str(path))
            if module is None:
                name = f"formation_drake_policy_{abs(hash(str(path)))}"
                module_spec = importlib.util.spec_from_file_location(name, path)
                module = importlib.util.module_from_spec(module_spec)
                sys.modules[name] = module
                module_spec.loader.exec_module(module)
                _file_policies[str(path)] = module
            attr = attr or "policy"
        elif attr:
            module = importlib.import_module(head)
        else:
            raise UserError(
                f"{field_name}: {spec!r}: expected 'package.module:attr' or "
                "'path/to/file.py[:attr]'"
            )
    except UserError:
        raise
    except Exception as e:
        text = " ".join(str(e).split())
        raise UserError(
            f"{field_name}: importing {head!r} raised {type(e).__name__}: {text}"
        ) from None
    obj = getattr(module, attr, None)
    if not callable(obj):
        raise UserError(f"{field_name}: {head!r} has no callable {attr!r}")
    return obj


def make_policy(config: PolicyConfig, field_prefix: str) -> Callable:
    """The policy callable of `config`: the named callable, or factory(load)."""
    obj = load_callable(config.callable, f"{field_prefix}.callable")
    if not config.load:
        return obj
    try:
        made = obj(config.load)
    except Exception as e:
        text = " ".join(str(e).split())
        raise UserError(
            f"{field_prefix}.load: {config.callable}({config.load!r}) raised "
            f"{type(e).__name__}: {text}"
        ) from None
    if not callable(made):
        raise UserError(
            f"{field_prefix}.load: {config.callable}({config.load!r}) returned "
            f"{type(made).__name__}, expected a callable policy"
        )
    return made


def action_checker(
    name: str, num_robots: int, bounds: tuple[np.ndarray, np.ndarray], clip: bool
) -> Callable[[object, float], np.ndarray]:
    """check(raw, t) -> the (2N,) action; UserError naming `name` for a wrong shape, a
    non-finite value or (without `clip`) a value outside `bounds`."""
    n = num_robots
    low, high = bounds

    def check(raw: object, t: float) -> np.ndarray:
        try:
            a = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise UserError(
                f"{name}: returned {type(raw).__name__} at t = {t:.3f} s, expected "
                f"{2 * n} numbers (2 per robot)"
            ) from None
        if a.shape not in ((2 * n,), (n, 2)):
            raise UserError(
                f"{name}: returned shape {a.shape} at t = {t:.3f} s, expected ({2 * n},) "
                f"or ({n}, 2) (2 per robot)"
            )
        a = a.reshape(-1)
        bad = ~np.isfinite(a)
        if bad.any():
            raise UserError(
                f"{name}: returned a non-finite action for robot f{int(np.argmax(bad)) // 2 + 1} "
                f"at t = {t:.3f} s"
            )
        if clip:
            return np.clip(a, low, high)
        out = (a < low) | (a > high)
        if out.any():
            j = int(np.argmax(out))
            raise UserError(
                f"{name}: action[{j}] = {a[j]:g} of robot {j // 2} at t = {t:.3f} s is "
                f"outside the action space [{low[j]:g}, {high[j]:g}]; clip it, or set "
                "controller.params.clip: true"
            )
        return a

    return check


def _block_parts(made: Block, default: str) -> tuple[dict, dict, tuple]:
    """(systems, contract port -> "system.port" refs, wires) of a block made inside this one."""
    if isinstance(made.system, dict) and (made.ports or len(made.system) != 1):
        return dict(made.system), dict(made.ports), tuple(made.wires)
    if isinstance(made.system, dict):  # one named system, its own port names
        ((name, system),) = made.system.items()
    else:
        name, system = made.system.get_name() or default, made.system
    if made.ports:
        ports = {
            k: tuple(f"{name}.{r}" for r in v) if isinstance(v, tuple) else f"{name}.{v}"
            for k, v in made.ports.items()
        }
    else:
        ports = {}
        for i in range(system.num_input_ports()):
            p = system.get_input_port(i).get_name()
            ports[p] = f"{name}.{p}"
        for i in range(system.num_output_ports()):
            p = system.get_output_port(i).get_name()
            ports[p] = f"{name}.{p}"
    return {name: system}, ports, tuple(made.wires)


def _refs(ports: dict, key: str) -> tuple[str, ...]:
    ref = ports.get(key, ())
    return ref if isinstance(ref, tuple) else (ref,)


def _speed_loops(ctx: BlockContext, config: PolicyConfig, sampler: str) -> tuple:
    """The speed loops (and their gain scheduler) behind a velocity policy, and the mix."""
    s, n, period = ctx.scenario, ctx.num_robots, ctx.period
    where = f"{ctx.field}.speed_loops"
    entry = resolve_option(where, "controller", config.speed_loops)
    made, kind = make_block(resolve_block(entry, {}, where), s, n, period)
    if kind != "speed_loops":
        raise UserError(f"{where}: {config.speed_loops!r} is a {kind} block, expected speed_loops")
    systems, ports, wires = _block_parts(made, entry.name)
    tunables = dict(made.tunables)
    wires = list(wires)
    outputs: dict[str, str] = {}
    for port in ("linear_velocity_command", "angular_velocity_command"):
        for ref in _refs(ports, port):
            wires.append((f"{sampler}.{port}", ref))
    sched = made.gain_scheduler
    if sched is not None:
        sched = sched if isinstance(sched, BlockSpec) else BlockSpec(str(sched))
        sched_entry = resolve_option(f"{where}.gain_scheduler", "gain_scheduler", sched.name)
        scheduler = resolve_block(
            sched_entry, dict(sched.params), f"{where}.gain_scheduler.params", sched.config
        )
        sched_made, _ = make_block(scheduler, s, n, period)
        sched_systems, sched_ports, sched_wires = _block_parts(sched_made, sched_entry.name)
        systems.update(sched_systems)
        wires += list(sched_wires)
        tunables.update(sched_made.tunables)
        for port in ("linear_sliding_variable", "angular_sliding_variable"):
            if port in sched_ports and port in ports:
                for ref in _refs(sched_ports, port):
                    wires.append((ports[port], ref))
        for port in ("linear_switching_gain", "angular_switching_gain"):
            for ref in _refs(ports, port):
                wires.append((sched_ports[port], ref))
            outputs[port] = sched_ports[port]
    for port in ("linear_sliding_variable", "angular_sliding_variable"):
        if port in ports:
            outputs[port] = ports[port]
    if "wheel_torque" in ports:
        outputs["wheel_torque"] = ports["wheel_torque"]
    elif n <= DENSE_MIX_MAX_ROBOTS:
        # u_R = (u_S + u_D)/2, u_L = (u_S - u_D)/2 (docs/equations.md "Three closed loops").
        systems["torque_sum_difference"] = Multiplexer([n, n])
        systems["wheel_torque_mix"] = make_dense_mix(n)
        wires += [
            (ports["torque_sum"], "torque_sum_difference.u0"),
            (ports["torque_difference"], "torque_sum_difference.u1"),
            ("torque_sum_difference.y0", "wheel_torque_mix.u0"),
        ]
        outputs["wheel_torque"] = "wheel_torque_mix.y0"
    else:
        systems["wheel_torque_mix"] = WheelTorqueMix(n)
        wires += [
            (ports["torque_sum"], "wheel_torque_mix.torque_sum"),
            (ports["torque_difference"], "wheel_torque_mix.torque_difference"),
        ]
        outputs["wheel_torque"] = "wheel_torque_mix.wheel_torque"
    return systems, wires, outputs, _refs(ports, "robot_state"), tunables, made.signals


@block(
    "controller", config=PolicyConfig, description="a Python policy (learned) at its rate", rank=5
)
def policy(ctx: BlockContext) -> Block:
    """policy: observation -> action every 1/rate_hz s, held; velocity or torque action."""
    s, n, config = ctx.scenario, ctx.num_robots, ctx.config
    every = policy_every(config.rate_hz, s.controller.rate_hz, f"{ctx.field}.rate_hz")
    obs_system = PolicyObservation(
        n,
        config.observation,
        s.simulation.divergence_speed,
        np.asarray(s.world.obstacles, dtype=float).reshape(-1, 3),
        s.robot.footprint_radius,
    )
    systems: dict = {OBSERVATION_SYSTEM: obs_system}
    wires: list = []
    if config.callable == ACTION_PORT:
        sampler = PolicySampler(n, ctx.period, every, config.action)
    else:
        if config.action == "velocity":
            entry = resolve_option(f"{ctx.field}.speed_loops", "controller", config.speed_loops)
            loops_config = entry.config() if entry.info is not None else None
            bounds = action_bounds("velocity", n, speed_bounds(loops_config), 0.0)
        else:
            bounds = action_bounds("torque", n, (0.0, 0.0), torque_bound(config, s))
        name = f"{ctx.field}.callable: {config.callable!r}"
        check = action_checker(name, n, bounds, config.clip)
        user = make_policy(config, ctx.field)

        def call(observation: np.ndarray) -> object:
            try:
                return user(observation)
            except UserError:
                raise
            except Exception as e:
                text = " ".join(str(e).split())
                raise UserError(f"{name}: raised {type(e).__name__}: {text}") from None

        size = n * features_per_robot(config.observation)
        sampler = PolicySampler(n, ctx.period, every, config.action, size, call, check)
        wires.append((f"{OBSERVATION_SYSTEM}.observation", f"{SAMPLER_SYSTEM}.observation"))
    systems[SAMPLER_SYSTEM] = sampler
    ports: dict = {"reference": f"{OBSERVATION_SYSTEM}.reference"}
    state_refs: tuple[str, ...] = (f"{OBSERVATION_SYSTEM}.robot_state",)
    tunables: dict = {}
    signals: tuple = ()
    if config.action == "velocity":
        loops, loop_wires, outputs, loop_state, tunables, signals = _speed_loops(
            ctx, config, SAMPLER_SYSTEM
        )
        systems.update(loops)
        wires += loop_wires
        state_refs += loop_state
        ports.update(outputs)
        for port in ("linear_velocity_command", "angular_velocity_command"):
            ports[port] = f"{SAMPLER_SYSTEM}.{port}"
    else:
        ports["wheel_torque"] = f"{SAMPLER_SYSTEM}.wheel_torque"
    ports["robot_state"] = state_refs
    return Block(
        system=systems,
        ports=ports,
        wires=tuple(wires),
        signals=tuple(signals),
        tunables=tunables,
    )


def linear_policy(path: str) -> Callable[[np.ndarray], np.ndarray]:
    """The linear policy saved by `save_linear_policy` (docs/learning.md, "Learning
    without heavy dependencies"): a_i = clip(W o_i + b, low, high), one W for all robots.

    Args:
        path: the .npz file with W (2, d), b (2,), low (2,), high (2,).
    """
    with np.load(path) as data:
        w, b = np.asarray(data["W"], float), np.asarray(data["b"], float)
        low, high = np.asarray(data["low"], float), np.asarray(data["high"], float)
    d = w.shape[1]

    def act(observation: np.ndarray) -> np.ndarray:
        o = np.asarray(observation, dtype=float).reshape(-1, d)
        return np.clip(o @ w.T + b, low, high).reshape(-1)

    return act


def save_linear_policy(
    path: str | Path, w: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray
) -> None:
    """Write a linear policy for `linear_policy` (atomically).

    Args:
        path: the .npz file.
        w: (2, d) gains; b: (2,) offsets; low, high: (2,) one robot's action bounds.
    """
    with atomic_path(Path(path)) as tmp, open(tmp, "wb") as f:
        np.savez(f, W=np.asarray(w, float), b=np.asarray(b, float), low=low, high=high)


class PositionLoopPolicy:
    """The paper's position loop (Fig. 4, outer loop) as a velocity policy: an expert.

    observation (N d,) -> [v_c, w_c] per robot, by the position loop's compiled kernel
    (`formation_drake.kernels.position_loop.position_commands_step`) on the observed
    e_x, e_y, e_theta, v_d, w_d: at rate_hz = controller.rate_hz the policy block with it
    gives fsmc's run (docs/learning.md, "The policy block"); at a lower rate it is the
    same law sampled more slowly (a baseline, or the teacher of imitation learning).

    Args:
        features: d, the length of one robot's observation.
        gain: C1 (the paper's 10).
        config: the position loop's law and bounds (the defaults fsmc uses).
    """

    def __init__(
        self, features: int = 7, gain: float = 10.0, config: PositionLoopConfig | None = None
    ) -> None:
        c = config or PositionLoopConfig()
        self.features = int(features)
        self._params = params_vector(c)
        self._gain = np.array([float(gain)])
        self._law = LAW_KANAYAMA if c.law == "kanayama" else LAW_SMC
        self._smc = self._law == LAW_SMC

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """[v_c, w_c] per robot, robot-major (2N,)."""
        o = np.asarray(observation, dtype=float).reshape(-1, self.features)
        n = len(o)
        reference = np.zeros(5 * n)
        reference[3::5], reference[4::5] = o[:, 5], o[:, 6]
        errors = np.ascontiguousarray(np.concatenate([o[:, 0], o[:, 1], o[:, 2]]))
        kve = self._params[0] * o[:, 5] * o[:, 1]  # k_y v_d e_y, as the kernel forms it
        atan_kve = np.arctan(kve) if self._smc else np.zeros(n)
        v_c, w_c = np.empty(n), np.empty(n)
        position_commands_step(
            reference, self._gain, self._params, self._law, errors, kve, atan_kve, v_c, w_c
        )
        return np.stack([v_c, w_c], axis=1).reshape(-1)


# The paper's position loop with fsmc's defaults, for observations without neighbours or
# obstacles (d = 7): ``callable: formation_drake.controllers.policy:paper_position_loop``.
paper_position_loop = PositionLoopPolicy()
