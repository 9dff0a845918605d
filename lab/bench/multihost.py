"""``fleet bench multihost``: how fast a cut link is noticed and healed, agents on their own hosts.

The details are in docs/runtime.md, "`lab/bench/multihost.py`".
"""

from __future__ import annotations

import itertools
import json
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import zenoh

from fleet.node.zsession import zenoh_config
from fleet.wire import keys
from fleet.wire.messages import Command, Frame
from lab.bench.children import (
    Children,
    Start,
    Started,
    open_when_up,
    wait_for_value,
    wait_until,
)
from lab.bench.netns import Hosts, unavailable
from lab.bench.transport import free_port, team_scenario
from lab.live.estop import make_estop, send

LEASE = 0.5  # s, every process's link lease
CMD_TIMEOUT = 0.5  # s of sim time: the sim's default, a robot without news stops after it
SPEED = 2.0
CUT = "r3"
NAMESPACE = "tb3_3"


class UnavailableError(RuntimeError):
    """The benchmark cannot run on this machine (the reason is the message)."""


def twists(output: str) -> list[dict[str, float]]:
    """The cmd_vel messages a :mod:`lab.bench.probe` printed: ``{"t", "v", "w"}`` each."""
    lines = [json.loads(line) for line in output.splitlines() if line.startswith("{")]
    return [m for m in lines if "v" in m]


@dataclass
class CutLink:
    """The fleet on its own hosts, ``cut``'s agent behind a router of its own (see module doc).

    ``start`` runs each process (``python ARGS`` behind an ``ip netns exec`` prefix) and gives
    back something with ``output()``; :meth:`start_router` first, then an observer may connect
    (:meth:`observer_config`), then :meth:`start_fleet`.
    """

    hosts: Hosts
    start: Start
    scenario: Path
    robots: Sequence[str]
    fleet: str
    port: int = field(default_factory=free_port)
    speed: float = SPEED
    lease: float = LEASE
    cmd_timeout: float = CMD_TIMEOUT
    cut: str = CUT
    namespace: str = NAMESPACE

    @property
    def cut_index(self) -> int:
        return list(self.robots).index(self.cut)

    def _flags(self) -> list[str]:
        return ["--lease", str(self.lease), "--no-multicast-scouting", "--fleet", self.fleet]

    def _hub_local(self) -> list[str]:
        """Flags of a process in the hub: a client of the router there, on loopback."""
        return ["--mode", "client", "--connect", f"tcp/127.0.0.1:{self.port}", *self._flags()]

    def start_router(self) -> Started:
        """The router, in the hub: on loopback, on the observer's veth and on each host's."""
        hosts = self.hosts
        return self.start(
            "-m",
            "fleet",
            "router",
            "--listen",
            f"tcp/127.0.0.1:{self.port}",
            "--listen",
            f"tcp/{hosts.watch_address}:{self.port}",
            *[f"--listen=tcp/{hosts.hub_address(k)}:{self.port}" for k in range(len(self.robots))],
            "--no-multicast-scouting",
            "--lease",
            str(self.lease),
            prefix=hosts.exec_prefix(hosts.hub),
        )

    def observer_config(self) -> zenoh.Config:
        """A Zenoh client of the hub's router through the veth from this namespace."""
        return zenoh_config(
            mode="client",
            connect=[f"tcp/{self.hosts.watch_address}:{self.port}"],
            multicast_scouting=False,
            lease=self.lease,
        )

    def start_fleet(self, timeout: float = 30.0) -> Started:
        """The bridge, the cut robot's router and base probe, every agent and its guard, then
        the sim (``--start-when-alive``); the probe. The guards start disarmed: :meth:`arm`.
        ``timeout`` bounds each wait for a process that must be up before the next starts."""
        hosts = self.hosts
        hub = hosts.exec_prefix(hosts.hub)
        # the bridge's active set with the guards, the sim moved by the guards' base: the
        # chain of fleet up and the hardware
        self.start("-m", "mocap_bridge", "--source", "sim", *self._hub_local(), prefix=hub)
        k = self.cut_index
        onboard = hosts.exec_prefix(hosts.hosts[k])
        base = f"tcp/127.0.0.1:{free_port()}"  # the robot-local router, in the robot's namespace
        onboard_router = self.start(
            "-m",
            "fleet",
            "router",
            "--listen",
            base,
            "--connect",
            f"tcp/{hosts.hub_address(k)}:{self.port}",
            *self._flags()[:3],
            prefix=onboard,
        )
        wait_until(lambda: "listening on" in onboard_router.output(), timeout, "onboard router")
        probe = self.start("-m", "lab.bench.probe", base, self.namespace, prefix=onboard)
        wait_until(lambda: '"ready"' in probe.output(), timeout, "the probe at the robot's base")
        for j, robot in enumerate(self.robots):
            hub_link = f"tcp/{hosts.hub_address(j)}:{self.port}"
            ros2 = ["--ros2-namespace", self.namespace] if robot == self.cut else ["--no-ros2"]
            for program, extra in (("robot_guard", ros2), ("robot_agent", [])):
                self.start(
                    "-m",
                    program,
                    str(self.scenario),
                    "--robot",
                    robot,
                    "--mode",
                    "client",
                    "--connect",
                    base if robot == self.cut else hub_link,
                    *self._flags(),
                    *extra,
                    *(["--speed", str(self.speed)] if program == "robot_guard" else []),
                    prefix=hosts.exec_prefix(hosts.hosts[j]),
                )
        self.start(
            "-m",
            "sim",
            str(self.scenario),
            "--speed",
            str(self.speed),
            "--start-when-alive",
            "--cmd-timeout",
            str(self.cmd_timeout),
            *self._hub_local(),
            prefix=hub,
        )
        return probe

    def arm(self, session: zenoh.Session, timeout: float = 60.0) -> None:
        """``fleet go`` for every robot through ``session``, until each guard confirms."""
        deadline = time.monotonic() + timeout
        while True:
            outcome = send(session, self.fleet, make_estop(False, self.robots), timeout=2.0)
            if not outcome.unconfirmed():
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"guards not armed: {', '.join(outcome.unconfirmed())}")

    def set_link(self, up: bool) -> None:
        """Cut (``up=False``) or restore the cut robot's link to the hub."""
        self.hosts.set_link(self.cut_index, up=up)


