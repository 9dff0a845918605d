"""Scenario files through the schema and the loader: the shipped files, decoding, every
rejection as one line, overrides."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fleet.config.loader import ConfigError, apply_overrides, decode_scenario, load_scenario
from fleet.config.paths import frame_count, robot_poses, target_positions
from fleet.config.schema import Control, Scenario
from tests.conftest import ROOT

SCENARIO_DIR = Path(__file__).resolve().parents[3] / "deploy" / "scenarios"
SCENARIO_FILES = sorted(SCENARIO_DIR.glob("*.toml"))
EXTRA = ("single-target", "pair", "crowd")

BASE = """\
name = "base"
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

SECOND_TARGET = """
[[targets]]
id = "t2"
path = [[0.0, 0.5, 0.0]]
"""


def edit(old: str, new: str, text: str = BASE) -> str:
    """``text`` with ``old`` (which must occur exactly once) replaced by ``new``."""
    assert text.count(old) == 1, old
    return text.replace(old, new)


def write(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def load_error(path: Path, overrides: tuple[str, ...] = ()) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_scenario(path, overrides)
    return info.value


def nearest_target_at_start(s: Scenario) -> float:
    """Smallest robot-target distance at t = 0."""
    robots = robot_poses(s)[:, :2]
    targets = target_positions(s, 0.0)
    return float(np.min(np.linalg.norm(robots[:, None, :] - targets[None, :, :], axis=2)))


# ---------------------------------------------------------------------------------------------
# The deployed scenario files.


def test_deploy_directory_has_paper_and_extra_scenarios() -> None:
    names = {p.stem for p in SCENARIO_FILES}
    assert {"paper-test1", "paper-test5", "single-target", "pair", "crowd"} <= names


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.stem for p in SCENARIO_FILES])
def test_deploy_scenario_loads(path: Path) -> None:
    s = load_scenario(path)
    assert s.name == path.stem
    assert len(s.robots) >= 3
    assert frame_count(s) > 0


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.stem for p in SCENARIO_FILES])
def test_deploy_scenario_robots_start_clear_of_targets(path: Path) -> None:
    assert nearest_target_at_start(load_scenario(path)) > 0.5  # lab-scale paper tests: ~0.85 m


@pytest.mark.parametrize("stem", EXTRA)
def test_extra_scenario_robots_start_more_than_1m_from_targets(stem: str) -> None:
    assert nearest_target_at_start(load_scenario(SCENARIO_DIR / f"{stem}.toml")) > 1.0


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.stem for p in SCENARIO_FILES])
def test_deploy_scenario_sets_no_gains(path: Path) -> None:
    c = load_scenario(path).control
    assert (c.kp, c.ki, c.kd, c.kv, c.kw, c.i_max, c.d_tau) == (None,) * 7


@pytest.mark.parametrize(
    ("stem", "n_robots", "n_targets", "d", "speed"),
    [
        ("single-target", 5, 1, 1.2, 0.05),
        ("pair", 4, 2, 1.0, 0.04),
        ("crowd", 10, 20, 1.5, 0.03),
    ],
)
def test_extra_scenario_matches_its_description(
    stem: str, n_robots: int, n_targets: int, d: float, speed: float
) -> None:
    s = load_scenario(SCENARIO_DIR / f"{stem}.toml")
    assert (len(s.robots), len(s.targets), s.control.d) == (n_robots, n_targets, d)
    assert (s.duration, s.rate) == (60.0, 50.0)
    # mean speed of the group centre over the run
    drift = target_positions(s, s.duration).mean(axis=0) - target_positions(s, 0.0).mean(axis=0)
    assert float(np.linalg.norm(drift)) / s.duration == pytest.approx(speed, rel=0.15)


def test_pair_targets_walk_side_by_side_0_6m_apart() -> None:
    s = load_scenario(SCENARIO_DIR / "pair.toml")
    for t in (0.0, 30.0, 60.0):
        a, b = target_positions(s, t)
        assert float(np.linalg.norm(a - b)) == pytest.approx(0.6, abs=0.02)
    walk = target_positions(s, 60.0)[0] - target_positions(s, 0.0)[0]
    across = target_positions(s, 0.0)[1] - target_positions(s, 0.0)[0]
    assert abs(float(np.dot(walk, across))) < 0.05 * np.linalg.norm(walk) * np.linalg.norm(across)


