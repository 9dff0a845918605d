"""Files that cannot work are refused in one line (exit 2): robots whose bodies start
overlapping another robot's or a target's at t = 0, and two robots on one ROS 2 namespace or
one mocap body (fleet.config.schema._check_starts and _check_one_each)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fleet.config.loader import ConfigError, decode_scenario, decode_team
from lab.cli import cli as fleet_cli
from robot_guard.process import cli as guard_cli

SCENARIO = """\
name = "starts"
duration = 10.0
rate = 10.0

[control]
d = 1.5

[[robots]]
id = "r1"
pose = [3.0, 0.0, 0.0]
[[robots]]
id = "r2"
pose = [-1.5, 2.6, 2.1]
[[robots]]
id = "r3"
pose = [-1.5, -2.6, -2.1]

[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [10.0, 1.0, 0.5]]
"""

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


def edit(text: str, old: str, new: str) -> str:
    """``text`` with ``old`` (which must occur exactly once) replaced by ``new``."""
    assert text.count(old) == 1, old
    return text.replace(old, new)


def scenario_error(text: str) -> str:
    with pytest.raises(ConfigError) as info:
        decode_scenario(text, "x.toml")
    assert "\n" not in str(info.value)
    return str(info.value)


def team_error(text: str) -> str:
    with pytest.raises(ConfigError) as info:
        decode_team(text, "x.toml")
    assert "\n" not in str(info.value)
    return str(info.value)


# ---------------------------------------------------------------------------------------------
# Robots on robots.


def test_two_robots_that_start_overlapping_are_refused() -> None:
    text = edit(SCENARIO, "[-1.5, 2.6, 2.1]", "[2.7, 0.0, 2.1]")  # 0.3 m from r1: 0.14 m in
    assert scenario_error(text) == (
        "x.toml: robots[1].pose: 'r2' starts at (2.7, 0.0) with its body (radius 0.22 m) "
        "overlapping that of 'r1' (robots[0], radius 0.22 m) by 0.140 m"
    )


def test_two_robots_on_the_same_pose_are_refused_in_a_fleet_file_too() -> None:
    text = edit(FLEET, "[-1.0, -1.0, 0.0]", "[1.0, 0.0, 3.0]")
    assert team_error(text) == (
        "x.toml: robots[2].pose: 'c' starts at (1.0, 0.0) with its body (radius 0.22 m) "
        "overlapping that of 'a' (robots[0], radius 0.22 m) by 0.440 m (the same position)"
    )


def test_each_robot_overlaps_with_its_own_models_radius() -> None:
    """Two burgers (0.105 m) 0.25 m apart are clear; a burger and a Waffle Pi (0.22 m) are not."""
    close = edit(SCENARIO, "[-1.5, 2.6, 2.1]", "[2.75, 0.0, 2.1]")
    burgers = edit(
        edit(close, 'id = "r1"', 'id = "r1"\nmodel = "burger"'),
        'id = "r2"',
        'id = "r2"\nmodel = "burger"',
    )
    assert decode_scenario(burgers).robots[1].pose[0] == 2.75
    mixed = edit(close, 'id = "r2"', 'id = "r2"\nmodel = "burger"')
    assert "overlapping that of 'r1' (robots[0], radius 0.22 m) by 0.075 m" in scenario_error(mixed)


def test_bodies_that_only_touch_are_accepted() -> None:
    """Contact is a distance below r_i + r_j (lab.eval.metrics): 0.44 m apart is not one."""
    text = edit(FLEET, "[-1.0, -1.0, 0.0]", "[1.44, 0.0, 0.0]")
    assert decode_team(text).robots[2].pose[0] == 1.44


# ---------------------------------------------------------------------------------------------
# Robots on targets, at t = 0.


def test_a_robot_that_starts_on_a_target_is_refused() -> None:
    text = edit(SCENARIO, "[3.0, 0.0, 0.0]", "[0.3, 0.0, 0.0]")
    assert scenario_error(text) == (
        "x.toml: robots[0].pose: 'r1' starts at (0.3, 0.0) with its body (radius 0.22 m) "
        "overlapping target 't1' (targets[0], radius 0.22 m, at (0.000, 0.000) at t = 0) by "
        "0.140 m"
    )


def test_a_targets_own_radius_and_the_safety_default_are_its_body() -> None:
    near = edit(SCENARIO, "[3.0, 0.0, 0.0]", "[0.5, 0.0, 0.0]")  # 0.5 m: clear at 0.22
    assert decode_scenario(near).robots[0].pose[0] == 0.5
    own = edit(near, 'id = "t1"', 'id = "t1"\nradius = 0.35')
    assert "(targets[0], radius 0.35 m," in scenario_error(own)
    default = near + "\n[safety]\ntarget_radius = 0.3\n"
    assert "(targets[0], radius 0.3 m," in scenario_error(default)


def test_a_target_is_taken_where_its_path_has_it_at_t_0() -> None:
    """A path that starts before 0 is interpolated; one that starts after 0 holds its first
    knot until then (as fleet.config.paths.TargetPaths); where it goes later does not count."""
    robot_at_origin = edit(SCENARIO, "[3.0, 0.0, 0.0]", "[0.0, -2.0, 0.0]")
    early = edit(
        robot_at_origin,
        "[[0.0, 0.0, 0.0], [10.0, 1.0, 0.5]]",
        "[[-10.0, 0.0, 0.0], [10.0, 0.0, -4.0]]",
    )  # at t = 0: (0, -2), on the robot
    assert "at (0.000, -2.000) at t = 0) by 0.440 m" in scenario_error(early)
    late = edit(
        robot_at_origin, "[[0.0, 0.0, 0.0], [10.0, 1.0, 0.5]]", "[[5.0, 0.0, -2.1], [10.0, 0, 0]]"
    )  # held at its first knot (0, -2.1) before t = 5
    assert "at (0.000, -2.100) at t = 0) by 0.340 m" in scenario_error(late)
    passes_later = edit(
        robot_at_origin, "[[0.0, 0.0, 0.0], [10.0, 1.0, 0.5]]", "[[0.0, 0.0, 0.0], [10.0, 0, -4]]"
    )  # crosses the robot's start at t = 5: the controller's business, not the file's
    assert decode_scenario(passes_later).targets[0].path[1][2] == -4.0


# ---------------------------------------------------------------------------------------------
# One namespace, one mocap body.


def test_two_robots_on_one_ros2_namespace_are_refused() -> None:
    text = edit(
        edit(FLEET, 'id = "a"', 'id = "a"\nnamespace = "tb3_1"'),
        'id = "b"',
        'id = "b"\nnamespace = "/tb3_1"',  # the same namespace, absolute
    )
    assert team_error(text) == (
        "x.toml: robots: ROS 2 namespace '/tb3_1' is given to two robots: 'a' (robots[0]) and "
        "'b' (robots[1])"
    )
    distinct = edit(text, 'namespace = "/tb3_1"', 'namespace = "/tb3_2"')
    assert [r.namespace for r in decode_team(distinct).robots] == ["tb3_1", "/tb3_2", None]


def test_two_robots_on_one_mocap_body_are_refused_in_a_scenario_too() -> None:
    text = edit(
        edit(SCENARIO, 'id = "r1"', 'id = "r1"\nbody = "tb3_1"'),
        'id = "r3"',
        'id = "r3"\nbody = "tb3_1"',
    )
    assert scenario_error(text) == (
        "x.toml: robots: mocap body 'tb3_1' is given to two robots: 'r1' (robots[0]) and "
        "'r3' (robots[2])"
    )


# ---------------------------------------------------------------------------------------------
# The programs: exit 2, one line, before anything is made.


def test_the_programs_refuse_such_a_file_with_exit_2_and_make_no_keys(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shared = tmp_path / "shared.toml"
    shared.write_text(
        edit(
            edit(FLEET, 'id = "a"', 'id = "a"\nnamespace = "tb3_1"'),
            'id = "b"',
            'id = "b"\nnamespace = "tb3_1"',
        )
    )
    keys = tmp_path / "keys"
    code = fleet_cli(["keys", "init", str(keys), "--team", str(shared), "--fleet", "small"])
    out, err = capsys.readouterr()
    assert code == 2
    assert (out + err).strip().splitlines() == [
        f"fleet keys: {shared}: robots: ROS 2 namespace 'tb3_1' is given to two robots: "
        "'a' (robots[0]) and 'b' (robots[1])"
    ]
    assert not keys.exists()
    code = guard_cli([str(shared), "--robot", "b", "--dry-run"])
    out, err = capsys.readouterr()
    assert code == 2
    assert "ROS 2 namespace 'tb3_1' is given to two robots" in err
    assert len((out + err).strip().splitlines()) == 1

    overlapping = tmp_path / "overlap.toml"
    overlapping.write_text(edit(SCENARIO, "[3.0, 0.0, 0.0]", "[0.3, 0.0, 0.0]"))
    code = fleet_cli(["eval", str(overlapping), "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""
    assert err.strip().endswith(
        "overlapping target 't1' (targets[0], radius 0.22 m, at (0.000, 0.000) at t = 0) by 0.140 m"
    )
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
