"""The layers hold: the control law, the file schema and the perception load no transport,
viewer or plotting.

Each check imports every module of a package in a fresh interpreter, so nothing another test
imported earlier can hide an import, and lists what ended up in ``sys.modules``.
"""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import pytest

import fleet.config
import fleet.control
import fleet.perception

HEAVY = ("zenoh", "rerun", "matplotlib")
PACKAGES = {
    "fleet.control": fleet.control.__path__,
    "fleet.config": fleet.config.__path__,
    "fleet.perception": fleet.perception.__path__,
}


def _loaded_after_importing(package: str) -> list[str]:
    """Every name in ``sys.modules`` after a fresh interpreter imports each module of
    ``package``."""
    modules = [f"{package}.{m.name}" for m in pkgutil.iter_modules(PACKAGES[package])]
    assert modules, f"{package} has no modules"
    script = (
        f"import importlib, sys\nfor name in {modules!r}:\n    importlib.import_module(name)\n"
        "print('\\n'.join(sorted(sys.modules)))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True
    )
    return run.stdout.split()


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_pure_layers_import_no_transport_viewer_or_plotting(package: str) -> None:
    top_level = {name.partition(".")[0] for name in _loaded_after_importing(package)}
    assert [m for m in HEAVY if m in top_level] == []


def test_control_loads_no_other_fleet_layer_and_no_msgspec() -> None:
    loaded = _loaded_after_importing("fleet.control")
    assert [m for m in loaded if m.startswith("fleet.") and not m.startswith("fleet.control")] == []
    assert "msgspec" not in loaded