def test_crowd_robots_start_1_to_2m_beyond_d_and_apart() -> None:
    s = load_scenario(SCENARIO_DIR / "crowd.toml")
    robots = robot_poses(s)[:, :2]
    targets = target_positions(s, 0.0)
    centre = targets.mean(axis=0)
    blob_radius = float(np.max(np.linalg.norm(targets - centre, axis=1)))
    assert 1.2 <= blob_radius <= 1.8  # a ~3 m blob
    nearest = np.min(np.linalg.norm(robots[:, None] - targets[None], axis=2), axis=1)
    assert np.all(nearest >= s.control.d + 1.0)
    assert np.all(nearest <= s.control.d + 2.2)  # hull distance <= nearest-target distance
    gaps = np.linalg.norm(robots[:, None] - robots[None], axis=2)[np.triu_indices(len(robots), 1)]
    assert float(gaps.min()) > 2.0


# ---------------------------------------------------------------------------------------------
# Decoding a valid file.


def test_base_decodes_with_defaults() -> None:
    s = decode_scenario(BASE)
    assert s.description == ""
    assert s.control == Control(d=1.5)
    c = s.control
    assert c.method == "clearance"  # a file that names no method (issue 23)
    assert (c.d0, c.center_radius, c.v_max, c.w_max) == (1.0, 1.5, 0.26, 1.82)
    assert (c.kp, c.ki, c.kd, c.kv, c.kw, c.i_max, c.d_tau) == (None,) * 7


def test_all_control_fields_decode() -> None:
    text = edit(
        "d = 1.5\n",
        'method = "center"\nd = 1.5\nd0 = 2\ncenter_radius = 2.5\nkp = 1\nki = 0.1\nkd = 0\n'
        "kv = 2\nkw = 3\ni_max = 0.5\nd_tau = 0\nv_max = 0.2\nw_max = 1.0\n",
    )
    c = decode_scenario(text).control
    assert c == Control(
        method="center",
        d=1.5,
        d0=2.0,
        center_radius=2.5,
        kp=1.0,
        ki=0.1,
        kd=0.0,
        kv=2.0,
        kw=3.0,
        i_max=0.5,
        d_tau=0.0,
        v_max=0.2,
        w_max=1.0,
    )
    assert isinstance(c.d0, float)


def test_robot_poses_are_an_n_by_3_array_in_file_order() -> None:
    poses = robot_poses(decode_scenario(BASE))
    assert poses.dtype == np.float64
    np.testing.assert_array_equal(poses, [[3.0, 0.0, 0.0], [-1.5, 2.6, 2.1], [-1.5, -2.6, -2.1]])


def test_scenario_is_frozen() -> None:
    s = decode_scenario(BASE)
    with pytest.raises(AttributeError):
        s.duration = 5.0  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------
# Rejections: one line, naming the file and the field.

ROOM = (
    BASE
    + """
[arena]
x = [-4.0, 4.0]
y = [-4.0, 4.0]

[[obstacles]]
id = "pillar"
center = [2.0, 2.0]
radius = 0.15
"""
)

