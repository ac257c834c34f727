"""What `tune` searches and how it scores a trial: pure, no Optuna study, no simulation.

* The search space comes from a block's config dataclass (docs/tuning.md): a field whose
  metadata carries a `formation_drake.blocks.SearchRange` is searched, a list field
  element by element (``loop_gains[0]``), a nested config's field by its dotted path
  (``fuzzy.q_max[1]``). A ``--space FILE.yaml`` mapping overrides or narrows a declared
  range, adds one to a field that declares none, or (``false``) leaves a field out.
* An objective is a metric of metrics.json (``mean.ave_c``; a bare ``ave_c`` is the
  formation mean), a weighted sum (``ave_c + 1e-4*tv_torque``), minimised unless it
  starts with ``max:``. A constraint is ``EXPR OP NUMBER`` with OP one of <=, >=, <, >,
  ==, and must hold on every training seed.
* A trial is the mean of each objective over the training seeds. A failed or diverged
  run fails the trial; a run with a safety violation, or a constraint that does not
  hold, prunes it (`score_trial`). Both are kept in the study and in trials.csv.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import operator
import re
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from formation_drake.errors import UserError
from formation_drake.evaluation.metrics import DISPLAY, PER_ROBOT_METRICS
from formation_drake.evaluation.safety import SAFETY_KEYS
from formation_drake.formats.yaml_numbers import load_yaml
from formation_drake.search_range import SEARCH_METADATA, SearchRange

if TYPE_CHECKING:  # the study's setup, a verb-level type; only its fields are read here
    from formation_drake.tuning.optuna_study import TuneSetup

# The scalar entries of metrics.json's "formation" group (metrics.compute_metrics).
FORMATION_METRICS = (
    "min_distance",
    "max_abs_torque",
    "tracking_start",
    "averaged_from",
    "duration",
)
# Trial states of `score_trial` (Optuna's names).
COMPLETE, PRUNED, FAIL = "COMPLETE", "PRUNED", "FAIL"


# ----------------------------------------------------------------------- search space


@dataclass(frozen=True)
class Parameter:
    """One searched scalar of a block's config.

    Args:
        path: its name in the study and in --space: ``k_x``, ``loop_gains[0]``,
            ``fuzzy.q_max[1]``.
        range: where it is searched.
        default: the block's default value.
    """

    path: str
    range: SearchRange
    default: object

    def distribution(self):
        """The Optuna distribution of this parameter."""
        import optuna

        r = self.range
        if r.choices:
            return optuna.distributions.CategoricalDistribution(list(r.choices))
        if r.integer:
            return optuna.distributions.IntDistribution(int(r.low), int(r.high), log=r.log)
        return optuna.distributions.FloatDistribution(float(r.low), float(r.high), log=r.log)

    def contains(self, value: object) -> bool:
        """Whether `value` (the default, usually) lies in this parameter's range."""
        r = self.range
        if r.choices:
            return value in r.choices
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        return r.low <= value <= r.high and (not r.integer or float(value).is_integer())


@dataclass(frozen=True)
class _Leaf:
    """A scalar of a config: its default, Python type and declared range (or None)."""

    default: object
    kind: type
    range: SearchRange | None


