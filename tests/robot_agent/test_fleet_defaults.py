"""What robot-agent takes from the fleet file when no flag says otherwise (its router), and the
ROS 2 flags it no longer has (they are robot-guard's)."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from fleet.wire import keys
from fleet.wire.messages import Command
from robot_agent.process import build_parser
from tests.conftest import Recorder, Spawn, wait_until

FLEET = """\
name = "small"
rate = 20.0
{router}
[control]
d = 1.0
[ros2]
stamped = true
keys = "rmw_zenoh"
domain = 7
[[robots]]
id = "a"
namespace = "tb3_a"
pose = [1.0, 0.0, 0.0]
[[robots]]
id = "b"
pose = [-1.0, 1.0, 0.0]
[[robots]]
id = "c"
pose = [-1.0, -1.0, 0.0]
"""


@pytest.mark.parametrize(
    "flag", ["--ros2-namespace=x", "--no-ros2", "--ros2-stamped", "--ros2-keys=bridge"]
)
def test_the_ros2_flags_are_the_guards_not_the_agents(
    flag: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["fleet.toml", "--robot", "a", flag])
    assert exit_.value.code == 2
    assert "unrecognized arguments" in capsys.readouterr().err


def test_an_agent_without_connect_flags_joins_the_fleet_files_router(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET.format(router=f'router = "{router}"'))
    with Recorder(bus, keys.cmd(fleet_name, "b")) as cmds:
        agent = spawn(
            [
                "-m",
                "robot_agent",
                str(path),
                "--robot",
                "b",
                "--mode",
                "client",
                "--no-multicast-scouting",
                "--fleet",
                fleet_name,
            ]
        )
        # no frames: a stale agent still sends zero commands at the frame rate, via the router
        wait_until(lambda: len(cmds) >= 3, 20.0, "commands through the fleet file's router")
        assert agent.stop() == 0
    assert all(c.v == 0.0 and c.w == 0.0 for c in cmds.decoded(Command))
