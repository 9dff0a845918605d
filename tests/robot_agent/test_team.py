"""The team an agent reads: fleet files and scenario files (fleet.config.loader.load_team)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from fleet.config.loader import (
    ConfigError,
    decode_scenario,
    decode_team,
    load_scenario,
    load_team,
)
from fleet.config.rig import load_rig
from fleet.config.schema import FleetFile
from tests.robot_agent.helpers import ROOT, SCENARIO

LAB = ROOT / "deploy" / "fleets" / "lab.toml"

FLEET = """\
name = "small"
rate = 20.0

[control]
d = 1.0

[[robots]]
id = "a"
pose = [1.0, 0.0, 0.0]
[[robots]]
id = "b"
pose = [-1.0, 1.0, 0.0]
[[robots]]
id = "c"
pose = [-1.0, -1.0, 0.0]
"""


def error_of(text: str, overrides: tuple[str, ...] = ()) -> str:
    with pytest.raises(ConfigError) as info:
        decode_team(text, "x.toml", overrides)
    return str(info.value)


def test_lab_fleet_is_five_waffle_pis_at_d_0_9() -> None:
    team = load_team(LAB)
    assert team.name == "lab"
    assert team.ids == ("r1", "r2", "r3", "r4", "r5")
    assert team.rate == 50.0
    assert team.control.d == 0.9
    assert (team.control.v_max, team.control.w_max) == (0.26, 1.82)
    assert team.router == "tcp/192.168.1.10:7447"
    assert (team.ros2.stamped, team.ros2.keys) == (True, "bridge")
    assert [(r.model, r.body, r.namespace) for r in team.robots] == [
        ("waffle_pi", f"tb3_{k}", f"tb3_{k}") for k in range(1, 6)
    ]


def test_the_lab_fleet_files_bodies_are_the_lab_rigs() -> None:
    rig = load_rig(ROOT / "deploy" / "rigs" / "qualisys-lab.toml")
    for robot in load_team(LAB).robots:
        assert robot.body is not None
        body = rig.body(robot.body)
        assert body is not None
        assert (body.id, body.kind) == (robot.id, "robot")


def test_a_fleet_file_without_the_new_fields_takes_their_defaults() -> None:
    team = decode_team(FLEET)
    assert team.router is None
    assert (team.ros2.stamped, team.ros2.keys, team.ros2.domain) == (False, "bridge", 0)
    assert {(r.model, r.body, r.namespace) for r in team.robots} == {("waffle_pi", None, None)}


def test_a_scenario_file_gives_its_team() -> None:
    scenario = load_scenario(SCENARIO)
    team = load_team(SCENARIO)
    assert (team.name, team.rate, team.control, team.robots) == (
        scenario.name,
        scenario.rate,
        scenario.control,
        scenario.robots,
    )


ROOM = """\
[safety]
margin = 0.1
target_radius = 0.3
[arena]
x = [-4.0, 4.0]
y = [-3.0, 3.0]
[[obstacles]]
id = "pillar"
center = [2.5, 2.5]
radius = 0.2
"""


def test_a_fleet_file_gives_the_filter_its_room() -> None:
    team = decode_team(FLEET.replace("[control]", ROOM + "[control]"))
    assert (team.safety.enabled, team.safety.margin, team.safety.target_radius) == (
        True,
        0.1,
        0.3,
    )
    assert team.arena is not None
    assert team.arena.bounds == (-4.0, 4.0, -3.0, 3.0)
    assert [(o.id, o.center, o.radius) for o in team.obstacles] == [("pillar", (2.5, 2.5), 0.2)]
    assert team.target_radii == ()  # a fleet file has no targets
    assert decode_team(FLEET, overrides=["safety.enabled=false"]).safety.enabled is False


def test_a_scenario_gives_its_team_the_room_and_each_targets_own_radius() -> None:
    text = (
        (ROOT / "deploy" / "scenarios" / "pair.toml")
        .read_text()
        .replace("[control]", ROOM + "[control]")
        .replace('id = "t2"', 'id = "t2"\nradius = 0.4')
    )
    scenario = decode_scenario(text)
    team = decode_team(text)
    assert (team.safety, team.arena, team.obstacles) == (
        scenario.safety,
        scenario.arena,
        scenario.obstacles,
    )
    assert team.target_radii == (("t2", 0.4),)


def test_a_fleet_file_keeps_the_robot_order() -> None:
    team = decode_team(FLEET)
    assert team.ids == ("a", "b", "c")
    assert team.robots[1].pose == (-1.0, 1.0, 0.0)
    assert team.control.method == "clearance"  # the default of a file that names none


def test_overrides_apply_to_a_fleet_file() -> None:
    assert decode_team(FLEET, overrides=["control.d=1.2", "rate=10"]).control.d == 1.2


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda t: t.split('[[robots]]\nid = "c"')[0],
            "x.toml: robots: need at least 3 robots, got 2",
        ),
        (
            lambda t: t.replace('id = "c"', 'id = "a"'),
            "x.toml: robots[2].id: duplicate id 'a', already used by robots[0].id",
        ),
        (
            lambda t: t.replace("[-1.0, 1.0, 0.0]", "[-1.0, inf, 0.0]"),
            "x.toml: robots[1].pose[1]: must be finite, got inf",
        ),
        (lambda t: t.replace("rate = 20.0", "rate = -1"), "x.toml: rate: must be > 0, got -1.0"),
        (
            lambda t: t.replace("rate = 20.0\n", ""),
            "x.toml: rate: missing required field",
        ),
        (
            lambda t: t.replace("rate = 20.0", "rate = 20.0\nspeed = 2"),
            "x.toml: speed: unknown field "
            "(known: name, description, rate, router, control, safety, arena, obstacles, ros2, "
            "security, robots)",
        ),
        (
            lambda t: t.replace("d = 1.0", "d = 0"),
            "x.toml: control.d: must be > 0, got 0.0",
        ),
        (lambda t: t.replace("rate = 20.0", "rate = "), "x.toml: TOML syntax error"),
        (
            lambda t: t.replace("rate = 20.0", 'rate = 20.0\nrouter = "192.168.1.10"'),
            "x.toml: router: expected a Zenoh endpoint PROTOCOL/ADDRESS, got '192.168.1.10'",
        ),
        (
            lambda t: t.replace('id = "b"', 'id = "b"\nnamespace = "tb3 2"'),
            "x.toml: robots[1].namespace: expected a ROS 2 namespace",
        ),
        (
            lambda t: t.replace('id = "a"', 'id = "a"\nbody = "x"').replace(
                'id = "c"', 'id = "c"\nbody = "x"'
            ),
            "x.toml: robots: mocap body 'x' is given to two robots",
        ),
        (
            lambda t: t.replace("[control]", '[ros2]\nkeys = "dds"\n[control]'),
            "x.toml: ros2.keys: expected one of 'bridge', 'rmw_zenoh', got 'dds'",
        ),
        (
            lambda t: t.replace("[control]", "[ros2]\ndomain = 300\n[control]"),
            "x.toml: ros2.domain: must be in [0, 232], got 300",
        ),
    ],
)
def test_a_bad_fleet_file_is_one_line_naming_the_field(
    edit: Callable[[str], str], message: str
) -> None:
    got = error_of(edit(FLEET))
    assert got.startswith(message)
    assert "\n" not in got


def test_a_file_with_a_duration_is_checked_as_a_whole_scenario() -> None:
    text = FLEET.replace("rate = 20.0", "rate = 20.0\nduration = 10.0")
    assert error_of(text) == "x.toml: targets: missing required field"


def test_an_override_cannot_turn_a_fleet_file_into_a_scenario() -> None:
    got = error_of(FLEET, ("duration=10",))
    assert got == (
        "x.toml: duration: unknown field "
        "(known: name, description, rate, router, control, safety, arena, obstacles, ros2, "
        "security, robots) (from --set duration=10)"
    )


def test_an_unreadable_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read file"):
        load_team(tmp_path / "nope.toml")


def test_fleet_file_struct_validates_when_built_directly() -> None:
    with pytest.raises(ValueError, match="at least 3 robots"):
        FleetFile(name="x", rate=1.0, control=decode_team(FLEET).control, robots=())