REJECTIONS: list[Any] = [
    pytest.param(
        edit("x = [-4.0, 4.0]", "x = [-1.0, 1.0]", ROOM),
        "robots[0].pose",
        "'r1' starts at (3.0, 0.0) with its body (radius 0.22 m) outside the arena "
        "x = [-1.0, 1.0], y = [-4.0, 4.0]",
        id="arena-misses-a-start",
    ),
    pytest.param(
        edit("x = [-4.0, 4.0]", "x = [4.0, -4.0]", ROOM),
        "arena.x",
        "expected [low, high] with low < high, got [4.0, -4.0]",
        id="arena-backwards",
    ),
    pytest.param(
        edit("center = [2.0, 2.0]", "center = [3.1, 0.2]", ROOM),
        "obstacles[0]",
        "'pillar' overlaps the start pose of 'r1' (robots[0]) by 0.146 m",
        id="obstacle-on-a-start",
    ),
    pytest.param(
        edit("radius = 0.15", "radius = 0.0", ROOM),
        "obstacles[0].radius",
        "must be > 0, got 0.0",
        id="obstacle-radius",
    ),
    pytest.param(
        edit('id = "t1"', 'id = "t1"\nradius = -0.2'),
        "targets[0].radius",
        "must be > 0, got -0.2",
        id="target-radius",
    ),
    pytest.param(
        BASE + "\n[safety]\ntarget_radius = 0\n",
        "safety.target_radius",
        "must be > 0, got 0.0",
        id="safety-target-radius",
    ),
    pytest.param(
        BASE + "\n[safety]\ngamma = -1\n",
        "safety.gamma",
        "must be > 0, got -1.0",
        id="safety-gamma",
    ),
    pytest.param(
        BASE + "\n[safety]\nmargin = nan\n",
        "safety.margin",
        "must be finite, got nan",
        id="safety-margin-nan",
    ),
    pytest.param(
        edit('id = "pillar"', 'id = "r2"', ROOM),
        "obstacles[0].id",
        "duplicate id 'r2', already used by robots[1].id",
        id="obstacle-id-taken",
    ),
    pytest.param(
        edit("d = 1.5", 'd = 1.5\norder = "random"'),
        "control.order",
        "expected one of 'angular', 'listed', got 'random'",
        id="order",
    ),
    pytest.param(edit("d = 1.5", "d = -1.0"), "control.d", "must be > 0, got -1.0", id="d<0"),
    pytest.param(edit("d = 1.5", "d = 0"), "control.d", "must be > 0, got 0.0", id="d=0"),
    pytest.param(edit("d = 1.5", "d = nan"), "control.d", "must be finite, got nan", id="d-nan"),
    pytest.param(edit("d = 1.5", "d = inf"), "control.d", "must be finite, got inf", id="d-inf"),
    pytest.param(edit("d = 1.5", "d = 1.5\nd0 = 0.0"), "control.d0", "must be > 0", id="d0"),
    pytest.param(
        edit("d = 1.5", "d = 1.5\ncenter_radius = -2"),
        "control.center_radius",
        "must be > 0",
        id="center_radius",
    ),
    pytest.param(edit("d = 1.5", "d = 1.5\nv_max = 0"), "control.v_max", "must be > 0", id="v_max"),
    pytest.param(
        edit("d = 1.5", "d = 1.5\nw_max = -1"), "control.w_max", "must be > 0", id="w_max"
    ),
    pytest.param(
        edit("d = 1.5", "d = 1.5\nv_max = -inf"), "control.v_max", "must be finite", id="v_max-inf"
    ),
    *[
        pytest.param(
            edit("d = 1.5", f"d = 1.5\n{gain} = -0.5"),
            f"control.{gain}",
            "must be >= 0, got -0.5",
            id=f"{gain}<0",
        )
        for gain in ("kp", "ki", "kd", "kv", "kw")
    ],
    pytest.param(edit("d = 1.5", "d = 1.5\nkp = nan"), "control.kp", "must be finite", id="kp-nan"),
    pytest.param(
        edit("d = 1.5", "d = 1.5\ni_max = 0"), "control.i_max", "must be > 0, got 0.0", id="i_max"
    ),
    pytest.param(
        edit("d = 1.5", "d = 1.5\nd_tau = -0.1"), "control.d_tau", "must be >= 0", id="d_tau"
    ),
    pytest.param(
        edit("d = 1.5", "d = 1.5\nd_tau = inf"), "control.d_tau", "must be finite", id="d_tau-inf"
    ),
    pytest.param(
        edit("duration = 10.0", "duration = 0.0"), "duration", "must be > 0", id="duration=0"
    ),
    pytest.param(
        edit("duration = 10.0", "duration = nan"), "duration", "must be finite", id="duration-nan"
    ),
    pytest.param(
        edit("duration = 10.0", "duration = 0.01"), "duration", "0 frames", id="duration-0-frames"
    ),
    pytest.param(edit("rate = 10.0", "rate = -5.0"), "rate", "must be > 0", id="rate<0"),
    pytest.param(edit("rate = 10.0", "rate = inf"), "rate", "must be finite", id="rate-inf"),
    pytest.param(
        edit("d = 1.5", 'd = 1.5\nmethod = "circle"'),
        "control.method",
        "expected one of 'hull', 'center', 'clearance', got 'circle'",
        id="method",
    ),
    pytest.param(
        edit('id = "r1"', 'id = "r1"\nmodel = "roomba"'),
        "robots[0].model",
        "expected one of 'waffle_pi', 'waffle', 'burger', got 'roomba'",
        id="model",
    ),
    pytest.param(
        edit("rate = 10.0", 'rate = 10.0\ncolour = "red"'),
        "colour",
        "unknown field",
        id="unknown-top",
    ),
    pytest.param(
        edit("d = 1.5", "d = 1.5\nkpp = 1"),
        "control.kpp",
        "unknown field (known: method, d,",
        id="unknown-control",
    ),
    pytest.param(
        edit("pose = [3.0, 0.0, 0.0]", "pose = [3.0, 0.0, 0.0]\nspeed = 1"),
        "robots[0].speed",
        "unknown field",
        id="unknown-robot",
    ),
    pytest.param(
        edit("d = 1.5\n", "d0 = 1.0\n"), "control.d", "missing required field", id="missing-d"
    ),
    pytest.param(edit('name = "base"\n', ""), "name", "missing required field", id="missing-name"),
    pytest.param(
        edit("pose = [-1.5, 2.6, 2.1]\n", ""),
        "robots[1].pose",
        "missing required field",
        id="missing-pose",
    ),
    pytest.param(
        edit("[control]\nd = 1.5\n", ""), "control", "missing required field", id="missing-control"
    ),
    pytest.param(
        edit("d = 1.5", 'd = "far"'),
        "control.d",
        "expected a number, got a string 'far'",
        id="d-string",
    ),
    pytest.param(
        edit("duration = 10.0", "duration = true"),
        "duration",
        "expected a number, got a boolean True",
        id="duration-bool",
    ),
    pytest.param(
        edit("d = 1.5", "d = 1.5\nkp = [1]"),
        "control.kp",
        "expected a number, got an array",
        id="kp-array",
    ),
    pytest.param(
        edit('id = "r1"', "id = 1"),
        "robots[0].id",
        "expected a string, got an integer 1",
        id="id-int",
    ),
    pytest.param(
        edit("pose = [3.0, 0.0, 0.0]", "pose = [3.0, 0.0]"),
        "robots[0].pose",
        "expected an array of 3 numbers, got 2",
        id="pose-length",
    ),
    pytest.param(
        edit("pose = [3.0, 0.0, 0.0]", 'pose = [3.0, "x", 0.0]'),
        "robots[0].pose[1]",
        "expected a number, got a string 'x'",
        id="pose-string",
    ),
    pytest.param(
        edit("pose = [-1.5, -2.6, -2.1]", "pose = [-1.5, -2.6, nan]"),
        "robots[2].pose[2]",
        "must be finite, got nan",
        id="pose-nan",
    ),
    pytest.param(
        edit("[10.0, 1.0, 0.5]", "[10.0, inf, 0.5]"),
        "targets[0].path[1][1]",
        "must be finite, got inf",
        id="knot-inf",
    ),
    pytest.param(
        edit("[10.0, 1.0, 0.5]", "[nan, 1.0, 0.5]"),
        "targets[0].path[1][0]",
        "must be finite, got nan",
        id="knot-time-nan",
    ),
    pytest.param(
        edit("[10.0, 1.0, 0.5]", "[10.0, 1.0]"),
        "targets[0].path[1]",
        "expected an array of 3 numbers, got 2",
        id="knot-length",
    ),
    pytest.param(
        edit('[[robots]]\nid = "r3"\npose = [-1.5, -2.6, -2.1]\n', ""),
        "robots",
        "need at least 3 robots, got 2",
        id="2-robots",
    ),
    pytest.param(
        edit(
            '[[targets]]\nid = "t1"\npath = [[0.0, 0.0, 0.0], [10.0, 1.0, 0.5]]\n',
            "",
            edit("rate = 10.0", "rate = 10.0\ntargets = []"),
        ),
        "targets",
        "need at least 1 target, got 0",
        id="0-targets",
    ),
    pytest.param(
        edit('[[targets]]\nid = "t1"\npath = [[0.0, 0.0, 0.0], [10.0, 1.0, 0.5]]\n', ""),
        "targets",
        "missing required field",
        id="no-targets-table",
    ),
    pytest.param(
        edit('id = "r2"', 'id = "r1"'),
        "robots[1].id",
        "duplicate id 'r1', already used by robots[0].id",
        id="duplicate-robot",
    ),
    pytest.param(
        BASE + SECOND_TARGET.replace('"t2"', '"t1"'),
        "targets[1].id",
        "duplicate id 't1', already used by targets[0].id",
        id="duplicate-target",
    ),
    pytest.param(
        edit('id = "t1"', 'id = "r3"'),
        "targets[0].id",
        "duplicate id 'r3', already used by robots[2].id",
        id="robot-id-is-target-id",
    ),
    pytest.param(
        edit("[10.0, 1.0, 0.5]", "[0.0, 1.0, 0.5]"),
        "targets[0].path[1]",
        "knot times must be strictly increasing, got t = 0.0 after t = 0.0",
        id="knots-equal",
    ),
    pytest.param(
        edit("[10.0, 1.0, 0.5]]", "[10.0, 1.0, 0.5], [5.0, 2.0, 0.0]]"),
        "targets[0].path[2]",
        "strictly increasing, got t = 5.0 after t = 10.0",
        id="knots-decreasing",
    ),
    pytest.param(
        edit("path = [[0.0, 0.0, 0.0], [10.0, 1.0, 0.5]]", "path = []"),
        "targets[0].path",
        "need at least one knot",
        id="no-knots",
    ),
    pytest.param(
        edit('id = "r2"', 'id = ""'), "robots[1].id", "must not be empty", id="empty-robot-id"
    ),
    pytest.param(
        edit('id = "t1"', 'id = "  "'), "targets[0].id", "must not be empty", id="blank-target-id"
    ),
    pytest.param(edit('name = "base"', 'name = ""'), "name", "must not be empty", id="empty-name"),
    pytest.param(
        edit("[control]\nd = 1.5", "control = 3\n[c]\nd = 1.5"),
        "control",
        "expected a table, got an integer 3",
        id="control-not-table",
    ),
    pytest.param(
        BASE + '[[dropouts]]\nrobot = "r9"\nstart = 1.0\n',
        "dropouts[0].robot",
        "'r9' is not a robot of the scenario",
        id="dropout-unknown-robot",
    ),
    pytest.param(
        BASE + '[[dropouts]]\nrobot = "r1"\nstart = 2.0\nend = 2.0\n',
        "dropouts[0].end",
        "must be after start = 2.0, got 2.0",
        id="dropout-end-not-after-start",
    ),
    pytest.param(
        BASE + '[[dropouts]]\nrobot = "r1"\nstart = -1.0\n',
        "dropouts[0].start",
        "must be >= 0",
        id="dropout-negative-start",
    ),
    pytest.param(
        BASE
        + '[[dropouts]]\nrobot = "r1"\nstart = 1.0\nend = 3.0\n'
        + '[[dropouts]]\nrobot = "r1"\nstart = 2.0\n',
        "dropouts[1]",
        "overlaps dropouts[0] of the same robot 'r1'",
        id="dropout-overlap",
    ),
    pytest.param(
        BASE + "".join(f'[[dropouts]]\nrobot = "r{k}"\nstart = {k}.0\n' for k in (1, 2, 3)),
        "dropouts[2]",
        "leaves no robot active at t = 3.0 s",
        id="dropout-nobody-left",
    ),
]


