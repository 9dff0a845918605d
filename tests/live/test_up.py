"""``fleet up`` end to end: real processes over Zenoh on loopback, each test its own port."""

from __future__ import annotations

import json
import signal
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path

import msgspec
import pytest
import zenoh

from fleet.config.loader import load_scenario
from fleet.eval.evaluate import evaluate
from fleet.wire import keys
from fleet.wire.messages import Command
from fleet.wire.zsession import zenoh_config
from tests.live.procs import ROOT, Processes, free_port, pids_with, unique_fleet, wait_for

SCENARIOS = ROOT / "deploy" / "scenarios"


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


def test_paper_test5_at_4x_matches_lockstep_quality(procs: Processes, tmp_path: Path) -> None:
    fleet = unique_fleet("t5x4")
    scenario = SCENARIOS / "paper-test5.toml"
    _up(procs, scenario, tmp_path, fleet, "--speed", "4")
    up = procs.started[0]
    assert up.proc.wait(120) == 0, up.output()
    report = json.loads((tmp_path / "report.json").read_text())
    lockstep = evaluate(load_scenario(scenario)).report
    assert report["frames_received"] == lockstep.steps
    assert report["e_g_settled"] <= 1.5 * lockstep.e_g_settled, up.output()
    assert report["collisions"] == 0
    assert report["a_rot_mismatch_frames"] == 0
    assert report["latency_ms_p50"] > 0.0
    assert sum(report["frames_missed"].values()) <= 0.01 * lockstep.steps * lockstep.n_r
    wait_for(lambda: not pids_with(fleet), 5.0, "no process of the run left")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_every_process(procs: Processes, tmp_path: Path, signum: int) -> None:
    fleet = unique_fleet("sig")
    _up(procs, _short(tmp_path, "paper-test1", 60.0), tmp_path, fleet)
    up = procs.started[0]
    wait_for(lambda: len(pids_with(fleet)) >= 8, 30.0, "router, bridge, 5 agents and the sim")
    wait_for(lambda: "agents" in up.output(), 30.0, "the run to start")
    up.signal(signum)
    assert up.proc.wait(20) == 130, up.output()
    wait_for(lambda: not pids_with(fleet), 5.0, "no process of the run left")


def test_sim_crash_ends_the_run_and_says_so(procs: Processes, tmp_path: Path) -> None:
    fleet = unique_fleet("crash")
    _up(procs, _short(tmp_path, "paper-test1", 60.0), tmp_path, fleet)
    up = procs.started[0]
    wait_for(lambda: "agents" in up.output(), 30.0, "the run to start")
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
    wait_for(lambda: "agents" in up.output(), 30.0, "the run to start")
    for newest in _newest_command(endpoint, fleet, "r2"):
        wait_for(partial(_beyond, newest, 100), 30.0, "r2 to have answered 100 frames")
    agent = [pid for pid in pids_with(fleet) if "--robot r2" in _cmdline(pid)]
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
