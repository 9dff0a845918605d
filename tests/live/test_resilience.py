"""The fleet as separate processes: outside tools, a killed agent, frame consistency (also
when a teammate is absent from the frames or marked invalid).

These run agents without guards: the sim is moved by the agents' own commands (``--input
cmd``) and the bridge counts a robot active without a guard (``--no-guards``)."""

from __future__ import annotations

import itertools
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

from fleet.config.bind import team_step
from fleet.config.loader import load_scenario, load_team
from fleet.control.agent import first_frame_slots
from fleet.control.pid import PidState
from fleet.node.zsession import child_args, zenoh_config
from fleet.wire import keys
from fleet.wire.messages import ENCODING, encode
from lab.eval.evaluate import evaluate
from tests.agent_model import AgentModel, check_stream
from tests.live.procs import ROOT, Processes, free_port, open_when_up, unique_fleet, wait_for
from tests.live.watch import ROBOTS, Watch
from tests.robot_agent.helpers import Run, make_frame, robot_rows, target_rows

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


def _agents(procs: Processes, scenario: Path, endpoint: str, fleet: str) -> None:
    for robot in ROBOTS:
        procs.start(
            "-m", "robot_agent", str(scenario), "--robot", robot, *child_args(endpoint, fleet)
        )


@pytest.fixture(scope="module")
def settling() -> Run:
    """20 s of paper-test1 in lockstep: from frame SETTLING on, the robots are near the
    formation, so the agents' commands are well inside the limits and differ per robot."""
    scenario = load_scenario(SCENARIO, ["duration=20"])
    trace = evaluate(scenario).trace
    return Run(scenario, load_team(SCENARIO), trace.times, trace.robots, trace.targets)


SETTLING = 664  # a frame of that run whose next frames give every robot unsaturated commands


def _answered(watch: Watch, seq: int) -> bool:
    with watch.lock:
        return all(any(c.frame_seq == seq for c in watch.cmds[r]) for r in ROBOTS)


def test_outside_tool_publishing_plain_msgpack_frames_drives_the_agents(
    procs: Processes, client: zenoh.Session, endpoint: str, settling: Run
) -> None:
    """Three consecutive frames of a lockstep run as plain msgpack maps: each agent's commands
    are its own robot's, computed by the pure step with the PID carried from frame to frame."""
    fleet = unique_fleet("outside")
    watch = Watch(client, fleet)
    _agents(procs, SCENARIO, endpoint, fleet)
    wait_for(lambda: watch.alive == set(ROBOTS), 30.0, "every agent's liveliness token")
    ks = range(SETTLING, SETTLING + 3)
    # What any msgpack client would send: a plain map, no msgspec on the sending side.
    for seq, k in enumerate(ks, start=1):
        bodies = [
            {"id": r, "kind": "robot", "x": p[0], "y": p[1], "yaw": p[2], "valid": True}
            for r, p in zip(ROBOTS, settling.robots[k].tolist(), strict=True)
        ]
        bodies += [
            {"id": t.id, "kind": "target", "x": x, "y": y, "yaw": 0.0, "valid": True}
            for t, (x, y) in zip(
                settling.scenario.targets, settling.targets[k].tolist(), strict=True
            )
        ]
        frame = {
            "schema": 1,
            "seq": seq,
            "stamp": float(settling.times[k]),
            "sent": time.time(),
            "bodies": bodies,
        }
        client.put(
            keys.frame(fleet),
            msgspec.msgpack.encode(frame),
            encoding=zenoh.Encoding("application/msgpack"),
        )
        wait_for(partial(_answered, watch, seq), 10.0, f"every agent's command for {seq}")
    # The frames are 0.02 s apart in frame time, within the agents' stale window (3 frame
    # periods), so each agent carries its PID from one frame to the next, even if it went
    # stale by the wall clock while the test waited for every answer.
    # Each agent builds its step as the controller does: its model's limits, the filter, and
    # the slots of its first frame (paper-test1 has order = listed: None).
    control = settling.scenario.control
    team = settling.team
    slots = first_frame_slots(
        control.order, robot_rows(settling, ks[0]), target_rows(settling, ks[0])
    )
    expected = np.empty((len(ROBOTS), len(ks), 2))
    fresh = np.empty_like(expected)
    for i in range(len(ROBOTS)):
        step = team_step(team, i, slots)
        state = PidState()
        for j, k in enumerate(ks):
            poses, targets = robot_rows(settling, k), target_rows(settling, k)
            result, state = step(state, float(settling.times[k]), poses, targets)
            expected[i, j] = (result.v, result.w)
            once, _ = step(PidState(), float(settling.times[k]), poses, targets)
            fresh[i, j] = (once.v, once.w)
    # The test's own premise: unsaturated commands that differ per robot, and a PID whose
    # carried state shows, so a controller that returned the limits, answered for another
    # robot, or restarted its PID at each frame would not give these numbers.
    limits = np.array([control.v_max, control.w_max])
    assert (np.abs(expected) < 0.8 * limits).all(), expected
    for a, b in itertools.combinations(range(len(ROBOTS)), 2):
        assert np.abs(expected[a] - expected[b]).max() > 0.05, (ROBOTS[a], ROBOTS[b])
    assert (np.abs(expected - fresh)[:, 1:].max(axis=2) > 1e-6).all()
    with watch.lock:
        got = np.array(
            [
                [next((c.v, c.w) for c in watch.cmds[r] if c.frame_seq == seq) for seq in (1, 2, 3)]
                for r in ROBOTS
            ]
        )
    assert got == pytest.approx(expected, abs=1e-12, rel=0)


