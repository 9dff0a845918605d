"""The deploy/ files work as shipped: each systemd unit's command line parses, its files load."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

import pytest

from fleet.cli import build_parser as fleet_parser
from fleet.config.loader import load_team
from fleet.config.rig import load_rig, team_problem
from mocap_bridge.process import build_parser as bridge_parser
from robot_agent.process import build_parser as agent_parser
from robot_guard.process import build_parser as guard_parser

ROOT = Path(__file__).resolve().parents[1]
UNITS = sorted((ROOT / "deploy" / "systemd").glob("*.service"))
PARSERS = {
    "robot-agent": agent_parser,
    "robot-guard": guard_parser,
    "mocap-bridge": bridge_parser,
    "fleet": fleet_parser,
}


def exec_start(unit: Path) -> list[str]:
    """The unit's ExecStart as argv, continuation lines joined, ``%i`` as robot r1."""
    text = unit.read_text().replace("\\\n", " ")
    line = next(ln for ln in text.splitlines() if ln.startswith("ExecStart="))
    return shlex.split(line.removeprefix("ExecStart=").replace("%i", "r1"))


@pytest.mark.parametrize(
    "unit", [u for u in UNITS if Path(exec_start(u)[0]).name in PARSERS], ids=lambda u: u.name
)
def test_each_units_command_line_parses_and_its_files_load(unit: Path) -> None:
    argv = exec_start(unit)
    args: argparse.Namespace = PARSERS[Path(argv[0]).name]().parse_args(argv[1:])
    if getattr(args, "file", None) is not None:
        team = load_team(ROOT / args.file)
        assert args.robot in team.ids
        assert args.fleet == team.name
    if getattr(args, "rig", None) is not None:
        rig = load_rig(ROOT / args.rig)
        assert rig.bodies
        if args.source is None:
            assert rig.source is not None  # the rig names the source
        if args.team is not None:
            robots = load_team(ROOT / args.team).robots
            assert team_problem(rig, [(r.id, r.body) for r in robots]) is None


def test_every_unit_is_checked() -> None:
    programs = {Path(exec_start(u)[0]).name for u in UNITS}
    assert programs == set(PARSERS)
    assert len(UNITS) == 4


def test_only_the_guard_unit_writes_to_the_base() -> None:
    """The agent's unit carries no ROS 2 flag (the agent has none); the guard's parses them."""
    for unit in UNITS:
        argv = exec_start(unit)
        if Path(argv[0]).name == "robot-agent":
            assert not [a for a in argv if a.startswith("--ros2")]
    args = guard_parser().parse_args(["f.toml", "--robot", "r1", "--ros2-namespace", "tb3_1"])
    assert args.ros2_namespace == "tb3_1"
