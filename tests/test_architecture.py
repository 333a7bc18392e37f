"""The package's layers (``docs/architecture.md``): every part of ``src/assistrl`` imports only parts of
the layers below its own, and the page's table is the import graph as the code has it.

A *part* is a top-level module (``validation``, ``cli``) or subpackage (``spec``, ``run``, ``analysis``) of
``assistrl``, or ``assistrl`` itself (its ``__init__.py``, the public namespace); imports inside a part
are its own business. The graph is read from the sources with :mod:`ast`, never by importing them:

- every ``import`` and ``from ... import`` of a module, at module level, inside a function or a class,
  or under ``if TYPE_CHECKING:``;
- every import by name: a string ``"assistrl.MODULE:NAME"`` (what ``assistrl.algorithms`` names the
  built-in algorithms' classes by, imported when first used) and the namespace's lazy names
  (``_LAZY`` of ``assistrl/__init__.py``: ``assistrl.train`` imports ``assistrl.api`` when first used).

An import *at import time* runs when its module is imported (module level, outside ``TYPE_CHECKING``);
the others run *later* (in a function, by name) or never (``TYPE_CHECKING``).
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PACKAGE = SRC / "assistrl"
PAGE = ROOT / "docs" / "architecture.md"

#: the layers, lowest first: a part may import the parts of the layers below its own, never one of its own
#: layer or above (docs/architecture.md explains each)
LAYERS: tuple[tuple[str, ...], ...] = (
    ("validation", "plugins", "system"),
    ("assist", "schedules"),
    ("trainer",),
    ("algorithms",),
    ("run",),
    ("spec",),
    ("executors", "analysis"),
    ("driver", "errors"),
    ("api", "render", "reproduce", "tune", "sb3"),
    ("assistrl", "cli"),
)

#: the imports allowed against the layers, ``(importer, imported part, name imported)`` ("*": any importer),
#: each with its reason
ALLOWED: dict[tuple[str, str, str], str] = {
    ("*", "assistrl", "__version__"): "the installed distribution's version, which the namespace reads from its "
                                      "metadata: `assistrl --version` prints it, figure.json records it",
}


@dataclass(frozen=True)
class Import:
    """One import of part ``target`` by module ``module`` (of part ``source``)."""

    source: str
    target: str
    module: str
    line: int
    names: tuple[str, ...]
    at_import: bool  # module level, outside TYPE_CHECKING: runs when ``module`` is imported


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def part_of(module: str) -> str:
    """``assistrl.trainer.ppo`` -> ``trainer``; ``assistrl`` -> ``assistrl``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "assistrl"


