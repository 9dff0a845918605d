"""``fleet up`` end to end: real processes over Zenoh on loopback, each test its own port."""

from __future__ import annotations

import json
import math
import re
import signal
import sys
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
import numpy as np
import pytest
import zenoh

from fleet.config.loader import apply_overrides, load_scenario
from fleet.node.zsession import zenoh_config
from fleet.wire import keys
from fleet.wire.messages import Command, Frame, GuardState, Telemetry
from lab.eval.evaluate import evaluate
from lab.eval.series import RunSeries
from tests import rrd
from tests.live.procs import ROOT, Processes, free_port, pids_with, unique_fleet, wait_for

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib

SCENARIOS = ROOT / "deploy" / "scenarios"
ROBOTS_T1 = ["r1", "r2", "r3", "r4", "r5"]  # paper-test1's robots
START = 90.0  # s for a run to start: 2 Python processes per robot come up at once


def _short(tmp_path: Path, name: str, duration: float) -> Path:
    text = (SCENARIOS / f"{name}.toml").read_text()
    text = text.replace("duration = 60.0", f"duration = {duration}")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _up(procs: Processes, scenario: Path, out: Path, fleet: str, *extra: str) -> str:
    """Start ``fleet up``; returns the endpoint its router listens on."""
    listen = f"tcp/127.0.0.1:{free_port()}"
    procs.start(
        "-m",
        "fleet",
        "up",
        str(scenario),
        "--out",
        str(out),
        "--listen",
        listen,
        "--fleet",
        fleet,
        *extra,
    )
    return listen


def _newest_command(endpoint: str, fleet: str, robot: str) -> Iterator[Callable[[], int]]:
    """A client of the run's router; yields a function giving ``robot``'s newest frame_seq."""
    newest = [-1]
    decoder = msgspec.msgpack.Decoder(Command)

    def on_cmd(sample: zenoh.Sample) -> None:
        newest[0] = max(newest[0], decoder.decode(sample.payload.to_bytes()).frame_seq)

    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with (
        zenoh.open(config) as session,
        session.declare_subscriber(keys.cmd(fleet, robot), on_cmd),
    ):
        yield lambda: newest[0]


class T5Run(NamedTuple):
    """A finished ``fleet up`` of paper-test5 at 4x: its output folder, report and log."""

    out: Path
    report: dict[str, Any]
    output: str


def _run_t5(out: Path, tag: str, *extra: str) -> T5Run:
    procs = Processes()
    fleet = unique_fleet(tag)
    try:
        _up(procs, SCENARIOS / "paper-test5.toml", out, fleet, "--speed", "4", *extra)
        up = procs.started[0]
        assert up.proc.wait(120) == 0, up.output()
        wait_for(lambda: not pids_with(fleet), 5.0, "no process of the run left")
        return T5Run(out, json.loads((out / "report.json").read_text()), up.output())
    finally:
        procs.close()


@pytest.fixture(scope="module")
def plain_t5(tmp_path_factory: pytest.TempPathFactory) -> T5Run:
    """paper-test5 live at 4x, plain tcp/ (run once, for both tests below)."""
    return _run_t5(tmp_path_factory.mktemp("t5plain"), "t5x4")


def test_paper_test5_at_4x_matches_lockstep_quality(plain_t5: T5Run) -> None:
    report = plain_t5.report
    lockstep = evaluate(load_scenario(SCENARIOS / "paper-test5.toml")).report
    assert report["frames_received"] == lockstep.steps
    assert report["e_g_settled"] <= 1.5 * lockstep.e_g_settled, plain_t5.output
    assert report["collisions"] == 0
    assert report["a_rot_mismatch_frames"] == 0
    assert sum(report["frames_missed"].values()) <= 0.01 * lockstep.steps * lockstep.n_r
    assert report["secure"] is False
    _check_latency(report, plain_t5.out)


