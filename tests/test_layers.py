"""The package's import graph: no cycle, and every module imports only from its own layer or the ones below.

Module-level imports run when a module is imported; function-level ones when the function first runs. Both are
read from the sources with :mod:`ast` (nothing is imported). ``python tests/test_layers.py`` prints the graph,
its cycles and the function-level imports of the package's own modules.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARCHITECTURE = ROOT / "docs" / "ARCHITECTURE.md"
#: Package name → source folder (``uamp_drake.systems`` lives in ``systems/``, see pyproject.toml).
SOURCES: dict[str, Path] = {"uamp_drake": ROOT / "uamp_drake", "uamp_drake.systems": ROOT / "systems"}

#: Layers from the bottom up; a module may import modules of its own layer and of the layers below it.
#: Patterns are matched in order, the first match names the module's layer.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("package", ("uamp_drake", "uamp_drake.errors", "uamp_drake.argtypes", "uamp_drake.data_paths")),
    ("se3", ("uamp_drake.se3",)),
    ("belief", ("uamp_drake.belief",)),
    ("parts", ("uamp_drake.part", "uamp_drake.parts", "uamp_drake.parts.*", "uamp_drake.gripper",
               "uamp_drake.camera", "uamp_drake.scene_query")),
    ("actions", ("uamp_drake.actions", "uamp_drake.actions.*")),
    ("planner", ("uamp_drake.candidates", "uamp_drake.feasibility", "uamp_drake.planner", "uamp_drake.plotting",
                 "uamp_drake.planner_setup", "uamp_drake.validity", "uamp_drake.grasp_candidates",
                 "uamp_drake.part_options")),
    ("systems", ("uamp_drake.systems", "uamp_drake.systems.*")),
    ("experiments", ("uamp_drake.experiments", "uamp_drake.experiments.*", "uamp_drake.benchmarks",
                     "uamp_drake.benchmarks.*", "uamp_drake.simulations", "uamp_drake.simulations.*",
                     "uamp_drake.demo", "uamp_drake.kernel_warmup")),
    ("commands", ("uamp_drake.commands", "uamp_drake.commands.*", "uamp_drake.cli", "uamp_drake._discovery")),
)

#: Modules that import package modules inside functions on purpose: Drake (pydrake, about a second) loads when a
#: simulation runs, not when ``uamp simulate`` registers its sub-commands (these modules).
#: ``uamp compile`` loads the kernel modules (numba, seconds) only when it runs.
LAZY_BY_DESIGN: frozenset[str] = frozenset({"uamp_drake.experiments._trials", "uamp_drake.simulations.plan",
                                            "uamp_drake.commands.compile"})
#: Modules that other work of issue 21 is reshaping (action kernels, estimator, planner, CLI commands); their
#: function-level imports go with that work. Remove an entry when its module has none left.
LEFT_TO_OWNERS: frozenset[str] = frozenset({
    "uamp_drake.actions._geometry", "uamp_drake.planner", "uamp_drake.systems.estimator",
    "uamp_drake.commands.demo", "uamp_drake.commands.parts", "uamp_drake.commands.plan", "uamp_drake.commands.table1",
})
#: The one cycle through function-level imports, in the action kernels (``_geometry`` imports ``_cut`` lazily).
LEFT_CYCLES: list[list[str]] = [["uamp_drake.actions._cut", "uamp_drake.actions._geometry"]]


@dataclass(frozen=True)
class Import:
    """One import statement of a package module that names another package module."""

    source: str
    target: str
    line: int
    function_level: bool  # inside a function body (runs on the first call, not at import)


def package_modules() -> dict[str, Path]:
    """Every module of the package: dotted name → file (a package's name maps to its ``__init__.py``)."""
    found: dict[str, Path] = {}
    for package, folder in SOURCES.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            if any(p == "__pycache__" for p in rel.parts):
                continue
            found[".".join([package, *parts])] = path
    return found


def _resolve(dotted: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of ``dotted`` that is a package module (None outside the package)."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        if name in modules:
            return name
    return None


def _targets(node: ast.Import | ast.ImportFrom, source: str, modules: dict[str, Path]) -> list[str]:
    """Package modules named by one import statement of module ``source``."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        base = node.module or ""
        if node.level:  # relative: resolved against the importing module's package
            package = source if modules[source].name == "__init__.py" else source.rpartition(".")[0]
            anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
            base = ".".join(anchor + ([base] if base else []))
        # ``from P import m`` imports the module P.m when there is one, else a name defined in P.
        names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
    return sorted({t for t in (_resolve(n, modules) for n in names) if t is not None and t != source})


def module_imports(source: str, modules: dict[str, Path]) -> list[Import]:
    """The imports of package modules in ``source``, module- and function-level."""
    tree = ast.parse(modules[source].read_text(), filename=str(modules[source]))
    found: list[Import] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import | ast.ImportFrom):
                found.extend(Import(source, t, child.lineno, in_function) for t in _targets(child, source, modules))
            visit(child, in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda))

    visit(tree, False)
    return found


def all_imports() -> list[Import]:
    modules = package_modules()
    return [imp for name in modules for imp in module_imports(name, modules)]


def layer_of(module: str) -> int:
    for index, (_, patterns) in enumerate(LAYERS):
        if any(fnmatchcase(module, p) for p in patterns):
            return index
    raise LookupError(f"module {module} is in no layer of LAYERS; add it")


def cycles(edges: list[tuple[str, str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted, largest first."""
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def strongconnect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strongconnect(w)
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

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph) + 100))
    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return sorted(found, key=lambda c: (-len(c), c))