@pytest.mark.parametrize(("text", "field", "problem"), REJECTIONS)
def test_rejection_names_file_and_field_on_one_line(
    tmp_path: Path, text: str, field: str, problem: str
) -> None:
    path = write(tmp_path, text)
    err = load_error(path)
    message = str(err)
    assert "\n" not in message
    assert message.startswith(f"{path}: {field}: "), message
    assert problem in message.removeprefix(f"{path}: {field}: "), message
    assert (err.source, err.field) == (str(path), field)


def test_rejection_message_is_exactly_file_field_problem(tmp_path: Path) -> None:
    path = write(tmp_path, edit("d = 1.5", "d = -1"), "paper-test5.toml")
    assert str(load_error(path)) == f"{path}: control.d: must be > 0, got -1.0"


def test_decode_scenario_names_its_source() -> None:
    with pytest.raises(ConfigError) as info:
        decode_scenario(edit("rate = 10.0", "rate = 0.0"), "x.toml")
    assert str(info.value) == "x.toml: rate: must be > 0, got 0.0"


def test_decode_scenario_default_source_is_string() -> None:
    with pytest.raises(ConfigError, match=r"^<string>: rate: "):
        decode_scenario(edit("rate = 10.0", "rate = 0.0"))


@pytest.mark.parametrize(
    "text",
    [
        pytest.param(edit('name = "base"', "name = "), id="no-value"),
        pytest.param(edit('name = "base"', 'name = "base'), id="unterminated-string"),
        pytest.param(edit("rate = 10.0", "rate = 10.0\nrate = 20.0"), id="duplicate-key"),
        pytest.param(edit("[control]", "[control"), id="bad-table-header"),
    ],
)
def test_toml_syntax_error_is_one_line_with_file(tmp_path: Path, text: str) -> None:
    path = write(tmp_path, text)
    err = load_error(path)
    assert str(err).startswith(f"{path}: TOML syntax error: ")
    assert "(at line " in str(err)
    assert "\n" not in str(err)
    assert err.field is None


