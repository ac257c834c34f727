"""The import graph of formation_drake has no cycle and no import of a higher layer.

Every ``import`` and ``from ... import`` of a formation_drake module counts, at the top
of a file or inside a function (a lazy import is still a dependency); only imports under
``if TYPE_CHECKING:`` do not, because they never run. ``from package import name``
depends on ``package.name`` when that is a module, else on the package.

The layers, lowest first; a module may import its own layer and the layers below it
(README, "Architecture"):

0. foundation: errors.py, atomic_io.py, formats/ (YAML numbers, text tables, the log
   file), colours.py (the one palette the live view and the figures share) and
   search_range.py (where a tuner may search a parameter).
1. laws: kernels/, laws/, models/, allocation/, stats/, evaluation/ (metrics, safety
   margins, verdict) and tuning/search_space.py: pure numerical or data modules that
   import neither Drake nor the block machinery.
2. contract: blocks.py (the block contract) and configs.py (typed configs).
3. systems: systems/ (one Drake LeafSystem per component) and the package's top level
   (it re-exports the plant system).
4. blocks: registry.py, the block families it finds (controllers/, plants/,
   gain_schedulers/, safety_filters/) and scenario.py (a scenario resolves its blocks).
5. builder: builder/ (scenario -> Diagram; block_placement.py, randomization.py).
6. pipeline: simulate.py, pipeline/ (prepare -> build -> simulate -> save; preflight of
   the live view, gain sliders), batch/ (a study's runs: run specs, executor, result
   table, overrides) and envs/ (learning environments that step the simulator).
7. report: report/ (renders what the pipeline saved).
8. studies: tuning/optuna_study.py (the tune verb's Optuna study, which writes its page).
9. verbs: cli/ (one module per verb, their options and preflight checks) and the verb
   packages ``formation_drake/<verb>/__main__.py`` of ``python -m formation_drake.<verb>``.

Besides the order, some edges are refused outright (FORBIDDEN): report/ computes what a
page shows below it or in it, never through pipeline/ or simulate.py; systems/ never
import report/.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "formation_drake"

VERBS = ("run", "compare", "sweep", "diagram", "fuzzy", "movie", "tune")

# (layer, module prefixes relative to the package), lowest first.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundation", ("errors", "atomic_io", "formats", "colours", "search_range")),
    (
        "laws",
        ("kernels", "laws", "models", "allocation", "stats", "evaluation", "tuning"),
    ),
    ("contract", ("blocks", "configs")),
    ("systems", ("systems", "")),
    (
        "blocks",
        ("registry", "controllers", "plants", "gain_schedulers", "safety_filters", "scenario"),
    ),
    ("builder", ("builder",)),
    ("pipeline", ("simulate", "pipeline", "batch", "envs")),
    ("report", ("report",)),
    ("studies", ("tuning.optuna_study",)),
    ("verbs", ("cli", *VERBS)),
)

# (importer prefix, imported prefix): edges refused whatever the layers say.
FORBIDDEN: tuple[tuple[str, str], ...] = (
    ("report", "pipeline"),
    ("report", "simulate"),
    ("systems", "report"),
    ("laws", "blocks"),
    ("kernels", "blocks"),
)


def module_name(path: Path) -> str:
    """formation_drake/report/page.py -> formation_drake.report.page."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    """Every module of the package by dotted name."""
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


class _Imports(ast.NodeVisitor):
    """The imported names of one file, and how many imports sit inside a function."""

    def __init__(self, package: str) -> None:
        self.package = package
        self.names: list[tuple[str, int]] = []  # (dotted name, line)
        self.local = 0
        self._depth = 0

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):
            for child in node.orelse:
                self.visit(child)
            return
        self.generic_visit(node)

    def _function(self, node: ast.AST) -> None:
        self._depth += 1
        self.generic_visit(node)
        self._depth -= 1

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._function(node)

    def visit_AsyncFunctionDef(self, node: ast.AsyncFunctionDef) -> None:
        self._function(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            base = self.package.split(".")[: len(self.package.split(".")) - node.level + 1]
            module = ".".join([*base, *([node.module] if node.module else [])])
        else:
            module = node.module or ""
        for alias in node.names:
            self._add(f"{module}\0{alias.name}", node)

    def _add(self, name: str, node: ast.stmt) -> None:
        if name.split("\0")[0].split(".")[0] == "formation_drake":
            self.names.append((name, node.lineno))
            self.local += self._depth > 0


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The module an imported name depends on (longest known prefix)."""
    module, _, attr = name.partition("\0")
    if attr and f"{module}.{attr}" in known:
        return f"{module}.{attr}"
    parts = module.split(".")
    while parts and ".".join(parts) not in known:
        parts.pop()
    return ".".join(parts) if parts else None


def import_graph() -> tuple[dict[str, dict[str, int]], int]:
    """{module: {imported module: first line}} over the package, and the number of
    function-local imports of formation_drake modules."""
    known = modules()
    graph: dict[str, dict[str, int]] = {}
    local = 0
    for name, path in known.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        visitor = _Imports(package)
        visitor.visit(ast.parse(path.read_text(), str(path)))
        local += visitor.local
        edges: dict[str, int] = {}
        for imported, line in visitor.names:
            target = _resolve(imported, known)
            if target is not None and target != name:
                edges.setdefault(target, line)
        graph[name] = edges
    return graph, local


