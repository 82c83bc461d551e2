"""The package's import graph, read from the source (AST): one-way layers, no cycles.

Every import counts, including those inside functions: a lazy import that
closes a circle is still a circle, only one that fails later.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "helijax"


def _modules(pkg: Path) -> dict[str, Path]:
    return {p.stem: p for p in pkg.glob("*.py")}


def import_graph(pkg: Path = PKG) -> dict[str, set[str]]:
    """module -> modules of the package it imports (``__init__`` for the package itself)."""
    mods = _modules(pkg)
    name = pkg.name
    graph: dict[str, set[str]] = {}
    for mod, path in mods.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            found: list[str] = []
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                if node.module is None:  # from . import _x
                    found = [a.name for a in node.names if a.name in mods] or ["__init__"]
                else:
                    found = [node.module.split(".")[0]]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                parts = node.module.split(".")
                if parts[0] == name:
                    found = [parts[1] if len(parts) > 1 else "__init__"]
            elif isinstance(node, ast.Import):
                for a in node.names:
                    parts = a.name.split(".")
                    if parts[0] == name:
                        found.append(parts[1] if len(parts) > 1 else "__init__")
            elif isinstance(node, ast.ImportFrom) and node.level > 1:
                raise AssertionError(f"{path.name}: relative import above the package")
            targets |= {t for t in found if t in mods and t != mod}
        graph[mod] = targets
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path [a, b, ..., a], or None (depth-first search, three colours)."""
    colour = dict.fromkeys(graph, 0)
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        colour[u] = 1
        stack.append(u)
        for v in sorted(graph[u]):
            if colour[v] == 1:
                return stack[stack.index(v):] + [v]
            if colour[v] == 0:
                found = visit(v)
                if found:
                    return found
        stack.pop()
        colour[u] = 2
        return None

    for u in sorted(graph):
        if colour[u] == 0:
            found = visit(u)
            if found:
                return found
    return None


def test_the_package_imports_have_no_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_finder_finds_a_lazy_cycle(tmp_path):
    # The check itself must be able to fail: a cycle closed by an import inside a function.
    pkg = tmp_path / "helijax"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from ._a import f\n")
    (pkg / "_a.py").write_text("from ._b import g\n\ndef f():\n    return g()\n")
    (pkg / "_b.py").write_text("def g():\n    from . import _a\n    return _a\n")
    (pkg / "_c.py").write_text("import helijax._a\n")
    graph = import_graph(pkg)
    assert graph["_c"] == {"_a"} and graph["__init__"] == {"_a"}
    assert find_cycle(graph) == ["_a", "_b", "_a"]
    (pkg / "_b.py").write_text("def g():\n    return 1\n")
    assert find_cycle(import_graph(pkg)) is None


@pytest.mark.parametrize("low, high", [
    ("_store", "_sweep"), ("_store", "jax"), ("_lyapunov", "_model"), ("_sweep", "_scripts"),
    ("_sweep", "_runs"), ("_sweep", "_dask"), ("_errors", "_sweep"), ("_provenance", "_sweep"),
    ("_regimes", "_sweep"), ("_runs", "_sweep"),
])
def test_lower_floors_do_not_import_higher_ones(low, high):
    """The design's floors: nothing below knows about anything above it (DESIGN.md)."""
    if high == "jax":
        src = (PKG / f"{low}.py").read_text(encoding="utf-8")
        tree = ast.parse(src)
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
                  and n.level == 0}
        assert "jax" not in names, f"{low} imports jax"
        return
    graph = import_graph()
    seen, todo = set(), [low]
    while todo:
        u = todo.pop()
        for v in graph[u]:
            if v not in seen:
                seen.add(v)
                todo.append(v)
    assert high not in seen, f"{low} reaches {high}"
