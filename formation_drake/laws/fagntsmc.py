"""FAGNTSMC, the paper's comparison controller ("F algorithm", Sec. 4; docs/controllers.md).

Fast adaptive-gain nonsingular terminal sliding-mode control of one speed channel

    x' = a u - f x + d          (x = v or w, u = u_S or u_D, d unknown, |d| <= D)

with the error e = cmd - x and its integral E (controller state). Pure numpy; it
replaces the two speed loops of Fig. 4 (the outer position loop is unchanged).

Surface (nonsingular fast terminal, Yang & Yang 2011, with E in the role of the
position and e in the role of the velocity):

    s = E + k1 |E|^g1 sgn(E) + k2 |e|^g2 sgn(e),   g1 > 1,  1 < g2 = p/q < 2 (p, q odd)

Control (derivation in docs/controllers.md; no negative power of |e| appears):

    u = (1/a) [cmd' + f x + (1/(k2 g2)) |e|^(2-g2) sgn(e) (1 + k1 g1 |E|^(g1-1))
               + K sgn(s) + lam s]

which gives s' = k2 g2 |e|^(g2-1) (-K sgn(s) - lam s - d), hence s s' <= 0 whenever
K >= D. The switching gain K is adapted (Plestan et al. 2010) with projection:

    K' = gamma |s| sgn(|s| - eps) - leak (K - K_min),   K projected on [K_min, K_max]

the leakage (sigma-modification, Ioannou & Sun 1996) lets K come back down once the
surface is reached; K_min above the disturbance bound keeps sliding whatever K does.

References:
    L. Yang, J. Yang, "Nonsingular fast terminal sliding-mode control for nonlinear
    dynamical systems", Int. J. Robust Nonlinear Control 21(16), 2011.
    Y. Feng, X. Yu, Z. Man, "Non-singular terminal sliding mode control of rigid
    manipulators", Automatica 38(12), 2002.
    F. Plestan, Y. Shtessel, V. Bregeault, A. Poznyak, "New methodologies for adaptive
    sliding mode control", Int. J. Control 83(9), 2010.

No ``from __future__ import annotations`` here: `yaml_load_typed` reads the dataclass
field types at runtime and needs real types, not strings.
"""

import math
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

from formation_drake.errors import UserError
from formation_drake.search_range import searchable

FloatArray = NDArray[np.float64]

# Acceleration bounds of the paper's disturbance (Sec. 4, d_R = sin t + cos t,
# d_L = sin t - cos t): (d_R + d_L)/(r m_e) <= 2/(0.1*40) and b (d_R - d_L)/(r I_e)
# <= 2*0.135/(0.1*0.5265). The default gain bands sit above them.
PAPER_LINEAR_DISTURBANCE_BOUND = 0.5  # m/s^2
PAPER_ANGULAR_DISTURBANCE_BOUND = 2.0 * 0.135 / (0.1 * 0.5265)  # = 5.128 rad/s^2

# The single tuning rule (docs/controllers.md), shared with fsmc, smc and smc_sat:
# 1. every controller's switching gain lives in the same band per channel: the fuzzy
#    scheduler's [q_min, q_max] (laws/fuzzy_rules.py FuzzyChannel defaults), q_min above the
#    disturbance bound; FAGNTSMC projects K onto it, smc/smc_sat use q = q_max;
# 2. the linear part of every loop has its poles at -C, with C = 10 the paper's
#    C = [10, 10, 10] of Eq. (13)-(16).
LINEAR_GAIN_BAND = (0.6, 3.0)  # m/s^2, bound 0.5
ANGULAR_GAIN_BAND = (6.0, 20.0)  # rad/s^2, bound 5.13
REACHING_GAIN = 10.0
# K crosses its band in ADAPT_TIME seconds while |s| = ADAPT_LEVEL (sets gamma).
ADAPT_TIME = 0.5  # s
ADAPT_LEVEL = 0.01  # unit of s (m or rad)


