"""The motioncapture source through libmotioncapture's mock type, from rig file to agents."""

from __future__ import annotations

import math
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest
import zenoh

from fleet.config.loader import decode_team
from fleet.config.rig import load_rig
from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import Command, Frame
from mocap_bridge.motioncapture_source import (
    MotionCaptureSource,
    quaternion_forward,
    quaternion_yaw,
    rig_frame,
)
from tests.agent_model import check_stream
from tests.conftest import Recorder, Spawn, wait_until

RIG = """
name = "mock-lab"
rate = 50.0
[transform]
units = "mm"
offset = [1.0, 0.0]
[[bodies]]
name = "tb3_1"
id = "r1"
[[bodies]]
name = "helmet_a"
id = "t1"
kind = "target"
[[bodies]]
name = "tb3_2"
id = "r2"
"""
# tb3_1 at (1000, 2000) mm facing +y; helmet_a at the origin; tb3_2 is never seen (occluded)
MOCK = {
    "rigid_bodies": "tb3_1(1000,2000,0,0.70710678,0,0,0.70710678);helmet_a(0,0,0,1,0,0,0)",
    "frequency": "50",
}


def _rig(tmp_path: Path) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(RIG)
    return path


def test_a_quaternion_about_y_is_a_heading_of_a_y_up_rig(tmp_path: Path) -> None:
    # 30 deg ccw seen from above, in a Y-up frame (up = mocap y, world y = mocap -z)
    half = math.radians(30.0) / 2
    forward = quaternion_forward(math.cos(half), 0.0, math.sin(half), 0.0)
    assert forward == pytest.approx((math.cos(2 * half), 0.0, -math.sin(2 * half)))
    path = tmp_path / "rig.toml"
    path.write_text(
        RIG.replace("[transform]", '[transform]\nx_axis = "x"\ny_axis = "-z"\nup_axis = "y"')
    )
    rig = load_rig(path)
    body = SimpleNamespace(
        position=(1.0, 1.7, -2.0),
        rotation=SimpleNamespace(w=math.cos(half), x=0.0, y=math.sin(half), z=0.0),
    )
    r1 = rig_frame(rig, 0, 0.0, {"tb3_1": body}).bodies[0]
    assert r1.yaw == pytest.approx(math.radians(30.0))
    assert quaternion_forward(math.nan, 0.0, 0.0, 0.0) == (1.0, 0.0, 0.0)


def test_quaternion_yaw_is_the_heading_about_z() -> None:
    half = math.pi / 8
    assert quaternion_yaw(math.cos(half), 0.0, 0.0, math.sin(half)) == pytest.approx(math.pi / 4)
    assert quaternion_yaw(1.0, 0.0, 0.0, 0.0) == 0.0


def test_a_frame_has_every_rig_body_in_world_units_and_the_unseen_one_invalid(
    tmp_path: Path,
) -> None:
    rig = load_rig(_rig(tmp_path))
    turned = SimpleNamespace(w=0.70710678, x=0.0, y=0.0, z=0.70710678)  # +90 deg about z
    level = SimpleNamespace(w=1.0, x=0.0, y=0.0, z=0.0)
    seen = {
        "tb3_1": SimpleNamespace(position=(1000.0, 2000.0, 0.0), rotation=turned),
        "helmet_a": SimpleNamespace(position=(0.0, 0.0, 0.0), rotation=level),
        "tb3_2": SimpleNamespace(position=(math.nan, math.nan, math.nan), rotation=level),
    }
    frame = rig_frame(rig, 7, 0.5, seen)
    assert (frame.seq, frame.stamp) == (7, 0.5)
    r1, t1, r2 = frame.bodies
    assert (r1.id, r1.kind, r1.valid) == ("r1", "robot", True)
    assert (r1.x, r1.y, r1.yaw) == pytest.approx((2.0, 2.0, math.pi / 2))
    assert (t1.id, t1.kind, t1.x, t1.y) == ("t1", "target", 1.0, 0.0)
    assert (r2.id, r2.valid) == ("r2", False)
    assert rig_frame(rig, 0, 0.0, {}).bodies[0].valid is False  # not reported at all