def _field_default(f: dataclasses.Field) -> object:
    if f.default is not dataclasses.MISSING:
        return copy.deepcopy(f.default)
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def config_leaves(config_type: type, defaults: object = None) -> dict[str, _Leaf]:
    """Every scalar of a config dataclass by path (``k_x``, ``gains[1]``, ``a.b[0]``).

    Args:
        config_type: the block's config dataclass.
        defaults: an instance to take the defaults (and list lengths) from; None: the
            dataclass's own defaults.
    """
    out: dict[str, _Leaf] = {}

    def walk(tp: type, value: object, prefix: str) -> None:
        tp_hints = typing.get_type_hints(tp)
        for f in dataclasses.fields(tp):
            path = f"{prefix}{f.name}"
            default = getattr(value, f.name) if value is not None else _field_default(f)
            sub = tp_hints.get(f.name, f.type)
            search = f.metadata.get(SEARCH_METADATA)
            if dataclasses.is_dataclass(sub):
                walk(sub, default, f"{path}.")
            elif typing.get_origin(sub) is list:
                (item,) = typing.get_args(sub) or (float,)
                for i, v in enumerate(default or []):
                    if not isinstance(v, list | dict):
                        out[f"{path}[{i}]"] = _Leaf(v, _scalar_type(item), search)
            elif typing.get_origin(sub) is dict:
                continue  # a free mapping has no fixed scalars to search
            else:
                out[path] = _Leaf(default, _scalar_type(sub), search)

    walk(config_type, defaults, "")
    return out


def _scalar_type(tp: object) -> type:
    return tp if isinstance(tp, type) else object


def declared_space(config_type: type, defaults: object = None) -> list[Parameter]:
    """The parameters a config dataclass declares a search range for, in field order."""
    return [
        Parameter(path, leaf.range, leaf.default)
        for path, leaf in config_leaves(config_type, defaults).items()
        if leaf.range is not None
    ]