def test_secure_paper_test5_matches_the_plain_run(plain_t5: T5Run, tmp_path: Path) -> None:
    """``fleet up --secure``: every link mutual TLS under the router's access control, from
    fresh keys in OUT/keys; the same settled e_g as the plain run (within 10 %), every frame
    answered, and the latency reported (docs/security.md has the side-by-side figures)."""
    secure = _run_t5(tmp_path, "t5sec", "--secure")
    report, plain = secure.report, plain_t5.report
    assert report["secure"] is True
    keys_dir = tmp_path / "keys"
    assert (keys_dir / "router.json5").is_file()
    assert (keys_dir / "agent-r1.key").is_file()
    assert re.search(r"\[router\] listening on tls/127\.0\.0\.1:\d+ ", secure.output), secure.output
    assert report["frames_received"] == plain["frames_received"], secure.output
    assert abs(report["e_g_settled"] - plain["e_g_settled"]) <= 0.1 * plain["e_g_settled"]
    assert report["collisions"] == 0
    assert sum(report["frames_missed"].values()) <= 0.01 * report["frames_received"] * 5
    _check_latency(report, tmp_path)
    ratio = report["latency_ms_p50"] / plain["latency_ms_p50"]
    print(f"latency p50 plain {plain['latency_ms_p50']:.2f} ms, secure x{ratio:.2f}")


LAB_ROOM = SCENARIOS / "lab-room.toml"
CONTACTS = ("target_contacts", "robot_contacts", "arena_violations", "obstacle_contacts")
# What the filter did and how the run went: the same numbers when the live run is the
# lockstep one (every command in time: the sim integrates exactly as the evaluator does).
SAME_RUN = (
    "filter_active",
    "filter_infeasible",
    "min_robot_distance",
    "min_robot_target_distance",
    "e_A_settled",
    "e_c_settled",
    "e_g_settled",
)


def _lab_room(tmp_path: Path, sets: list[str]) -> Path:
    """lab-room with the ``--set`` overrides ``sets`` written into the file, since ``fleet
    up`` takes a file only; checked to be the scenario ``fleet eval --set`` runs."""
    raw = apply_overrides(tomllib.loads(LAB_ROOM.read_text()), sets)
    path = tmp_path / "lab-room.toml"
    path.write_text(_toml(raw))
    assert load_scenario(path) == load_scenario(LAB_ROOM, sets)
    return path


def _toml(raw: dict[str, Any]) -> str:
    """A scenario's tables as TOML: plain values (JSON's literals are TOML's), then tables and
    arrays of tables, one level deep."""
    lines: list[str] = []
    tables: list[tuple[str, dict[str, Any]]] = []
    for key, value in raw.items():
        if isinstance(value, dict):
            tables.append((f"[{key}]", value))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            tables += [(f"[[{key}]]", v) for v in value]
        else:
            lines.append(f"{key} = {json.dumps(value)}")
    for head, table in tables:
        lines += ["", head, *(f"{k} = {json.dumps(v)}" for k, v in table.items())]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    ("sets", "speed", "robot_contacts"),
    [
        # lab-room as it is: the clearance law, angular slots, the filter on; all 40 s (at
        # 4x a loaded 2-core machine misses the sim's wait for a frame's commands now and then)
        ([], "2", 0),
        # the paper's law as published (list order, no filter): robots cross and touch, at
        # 3.8-6.1 s of the run
        (
            ["duration=10", "control.method=hull", "control.order=listed", "safety.enabled=false"],
            "2",
            116,
        ),
    ],
    ids=["as-is", "paper-law-unfiltered"],
)
def test_lab_room_live_has_the_contact_counts_of_its_lockstep_run(
    procs: Processes, tmp_path: Path, sets: list[str], speed: str, robot_contacts: int
) -> None:
    """Issue 11's target: ``fleet up`` of lab-room gives the contact counts of its lockstep
    run (``fleet eval``'s, with the same overrides). The filter-off variant has contacts, so
    the equality says something. When the sim had every command of every frame in time, the
    live run is the lockstep run to the last bit (the sim's kinematics are the evaluator's,
    and a stop that only answers the sim's own pause is not applied): then the filter's
    figures, the distances and the errors are the evaluator's too, exactly."""
    fleet = unique_fleet("lab")
    scenario = _lab_room(tmp_path, sets)
    evaluation = evaluate(load_scenario(LAB_ROOM, sets))
    lockstep = json.loads(msgspec.json.encode(evaluation.report))  # as report.json has it
    assert lockstep["robot_contacts"] == robot_contacts  # the premise
    # The filter is on as-is and off for the paper's law. (Since the filter bounds each
    # target's speed from its motion, it no longer acts on lab-room as-is; SAME_RUN still
    # compares its figures with the lockstep run's when every command came in time.)
    assert lockstep["safety"] == (not sets)
    out = tmp_path / "up"
    _up(procs, scenario, out, fleet, "--speed", speed)
    up = procs.started[0]
    assert up.proc.wait(120) == 0, up.output()
    report = json.loads((out / "report.json").read_text())
    assert report["frames_received"] == report["steps"] == lockstep["steps"]
    print({k: (report[k], lockstep[k]) for k in CONTACTS + SAME_RUN})
    assert {k: report[k] for k in CONTACTS} == {k: lockstep[k] for k in CONTACTS}
    assert (report["order"], report["safety"]) == (lockstep["order"], lockstep["safety"])
    assert report["slot_mismatch"] == []
    late = re.search(r"(\d+) frames without every command", up.output())
    assert late is not None, up.output()
    if int(late.group(1)) == 0 and not any(report["frames_missed"].values()):
        series = RunSeries.load(out)
        assert np.array_equal(series.commands, evaluation.trace.commands)
        assert np.array_equal(series.robots, evaluation.trace.robots)
        assert {k: report[k] for k in SAME_RUN} == {k: lockstep[k] for k in SAME_RUN}
    else:  # a loaded machine: some frame was integrated before every command came
        print(f"{late.group(1)} frames without every command: the contact counts compared only")
    wait_for(lambda: not pids_with(fleet), 5.0, "no process of the run left")