def layer_of(module: str) -> int:
    """The index in LAYERS of a dotted module name (the longest matching prefix)."""
    rel = module.removeprefix("formation_drake").removeprefix(".")
    best, best_len = None, -1
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            hit = rel == prefix or rel.startswith(prefix + ".") or prefix == ""
            if hit and len(prefix) > best_len:
                best, best_len = index, len(prefix)
    if best is None or (best_len == 0 and rel):
        raise AssertionError(f"{module}: in no layer of LAYERS; place it there")
    return best


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_walker_sees_function_local_and_relative_imports(tmp_path: Path) -> None:
    code = (
        "from typing import TYPE_CHECKING\n"
        "import formation_drake.errors\n"
        "if TYPE_CHECKING:\n"
        "    from formation_drake.scenario import Scenario\n"
        "def f():\n"
        "    from formation_drake.report import page\n"
        "    from . import run\n"
    )
    visitor = _Imports("formation_drake")
    visitor.visit(ast.parse(code))
    known = modules()
    seen = {_resolve(n, known) for n, _ in visitor.names}
    assert seen == {
        "formation_drake.errors",
        "formation_drake.report.page",
        "formation_drake.run",  # the verb package of python -m formation_drake.run
    }
    assert visitor.local == 2


def test_cycles_are_found() -> None:
    graph = {"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}
    assert cycles(graph) == [["a", "b", "c"]]


def test_every_module_has_a_layer() -> None:
    for name in modules():
        layer_of(name)  # raises with the module's name


def test_no_import_cycle() -> None:
    graph, _ = import_graph()
    assert cycles(graph) == []


def upward_imports(graph: dict[str, dict[str, int]]) -> list[str]:
    """Each import of a higher layer in `graph`, as one line."""
    return [
        f"{m.removeprefix('formation_drake.')} ({LAYERS[layer_of(m)][0]}) imports "
        f"{t.removeprefix('formation_drake.')} ({LAYERS[layer_of(t)][0]}) at line {line}"
        for m, edges in sorted(graph.items())
        for t, line in sorted(edges.items())
        if layer_of(t) > layer_of(m)
    ]


def _under(module: str, prefix: str) -> bool:
    rel = module.removeprefix("formation_drake").removeprefix(".")
    return rel == prefix or rel.startswith(prefix + ".")


def forbidden_imports(graph: dict[str, dict[str, int]]) -> list[str]:
    """Each edge of `graph` that FORBIDDEN refuses, as one line."""
    return [
        f"{m.removeprefix('formation_drake.')} imports {t.removeprefix('formation_drake.')} "
        f"at line {line}"
        for m, edges in sorted(graph.items())
        for t, line in sorted(edges.items())
        for a, b in FORBIDDEN
        if _under(m, a) and _under(t, b)
    ]


def test_no_module_imports_a_higher_layer() -> None:
    graph, _ = import_graph()
    assert upward_imports(graph) == []


def test_no_forbidden_import() -> None:
    graph, _ = import_graph()
    assert forbidden_imports(graph) == []


@pytest.mark.parametrize(
    ("module", "imports", "found"),
    [
        # a law that reaches for the block machinery (as laws/fuzzy.py once did)
        ("formation_drake.laws.fuzzy_rules", "formation_drake.blocks", "both"),
        # a system that takes the report's palette instead of the foundation's
        ("formation_drake.systems.formation_visualizer", "formation_drake.report.page", "both"),
        # a page that asks the pipeline for its text
        ("formation_drake.report.run_outputs", "formation_drake.pipeline", "forbidden"),
        # the builder calling a verb
        ("formation_drake.builder", "formation_drake.cli.run", "upward"),
    ],
)
def test_a_module_placed_against_the_layers_fails(module: str, imports: str, found: str) -> None:
    graph = {module: {imports: 1}, imports: {}}
    up, bad = upward_imports(graph), forbidden_imports(graph)
    assert bool(up) == (found in ("upward", "both"))
    assert bool(bad) == (found in ("forbidden", "both"))


def test_laws_and_kernels_import_without_drake() -> None:
    """Every module of laws/ and kernels/ (and the foundation below them) imports with
    pydrake made unimportable."""
    names = sorted(
        m
        for m in modules()
        if any(_under(m, p) for p in ("laws", "kernels", "search_range", "errors"))
    )
    code = (
        "import importlib, sys\n"
        "class NoDrake:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'pydrake' or name.startswith('pydrake.'):\n"
        "            raise ImportError('pydrake is made unimportable by the test')\n"
        "sys.meta_path.insert(0, NoDrake())\n"
        f"for name in {names!r}:\n"
        "    importlib.import_module(name)\n"
        "print(len([m for m in sys.modules if m.startswith('pydrake')]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "0"
    assert "formation_drake.laws.fuzzy_rules" in names
    assert "formation_drake.kernels.position_loop" in names


@pytest.mark.parametrize(
    ("verb", "below"),
    [("run", "pipeline"), ("compare", "pipeline"), ("sweep", "pipeline")],
)
def test_the_verbs_run_through_the_pipeline(verb: str, below: str) -> None:
    """run, compare and sweep reach the simulation through pipeline (or the executor)."""
    graph, _ = import_graph()
    seen, todo = set(), [f"formation_drake.cli.{verb}"]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(graph.get(m, {}))
    assert f"formation_drake.{below}" in seen


def test_a_run_imports_matplotlib_at_its_figure_stage_only() -> None:
    """The verb, the report's module and a built diagram: no matplotlib yet."""
    code = (
        "import sys\n"
        "import formation_drake.report.run_outputs, formation_drake.cli.run\n"
        "from formation_drake.cli.run import build_parser, scenario_from_args\n"
        "from formation_drake.builder import build_diagram\n"
        "build_diagram(scenario_from_args(build_parser().parse_args(['triangle_curve'])))\n"
        "print('matplotlib' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    assert out.stdout.strip().splitlines()[-1] == "False"