def test_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    assert str(load_error(path)) == f"{path}: cannot read file: No such file or directory"


def test_non_utf8_file_is_a_scenario_error(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(BASE.replace("base", "b\xe4se").encode("latin-1"))
    assert str(load_error(path)).startswith(f"{path}: not UTF-8 text: ")


# ---------------------------------------------------------------------------------------------
# Overrides.


def test_override_sets_numbers(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE), ["control.kp=2", "duration=4", "rate = 25.5"])
    assert (s.control.kp, s.duration, s.rate) == (2.0, 4.0, 25.5)
    assert frame_count(s) == 102


def test_override_bare_word_is_a_string(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE), ["control.method=center", "description=a b=c"])
    assert (s.control.method, s.description) == ("center", "a b=c")


def test_override_toml_string_keeps_quotes_meaning(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE), ['name="quoted # not a comment"'])
    assert s.name == "quoted # not a comment"


def test_override_creates_missing_tables(tmp_path: Path) -> None:
    text = edit("[control]\nd = 1.5\n", "")
    s = load_scenario(write(tmp_path, text), ["control.d=2.5"])
    assert s.control == Control(d=2.5)


def test_last_override_wins(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE), ["rate=20", "rate=40"])
    assert s.rate == 40.0


def test_override_of_new_key_is_rejected_as_unknown_field(tmp_path: Path) -> None:
    path = write(tmp_path, BASE)
    message = str(load_error(path, ("control.kpp=1",)))
    assert message.startswith(f"{path}: control.kpp: unknown field")
    assert message.endswith("(from --set control.kpp=1)")


