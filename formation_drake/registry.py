"""The one registry of blocks: built-in or a user's, found by name, entry point or path.

A block is named (``--controller``, ``controller.name``, ``plant.name``) by any of:

* a registered name: the built-ins (``fsmc``, ``smc``, ``smc_sat``, ``fagntsmc``; the
  plant ``wheeled``; the gain schedulers ``fuzzy``, ``constant``; the safety filter
  ``cbf``) and whatever `register` was given in this process;
* the name of an installed package's entry point in the group ``formation_drake.controllers``
  (``formation_drake.plants``, ``formation_drake.gain_schedulers``,
  ``formation_drake.safety_filters``), whose value is ``package.module:factory``;
* ``package.module:factory``;
* ``path/to/file.py:factory``;
* ``path/to/file.py`` alone, when the file defines exactly one factory marked `block`.

The built-ins are registered the way a user registers a block, by `register`, as
``"module:factory"`` strings that are imported on first use (as gymnasium's
``register(id, entry_point="pkg.mod:Cls")``): importing this module imports no block, so
no import loops back. A name not found gets the near matches in its message.

A study names each of its blocks by a `formation_drake.blocks.BlockSpec`: a name, or a
YAML flow mapping ``{name: BLOCK, params: {...}, label: TEXT}`` (`parse_block_spec`).
"""

from __future__ import annotations

import argparse
import ast
import difflib
import hashlib
import importlib
import importlib.metadata
import importlib.util
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import yaml

from formation_drake.blocks import (
    Block,
    BlockContext,
    BlockInfo,
    BlockSpec,
    Factory,
    NoParams,
    block_info,
)
from formation_drake.configs import build_config, to_raw
from formation_drake.errors import UserError
from formation_drake.formats.yaml_numbers import dump_flow_yaml, load_yaml

# A registry group and the block kinds it holds. The "controller" group is what
# `--controller` names: a whole controller, or speed loops behind the paper's position loop.
GROUPS: dict[str, tuple[str, ...]] = {
    "controller": ("controller", "speed_loops"),
    "plant": ("plant",),
    "gain_scheduler": ("gain_scheduler",),
    "safety_filter": ("safety_filter",),
}
ENTRY_POINT_GROUPS = {
    "controller": "formation_drake.controllers",
    "plant": "formation_drake.plants",
    "gain_scheduler": "formation_drake.gain_schedulers",
    "safety_filter": "formation_drake.safety_filters",
}
# The packages of formation_drake's own blocks. A built-in registers beside its factory:
# ``@block(kind, ..., rank=N)`` on a function of a module here makes it the built-in
# named after the function, listed by rank (docs/extending.md, "A new built-in block").
# The modules are read, not imported, until a block is named (`builtin_targets`).
BUILTIN_PACKAGES = ("controllers", "plants", "gain_schedulers", "safety_filters")
# How each group's blocks are given on the command line (for a block named in the wrong
# place: "cbf" given as a controller).
GROUP_OPTIONS = {
    "controller": "--controller",
    "plant": "--plant",
    "gain_scheduler": "a speed_loops block's gain_scheduler",
    "safety_filter": "--safety-filter",
}
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Entry:
    """A resolved block name: what to call, and the name to show.

    Args:
        name: the block's name in tables, folders and figures.
        group: "controller", "plant", "gain_scheduler" or "safety_filter".
        factory: ``factory(ctx) -> Block``.
        info: the kind, declared name and parameter defaults from `block` (None if the
            factory was not marked; the Block then says its kind).
        spec: the name as a string any process can resolve again (an absolute path for a
            file), for a Dask worker.
        builtin: registered by formation_drake itself.
    """

    name: str
    group: str
    factory: Factory
    info: BlockInfo | None
    spec: str
    builtin: bool = False
    file: str | None = None  # the absolute path of a block defined in a file

    @property
    def config(self) -> type:
        """The block's config dataclass (`NoParams` for an unmarked factory)."""
        if self.info is not None and self.info.config is not None:
            return self.info.config
        return NoParams


@dataclass(frozen=True)
class _Lazy:
    """A block registered as "module:factory", imported when first resolved."""

    target: str
    builtin: bool