def _range_from(spec: object, base: SearchRange | None, where: str) -> SearchRange | None:
    """A --space entry over the declared range; None: not searched."""
    if spec is False or spec is None:
        return None
    if isinstance(spec, list):
        if len(spec) != 2:
            raise UserError(f"{where}: expected [low, high] or a mapping, got {spec!r}")
        spec = {"low": spec[0], "high": spec[1]}
    if not isinstance(spec, dict):
        raise UserError(
            f"{where}: expected a mapping {{low, high, log, integer}} or {{choices: [...]}}, "
            f"[low, high], or false, got {spec!r}"
        )
    known = ("low", "high", "log", "integer", "choices")
    for key in spec:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UserError(f"{where}.{key}: unknown key{hint}; known: {', '.join(known)}")
    fields = dataclasses.asdict(base) if base is not None else {}
    if "choices" in spec:
        fields = {"choices": spec["choices"]}
    elif "low" in spec or "high" in spec:
        fields.pop("choices", None)
    fields.update({k: v for k, v in spec.items() if k != "choices"})
    choices = fields.get("choices") or ()
    if choices:
        if not isinstance(choices, list | tuple) or not choices:
            raise UserError(f"{where}.choices: expected a non-empty list, got {choices!r}")
        return SearchRange(choices=tuple(choices))
    for key in ("low", "high"):
        if key not in fields or fields[key] is None:
            raise UserError(
                f"{where}: the parameter declares no search range; give {key} (and the other "
                "bound) or choices"
            )
        value = fields[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{where}.{key}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise UserError(f"{where}.{key}: must be finite, got {value!r}")
    for key in ("log", "integer"):
        if not isinstance(fields.get(key, False), bool):
            raise UserError(f"{where}.{key}: expected true or false, got {fields[key]!r}")
    low, high = float(fields["low"]), float(fields["high"])
    if not low < high:
        raise UserError(f"{where}: low {low:g} must be below high {high:g}")
    if fields.get("log") and low <= 0:
        raise UserError(f"{where}: a log range needs low > 0, got {low:g}")
    return SearchRange(low, high, bool(fields.get("log")), bool(fields.get("integer")))


def read_space_file(path: str | Path, option: str = "--space") -> dict:
    """The mapping of a --space YAML file; UserError (naming `option`) if unreadable."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{option}: no such file {str(p)!r}")
    try:
        data = load_yaml(p.read_text())
    except yaml.YAMLError as e:
        raise UserError(f"{option}: {p}: not valid YAML: {str(e).splitlines()[0]}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UserError(f"{option}: {p}: expected a mapping of parameter -> range")
    return data


def search_space(
    config_type: type,
    space: Mapping[str, object] | None = None,
    defaults: object = None,
    where: str = "--space",
    block: str = "block",
    bounds: Mapping[str, float] | None = None,
    option: str = "--controller",
    space_advice: str = "give ranges with --space FILE.yaml",
) -> list[Parameter]:
    """The parameters to search: the declared ranges, with `space` applied over them.

    A declared range with a stability condition (`SearchRange.above`) starts above the
    condition's bound in `bounds` (docs/tuning.md, "Stability conditions"), unless
    `space` gives that parameter's `low` itself.

    Args:
        config_type: the block's config dataclass.
        space: a --space mapping: parameter path (``k_x``, ``loop_gains[1]``, or a list
            field ``loop_gains`` for all its elements) -> ``{low, high, log, integer}``,
            ``{choices: [...]}``, ``[low, high]`` or ``false`` (not searched).
        defaults: an instance to take defaults from (None: the dataclass's).
        where: the prefix of error messages (``--space FILE``).
        block: the block's name, for error messages.
        bounds: the scenario's disturbance bounds by channel (`scenario_disturbance_bounds`);
            None: the stability conditions are not applied.
        option: the option that names the block (``--controller``), for the error of a
            block with nothing to search.
        space_advice: how to give ranges with a space file, in that error.

    Raises:
        UserError: an unknown parameter, a bad range (low >= high, ...), a parameter
            without any range, a stability bound above a range, or nothing to search.
    """
    leaves = config_leaves(config_type, defaults)
    ranges: dict[str, SearchRange | None] = {p: leaf.range for p, leaf in leaves.items()}
    given_low: set[str] = set()
    for key, spec in (space or {}).items():
        key = str(key)
        targets = [key] if key in leaves else [p for p in leaves if p.startswith(f"{key}[")]
        if not targets:
            close = difflib.get_close_matches(key, list(leaves), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            known = ", ".join(_field_names(leaves)) or "none"
            raise UserError(
                f"{where}: {key}: block {block!r} has no such parameter{hint} (known: {known})"
            )
        for path in targets:
            ranges[path] = _range_from(spec, leaves[path].range, f"{where}: {path}")
            if isinstance(spec, list) or (isinstance(spec, dict) and "low" in spec):
                given_low.add(path)
    if bounds is not None:
        for c in stability_conditions(config_type, defaults, bounds):
            r = ranges.get(c.path)
            if r is None or r.choices or c.path in given_low:
                continue
            ranges[c.path] = c.respected_by(r, f"{where}: {c.path}")
    params = [
        Parameter(path, r, leaves[path].default) for path, r in ranges.items() if r is not None
    ]
    for p in params:
        kind = leaves[p.path].kind
        if not p.range.choices and kind not in (int, float):
            raise UserError(
                f"{where}: {p.path}: is a {kind.__name__} parameter; give it choices, not a range"
            )
        if p.range.integer is False and kind is int and not p.range.choices:
            raise UserError(f"{where}: {p.path}: is an integer parameter; add integer: true")
    if not params:
        names = _field_names(leaves)
        short = (
            f"params={{{names[0]!r}: (default, low, high)}} in its @block, or " if names else ""
        )
        raise UserError(
            f"{option}: block {block!r} declares no search range for any of its "
            f"parameters ({', '.join(names) or 'none'}); declare them ({short}"
            f"searchable(low, high) in its config) or {space_advice} (docs/tuning.md)"
        )
    return params


# ---------------------------------------------------------------- stability conditions

# The channels of a two-channel list field (constant_gain, boundary_layer), by index.
CHANNELS = ("linear", "angular")
CHANNEL_UNITS = {"linear": "m/s^2", "angular": "rad/s^2"}
STABILITY_DOCS = 'docs/fuzzy_gain.md, "Why q_min and q_max"'


def scenario_disturbance_bounds(scenario: object) -> dict[str, float]:
    """Each channel's disturbance bound in a scenario: ``{"linear": D_v, "angular": D_w}``.

    `formation_drake.laws.fuzzy_rules.disturbance_bounds` of the scenario's robot with the
    paper's |d_R + d_L|, |d_R - d_L| <= 2 N m times ``disturbance.scale``
    (docs/fuzzy_gain.md, "Why q_min and q_max").

    Args:
        scenario: a validated `formation_drake.scenario.Scenario` (overrides applied).
    """
    from formation_drake.laws.fuzzy_rules import disturbance_bounds

    p = scenario.robot
    peak = 2.0 * abs(float(scenario.disturbance.scale))
    linear, angular = disturbance_bounds(
        p.mass, p.inertia, p.wheel_inertia, p.wheel_radius, p.half_wheelbase, peak, peak
    )
    return {"linear": float(linear), "angular": float(angular)}


def channel_of(path: str) -> str | None:
    """The speed channel a parameter belongs to: the last ``linear``/``angular`` part of
    its path (``fuzzy.angular.q_min``), else element 0/1 of a list (``constant_gain[1]``
    is angular); None if neither."""
    parts = [p for p in re.split(r"[.\[\]]+", path) if p]
    for part in reversed(parts):
        if part in CHANNELS:
            return part
    m = re.search(r"\[(\d+)\]$", path)
    if m and int(m.group(1)) < len(CHANNELS):
        return CHANNELS[int(m.group(1))]
    return None


@dataclass(frozen=True)
class StabilityCondition:
    """A parameter that must exceed a bound: ``fuzzy.linear.q_min > 0.5 m/s^2``.

    Args:
        path: the parameter (as in the search space).
        bound: the value it must exceed.
        channel: the speed channel (``linear`` or ``angular``).
        name: the condition's name (`SearchRange.above`).
    """

    path: str
    bound: float
    channel: str
    name: str = "disturbance_bound"

    @property
    def unit(self) -> str:
        """The bound's unit (the channel's acceleration)."""
        return CHANNEL_UNITS[self.channel]

    def holds(self, value: object) -> bool:
        """Whether `value` exceeds the bound."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        return float(value) > self.bound

    def text(self) -> str:
        """``fuzzy.linear.q_min > 0.5 m/s^2 (the linear channel's disturbance bound)``."""
        return (
            f"{self.path} > {self.bound:.4g} {self.unit} (the {self.channel} channel's "
            f"disturbance bound; {STABILITY_DOCS})"
        )

    def respected_by(self, r: SearchRange, where: str) -> SearchRange:
        """`r` with its low end raised just above the bound (unchanged if already above).

        Raises:
            UserError: the bound is not below the range's high end.
        """
        if r.low > self.bound:
            return r
        if not self.bound < r.high:
            raise UserError(
                f"{where}: the scenario's {self.channel} disturbance bound "
                f"{self.bound:.4g} {self.unit}, which this parameter must exceed, is not "
                f"below the searched high {r.high:g}; give a range with --space "
                "(docs/tuning.md)"
            )
        low = math.nextafter(self.bound, math.inf)
        return dataclasses.replace(r, low=max(low, math.nextafter(0.0, 1.0)))


def stability_conditions(
    config_type: type, defaults: object, bounds: Mapping[str, float]
) -> list[StabilityCondition]:
    """The stability conditions of a config's parameters (`SearchRange.above`), with the
    bounds of the scenario (`scenario_disturbance_bounds`), searched or not.

    Raises:
        UserError: a condition of an unknown name, or on a parameter of no channel.
    """
    out = []
    for path, leaf in config_leaves(config_type, defaults).items():
        name = leaf.range.above if leaf.range is not None else ""
        if not name:
            continue
        if name != "disturbance_bound":
            raise UserError(
                f"{path}: unknown stability condition {name!r} (known: disturbance_bound)"
            )
        channel = channel_of(path)
        if channel is None:
            raise UserError(
                f"{path}: declares above='disturbance_bound' but names no channel (a "
                "'linear' or 'angular' part of its path, or element 0/1 of a list)"
            )
        out.append(StabilityCondition(path, float(bounds[channel]), channel, name))
    return out


def _field_names(leaves: Mapping[str, _Leaf]) -> list[str]:
    return list(dict.fromkeys(re.sub(r"\[\d+\]$", "", p) for p in leaves))


_PATH_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def params_tree(values: Mapping[str, object], defaults: Mapping[str, object]) -> dict:
    """Sampled scalars by path -> the nested params mapping of a block spec.

    Only the top-level fields that hold a searched value appear; a list field is whole
    (its other elements at their defaults), a nested config holds only the fields that
    were searched. ``{"gains[1]": 5.0}`` with defaults ``{"gains": [1, 2]}`` ->
    ``{"gains": [1, 5.0]}``.

    Args:
        values: path -> value (a trial's params).
        defaults: the block's defaults as a nested mapping (`dataclasses.asdict`).
    """
    out: dict = {}
    for path, value in values.items():
        parts = path.split(".")
        node, base = out, defaults
        for i, part in enumerate(parts):
            m = _PATH_PART.match(part)
            if m is None:
                raise ValueError(f"bad parameter path {path!r}")
            name, index = m.group(1), m.group(2)
            last = i == len(parts) - 1
            sub = base.get(name) if isinstance(base, Mapping) else None
            if index is not None:
                if name not in node:
                    node[name] = copy.deepcopy(list(sub or []))
                node[name][int(index)] = value
                break
            if last:
                node[name] = value
            else:
                node = node.setdefault(name, {})
                base = sub
    return out


def flat_values(tree: Mapping[str, object], prefix: str = "") -> dict[str, object]:
    """The inverse of `params_tree` for scalars and lists: ``{"a": {"b": [1, 2]}}`` ->
    ``{"a.b[0]": 1, "a.b[1]": 2}``."""
    out: dict[str, object] = {}
    for key, value in tree.items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flat_values(value, f"{path}."))
        elif isinstance(value, list):
            for i, v in enumerate(value):
                out[f"{path}[{i}]"] = v
        else:
            out[path] = value
    return out


