"""``python -m lab.bench.agent_profile``: what one frame costs an agent, stage by stage, and
what a whole agent process costs per frame, separate and hosted.

The details are in docs/runtime.md, "`lab/bench/agent_profile.py`".
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import psutil  # type: ignore[import-untyped]  # pulled in by rerun-sdk; no stubs installed
import zenoh

from fleet.config.loader import load_team
from fleet.node.zsession import child_args, matching, zenoh_config
from fleet.wire import keys
from fleet.wire.messages import Body, Frame, Inbox, encode
from lab.bench.children import open_when_up
from lab.bench.transport import (
    free_port,
    single_agent_bodies,
    team_scenario,
    wait_listening,
)
from robot_agent.controller import Controller

STAGES = ("decode", "step", "encode", "put")


def _frames(bodies: Sequence[Body], count: int, rate: float) -> Iterator[bytes]:
    """``count`` frames' payloads: the team's start, every robot and target creeping along x
    (so the step sees a moving scene), stamps one period apart."""
    for seq in range(count):
        dx = 0.002 * seq
        moved = [
            Body(id=b.id, kind=b.kind, x=b.x + dx, y=b.y, yaw=b.yaw, valid=b.valid) for b in bodies
        ]
        yield encode(Frame(seq=seq, stamp=seq / rate, sent=time.time(), bodies=moved))


class _Laps:
    """CPU and wall time per stage of one frame: each :meth:`lap` charges the time since the
    previous one (or since this was made) to its stage."""

    def __init__(self) -> None:
        self.cpu = dict.fromkeys(STAGES, 0.0)
        self.wall = dict.fromkeys(STAGES, 0.0)
        self._cpu, self._wall = time.thread_time(), time.perf_counter()

    def lap(self, stage: str) -> None:
        cpu, wall = time.thread_time(), time.perf_counter()
        self.cpu[stage] += cpu - self._cpu
        self.wall[stage] += wall - self._wall
        self._cpu, self._wall = cpu, wall


def profile_stages(team_path: Path, hosted: int, frames: int, rate: float) -> dict[str, object]:
    """Per-stage CPU and wall time per frame (µs, medians), of ``hosted`` agents (1: a
    separate agent) in this process, frames paced at ``rate``."""
    team = load_team(team_path)
    bodies = single_agent_bodies(team_path)
    ids = team.ids[:hosted]
    controllers = [Controller(team, rid, start=time.monotonic()) for rid in ids]
    if hosted > 1:
        from robot_agent.frames import SharedRead  # (not before this branch: see docs/runtime.md)

        shared = SharedRead()
        for c in controllers:
            c.reader.share(shared)
    inbox: Inbox[Frame] = Inbox(Frame)
    key = keys.frame("bench")
    cpu: dict[str, list[float]] = {s: [] for s in STAGES}
    wall: dict[str, list[float]] = {s: [] for s in STAGES}
    config = zenoh_config(mode="peer", multicast_scouting=False)
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(zenoh.open(config))
        pubs = [
            (
                stack.enter_context(session.declare_publisher(keys.cmd("bench", rid))),
                stack.enter_context(session.declare_publisher(keys.telemetry("bench", rid))),
            )
            for rid in ids
        ]
        period = 1.0 / rate
        for k, payload in enumerate(_frames(bodies, frames + 20, rate)):
            begin = time.perf_counter()
            laps = _Laps()
            frame = inbox.decode(key, payload)
            laps.lap("decode")
            if frame is None:
                raise RuntimeError("a frame did not decode")
            now = time.monotonic()
            for controller, (cmd_pub, tel_pub) in zip(controllers, pubs, strict=True):
                out = controller.on_frame(frame, now)
                laps.lap("step")
                cmd, tel = encode(out.command), encode(out.telemetry)
                laps.lap("encode")
                cmd_pub.put(cmd)
                tel_pub.put(tel)
                laps.lap("put")
            if k >= 20:  # warm-up left out
                for stage in STAGES:
                    cpu[stage].append(laps.cpu[stage] / hosted)
                    wall[stage].append(laps.wall[stage] / hosted)
            time.sleep(max(period - (time.perf_counter() - begin), 0.0))
    statuses = {c.robot: c.frames for c in controllers}
    total_cpu = [sum(v) for v in zip(*cpu.values(), strict=True)]
    return {
        "agents_in_process": hosted,
        "frames": frames,
        "frames_handled": statuses,
        "cpu_us_per_agent_frame": {s: _us(cpu[s]) for s in STAGES} | {"total": _us(total_cpu)},
        "wall_us_per_agent_frame": {s: _us(wall[s]) for s in STAGES},
    }


def _us(values: Sequence[float]) -> float:
    return round(float(np.median(values)) * 1e6, 1) if values else math.nan


def profile_processes(team_path: Path, hosted: int, frames: int, rate: float) -> dict[str, object]:
    """The CPU (µs, user + system, every thread) the agent processes spend per frame and per
    agent: ``hosted`` separate processes, or (``host``) one process hosting them."""
    results: dict[str, object] = {}
    bodies = single_agent_bodies(team_path)
    team = load_team(team_path)
    ids = list(team.ids[:hosted])
    layouts = {"separate": [[rid] for rid in ids]}
    if hosted > 1:
        layouts["host"] = [ids]
    for layout, groups in layouts.items():
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        name = f"prof{os.getpid()}{layout}"
        router = subprocess.Popen(
            [sys.executable, "-m", "fleet", "router", "--listen", endpoint,
             "--no-multicast-scouting"],
            start_new_session=True,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        agents: list[subprocess.Popen[bytes]] = []
        try:
            wait_listening(port, 15.0)
            _start_agents(agents, team_path, groups, endpoint, name)
            config = zenoh_config(
                mode="peer",
                connect=[endpoint],
                listen=["tcp/127.0.0.1:0"],
                multicast_scouting=False,
            )
            alive: set[str] = set()
            with (
                open_when_up(config) as session,
                session.declare_publisher(keys.frame(name)) as pub,
                session.liveliness().declare_subscriber(
                    keys.all_alive(name), _adder(alive), history=True
                ),
            ):
                deadline = time.monotonic() + 90.0
                while len(alive) < len(ids) or not matching(pub):
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"{layout}: the agents did not come up in 90 s")
                    time.sleep(0.05)
                time.sleep(1.0)  # past the start-up's stale zeros
                period = 1.0 / rate
                procs = [psutil.Process(a.pid) for a in agents]
                payloads = list(_frames(bodies, frames, rate))
                before = [p.cpu_times() for p in procs]
                for payload in payloads:
                    t0 = time.perf_counter()
                    pub.put(payload)
                    time.sleep(max(period - (time.perf_counter() - t0), 0.0))
                time.sleep(2 * period)
                after = [p.cpu_times() for p in procs]
            spent = sum(
                (a.user + a.system) - (b.user + b.system)
                for a, b in zip(after, before, strict=True)
            )
            results[layout] = {
                "processes": len(groups),
                "cpu_us_per_agent_frame": round(spent / frames / len(ids) * 1e6, 1),
                "cpu_share_of_a_core": round(spent / (frames / rate), 3),
            }
        finally:
            _end([*agents, router])
    return results


def _start_agents(
    agents: list[subprocess.Popen[bytes]],
    team_path: Path,
    groups: list[list[str]],
    endpoint: str,
    name: str,
) -> None:
    """Start one agent process per group of robot ids, each appended to ``agents`` at once
    (so that a failed start still ends the ones before it)."""
    for group in groups:
        flags = [f for rid in group for f in ("--robot", rid)]
        agents.append(
            subprocess.Popen(
                [sys.executable, "-m", "robot_agent", str(team_path), *flags,
                 *child_args(endpoint, name)],
                start_new_session=True,
                stderr=subprocess.DEVNULL,
            )
        )  # fmt: skip


def _end(procs: list[subprocess.Popen[bytes]]) -> None:
    """SIGINT to each process still running, SIGKILL after 5 s, in order."""
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5.0)


def _adder(into: set[str]) -> Callable[[zenoh.Sample], None]:
    """A liveliness callback that adds each token's key to ``into``."""

    def add(sample: zenoh.Sample) -> None:
        into.add(str(sample.key_expr))

    return add