def _marker(node: ast.AST) -> tuple[str, str | None, int] | None:
    """(kind, name, rank) of a function's ``@block(kind, ..., rank=N)``, else None."""
    if not isinstance(node, ast.FunctionDef):
        return None
    for deco in node.decorator_list:
        if isinstance(deco, ast.Call) and getattr(deco.func, "id", "") == "block":
            keywords = {k.arg: k.value for k in deco.keywords}
            kind = deco.args[0] if deco.args else keywords.get("kind")
            rank = keywords.get("rank")
            if not isinstance(kind, ast.Constant) or not isinstance(rank, ast.Constant):
                return None  # not a built-in (a user's block needs no rank)
            name = keywords.get("name")
            return kind.value, name.value if isinstance(name, ast.Constant) else None, rank.value
    return None


def builtin_targets(
    folder: Path | None = None, packages: tuple[str, ...] = BUILTIN_PACKAGES
) -> dict[str, dict[str, str]]:
    """group -> name -> "module:factory" of the built-ins, by rank, read from the modules.

    Args:
        folder: the package folder (default: formation_drake's own).
        packages: the family packages under it.
    """
    folder = Path(__file__).parent if folder is None else folder
    found: dict[str, list[tuple[int, str, str]]] = {g: [] for g in GROUPS}
    for package in packages:
        for path in sorted((folder / package).glob("*.py")):
            for node in ast.parse(path.read_text(), str(path)).body:
                marker = _marker(node)
                if marker is None:
                    continue
                kind, name, rank = marker
                group = next(g for g, kinds in GROUPS.items() if kind in kinds)
                target = f"{folder.name}.{package}.{path.stem}:{node.name}"
                found[group].append((rank, name or node.name, target))
    return {g: {name: t for _, name, t in sorted(items)} for g, items in found.items()}


_registry: dict[str, dict[str, Entry | _Lazy]] = {
    g: {name: _Lazy(target, True) for name, target in targets.items()}
    for g, targets in builtin_targets().items()
}
_file_modules: dict[tuple[str, str], ModuleType] = {}
# Block files shipped to this process (a Dask worker): absolute path -> text. A shipped
# text is used where the path is missing or holds other text (a remote worker).
_shipped: dict[str, str] = {}


def ship_files(files: tuple[tuple[str, str], ...]) -> None:
    """Make the (absolute path, text) block files of a run loadable in this process."""
    _shipped.update(dict(files))


def file_texts(group: str, specs: list[str]) -> tuple[tuple[str, str], ...]:
    """(absolute path, text) of every block file among `specs`, to ship with a run."""
    out = {}
    for spec in specs:
        entry = resolve(group, spec)
        if entry.file is not None:
            out[entry.file] = Path(entry.file).read_text()
    return tuple(sorted(out.items()))


def _group_label(group: str) -> str:
    return group.replace("_", " ")


def register(name: str, factory: Factory | str, kind: str | None = None) -> None:
    """Register a block factory under `name`.

    Args:
        name: the block's registered name.
        factory: a factory marked with `formation_drake.blocks.block`, or the string
            ``"package.module:factory"``, imported when the name is first resolved.
        kind: for a string `factory`: the block's kind (its group is known without
            importing it); ignored for a marked factory.

    Raises:
        UserError: `name` is taken (a built-in or an earlier registration), the factory
            is not marked, or a string is given without `kind`.
    """
    if isinstance(factory, str):
        if kind is None or ":" not in factory:
            raise UserError(
                f"block {name!r}: register(name, 'package.module:factory', kind=...) needs "
                "the module:factory string and the block's kind"
            )
        group = group_of_kind(kind)
        item: Entry | _Lazy = _Lazy(factory, False)
    else:
        info = block_info(factory)
        if info is None:
            raise UserError(
                f"block {name!r}: register() needs a factory marked with "
                "@formation_drake.blocks.block"
            )
        group = group_of_kind(info.kind)
        item = Entry(name, group, factory, info, name)
    taken = _registry[group].get(name)
    if taken is not None:
        what = "a built-in" if taken.builtin else "an already registered"
        raise UserError(f"block {name!r}: the name clashes with {what} {_group_label(group)}")
    _registry[group][name] = item


def _load_lazy(group: str, name: str, lazy: _Lazy) -> Entry:
    """Import a block registered as "module:factory" and keep its Entry."""
    module_name, _, attr = lazy.target.partition(":")
    entry = _from_module(group, name, module_name, attr)
    entry = Entry(name, group, entry.factory, entry.info, name, builtin=lazy.builtin)
    _registry[group][name] = entry
    return entry


def group_of_kind(kind: str) -> str:
    """The registry group that holds blocks of `kind`."""
    for group, kinds in GROUPS.items():
        if kind in kinds:
            return group
    raise UserError(f"block kind {kind!r} unknown (known: {', '.join(sorted(GROUPS))})")