def _check_latency(report: dict[str, Any], out: Path) -> None:
    """The monitor's latency of a frame is from the bridge's ``sent`` to the arrival of the
    last agent's command; the recording has, per robot and frame, how long after the frame's
    ``sent`` the agent sent its command (robots/{id}/latency_ms). A command arrives after it
    was sent (one clock, one machine), so frame by frame the monitor's figure is at least the
    largest of the agents', and so are its percentiles: a monitor that got the frames, the
    commands or the units wrong, or always said 0, fails this without any figure of speed."""
    p50, p99, most = (report[f"latency_ms_{q}"] for q in ("p50", "p99", "max"))
    assert all(math.isfinite(x) for x in (p50, p99, most)), report
    assert 0.0 < p50 <= p99 <= most, report
    series = RunSeries.load(out)
    assert len(series.times) == report["frames_received"]  # every frame measured: row q is seq q
    ids = series.robot_ids
    # The frames the monitor measured: those with every agent's command (series.npz holds
    # zeros for a command that never came, and report.json counts them).
    answered = (series.commands != 0.0).any(axis=2)
    assert [int((~answered[:, k]).sum()) for k in range(len(ids))] == [
        report["frames_missed"][r] for r in ids
    ]
    complete = np.flatnonzero(answered.all(axis=1)).tolist()
    per_robot = []
    for robot in ids:
        frames, ms = rrd.scalar_series(out / "run.rrd", f"robots/{robot}/latency_ms")
        per_robot.append(dict(zip(frames.tolist(), ms.tolist(), strict=True)))
    assert [q for q in range(len(series.times)) if all(q in d for d in per_robot)] == complete
    agents = np.array([max(d[q] for d in per_robot) for q in complete])
    assert (agents > 0.0).all()
    print(
        f"latency p50/p99/max: monitor {p50:.2f}/{p99:.2f}/{most:.2f} ms, agents' "
        f"{np.percentile(agents, 50):.2f}/{np.percentile(agents, 99):.2f}/{agents.max():.2f} ms"
    )
    assert p50 >= float(np.percentile(agents, 50)), (p50, float(np.percentile(agents, 50)))
    assert p99 >= float(np.percentile(agents, 99)), (p99, float(np.percentile(agents, 99)))
    assert most >= float(agents.max()), (most, float(agents.max()))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_every_process(procs: Processes, tmp_path: Path, signum: int) -> None:
    fleet = unique_fleet("sig")
    _up(procs, _short(tmp_path, "paper-test1", 60.0), tmp_path, fleet)
    up = procs.started[0]
    wait_for(lambda: len(pids_with(fleet)) >= 8, 30.0, "router, bridge, 5 agents and the sim")
    wait_for(lambda: "agents" in up.output(), START, "the run to start")
    up.signal(signum)
    assert up.proc.wait(20) == 130, up.output()
    wait_for(lambda: not pids_with(fleet), 5.0, "no process of the run left")