def test_every_module_is_in_a_layer():
    for name in package_modules():
        layer_of(name)


def test_no_cycle_among_module_level_imports():
    edges = [(i.source, i.target) for i in all_imports() if not i.function_level]
    assert cycles(edges) == []


def test_no_cycle_among_all_imports():
    """Function-level imports hide no cycle either (but the one left to the action kernels' owners)."""
    assert cycles([(i.source, i.target) for i in all_imports()]) == LEFT_CYCLES


def test_package_modules_are_imported_at_module_top():
    """Only the modules listed here import package modules inside functions (the list is exact both ways)."""
    lazy = {i.source for i in all_imports() if i.function_level}
    assert lazy == LAZY_BY_DESIGN | LEFT_TO_OWNERS


def test_imports_go_down_the_layers():
    upward = [f"{i.source}:{i.line} imports {i.target} ({LAYERS[layer_of(i.target)][0]} is above "
              f"{LAYERS[layer_of(i.source)][0]})" for i in all_imports() if layer_of(i.target) > layer_of(i.source)]
    assert upward == []


def documented_modules(text: str) -> set[str]:
    """Files named in the first column of the "## Modules" table of ``text``: ``a/b.py, c.py`` names a/b.py and
    a/c.py (a short name takes the folder of the name before it)."""
    section = text.split("\n## Modules\n", 1)[1].split("\n## ", 1)[0]
    named: set[str] = set()
    for line in section.splitlines():
        if not line.startswith("| `"):
            continue
        folder = ""
        for entry in line.split("|")[1].split(","):
            path = entry.strip().strip("`")
            folder, name = (path.rpartition("/")[0], path) if "/" in path else (folder, f"{folder}/{path}")
            named.add(name)
    return named


def test_architecture_table_names_every_module():
    """docs/ARCHITECTURE.md's module table names every module with code, and only existing files."""
    files = {str(path.relative_to(ROOT)): path for path in package_modules().values()}
    with_code = {rel for rel, path in files.items()
                 if any(not (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant))
                        for node in ast.parse(path.read_text()).body)}
    named = documented_modules(ARCHITECTURE.read_text())
    assert sorted(with_code - named) == [] and sorted(named - set(files)) == []


def test_the_graph_reader_sees_a_cycle():
    assert cycles([("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")]) == [["a", "b", "c"]]
    modules = package_modules()
    assert "uamp_drake.systems.ik" in modules and modules["uamp_drake.parts"].name == "__init__.py"
    table = "intro\n## Modules\n| module | what |\n|---|---|\n| `a/b.py`, `c.py` | x |\n| `d/e.py` | y |\n## Next\n"
    assert documented_modules(table) == {"a/b.py", "a/c.py", "d/e.py"}


def main() -> None:
    """Print the graph (module-level edges, then function-level ones), its cycles and the layer violations."""
    imports = all_imports()
    for level, label in ((False, "module-level"), (True, "function-level")):
        chosen = [i for i in imports if i.function_level is level]
        print(f"## {label} imports of package modules: {len(chosen)} statements, "
              f"{len({(i.source, i.target) for i in chosen})} edges")
        for source in sorted({i.source for i in chosen}):
            targets = sorted({i.target for i in chosen if i.source == source})
            print(f"{source} -> {', '.join(targets)}")
    for label, edges in (("module-level", [(i.source, i.target) for i in imports if not i.function_level]),
                         ("all", [(i.source, i.target) for i in imports])):
        found = cycles(edges)
        print(f"## cycles among {label} imports: {len(found)}")
        for component in found:
            print("  " + " <-> ".join(component))
    upward = [i for i in imports if layer_of(i.target) > layer_of(i.source)]
    print(f"## imports up the layers: {len(upward)}")
    for i in upward:
        print(f"  {i.source}:{i.line} -> {i.target}{' (function-level)' if i.function_level else ''}")


if __name__ == "__main__":
    main()