def bench_agent_profile(
    robots: int = 7, rate: float = 50.0, frames: int = 1000, hosted: int = 1, processes: bool = True
) -> dict[str, object]:
    """Both parts (module docstring) for a :func:`team_scenario` team of ``robots``."""
    if robots < 3 or not 1 <= hosted <= robots:
        raise ValueError(f"need robots >= 3 and 1 <= hosted <= robots, got {robots}, {hosted}")
    with tempfile.TemporaryDirectory(prefix="fleet-agent-profile-") as tmp:
        team_path = Path(tmp) / "team.toml"
        team_path.write_text(team_scenario(robots, 600.0, rate))
        load = round(os.getloadavg()[0], 2)
        stages = [profile_stages(team_path, 1, frames, rate)]
        result: dict[str, object] = {
            "robots": robots,
            "rate_hz": rate,
            "load_average_1m": load,
            "stages": stages,
        }
        if hosted > 1:
            stages.append(profile_stages(team_path, hosted, frames, rate))
        if processes:
            result["processes"] = profile_processes(team_path, hosted, frames, rate)
        result["load_average_1m_after"] = round(os.getloadavg()[0], 2)
    return result


def cli(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.agent_profile", description=__doc__)
    parser.add_argument("--robots", type=int, default=7, help="team size (default 7)")
    parser.add_argument("--rate", type=float, default=50.0, help="frame rate, Hz (default 50)")
    parser.add_argument("--frames", type=int, default=1000, help="frames measured (default 1000)")
    parser.add_argument("--hosted", type=int, default=1, metavar="K", help="also K agents hosted")
    parser.add_argument("--no-processes", action="store_true", help="the in-process stages only")
    args = parser.parse_args(argv)
    try:
        result = bench_agent_profile(
            args.robots, args.rate, args.frames, args.hosted, not args.no_processes
        )
    except ValueError as err:
        print(f"agent_profile: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(cli())
