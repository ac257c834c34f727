"""Settings of the outer (position) loop of Fig. 4 (docs/controllers.md).

The laws themselves (kinematic sliding mode, Kanayama) are written once, in
`formation_drake.kernels.position_loop`; the Drake wrapper is
`formation_drake.systems.position_loop`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from formation_drake.errors import UserError
from formation_drake.search_range import searchable

POSITION_LAWS = ("smc", "kanayama")


@dataclass
class PositionLoopConfig:
    """Outer loop (Fig. 4): kinematic sliding mode or Kanayama law (docs/controllers.md)."""

    # smc: s1 = e_x, s2 = e_th + atan(k_y v_d e_y), s' = -C1 s - eps sat(s/phi); kanayama.
    law: str = "smc"
    # k_y of s2: the lateral error decays at about k_y v_d^2 per second on s2 = 0 [1/m]
    # (Yang & Kim's original form is k_y = 1).
    lateral_gain: float = field(default=4.0, metadata=searchable(0.5, 20.0, log=True))
    # eps1 of the reaching law for [s1, s2].
    eps: list[float] = field(
        default_factory=lambda: [0.05, 0.05], metadata=searchable(0.005, 1.0, log=True)
    )
    # phi1, the boundary layer of sat(s/phi) for [s1, s2].
    phi: list[float] = field(
        default_factory=lambda: [0.05, 0.05], metadata=searchable(0.005, 1.0, log=True)
    )
    # Kanayama gains [K_x, K_y, K_theta] [1/s, 1/m^2, 1/m].
    kanayama_gains: list[float] = field(
        default_factory=lambda: [3.0, 25.0, 10.0], metadata=searchable(0.5, 100.0, log=True)
    )
    # Commands are clipped to |v_c| <= max_speed and |w_c| <= max_yaw_rate.
    max_speed: float = 3.0
    max_yaw_rate: float = 6.0
    # Guard of the w_c denominator 1 + e_x v_d / (1 + (v_d e_y)^2).
    min_denominator: float = 0.2

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` for a value out of range."""
        _require(
            self.law in POSITION_LAWS,
            f"{prefix}.law: unknown {self.law!r} (known: {', '.join(POSITION_LAWS)})",
        )
        _require(len(self.eps) == 2, f"{prefix}.eps: expected 2 values, got {len(self.eps)}")
        _require(len(self.phi) == 2, f"{prefix}.phi: expected 2 values, got {len(self.phi)}")
        _require(min(self.phi) > 0, f"{prefix}.phi: boundary layers must be positive")
        _require(
            len(self.kanayama_gains) == 3,
            f"{prefix}.kanayama_gains: expected 3 values, got {len(self.kanayama_gains)}",
        )
        for name in ("lateral_gain", "max_speed", "max_yaw_rate", "min_denominator"):
            _require(getattr(self, name) > 0, f"{prefix}.{name}: must be positive")


def _require(cond: bool, message: str) -> None:
    if not cond:
        raise UserError(message)
