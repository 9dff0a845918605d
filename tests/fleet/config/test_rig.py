"""fleet.config.rig: rig files and the mocap-to-world transform."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleet.config.loader import ConfigError
from fleet.config.rig import AXES, Rig, Transform, cross, handedness, load_rig, team_problem

DEPLOY = Path(__file__).parents[3] / "deploy" / "rigs"


def _rig(tmp_path: Path, transform: str = "", bodies: str = "", head: str = "") -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(
        f'name = "t"\nrate = 100.0\n{head}\n[transform]\n{transform}\n'
        + (bodies or '[[bodies]]\nname = "a"\nid = "r1"\n')
    )
    return path


def test_the_shipped_rig_loads() -> None:
    rig = load_rig(DEPLOY / "qualisys-lab.toml")
    body = rig.body("tb3_1")
    assert body is not None
    assert body.id == "r1"
    assert rig.body("nobody") is None
    assert rig.rate == 50.0  # the fleet file's rate: QTM asked for frequency:50
    assert rig.rate_ok(48.0)
    assert not rig.rate_ok(35.0)


def test_millimetres_become_metres_and_axes_and_yaw_map(tmp_path: Path) -> None:
    rig = load_rig(_rig(tmp_path, 'units = "mm"\nx_axis = "y"\ny_axis = "-x"\noffset = [1.0, 2.0]'))
    # mocap (x=0, y=1000 mm) lies on world +x; mocap +x is world -y
    x, y, yaw = rig.to_world(1000.0, 500.0, 0.0)
    assert (x, y) == pytest.approx((1.0 + 0.5, 2.0 - 1.0))
    assert yaw == pytest.approx(-math.pi / 2)  # heading along mocap +x is world -y


def test_yaw_offset_rotates_positions_and_headings(tmp_path: Path) -> None:
    rig = load_rig(_rig(tmp_path, "yaw_offset = 1.5707963267948966"))
    x, y, yaw = rig.to_world(1.0, 0.0, 0.0)
    assert (x, y, yaw) == pytest.approx((0.0, 1.0, math.pi / 2))


@pytest.mark.parametrize(
    ("transform", "bodies", "head", "message"),
    [
        ('x_axis = "x"\ny_axis = "-x"', "", "", "transform: x_axis 'x' and y_axis '-x'"),
        ('x_axis = "z"\ny_axis = "y"', "", "", "transform: x_axis 'z' and up_axis 'z' are the"),
        ('up_axis = "w"', "", "", "transform.up_axis: expected one of 'x', '-x', 'y', '-y', 'z'"),
        (
            'y_axis = "-y"',
            "",
            "",
            "transform: x_axis 'x', y_axis '-y', up_axis 'z' are left-handed (a mirror",
        ),
        ('x_axis = "x"\ny_axis = "z"\nup_axis = "y"', "", "", "y_axis is '-z' (allow_mirror"),
        ('units = "cm"', "", "", "transform.units: expected one of 'm', 'mm'"),
        ("", '[[bodies]]\nname = "a"\nid = "r/1"\n', "", "bodies[0]: body id 'r/1' must be"),
        (
            "",
            '[[bodies]]\nname = "a"\nid = "r1"\n[[bodies]]\nname = "a"\nid = "r2"\n',
            "",
            "name 'a' appears twice",
        ),
        ("", "", "rate_tolerance = 2.0", "rate_tolerance must be in [0, 1)"),
        ("colour = 1", "", "", "transform.colour: unknown field"),
    ],
)
def test_a_bad_rig_is_one_line_naming_the_problem(
    tmp_path: Path, transform: str, bodies: str, head: str, message: str
) -> None:
    with pytest.raises(ConfigError) as err:
        load_rig(_rig(tmp_path, transform, bodies, head))
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(str(tmp_path / "rig.toml"))
    assert message in text


def test_the_core_leaves_the_source_kind_to_the_apps_registry(tmp_path: Path) -> None:
    """The core reads ``[source]``'s shape only: which kinds exist, and which field each needs,
    is :mod:`mocap_bridge.registry`'s (tests/mocap_bridge/test_registry.py)."""
    rig = load_rig(_rig(tmp_path, head='[source]\nkind = "any"\ntype = "t"'))
    assert rig.source is not None
    assert (rig.source.kind, rig.source.type, rig.source.address) == ("any", "t", None)
    with pytest.raises(ConfigError, match=r"source\.colour: unknown field"):
        load_rig(_rig(tmp_path, head='[source]\nkind = "any"\ncolour = 1'))


def test_a_rig_serves_a_team_only_with_a_robot_body_for_every_robot(tmp_path: Path) -> None:
    bodies = (
        '[[bodies]]\nname = "tb_a"\nid = "r1"\n[[bodies]]\nname = "tb_b"\nid = "r2"\n'
        '[[bodies]]\nname = "hat"\nid = "t1"\nkind = "target"\n'
    )
    rig = load_rig(_rig(tmp_path, bodies=bodies))
    assert team_problem(rig, [("r1", None), ("r2", "tb_b")]) is None
    assert (
        team_problem(rig, [("r1", None), ("r3", None)])
        == "rig 't' has no robot body for robot 'r3'"
    )
    assert team_problem(rig, [("t1", None)]) == "rig 't' has no robot body for robot 't1'"
    assert team_problem(rig, [("r1", "tb_b")]) == (
        "robot 'r1' is body 'tb_b' in the fleet file but 'tb_a' in rig 't'"
    )