def _rule(C: float, band: tuple[float, float], p: int = 5, q: int = 3) -> dict[str, float]:
    """Gains of the single tuning rule for reaching gain C and gain band (q_min, q_max).

    k2 = 1/(C g2) makes the equivalent-control slope 1/(k2 g2) equal C, and
    lam = C/(k2 g2) = C^2 makes the reaching rate lam k2 g2 |e|^(g2-1) equal C at |e| = 1.
    For g2 -> 1 (and k1 -> 0) the loop is E'' + (1/k2 + lam k2) E' + lam E = 0 with both
    poles at -C, the pole of the SMC loops s' = -C s.
    """
    g2 = p / q
    k2 = 1.0 / (C * g2)
    lo, hi = float(band[0]), float(band[1])
    return dict(
        k2=k2,
        lam=C / (k2 * g2),
        gamma=max(hi - lo, 0.0) / (ADAPT_TIME * ADAPT_LEVEL),
        leak=1.0 / ADAPT_TIME,
        K_min=lo,
        K_max=hi,
        K0=lo,
    )


_LINEAR = _rule(REACHING_GAIN, LINEAR_GAIN_BAND)
_ANGULAR = _rule(REACHING_GAIN, ANGULAR_GAIN_BAND)


@dataclass
class FagntsmcGains:
    """Gains of FAGNTSMC on one speed channel (defaults: the linear channel of the paper's robot).

    Plain typed fields so that `pydrake.common.yaml.yaml_load_typed` can fill them; treat
    an instance as immutable (use `dataclasses.replace`). Units are those of the channel:
    e in m/s (rad/s), E in m (rad), s in the unit of E, K in m/s^2 (rad/s^2).
    """

    # Weight of the fast term k1 |E|^g1 sgn(E) of the surface (> 0).
    k1: float = 1.0
    # Exponent of the fast term; > 1 keeps |E|^(g1-1) finite at E = 0 (Yang & Yang: g1 > g2).
    g1: float = 2.0
    # Weight of the terminal term k2 |e|^g2 sgn(e) (> 0); rule: k2 = 1/(C g2) = 0.06.
    k2: float = field(default=_LINEAR["k2"], metadata=searchable(0.005, 1.0, log=True))
    # Numerator of g2 = p/q; odd positive integer.
    p: int = 5
    # Denominator of g2 = p/q; odd positive integer with 1 < p/q < 2.
    q: int = 3
    # Linear reaching term lam s (>= 0); rule: lam = C/(k2 g2) = C^2 = 100.
    lam: float = field(default=_LINEAR["lam"], metadata=searchable(1.0, 1000.0, log=True))
    # Adaptation rate of K' = gamma |s| sgn(|s| - eps) (>= 0); rule: (K_max - K_min) / (0.5 s
    # * 0.01), i.e. K crosses its band in 0.5 s while |s| = 0.01.
    gamma: float = field(default=_LINEAR["gamma"], metadata=searchable(10.0, 100000.0, log=True))
    # Half-width of the band |s| < eps in which gamma |s| turns negative (Plestan et al. 2010).
    eps: float = 0.002
    # Leakage rate pulling K back to K_min (>= 0) [1/s]; rule: 1/(0.5 s) = 2.
    leak: float = field(default=1.0 / ADAPT_TIME, metadata=searchable(0.1, 20.0, log=True))
    # Lower bound of the projected switching gain (= fuzzy q_min, > the bound 0.5 m/s^2).
    K_min: float = field(
        default=_LINEAR["K_min"],
        metadata=searchable(0.1, 50.0, log=True, above="disturbance_bound"),
    )
    # Upper bound of the projected switching gain (= fuzzy q_max).
    K_max: float = field(default=_LINEAR["K_max"], metadata=searchable(0.5, 100.0, log=True))
    # Initial switching gain K(0), in [K_min, K_max]; rule: K0 = K_min.
    K0: float = _LINEAR["K0"]

    @property
    def g2(self) -> float:
        """The terminal exponent g2 = p/q."""
        return self.p / self.q


def linear_default_gains() -> FagntsmcGains:
    """Default gains of the linear-speed channel (paper robot, bound 0.5 m/s^2)."""
    return FagntsmcGains()


def angular_default_gains() -> FagntsmcGains:
    """Default gains of the angular-speed channel (paper robot, bound 5.13 rad/s^2)."""
    return FagntsmcGains(**_ANGULAR)


