"""``fleet record``, alone and inside ``fleet up``: what lands in the .rrd, on loopback only.

One short live run (``fleet up --out``) is shared by the tests of this module; the same
scenario through ``fleet eval --out`` must give a recording with the same entities. The
recorder alone is driven from the test router's own session (``bus``), frame by frame.
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import zenoh

from fleet.config.loader import load_scenario, load_team
from fleet.config.paths import frame_count, robot_poses, target_positions
from fleet.config.schema import Scenario
from fleet.node.zsession import child_args, zenoh_config
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, Frame, Telemetry, encode
from lab.cli import cli as fleet_main
from lab.eval.series import RunSeries
from lab.viz.recording import entity_paths
from mocap_bridge.replay_source import read_rrd
from tests import rrd
from tests.agent_model import check_answers, check_stream
from tests.conftest import Spawn, Spawned
from tests.live.procs import (
    ROOT,
    Processes,
    free_port,
    open_when_up,
    pids_with,
    unique_fleet,
    wait_for,
)
from tests.live.watch import Watch

SCENARIOS = ROOT / "deploy" / "scenarios"
DURATION = 8.0  # s of sim time of the live run: 400 frames at 50 Hz
SPEED = 2.0
TEAM = SCENARIOS / "pair.toml"  # 4 robots, 2 targets


def _short(tmp: Path, name: str, duration: float) -> Path:
    text = (SCENARIOS / f"{name}.toml").read_text()
    assert "duration = 60.0" in text
    path = tmp / f"{name}.toml"
    path.write_text(text.replace("duration = 60.0", f"duration = {duration}"))
    return path


@dataclass(frozen=True)
class LiveRun:
    scenario: Path
    out: Path
    status: int | None  # None: did not end in time
    output: str
    fleet: str

    @property
    def rrd(self) -> Path:
        return self.out / "run.rrd"

    def ids(self) -> list[str]:
        return [r.id for r in load_scenario(self.scenario).robots]


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveRun]:
    """``fleet up`` on 8 s of ``pair`` at 2x, with ``--out``; ended by pid at teardown."""
    tmp = tmp_path_factory.mktemp("up")
    scenario = _short(tmp, "pair", DURATION)
    out = tmp / "out"
    fleet = unique_fleet("rec")
    procs = Processes()
    try:
        listen = f"tcp/127.0.0.1:{free_port()}"
        up = procs.start(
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
            "--speed",
            str(SPEED),
        )
        try:
            status: int | None = up.proc.wait(90)
        except subprocess.TimeoutExpired:
            status = None
        yield LiveRun(scenario, out, status, up.output(), fleet)
    finally:
        procs.close()


def _ok(run: LiveRun) -> None:
    assert run.status == 0, run.output
    wait_for(lambda: not pids_with(run.fleet), 5.0, "no process of the run left")


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    assert head[12:16] == b"IHDR"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_up_records_every_frame_and_every_documented_entity(live_run: LiveRun) -> None:
    _ok(live_run)
    path, ids = live_run.rrd, live_run.ids()
    n = frame_count(load_scenario(live_run.scenario))
    assert n == 400
    assert path.is_file(), live_run.output
    missing = set(entity_paths(ids)) - rrd.entity_paths(path, timed=True)
    assert not missing, f"documented entities without data: {sorted(missing)}"
    assert rrd.frames_of(path, "world/robots") == list(range(n))
    stats = json.loads((live_run.out / "record.json").read_text())
    assert (stats["frames"], stats["gaps"], stats["dropped"]) == (n, 0, 0), stats
    assert (stats["first_seq"], stats["last_seq"]) == (0, n - 1)
    assert rrd.blueprint_count(path) >= 1
    assert _png_size(live_run.out / "summary.png") == (1800, 1200)


def test_up_recording_e_g_is_the_report_e_g(live_run: LiveRun) -> None:
    _ok(live_run)
    report = json.loads((live_run.out / "report.json").read_text())
    n = frame_count(load_scenario(live_run.scenario))
    for robot in live_run.ids():
        frames, e_g = rrd.scalar_series(live_run.rrd, f"robots/{robot}/e_g")
        assert frames.tolist() == list(range(n)), robot  # measured: once per frame, no gap
        assert float(e_g.mean()) == pytest.approx(report["per_robot"][robot]["e_g"], rel=1e-9)
    _, e_a = rrd.scalar_series(live_run.rrd, "metrics/e_A")
    assert float(e_a.mean()) == pytest.approx(report["e_At"], rel=1e-9)


def _monitor_commands(run: LiveRun) -> dict[str, dict[int, tuple[float, float]]]:
    """Per robot, the commands the monitor received, by frame: series.npz holds zeros where
    an agent's command for a frame never came, and report.json counts those frames; the
    counts must agree, so a zero row is a missing command and not a zero one."""
    series = RunSeries.load(run.out)
    report = json.loads((run.out / "report.json").read_text())
    seen = {}
    for k, robot in enumerate(run.ids()):
        rows = series.commands[:, k]
        seen[robot] = {q: (float(v), float(w)) for q, (v, w) in enumerate(rows) if v or w}
        assert len(rows) - len(seen[robot]) == report["frames_missed"][robot], robot
    return seen


def _varied(seen: dict[str, dict[int, tuple[float, float]]]) -> None:
    """The premise of comparing commands frame by frame: they differ from frame to frame
    (a controller stuck at the limits would make any frame's command look like any other's)."""
    for robot, commands in seen.items():
        assert len(set(commands.values())) > 10, f"{robot}: {set(commands.values())}"


def _recorded_commands(run: LiveRun, robot: str) -> dict[int, tuple[float, float]]:
    frames_v, v = rrd.scalar_series(run.rrd, f"robots/{robot}/cmd/v")
    frames_w, w = rrd.scalar_series(run.rrd, f"robots/{robot}/cmd/w")
    assert frames_v.tolist() == frames_w.tolist(), robot
    logged = {q: (a, b) for q, a, b in zip(frames_v.tolist(), v.tolist(), w.tolist(), strict=True)}
    assert len(logged) == len(frames_v), f"{robot}: two commands at one frame"
    return logged


def test_up_recording_has_each_frames_commands_at_that_frame(live_run: LiveRun) -> None:
    """robots/{id}/cmd/v and cmd/w at frame k are what agent id sent for frame k, as the
    monitor received it (series.npz, by frame_seq): every command the monitor saw is in the
    recording and every recorded one the monitor saw, with the same values. An agent may miss
    a frame on a loaded machine; then neither has it. metrics/a_rot is at every frame some
    agent answered, with the monitor's value."""
    _ok(live_run)
    series = RunSeries.load(live_run.out)
    n = frame_count(load_scenario(live_run.scenario))
    assert len(series.times) == n  # every frame measured: each has every robot and target
    problems = []
    monitor = _monitor_commands(live_run)
    _varied(monitor)
    for robot, seen in monitor.items():
        logged = _recorded_commands(live_run, robot)
        only_monitor = sorted(set(seen) - set(logged))
        only_recording = sorted(set(logged) - set(seen))
        wrong = sorted(q for q in set(seen) & set(logged) if logged[q] != seen[q])
        print(f"{robot}: {len(seen)} of {n} frames answered")
        if only_monitor or only_recording or wrong:
            problems.append(
                f"{robot}: only the monitor has frames {only_monitor}, only the recording "
                f"{only_recording}, other values at {wrong}"
            )
    assert not problems, "\n".join(problems)
    frames, a_rot = rrd.scalar_series(live_run.rrd, "metrics/a_rot")
    told = np.flatnonzero(np.isfinite(series.a_rot))
    assert frames.tolist() == told.tolist()
    assert a_rot.tolist() == series.a_rot[told].tolist()


