"""Typed configuration: raw YAML checked against a dataclass, errors naming the field.

The scenario (`formation_drake.scenario.Scenario`) and every block's parameters
(``controller.params``, ``plant.params``; a block's config dataclass, docs/extending.md)
are checked by the same walk: an unknown key gets its near match and the known keys, a
value of the wrong type its dotted path (``controller.params.loop_gains[1]: expected a
number, got 'x'``). `build_config` then makes the dataclass from its defaults updated by
the raw values, so a mapping sets only the fields it names, at any depth.

Field types understood: float, int, bool, str, `typing.Literal` of strings or numbers, an
`enum.Enum` (given by value), ``list[T]``, ``dict[str, T]``, a bare ``dict`` (a free
mapping), nested dataclasses and ``T | None``.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import math
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

from formation_drake.errors import UserError

# (dotted key) -> message, or None: a key that moved (`scenario.moved_field_message`).
Moved = Callable[[str], str | None]


def type_name(tp: object) -> str:
    """A short readable name of a field type."""
    return getattr(tp, "__name__", str(tp))


def _optional_inner(tp: object) -> object | None:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return None


def check_value(
    value: object, tp: object, path: str, moved: Moved | None = None, owner: str | None = None
) -> None:
    """Check raw YAML `value` against type `tp`; UserError naming `path` in one line.

    Args:
        value: as `formation_drake.formats.yaml_numbers.load_yaml` gives it.
        tp: the field's type.
        path: the dotted path shown in errors.
        moved: looks a key up among fields that moved (message) before "unknown key".
        owner: the block whose parameters these are (the unknown-key message names it).
    """
    inner = _optional_inner(tp)
    if inner is not None:
        if value is None:
            return
        tp = inner
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise UserError(f"{path}: expected a mapping of {type_name(tp)} fields, got {value!r}")
        check_mapping(value, tp, path, moved, owner)
    elif origin is list:
        if not isinstance(value, list):
            raise UserError(f"{path}: expected a list, got {value!r}")
        (item_tp,) = typing.get_args(tp)
        for i, item in enumerate(value):
            check_value(item, item_tp, f"{path}[{i}]", moved, owner)
    elif origin is dict:
        if not isinstance(value, dict):
            raise UserError(f"{path}: expected a mapping of names to values, got {value!r}")
        _, item_tp = typing.get_args(tp)
        for key, item in value.items():
            if not isinstance(key, str):
                raise UserError(f"{path}: keys must be names, got {key!r}")
            check_value(item, item_tp, f"{path}.{key}", moved, owner)
    elif tp is dict:
        if not isinstance(value, dict):
            raise UserError(f"{path}: expected a mapping, got {value!r}")
    elif origin is typing.Literal:
        choices = typing.get_args(tp)
        if value not in choices or isinstance(value, bool) != any(
            isinstance(c, bool) for c in choices
        ):
            known = ", ".join(map(str, choices))
            raise UserError(f"{path}: unknown {value!r} (known: {known})")
    elif isinstance(tp, type) and issubclass(tp, enum.Enum):
        known = [m.value for m in tp]
        if value not in known:
            raise UserError(f"{path}: unknown {value!r} (known: {', '.join(map(str, known))})")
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


def text_field_paths(schema: type, path: str = "") -> frozenset[str]:
    """Dotted paths of the text (``str``) fields of dataclass `schema`, nested ones too.

    What `formation_drake.formats.yaml_numbers.load_yaml` keeps as written (``name: 1e3`` stays
    ``'1e3'``; docs/extending.md "Numbers in YAML").

    Args:
        schema: a config dataclass (the scenario, a block's config).
        path: the prefix of the paths (its place in a larger mapping).
    """
    out: set[str] = set()
    for key, tp in typing.get_type_hints(schema).items():
        where = f"{path}.{key}" if path else key
        tp = _optional_inner(tp) or tp
        if tp is str:
            out.add(where)
        elif dataclasses.is_dataclass(tp):
            out |= text_field_paths(tp, where)  # type: ignore[arg-type]
    return frozenset(out)


def check_mapping(
    data: Mapping, schema: type, path: str, moved: Moved | None = None, owner: str | None = None
) -> None:
    """Check every key of raw `data` against the fields of dataclass `schema`."""
    hints = typing.get_type_hints(schema)
    for key, value in data.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in hints:
            message = moved(where) if moved is not None else None
            if message:
                raise UserError(message)
            close = difflib.get_close_matches(str(key), list(hints), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            known = ", ".join(sorted(hints)) or "none"
            if owner is not None:
                raise UserError(
                    f"{where}: block {owner!r} has no such parameter{hint} (known: {known})"
                )
            raise UserError(f"{where}: unknown key{hint}; known keys: {known}")
        check_value(value, hints[key], where, moved, owner)


def _build_value(value: object, tp: object, default: object) -> object:
    inner = _optional_inner(tp)
    if inner is not None:
        if value is None:
            return None
        tp = inner
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        base = default if dataclasses.is_dataclass(default) else tp()
        return _update(base, value)
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        return [_build_value(v, item_tp, None) for v in value]  # type: ignore[union-attr]
    if origin is dict:
        _, item_tp = typing.get_args(tp)
        return {k: _build_value(v, item_tp, None) for k, v in value.items()}  # type: ignore[union-attr]
    if tp is dict:
        return dict(value)  # type: ignore[call-overload]
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return tp(value)
    if tp is float:
        return float(value)  # type: ignore[arg-type]
    return value


def _update(base: Any, raw: Mapping) -> Any:
    """A copy of dataclass instance `base` with the (checked) raw values of `raw`."""
    hints = typing.get_type_hints(type(base))
    changes = {
        key: _build_value(value, hints[key], getattr(base, key)) for key, value in raw.items()
    }
    return dataclasses.replace(base, **changes)


def build_config(schema: type, raw: Mapping | None, path: str, owner: str | None = None) -> Any:
    """The `schema` dataclass from its defaults updated by raw YAML `raw`, checked.

    After the type check, a config that defines ``validate(self, prefix: str)`` checks its
    values (positivity, lengths) and raises UserError naming ``prefix.<field>``.

    Args:
        schema: the config dataclass.
        raw: the mapping as YAML gives it (None or {}: the defaults).
        path: its dotted place in the scenario (``controller.params``).
        owner: the block the parameters belong to (named by unknown-key errors).
    """
    raw = raw or {}
    if not isinstance(raw, Mapping):
        raise UserError(f"{path}: expected a mapping of parameters, got {raw!r}")
    check_mapping(raw, schema, path, owner=owner)
    config = _update(schema(), raw)
    validate = getattr(config, "validate", None)
    if callable(validate):
        validate(path)
    return config


def to_raw(config: Any) -> dict:
    """A config dataclass as the plain nested mapping YAML would give (enums by value)."""

    def plain(value: object) -> object:
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, list | tuple):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, enum.Enum):
            return value.value
        return value

    return plain(config)  # type: ignore[return-value]


def set_path(raw: dict, keys: list[str], value: object) -> None:
    """Set ``raw[k0][k1]...[kn] = value``, making the intermediate mappings."""
    node = raw
    for key in keys[:-1]:
        child = node.get(key)
        if not isinstance(child, dict):
            child = {}
            node[key] = child
        node = child
    node[keys[-1]] = value


def merge(base: Mapping, over: Mapping) -> dict:
    """`base` updated by `over`, mapping by mapping (lists and numbers replaced)."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def describe_params(raw: Mapping) -> str:
    """Given params in one line: ``loop_gains = [5, 5, 5], fuzzy.linear.q_max = 4``."""
    items: list[str] = []

    def walk(node: Mapping, prefix: str) -> None:
        for key, value in node.items():
            if isinstance(value, Mapping) and value:
                walk(value, f"{prefix}{key}.")
            else:
                items.append(f"{prefix}{key} = {_short(value)}")

    walk(raw, "")
    return ", ".join(items)


def _short(value: object) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return "[" + ", ".join(_short(v) for v in value) + "]"
    return str(value)
