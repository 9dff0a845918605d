"""``fleet stop`` / ``fleet go`` against real guards on loopback: each targeted guard confirms,
one line per robot, exit 0; a robot whose guard does not answer is named, exit 1."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import msgspec
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import Command, GuardState
from tests.conftest import ROOT, Spawn, wait_until

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # robots r1..r4; guards for r1, r2 here
START = 60.0


def fleet(router: str, name: str, *args: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "fleet", *args, "--connect", router, "--fleet", name]
    return subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=ROOT, check=False)


def states(bus: zenoh.Session, name: str) -> dict[str, GuardState]:
    decoder = msgspec.msgpack.Decoder(GuardState)
    found = {}
    for reply in bus.get(keys.all_guards(name), timeout=0.5):
        if reply.ok is not None:
            state = decoder.decode(reply.ok.payload.to_bytes())
            found[state.robot] = state
    return found


def test_stop_and_go_are_confirmed_by_each_guard(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str
) -> None:
    for robot in ("r1", "r2"):
        spawn(["-m", "robot_guard", str(PAIR), "--robot", robot, *child_args(router, fleet_name)])
    wait_until(lambda: len(states(bus, fleet_name)) == 2, START, "both guards")

    go = fleet(router, fleet_name, "go")
    assert go.returncode == 0, go.stdout + go.stderr
    assert go.stdout.splitlines() == [
        "r1: armed (guard: no_agent, 'go')",
        "r2: armed (guard: no_agent, 'go')",
    ]
    assert "the team is unknown" in go.stderr
    assert all(s.armed for s in states(bus, fleet_name).values())

    stop = fleet(router, fleet_name, "stop", "--robot", "r2", "--why", "hands off")
    assert stop.returncode == 0, stop.stdout + stop.stderr
    assert stop.stdout.splitlines() == ["r2: stopped (guard: estopped, 'hands off')"]
    now = states(bus, fleet_name)
    assert (now["r1"].armed, now["r2"].armed, now["r2"].why) == (True, False, "hands off")

    missing = fleet(router, fleet_name, "go", "--robot", "r2", "--robot", "r9")
    assert missing.returncode == 1
    assert missing.stdout.splitlines() == [
        "r2: armed (guard: no_agent, 'go')",
        "r9: NOT armed: its guard did not answer (frozen, cut off or not running)",
        "not confirmed: r9",
    ]
    outside = fleet(router, fleet_name, "go", "--robot", "r9", "--team", str(PAIR))
    assert outside.returncode == 1
    assert outside.stdout.splitlines()[0] == (
        "r9: NOT armed: not in the team (r1, r2, r3, r4, from the fleet file)"
    )


def test_with_no_fleet_of_that_name_it_says_so_and_fails(router: str, fleet_name: str) -> None:
    stop = fleet(router, fleet_name, "stop")
    assert stop.returncode == 1
    assert stop.stdout.splitlines() == [
        f"no fleet {fleet_name!r} heard at {router}: no guard, no mocap frame; nothing confirmed "
        "(check --fleet and --connect)"
    ]
    named = fleet(router, fleet_name, "go", "--robot", "r1", "--timeout", "0.3")
    assert named.returncode == 1
    assert named.stdout.splitlines()[0].startswith(f"no fleet {fleet_name!r} heard")


def test_a_bad_robot_id_is_a_usage_error(router: str, fleet_name: str) -> None:
    bad = fleet(router, fleet_name, "stop", "--robot", "r/1")
    assert bad.returncode == 2
    assert "robot id 'r/1'" in bad.stderr


def test_a_stop_that_a_frozen_guard_missed_holds_it_when_it_resumes(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str
) -> None:
    """The lab's finding: r2's guard frozen (SIGSTOP) during fleet stop. The stop names r2 as
    unconfirmed but latched, exits 1; resumed, r2's guard zeroes at once (the deadman), learns
    the stop from the latch, and its base never drives again, its agent commanding all along."""
    guards = {
        robot: spawn(
            ["-m", "robot_guard", str(PAIR), "--robot", robot, *child_args(router, fleet_name)]
        )
        for robot in ("r1", "r2")
    }
    wait_until(lambda: len(states(bus, fleet_name)) == 2, START, "both guards")
    bases: list[tuple[float, Command]] = []
    decoder = msgspec.msgpack.Decoder(Command)

    def on_base(sample: zenoh.Sample) -> None:
        bases.append((time.monotonic(), decoder.decode(sample.payload.to_bytes())))

    tokens = [bus.liveliness().declare_token(keys.alive(fleet_name, r)) for r in ("r1", "r2")]
    done = threading.Event()

    def agent() -> None:  # r2's agent: a command every 20 ms, all along
        k = 0
        while not done.wait(0.02):
            k += 1
            command = Command(seq=k, stamp=k * 0.02, frame_seq=k, v=0.1, w=0.0)
            bus.put(keys.cmd(fleet_name, "r2"), msgspec.msgpack.encode(command))

    driver = threading.Thread(target=agent, daemon=True)
    try:
        with bus.declare_subscriber(keys.base(fleet_name, "r2"), on_base):
            driver.start()
            assert fleet(router, fleet_name, "go", "--timeout", "10").returncode == 0
            wait_until(lambda: any(c.v > 0 for _, c in bases), 10.0, "r2 driving")
            os.kill(guards["r2"].pid, signal.SIGSTOP)
            try:
                stop = fleet(router, fleet_name, "stop", "--team", str(PAIR), "--why", "freeze")
            finally:
                # The guard stamps each base command with the wall time it sent it; one sent
                # before the freeze may still sit in its Zenoh queue and arrive after this.
                resumed = time.time()
                os.kill(guards["r2"].pid, signal.SIGCONT)
            assert stop.returncode == 1, stop.stdout
            lines = stop.stdout.splitlines()
            assert lines[0] == "r1: stopped (guard: estopped, 'freeze')"
            assert lines[1] == (
                "r2: NOT stopped: its guard did not answer (frozen, cut off or not running); "
                "the latch holds the stop: it stays stopped when its guard is back"
            )
            wait_until(
                lambda: (
                    states(bus, fleet_name).get("r2", GuardState(robot="r2", armed=True)).zero
                    == "estopped"
                ),
                10.0,
                "r2's guard e-stopped from the latch",
            )
            time.sleep(1.0)  # its agent goes on commanding: nothing may drive
    finally:
        done.set()
        driver.join(5.0)
        for token in tokens:
            token.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stubs
    after = [c for _, c in bases if c.sent >= resumed]
    assert after, "r2's base heard nothing after the resume"
    assert [c for c in after if c.v != 0.0 or c.w != 0.0] == []
    assert states(bus, fleet_name)["r2"].why == "freeze"