# ------------------------------------------------------------------ metrics, objectives


def _alias(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def known_metrics() -> list[str]:
    """Every scalar metric a run writes, as ``group.name``."""
    return (
        [f"mean.{m}" for m in PER_ROBOT_METRICS]
        + [f"formation.{m}" for m in FORMATION_METRICS]
        + [f"safety.{m}" for m in SAFETY_KEYS]
    )


def _aliases() -> dict[str, str]:
    """Bare names and display labels -> ``group.name`` (``ave_c``,
    ``torque_total_variation`` -> ``mean.tv_torque``)."""
    out = {m: f"mean.{m}" for m in PER_ROBOT_METRICS}
    out.update({_alias(d.label): f"mean.{d.name}" for d in DISPLAY})
    for m in FORMATION_METRICS:
        out.setdefault(m, f"formation.{m}")
    for m in SAFETY_KEYS:
        out.setdefault(m, f"safety.{m}")
    return out


def resolve_metric(name: str, option: str) -> str:
    """``ave_c`` | ``mean.ave_c`` | ``torque_total_variation`` -> the ``group.name`` column.

    Raises:
        UserError: ``<option>: unknown metric 'x' (did you mean ...?)``.
    """
    name = name.strip()
    known = known_metrics()
    if name in known:
        return name
    aliases = _aliases()
    if name in aliases:
        return aliases[name]
    close = difflib.get_close_matches(name, [*known, *aliases], n=2)
    hint = f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""
    raise UserError(
        f"{option}: unknown metric {name!r}{hint}; a metric is group.name with group mean, "
        "formation or safety (metrics.json; docs/tuning.md)"
    )


@dataclass(frozen=True)
class Expression:
    """A weighted sum of metrics: sum of weight * metric (metric as ``group.name``)."""

    terms: tuple[tuple[float, str], ...]
    text: str

    def evaluate(self, row: Mapping[str, object]) -> float:
        """The value on one results row; NaN if a metric is missing or not finite."""
        total = 0.0
        for weight, metric in self.terms:
            value = row.get(metric)
            if isinstance(value, bool) or not isinstance(value, int | float):
                return math.nan
            total += weight * float(value)
        return total

    def missing(self, row: Mapping[str, object]) -> list[str]:
        """The metrics of this expression a row lacks (or holds as non-finite)."""
        out = []
        for _, metric in self.terms:
            value = row.get(metric)
            if not isinstance(value, int | float) or not math.isfinite(float(value)):
                out.append(metric)
        return out


_NUMBER = r"[0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?"
_TERM = re.compile(
    rf"^\s*(?:(?P<coef>{_NUMBER})\s*\*\s*)?(?P<metric>[A-Za-z_][A-Za-z0-9_.]*)"
    rf"(?:\s*\*\s*(?P<coef2>{_NUMBER}))?\s*$"
)


def parse_expression(text: str, option: str) -> Expression:
    """``ave_c + 1e-4*tv_torque - 0.5*formation.min_distance`` -> an `Expression`."""
    body = text.strip()
    if not body:
        raise UserError(f"{option}: empty expression")
    pieces = re.split(r"(?<![eE])([+-])", body)
    terms: list[tuple[float, str]] = []
    sign = 1.0
    if pieces and pieces[0].strip() == "":
        pieces = pieces[1:]
        sign = -1.0 if pieces and pieces[0] == "-" else 1.0
        pieces = pieces[1:]
    for i, piece in enumerate(pieces):
        if i % 2 == 1:
            sign = -1.0 if piece == "-" else 1.0
            continue
        m = _TERM.match(piece)
        if m is None:
            raise UserError(
                f"{option}: cannot parse {text!r}: expected metric or weight*metric terms "
                "joined by + or - (e.g. 'ave_c + 1e-4*tv_torque')"
            )
        coef = float(m.group("coef") or m.group("coef2") or 1.0)
        terms.append((sign * coef, resolve_metric(m.group("metric"), option)))
    return Expression(tuple(terms), body)


@dataclass(frozen=True)
class Objective:
    """One objective: an expression to minimise (or maximise), averaged over seeds."""

    expression: Expression
    maximize: bool = False

    @property
    def text(self) -> str:
        """The objective as given (``max:`` kept)."""
        return ("max:" if self.maximize else "") + self.expression.text

    @property
    def direction(self) -> str:
        """Optuna's direction name."""
        return "maximize" if self.maximize else "minimize"


def parse_objective(text: str, option: str = "--objective") -> Objective:
    """``[max:]EXPR`` -> an `Objective`."""
    body = text.strip()
    maximize = False
    for prefix in ("max:", "maximize:"):
        if body.startswith(prefix):
            body, maximize = body[len(prefix) :], True
    for prefix in ("min:", "minimize:"):
        if body.startswith(prefix):
            body = body[len(prefix) :]
    return Objective(parse_expression(body, option), maximize)


_OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le,
    ">=": operator.ge,
    "==": operator.eq,
    "<": operator.lt,
    ">": operator.gt,
}
_CONSTRAINT = re.compile(rf"^(?P<lhs>.+?)\s*(?P<op><=|>=|==|<|>)\s*(?P<rhs>[-+]?{_NUMBER})\s*$")


