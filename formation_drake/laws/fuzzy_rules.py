"""Fuzzy switching gain q(t) of the speed loops: the rule base as data, Mamdani inference.

Implements the gain q(t) of Eq. (16) and the fuzzy block of Fig. 6 of the paper: the
switching gain of the first-order sliding-mode speed loops (docs/equations.md, "Three
closed loops"; docs/fuzzy_gain.md)

    u = (1/a) [cmd' + f x + C s + q(t) sgn(s)],   s = cmd - x,

is scheduled by fuzzy rules on the sliding variable: small |s| -> small gain (little
chattering near the surface), large |s| -> large gain (fast reaching), optionally refined
by s s' (leaving the surface, s s' > 0, or approaching it, s s' < 0). The gain lives in
[q_min, q_max] with q_min above the channel's disturbance bound, so that s s' < 0 holds
outside s = 0 whatever the rules say (sliding is kept), and q_max bounds the chattering.

Inference is Mamdani: AND = min, implication = min (clip), aggregation = max, centroid
defuzzification on an output universe sampled at ``resolution`` points. This is exactly
the algorithm of ``skfuzzy.control`` (including its refinement of the sampled output
universe at the alpha-cut crossings and its piecewise-linear centroid), so the two agree
to rounding (tests/test_fuzzy.py). For the 1 kHz loop over hundreds of robots the
inference is tabulated once (`build_gain_table`) and read by linear (1 input) or bilinear
(2 inputs) interpolation (`FuzzyGainSchedule`).

Pure numpy: no Drake here. The dataclasses are YAML-loadable with
``pydrake.common.yaml.yaml_load_typed`` (scenario key ``controller.params.fuzzy`` of fsmc).
"""

# No "from __future__ import annotations": Drake's YAML loader reads the dataclass field
# types as real types, not strings.
import math
from dataclasses import dataclass, field

import numpy as np

from formation_drake.errors import UserError
from formation_drake.search_range import searchable

SHAPES = {"tri": 3, "trap": 4, "gauss": 2}
INPUT_NAMES = ("abs_s", "s_sdot")
# Points per axis of the lookup table when FuzzyRuleBase.table_size is 0 (automatic).
AUTO_TABLE_SIZE = {1: 2001, 2: 201}
# Inputs are evaluated in blocks of this many rows by the exact inference, to bound the
# memory of its (rows, refined points) temporaries (a few MB per block).
_EXACT_BLOCK = 2048


# ---------------------------------------------------------------------------------------
# The rule base as data
# ---------------------------------------------------------------------------------------


@dataclass
class MembershipFunction:
    """One linguistic term: a membership function on its variable's universe.

    Same conventions as scikit-fuzzy's ``trimf``, ``trapmf`` and ``gaussmf``.
    """

    # Term name used by the rules, e.g. "ZE", "PS".
    name: str = "ZE"
    # "tri" | "trap" | "gauss".
    shape: str = "tri"
    # tri: [a, b, c] with a <= b <= c (peak at b); trap: [a, b, c, d] with
    # a <= b <= c <= d (1 on [b, c]); gauss: [mean, sigma] with sigma > 0. a == b (or
    # c == d) gives a vertical shoulder, as in skfuzzy.
    params: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])


@dataclass
class FuzzyVariable:
    """A fuzzy input or output variable: its universe and its terms."""

    # "abs_s" (input 1), "s_sdot" (input 2) or the output's name ("gain").
    name: str = "abs_s"
    # [lo, hi] with lo < hi, in normalised units (abs_s: [0, 1]; s_sdot: [-1, 1];
    # gain: [0, 1]). Inputs are clipped to it.
    universe: list[float] = field(default_factory=lambda: [0.0, 1.0])
    # The linguistic terms, in the order they are plotted.
    terms: list[MembershipFunction] = field(default_factory=list)


@dataclass
class FuzzyRule:
    """IF input_1 is when[0] AND input_2 is when[1] ... THEN gain is then."""

    # One term name per input, in input order.
    when: list[str] = field(default_factory=list)
    # The output term.
    then: str = ""


def _abs_s_variable() -> FuzzyVariable:
    # A Ruspini partition (memberships sum to 1) that is finer near |s| = 0, where the
    # loops spend their time once sliding; every breakpoint is a multiple of 0.05 so it
    # falls on the lookup grid and on skfuzzy's sampled universe.
    return FuzzyVariable(
        name="abs_s",
        universe=[0.0, 1.0],
        terms=[
            MembershipFunction("ZE", "trap", [0.0, 0.0, 0.05, 0.15]),
            MembershipFunction("PS", "tri", [0.05, 0.15, 0.3]),
            MembershipFunction("PM", "tri", [0.15, 0.3, 0.5]),
            MembershipFunction("PB", "tri", [0.3, 0.5, 0.75]),
            MembershipFunction("PVB", "trap", [0.5, 0.75, 1.0, 1.0]),
        ],
    )


