"""Outer (position) loop of Fig. 4: kinematic sliding-mode and Kanayama laws (SPEC section 5).

Pure numpy; the Drake wrapper is `formation_drake.systems.position_loop`.

Error kinematics in the follower frame (from Eq. (10)):
    e_x' = w e_y - v + v_d cos e_th,  e_y' = -w e_x + v_d sin e_th,  e_th' = w_d - w.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formation_drake.blocks import searchable
from formation_drake.errors import UserError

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


def kinematic_smc(
    e_x: np.ndarray,
    e_y: np.ndarray,
    e_th: np.ndarray,
    v_d: np.ndarray,
    w_d: np.ndarray,
    gain: float,
    lateral_gain: float,
    eps: tuple[float, float],
    phi: tuple[float, float],
    max_speed: float,
    max_yaw_rate: float,
    min_denominator: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity commands (v_c, w_c) of the outer sliding-mode position loop (Fig. 4).

    Sliding variables s1 = e_x, s2 = e_th + atan(k_y v_d e_y) are driven by
    s' = -R(s), R(s) = C1 s + eps sat(s/phi) (Yang & Kim 1999 form, k_y = 1 there;
    SPEC section 5):

        w_c = [w_d + (d atan/d e_y) v_d sin e_th + R(s2)] / (1 + (d atan/d e_y) e_x)
        v_c = w_c e_y + v_d cos e_th + R(s1)

    with d atan/d e_y = k_y v_d / (1 + (k_y v_d e_y)^2) and v_d' = 0 (constant slot
    speed). On s2 = 0 the lateral error obeys e_y' ~ -k_y v_d^2 e_y, so k_y sets how fast
    e_y dies out (with k_y = 1 a slot at v_d = 0.7 m/s needs 2 s per e-fold). The
    denominator is kept >= min_denominator and the commands are clipped.

    Args:
        e_x, e_y, e_th: follower-frame errors, Eq. (10) [m, m, rad].
        v_d, w_d: reference speeds of each slot [m/s, rad/s].
        gain: C1, the linear part of the reaching law [1/s].
        lateral_gain: k_y [1/m].
        eps, phi: switching amplitude and boundary layer for (s1, s2).
        max_speed, max_yaw_rate: clipping bounds of v_c, w_c.
        min_denominator: guard of the w_c denominator.
    """
    # np.clip costs ~10 us per call on small arrays; minimum/maximum are plain ufuncs.
    kv = lateral_gain * v_d
    kve = kv * e_y
    s2 = np.arctan(kve)
    s2 += e_th
    dalpha = kv / (1.0 + kve * kve)
    r1 = _sat(e_x * (1.0 / phi[0]))
    r1 *= eps[0]
    r1 += gain * e_x
    r2 = _sat(s2 * (1.0 / phi[1]))
    r2 *= eps[1]
    r2 += gain * s2
    den = dalpha * e_x
    den += 1.0
    np.maximum(den, min_denominator, out=den)
    w_c = dalpha * v_d
    w_c *= np.sin(e_th)
    w_c += w_d
    w_c += r2
    w_c /= den
    _clip_sym(w_c, max_yaw_rate)
    v_c = w_c * e_y
    v_c += v_d * np.cos(e_th)
    v_c += r1
    _clip_sym(v_c, max_speed)
    return v_c, w_c


def _sat(x: np.ndarray) -> np.ndarray:
    """sat(x) = clip(x, -1, 1), in place."""
    np.minimum(x, 1.0, out=x)
    np.maximum(x, -1.0, out=x)
    return x


def _clip_sym(x: np.ndarray, bound: float) -> np.ndarray:
    """clip(x, -bound, bound), in place."""
    np.minimum(x, bound, out=x)
    np.maximum(x, -bound, out=x)
    return x


def kanayama(
    e_x: np.ndarray,
    e_y: np.ndarray,
    e_th: np.ndarray,
    v_d: np.ndarray,
    w_d: np.ndarray,
    gains: tuple[float, float, float],
    max_speed: float,
    max_yaw_rate: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Kanayama et al. (1990) tracking law, an alternative outer loop for Fig. 4.

    v_c = v_d cos e_th + K_x e_x,  w_c = w_d + v_d (K_y e_y + K_th sin e_th), clipped.
    """
    k_x, k_y, k_th = gains
    v_c = _clip_sym(v_d * np.cos(e_th) + k_x * e_x, max_speed)
    w_c = _clip_sym(w_d + v_d * (k_y * e_y + k_th * np.sin(e_th)), max_yaw_rate)
    return v_c, w_c