def test_sim_crash_ends_the_run_and_says_so(procs: Processes, tmp_path: Path) -> None:
    fleet = unique_fleet("crash")
    _up(procs, _short(tmp_path, "paper-test1", 60.0), tmp_path, fleet)
    up = procs.started[0]
    wait_for(lambda: "agents" in up.output(), START, "the run to start")
    sims = [pid for pid in pids_with(fleet) if " -m sim " in _cmdline(pid)]
    assert len(sims) == 1
    _kill(sims[0])
    assert up.proc.wait(20) == 1, up.output()
    assert "sim exited" in up.output()
    wait_for(lambda: not pids_with(fleet), 5.0, "no process of the run left")


def test_dead_agent_is_reported_and_restarted(procs: Processes, tmp_path: Path) -> None:
    fleet = unique_fleet("restart")
    endpoint = _up(
        procs,
        _short(tmp_path, "paper-test1", 20.0),
        tmp_path,
        fleet,
        "--speed",
        "2",
        "--restart",
        "on-failure",
    )
    up = procs.started[0]
    wait_for(lambda: "agents" in up.output(), START, "the run to start")
    for newest in _newest_command(endpoint, fleet, "r2"):
        wait_for(partial(_beyond, newest, 100), 30.0, "r2 to have answered 100 frames")
    agent = [
        pid
        for pid in pids_with(fleet)
        if " -m robot_agent " in _cmdline(pid) and "--robot r2" in _cmdline(pid)
    ]
    assert len(agent) == 1
    _kill(agent[0])
    wait_for(lambda: "agent r2 exited" in up.output(), 5.0, "the death to be reported")
    assert up.proc.wait(60) == 0, up.output()
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["agents_restarted"]["r2"] == 1
    assert report["frames_missed"]["r1"] <= 0.01 * report["frames_received"]
    # r2 missed the frames while it was down, then came back.
    assert 0 < report["frames_missed"]["r2"] < report["frames_received"] / 2


def _beyond(newest: Callable[[], int], seq: int) -> bool:
    return newest() > seq


def _cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode() + " "


def _kill(pid: int) -> None:
    import os

    os.kill(pid, signal.SIGKILL)


class _Run:
    """A client of a run's router: the bridge's frames (with their active lists), telemetry
    statuses, and the guards' states on query."""

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self.session, self.fleet = session, fleet
        self.frames: list[Frame] = []
        self.statuses: list[tuple[int, str, str]] = []  # (frame_seq, robot, status)
        frames, tels = msgspec.msgpack.Decoder(Frame), msgspec.msgpack.Decoder(Telemetry)

        def on_frame(sample: zenoh.Sample) -> None:
            self.frames.append(frames.decode(sample.payload.to_bytes()))

        def on_tel(sample: zenoh.Sample) -> None:
            t = tels.decode(sample.payload.to_bytes())
            self.statuses.append((t.frame_seq, t.robot, t.status))

        self._subs = [
            session.declare_subscriber(keys.frame(fleet), on_frame),
            session.declare_subscriber(keys.all_telemetry(fleet), on_tel),
        ]

    def guards(self) -> dict[str, GuardState]:
        decoder = msgspec.msgpack.Decoder(GuardState)
        found = {}
        for reply in self.session.get(keys.all_guards(self.fleet), timeout=1.0):
            if reply.ok is not None:
                state = decoder.decode(reply.ok.payload.to_bytes())
                found[state.robot] = state
        return found

    def poses(self, seq: int) -> dict[str, tuple[float, float, float]]:
        frame = next(f for f in self.frames if f.seq == seq)
        return {b.id: (b.x, b.y, b.yaw) for b in frame.bodies if b.kind == "robot"}

    def statuses_from(self, seq: int) -> set[str]:
        return {s for q, _, s in list(self.statuses) if q >= seq}