def _gain_variable() -> FuzzyVariable:
    # Uniform triangles, half-triangles at the ends: the centroid of VS alone is 1/12 and
    # of VB alone 11/12, so q spans q_min + [1/12, 11/12] (q_max - q_min).
    return FuzzyVariable(
        name="gain",
        universe=[0.0, 1.0],
        terms=[
            MembershipFunction("VS", "tri", [0.0, 0.0, 0.25]),
            MembershipFunction("S", "tri", [0.0, 0.25, 0.5]),
            MembershipFunction("M", "tri", [0.25, 0.5, 0.75]),
            MembershipFunction("B", "tri", [0.5, 0.75, 1.0]),
            MembershipFunction("VB", "tri", [0.75, 1.0, 1.0]),
        ],
    )


def _default_rules() -> list[FuzzyRule]:
    # Monotone: the larger |s|, the larger the gain.
    pairs = [("ZE", "VS"), ("PS", "S"), ("PM", "M"), ("PB", "B"), ("PVB", "VB")]
    return [FuzzyRule([a], g) for a, g in pairs]


@dataclass
class FuzzyRuleBase:
    """Mamdani rule base on normalised inputs (AND = min, clip, max, centroid).

    Input 1 ``abs_s`` = |s| / s_scale, input 2 (optional) ``s_sdot`` = s s' /
    (s_scale sdot_scale); both clipped to their universes. Output ``gain`` y, mapped to
    q = q_min + (q_max - q_min) (y - lo) / (hi - lo) by the channel. The default is the
    documented 1-input, 5-rule base (docs/fuzzy_gain.md).
    """

    # One or two input variables: [abs_s] or [abs_s, s_sdot].
    inputs: list[FuzzyVariable] = field(default_factory=lambda: [_abs_s_variable()])
    # The output variable (normalised gain).
    output: FuzzyVariable = field(default_factory=_gain_variable)
    # The rules; an output term no rule names is simply never active.
    rules: list[FuzzyRule] = field(default_factory=_default_rules)
    # Points of the sampled output universe used by the centroid (as in skfuzzy).
    resolution: int = 201
    # Lookup-table points per input axis; 0 = automatic: 2001 for one input (table error
    # < 1e-5 of the output range), 201 x 201 for two (< 7e-3, median 1e-5; built in about 0.5 s).
    table_size: int = 0


@dataclass
class FuzzyChannel:
    """Normalisation and gain range of one speed loop (middle: linear, inner: angular)."""

    # |s| at which input abs_s saturates at 1 [m/s or rad/s].
    s_scale: float = 0.2
    # Scale of s' in s_sdot = s s' / (s_scale sdot_scale) [m/s^2 or rad/s^2]; only read
    # by a 2-input rule base.
    sdot_scale: float = 5.0
    # Gain at output 0; must exceed the channel's disturbance bound [m/s^2 or rad/s^2].
    q_min: float = field(
        default=0.6, metadata=searchable(0.1, 50.0, log=True, above="disturbance_bound")
    )
    # Gain at output 1; bounds the chattering amplitude [m/s^2 or rad/s^2].
    q_max: float = field(default=3.0, metadata=searchable(0.5, 100.0, log=True))


def _angular_channel() -> FuzzyChannel:
    return FuzzyChannel(s_scale=0.5, sdot_scale=25.0, q_min=6.0, q_max=20.0)


@dataclass
class FuzzyGainConfig:
    """The fuzzy switching gain of both speed loops (Eq. (16), Fig. 6).

    Defaults for the paper's robot (docs/equations.md, "Plant"; M = 20 kg, I = 0.162 kg m^2,
    J = 0.1 kg m^2, r = 0.1 m, b = 0.135 m) and disturbance (d_R = sin t + cos t,
    d_L = sin t - cos t):

    * linear channel: s_v' = -C s_v - q_v sgn s_v - (d_R + d_L)/(r m_e), m_e = M + 2J/r^2
      = 40 kg, so |disturbance| <= 2/(0.1 * 40) = 0.5 m/s^2; q_min = 0.6 > 0.5,
      q_max = 3.0 (6x the bound), s_scale = 0.2 m/s.
    * angular channel: s_w' = ... - (b/r)(d_R - d_L)/I_e, I_e = I + 2 J b^2/r^2 = 0.5265,
      so |disturbance| <= 1.35 * 2 / 0.5265 = 5.13 rad/s^2; q_min = 6.0 > 5.13,
      q_max = 20.0, s_scale = 0.5 rad/s.
    * sdot_scale = C s_scale + q_max (C = 10): the size of s' in the reaching phase at
      |s| = s_scale, so s_sdot = +-1 means "leaving/approaching at full reaching speed":
      5 m/s^2 and 25 rad/s^2.
    """

    # Membership functions and rules shared by both channels (normalised units).
    rule_base: FuzzyRuleBase = field(default_factory=FuzzyRuleBase)
    # Middle loop, s_v = v_c - v [m/s]; q_v in m/s^2.
    linear: FuzzyChannel = field(default_factory=FuzzyChannel)
    # Inner loop, s_w = w_c - w [rad/s]; q_w in rad/s^2.
    angular: FuzzyChannel = field(default_factory=_angular_channel)

    def validate(self, prefix: str) -> None:
        """UserError naming ``prefix.<field>`` (`validate_config`)."""
        validate_config(self, prefix)