@dataclass(frozen=True)
class Constraint:
    """``EXPR OP BOUND``, checked on every training seed."""

    expression: Expression
    op: str
    bound: float
    text: str

    def holds(self, row: Mapping[str, object]) -> bool:
        """Whether the constraint holds on one run's row (False if a metric is missing)."""
        value = self.expression.evaluate(row)
        return math.isfinite(value) and _OPS[self.op](value, self.bound)


def parse_constraint(text: str, option: str = "--constraint") -> Constraint:
    """``'tv_torque<=3000'`` -> a `Constraint`; UserError naming `option` if it does not parse."""
    m = _CONSTRAINT.match(text.strip())
    if m is None or re.search(r"[<>=!]", m.group("lhs")):
        raise UserError(
            f"{option}: cannot parse {text!r}: expected EXPR OP NUMBER with OP one of "
            "<=, >=, <, >, == (e.g. 'tv_torque<=3000', 'safety.violation==0')"
        )
    expr = parse_expression(m.group("lhs"), option)
    return Constraint(expr, m.group("op"), float(m.group("rhs")), text.strip())


# ------------------------------------------------------------------------------ scoring


@dataclass
class TrialScore:
    """What one trial's training runs give: its state, values and why it is not complete.

    Args:
        state: COMPLETE, PRUNED (a safety violation or a constraint that does not hold)
            or FAIL (a run failed, or a metric of an objective is missing).
        values: the objectives' means over the seeds (NaN where not computable).
        per_seed: objective values per seed, seed -> [value per objective].
        reason: one line on why the trial is pruned or failed ("" if complete).
    """

    state: str
    values: list[float]
    per_seed: dict[int, list[float]]
    reason: str = ""


