"""The shape of the project's code: functions over 80 lines, signatures with more than 6
positional parameters, module docstrings over 10 lines, and lines per package.

``.venv/bin/python scripts/code_shape.py`` prints them (CONTRIBUTING.md's limits).
"""

from __future__ import annotations

import ast
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fleet", "robot_agent", "robot_guard", "mocap_bridge", "sim", "lab")
LONG_FUNCTION = 80  # lines
MANY_POSITIONAL = 6
LONG_DOCSTRING = 10  # lines


@dataclass(frozen=True)
class Function:
    where: str  # path:line
    name: str
    lines: int
    positional: int
    reason: bool  # its docstring says why it is long


def _files(root: Path) -> list[Path]:
    return [p for package in PACKAGES for p in sorted((root / package).rglob("*.py"))]


def functions(path: Path, root: Path = ROOT) -> list[Function]:
    tree = ast.parse(path.read_text(), str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            positional = len(node.args.posonlyargs) + len(node.args.args)
            if node.args.args and node.args.args[0].arg in ("self", "cls"):
                positional -= 1
            doc = ast.get_docstring(node) or ""
            end = node.end_lineno or node.lineno
            found.append(
                Function(
                    f"{path.relative_to(root)}:{node.lineno}",
                    node.name,
                    end - node.lineno + 1,
                    positional,
                    "long because" in doc.lower(),
                )
            )
    return found


def docstring_lines(path: Path) -> int:
    doc = ast.get_docstring(ast.parse(path.read_text(), str(path)), clean=False)
    return 0 if doc is None else len(doc.strip().splitlines())


def lines_per_package(root: Path = ROOT) -> Counter[str]:
    counts: Counter[str] = Counter()
    for path in _files(root):
        parts = path.relative_to(root).parts
        key = "/".join(parts[:2]) if len(parts) > 2 else parts[0]
        counts[key] += len(path.read_text().splitlines())
    return counts


def main() -> int:
    every = [f for path in _files(ROOT) for f in functions(path)]
    long = sorted((f for f in every if f.lines > LONG_FUNCTION), key=lambda f: -f.lines)
    said = sum(f.reason for f in long)
    print(f"functions over {LONG_FUNCTION} lines: {len(long)} ({said} say why)")
    for f in long:
        print(f"  {f.lines:4d} {f.where} {f.name}{'' if not f.reason else ' (says why)'}")
    many = [f for f in every if f.positional > MANY_POSITIONAL]
    print(f"signatures with over {MANY_POSITIONAL} positional parameters: {len(many)}")
    for f in sorted(many, key=lambda f: -f.positional):
        print(f"  {f.positional:4d} {f.where} {f.name}")
    docs = [(docstring_lines(p), p) for p in _files(ROOT)]
    docs = sorted((d for d in docs if d[0] > LONG_DOCSTRING), key=lambda d: -d[0])
    print(f"module docstrings over {LONG_DOCSTRING} lines: {len(docs)}")
    for n, p in docs:
        print(f"  {n:4d} {p.relative_to(ROOT)}")
    print("lines per package:")
    for key, n in sorted(lines_per_package().items()):
        print(f"  {n:6d} {key}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
