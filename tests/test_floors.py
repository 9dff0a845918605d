"""The two floors hold (CONTRIBUTING.md): the core a robot installs imports nothing from the lab's
apps, lazily or not; inside the core each layer imports only the layers below it; no module
takes another's private names; and the import graph has no circle. Read from the source by
``scripts/import_graph.py``, every ``import`` counted, in functions and under
``TYPE_CHECKING`` too. Each check is first shown to catch its fault on a small tree made here.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from scripts.import_graph import Edge, circles, graph, modules, private_imports

# The core's layers, lowest first: a module imports only from its own package and lower layers.
CORE = {
    "fleet.control": 0,  # the paper's law: pure functions
    "fleet.wire": 0,  # key expressions, messages, ROS 2 cmd_vel
    "fleet.perception": 1,  # targets from a robot's scans: detection, tracking, fusion
    "fleet.config": 1,  # the files: schema, loader, rig
    "fleet.security": 2,  # keys, certificates, access control
    "fleet.node": 3,  # what every process shares: session, start-up, loop, exits
    "robot_agent": 4,
    "robot_guard": 4,
}
ROOTS = {"fleet": -1}  # fleet/__init__.py: its docstring only
# ``python -m fleet`` is the ``fleet`` command (lab.entry), kept for the scripts and units that
# run it so: a launcher that no module imports, the one core file allowed to start an app.
LAUNCHERS = {"fleet.__main__"}
APPS = ("lab", "sim", "mocap_bridge")


def layer(module: str) -> str | None:
    """The core layer ``module`` belongs to, or None for an app module."""
    for name in sorted((*CORE, *ROOTS), key=len, reverse=True):
        if module == name or module.startswith(f"{name}."):
            return name
    return None


def violations(edges: list[Edge]) -> list[str]:
    """Every import of a core module that reaches an app, or a layer not below its own."""
    found = []
    for e in edges:
        source = layer(e.source)
        if source is None or e.source in LAUNCHERS:
            continue
        target = layer(e.target)
        if target is None:
            found.append(f"{e.source}:{e.line} (core) imports {e.target} (an app)")
        elif target != source and CORE.get(target, -1) >= CORE.get(source, -1):
            found.append(f"{e.source}:{e.line} ({source}) imports {e.target} ({target})")
    return found


# What issue 25 has still to take apart; each line goes when its fix lands (the checks below
# compare exactly, so a fixed one left here fails as surely as a new one).
STILL_TO_GO_LAYERS: list[str] = []
STILL_TO_GO_CIRCLES: list[list[str]] = []
STILL_TO_GO_PRIVATE: list[str] = []


@pytest.fixture(scope="module")
def edges() -> list[Edge]:
    return graph()


def test_the_core_imports_no_app_and_each_layer_only_the_layers_below(edges: list[Edge]) -> None:
    assert sorted(set(violations(edges))) == STILL_TO_GO_LAYERS


def test_the_import_graph_has_no_circle(edges: list[Edge]) -> None:
    assert circles(edges) == STILL_TO_GO_CIRCLES


def test_no_module_imports_another_modules_private_names(edges: list[Edge]) -> None:
    found = sorted(
        f"{e.source}:{e.line} {name} from {e.target}"
        for e in private_imports(edges)
        for name in e.names
    )
    assert found == STILL_TO_GO_PRIVATE


def test_the_launcher_is_imported_by_no_module(edges: list[Edge]) -> None:
    assert [e.source for e in edges if e.target in LAUNCHERS] == []


def test_every_package_is_on_a_floor(edges: list[Edge]) -> None:
    tops = {m.split(".")[0] for e in edges for m in (e.source, e.target)}
    assert tops <= {"fleet", *APPS, "robot_agent", "robot_guard"}
    for e in edges:
        if e.source.startswith("fleet.") and layer(e.source) in ROOTS and e.source not in LAUNCHERS:
            pytest.fail(f"{e.source} is in no layer of the core")


def _apps_loaded_after_importing(names: list[str]) -> list[str]:
    """The app modules in ``sys.modules`` after a fresh interpreter imports ``names``."""
    script = (
        f"import importlib, sys\nfor name in {names!r}:\n    importlib.import_module(name)\n"
        "print('\\n'.join(sorted(sys.modules)))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    )
    return [m for m in run.stdout.split() if m.split(".")[0] in APPS]


def test_importing_every_core_module_loads_no_app() -> None:
    """What the graph says, seen at run time: importing every core module (the agent and the
    guard with it; a ``__main__`` runs a program, so it is left out) loads no app module; the
    same probe with the ``fleet`` command's parser added sees it."""
    core = sorted(m for m in modules() if layer(m) is not None and not m.endswith("__main__"))
    assert "robot_agent.process" in core
    assert "robot_guard.process" in core
    assert _apps_loaded_after_importing(core) == []
    assert "lab.cli" in _apps_loaded_after_importing([*core, "lab.cli"])


# ---- each check catches its fault ---------------------------------------------------------


def _tree(root: Path, files: dict[str, str]) -> list[Edge]:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return graph(root)


BASE = {
    "fleet/__init__.py": "",
    "fleet/control/__init__.py": "",
    "fleet/control/law.py": "X = 1\n",
    "fleet/node/__init__.py": "",
    "lab/__init__.py": "",
    "lab/cli.py": "from fleet.control.law import X\n",
}


def test_a_lazy_import_of_an_app_in_the_core_is_caught(tmp_path: Path) -> None:
    lazy = "def f() -> None:\n    from lab import cli\n"
    found = violations(_tree(tmp_path, {**BASE, "fleet/node/start.py": lazy}))
    assert found == ["fleet.node.start:2 (core) imports lab.cli (an app)"]
    assert violations(_tree(tmp_path, {**BASE, "fleet/node/start.py": "X = 2\n"})) == []


def test_an_import_up_the_layers_is_caught(tmp_path: Path) -> None:
    up = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from fleet.node import start\n"
    found = violations(
        _tree(tmp_path, {**BASE, "fleet/node/start.py": "", "fleet/control/up.py": up})
    )
    assert found == ["fleet.control.up:3 (fleet.control) imports fleet.node.start (fleet.node)"]


def test_a_circle_and_a_private_import_are_caught(tmp_path: Path) -> None:
    files = {**BASE, "lab/a.py": "from lab import b\n", "lab/b.py": "from lab.a import _hidden\n"}
    edges = _tree(tmp_path, files)
    assert circles(edges) == [["lab.a", "lab.b"]]
    assert [(e.source, e.names) for e in private_imports(edges)] == [("lab.b", ("_hidden",))]
