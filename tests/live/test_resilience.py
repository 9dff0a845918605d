"""The fleet as separate processes: outside tools, a killed agent, frame consistency."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zenoh

from fleet.config.loader import load_scenario
from fleet.config.paths import robot_poses
from fleet.control.agent import make_agent_step
from fleet.control.params import control_params
from fleet.control.pid import PidState
from fleet.wire import keys
from fleet.wire.zsession import child_args, zenoh_config
from tests.live.procs import ROOT, Processes, free_port, open_when_up, unique_fleet, wait_for
from tests.live.watch import ROBOTS, Watch

SCENARIO = ROOT / "deploy" / "scenarios" / "paper-test1.toml"


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def client(endpoint: str, procs: Processes) -> Iterator[zenoh.Session]:
    procs.start("-m", "fleet", "router", "--listen", endpoint, "--no-multicast-scouting")
    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    session = open_when_up(config)
    with session:
        yield session


def _all_answered(watch: Watch, seq: int) -> bool:
    return all(watch.newest_frame_seq(r) >= seq for r in ROBOTS)


def _agents(procs: Processes, scenario: Path, endpoint: str, fleet: str) -> None:
    for robot in ROBOTS:
        procs.start(
            "-m", "robot_agent", str(scenario), "--robot", robot, *child_args(endpoint, fleet)
        )


def test_outside_tool_publishing_plain_msgpack_frames_drives_the_agents(
    procs: Processes, client: zenoh.Session, endpoint: str
) -> None:
    fleet = unique_fleet("outside")
    watch = Watch(client, fleet)
    _agents(procs, SCENARIO, endpoint, fleet)
    wait_for(lambda: watch.alive == set(ROBOTS), 30.0, "every agent's liveliness token")
    scenario = load_scenario(SCENARIO)
    poses = robot_poses(scenario)
    targets = np.array([t.path[0][1:] for t in scenario.targets])
    # What any msgpack client would send: a plain map, no msgspec on the sending side.
    for seq in range(1, 4):
        bodies = [
            {"id": r, "kind": "robot", "x": p[0], "y": p[1], "yaw": p[2], "valid": True}
            for r, p in zip(ROBOTS, poses.tolist(), strict=True)
        ]
        bodies += [
            {"id": t.id, "kind": "target", "x": x, "y": y, "yaw": 0.0, "valid": True}
            for t, (x, y) in zip(scenario.targets, targets.tolist(), strict=True)
        ]
        frame = {
            "schema": 1,
            "seq": seq,
            "stamp": 0.02 * seq,
            "sent": time.time(),
            "bodies": bodies,
        }
        client.put(
            keys.frame(fleet),
            msgspec.msgpack.encode(frame),
            encoding=zenoh.Encoding("application/msgpack"),
        )
        wait_for(partial(_all_answered, watch, seq), 10.0, f"every agent's command for {seq}")
        time.sleep(0.1)  # past the agents' stale window: each frame starts a fresh PID
    params = control_params(scenario.control)
    pose_rows, target_rows = poses.tolist(), targets.tolist()
    for k, robot in enumerate(ROBOTS):
        step = make_agent_step(params, len(ROBOTS), k)
        for seq in range(1, 4):
            expected, _ = step(PidState(), 0.02 * seq, pose_rows, target_rows)
            got = next(c for c in watch.cmds[robot] if c.frame_seq == seq)
            assert (got.v, got.w) == pytest.approx((expected.v, expected.w), abs=1e-12)


def test_killed_agent_stops_its_robot_and_rejoins_when_restarted(
    procs: Processes, client: zenoh.Session, endpoint: str
) -> None:
    fleet = unique_fleet("kill")
    watch = Watch(client, fleet)
    common = child_args(endpoint, fleet)
    procs.start("-m", "mocap_bridge", "--source", "sim", *common)
    _agents(procs, SCENARIO, endpoint, fleet)
    procs.start("-m", "sim", str(SCENARIO), "--speed", "2", "--start-when-alive", *common)
    wait_for(lambda: len(watch.truth) > 100, 30.0, "two seconds of sim time")
    victim = next(p for p in procs if "r3" in p.args)
    os.kill(victim.pid, signal.SIGKILL)
    killed_at = watch.truth[-1].stamp
    wait_for(lambda: "r3" not in watch.alive, 2.0, "r3's liveliness token to go away")
    # Within the sim's command timeout (0.5 s of sim time) r3 stands still; the others move.
    wait_for(lambda: watch.truth[-1].stamp > killed_at + 1.5, 10.0, "1.5 s more of sim time")
    with watch.lock:
        late = [f for f in watch.truth if f.stamp >= killed_at + 0.6]
    r3 = np.array([[b.x, b.y] for f in late for b in f.bodies if b.id == "r3"])
    r1 = np.array([[b.x, b.y] for f in late for b in f.bodies if b.id == "r1"])
    assert np.ptp(r3, axis=0).max() < 1e-9
    assert np.ptp(r1, axis=0).max() > 1e-3
    seq_before = watch.newest_frame_seq("r1")
    wait_for(lambda: watch.newest_frame_seq("r1") > seq_before + 10, 5.0, "r1 to carry on")
    # Started again with the same command line, r3 is back in the formation by itself.
    procs.start(*victim.args)
    wait_for(lambda: "r3" in watch.alive, 30.0, "r3's token to come back")
    now = watch.truth[-1].seq
    wait_for(lambda: watch.newest_frame_seq("r3") > now, 10.0, "r3's commands to resume")


def test_every_agent_reports_the_same_a_rot_for_a_frame(
    procs: Processes, client: zenoh.Session, endpoint: str
) -> None:
    fleet = unique_fleet("arot")
    watch = Watch(client, fleet)
    common = child_args(endpoint, fleet)
    procs.start("-m", "mocap_bridge", "--source", "sim", *common)
    _agents(procs, SCENARIO, endpoint, fleet)
    # x2, not x4: on a loaded 2-core machine at x4 fewer than half the frames got every
    # agent's answer in time, which says nothing about whether the answers agree
    procs.start("-m", "sim", str(SCENARIO), "--speed", "2", "--start-when-alive", *common)
    wait_for(lambda: len(watch.truth) > 200, 30.0, "four seconds of sim time")
    with watch.lock:
        by_frame: dict[int, list[float]] = {}
        for robot in ROBOTS:
            for t in watch.telemetry[robot]:
                if t.status == "ok":
                    by_frame.setdefault(t.frame_seq, []).append(t.a_rot)
    complete = [v for v in by_frame.values() if len(v) == len(ROBOTS)]
    assert len(complete) > 100
    assert all(max(v) - min(v) == 0.0 for v in complete)