@dataclass
class FagntsmcConfig:
    """FAGNTSMC gains of both speed channels (middle loop: linear, inner loop: angular)."""

    # Gains of the linear-speed (middle) loop, x = v, u = u_S.
    linear: FagntsmcGains = field(default_factory=linear_default_gains)
    # Gains of the angular-speed (inner) loop, x = w, u = u_D.
    angular: FagntsmcGains = field(default_factory=angular_default_gains)

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` (`validate_gains` of each channel)."""
        validate_gains(self.linear, f"{prefix}.linear")
        validate_gains(self.angular, f"{prefix}.angular")


def matched_config(
    C: float,
    linear_gain_band: tuple[float, float],
    angular_gain_band: tuple[float, float],
) -> FagntsmcConfig:
    """FAGNTSMC tuned by the single rule shared with the SMC family (docs/controllers.md).

    k2 = 1/(C g2), lam = C/(k2 g2), [K_min, K_max] = the SMC family's [q_min, q_max] per
    channel, K0 = K_min, gamma = (K_max - K_min)/(0.5 s * 0.01), leak = 1/(0.5 s); k1, g1,
    p, q, eps keep
    their defaults. ``matched_config(10, LINEAR_GAIN_BAND, ANGULAR_GAIN_BAND)`` is the
    default `FagntsmcConfig()`.

    Args:
        C: linear reaching gain of the speed loops (paper: 10).
        linear_gain_band: (q_min, q_max) of the linear channel [m/s^2].
        angular_gain_band: (q_min, q_max) of the angular channel [rad/s^2].
    """
    return FagntsmcConfig(
        linear=FagntsmcGains(**_rule(C, linear_gain_band)),
        angular=FagntsmcGains(**_rule(C, angular_gain_band)),
    )


def validate_gains(gains: FagntsmcGains, prefix: str) -> None:
    """Check one channel's gains; raise UserError naming the field.

    The messages follow docs/equations.md, "Failure behaviour".

    Args:
        gains: the gains to check.
        prefix: dotted path of ``gains`` in the scenario, e.g. "controller.params.fagntsmc.linear".
    """
    for fld in fields(gains):
        value = getattr(gains, fld.name)
        if fld.name in ("p", "q"):
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise UserError(f"{prefix}.{fld.name}: must be an integer, got {value!r}")
            continue
        if isinstance(value, bool) or not isinstance(value, int | float | np.number):
            raise UserError(f"{prefix}.{fld.name}: must be a number, got {value!r}")
        if not math.isfinite(value):
            raise UserError(f"{prefix}.{fld.name}: {value!r} is not a finite number")
    p, q = gains.p, gains.q
    for name, value in (("p", p), ("q", q)):
        if value <= 0 or value % 2 == 0:
            why = "is not positive" if value <= 0 else "is even"
            raise UserError(
                f"{prefix}.{name}: p/q = {p}/{q} needs p and q odd positive integers; "
                f"{name} = {value} {why}"
            )
    if not 1.0 < p / q < 2.0:
        raise UserError(f"{prefix}.p: p/q = {p}/{q} = {p / q:.6g} must lie strictly in (1, 2)")
    for name in ("k1", "k2"):
        if not getattr(gains, name) > 0.0:
            raise UserError(f"{prefix}.{name}: must be positive, got {getattr(gains, name)!r}")
    if not gains.g1 > 1.0:
        raise UserError(
            f"{prefix}.g1: must be greater than 1 (|E|^(g1-1) must stay finite at E = 0), "
            f"got {gains.g1!r}"
        )
    for name in ("lam", "gamma", "eps", "leak", "K_min"):
        if getattr(gains, name) < 0.0:
            raise UserError(f"{prefix}.{name}: must be non-negative, got {getattr(gains, name)!r}")
    if gains.K_min > gains.K_max:
        raise UserError(f"{prefix}.K_min: K_min = {gains.K_min!r} exceeds K_max = {gains.K_max!r}")
    if not gains.K_min <= gains.K0 <= gains.K_max:
        raise UserError(
            f"{prefix}.K0: K0 = {gains.K0!r} must lie in [K_min, K_max] = "
            f"[{gains.K_min!r}, {gains.K_max!r}]"
        )


def validate_config(config: FagntsmcConfig, prefix: str) -> None:
    """Check both channels (fields ``<prefix>.linear.*`` and ``<prefix>.angular.*``)."""
    validate_gains(config.linear, f"{prefix}.linear")
    validate_gains(config.angular, f"{prefix}.angular")