def is_module(name: str) -> bool:
    path = SRC.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _absolute(module: str, is_package: bool, level: int, name: str | None) -> str:
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[:len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def imports_of(path: Path) -> list[Import]:
    """Every import of a part of assistrl by the module at ``path`` (the module docstring says which)."""
    module, is_package = module_name(path), path.name == "__init__.py"
    found: list[Import] = []

    def add(target: str, line: int, names: tuple[str, ...], at_import: bool) -> None:
        if target != "assistrl" and not target.startswith("assistrl."):
            return
        while not is_module(target):  # from assistrl.x import a_function
            target = target.rpartition(".")[0]
        found.append(Import(part_of(module), part_of(target), module, line, names, at_import))

    def visit(node: ast.AST, at_import: bool) -> None:
        for child in ast.iter_child_nodes(node):
            here = at_import and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                here = False
            if isinstance(child, ast.Import):
                for alias in child.names:
                    add(alias.name, child.lineno, (), at_import)
            elif isinstance(child, ast.ImportFrom):
                target = _absolute(module, is_package, child.level, child.module) if child.level else child.module
                for alias in child.names:
                    sub = f"{target}.{alias.name}"
                    add(sub if is_module(sub) else str(target), child.lineno, (alias.name,), at_import)
            elif isinstance(child, ast.Constant) and isinstance(child.value, str):
                by_name = re.fullmatch(r"(assistrl(?:\.\w+)+):\w+", child.value)
                if by_name:
                    add(by_name[1], child.lineno, (), False)
            visit(child, here)

    tree = ast.parse(path.read_text(), str(path))
    visit(tree, True)
    if module == "assistrl":
        for name, target, line in lazy_names(tree):
            add(f"assistrl.{target}", line, (name,), False)
    return found


def lazy_names(tree: ast.Module) -> list[tuple[str, str, int]]:
    """``(name, module, line)`` of each lazy name of the namespace (its ``_LAZY = {name: module}``)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.AnnAssign | ast.Assign) and ast.unparse(node).startswith("_LAZY"):
            assert isinstance(node.value, ast.Dict)
            for key, value in zip(node.value.keys, node.value.values):
                assert isinstance(key, ast.Constant) and isinstance(value, ast.Constant)
                out.append((str(key.value), str(value.value), node.lineno))
    assert out, "assistrl/__init__.py has no _LAZY names"
    return out


def import_graph() -> list[Import]:
    """Every import between two parts of assistrl."""
    return [i for path in sorted(PACKAGE.rglob("*.py")) for i in imports_of(path) if i.source != i.target]


def parts() -> set[str]:
    """Every part of assistrl: its top-level modules and subpackages, and the namespace."""
    found = {p.stem for p in PACKAGE.glob("*.py") if p.name != "__init__.py"}
    return found | {p.parent.name for p in PACKAGE.glob("*/__init__.py")} | {"assistrl"}


LAYER = {part: n for n, layer in enumerate(LAYERS) for part in layer}
GRAPH = import_graph()


def _allowed(i: Import) -> str | None:
    for name in i.names or ("",):
        for importer in (i.source, "*"):
            if (importer, i.target, name) in ALLOWED:
                return ALLOWED[importer, i.target, name]
    return None


def test_every_part_has_one_layer():
    listed = [part for layer in LAYERS for part in layer]
    assert len(listed) == len(set(listed)), "a part is in two layers"
    assert set(listed) == parts(), (f"parts without a layer: {sorted(parts() - set(listed))}; layers naming no part: "
                                    f"{sorted(set(listed) - parts())} (LAYERS of tests/test_architecture.py and the "
                                    "table of docs/architecture.md)")


def test_the_graph_is_read_from_every_kind_of_import():
    edges = {(i.source, i.target, i.at_import) for i in GRAPH}
    assert ("driver", "executors", True) in edges  # module level
    assert ("errors", "run", False) in edges and ("errors", "run", True) not in edges  # in a function
    assert ("algorithms", "trainer", False) in edges  # by name: "assistrl.trainer.ppo:PPOConfig"
    assert ("assistrl", "api", False) in edges  # the namespace's lazy names
    assert any(i.source == "api" and i.target == "executors" and not i.at_import for i in GRAPH)  # TYPE_CHECKING


def test_no_part_imports_its_own_layer_or_above():
    upward = [f"{i.module}:{i.line} (layer {LAYER[i.source]}) imports {i.target} (layer {LAYER[i.target]})"
              f"{' ' + ', '.join(i.names) if i.names else ''}"
              for i in GRAPH if i.source in LAYER and i.target in LAYER and LAYER[i.target] >= LAYER[i.source]
              and _allowed(i) is None]
    assert not upward, ("imports against the layers (docs/architecture.md): move the code down, import the lower "
                        "part instead, or list a necessary one in ALLOWED with its reason:\n" + "\n".join(upward))


def test_every_allowed_exception_is_used():
    used = {key for i in GRAPH for key in ALLOWED
            if key[1] == i.target and key[2] in i.names and key[0] in (i.source, "*")
            and LAYER.get(i.target, -1) >= LAYER.get(i.source, -1)}
    assert used == set(ALLOWED), f"exceptions no import needs: {sorted(set(ALLOWED) - used)}"


def page_table() -> dict[str, tuple[int, set[str], set[str]]]:
    """``{part: (layer, parts it imports at import time, parts it imports only later)}`` from the table of
    docs/architecture.md (``| layer | part | at import time | later |``; a note in parentheses is not a part)."""
    out = {}
    for row in PAGE.read_text().splitlines():
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].isdigit():
            names = [set(re.findall(r"`([\w.]+)`", re.sub(r"\([^)]*\)", "", c))) for c in cells[1:]]
            (part,) = names[0]
            out[part] = (int(cells[0]), names[1], names[2])
    return out


def test_the_pages_table_is_the_import_graph():
    at_import: dict[str, set[str]] = defaultdict(set)
    later: dict[str, set[str]] = defaultdict(set)
    for i in GRAPH:
        (at_import if i.at_import else later)[i.source].add(i.target)
    want = {part: (LAYER[part], at_import[part], later[part] - at_import[part]) for part in LAYER}
    table = page_table()
    assert set(table) == set(want), f"parts missing from the page: {sorted(set(want) - set(table))}"
    wrong = {part: f"layer {w[0]}, at import time {sorted(w[1])}, later {sorted(w[2])}"
             for part, w in want.items() if table[part] != w}
    assert not wrong, f"docs/architecture.md's table differs from the code for: {wrong}"


@pytest.mark.parametrize("part", ["validation", "plugins", "system"])
def test_the_lowest_layer_imports_nothing_of_the_package(part):
    assert not [i for i in GRAPH if i.source == part]