def registered(group: str) -> list[str]:
    """The registered names of `group` (built-ins first, in registration order)."""
    return list(_registry[group])


def builtin_names(group: str) -> list[str]:
    """The names formation_drake itself registers in `group`, in registration order."""
    return [name for name, entry in _registry[group].items() if entry.builtin]


def _entry_points(group: str) -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUPS[group])}


def resolve(group: str, spec: str) -> Entry:
    """The block `spec` names in `group`; UserError (one line, naming it) if none.

    Args:
        group: "controller", "plant", "gain_scheduler" or "safety_filter".
        spec: a registered name, an entry point name, ``package.module:factory``,
            ``path/to/file.py:factory`` or ``path/to/file.py``.
    """
    label = _group_label(group)
    spec = str(spec).strip()
    if not spec:
        raise UserError(f"{label} block: empty name")
    path_part, _, factory_part = spec.rpartition(":") if ":" in spec else (spec, "", "")
    if spec.endswith(".py") or (path_part.endswith(".py") and _IDENT.match(factory_part)):
        if spec.endswith(".py"):
            path_part, factory_part = spec, ""
        entry = _from_file(group, spec, Path(path_part), factory_part or None)
    elif ":" in spec:
        module_name, _, attr = spec.partition(":")
        entry = _from_module(group, spec, module_name, attr)
    elif spec in _registry[group]:
        found = _registry[group][spec]
        return _load_lazy(group, spec, found) if isinstance(found, _Lazy) else found
    else:
        eps = _entry_points(group)
        if spec not in eps:
            for other in GROUPS:
                if other != group and spec in _registry[other]:
                    raise UserError(
                        f"{label} block {spec!r}: is a {_group_label(other)}, not a {label} "
                        f"(give it with {GROUP_OPTIONS[other]})"
                    )
            known = list(_registry[group]) + sorted(eps)
            close = difflib.get_close_matches(spec, known, n=3)
            hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
            raise UserError(
                f"{label} block {spec!r}: unknown name{hint}; known: {', '.join(known)}; or "
                "give path/to/file.py[:factory] or package.module:factory"
            )
        try:
            factory = eps[spec].load()
        except Exception as e:
            raise UserError(
                f"{label} block {spec!r}: loading entry point {eps[spec].value!r} raised "
                f"{type(e).__name__}: {_one_line(e)}"
            ) from None
        entry = Entry(spec, group, factory, block_info(factory), spec)
    if entry.info is not None and entry.info.kind not in GROUPS[group]:
        raise UserError(
            f"{label} block {spec!r}: is a {entry.info.kind} block, expected "
            f"{' or '.join(GROUPS[group])}"
        )
    taken = _registry[group].get(entry.name)
    if taken is not None and taken.builtin:
        raise UserError(
            f"{label} block {spec!r}: its name {entry.name!r} clashes with a built-in "
            f"{label}; declare another name with @block(..., name=...)"
        )
    return entry


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if len(text) < 300 else text[:297] + "..."


def _from_module(group: str, spec: str, module_name: str, attr: str) -> Entry:
    label = _group_label(group)
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise UserError(f"{label} block {spec!r}: cannot import {module_name!r}: {e}") from None
    except Exception as e:
        raise UserError(
            f"{label} block {spec!r}: importing {module_name!r} raised {type(e).__name__}: "
            f"{_one_line(e)}"
        ) from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise UserError(f"{label} block {spec!r}: module {module_name!r} has no factory {attr!r}")
    info = block_info(factory)
    return Entry((info and info.name) or attr, group, factory, info, spec)


def _load_file(group: str, spec: str, path: Path) -> ModuleType:
    label = _group_label(group)
    path = path.expanduser().resolve()
    shipped = _shipped.get(str(path))
    if shipped is not None and path.is_file() and path.read_text() == shipped:
        shipped = None  # the same file is here: load it as usual
    if shipped is None and not path.is_file():
        raise UserError(f"{label} block {spec!r}: no such file {str(path)!r}")
    text = shipped if shipped is not None else path.read_text()
    key = (str(path), hashlib.sha256(text.encode()).hexdigest())
    if key in _file_modules:
        return _file_modules[key]
    digest = hashlib.sha256(str(path).encode()).hexdigest()[:10]
    module_name = f"formation_drake_block_{re.sub(r'[^A-Za-z0-9_]', '_', path.stem)}_{digest}"
    module_spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[module_name] = module  # dataclasses and pickling look the module up
    try:
        if shipped is None:
            module_spec.loader.exec_module(module)
        else:
            exec(compile(shipped, str(path), "exec"), module.__dict__)
    except Exception as e:
        del sys.modules[module_name]
        where = ""
        tb = e.__traceback__
        while tb is not None:
            if tb.tb_frame.f_code.co_filename == str(path):
                where = f" (line {tb.tb_lineno})"
            tb = tb.tb_next
        if isinstance(e, SyntaxError):
            where = f" (line {e.lineno})"
        raise UserError(
            f"{label} block {spec!r}: importing {path.name} raised {type(e).__name__}"
            f"{where}: {_one_line(e)}"
        ) from None
    _file_modules[key] = module
    return module