def default_rule_base() -> FuzzyRuleBase:
    """The documented default: |s| with 5 terms, 5 monotone rules (docs/fuzzy_gain.md)."""
    return FuzzyRuleBase()


def two_input_rule_base() -> FuzzyRuleBase:
    """An example 2-input (|s|, s s') base with 5 x 3 = 15 rules.

    s s' > 0 (P, leaving the surface) raises the gain one step, s s' < 0 (N, approaching)
    lowers it one step; leaving with large |s| gets the largest gain, approaching with
    small |s| the smallest.
    """
    s_sdot = FuzzyVariable(
        name="s_sdot",
        universe=[-1.0, 1.0],
        terms=[
            MembershipFunction("N", "trap", [-1.0, -1.0, -0.5, 0.0]),
            MembershipFunction("Z", "tri", [-0.5, 0.0, 0.5]),
            MembershipFunction("P", "trap", [0.0, 0.5, 1.0, 1.0]),
        ],
    )
    table = {
        "ZE": ("VS", "VS", "S"),
        "PS": ("VS", "S", "M"),
        "PM": ("S", "M", "B"),
        "PB": ("M", "B", "VB"),
        "PVB": ("B", "VB", "VB"),
    }
    rules = [
        FuzzyRule([a, d], g)
        for a, gains in table.items()
        for d, g in zip(("N", "Z", "P"), gains, strict=True)
    ]
    return FuzzyRuleBase(inputs=[_abs_s_variable(), s_sdot], rules=rules)


def disturbance_bounds(
    mass: float,
    inertia: float,
    wheel_inertia: float,
    wheel_radius: float,
    half_wheelbase: float,
    torque_sum_max: float = 2.0,
    torque_diff_max: float = 2.0,
) -> tuple[float, float]:
    """Bounds of the disturbance in the s_v' and s_w' dynamics.

    The derivation: docs/fuzzy_gain.md, "Why q_min and q_max".

    Args:
        mass, inertia, wheel_inertia, wheel_radius, half_wheelbase: M, I, J, r, b.
        torque_sum_max: bound of |d_R + d_L| [N m] (paper: |2 sin t| <= 2).
        torque_diff_max: bound of |d_R - d_L| [N m] (paper: |2 cos t| <= 2).

    Returns:
        (|d_R + d_L|/(r m_e) [m/s^2], (b/r)|d_R - d_L|/I_e [rad/s^2]); the paper's robot
        gives (0.5, 5.128).
    """
    m_e = mass + 2.0 * wheel_inertia / wheel_radius**2
    i_e = inertia + 2.0 * wheel_inertia * half_wheelbase**2 / wheel_radius**2
    return (
        torque_sum_max / (wheel_radius * m_e),
        half_wheelbase / wheel_radius * torque_diff_max / i_e,
    )


# ---------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _fmt(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def _require(cond: bool, message: str) -> None:
    if not cond:
        raise UserError(message)


def _check_finite(value: float, path: str) -> None:
    _require(
        isinstance(value, int | float) and math.isfinite(value),
        f"{path}: must be a finite number, got {value!r}",
    )


def _validate_mf(mf: MembershipFunction, path: str) -> None:
    _require(bool(mf.name), f"{path}.name: must not be empty")
    _require(
        mf.shape in SHAPES,
        f"{path}.shape: unknown shape {mf.shape!r} (known: {', '.join(SHAPES)})",
    )
    n = SHAPES[mf.shape]
    _require(
        len(mf.params) == n,
        f"{path}.params: shape {mf.shape!r} takes {n} parameters, got {len(mf.params)}",
    )
    for j, p in enumerate(mf.params):
        _check_finite(p, f"{path}.params[{j}]")
    if mf.shape == "gauss":
        _require(
            mf.params[1] > 0, f"{path}.params[1]: sigma must be positive, got {mf.params[1]:g}"
        )
    else:
        _require(
            all(a <= b for a, b in zip(mf.params, mf.params[1:], strict=False)),
            f"{path}.params: must be non-decreasing for shape {mf.shape!r}, got {_fmt(mf.params)}",
        )