SIGNED = list(AXES)
MAPS = [
    (x, y, up)
    for x, y, up in itertools.product(SIGNED, repeat=3)
    if len({x.strip("-"), y.strip("-"), up.strip("-")}) == 3
]


def test_there_are_24_proper_and_24_mirrored_axis_maps() -> None:
    hands = [handedness(*m) for m in MAPS]
    assert (len(MAPS), hands.count(1), hands.count(-1)) == (48, 24, 24)


@pytest.mark.parametrize(("x_axis", "y_axis", "up_axis"), MAPS)
def test_the_loader_takes_a_proper_map_and_refuses_a_mirror_unless_allowed(
    tmp_path: Path, x_axis: str, y_axis: str, up_axis: str
) -> None:
    fields = f'x_axis = "{x_axis}"\ny_axis = "{y_axis}"\nup_axis = "{up_axis}"'
    proper = handedness(x_axis, y_axis, up_axis) == 1
    if proper:
        assert not load_rig(_rig(tmp_path, fields)).transform.mirrored
    else:
        with pytest.raises(ConfigError, match="left-handed"):
            load_rig(_rig(tmp_path, fields))
        rig = load_rig(_rig(tmp_path, fields + "\nallow_mirror = true"))
        assert rig.transform.mirrored


def _turned(
    v: tuple[float, float, float], up: tuple[float, float, float], angle: float
) -> list[float]:
    """``v`` (normal to ``up``) turned by ``angle`` about ``up``, right-handed."""
    w = cross(up, v)
    return [math.cos(angle) * a + math.sin(angle) * b for a, b in zip(v, w, strict=True)]


@given(st.sampled_from(MAPS), st.floats(-3.0, 3.0))
def test_a_turn_about_the_up_axis_grows_the_heading_exactly_when_the_map_is_proper(
    axes: tuple[str, str, str], angle: float
) -> None:
    x_axis, y_axis, up_axis = axes
    rig = Rig(
        name="t",
        rate=100.0,
        transform=Transform(x_axis=x_axis, y_axis=y_axis, up_axis=up_axis, allow_mirror=True),  # type: ignore[arg-type]
    )
    forward = _turned(AXES[x_axis], AXES[up_axis], angle)
    _, _, heading = rig.to_world_pose((0.0, 0.0, 0.0), forward)
    expected = angle if handedness(*axes) == 1 else -angle
    assert math.remainder(heading - expected, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_a_y_up_rig_maps_the_floor_and_reads_the_heading_about_y(tmp_path: Path) -> None:
    # OptiTrack's default frame: y up, the floor x-z; world y = mocap -z keeps it right-handed
    rig = load_rig(_rig(tmp_path, 'x_axis = "x"\ny_axis = "-z"\nup_axis = "y"'))
    x, y, _ = rig.to_world_pose((0.5, 1.7, -0.25), (1.0, 0.0, 0.0))
    assert (x, y) == pytest.approx((0.5, 0.25))  # the height (mocap y) is not a coordinate
    quarter = math.pi / 4  # a body turned 45 deg ccw seen from above: its x axis to mocap -z
    tilted = (math.cos(quarter), 0.3, -math.sin(quarter))  # a tilt does not change the heading
    assert rig.to_world_pose((0.0, 0.0, 0.0), tilted)[2] == pytest.approx(quarter)


def test_to_world_is_to_world_pose_of_a_z_up_yaw(tmp_path: Path) -> None:
    rig = load_rig(_rig(tmp_path, 'units = "mm"\nx_axis = "-y"\ny_axis = "x"\nyaw_offset = 0.2'))
    yaw = 0.7
    assert rig.to_world(100.0, 200.0, yaw) == pytest.approx(
        rig.to_world_pose((100.0, 200.0, 55.0), (math.cos(yaw), math.sin(yaw), 0.0))
    )


def _doc_rigs() -> list[str]:
    text = (Path(__file__).parents[3] / "docs" / "rig-file.md").read_text()
    return [block.split("```", 1)[0] for block in text.split("```toml\n")[1:]]


def test_the_docs_examples_load_and_the_y_up_one_is_y_up(tmp_path: Path) -> None:
    blocks = _doc_rigs()
    assert len(blocks) == 2
    rigs = []
    for k, block in enumerate(blocks):
        path = tmp_path / f"doc{k}.toml"
        path.write_text(block)
        rigs.append(load_rig(path))
    assert [r.transform.up_axis for r in rigs] == ["z", "y"]
    assert not any(r.transform.mirrored for r in rigs)


def test_the_docs_field_table_lists_every_transform_field() -> None:
    text = (Path(__file__).parents[3] / "docs" / "rig-file.md").read_text()
    for name in Transform.__struct_fields__:
        assert f"| `{name}`" in text, name


def test_the_docs_mirror_error_is_the_loaders(tmp_path: Path) -> None:
    text = (Path(__file__).parents[3] / "docs" / "rig-file.md").read_text()
    with pytest.raises(ConfigError) as err:
        load_rig(_rig(tmp_path, 'y_axis = "-y"'))
    assert f"rig.toml: {str(err.value).split(': ', 1)[1]}\n" in text