def _from_file(group: str, spec: str, path: Path, attr: str | None) -> Entry:
    label = _group_label(group)
    module = _load_file(group, spec, path)
    absolute = str(path.expanduser().resolve())
    if attr is not None:
        factory = getattr(module, attr, None)
        if not callable(factory):
            raise UserError(f"{label} block {spec!r}: {path.name} has no factory {attr!r}")
        info = block_info(factory)
        name = (info and info.name) or attr
        return Entry(name, group, factory, info, f"{absolute}:{attr}", file=absolute)
    found = [
        (name, obj)
        for name, obj in vars(module).items()
        if block_info(obj) is not None and getattr(obj, "__module__", None) == module.__name__
    ]
    if len(found) != 1:
        if not found:
            raise UserError(
                f"{label} block {spec!r}: {path.name} defines no block (mark its factory "
                "with @formation_drake.blocks.block)"
            )
        names = ", ".join(n for n, _ in found)
        raise UserError(
            f"{label} block {spec!r}: {path.name} defines {len(found)} blocks ({names}); "
            f"name one as {path.name}:FACTORY"
        )
    _, factory = found[0]
    info = block_info(factory)
    return Entry(info.name or path.stem, group, factory, info, absolute, file=absolute)


CONTROLLER_HELP = (
    "controller block: a built-in ({names}), an entry point name, "
    "package.module:factory or path/to/file.py[:factory], or a YAML flow mapping "
    "'{{name: BLOCK, params: {{...}}, label: TEXT}}' (default: scenario's)"
)
PLANT_HELP = (
    "plant block: a built-in ({names}; wheeled is the paper's robots) or a name/path as "
    "for --controller (default: scenario's)"
)


SAFETY_FILTER_HELP = (
    "safety filter block between the controller and the plant (docs/safety.md): a "
    "built-in ({names}), an entry point name, package.module:factory, "
    "path/to/file.py[:factory], a YAML flow mapping '{{name: FILTER, params: {{...}}}}', "
    "or none (default: the scenario's safety_filter, usually none)"
)


def add_block_arguments(parser: argparse.ArgumentParser) -> None:
    """The verbs' `--controller BLOCK`, `--plant BLOCK` and `--safety-filter FILTER`
    options (docs/extending.md); their help lists the built-in blocks (`builtin_names`)."""
    controllers = ", ".join(builtin_names("controller"))
    plants = ", ".join(builtin_names("plant"))
    parser.add_argument(
        "--controller", metavar="BLOCK", help=CONTROLLER_HELP.format(names=controllers)
    )
    parser.add_argument("--plant", metavar="BLOCK", help=PLANT_HELP.format(names=plants))
    add_safety_filter_argument(parser)


def add_safety_filter_argument(parser: argparse.ArgumentParser) -> None:
    """The verbs' `--safety-filter FILTER` option (docs/safety.md "Safety filter")."""
    names = ", ".join(builtin_names("safety_filter"))
    parser.add_argument(
        "--safety-filter", metavar="FILTER", help=SAFETY_FILTER_HELP.format(names=names)
    )


def safety_filter_overrides(text: str | None, option: str = "--safety-filter") -> tuple:
    """The (dotted field, value) overrides that make `text` every run's safety filter.

    Args:
        text: a filter name, path, YAML flow mapping {name, params}, or ``none``; None
            (the option not given): no overrides.
        option: the option that gave it, named by errors.

    Returns:
        ``(("safety_filter.name", spec), ("safety_filter.params.<key>", value), ...)``,
        the name as every process resolves it (a file by its absolute path).
    """
    if text is None:
        return ()
    spec = parse_block_spec(text, option)
    if spec.label is not None or spec.safety_filter is not None:
        raise UserError(f"{option}: {text!r}: a safety filter takes only name and params")
    if spec.name == NO_SAFETY_FILTER:
        return (("safety_filter.name", NO_SAFETY_FILTER),)
    name = resolve_option(option, "safety_filter", spec.name).spec
    out = [("safety_filter.name", name)]
    for key, value in spec.params.items():
        dumped = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
        out.append((f"safety_filter.params.{key}", dumped.removesuffix("\n...").strip()))
    return tuple(out)