def _validate_variable(var: FuzzyVariable, path: str) -> None:
    _require(bool(var.name), f"{path}.name: must not be empty")
    _require(
        len(var.universe) == 2,
        f"{path}.universe: must be [lo, hi], got {len(var.universe)} values",
    )
    for j, u in enumerate(var.universe):
        _check_finite(u, f"{path}.universe[{j}]")
    lo, hi = var.universe
    _require(lo < hi, f"{path}.universe: must be increasing [lo, hi], got {_fmt(var.universe)}")
    _require(len(var.terms) > 0, f"{path}.terms: at least one term is needed")
    seen: set[str] = set()
    for k, mf in enumerate(var.terms):
        _validate_mf(mf, f"{path}.terms[{k}]")
        _require(mf.name not in seen, f"{path}.terms[{k}].name: duplicate term {mf.name!r}")
        seen.add(mf.name)


def validate_rule_base(
    rb: FuzzyRuleBase, prefix: str = "controller.params.fuzzy.rule_base"
) -> None:
    """Check a rule base; raise UserError naming the field.

    The messages follow docs/equations.md, "Failure behaviour".

    Checks universes, membership parameters, rule antecedent counts and term names, the
    table and output resolutions, and that some rule fires everywhere on the inputs'
    universes (otherwise the centroid is undefined there).
    """
    _require(
        1 <= len(rb.inputs) <= 2,
        f"{_join(prefix, 'inputs')}: one (abs_s) or two (abs_s, s_sdot) inputs, "
        f"got {len(rb.inputs)}",
    )
    for i, var in enumerate(rb.inputs):
        path = _join(prefix, f"inputs[{i}]")
        _require(
            var.name == INPUT_NAMES[i],
            f"{path}.name: input {i + 1} must be named {INPUT_NAMES[i]!r}, got {var.name!r}",
        )
        _validate_variable(var, path)
    _validate_variable(rb.output, _join(prefix, "output"))
    _require(
        isinstance(rb.resolution, int) and rb.resolution >= 3,
        f"{_join(prefix, 'resolution')}: must be an integer >= 3, got {rb.resolution!r}",
    )
    _require(
        isinstance(rb.table_size, int) and (rb.table_size == 0 or rb.table_size >= 2),
        f"{_join(prefix, 'table_size')}: must be 0 (automatic) or an integer >= 2, "
        f"got {rb.table_size!r}",
    )
    z = output_universe(rb)
    for k, term in enumerate(rb.output.terms):
        _require(
            bool(np.any(membership(term, z) > 0.0)),
            f"{_join(prefix, f'output.terms[{k}]')}: {term.name!r} is zero on every point of "
            f"the sampled output universe (resolution {rb.resolution})",
        )
    _require(len(rb.rules) > 0, f"{_join(prefix, 'rules')}: at least one rule is needed")
    n = len(rb.inputs)
    names = ", ".join(v.name for v in rb.inputs)
    out_terms = [t.name for t in rb.output.terms]
    for r, rule in enumerate(rb.rules):
        path = _join(prefix, f"rules[{r}]")
        _require(
            len(rule.when) == n,
            f"{path}.when: {len(rule.when)} antecedent(s) for {n} input(s) ({names})",
        )
        for i, term in enumerate(rule.when):
            var = rb.inputs[i]
            known = [t.name for t in var.terms]
            _require(
                term in known,
                f"{path}.when[{i}]: unknown term {term!r} of input {var.name!r} "
                f"(terms: {', '.join(known)})",
            )
        _require(
            rule.then in out_terms,
            f"{path}.then: unknown term {rule.then!r} of output {rb.output.name!r} "
            f"(terms: {', '.join(out_terms)})",
        )
    # Coverage: every point of the input universes must fire some rule.
    grid = _coverage_grid(rb)
    fired = rule_strengths(rb, grid).max(axis=1)
    dead = np.flatnonzero(fired <= 0.0)
    if dead.size:
        where = ", ".join(f"{v.name} = {grid[dead[0], i]:g}" for i, v in enumerate(rb.inputs))
        raise UserError(
            f"{_join(prefix, 'rules')}: no rule fires at {where} "
            f"(the rules must cover the inputs' universes)"
        )