def score_trial(
    rows: Sequence[Mapping[str, object]],
    objectives: Sequence[Objective],
    constraints: Sequence[Constraint] = (),
    prune_unsafe: bool = True,
) -> TrialScore:
    """Score a trial from its runs' rows (one per training seed; `batch.run_one` rows).

    With `prune_unsafe` off, a safety violation does not prune the trial; it is named in
    the reason of a complete trial.
    """
    per_seed: dict[int, list[float]] = {}
    failures, unsafe, broken, missing = [], [], [], []
    for row in rows:
        seed = int(row.get("seed") or 0)
        if row.get("status") != "ok":
            failures.append(f"seed {seed}: {row.get('error') or 'failed'}")
            continue
        per_seed[seed] = [o.expression.evaluate(row) for o in objectives]
        for o in objectives:
            for metric in o.expression.missing(row):
                missing.append(f"seed {seed}: {metric} is missing or not finite")
        if row.get("safety.violation"):
            unsafe.append(f"seed {seed}: safety violation (docs/safety.md)")
        for c in constraints:
            if not c.holds(row):
                value = c.expression.evaluate(row)
                broken.append(f"seed {seed}: {c.text} does not hold ({value:.6g})")
    values = [
        math.fsum(v[i] for v in per_seed.values()) / len(per_seed) if per_seed else math.nan
        for i in range(len(objectives))
    ]
    if failures:
        return TrialScore(FAIL, values, per_seed, "; ".join(failures))
    if missing:
        return TrialScore(FAIL, values, per_seed, "; ".join(missing))
    if not prune_unsafe:
        unsafe, allowed = [], unsafe
    else:
        allowed = []
    if unsafe or broken:
        return TrialScore(PRUNED, values, per_seed, "; ".join(unsafe + broken))
    return TrialScore(COMPLETE, values, per_seed, "; ".join(f"{u} (allowed)" for u in allowed))