def resolve_option(option: str, group: str, spec: str) -> Entry:
    """`resolve`, with the error prefixed by the option or field that gave the name."""
    try:
        return resolve(group, spec)
    except UserError as e:
        raise UserError(f"{option}: {e}") from None


def shippable(group: str, spec: str) -> str:
    """`spec` as a string that resolves to the same block in another process (a worker)."""
    return resolve(group, spec).spec


def block_name(group: str, spec: str) -> str:
    """The display name of the block `spec` names (``my_ctrl`` for ``./my_ctrl.py``)."""
    return resolve(group, spec).name


def config_type(group: str, spec: str) -> type:
    """The config dataclass of the block `spec` names (for ``params={...}``: the one made)."""
    return resolve(group, spec).config


@dataclass(frozen=True)
class ResolvedBlock:
    """A block resolved once: its registry entry and its typed config, for every later
    stage (the builder, make_block, the diagram's handles; docs/extending.md).

    Args:
        entry: the block (`resolve`).
        config: an instance of ``entry.config``: the defaults updated by the params.
        field: where its params sit in the scenario (``controller.params``).
    """

    entry: Entry
    config: Any
    field: str

    @property
    def name(self) -> str:
        """The block's name."""
        return self.entry.name


def resolve_block(
    entry: Entry, params: dict | None, field: str, config: Any = None
) -> ResolvedBlock:
    """`entry` with its typed config: `config` when given (it must be of the entry's
    config type), else `block_config` of `params`. UserError naming `field`.

    Args:
        entry: the block; params: its raw params; field: their place in the scenario.
        config: a typed config the caller already has (a gain scheduler's `BlockSpec.config`).
    """
    if config is None:
        return ResolvedBlock(entry, block_config(entry, params, field), field)
    if not isinstance(config, entry.config):
        raise UserError(
            f"{field}: block {entry.name!r}: expected a {entry.config.__name__} config, "
            f"got {type(config).__name__}"
        )
    return ResolvedBlock(entry, config, field)


def block_config(entry: Entry, params: dict | None, field: str) -> Any:
    """The entry's config: its defaults updated by raw `params`; UserError naming the field.

    Args:
        entry: the block.
        params: its parameters as YAML gives them.
        field: their place in the scenario (``controller.params``).
    """
    return build_config(entry.config, params or {}, field, owner=entry.name)


SPEC_KEYS = ("name", "params", "label", "safety_filter")
# The keys that hold text: `label: 1e3` is the label "1e3", not a number (load_yaml).
SPEC_TEXT_KEYS = ("name", "label")
# A safety_filter value that removes the scenario's filter.
NO_SAFETY_FILTER = "none"
_LABEL = re.compile(r"^[A-Za-z0-9_.+-]+$")