def test_override_with_wrong_type_names_the_override(tmp_path: Path) -> None:
    path = write(tmp_path, BASE)
    assert str(load_error(path, ("control.d=far",))) == (
        f"{path}: control.d: expected a number, got a string 'far' (from --set control.d=far)"
    )


def test_override_with_bad_value_names_the_override(tmp_path: Path) -> None:
    path = write(tmp_path, BASE)
    assert str(load_error(path, ("control.method=circle",))) == (
        f"{path}: control.method: expected one of 'hull', 'center', 'clearance', got 'circle'"
        " (from --set control.method=circle)"
    )


@pytest.mark.parametrize(
    ("override", "problem"),
    [
        ("duration", "--set 'duration': expected KEY=VALUE"),
        ("=3", "--set '=3': empty key"),
        ("control..kp=1", "--set 'control..kp=1': empty part in key 'control..kp'"),
        ("control.=1", "--set 'control.=1': empty part in key 'control.'"),
        ("duration.x=1", "--set 'duration.x=1': 'duration' is not a table"),
    ],
)
def test_malformed_override_is_rejected(tmp_path: Path, override: str, problem: str) -> None:
    path = write(tmp_path, BASE)
    assert str(load_error(path, (override,))) == f"{path}: {problem}"


def test_apply_overrides_parses_toml_values() -> None:
    out = apply_overrides(
        {}, ["a.b=[1, 2.5]", "a.c=true", "d='lit'", "e={ x = 1 }", "f=1e3", "g=two words"]
    )
    assert out == {
        "a": {"b": [1, 2.5], "c": True},
        "d": "lit",
        "e": {"x": 1},
        "f": 1000.0,
        "g": "two words",
    }


