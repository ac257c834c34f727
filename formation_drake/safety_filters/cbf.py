"""cbf: barrier-certificate safety filter on the torque-level model (docs/safety.md).

Each robot changes its controller's wheel torques as little as it can so that a point
``lookahead`` ahead of its axle stays clear of every obstacle of ``world.obstacles`` and
of every neighbour within ``sensing_radius``, with an exponential barrier of rate
``barrier_rate`` (relative degree two) and the wheel torque limit as constraints. The
QP of every robot is solved by the compiled `formation_drake.kernels.safety_filter`
once per control tick; `CbfSafetyFilter` is its Drake system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from formation_drake.blocks import Block, BlockContext, block, searchable
from formation_drake.errors import UserError
from formation_drake.laws.plant import plant_coefficients


@dataclass
class CbfConfig:
    """cbf: the barrier's geometry, its rate, what a robot senses, robustness."""

    # l: distance of the controlled point ahead of the axle [m] (the Robotarium's
    # "projection distance"); the body stays clear when this point keeps l more.
    lookahead: float = field(default=0.05, metadata=searchable(0.02, 0.5))
    # Clearance kept beyond an obstacle's influence radius plus robot.footprint_radius [m].
    obstacle_margin: float = field(default=0.05, metadata=searchable(0.0, 0.5))
    # Clearance kept between two robots' centres beyond allocation.safety_distance (the
    # distance the safety metrics hold them to) [m].
    robot_margin: float = field(default=0.05, metadata=searchable(0.0, 0.5))
    # lam: rate of the exponential barrier h'' + 2 lam h' + lam^2 h >= 0 [1/s]; larger
    # lets robots come closer faster before the filter acts (and leaves the chattering
    # sliding-mode torques alone where nothing is near; docs/safety.md "Parameters").
    barrier_rate: float = field(default=10.0, metadata=searchable(1.0, 40.0, log=True))
    # Robots (look-ahead points) and obstacle edges farther than this are not in a
    # robot's QP [m]; keep it >= v/lam + sqrt((v/lam)^2 + D^2) for a closing speed v
    # and kept distance D (docs/safety.md "Parameters").
    sensing_radius: float = field(default=1.5, metadata=searchable(0.5, 5.0))
    # Subtract the worst wheel-disturbance term from every barrier condition (bounds
    # from the disturbance section); false: the nominal model only.
    robust: bool = True

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        for name in ("lookahead", "barrier_rate", "sensing_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise UserError(f"{prefix}.{name}: must be positive, got {value:g}")
        for name in ("obstacle_margin", "robot_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise UserError(f"{prefix}.{name}: must be >= 0, got {value:g}")


def disturbance_bounds(s: object) -> tuple[float, float]:
    """Bounds on the disturbance's effect on v' and w' (docs/safety.md "Safety filter").

    delta_v = g_v (d_R + d_L), delta_w = g_w (d_R - d_L) (docs/equations.md "Plant"); the
    paper's d_R + d_L = 2 scale sin(f t + phase) and d_R - d_L = 2 scale cos(f t +
    phase), so |delta_v| <= 2 scale g_v and |delta_w| <= 2 scale g_w.
    """
    k = plant_coefficients(s.robot)
    scale = float(s.disturbance.scale)
    return 2.0 * scale * k.g_v, 2.0 * scale * k.g_w


def wheel_torque_limit(s: object) -> float:
    """The tightest limit on the wheel torque u in force [N m] (inf: none).

    The scenario's ``environment.torque_limit`` and a plant's own motor limit, as the
    verdict reads them (`formation_drake.evaluation.verdict.torque_limits`).
    """
    from formation_drake.evaluation.verdict import torque_limits
    from formation_drake.scenario import block_settings

    plant = SimpleNamespace(params=block_settings(s, "plant"), robot=s.robot)
    return min((lim for _, lim in torque_limits(s, plant)), default=math.inf)


def kernel_values(s: object, config: CbfConfig) -> dict[str, float]:
    """Every number the compiled filter may take, by name (docs/safety.md "Safety filter").

    The nominal model's coefficients are the plant's as the speed loops get them
    (`plant_coefficients` of the robot section); the footprint radius is the robot's
    (as the safety metrics use it); the torque limit is `wheel_torque_limit`.
    """
    k = plant_coefficients(s.robot)
    rho = float(s.robot.footprint_radius)
    dv, dw = disturbance_bounds(s) if config.robust else (0.0, 0.0)
    lam = float(config.barrier_rate)
    limit = wheel_torque_limit(s)
    return {
        "a_v": k.a_v,
        "f_v": k.f_v,
        "a_w": k.a_w,
        "f_w": k.f_w,
        "com_offset": float(s.robot.com_offset),
        "lookahead": float(config.lookahead),
        "footprint_radius": rho,
        "obstacle_margin": float(config.obstacle_margin),
        "robot_distance": float(s.allocation.safety_distance) + float(config.robot_margin),
        "lam": lam,
        "sensing_radius": float(config.sensing_radius),
        "torque_limit": limit if math.isfinite(limit) else 0.0,
        "delta_v_max": dv,
        "delta_w_max": dw,
    }


def kernel_params(names: tuple[str, ...], values: dict[str, float]) -> np.ndarray:
    """The kernel's params vector in the order of its `PARAMS` names."""
    missing = [name for name in names if name not in values]
    if missing:
        raise RuntimeError(f"cbf: the compiled filter asks for unknown parameters {missing}")
    return np.array([values[name] for name in names], dtype=float)


@block(
    "safety_filter",
    config=CbfConfig,
    description="barrier certificates, compiled QP per robot",
    rank=1,
)
def cbf(ctx: BlockContext) -> Block:
    """cbf: `CbfSafetyFilter` on the scenario's obstacles with `CbfConfig`."""
    from formation_drake.kernels import safety_filter as kernel
    from formation_drake.systems.safety_filter import CbfSafetyFilter

    s = ctx.scenario
    if not ctx.config.lookahead > s.robot.com_offset:
        raise ctx.error(
            f"must exceed robot.com_offset {s.robot.com_offset:g} m (the point ahead of "
            f"the axle must lie ahead of the centre of mass), got {ctx.config.lookahead:g}",
            "lookahead",
        )
    params = kernel_params(tuple(kernel.PARAMS), kernel_values(s, ctx.config))
    obstacles = np.asarray(s.world.obstacles, dtype=float).reshape(-1, 3)
    system = CbfSafetyFilter(ctx.num_robots, ctx.period, obstacles, params, kernel)
    return Block(system=system, signals=system.signal_names)