class _Observer:
    """One robot as the observer sees it: its token's changes, its commands, its pose in the
    truth; each with the monotonic time of arrival."""

    def __init__(self, session: zenoh.Session, fleet: str, robot: str) -> None:
        self._lock = threading.Lock()
        self.tokens: list[tuple[float, bool]] = []
        self.commands: list[float] = []  # arrivals of commands for a frame (frame_seq >= 0)
        self.poses: list[tuple[float, float, float]] = []  # (stamp, x, y)
        frames = msgspec.msgpack.Decoder(Frame)
        cmds = msgspec.msgpack.Decoder(Command)

        def on_alive(s: zenoh.Sample) -> None:
            with self._lock:
                self.tokens.append((time.monotonic(), s.kind == zenoh.SampleKind.PUT))

        def on_cmd(s: zenoh.Sample) -> None:
            if cmds.decode(s.payload.to_bytes()).frame_seq >= 0:
                with self._lock:
                    self.commands.append(time.monotonic())

        def on_truth(s: zenoh.Sample) -> None:
            f = frames.decode(s.payload.to_bytes())
            body = next(b for b in f.bodies if b.id == robot)
            with self._lock:
                self.poses.append((f.stamp, body.x, body.y))

        self._subs = [
            session.liveliness().declare_subscriber(keys.alive(fleet, robot), on_alive),
            session.declare_subscriber(keys.cmd(fleet, robot), on_cmd),
            session.declare_subscriber(keys.truth(fleet), on_truth),
        ]

    def token_after(self, since: float, alive: bool) -> float | None:
        with self._lock:
            return next((t for t, a in self.tokens if t > since and a is alive), None)

    def command_after(self, since: float) -> float | None:
        with self._lock:
            return next((t for t in self.commands if t > since), None)

    def sim_time(self) -> float:
        with self._lock:
            return self.poses[-1][0] if self.poses else -1.0

    def last_move(self, since: float) -> float:
        """The sim time of the robot's last movement after sim time ``since``, or ``since``."""
        with self._lock:
            poses = [p for p in self.poses if p[0] >= since]
        moved = [b[0] for a, b in itertools.pairwise(poses) if a[1:] != b[1:]]
        return max(moved, default=since)