def _coverage_grid(rb: FuzzyRuleBase) -> np.ndarray:
    n = 401 if len(rb.inputs) == 1 else 81
    axes = [np.linspace(v.universe[0], v.universe[1], n) for v in rb.inputs]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def validate_channel(
    ch: FuzzyChannel, prefix: str, disturbance_bound: float | None = None
) -> None:
    """Check one channel's scales and gain range; raise UserError naming the field.

    Args:
        ch: the channel.
        prefix: its field path, e.g. "controller.params.fuzzy.linear".
        disturbance_bound: if given, q_min must exceed it (so that sliding is kept).
    """
    for name in ("s_scale", "sdot_scale", "q_min", "q_max"):
        _check_finite(getattr(ch, name), _join(prefix, name))
    _require(ch.s_scale > 0, f"{_join(prefix, 's_scale')}: must be positive, got {ch.s_scale:g}")
    _require(
        ch.sdot_scale > 0,
        f"{_join(prefix, 'sdot_scale')}: must be positive, got {ch.sdot_scale:g}",
    )
    _require(ch.q_min >= 0, f"{_join(prefix, 'q_min')}: must be >= 0, got {ch.q_min:g}")
    _require(
        ch.q_min <= ch.q_max,
        f"{_join(prefix, 'q_min')}: {ch.q_min:g} exceeds q_max {ch.q_max:g}",
    )
    if disturbance_bound is not None:
        _require(
            ch.q_min > disturbance_bound,
            f"{_join(prefix, 'q_min')}: {ch.q_min:g} does not exceed the channel's "
            f"disturbance bound {disturbance_bound:.4g} (sliding would be lost)",
        )


def validate_config(
    config: FuzzyGainConfig,
    prefix: str = "controller.params.fuzzy",
    disturbance_bounds: tuple[float, float] | None = None,
) -> None:
    """Check a FuzzyGainConfig; raise UserError whose message names the field.

    Args:
        config: the configuration.
        prefix: its field path ("controller.params.fuzzy" in a scenario; "" for a bare file).
        disturbance_bounds: optional (linear, angular) bounds that q_min must exceed,
            e.g. from `disturbance_bounds`.
    """
    validate_rule_base(config.rule_base, _join(prefix, "rule_base"))
    lin, ang = disturbance_bounds if disturbance_bounds is not None else (None, None)
    validate_channel(config.linear, _join(prefix, "linear"), lin)
    validate_channel(config.angular, _join(prefix, "angular"), ang)


# ---------------------------------------------------------------------------------------
# Exact Mamdani inference (the reference; vectorized over inputs)
# ---------------------------------------------------------------------------------------


def membership(mf: MembershipFunction, x: np.ndarray) -> np.ndarray:
    """Membership degree of ``x`` (any shape) in ``mf``, exactly as skfuzzy's *mf."""
    x = np.asarray(x, dtype=float)
    p = mf.params
    if mf.shape == "gauss":
        return np.exp(-((x - p[0]) ** 2) / (2.0 * p[1] ** 2))
    if mf.shape == "tri":
        a, b, c = p
        left = (x - a) / (b - a) if a != b else np.zeros_like(x)
        right = (c - x) / (c - b) if b != c else np.zeros_like(x)
        y = np.where((a < x) & (x < b), left, 0.0)
        y = np.where((b < x) & (x < c), right, y)
        return np.where(x == b, 1.0, y)
    if mf.shape == "trap":
        a, b, c, d = p
        left = membership(MembershipFunction(shape="tri", params=[a, b, b]), x)
        right = membership(MembershipFunction(shape="tri", params=[c, c, d]), x)
        y = np.where(x <= b, left, np.where(x >= c, right, 1.0))
        return np.where((x < a) | (x > d), 0.0, y)
    raise ValueError(f"unknown membership shape {mf.shape!r}")


def _term_index(var: FuzzyVariable) -> dict[str, int]:
    return {t.name: k for k, t in enumerate(var.terms)}