def pareto_front(points: Sequence[Sequence[float]], maximize: Sequence[bool]) -> list[int]:
    """Indices of the non-dominated points (each objective minimised unless maximised)."""
    signed = [[-v if mx else v for v, mx in zip(p, maximize, strict=True)] for p in points]
    front = []
    for i, p in enumerate(signed):
        dominated = any(
            all(a <= b for a, b in zip(q, p, strict=True))
            and any(a < b for a, b in zip(q, p, strict=True))
            for j, q in enumerate(signed)
            if j != i
        )
        if not dominated:
            front.append(i)
    return front


def knee_point(points: Sequence[Sequence[float]], maximize: Sequence[bool]) -> int:
    """The index of the Pareto point nearest the ideal point, each objective scaled to
    [0, 1] over the front (ties: the lowest index). One point: 0."""
    front = pareto_front(points, maximize)
    signed = [[-v if mx else v for v, mx in zip(points[i], maximize, strict=True)] for i in front]
    lows = [min(col) for col in zip(*signed, strict=True)]
    highs = [max(col) for col in zip(*signed, strict=True)]

    def distance(p: list[float]) -> float:
        return math.fsum(
            ((v - lo) / (hi - lo)) ** 2 if hi > lo else 0.0
            for v, lo, hi in zip(p, lows, highs, strict=True)
        )

    best = min(range(len(front)), key=lambda k: (distance(signed[k]), front[k]))
    return front[best]


