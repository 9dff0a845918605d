"""``fleet up --agents-per-process 3``: five robots' agents in two processes (r1-r3, r4-r5), and
their guards likewise. ``kill -9`` of the host of r1, r2 and r3 takes all three out of the
bridge's active set at once, their guards (in a host of their own) zero each of their bases,
and r4 and r5 carry on; ``fleet up`` names the process that died.

On loopback, on a port of its own; the test ends only what it started, by process id, and
every wait is on a condition with a bound for hanging. Nothing here is timed."""

from __future__ import annotations

import contextlib
import signal
import threading
from pathlib import Path

import msgspec
import psutil  # type: ignore[import-untyped]  # pulled in by rerun-sdk; no stubs installed
import zenoh

from fleet.node.zsession import zenoh_config
from fleet.wire import keys
from fleet.wire.messages import Command, Frame
from tests.live.procs import ROOT, Processes, free_port, unique_fleet, wait_for

SCENARIO = ROOT / "deploy" / "scenarios" / "paper-test1.toml"
ROBOTS = [f"r{k}" for k in range(1, 6)]
KILLED = ["r1", "r2", "r3"]
CHILDREN = 8  # router, recorder, bridge, 2 agent hosts, 2 guard hosts, sim
BOUND = 60.0  # s, for anything to happen before the test gives up


def test_killing_a_host_takes_all_its_robots_out_and_their_guards_zero_them(
    procs: Processes, tmp_path: Path
) -> None:
    fleet = unique_fleet("host")
    scenario = tmp_path / "long.toml"
    scenario.write_text(SCENARIO.read_text().replace("duration = 60.0", "duration = 600.0"))
    listen = f"tcp/127.0.0.1:{free_port()}"
    up = procs.start(
        "-m", "fleet", "up", str(scenario), "--out", str(tmp_path / "out"), "--listen", listen,
        "--fleet", fleet, "--agents-per-process", "3",
    )  # fmt: skip
    wait_for(lambda: "agents, 600 s of sim time" in up.output(), BOUND, "the run to start")
    wait_for(lambda: len(up.tree()) == CHILDREN, BOUND, f"its {CHILDREN} children")
    hosts = [p for p in up.tree() if p.cmdline()[1:3] == ["-m", "robot_agent"]]
    assert len(hosts) == 2, [p.cmdline() for p in hosts]
    host = next(p for p in hosts if "r1" in p.cmdline())
    assert [host.cmdline()[k + 1] for k, a in enumerate(host.cmdline()) if a == "--robot"] == KILLED

    lock = threading.Lock()
    active: list[list[str] | None] = []
    bases: dict[str, list[tuple[float, float]]] = {r: [] for r in ROBOTS}
    frames = msgspec.msgpack.Decoder(Frame)
    commands = msgspec.msgpack.Decoder(Command)

    def on_frame(sample: zenoh.Sample) -> None:
        with lock:
            active.append(frames.decode(sample.payload.to_bytes()).active)

    def on_base(sample: zenoh.Sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        command = commands.decode(sample.payload.to_bytes())
        with lock:
            if robot in bases:
                bases[robot].append((command.v, command.w))

    def newest() -> list[str] | None:
        with lock:
            return active[-1] if active else None

    config = zenoh_config(mode="client", connect=[listen], multicast_scouting=False)
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(zenoh.open(config))
        stack.enter_context(session.declare_subscriber(keys.frame(fleet), on_frame))
        for r in ROBOTS:
            stack.enter_context(session.declare_subscriber(keys.base(fleet, r), on_base))
        wait_for(lambda: newest() == ROBOTS, BOUND, "every robot active")
        wait_for(
            lambda: all(any(v != 0.0 for v, _ in bases[r]) for r in ROBOTS), BOUND, "all drive"
        )
        with lock:
            before = {r: len(bases[r]) for r in ROBOTS}
        host.send_signal(signal.SIGKILL)
        wait_for(lambda: newest() == ["r4", "r5"], BOUND, "r1-r3 out of the active set")
        with lock:
            seen = len(active)
        wait_for(lambda: len(active) > seen + 50, BOUND, "a second of frames more")
        with lock:
            after_kill = list(active[seen:])
            outputs = {r: list(bases[r][before[r] :]) for r in ROBOTS}
        assert all(a == ["r4", "r5"] for a in after_kill), "a killed robot came back"
        for r in KILLED:  # each guard: a zero, and from its first zero on only zeros
            first = outputs[r].index((0.0, 0.0))
            assert set(outputs[r][first:]) == {(0.0, 0.0)}, r
        for r in ("r4", "r5"):  # the others still drive
            assert any(v != 0.0 for v, _ in outputs[r][-20:]), r
    said = "agent r1,r2,r3 exited with status -9; the others carry on"
    wait_for(lambda: said in up.output(), BOUND, "the host's death reported")
    with contextlib.suppress(psutil.Error):
        assert not host.is_running() or host.status() == psutil.STATUS_ZOMBIE
    up.signal(signal.SIGINT)
    assert up.proc.wait(BOUND) == 130, up.output()