def test_the_mock_system_streams_frames_at_its_rate(tmp_path: Path) -> None:
    frames: list[Frame] = []
    got = threading.Event()

    def on_frame(frame: Frame) -> None:
        frames.append(frame)
        if len(frames) >= 10:
            got.set()

    with MotionCaptureSource("mock", MOCK, load_rig(_rig(tmp_path))) as source:
        source.start(on_frame)
        assert got.wait(10.0)
    assert [f.seq for f in frames[:10]] == list(range(10))
    assert frames[9].stamp - frames[0].stamp == pytest.approx(9 / 50.0, rel=0.5)
    assert [b.valid for b in frames[0].bodies] == [True, True, False]


def test_the_bridge_publishes_the_mock_rigs_frames_to_the_fleet(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    options = [arg for k, v in MOCK.items() for arg in ("--mocap-option", f"{k}={v}")]
    with Recorder(bus, keys.frame(fleet_name)) as mocap:
        bridge = spawn(
            [
                "-m",
                "mocap_bridge",
                "--source",
                "motioncapture",
                "mock",
                "--rig",
                str(_rig(tmp_path)),
                *options,
                *child_args(router, fleet_name),
            ]
        )
        wait_until(lambda: len(mocap) >= 20, 20.0, "20 frames from the mock system")
        assert bridge.stop() == 0
    frame = mocap.decoded(Frame)[-1]
    assert [(b.id, b.valid) for b in frame.bodies] == [("r1", True), ("t1", True), ("r2", False)]
    assert (frame.bodies[0].x, frame.bodies[0].y) == pytest.approx((2.0, 2.0), abs=1e-5)


# order = "listed": r2 is never seen, so with the default "angular" order no frame would have
# every robot and the agent would never learn its slot (a zero, "missing", for every frame).
TEAM = 'name = "mock-team"\nrate = 50.0\n[control]\nd = 1.0\norder = "listed"\n' + "".join(
    f'[[robots]]\nid = "{r}"\npose = [{k}.0, 0.0, 0.0]\n' for k, r in enumerate(("r1", "r2", "r3"))
)
# For the agent test, tb3_1 a few cm from where r1 of TEAM should be alone around helmet_a,
# (0.5, 0.866) m, heading 0.2 rad: commands well inside the limits (farther off they saturate).
NEAR = (0.47, 0.856, 0.2)
NEAR_MOCK = {
    "rigid_bodies": (
        f"tb3_1({(NEAR[0] - 1.0) * 1e3:.1f},{NEAR[1] * 1e3:.1f},0,"
        f"{math.cos(NEAR[2] / 2):.9f},0,0,{math.sin(NEAR[2] / 2):.9f});helmet_a(0,0,0,1,0,0,0)"
    ),
    "frequency": "50",
}


def test_an_agent_drives_its_robot_from_the_mock_rigs_frames(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    """From libmotioncapture's mock system through the bridge to a real robot-agent: r1 is
    seen, its teammate r2 is occluded (valid = false) and r3 is not in the rig at all. Every
    command r1's agent sent is the pure step's on the frame it answered (the rig transform
    applied by the bridge, the PID carried from frame to frame). Neither r2 nor r3 was ever
    valid in a frame, so the bridge's active set is r1 alone, and that is the formation it
    builds."""
    team = tmp_path / "team.toml"
    team.write_text(TEAM)
    options = [arg for k, v in NEAR_MOCK.items() for arg in ("--mocap-option", f"{k}={v}")]
    with (
        Recorder(bus, keys.frame(fleet_name)) as mocap,
        Recorder(bus, keys.cmd(fleet_name, "r1")) as cmds,
    ):
        agent = spawn(
            ["-m", "robot_agent", str(team), "--robot", "r1", *child_args(router, fleet_name)]
        )
        bridge = spawn(
            [
                "-m",
                "mocap_bridge",
                "--source",
                "motioncapture",
                "mock",
                "--rig",
                str(_rig(tmp_path)),
                "--no-guards",  # an agent without a guard
                *options,
                *child_args(router, fleet_name),
            ]
        )
        wait_until(
            lambda: len([c for c in cmds.decoded(Command) if c.frame_seq >= 0]) >= 20,
            20.0,
            "r1's commands for 20 mock frames",
        )
        assert bridge.stop() == 0
        assert agent.stop() == 0
    frames = {f.seq: f for f in mocap.decoded(Frame)}
    commands = cmds.decoded(Command)
    for frame in frames.values():  # the mock's pose through the rig transform (mm, offset)
        r1, t1, r2 = frame.bodies
        assert (r1.id, r1.valid, t1.id, t1.valid, r2.id, r2.valid) == (
            "r1",
            True,
            "t1",
            True,
            "r2",
            False,
        )
        assert (r1.x, r1.y, r1.yaw) == pytest.approx(NEAR, abs=1e-5)
        assert (t1.x, t1.y) == (1.0, 0.0)
    checked, wrong = check_stream(decode_team(TEAM), "r1", frames, commands)
    assert checked >= 20
    assert wrong == []
    # r1 is active from the first frame after the bridge heard its agent's token (the token
    # may come a few frames after the first ones), and from then on in every frame.
    actives = [tuple(frames[k].active or ()) for k in sorted(frames)]
    first = actives.index(("r1",))
    assert set(actives[:first]) <= {()}
    assert set(actives[first:]) == {("r1",)}
    assert first <= 10
    # The premise: inside the limits, so a step that returned them would not pass; turning,
    # so a zero step would not; and not the same at each frame of a fixed pose, since the
    # PID's integral grows.
    answered = [(c.v, c.w) for c in commands if c.frame_seq >= first]  # r1 active
    limits = decode_team(TEAM).control
    assert all(
        abs(v) < 0.8 * limits.v_max and 0.02 < abs(w) < 0.8 * limits.w_max for v, w in answered
    ), answered
    assert len(set(answered)) > 1


def test_motioncapture_without_a_rig_is_one_line_and_exit_2(
    spawn: Spawn, router: str, fleet_name: str
) -> None:
    bridge = spawn(
        ["-m", "mocap_bridge", "--source", "motioncapture", "mock", *child_args(router, fleet_name)]
    )
    assert bridge.wait(20.0) == 2
    assert "needs a TYPE" in bridge.output()


def test_a_rig_with_a_source_table_needs_no_source_flag(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    rig = tmp_path / "rig.toml"
    options = ", ".join(f'{k} = "{v}"' for k, v in MOCK.items())
    table = f'[source]\nkind = "motioncapture"\ntype = "mock"\noptions = {{ {options} }}\n'
    rig.write_text(RIG.replace("[transform]", table + "[transform]"))
    with Recorder(bus, keys.frame(fleet_name)) as mocap:
        bridge = spawn(["-m", "mocap_bridge", "--rig", str(rig), *child_args(router, fleet_name)])
        wait_until(lambda: len(mocap) >= 5, 20.0, "frames from the rig's own source")
        assert bridge.stop() == 0
    assert [(b.id, b.valid) for b in mocap.decoded(Frame)[-1].bodies] == [
        ("r1", True),
        ("t1", True),
        ("r2", False),
    ]
    assert "motioncapture 'mock'" in bridge.output()


def test_a_team_the_rig_does_not_serve_is_one_line_and_exit_2(
    spawn: Spawn, router: str, fleet_name: str, tmp_path: Path
) -> None:
    team = tmp_path / "team.toml"
    team.write_text(TEAM)
    bridge = spawn(
        [
            "-m",
            "mocap_bridge",
            "--source",
            "motioncapture",
            "mock",
            "--rig",
            str(_rig(tmp_path)),
            "--team",
            str(team),
            *child_args(router, fleet_name),
        ]
    )
    assert bridge.wait(20.0) == 2
    lines = [ln for ln in bridge.output().splitlines() if ln.strip()]
    assert lines == [f"[mocap-bridge] {team}: rig 'mock-lab' has no robot body for robot 'r3'"]
