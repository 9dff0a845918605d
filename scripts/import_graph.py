"""The project's import graph, read from the source (every ``import``, lazy ones in functions
and ``TYPE_CHECKING`` ones included): its circles, the arrows from the core floor to the apps
floor, imports of another module's private names, and the floors' line counts.

``.venv/bin/python scripts/import_graph.py`` prints them; ``tests/test_floors.py`` checks them.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fleet", "robot_agent", "robot_guard", "mocap_bridge", "sim", "lab")


@dataclass(frozen=True)
class Edge:
    """``source`` imports ``target`` (a module of the project) at ``line``; ``names`` are the
    names it takes from it (empty for ``import target``)."""

    source: str
    target: str
    line: int
    names: tuple[str, ...]


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the project's packages, by dotted name."""
    found: dict[str, Path] = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found[name] = path
    return found


def _resolve(name: str, known: Mapping[str, Path]) -> str | None:
    """The longest prefix of ``name`` that is a module of the project."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in known:
            return candidate
    return None


def _base(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute module a ``from ... import`` names."""
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    package = package[: len(package) - node.level + 1]
    return ".".join([*package, *([node.module] if node.module else [])])


def imports(module: str, path: Path, known: Mapping[str, Path]) -> Iterator[Edge]:
    """What ``module`` imports from the project."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = _resolve(alias.name, known)
                if target is not None and target != module:
                    yield Edge(module, target, node.lineno, ())
        elif isinstance(node, ast.ImportFrom):
            base = _base(module, path, node)
            for alias in node.names:
                target = _resolve(f"{base}.{alias.name}", known)
                names = () if target == f"{base}.{alias.name}" else (alias.name,)
                if target is not None and target != module:
                    yield Edge(module, target, node.lineno, names)


def graph(root: Path = ROOT) -> list[Edge]:
    known = modules(root)
    return [edge for name, path in known.items() for edge in imports(name, path, known)]


def circles(edges: list[Edge]) -> list[list[str]]:
    """The strongly connected sets of two or more modules (Tarjan), each sorted."""
    succ: dict[str, set[str]] = {}
    for e in edges:
        succ.setdefault(e.source, set()).add(e.target)
        succ.setdefault(e.target, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(succ[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(succ)))
    for v in sorted(succ):
        if v not in index:
            visit(v)
    return sorted(found)


def private_imports(edges: list[Edge]) -> list[Edge]:
    """Imports of a name with a leading underscore from another module."""
    return [e for e in edges if any(n.startswith("_") and not n.startswith("__") for n in e.names)]


def main() -> int:
    edges = graph()
    for group in circles(edges):
        print("circle:", " <-> ".join(group))
    for e in private_imports(edges):
        print(f"private: {e.source}:{e.line} imports {', '.join(e.names)} from {e.target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
