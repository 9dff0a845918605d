"""``fleet up`` end to end: real processes over Zenoh on loopback, each test its own port."""

from __future__ import annotations

import json
import math
import signal
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import zenoh

from fleet.config.loader import load_scenario
from fleet.eval.evaluate import evaluate
from fleet.eval.series import RunSeries
from fleet.wire import keys
from fleet.wire.messages import Command
from fleet.wire.zsession import zenoh_config
from tests import rrd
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
    assert sum(report["frames_missed"].values()) <= 0.01 * lockstep.steps * lockstep.n_r
    _check_latency(report, tmp_path)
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
