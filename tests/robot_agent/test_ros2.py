"""robot-agent --ros2-namespace: each command also as a ROS 2 cmd_vel, stopped once when stale."""

from __future__ import annotations

import time
from collections.abc import Iterable
from functools import partial
from pathlib import Path
from typing import Any

import pytest
import zenoh

from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, encode
from fleet.wire.ros2 import TWIST, TWIST_STAMPED, TYPESTORE, cmd_vel_key
from fleet.wire.zsession import child_args
from tests.agent_model import check_stream
from tests.conftest import Recorder, Spawn, wait_until
from tests.robot_agent.helpers import SCENARIO, Run, make_frame

LATE = 400  # a frame of the lockstep run with unsaturated commands
STALE_AFTER = 5  # stale zeros on robots/r1/cmd after the last frame before the test looks


def _twists(recorder: Recorder, msgtype: str) -> list[Any]:
    return [TYPESTORE.deserialize_cdr(s.payload, msgtype) for s in recorder.samples()]


def _pairs(messages: list[Any], stamped: bool) -> list[tuple[float, float]]:
    """(linear.x, angular.z) of each Twist or TwistStamped."""
    twists = [m.twist if stamped else m for m in messages]
    return [(t.linear.x, t.angular.z) for t in twists]


def _cmd_vel_of(commands: Iterable[Command]) -> list[tuple[float, float]]:
    """The protocol: every command computed from a frame goes out as it is; the first zero of
    a stale (or stopping) period goes out once, the next ones not at all."""
    out: list[tuple[float, float]] = []
    stopped = False
    for c in commands:
        if c.frame_seq >= 0:  # every frame of this test can drive r1
            out.append((c.v, c.w))
            stopped = False
        elif not stopped:
            out.append((0.0, 0.0))
            stopped = True
    return out


def _answered(cmds: Recorder, seq: int) -> bool:
    return any(c.frame_seq == seq for c in cmds.decoded(Command))


def _stale_after_frames(cmds: Recorder) -> int:
    decoded = cmds.decoded(Command)
    last = max((k for k, c in enumerate(decoded) if c.frame_seq >= 0), default=len(decoded))
    return sum(1 for c in decoded[last + 1 :] if c.frame_seq < 0)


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
    """Before any frame, one zero; then each frame's command; stale again, one zero and then
    nothing while the agent goes on sending stale zeros on its own key.

    Nothing here depends on how long the test sleeps: each frame is sent once the agent
    answered the one before, and what must be on cmd_vel is derived from the agent's own
    command stream, so a stale period that a stalled test thread caused in between is
    expected to give its one zero too."""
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
    frames = {seq: make_frame(run, LATE + seq, seq=seq) for seq in range(1, 6)}
    with (
        Recorder(bus, key) as cmd_vel,
        Recorder(bus, keys.cmd(fleet_name, "r1")) as cmds,
        bus.declare_publisher(keys.frame(fleet_name), encoding=zenoh.Encoding(ENCODING)) as pub,
    ):
        agent = spawn(args)
        # While there are no frames yet the agent is stale: exactly one zero on cmd_vel.
        wait_until(lambda: len(cmds) >= 5, 20.0, "the agent's first (stale) commands")
        wait_until(lambda: len(cmd_vel) >= 1, 5.0, "the stale agent's one zero on cmd_vel")
        assert _pairs(_twists(cmd_vel, msgtype), stamped) == [(0.0, 0.0)]
        for seq, frame in frames.items():
            pub.put(encode(frame))
            wait_until(partial(_answered, cmds, seq), 5.0, f"the command for frame {seq}")
        wait_until(
            lambda: _stale_after_frames(cmds) >= STALE_AFTER,
            5.0,
            f"{STALE_AFTER} stale zeros after the last frame",
        )
        expected = _cmd_vel_of(cmds.decoded(Command))
        wait_until(lambda: len(cmd_vel) >= len(expected), 5.0, "every cmd_vel due")
        sent = _twists(cmd_vel, msgtype)
        commands = cmds.decoded(Command)
        assert agent.stop() == 0
    got = _pairs(sent, stamped)
    assert got == _cmd_vel_of(commands)
    # The frames' commands are the pure step's (PID carried over) and inside the limits;
    # they are what went out, and the stale period after the last one gave exactly one zero
    # however many stale commands came (STALE_AFTER at least).
    checked, wrong = check_stream(run.team, "r1", frames, commands)
    assert (checked, wrong) == (len(frames), [])
    good = [(c.v, c.w) for c in commands if c.frame_seq > 0]
    limits = (run.team.control.v_max, run.team.control.w_max)
    assert all(0.0 < abs(v) < limits[0] and 0.0 < abs(w) < limits[1] for v, w in good), good
    assert [p for p in got if p != (0.0, 0.0)] == good
    assert got[0] == (0.0, 0.0)
    assert got[-2:] == [good[-1], (0.0, 0.0)]
    if stamped:
        assert abs(sent[0].header.stamp.sec - time.time()) < 60
