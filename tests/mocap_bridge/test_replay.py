"""The replay source: CSV and .rrd sessions read back, played on their clock, bridged to agents."""

from __future__ import annotations

import math
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from fleet.config.loader import decode_scenario
from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import Command, Frame
from lab.cli import cli as fleet_main
from lab.eval.evaluate import evaluate
from mocap_bridge.replay_source import ReplayError, ReplaySource, read_csv, read_rrd
from tests.conftest import Recorder, Spawn, wait_until
from tests.mocap_bridge.test_bridge import SCENARIO

CSV = """stamp,id,kind,x,y,yaw
0.0,r1,robot,1.0,2.0,0.5
0.0,t1,target,0.0,0.0,0.0
0.1,r1,robot,1.1,2.0,0.5
0.1,t1,target,0.1,0.0,0.0
0.1,r2,robot,oops,0.0,0.0
0.2,r1,ghost,1.2,2.0,0.5
0.2,r1,robot,1.2,2.1,0.6
"""


def test_a_csv_session_becomes_one_frame_per_stamp_and_bad_rows_are_counted(
    tmp_path: Path,
) -> None:
    path = tmp_path / "s.csv"
    path.write_text(CSV)
    frames, bad = read_csv(path)
    assert bad == 2  # a non-number and an unknown kind
    assert [(f.seq, f.stamp, len(f.bodies)) for f in frames] == [
        (0, 0.0, 2),
        (1, 0.1, 2),
        (2, 0.2, 1),
    ]
    assert frames[2].bodies[0].y == 2.1


def test_a_csv_with_another_header_is_one_line_naming_the_file(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    path.write_text("t,name,x,y\n0,r1,1,2\n")
    with pytest.raises(ReplayError, match=r"s\.csv: the header must be stamp,id,kind,x,y,yaw"):
        read_csv(path)


def test_a_recording_made_by_fleet_eval_replays_its_frames(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario_path = tmp_path / "bridge.toml"
    scenario_path.write_text(SCENARIO)
    assert fleet_main(["eval", str(scenario_path), "--out", str(tmp_path / "ev")]) == 0
    capsys.readouterr()
    trace = evaluate(decode_scenario(SCENARIO, "s", [])).trace
    frames = read_rrd(tmp_path / "ev" / "run.rrd")
    assert [f.seq for f in frames] == list(range(len(trace.times)))
    assert [f.stamp for f in frames] == pytest.approx(trace.times.tolist())
    for k in (0, len(frames) // 2, len(frames) - 1):
        robots = {b.id: b for b in frames[k].bodies if b.kind == "robot"}
        assert list(robots) == ["r1", "r2", "r3"]
        for i, rid in enumerate(robots):
            x, y, yaw = trace.robots[k, i]
            assert (robots[rid].x, robots[rid].y) == pytest.approx((x, y), abs=1e-5)  # float32
            assert math.remainder(robots[rid].yaw - yaw, 2 * math.pi) == pytest.approx(0, abs=1e-5)
        targets = [b for b in frames[k].bodies if b.kind == "target"]
        got = np.array([(b.x, b.y) for b in targets])
        assert np.allclose(got, trace.targets[k], atol=1e-5)


def test_replay_keeps_the_recorded_spacing_divided_by_speed() -> None:
    frames = [Frame(seq=k, stamp=0.5 * k, bodies=[]) for k in range(5)]
    got: list[tuple[int, float]] = []
    done = threading.Event()

    def on_frame(frame: Frame) -> None:
        got.append((frame.seq, time.monotonic()))
        if frame.seq == 4:
            done.set()

    with ReplaySource(frames, speed=10.0) as source:
        source.start(on_frame)
        assert done.wait(5.0)
    assert [s for s, _ in got] == [0, 1, 2, 3, 4]
    gaps = np.diff([t for _, t in got])
    assert gaps.min() >= 0.04  # 0.5 s / 10
    assert source.finished


def test_the_bridge_replays_a_session_to_an_agent_and_exits(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    scenario_path = tmp_path / "bridge.toml"
    scenario_path.write_text(SCENARIO)
    session = tmp_path / "s.csv"
    rows = ["stamp,id,kind,x,y,yaw"]
    for k in range(40):  # 2 s at 20 Hz: r1..r3 around a target
        t = k / 20.0
        rows += [
            f"{t},r1,robot,2.0,0.0,1.57",
            f"{t},r2,robot,-1.0,1.7,-0.5",
            f"{t},r3,robot,-1.0,-1.7,0.5",
            f"{t},t1,target,{0.1 * t},0.0,0.0",
        ]
    session.write_text("\n".join(rows) + "\n")
    with (
        Recorder(bus, keys.frame(fleet_name)) as mocap,
        Recorder(bus, keys.cmd(fleet_name, "r1")) as cmds,
    ):
        agent = spawn(
            [
                "-m",
                "robot_agent",
                str(scenario_path),
                "--robot",
                "r1",
                *child_args(router, fleet_name),
            ]
        )
        alive: list[zenoh.Sample] = []
        token = keys.alive(fleet_name, "r1")
        with bus.liveliness().declare_subscriber(token, alive.append, history=True):
            wait_until(lambda: bool(alive), 15.0, "the agent's liveliness token")
        bridge = spawn(
            [
                "-m",
                "mocap_bridge",
                "--source",
                "replay",
                str(session),
                "--replay-speed",
                "2",
                *child_args(router, fleet_name),
            ]
        )
        assert bridge.wait(30.0) == 0
        wait_until(
            lambda: any(c.frame_seq == 39 for c in cmds.decoded(Command)),
            10.0,
            "the agent's command for the last frame",
        )
        assert agent.stop() == 0
    assert [f.seq for f in mocap.decoded(Frame)] == list(range(40))
    assert "forwarded 40 frames" in bridge.output()
    answered = {c.frame_seq for c in cmds.decoded(Command)}
    # The agent answers the newest frame only: a frame overtaken while it computed (a loaded
    # machine) is skipped and counted in its last line. Every other frame is answered.
    skipped = re.search(r"(\d+) skipped for a newer frame", agent.output())
    assert skipped is not None, agent.output()
    unanswered = set(range(5, 40)) - answered
    assert len(unanswered) <= int(skipped[1]), (unanswered, agent.output())
    assert len(unanswered) <= 3  # at 40 Hz (--replay-speed 2), a skip is rare, not the rule


def test_a_bad_replay_source_is_one_line_and_exit_2(
    spawn: Spawn, router: str, fleet_name: str, tmp_path: Path
) -> None:
    bridge = spawn(
        [
            "-m",
            "mocap_bridge",
            "--source",
            "replay",
            str(tmp_path / "none.csv"),
            *child_args(router, fleet_name),
        ]
    )
    assert bridge.wait(20.0) == 2
    assert "none.csv: no such file" in bridge.output()
    usage = spawn(["-m", "mocap_bridge", "--source", "replay", *child_args(router, fleet_name)])
    assert usage.wait(20.0) == 2
    assert "--source replay needs a FILE" in usage.output()
