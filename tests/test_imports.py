"""The package's import structure: no module imports another that (directly or not) imports it back,
the analysis never reaches the trainer, and the schedules and PBT stay pure (no torch, no files).

The graph is read from the source with :mod:`ast`, so it counts every import a module can make:
module-level ones and those inside functions, relative ones resolved against the importing module.
An import under ``if TYPE_CHECKING:`` is never made (the type checker alone reads it: an options model
of ``spec.schedule`` names ``spec.config.ExperimentConfig`` in its signatures), so it is no edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "assistrl"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted((SRC / PACKAGE).rglob("*.py"))}


def _resolve(importer: str, is_package: bool, level: int, module: str | None) -> str:
    """The absolute name ``from <level dots><module> import ...`` means inside ``importer``."""
    if level == 0:
        return module or ""
    base = importer.split(".") if is_package else importer.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every module of the package that ``name`` imports anywhere in its source (the deepest existing
    module of each dotted name, and each ``from X import y`` where ``X.y`` is itself a module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    found: set[str] = set()

    def add(target: str) -> None:
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target and target != name:
            found.add(target)

    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and "TYPE_CHECKING" in ast.unparse(block.test) for stmt in block.body for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == PACKAGE:
                    add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(name, is_package, node.level, node.module)
            if base.split(".")[0] != PACKAGE:
                continue
            for alias in node.names:
                full = f"{base}.{alias.name}"
                add(full if full in modules else base)
    return found


def _external_imports(path: Path) -> set[str]:
    """The top-level names of the modules outside the package that ``path`` imports anywhere."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def import_graph() -> dict[str, set[str]]:
    """``module -> the package modules it imports`` over every module under ``src/assistrl``."""
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as ``[a, b, ..., a]``, or None. A module importing its own package
    (``from . import x`` inside a package whose ``__init__`` imports the module) counts too."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour = dict.fromkeys(graph, WHITE)
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        colour[node] = GREY
        stack.append(node)
        for nxt in sorted(graph[node]):
            if colour[nxt] == GREY:
                return stack[stack.index(nxt):] + [nxt]
            if colour[nxt] == WHITE:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        stack.pop()
        colour[node] = BLACK
        return None

    for node in sorted(graph):
        if colour[node] == WHITE:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def _reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        node = todo.pop()
        for nxt in graph[node]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_find_cycle_reports_a_cycle():
    graph = {"p": set(), "p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a"}, "p.d": {"p"}}
    assert find_cycle(graph) == ["p.a", "p.b", "p.c", "p.a"]
    graph["p.c"] = set()
    assert find_cycle(graph) is None


def test_relative_imports_resolve():
    assert _resolve("assistrl.executors.ray", False, 2, "spec") == "assistrl.spec"
    assert _resolve("assistrl.executors", True, 1, "local") == "assistrl.executors.local"
    assert _resolve("assistrl.executors.ray", False, 1, None) == "assistrl.executors"


def test_graph_sees_module_and_function_level_imports():
    graph = import_graph()
    assert "assistrl.run.folder" in graph["assistrl.driver.experiment"]  # module level, relative
    assert "assistrl.trainer.vec_env" in graph["assistrl.driver.experiment"]  # inside check_env


def test_no_import_cycles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_analysis_never_imports_the_trainer():
    graph = import_graph()
    for name in graph:
        if name == "assistrl.analysis" or name.startswith("assistrl.analysis."):
            bad = sorted(m for m in graph[name] if m == "assistrl.trainer" or m.startswith("assistrl.trainer."))
            assert not bad, f"{name} imports {bad}"


#: package modules that read or write files; the schedules and PBT must not need them
FILE_IO_MODULES = {"assistrl.run.folder", "assistrl.analysis.io", "assistrl.run.tblog", "assistrl.driver.experiment",
                   "assistrl.reproduce"}


@pytest.mark.parametrize("module", ["assistrl.schedules.pbt", "assistrl.schedules"])
def test_schedules_and_pbt_are_pure(module):
    graph = import_graph()
    path = _modules()[module]
    assert "torch" not in _external_imports(path), f"{module} imports torch"
    reached = _reachable(graph, module)
    assert not reached & FILE_IO_MODULES, f"{module} imports {sorted(reached & FILE_IO_MODULES)}"
    torchy = sorted(m for m in reached if "torch" in _external_imports(_modules()[m]))
    assert not torchy, f"{module} reaches torch through {torchy}"