def parse_block_spec(text: str, option: str) -> BlockSpec:
    """A study's block: a name or path, a YAML flow mapping {name, params, label}, or a
    .yaml file that holds one (`tune`'s best.yaml).

    Args:
        text: ``fsmc``, ``./my_ctrl.py``, or ``{name: fsmc, params: {loop_gains: [5, 5,
            5]}, label: fsmc_c5}``.
        option: the option that gave it (``--controllers``), named by errors.

    Raises:
        UserError: one line naming `option`: a mapping that is not valid YAML, lacks
            ``name``, has another key, params that are not a mapping, a bad label.
    """
    text = str(text).strip()
    if text.endswith((".yaml", ".yml")):
        text = _spec_file_text(text, option)
    if not text.startswith("{"):
        if not text:
            raise UserError(f"{option}: empty block name")
        return BlockSpec(text)
    try:
        raw = load_yaml(text, SPEC_TEXT_KEYS)
    except yaml.YAMLError as e:
        problem = getattr(e, "problem", None) or " ".join(str(e).split())
        mark = getattr(e, "problem_mark", None)
        where = f" at column {mark.column + 1}" if mark is not None else ""
        raise UserError(
            f"{option}: {text!r} is not a YAML flow mapping {{name: BLOCK, params: {{...}}, "
            f"label: TEXT}} ({problem}{where})"
        ) from None
    if not isinstance(raw, dict):
        raise UserError(
            f"{option}: {text!r}: expected {{name: BLOCK, params: {{...}}, label: TEXT}}"
        )
    for key in raw:
        if key not in SPEC_KEYS:
            close = difflib.get_close_matches(str(key), SPEC_KEYS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UserError(
                f"{option}: {text!r}: unknown key {key!r}{hint}; known keys: "
                + ", ".join(SPEC_KEYS)
            )
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip():
        raise UserError(f"{option}: {text!r}: needs name: BLOCK (a block name or path)")
    params = raw.get("params") or {}
    if not isinstance(params, dict):
        raise UserError(f"{option}: {text!r}: params must be a mapping, got {params!r}")
    label = raw.get("label")
    if label is not None:
        if not isinstance(label, str) or not _LABEL.match(label):
            raise UserError(
                f"{option}: {text!r}: label must be letters, digits and _ . + - "
                f"(it names folders), got {label!r}"
            )
    return BlockSpec(name.strip(), params, label, _filter_spec(raw, text, option))


def _filter_spec(raw: dict, text: str, option: str) -> BlockSpec | None:
    """The ``safety_filter`` of a study item: a name, or {name: FILTER, params: {...}}."""
    if "safety_filter" not in raw:
        return None
    value = raw["safety_filter"]
    if value is None:
        return BlockSpec(NO_SAFETY_FILTER)
    if isinstance(value, str) and value.strip():
        return BlockSpec(value.strip())
    if isinstance(value, dict) and set(value) <= {"name", "params"}:
        name, params = value.get("name"), value.get("params") or {}
        if isinstance(name, str) and name.strip() and isinstance(params, dict):
            return BlockSpec(name.strip(), params)
    raise UserError(
        f"{option}: {text!r}: safety_filter must be a filter name or {{name: FILTER, "
        f"params: {{...}}}}, got {value!r}"
    )


def _spec_file_text(path: str, option: str) -> str:
    """The block spec a YAML file holds (`tune`'s best.yaml), as one flow mapping."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise UserError(f"{option}: no such block spec file {path!r}")
    try:
        raw = load_yaml(p.read_text(), SPEC_TEXT_KEYS)
    except yaml.YAMLError as e:
        first = " ".join(str(e).split())
        raise UserError(f"{option}: {path}: not valid YAML ({first})") from None
    if not isinstance(raw, dict):
        raise UserError(f"{option}: {path}: expected a block spec {{name, params, label}}")
    return dump_flow_yaml(raw)


def spec_text(spec: BlockSpec) -> str:
    """`spec` as text `parse_block_spec` reads back (a name alone when it has no more)."""
    if not spec.params and spec.label is None and spec.safety_filter is None:
        return spec.name
    raw: dict = {"name": spec.name}
    if spec.params:
        raw["params"] = spec.params
    if spec.label is not None:
        raw["label"] = spec.label
    f = spec.safety_filter
    if f is not None:
        raw["safety_filter"] = {"name": f.name, "params": f.params} if f.params else f.name
    return dump_flow_yaml(raw)


def make_block(
    resolved: ResolvedBlock, scenario: object, num_robots: int, period: float
) -> tuple[Block, str]:
    """Call the resolved block's factory with its typed config; returns the Block and
    its kind. UserError in one line.

    Args:
        resolved: the block and its config (`resolve_block`).
        scenario: the run's scenario; num_robots: N; period: the control period [s].
    """
    entry, config, field = resolved.entry, resolved.config, resolved.field
    ctx = BlockContext(
        entry.name, scenario, num_robots, period, to_raw(config), field, config=config
    )
    try:
        made = entry.factory(ctx)
    except UserError:
        raise
    except Exception as e:
        raise UserError(
            f"block {entry.name!r}: its factory raised {type(e).__name__}: {_one_line(e)}"
        ) from None
    if not isinstance(made, Block):
        raise UserError(
            f"block {entry.name!r}: its factory returned {type(made).__name__}, expected a "
            "formation_drake.blocks.Block"
        )
    kind = made.kind or (entry.info.kind if entry.info is not None else None)
    if kind is None:
        raise UserError(
            f"block {entry.name!r}: kind unknown; mark the factory with @block(kind) or set "
            "Block(kind=...)"
        )
    if kind not in GROUPS[entry.group]:
        raise UserError(
            f"block {entry.name!r}: is a {kind} block, expected {' or '.join(GROUPS[entry.group])}"
        )
    return made, kind
