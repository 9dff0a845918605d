"""robot-guard stays small: importing it (and loading a fleet file) pulls in no numpy, scipy,
rerun or matplotlib, and no rosbags until ROS 2 output is on."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.conftest import ROOT

HEAVY = ("numpy", "scipy", "rerun", "matplotlib", "rosbags")


def _loaded_after(code: str) -> list[str]:
    report = f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))"
    probe = f"{code}\nimport json, sys\n{report}"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, check=True
    )
    return list(json.loads(out.stdout.splitlines()[-1]))


def test_importing_the_guard_and_loading_a_fleet_file_loads_nothing_heavy() -> None:
    code = (
        "import robot_guard.process\n"
        "from fleet.config.loader import load_team\n"
        "load_team('deploy/fleets/lab.toml')\n"
        "load_team('deploy/scenarios/pair.toml')\n"
        "robot_guard.process.build_parser().parse_args(['f.toml', '--robot', 'r1'])"
    )
    assert _loaded_after(code) == []


def test_the_probe_sees_a_heavy_import() -> None:
    """The check above can fail: the same probe after importing numpy names it."""
    assert _loaded_after("import robot_guard.process\nimport numpy") == ["numpy"]
