"""robot-guard --ros2-namespace: every base command also goes out as a ROS 2 cmd_vel, at the
guard's steady rate (a TurtleBot3 keeps its last cmd_vel: the zeros are what stop it)."""

from __future__ import annotations

import time
from typing import Any

import pytest
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, EStop, encode
from fleet.wire.ros2 import TWIST, TWIST_STAMPED, TYPESTORE, cmd_vel_key
from lab.bench.transport import free_port
from tests.conftest import ROOT, Recorder, Spawn, router_config, wait_until

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"


def _pairs(recorder: Recorder, msgtype: str, stamped: bool) -> list[tuple[float, float]]:
    messages: list[Any] = [
        TYPESTORE.deserialize_cdr(s.payload, msgtype) for s in recorder.samples()
    ]
    twists = [m.twist if stamped else m for m in messages]
    return [(t.linear.x, t.angular.z) for t in twists]


@pytest.mark.parametrize(("stamped", "keys_format"), [(False, "bridge"), (True, "rmw_zenoh")])
def test_each_base_command_goes_out_as_cmd_vel(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, stamped: bool, keys_format: str
) -> None:
    key = cmd_vel_key("tb3_1", stamped=stamped, key_format=keys_format)  # type: ignore[arg-type]
    msgtype = TWIST_STAMPED if stamped else TWIST
    enc = zenoh.Encoding(ENCODING)
    args = [
        "-m",
        "robot_guard",
        str(PAIR),
        "--robot",
        "r1",
        "--ros2-namespace",
        "tb3_1",
        "--ros2-keys",
        keys_format,
        *(["--ros2-stamped"] if stamped else []),
        *child_args(router, fleet_name),
    ]
    with (
        Recorder(bus, key) as cmd_vel,
        Recorder(bus, keys.base(fleet_name, "r1")) as base,
        bus.liveliness().declare_token(keys.alive(fleet_name, "r1")),
    ):
        guard = spawn(args)
        wait_until(lambda: len(cmd_vel) >= 5, 20.0, "the disarmed guard's zeros on cmd_vel")
        assert set(_pairs(cmd_vel, msgtype, stamped)) == {(0.0, 0.0)}
        go = EStop(seq=time.time_ns(), stamp=time.time(), engaged=False)
        bus.put(keys.estop(fleet_name), encode(go), encoding=enc)
        for k in range(1, 30):
            cmd = Command(seq=k, stamp=k * 0.02, frame_seq=k, v=0.01 * k, w=-0.02 * k)
            bus.put(keys.cmd(fleet_name, "r1"), encode(cmd), encoding=enc)
            time.sleep(0.02)
        assert guard.stop() == 0
        wait_until(lambda: len(cmd_vel) >= len(base), 5.0, "a cmd_vel for each base command")
    got = _pairs(cmd_vel, msgtype, stamped)
    sent = [(c.v, c.w) for c in base.decoded(Command)]
    assert got == sent
    driven = {(round(v, 6), round(w, 6)) for v, w in got if (v, w) != (0.0, 0.0)}
    assert len(driven) >= 10  # most of the commands went out as they were
    assert got[-1] == (0.0, 0.0)  # the final zero
    if stamped:
        first: Any = TYPESTORE.deserialize_cdr(cmd_vel.samples()[0].payload, msgtype)
        assert abs(first.header.stamp.sec - time.time()) < 60


def test_ros2_connect_sends_cmd_vel_through_the_robots_own_router_only(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str
) -> None:
    """--ros2-connect: cmd_vel goes out on a session of its own, a client of the robot's own
    router (here a second router), never on the fleet's session; base commands stay there."""
    key = cmd_vel_key("tb3_1", stamped=False, key_format="bridge")
    local = f"tcp/127.0.0.1:{free_port()}"
    args = ["-m", "robot_guard", str(PAIR), "--robot", "r1", "--ros2-namespace", "tb3_1"]
    with (
        zenoh.open(router_config(local)) as robot_router,
        Recorder(robot_router, key) as on_robot,
        Recorder(bus, key) as on_fleet,
        Recorder(bus, keys.base(fleet_name, "r1")) as base,
    ):
        guard = spawn([*args, "--ros2-connect", local, *child_args(router, fleet_name)])
        wait_until(lambda: len(on_robot) >= 5, 20.0, "the disarmed guard's zeros on cmd_vel")
        wait_until(lambda: len(base) >= 5, 20.0, "its zeros on robots/r1/base")
        assert guard.stop() == 0
    assert set(_pairs(on_robot, TWIST, stamped=False)) == {(0.0, 0.0)}
    assert len(on_fleet) == 0
