"""robot-agent --ros2-namespace: each command also as a ROS 2 cmd_vel, stopped once when stale."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, encode
from fleet.wire.ros2 import TWIST, TWIST_STAMPED, TYPESTORE, cmd_vel_key
from fleet.wire.zsession import child_args
from tests.conftest import Recorder, Spawn, wait_until
from tests.robot_agent.helpers import SCENARIO, Run, make_frame

LATE = 400  # a frame of the lockstep run with unsaturated commands


def _twists(recorder: Recorder, msgtype: str) -> list[Any]:
    return [TYPESTORE.deserialize_cdr(s.payload, msgtype) for s in recorder.samples()]


@pytest.mark.parametrize(("stamped", "keys_format"), [(False, "bridge"), (True, "rmw_zenoh")])
def test_commands_go_out_as_cmd_vel_and_stale_inputs_give_one_zero_then_silence(
    spawn: Spawn,
    router: str,
    bus: zenoh.Session,
    fleet_name: str,
    run: Run,
    tmp_path: Path,
    stamped: bool,
    keys_format: str,
) -> None:
    key = cmd_vel_key("tb3_1", stamped=stamped, key_format=keys_format)  # type: ignore[arg-type]
    msgtype = TWIST_STAMPED if stamped else TWIST
    args = [
        "-m",
        "robot_agent",
        str(SCENARIO),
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
        Recorder(bus, keys.cmd(fleet_name, "r1")) as cmds,
        bus.declare_publisher(keys.frame(fleet_name), encoding=zenoh.Encoding(ENCODING)) as pub,
    ):
        agent = spawn(args)
        # While there are no frames yet the agent is stale: one zero on cmd_vel at most.
        wait_until(lambda: len(cmds) >= 5, 20.0, "the agent's first (stale) commands")
        assert len(cmd_vel) <= 1
        before = len(cmd_vel)
        for seq in range(1, 6):
            pub.put(encode(make_frame(run, LATE + seq, seq=seq)))
            time.sleep(0.02)
        wait_until(
            lambda: any(c.frame_seq == 5 for c in cmds.decoded(Command)),
            5.0,
            "the command for frame 5",
        )
        by_frame = {c.frame_seq: c for c in cmds.decoded(Command) if c.frame_seq > 0}
        wait_until(
            lambda: len(cmd_vel) >= before + len(by_frame) + 1,
            5.0,
            "the frames' cmd_vel and the stop",
        )
        time.sleep(0.5)  # stale for 25 frame periods: nothing more may come
        sent = _twists(cmd_vel, msgtype)[before:]
        assert agent.stop() == 0
    twists = [m.twist if stamped else m for m in sent]
    good = [(t.linear.x, t.angular.z) for t in twists[: len(by_frame)]]
    assert good == [(by_frame[s].v, by_frame[s].w) for s in sorted(by_frame)]
    assert any(v != 0.0 for v, _ in good)
    assert [(t.linear.x, t.angular.z) for t in twists[len(by_frame) :]] == [(0.0, 0.0)]
    if stamped:
        assert abs(sent[0].header.stamp.sec - time.time()) < 60