# ------------------------------------------------------------- trials of a study


def counted(trial) -> bool:
    """Whether a trial counts against the budget: finished, not interrupted, not refused
    by the block and not a repeat of an earlier trial's parameters (docs/tuning.md,
    "Repeated parameters").

    Args:
        trial: an Optuna trial (FrozenTrial).
    """
    import optuna

    state = trial.state
    if state == optuna.trial.TrialState.FAIL and trial.user_attrs.get("interrupted"):
        return False
    if trial.user_attrs.get("invalid") or trial.user_attrs.get("duplicate_of") is not None:
        return False
    return state in (
        optuna.trial.TrialState.COMPLETE,
        optuna.trial.TrialState.PRUNED,
        optuna.trial.TrialState.FAIL,
    )


def complete_trials(study) -> list:
    """The study's complete trials, in order, without the repeats of an earlier trial's
    parameters: each evaluated parameter set once (docs/tuning.md, "Repeated parameters").

    Args:
        study: the Optuna study.
    """
    import optuna

    return [
        t
        for t in study.get_trials(deepcopy=False)
        if t.state == optuna.trial.TrialState.COMPLETE and t.user_attrs.get("duplicate_of") is None
    ]


def trial_counts(study) -> dict[str, int]:
    """How many trials of each kind: COMPLETE, PRUNED, FAIL (run), REFUSED (by the
    block, no run) and REPEATED (an earlier trial's parameters again, no run).

    Args:
        study: the Optuna study.
    """
    counts: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        key = t.state.name
        if t.user_attrs.get("invalid"):
            key = "REFUSED"
        elif t.user_attrs.get("duplicate_of") is not None:
            key = "REPEATED"
        counts[key] = counts.get(key, 0) + 1
    return counts


def selected_values(setup: TuneSetup, best) -> dict[str, object]:
    """Every scalar of the block's params at the selection (path -> value): the searched
    ones as selected, the others as the runs have them (overrides applied).

    Args:
        setup: the study's setup.
        best: the selected trial (None: the block's params alone).
    """
    flat = flat_values(setup.run_params or setup.defaults)
    if best is not None:
        flat.update({p.path: best.params[p.path] for p in setup.parameters})
    return flat


def is_default_selection(setup: TuneSetup, best) -> bool:
    """Whether the selected trial's parameters are the block's defaults (docs/tuning.md,
    "Outputs").

    Args:
        setup: the study's setup.
        best: the selected trial (None: False).
    """
    if best is None:
        return False
    defaults = setup.default_values()
    return all(best.params[p.path] == defaults[p.path] for p in setup.parameters)


def broken_conditions(setup: TuneSetup, best) -> list[tuple[StabilityCondition, object]]:
    """The stability conditions the selection breaks, with the selected value
    (docs/tuning.md, "Stability conditions").

    Args:
        setup: the study's setup (its `conditions`).
        best: the selected trial (None: the block's params alone).
    """
    values = selected_values(setup, best)
    return [(c, values.get(c.path)) for c in setup.conditions if not c.holds(values.get(c.path))]