def test_eval_recording_has_the_entities_of_the_live_one(
    live_run: LiveRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _ok(live_run)
    out = tmp_path / "eval"
    assert fleet_main(["eval", str(live_run.scenario), "--out", str(out)]) == 0
    capsys.readouterr()
    lockstep = out / "run.rrd"
    assert rrd.entity_paths(lockstep) == rrd.entity_paths(live_run.rrd)
    assert rrd.entity_paths(lockstep, timed=True) == rrd.entity_paths(live_run.rrd, timed=True)
    assert rrd.entity_paths(lockstep) == set(entity_paths(live_run.ids()))
    report = json.loads((out / "report.json").read_text())
    n = frame_count(load_scenario(live_run.scenario))
    assert rrd.frames_of(lockstep, "world/robots") == list(range(n))
    frames, e_g = rrd.scalar_series(lockstep, "robots/r1/e_g")
    assert frames.tolist() == list(range(n))
    assert float(e_g.mean()) == pytest.approx(report["per_robot"]["r1"]["e_g"], rel=1e-9)
    assert rrd.blueprint_count(lockstep) >= 1
    assert _png_size(out / "summary.png") == (1800, 1200)


# -- fleet record alone, fed by the test -------------------------------------------------


def _frame(scenario: Scenario, seq: int) -> Frame:
    t = seq / scenario.rate
    poses = robot_poses(scenario)  # the robots stand still; the targets walk
    bodies = [
        Body(id=r.id, kind="robot", x=float(p[0]), y=float(p[1]), yaw=float(p[2]))
        for r, p in zip(scenario.robots, poses, strict=True)
    ]
    bodies += [
        Body(id=tg.id, kind="target", x=float(xy[0]), y=float(xy[1]))
        for tg, xy in zip(scenario.targets, target_positions(scenario, t), strict=True)
    ]
    return Frame(seq=seq, stamp=t, bodies=bodies, sent=time.time())


def _start_recorder(spawn: Spawn, router: str, fleet: str, out: Path) -> Spawned:
    return spawn(
        [
            "-m",
            "fleet",
            "record",
            "--team",
            str(TEAM),
            "--out",
            str(out / "x.rrd"),
            "--stats",
            str(out / "s.json"),
            *child_args(router, fleet),
        ]
    )


def _wait_recorder_alive(bus: zenoh.Session, fleet: str, recorder: Spawned) -> None:
    alive: list[bool] = []

    def on_token(sample: zenoh.Sample) -> None:
        alive.append(sample.kind == zenoh.SampleKind.PUT)

    with bus.liveliness().declare_subscriber(keys.recorder_alive(fleet), on_token, history=True):
        wait_for(
            lambda: bool(alive and alive[-1]) or recorder.poll() is not None,
            30.0,
            "the recorder's liveliness token",
        )
    assert recorder.poll() is None, recorder.output()


def _said(proc: Spawned, text: str) -> bool:
    return text in proc.output()


def _put(bus: zenoh.Session, key: str, payload: bytes) -> None:
    bus.put(key, payload, encoding=zenoh.Encoding(ENCODING))


def test_record_alone_logs_what_was_published_and_drops_the_malformed(
    spawn: Spawn, bus: zenoh.Session, router: str, fleet_name: str, tmp_path: Path
) -> None:
    scenario = load_scenario(TEAM)
    recorder = _start_recorder(spawn, router, fleet_name, tmp_path)
    _wait_recorder_alive(bus, fleet_name, recorder)
    frames = [_frame(scenario, seq) for seq in range(20)]
    for frame in frames:
        _put(bus, keys.frame(fleet_name), encode(frame))
    _put(bus, keys.frame(fleet_name), b"garbage")
    sent_v = [0.01 * (k + 1) for k in range(10)]
    for frame, v in zip(frames, sent_v, strict=False):  # r1 answers the first 10 frames, 2 ms
        tel = Telemetry(
            robot="r1",
            seq=frame.seq,
            frame_seq=frame.seq,
            stamp=frame.stamp,
            status="ok",
            v=v,
            w=-v,
            s=1.0 + v,
            sent=frame.sent + 0.002,
        )
        _put(bus, keys.telemetry(fleet_name, "r1"), encode(tel))
    _put(bus, keys.telemetry(fleet_name, "r2"), b"garbage")
    # Per key the samples arrive in order: once both garbage payloads were dropped, every
    # valid sample before them has been drained.
    for key in (keys.frame(fleet_name), keys.telemetry(fleet_name, "r2")):
        said = partial(_said, recorder, f"dropped malformed message on {key}")
        wait_for(said, 20.0, f"the recorder to drop the garbage on {key}")
    assert recorder.stop(signal.SIGINT, timeout=20.0) == 0, recorder.output()

    stats = json.loads((tmp_path / "s.json").read_text())
    assert (stats["frames"], stats["gaps"], stats["dropped"]) == (20, 0, 2), stats
    assert (stats["first_seq"], stats["last_seq"], stats["telemetry"]) == (0, 19, 10), stats
    assert "dropped 2 malformed" in recorder.output()
    assert "recorded 20 frames (seq 0..19, 0 missing)" in recorder.output()

    path = tmp_path / "x.rrd"
    assert rrd.frames_of(path, "world/robots") == list(range(20))
    frames_v, logged_v = rrd.scalar_series(path, "robots/r1/cmd/v")
    assert frames_v.tolist() == list(range(10))
    assert logged_v.tolist() == sent_v
    _, latency = rrd.scalar_series(path, "robots/r1/latency_ms")
    assert latency == pytest.approx(np.full(10, 2.0), abs=1e-3)
    frames_eg, _ = rrd.scalar_series(path, "robots/r3/e_g")
    assert frames_eg.tolist() == list(range(20))  # every robot and both targets in each frame
    timed = rrd.entity_paths(path, timed=True)
    assert "robots/r1/cmd/v" in timed
    assert "robots/r2/cmd/v" not in timed  # r2 sent nothing valid: only its series' style
    assert "robots/r2/cmd/v" in rrd.entity_paths(path)
    assert rrd.blueprint_count(path) == 1


def test_sigterm_while_recording_leaves_a_readable_file(
    spawn: Spawn, bus: zenoh.Session, router: str, fleet_name: str, tmp_path: Path
) -> None:
    scenario = load_scenario(TEAM)
    recorder = _start_recorder(spawn, router, fleet_name, tmp_path)
    _wait_recorder_alive(bus, fleet_name, recorder)
    published = [0]
    done = threading.Event()

    def publish() -> None:  # 100 Hz until told to stop, as a mocap system would
        while not done.wait(0.01):
            _put(bus, keys.frame(fleet_name), encode(_frame(scenario, published[0])))
            published[0] += 1

    path = tmp_path / "x.rrd"
    publisher = threading.Thread(target=publish, daemon=True)
    publisher.start()
    try:
        wait_for(
            lambda: published[0] >= 80 and path.is_file() and path.stat().st_size > 0,
            20.0,
            "80 frames published and the recording opened",
        )
        assert recorder.stop(signal.SIGTERM, timeout=20.0) == 0, recorder.output()
    finally:
        done.set()
        publisher.join(5.0)
    assert rrd.readable(path) > 0
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["frames"] > 0, stats
    assert (stats["gaps"], stats["first_seq"]) == (0, 0), stats
    assert rrd.frames_of(path, "world/robots") == list(range(stats["frames"]))
    assert rrd.blueprint_count(path) == 1


def test_the_replay_source_reads_back_every_frame_of_a_live_recording(live_run: LiveRun) -> None:
    """The bridge's ``--source replay`` on what ``fleet up`` recorded: every frame, with the
    robots' poses the monitor saw (series.npz), to float32 precision."""
    _ok(live_run)
    frames = read_rrd(live_run.rrd)
    series = RunSeries.load(live_run.out)
    assert [f.seq for f in frames] == list(range(len(series.times)))
    assert [f.stamp for f in frames] == pytest.approx(series.times.tolist())
    ids = live_run.ids()
    for f in frames[:: max(len(frames) // 7, 1)]:
        robots = {b.id: (b.x, b.y) for b in f.bodies if b.kind == "robot"}
        assert list(robots) == ids
        expected = series.robots[f.seq, :, :2]
        assert np.allclose([robots[r] for r in ids], expected, atol=1e-4)


def _series_frames(run: LiveRun) -> dict[int, Frame]:
    """The live run's frames as the agents got them: series.npz keeps their numbers in
    float64 (every frame measured, so row q is frame q)."""
    series = RunSeries.load(run.out)
    scenario = load_scenario(run.scenario)
    frames = {}
    for q, (stamp, poses, targets) in enumerate(
        zip(series.times.tolist(), series.robots.tolist(), series.targets.tolist(), strict=True)
    ):
        bodies = [
            Body(id=r, kind="robot", x=x, y=y, yaw=yaw)
            for r, (x, y, yaw) in zip(run.ids(), poses, strict=True)
        ]
        bodies += [
            Body(id=t.id, kind="target", x=x, y=y)
            for t, (x, y) in zip(scenario.targets, targets, strict=True)
        ]
        frames[q] = Frame(seq=q, stamp=stamp, bodies=bodies)
    return frames


# How far the same step on the recording's float32 poses may be from the live run's float64
# ones while both saw the same frames (m/s, rad/s): the worst of 4 runs here was 1.1e-5, the
# same in each, and 1.4e-5 in earlier ones (issue 10).
FLOAT32_ABS = 3e-5


@contextlib.contextmanager
def _agents_up(
    procs: Processes, scenario: Path, ids: list[str], tag: str
) -> Iterator[tuple[Watch, list[str]]]:
    """A router of a fresh fleet and one agent per robot of ``ids``, their tokens seen by a
    :class:`Watch` on a client session: (the watch, the flags a child joins the fleet with)."""
    fleet = unique_fleet(tag)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs.start("-m", "fleet", "router", "--listen", endpoint, "--no-multicast-scouting")
    common = child_args(endpoint, fleet)
    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with open_when_up(config) as session:
        watch = Watch(session, fleet)
        for robot in ids:
            procs.start("-m", "robot_agent", str(scenario), "--robot", robot, *common)
        wait_for(lambda: watch.alive == set(ids), 30.0, "every agent's token")
        yield watch, common


def test_a_live_recording_replayed_through_the_bridge_drives_every_agent_again(
    live_run: LiveRun, procs: Processes
) -> None:
    """Re-running agents against a recorded session: ``fleet up``'s run.rrd through
    ``mocap-bridge --source replay`` to one agent per robot. Every agent answers the replayed
    frames (a loaded machine may make one skip some), and with the same frames it computes
    the commands of the recorded run.

    Both runs are checked bit for bit against the pure step, each on the frames its agents
    answered: the live one on the float64 frames the monitor kept, the replay on the float32
    ones of the recording as the bridge published them (their poses the recording's, their
    active lists the bridge's, from the agents it saw). Up to the first frame one of a robot's
    two agents answered and the other did not (the PID states are the same until then), the
    two runs' commands differ only by the float32 rounding of the recording's poses."""
    _ok(live_run)
    series = RunSeries.load(live_run.out)
    ids = live_run.ids()
    team = load_team(live_run.scenario)
    with _agents_up(procs, live_run.scenario, ids, "replay") as (watch, common):
        bridge = procs.start(  # the agents run without guards here
            "-m", "mocap_bridge", "--source", "replay", str(live_run.rrd), "--no-guards", *common
        )
        assert bridge.proc.wait(DURATION + 30.0) == 0
        last = len(series.times) - 1
        wait_for(  # the last frame is never overwritten by a newer one: each agent takes it
            lambda: all(watch.newest_frame_seq(r) >= last for r in ids), 5.0, "the last answers"
        )
    with watch.lock:
        replayed = {r: list(watch.cmds[r]) for r in ids}
        published = {f.seq: f for f in watch.frames}  # the recording's, with the active lists
    recorded = {f.seq: f for f in read_rrd(live_run.rrd)}
    assert sorted(published) == sorted(recorded)
    for seq, frame in published.items():  # the same poses, the bridge's own active lists
        assert frame.bodies == recorded[seq].bodies, seq
    live_frames = _series_frames(live_run)
    problems = []
    monitor = _monitor_commands(live_run)
    _varied(monitor)
    for robot, seen in monitor.items():
        checked, wrong = check_stream(team, robot, published, replayed[robot])
        live_checked, ambiguous, live_wrong = check_answers(team, robot, live_frames, seen)
        problems += wrong + live_wrong
        answers = {c.frame_seq: (c.v, c.w) for c in replayed[robot] if c.frame_seq >= 0}
        diverged = next(
            (q for q in range(len(series.times)) if (q in answers) != (q in seen)),
            len(series.times),
        )
        shared = [q for q in range(diverged) if q in seen]
        diff = np.abs(np.array([answers[q] for q in shared]) - [seen[q] for q in shared])
        worst = float(diff.max()) if len(shared) else 0.0
        print(
            f"{robot}: replay {checked} and live {live_checked} ({ambiguous} after a gap) "
            f"commands as the step's; {len(shared)} frames of the same history, worst "
            f"difference {worst:.2g}"
        )
        if worst > FLOAT32_ABS:
            problems.append(f"{robot}: replayed and live commands {worst:.2g} apart")
    assert not problems, "\n".join(problems[:20])


def test_agents_running_before_the_bridge_are_all_in_its_first_frame(
    procs: Processes, tmp_path: Path
) -> None:
    """A bridge that joins a running fleet learns the agents' tokens over its first tens of ms,
    as its peer links come up, and waits for them before frame 0. Without that wait this test
    failed 2 times in 15 here (and the replay test above once in CI: frame 0 left robots out,
    and the replayed commands were not the recorded run's); with it, 0 in 15."""
    team = load_team(TEAM)
    ids = list(team.ids)
    session = tmp_path / "s.csv"
    rows = ["stamp,id,kind,x,y,yaw"]
    for k in range(10):
        rows += [f"{k * 0.02},{r},robot,{2.0 + i},{0.5 * i},0.0" for i, r in enumerate(ids)]
        rows += [f"{k * 0.02},{t},target,{0.5 * j},0.0,0.0" for j, t in enumerate(("t1", "t2"))]
    session.write_text("\n".join(rows) + "\n")
    with _agents_up(procs, TEAM, ids, "first") as (watch, common):
        bridge = procs.start(
            "-m", "mocap_bridge", "--source", "replay", str(session), "--team", str(TEAM),
            "--no-guards", *common,
        )  # fmt: skip
        assert bridge.proc.wait(30.0) == 0
        wait_for(lambda: len(watch.frames) == 10, 5.0, "the 10 frames")
    with watch.lock:
        actives = {f.seq: f.active for f in watch.frames}
    assert actives == {seq: ids for seq in range(10)}, bridge.output()
