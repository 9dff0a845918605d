"""``fleet record``, alone and inside ``fleet up``: what lands in the .rrd, on loopback only.

One short live run (``fleet up --out``) is shared by the tests of this module; the same
scenario through ``fleet eval --out`` must give a recording with the same entities. The
recorder alone is driven from the test router's own session (``bus``), frame by frame.
"""

from __future__ import annotations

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

from fleet.cli import cli as fleet_main
from fleet.config.loader import load_scenario
from fleet.config.paths import frame_count, robot_poses, target_positions
from fleet.config.schema import Scenario
from fleet.eval.series import RunSeries
from fleet.viz.recording import entity_paths
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, Frame, Telemetry, encode
from fleet.wire.zsession import child_args, zenoh_config
from mocap_bridge.replay_source import read_rrd
from tests import rrd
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


def test_up_recording_has_each_frames_commands_at_that_frame(live_run: LiveRun) -> None:
    """robots/{id}/cmd/v at frame k is what agent id sent for frame k (series.npz holds the
    commands the monitor received on robots/{id}/cmd, by frame_seq), and metrics/a_rot has
    every frame."""
    _ok(live_run)
    series = RunSeries.load(live_run.out)
    n = frame_count(load_scenario(live_run.scenario))
    assert len(series.times) == n
    problems = []
    for k, robot in enumerate(live_run.ids()):
        frames, v = rrd.scalar_series(live_run.rrd, f"robots/{robot}/cmd/v")
        logged = dict(zip(frames.tolist(), v.tolist(), strict=True))
        assert len(logged) == len(frames), f"{robot}: two commands at one frame"
        missing = [q for q in range(n) if q not in logged]
        wrong = [q for q in logged if logged[q] != series.commands[q, k, 0]]
        if missing or wrong:
            problems.append(f"{robot}: no command at frames {missing}, another frame's at {wrong}")
    assert not problems, "\n".join(problems)
    frames, a_rot = rrd.scalar_series(live_run.rrd, "metrics/a_rot")
    assert frames.tolist() == list(range(n))
    assert a_rot.tolist() == series.a_rot.tolist()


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


def test_a_live_recording_replayed_through_the_bridge_drives_every_agent_again(
    live_run: LiveRun, procs: Processes
) -> None:
    """Re-running agents against a recorded session: ``fleet up``'s run.rrd through
    ``mocap-bridge --source replay`` to one agent per robot. Every agent answers the replayed
    frames, and with the same frames it computes the commands of the recorded run."""
    _ok(live_run)
    series = RunSeries.load(live_run.out)
    ids = live_run.ids()
    fleet = unique_fleet("replay")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs.start("-m", "fleet", "router", "--listen", endpoint, "--no-multicast-scouting")
    common = child_args(endpoint, fleet)
    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with open_when_up(config) as session:
        watch = Watch(session, fleet)
        for robot in ids:
            procs.start("-m", "robot_agent", str(live_run.scenario), "--robot", robot, *common)
        wait_for(lambda: watch.alive == set(ids), 30.0, "every agent's token")
        bridge = procs.start("-m", "mocap_bridge", "--source", "replay", str(live_run.rrd), *common)
        assert bridge.proc.wait(DURATION + 30.0) == 0
        last = len(series.times) - 1
        wait_for(
            lambda: all(watch.newest_frame_seq(r) >= last for r in ids), 5.0, "the last answers"
        )
    with watch.lock:
        for i, robot in enumerate(ids):
            commands = {c.frame_seq: (c.v, c.w) for c in watch.cmds[robot]}
            answered = sorted(s for s in commands if s >= 0)
            assert len(answered) >= 0.95 * len(series.times), robot
            # Same frames, same step: the replayed commands are the recorded ones, to the
            # float32 precision with which the recording holds the poses.
            got = np.array([commands[s] for s in answered])
            recorded = series.commands[answered, i]
            close = np.isclose(got, recorded, atol=1e-3).all(axis=1)
            worst = float(np.abs(got - recorded).max())
            print(f"{robot}: {close.mean():.1%} of {len(answered)} as recorded, worst {worst:.2g}")
            assert close.mean() >= 0.9, f"{robot}: {close.mean():.0%} of commands as recorded"
