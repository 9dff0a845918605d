"""What robot-guard takes from the fleet file when no flag says otherwise: ROS 2, router."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from fleet.config.loader import decode_team
from fleet.wire import keys
from fleet.wire.messages import Command
from robot_guard.base import Ros2Out
from robot_guard.process import build_parser, ros2_out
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


def _out(robot: str, *flags: str) -> Ros2Out | None:
    args = build_parser().parse_args(["fleet.toml", "--robot", robot, *flags])
    return ros2_out(args, decode_team(FLEET.format(router="")))


def test_the_robots_namespace_and_the_ros2_table_are_the_defaults() -> None:
    assert _out("a") == Ros2Out("tb3_a", stamped=True, key_format="rmw_zenoh", domain=7)
    assert _out("b") is None  # no namespace in the file, none on the command line


@pytest.mark.parametrize(
    ("robot", "flags", "expected"),
    [
        ("a", ["--no-ros2"], None),
        ("a", ["--no-ros2-stamped", "--ros2-keys", "bridge"], Ros2Out("tb3_a", False, "bridge", 7)),
        ("b", ["--ros2-namespace", "x", "--ros2-domain", "3"], Ros2Out("x", True, "rmw_zenoh", 3)),
        ("a", ["--ros2-namespace", "other"], Ros2Out("other", True, "rmw_zenoh", 7)),
    ],
)
def test_flags_override_the_fleet_file(
    robot: str, flags: list[str], expected: Ros2Out | None
) -> None:
    assert _out(robot, *flags) == expected


def test_a_guard_without_connect_flags_joins_the_fleet_files_router(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET.format(router=f'router = "{router}"'))
    with Recorder(bus, keys.base(fleet_name, "b")) as base:
        guard = spawn(
            [
                "-m",
                "robot_guard",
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
        # disarmed: zeros at the frame rate, via the router
        wait_until(lambda: len(base) >= 3, 20.0, "base commands through the fleet file's router")
        assert guard.stop() == 0
    assert all(c.v == 0.0 and c.w == 0.0 for c in base.decoded(Command))
