"""``fleet --help``, ``fleet status``, ``fleet stop`` and ``fleet go`` run on the core install.

Each case runs ``fleet`` in a fresh interpreter in which every module of an extra
(:data:`fleet.node.extras.EXTRA_OF`: rerun, matplotlib, pybullet, ...) fails to import, as on a
robot's computer or an operator's laptop with the core alone, and lists what got imported:
numpy neither (the control law's, which the operator's tools do not need). A command that does
need an extra still says which, in one line. tests/test_install.py runs the real core venv.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from fleet.node import exits
from fleet.node.extras import EXTRA_OF
from lab.bench.transport import free_port
from lab.cli import ENGINES, HELP_ELSEWHERE, RRD_NAME
from tests.conftest import ROOT

_CORE = """
import importlib.abc, json, sys
BLOCKED = {blocked!r}
class Core(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Core())
from lab.entry import cli
try:
    code = cli({argv!r})
except SystemExit as end:
    code = end.code
print(json.dumps([code, sorted({{m.partition(".")[0] for m in sys.modules}})]))
"""


def run_core(*argv: str) -> tuple[int, str, str, list[str]]:
    """``fleet ARGV`` with the extras' modules blocked: its exit status, stdout (without the
    probe's line), stderr and the top-level modules it imported."""
    script = _CORE.format(blocked=sorted(EXTRA_OF), argv=list(argv))
    run = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    *out, probe = run.stdout.splitlines() or [""]
    assert probe.startswith("["), run.stdout + run.stderr
    code, modules = json.loads(probe)
    return code, "\n".join(out), run.stderr, modules


def test_the_probe_blocks_an_extra() -> None:
    """The check can fail: with the extras blocked, a command that needs [viz] says so."""
    code, _, err, _ = run_core("record", "--help")
    assert code == exits.FAILURE
    assert err.startswith("fleet record needs the ["), err
    assert len(err.splitlines()) == 1, err


@pytest.mark.parametrize(
    "argv", [["--help"], ["status", "--help"], ["stop", "--help"], ["go", "--help"]]
)
def test_help_runs_on_the_core_and_imports_no_numpy(argv: list[str]) -> None:
    code, out, err, modules = run_core(*argv)
    assert (code, err) == (0, ""), err
    assert out.startswith("usage: fleet"), out
    assert [m for m in ("numpy", *EXTRA_OF) if m in modules] == []


def test_fleet_help_lists_stop_go_and_status() -> None:
    _, out, _, _ = run_core("--help")
    for command in ("stop", "go", "status"):
        assert f"    {command} " in out, out


def test_status_runs_on_the_core(router: str, fleet_name: str) -> None:
    """``fleet status`` listens to the test's router and prints its screen (nothing heard of a
    fresh fleet: exit 1), without numpy or an extra."""
    code, out, err, modules = run_core(
        "status", "--connect", router, "--fleet", fleet_name, "--wait", "0.3"
    )
    assert (code, err) == (exits.FAILURE, ""), out + err
    assert out.splitlines()[0].startswith(f"fleet {fleet_name}: "), out
    assert [m for m in ("numpy", *EXTRA_OF) if m in modules] == []


def test_stop_runs_on_the_core() -> None:
    """``fleet stop`` pointed at a port where nothing listens: it ran (exit 1, naming where it
    was pointed), not a missing extra."""
    dead = f"tcp/127.0.0.1:{free_port()}"
    code, out, err, modules = run_core("stop", "--connect", dead, "--timeout", "0.2")
    assert code == exits.FAILURE
    assert dead in out + err, out + err
    assert "extra" not in err, err
    assert [m for m in ("numpy", *EXTRA_OF) if m in modules] == []


def test_the_parsers_constants_are_the_modules() -> None:
    """lab.cli spells these so that building the parser imports no numpy."""
    from lab.eval.evaluate import ENGINES as EVAL_ENGINES
    from lab.live.up import RRD_NAME as UP_RRD_NAME

    assert (ENGINES, RRD_NAME) == (EVAL_ENGINES, UP_RRD_NAME)


def test_the_help_lines_lab_cli_spells_are_the_modules() -> None:
    """lab.cli spells these so that ``fleet --help`` imports neither zenoh nor the registry."""
    from lab.live import check_rig, estop, status

    assert HELP_ELSEWHERE == {**estop.HELP, "status": status.HELP, "check-rig": check_rig.HELP}


def test_importing_lab_cli_imports_no_command_s_modules() -> None:
    """``import lab.cli`` builds no command's flags: no zenoh, msgspec, config or live module
    (each subcommand's modules come when it is parsed or runs)."""
    script = "import sys, lab.cli; print(' '.join(sorted(sys.modules)))"
    run = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    loaded = run.stdout.split()
    assert "lab.cli" in loaded, run.stdout + run.stderr
    heavy = ("zenoh", "msgspec", "numpy", "fleet.config", "fleet.node.zsession", "lab.live")
    assert [m for m in loaded if m.startswith(heavy)] == []


def test_scenarios_random_runs_on_the_core(tmp_path: Path) -> None:
    """``fleet scenarios random`` is stdlib alone: it writes its files without numpy or an
    extra (lab.cli imports the generator only when the command runs)."""
    code, out, err, modules = run_core(
        "scenarios", "random", "--seed", "1", "--count", "2", "--out", str(tmp_path)
    )
    assert (code, err) == (0, ""), err
    assert out.splitlines() == [str(tmp_path / f"random-1-00{k}.toml") for k in range(2)]
    assert [m for m in ("numpy", *EXTRA_OF) if m in modules] == []