def _clip_inputs(rb: FuzzyRuleBase, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.shape[1] != len(rb.inputs):
        raise ValueError(f"expected inputs of shape (K, {len(rb.inputs)}), got {x.shape}")
    lo = np.array([v.universe[0] for v in rb.inputs])
    hi = np.array([v.universe[1] for v in rb.inputs])
    return np.clip(x, lo, hi)


def rule_strengths(rb: FuzzyRuleBase, x: np.ndarray) -> np.ndarray:
    """Firing strength of every rule (AND = min), shape (K, R), for inputs x (K, n).

    The inputs are the normalised (abs_s[, s_sdot]) values, clipped to the universes.
    """
    x = _clip_inputs(rb, x)
    w = np.ones((x.shape[0], len(rb.rules)))
    for i, var in enumerate(rb.inputs):
        mu = np.stack([membership(t, x[:, i]) for t in var.terms], axis=1)  # (K, T_i)
        idx = _term_index(var)
        cols = np.array([idx[rule.when[i]] for rule in rb.rules], dtype=np.intp)
        np.minimum(w, mu[:, cols], out=w)
    return w


def output_universe(rb: FuzzyRuleBase) -> np.ndarray:
    """The sampled output universe: ``resolution`` points, as skfuzzy's np.linspace."""
    lo, hi = rb.output.universe
    return np.linspace(lo, hi, rb.resolution)


def mamdani_infer(rb: FuzzyRuleBase, x: np.ndarray) -> np.ndarray:
    """Exact Mamdani inference, vectorized: normalised inputs x (K, n) -> output y (K,).

    The output terms are sampled on `output_universe` and linearly interpolated between
    samples; each term is clipped at its activation (max over the rules naming it of the
    rules' min-firing strengths); the aggregate (max over terms) is evaluated on the
    sampled universe refined at every point where a term crosses its clip level, and its
    centroid is that of the piecewise-linear curve through those points. This is
    skfuzzy.control's algorithm, so results agree to rounding. Where no rule fires
    (impossible for a validated base) y is the universe's lower end.
    """
    x = _clip_inputs(rb, x)
    w = rule_strengths(rb, x)  # (K, R)
    out_idx = _term_index(rb.output)
    T = len(rb.output.terms)
    cuts = np.zeros((x.shape[0], T))
    for r, rule in enumerate(rb.rules):
        k = out_idx[rule.then]
        np.maximum(cuts[:, k], w[:, r], out=cuts[:, k])
    z = output_universe(rb)
    F = np.stack([membership(t, z) for t in rb.output.terms])  # (T, M)
    y = np.empty(x.shape[0])
    for start in range(0, x.shape[0], _EXACT_BLOCK):
        block = slice(start, start + _EXACT_BLOCK)
        y[block] = _clipped_centroid(z, F, cuts[block], rb.output.universe[0])
    return y


def _crossings(z: np.ndarray, F: np.ndarray, cuts: np.ndarray) -> np.ndarray:
    """Points where each sampled, unimodal output term crosses its cut, shape (K, 2T).

    Tri, trap and gauss terms sampled on z are non-decreasing up to their first maximum
    and non-increasing after it, so a cut level crosses each side at most once. A side
    without a crossing gives z[0], a duplicate of an existing point (harmless).
    """
    K, T = cuts.shape
    out = np.full((K, 2 * T), z[0])
    for t in range(T):
        f = F[t]
        c = cuts[:, t]
        p = int(np.argmax(f))
        # Rising side f[0..p]: first j with f[j] >= c; the crossing is in (z[j-1], z[j]].
        j = np.searchsorted(f[: p + 1], c, side="left")
        ok = (j >= 1) & (j <= p)
        j = np.where(ok, j, 1)
        lo, hi = f[j - 1], f[j]
        with np.errstate(divide="ignore", invalid="ignore"):
            pt = z[j - 1] + (c - lo) * (z[j] - z[j - 1]) / (hi - lo)
        out[:, 2 * t] = np.where(ok, pt, z[0])
        # Falling side f[p..]: mirrored, so the search runs on a non-decreasing array.
        r = f[p:][::-1]
        jr = np.searchsorted(r, c, side="left")
        ok = (jr >= 1) & (jr <= r.size - 1)
        jr = np.where(ok, jr, 1)
        i_hi = f.size - 1 - jr  # f[i_hi] >= c > f[i_hi + 1]
        a, b = f[i_hi], f[i_hi + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            pt = z[i_hi] + (a - c) * (z[i_hi + 1] - z[i_hi]) / (a - b)
        out[:, 2 * t + 1] = np.where(ok, pt, z[0])
    return out


def _clipped_centroid(z: np.ndarray, F: np.ndarray, cuts: np.ndarray, lo: float) -> np.ndarray:
    """Centroid of max_t min(cuts[:, t], F_t(z)) on z refined at the cut crossings."""
    K = cuts.shape[0]
    xs = np.concatenate([np.broadcast_to(z, (K, z.size)), _crossings(z, F, cuts)], axis=1)
    xs.sort(axis=1)
    flat = xs.ravel()
    agg = np.zeros_like(flat)
    for t in range(F.shape[0]):
        # np.interp on the sampled term, as skfuzzy's interp_membership.
        v = np.interp(flat, z, F[t]).reshape(K, -1)
        np.minimum(v, cuts[:, t : t + 1], out=v)
        np.maximum(agg, v.ravel(), out=agg)
    agg = agg.reshape(K, -1)
    x1, x2, y1, y2 = xs[:, :-1], xs[:, 1:], agg[:, :-1], agg[:, 1:]
    dx = x2 - x1
    area = 0.5 * (dx * (y1 + y2)).sum(axis=1)
    moment = (dx * (y1 * (2.0 * x1 + x2) + y2 * (x1 + 2.0 * x2))).sum(axis=1) / 6.0
    return np.where(area > 0.0, moment / np.where(area > 0.0, area, 1.0), lo)


# ---------------------------------------------------------------------------------------
# Lookup table (the fast path for the 1 kHz loop)
# ---------------------------------------------------------------------------------------


@dataclass
class FuzzyGainTable:
    """Tabulated inference on a uniform grid of the (normalised) inputs.

    ``axes[i]`` are the grid points of input i, ``values`` the exact output there, shape
    (n_0,) or (n_0, n_1); ``output_range`` the output universe [lo, hi]; for 2 inputs
    ``cells`` holds the bilinear coefficients of every grid cell (`bilinear_cells`).
    """

    axes: list[np.ndarray]
    values: np.ndarray
    output_range: tuple[float, float]
    cells: np.ndarray | None = None

    def __post_init__(self) -> None:
        if len(self.axes) == 2 and self.cells is None:
            self.cells = bilinear_cells(self.values)


def build_gain_table(rb: FuzzyRuleBase) -> FuzzyGainTable:
    """Tabulate `mamdani_infer` on a uniform grid (``rb.table_size`` points per axis)."""
    n = rb.table_size or AUTO_TABLE_SIZE[len(rb.inputs)]
    axes = [np.linspace(v.universe[0], v.universe[1], n) for v in rb.inputs]
    mesh = np.meshgrid(*axes, indexing="ij")
    grid = np.stack([m.ravel() for m in mesh], axis=1)
    values = mamdani_infer(rb, grid).reshape(mesh[0].shape)
    lo, hi = rb.output.universe
    return FuzzyGainTable(axes=axes, values=values, output_range=(float(lo), float(hi)))


def bilinear_cells(values: np.ndarray) -> np.ndarray:
    """Per-cell coefficients (v00, v01 - v00, v10 - v00, v11 - v10 - v01 + v00), (4, n1 n2).

    Cell (i, j) spans grid points i..i+1 and j..j+1; the last row and column are
    degenerate cells (edge padding) so that an index equal to n - 1 needs no special case.
    One gather per point then reads all four corners.
    """
    V = np.pad(values, ((0, 1), (0, 1)), mode="edge")
    v00, v01, v10, v11 = V[:-1, :-1], V[:-1, 1:], V[1:, :-1], V[1:, 1:]
    cells = np.stack([v00, v01 - v00, v10 - v00, v11 - v10 - v01 + v00])
    return np.ascontiguousarray(cells.reshape(4, -1))


def _bilinear(u1: np.ndarray, u2: np.ndarray, cells: np.ndarray, n1: int, n2: int) -> np.ndarray:
    """Bilinear interpolation at fractional grid indices u1 >= 0, u2 (both overwritten)."""
    # np.minimum/np.maximum with out= cost half of np.clip on short arrays.
    np.minimum(u1, n1 - 1.0, out=u1)
    np.minimum(u2, n2 - 1.0, out=u2)
    np.maximum(u2, 0.0, out=u2)
    i1 = u1.astype(np.intp)
    i2 = u2.astype(np.intp)
    u1 -= i1
    u2 -= i2
    i1 *= n2
    i1 += i2
    c00, c01, c10, c11 = np.take(cells, i1, axis=1)  # one gather of all four corners
    y = c11 * u2
    y += c10
    y *= u1
    y += c00
    c01 *= u2
    y += c01
    return y


def table_gain(table: FuzzyGainTable, x: np.ndarray) -> np.ndarray:
    """Read the table at normalised inputs x (K, n) or (K,) -> output y (K,).

    1 input: np.interp (linear); 2 inputs: bilinear. Inputs outside the grid take the
    edge value, which is the clipping of the exact inference.
    """
    x = np.asarray(x, dtype=float)
    if len(table.axes) == 1:
        return np.interp(x.reshape(-1), table.axes[0], table.values)
    a1, a2 = table.axes
    u1 = np.maximum((x[:, 0] - a1[0]) * ((a1.size - 1) / (a1[-1] - a1[0])), 0.0)
    u2 = (x[:, 1] - a2[0]) * ((a2.size - 1) / (a2[-1] - a2[0]))
    return _bilinear(u1, u2, table.cells, a1.size, a2.size)


def normalise_inputs(
    rb: FuzzyRuleBase, ch: FuzzyChannel, s: np.ndarray, sdot: np.ndarray | None = None
) -> np.ndarray:
    """Physical (s, s') -> the rule base's normalised inputs (K, n), clipped.

    abs_s = |s| / s_scale; s_sdot = s s' / (s_scale sdot_scale).
    """
    s = np.asarray(s, dtype=float).reshape(-1)
    cols = [np.abs(s) / ch.s_scale]
    if len(rb.inputs) == 2:
        if sdot is None:
            raise ValueError("this rule base has the input s_sdot: pass sdot")
        sdot = np.asarray(sdot, dtype=float).reshape(-1)
        cols.append(s * sdot / (ch.s_scale * ch.sdot_scale))
    return _clip_inputs(rb, np.stack(cols, axis=1))


def gain_from_output(
    ch: FuzzyChannel, y: np.ndarray, output_range: tuple[float, float]
) -> np.ndarray:
    """Map the defuzzified output y to q = q_min + (q_max - q_min) (y - lo) / (hi - lo)."""
    lo, hi = output_range
    return ch.q_min + (ch.q_max - ch.q_min) * (np.asarray(y) - lo) / (hi - lo)


def switching_gain(
    ch: FuzzyChannel, table: FuzzyGainTable, s: np.ndarray, sdot: np.ndarray | None = None
) -> np.ndarray:
    """q(t) of Eq. (16) for every robot: normalise, read the table, map to [q_min, q_max].

    Args:
        ch: the channel (scales and gain range).
        table: from `build_gain_table`.
        s: sliding variables, shape (N,) [m/s or rad/s].
        sdot: their time derivatives (N,), needed by a 2-input table.

    For the hot loop prefer `FuzzyGainSchedule`, which folds the scales into the table.
    """
    s = np.asarray(s, dtype=float).reshape(-1)
    if len(table.axes) == 1:
        y = np.interp(np.abs(s) / ch.s_scale, table.axes[0], table.values)
    else:
        if sdot is None:
            raise ValueError("this table has the input s_sdot: pass sdot")
        x = np.stack([np.abs(s) / ch.s_scale, s * sdot / (ch.s_scale * ch.sdot_scale)], axis=1)
        y = table_gain(table, x)
    return gain_from_output(ch, y, table.output_range)


class FuzzyGainSchedule:
    """The fast q(t) of one channel (Eq. (16), Fig. 6): the table in physical units.

    The scales and the [q_min, q_max] map are folded into the table once, so a call is
    one np.abs and one np.interp (1 input) or about fifteen vector operations and one
    gather (2 inputs).

    Args:
        channel: scales and gain range of the loop.
        table: from `build_gain_table(rule_base)`.
    """

    def __init__(self, channel: FuzzyChannel, table: FuzzyGainTable) -> None:
        self.channel = channel
        self.table = table
        self.num_inputs = len(table.axes)
        self._q = np.ascontiguousarray(gain_from_output(channel, table.values, table.output_range))
        a1 = table.axes[0]
        self._s_grid = a1 * channel.s_scale
        if self.num_inputs == 2:
            a2 = table.axes[1]
            self._shape = (a1.size, a2.size)
            self._cells = bilinear_cells(self._q)
            # Fractional grid indices: u1 = |s| k1 + o1, u2 = s s' k2 + o2.
            self._k1 = (a1.size - 1) / ((a1[-1] - a1[0]) * channel.s_scale)
            self._o1 = -a1[0] * (a1.size - 1) / (a1[-1] - a1[0])
            ss = channel.s_scale * channel.sdot_scale
            self._k2 = (a2.size - 1) / ((a2[-1] - a2[0]) * ss)
            self._o2 = -a2[0] * (a2.size - 1) / (a2[-1] - a2[0])

    @property
    def q_range(self) -> tuple[float, float]:
        """The smallest and largest gain the table can return."""
        return float(self._q.min()), float(self._q.max())

    def __call__(self, s: np.ndarray, sdot: np.ndarray | None = None) -> np.ndarray:
        """q for sliding variables s (N,) [and their derivatives sdot (N,)]."""
        if self.num_inputs == 1:
            return np.interp(np.abs(s), self._s_grid, self._q)
        if sdot is None:
            raise ValueError("this schedule has the input s_sdot: pass sdot")
        u1 = np.abs(s)
        u1 *= self._k1
        if self._o1:  # a universe of abs_s not starting at 0
            u1 += self._o1
            np.maximum(u1, 0.0, out=u1)
        u2 = np.multiply(s, sdot)
        u2 *= self._k2
        u2 += self._o2
        return _bilinear(u1, u2, self._cells, *self._shape)
