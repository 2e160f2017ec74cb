"""The package's import layering, read from the source with ``ast`` (nothing is imported):
no import cycle among ``diver_follow.*`` modules, and the runtime (core modules and nodes)
imports nothing from ``diver_follow.tools``. Imports inside functions count: a deferred
import is still a dependency."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "diver_follow"
TOOLS = "diver_follow.tools"


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = list(path.relative_to(package.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """Module -> the ``diver_follow`` modules it imports (``from M import n`` counts as
    ``M.n`` when that is a module, else ``M``; relative imports resolved)."""
    files = {module_name(p, package): p for p in sorted(package.rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        is_pkg = path.name == "__init__.py"
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.split(".")[0] == "diver_follow")
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                if base.split(".")[0] != "diver_follow":
                    continue
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    deps.add(sub if sub in files else base)
        graph[mod] = {d for d in deps if d != mod}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as [m0, m1, ..., m0], or None."""
    state: dict[str, int] = {}   # 1 on the current path, 2 done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return path[path.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def runtime_imports_of_tools(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(importer, imported) for every module outside ``diver_follow.tools`` that imports
    something inside it."""
    def inside(m: str) -> bool:
        return m == TOOLS or m.startswith(TOOLS + ".")
    return sorted((m, d) for m, deps in graph.items() if not inside(m)
                  for d in deps if inside(d))


def test_the_graph_sees_the_package():
    g = import_graph()
    assert "diver_follow.nodes.detector" in g and "diver_follow.tools.cli" in g
    assert "diver_follow.detector" in g["diver_follow.pipeline"]
    assert "diver_follow.footage.truth" in g["diver_follow.bags"]   # a relative import


def test_find_cycle_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_runtime_does_not_import_the_tools():
    bad = runtime_imports_of_tools(import_graph())
    assert not bad, "outside diver_follow/tools/: " + ", ".join(f"{a} imports {b}"
                                                               for a, b in bad)