def _zero_after(output: str, epoch: float) -> float | None:
    """The wall time of the first zero cmd_vel the probe heard after ``epoch``."""
    zeros = [m["t"] for m in twists(output) if m["t"] > epoch and m["v"] == m["w"] == 0.0]
    return min(zeros, default=None)


def _cycle(rig: CutLink, seen: _Observer, probe: Started, settle: float) -> dict[str, float]:
    """Cut the link, wait for the robot to stop, restore it, wait for the team to settle."""
    sim_at, asked = seen.sim_time(), time.monotonic()
    rig.set_link(up=False)
    # From when ``ip link set`` returned: the link is down by then. Its own start-up (a fork
    # and exec, and the kernel's RTNL lock) is not the fleet's time, and is given apart.
    cut_epoch, cut_at = time.time(), time.monotonic()
    gone = wait_for_value(lambda: seen.token_after(cut_at, alive=False), 60.0, "token to go")
    zero = wait_for_value(lambda: _zero_after(probe.output(), cut_epoch), 60.0, "a zero")
    wait_until(lambda: seen.sim_time() > sim_at + rig.cmd_timeout + 2.0, 60.0, "2 s more")
    standstill = seen.last_move(sim_at) - sim_at
    asked_up = time.monotonic()
    rig.set_link(up=True)
    up_at = time.monotonic()
    back = wait_for_value(lambda: seen.token_after(up_at, alive=True), 60.0, "the token back")
    command = wait_for_value(lambda: seen.command_after(up_at), 60.0, "commands back")
    resumed = seen.sim_time()
    wait_until(lambda: seen.sim_time() > resumed + settle, 60.0, f"{settle:g} s of sim time")
    return {
        "token_gone_s": round(gone - cut_at, 3),
        "zero_at_base_s": round(zero - cut_epoch, 3),
        "standstill_sim_s": round(standstill, 3),
        "token_back_s": round(back - up_at, 3),
        "commands_back_s": round(command - up_at, 3),
        "cut_command_s": round(cut_at - asked, 3),
        "up_command_s": round(up_at - asked_up, 3),
    }


def bench_multihost(repeats: int = 3, settle: float = 5.0) -> dict[str, object]:
    """Cut and restore the cut robot's link ``repeats`` times; the figures (see module doc)."""
    why = unavailable()
    if why is not None:
        raise UnavailableError(f"needs Linux network namespaces (root and iproute2): {why}")
    robots = [f"r{k}" for k in range(1, 6)]
    duration = 10.0 + (settle + 6.0) * repeats + 60.0  # sim s; the run is ended before
    runs = []
    with tempfile.TemporaryDirectory() as tmp, Hosts(len(robots)) as hosts, Children() as kids:
        path = Path(tmp) / "multihost.toml"
        path.write_text(team_scenario(len(robots), duration))
        rig = CutLink(hosts, kids.start, path, robots, f"benchnet{os.getpid()}")
        rig.start_router()
        with open_when_up(rig.observer_config()) as session:
            seen = _Observer(session, rig.fleet, rig.cut)
            probe = rig.start_fleet()
            rig.arm(session)
            wait_until(lambda: seen.sim_time() >= 10.0, 120.0, "10 s of sim time")
            runs = [_cycle(rig, seen, probe, settle) for _ in range(repeats)]
    return {
        "repeats": repeats,
        "lease_s": LEASE,
        "cmd_timeout_sim_s": CMD_TIMEOUT,
        "speed": SPEED,
        "median": {name: round(statistics.median(r[name] for r in runs), 3) for name in runs[0]},
        "runs": runs,
    }
