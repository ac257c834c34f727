"""The one registry of blocks: built-in or a user's, found by name, entry point or path.

A block is named (``--controller``, ``controller.name``, ``plant.name``) by any of:

* a registered name: the built-ins (``fsmc``, ``smc``, ``smc_sat``, ``fagntsmc``; the
  plant ``wheeled``; the gain schedulers ``fuzzy``, ``constant``) and whatever `register`
  was given in this process;
* the name of an installed package's entry point in the group ``formation_drake.controllers``
  (``formation_drake.plants``, ``formation_drake.gain_schedulers``), whose value is
  ``package.module:factory``;
* ``package.module:factory``;
* ``path/to/file.py:factory``;
* ``path/to/file.py`` alone, when the file defines exactly one factory marked `block`.

The built-ins register themselves with `register`, the same call a user makes. A name not
found gets the near matches in its message.
"""

from __future__ import annotations

import argparse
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

from formation_drake.blocks import (
    Block,
    BlockContext,
    BlockInfo,
    Factory,
    block_info,
    merge_params,
)
from formation_drake.errors import UserError

# A registry group and the block kinds it holds. The "controller" group is what
# `--controller` names: a whole controller, or speed loops behind the paper's position loop.
GROUPS: dict[str, tuple[str, ...]] = {
    "controller": ("controller", "speed_loops"),
    "plant": ("plant",),
    "gain_scheduler": ("gain_scheduler",),
}
ENTRY_POINT_GROUPS = {
    "controller": "formation_drake.controllers",
    "plant": "formation_drake.plants",
    "gain_scheduler": "formation_drake.gain_schedulers",
}
# The packages whose import registers the built-ins.
BUILTIN_PACKAGES = (
    "formation_drake.controllers",
    "formation_drake.plants",
    "formation_drake.gain_schedulers",
)
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Entry:
    """A resolved block name: what to call, and the name to show.

    Args:
        name: the block's name in tables, folders and figures.
        group: "controller", "plant" or "gain_scheduler".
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


_registry: dict[str, dict[str, Entry]] = {g: {} for g in GROUPS}
_builtins_loaded = False
_loading_builtins = False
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


def register(name: str, factory: Factory) -> None:
    """Register `factory` (marked with `formation_drake.blocks.block`) under `name`.

    Raises:
        UserError: `name` is taken (a built-in or an earlier registration) or the
            factory is not marked.
    """
    _load_builtins()
    info = block_info(factory)
    if info is None:
        raise UserError(
            f"block {name!r}: register() needs a factory marked with @formation_drake.blocks.block"
        )
    group = group_of_kind(info.kind)
    taken = _registry[group].get(name)
    if taken is not None:
        what = "a built-in" if taken.builtin else "an already registered"
        raise UserError(f"block {name!r}: the name clashes with {what} {_group_label(group)}")
    _registry[group][name] = Entry(name, group, factory, info, name, builtin=_loading_builtins)


def group_of_kind(kind: str) -> str:
    """The registry group that holds blocks of `kind`."""
    for group, kinds in GROUPS.items():
        if kind in kinds:
            return group
    raise UserError(f"block kind {kind!r} unknown (known: {', '.join(sorted(GROUPS))})")


def registered(group: str) -> list[str]:
    """The registered names of `group` (built-ins first, in registration order)."""
    _load_builtins()
    return list(_registry[group])


def builtin_names(group: str) -> list[str]:
    """The names formation_drake itself registers in `group`, in registration order."""
    _load_builtins()
    return [name for name, entry in _registry[group].items() if entry.builtin]


def _load_builtins() -> None:
    global _builtins_loaded, _loading_builtins
    if _builtins_loaded or _loading_builtins:
        return
    _loading_builtins = True
    try:
        for package in BUILTIN_PACKAGES:
            importlib.import_module(package)
    finally:
        _loading_builtins = False
    _builtins_loaded = True


def _entry_points(group: str) -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUPS[group])}


def resolve(group: str, spec: str) -> Entry:
    """The block `spec` names in `group`; UserError (one line, naming it) if none.

    Args:
        group: "controller", "plant" or "gain_scheduler".
        spec: a registered name, an entry point name, ``package.module:factory``,
            ``path/to/file.py:factory`` or ``path/to/file.py``.
    """
    _load_builtins()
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
        return _registry[group][spec]
    else:
        eps = _entry_points(group)
        if spec not in eps:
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
    "package.module:factory or path/to/file.py[:factory] (default: scenario's)"
)
PLANT_HELP = (
    "plant block: a built-in ({names}; wheeled is the paper's robots) or a name/path as "
    "for --controller (default: scenario's)"
)


def add_block_arguments(parser: argparse.ArgumentParser) -> None:
    """The verbs' `--controller BLOCK` and `--plant BLOCK` options (docs/extending.md);
    their help lists the built-in blocks (`builtin_names`)."""
    controllers = ", ".join(builtin_names("controller"))
    plants = ", ".join(builtin_names("plant"))
    parser.add_argument(
        "--controller", metavar="BLOCK", help=CONTROLLER_HELP.format(names=controllers)
    )
    parser.add_argument("--plant", metavar="BLOCK", help=PLANT_HELP.format(names=plants))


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


def make_block(
    entry: Entry, scenario: object, num_robots: int, period: float, params: dict, field: str
) -> tuple[Block, str]:
    """Call the entry's factory; returns the Block and its kind. UserError in one line."""
    defaults = entry.info.params if entry.info is not None else {}
    merged = merge_params(entry.name, defaults, params, field)
    ctx = BlockContext(entry.name, scenario, num_robots, period, merged, field)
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