def test_killed_agent_stops_its_robot_and_rejoins_when_restarted(
    procs: Processes, client: zenoh.Session, endpoint: str
) -> None:
    fleet = unique_fleet("kill")
    watch = Watch(client, fleet)
    common = child_args(endpoint, fleet)
    procs.start("-m", "mocap_bridge", "--source", "sim", "--no-guards", *common)
    _agents(procs, SCENARIO, endpoint, fleet)
    procs.start(
        "-m", "sim", str(SCENARIO), "--speed", "2", "--start-when-alive", "--input", "cmd", *common
    )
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
    procs.start("-m", "mocap_bridge", "--source", "sim", "--no-guards", *common)
    _agents(procs, SCENARIO, endpoint, fleet)
    # x2, not x4: on a loaded 2-core machine at x4 fewer than half the frames got every
    # agent's answer in time, which says nothing about whether the answers agree
    procs.start(
        "-m", "sim", str(SCENARIO), "--speed", "2", "--start-when-alive", "--input", "cmd", *common
    )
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


# seq: (absent, invalid) teammates of frame SETTLING + seq of the lockstep run
GAPS: dict[int, tuple[tuple[str, ...], tuple[str, ...]]] = {
    1: ((), ()),
    2: (("r3",), ()),
    3: (("r3",), ()),
    4: ((), ("r4",)),
    5: (("r3",), ("r4",)),
    6: ((), ()),
}


def _told(watch: Watch, seq: int) -> bool:
    """Every agent's command and telemetry for frame ``seq`` arrived."""
    with watch.lock:
        return all(
            any(c.frame_seq == seq for c in watch.cmds[r])
            and any(t.frame_seq == seq for t in watch.telemetry[r])
            for r in ROBOTS
        )


def test_every_agent_aligns_the_same_teammates_when_one_is_absent_or_invalid(
    procs: Processes, client: zenoh.Session, endpoint: str, settling: Run
) -> None:
    """Frames without r3, or with r4 ``valid = false``: r3's (r4's) agent rejects the frame
    and says why; every other agent aligns the robots the frame has, and all of them report
    the same a_rot for that frame, the pure step's on that sub-team."""
    fleet = unique_fleet("gaps")
    watch = Watch(client, fleet)
    _agents(procs, SCENARIO, endpoint, fleet)
    wait_for(lambda: watch.alive == set(ROBOTS), 30.0, "every agent's liveliness token")
    frames = {
        seq: make_frame(settling, SETTLING + seq, seq=seq, absent=absent, invalid=invalid)
        for seq, (absent, invalid) in GAPS.items()
    }
    for seq, frame in frames.items():
        client.put(keys.frame(fleet), encode(frame), encoding=zenoh.Encoding(ENCODING))
        wait_for(partial(_told, watch, seq), 10.0, f"every agent's answer to frame {seq}")
    with watch.lock:
        telemetry = {r: {t.frame_seq: t for t in watch.telemetry[r]} for r in ROBOTS}
        cmds = {r: list(watch.cmds[r]) for r in ROBOTS}
    team = settling.team
    model = AgentModel(team, "r1")  # in every frame; a_rot does not depend on the robot
    for seq, (absent, invalid) in GAPS.items():
        want = {
            r: "missing" if r in absent else "invalid" if r in invalid else "ok" for r in ROBOTS
        }
        assert {r: telemetry[r][seq].status for r in ROBOTS} == want, seq
        a_rot = {r: telemetry[r][seq].a_rot for r in ROBOTS if want[r] == "ok"}
        expected = model.compute(frames[seq], stale=False).a_rot
        assert a_rot == dict.fromkeys(a_rot, expected), seq
        if absent or invalid:  # the premise: without them the alignment really is another
            whole = make_frame(settling, SETTLING + seq, seq=seq)
            assert abs(model.compute(whole, stale=False).a_rot - expected) > 1e-6, seq
    # Every command, zeros of the rejected frames and PID restarts after them included,
    # is the pure step's.
    for robot in ROBOTS:
        checked, wrong = check_stream(team, robot, frames, cmds[robot])
        assert (checked, wrong) == (len(frames), []), robot