def test_apply_overrides_value_cannot_smuggle_extra_keys() -> None:
    assert apply_overrides({}, ["a=1\nb = 2"]) == {"a": "1\nb = 2"}


def test_apply_overrides_does_not_mutate_its_input() -> None:
    raw: dict[str, Any] = {"control": {"d": 1.0}, "robots": [{"id": "r1"}]}
    out = apply_overrides(raw, ["control.d=2", "control.kp=1"])
    assert raw == {"control": {"d": 1.0}, "robots": [{"id": "r1"}]}
    assert out == {"control": {"d": 2, "kp": 1}, "robots": [{"id": "r1"}]}
    out["robots"][0]["id"] = "changed"
    assert raw["robots"][0]["id"] == "r1"


def test_the_room_and_safety_tables_decode_with_their_defaults() -> None:
    s = decode_scenario(ROOM)
    assert s.arena is not None
    assert s.arena.bounds == (-4.0, 4.0, -4.0, 4.0)
    assert [(o.id, o.center, o.radius) for o in s.obstacles] == [("pillar", (2.0, 2.0), 0.15)]
    assert (s.safety.enabled, s.safety.margin, s.safety.target_radius) == (True, 0.05, 0.22)
    assert (s.safety.target_speed_max, s.safety.gamma) == (0.3, 4.0)
    assert s.control.order == "angular"
    assert decode_scenario(BASE, overrides=["safety.enabled=false"]).safety.enabled is False


def test_dropouts_say_which_robots_are_active_when() -> None:
    text = (
        BASE
        + '[[dropouts]]\nrobot = "r2"\nstart = 1.0\nend = 3.0\n'
        + '[[dropouts]]\nrobot = "r3"\nstart = 2.0\n'
    )
    s = decode_scenario(text)
    assert [s.active_at(t) for t in (0.0, 0.99, 1.0, 2.5, 3.0, 9.0)] == [
        None,
        None,
        (True, False, True),
        (True, False, False),
        (True, True, False),
        (True, True, False),
    ]
    assert decode_scenario(BASE).active_at(1.0) is None


def test_the_papers_eight_name_the_hull_method_and_listed_order_in_their_files() -> None:
    """Table II is the paper's law: its files say so themselves, not through a default."""
    papers = sorted((ROOT / "deploy" / "scenarios").glob("paper-*.toml"))
    assert len(papers) == 8
    for path in papers:
        control = path.read_text().partition("[control]\n")[2].partition("\n[")[0]
        written = re.findall(r'^(method|order) = "(\w+)"', control, re.MULTILINE)
        assert sorted(written) == [("method", "hull"), ("order", "listed")], path.name
        c = load_scenario(path).control
        assert (c.method, c.order) == ("hull", "listed")