def test_no_arm_leaves_the_robots_stopped_until_fleet_go_arms_them(
    procs: Processes, tmp_path: Path
) -> None:
    """``fleet up --no-arm``: every guard is up and disarmed, the frames' active set is empty,
    the agents answer ``estopped`` and no robot moves; ``fleet go`` arms every guard, the
    frames then name every robot, and the robots drive. (Without ``--no-arm``, ``fleet up``
    arms them itself, with ``why = "fleet up"``: the other runs here drive from the start.)"""
    fleet = unique_fleet("noarm")
    endpoint = _up(procs, _short(tmp_path, "paper-test1", 600.0), tmp_path, fleet, "--no-arm")
    up = procs.started[0]
    wait_for(lambda: "agents, 600 s of sim time" in up.output(), START, "the run to start")
    assert "not armed (--no-arm)" in up.output()
    robots = [r.id for r in load_scenario(SCENARIOS / "paper-test1.toml").robots]
    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with zenoh.open(config) as session:
        run = _Run(session, fleet)
        wait_for(lambda: len(run.frames) > 100, 60.0, "two seconds of frames")
        states = run.guards()
        assert sorted(states) == robots
        assert not any(s.armed for s in states.values()), states
        first, later = run.frames[0].seq, run.frames[-1].seq
        assert run.poses(first) == run.poses(later)  # nobody moves
        assert all(f.active == [] for f in run.frames)
        assert run.statuses_from(first) == {"estopped"}
        go = procs.start("-m", "fleet", "go", "--connect", endpoint, "--fleet", fleet)
        assert go.proc.wait(60) == 0, go.output()
        states = run.guards()
        assert all(s.armed and s.why == "go" for s in states.values()), states
        armed_at = run.frames[-1].seq
        wait_for(lambda: run.frames[-1].seq > armed_at + 100, 60.0, "two seconds more")
        active = [f.active for f in run.frames if f.seq > armed_at + 50]
        assert active == [robots] * len(active)
        moved = run.poses(run.frames[-1].seq)
        assert all(moved[r] != run.poses(first)[r] for r in robots)
        assert "ok" in run.statuses_from(armed_at + 50)
    up.signal(signal.SIGINT)
    assert up.proc.wait(60) == 130, up.output()


def test_fleet_up_arms_every_guard_with_its_own_release(procs: Processes, tmp_path: Path) -> None:
    fleet = unique_fleet("arm")
    endpoint = _up(procs, _short(tmp_path, "paper-test1", 600.0), tmp_path, fleet)
    up = procs.started[0]
    wait_for(lambda: "agents, 600 s of sim time" in up.output(), START, "the run to start")
    assert "armed 5 guards" in up.output()
    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with zenoh.open(config) as session:
        run = _Run(session, fleet)
        wait_for(lambda: len(run.frames) > 50, 60.0, "a second of frames")
        states = run.guards()
        assert sorted(states) == ROBOTS_T1
        assert all(s.armed and s.why == "fleet up" and s.zero == "" for s in states.values()), (
            states
        )
        assert run.frames[-1].active == ROBOTS_T1
    up.signal(signal.SIGINT)
    assert up.proc.wait(60) == 130, up.output()


def test_dropouts_kill_and_restart_the_agent_and_the_team_re_forms_as_in_lockstep(
    procs: Processes, tmp_path: Path
) -> None:
    """reform-test3 live: fleet up kills r3's agent (kill -9) at 20 s of sim time and starts it
    again at 40 s. The guard zeroes r3's base, the bridge takes r3 out of the active set, the
    other 6 re-form against the 6-robot reference, then the 7 again: within the issue's 15 s,
    with no contact, each change where lockstep has it (issue 12's re-formation target)."""
    fleet = unique_fleet("reform")
    scenario = SCENARIOS / "reform-test3.toml"
    _up(procs, scenario, tmp_path, fleet, "--speed", "3")
    up = procs.started[0]
    # bounded, with room: at --speed 3 a loaded 2-core machine ran the sim at x0.75 real time
    assert up.proc.wait(300) == 0, up.output()
    assert "dropout: killed agent r3" in up.output()
    assert "dropout over: started agent r3" in up.output()
    report = json.loads((tmp_path / "report.json").read_text())
    lockstep = evaluate(load_scenario(scenario)).report.reformation
    changes = report["reformation"]
    print(f"FIGURE live re-formation: {changes}")
    assert [c["active"] for c in changes] == [c.active for c in lockstep]
    assert all(r != "r3" for r in changes[0]["active"])
    leave, back = changes
    assert abs(leave["t"] - lockstep[0].t) <= 0.5  # the kill: the token goes at once
    # The return waits for the restarted agent's start-up: up to 1 s of wall time on a loaded
    # machine, 3 s of sim time at --speed 3.
    assert 0.0 <= back["t"] - lockstep[1].t <= 3.0
    for live in changes:
        assert live["reform_s"] is not None
        assert live["reform_s"] <= 15.0
        assert live["contacts"] == 0
    assert report["statuses"]["r3"].get("ok", 0) < report["statuses"]["r1"]["ok"]
    wait_for(lambda: not pids_with(fleet), 5.0, "no process of the run left")
