"""``fleet stop`` / ``fleet go`` against real guards on loopback: each targeted guard confirms,
one line per robot, exit 0; a robot whose guard does not answer is named, exit 1."""

from __future__ import annotations

import subprocess
import sys

import msgspec
import zenoh

from fleet.wire import keys
from fleet.wire.messages import GuardState
from fleet.wire.zsession import child_args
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
    assert sorted(go.stdout.splitlines()) == [
        "r1: armed (guard: no_agent, 'go')",
        "r2: armed (guard: no_agent, 'go')",
    ]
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
        "r9: no answer from its guard",
        "not confirmed: r9",
    ]


def test_with_no_guard_it_says_so_and_fails(router: str, fleet_name: str) -> None:
    stop = fleet(router, fleet_name, "stop")
    assert stop.returncode == 1
    assert stop.stdout.splitlines() == [
        "no guard answered at all: nothing confirmed (is any robot-guard running?)"
    ]
    named = fleet(router, fleet_name, "go", "--robot", "r1", "--timeout", "0.3")
    assert named.returncode == 1
    assert named.stdout.splitlines() == [
        "r1: no answer from its guard",
        "no guard answered at all: nothing confirmed (is any robot-guard running?)",
    ]


def test_a_bad_robot_id_is_a_usage_error(router: str, fleet_name: str) -> None:
    bad = fleet(router, fleet_name, "stop", "--robot", "r/1")
    assert bad.returncode == 2
    assert "robot id 'r/1'" in bad.stderr
