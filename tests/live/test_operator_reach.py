"""The operator's tools reach only the fleet they were pointed at.

A guard of the test's own fleet runs as a guard started by hand would: a peer with Zenoh's
multicast scouting on (its links bound to loopback only). ``fleet go``, ``fleet stop`` and
``fleet status`` pointed at a port where nothing listens must not find it by multicast and
arm, stop or show it: before, a peer with multicast scouting did, and exited 0. Pointed at the
router, they reach it (the same guard, so the test can fail both ways).
"""

from __future__ import annotations

import subprocess
import sys

import zenoh

from fleet.node import dryrun
from lab.bench.transport import free_port
from tests.conftest import ROOT, Spawn, wait_until
from tests.live.test_estop import PAIR, START, states


def _fleet(*args: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "fleet", *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=ROOT, check=False)


def test_stop_go_and_status_pointed_at_a_dead_port_find_no_fleet_by_multicast(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str
) -> None:
    # Scouting stays on (no --no-multicast-scouting): what makes the guard findable.
    guard_flags = ["--mode", "peer", "--connect", router, "--listen", "tcp/127.0.0.1:0"]
    guard_argv = [str(PAIR), "--robot", "r1", *guard_flags, "--fleet", fleet_name]
    line = subprocess.run(
        [sys.executable, "-m", "robot_guard", *guard_argv, "--dry-run"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        check=True,
    ).stdout
    assert line.startswith(dryrun.PREFIX), line
    assert "no multicast scouting" not in line, line
    spawn(["-m", "robot_guard", *guard_argv])
    wait_until(lambda: "r1" in states(bus, fleet_name), START, "the guard")

    dead = f"tcp/127.0.0.1:{free_port()}"
    pointed = ["--connect", dead, "--fleet", fleet_name]
    go = _fleet("go", *pointed, "--timeout", "1")
    assert go.returncode == 1, go.stdout + go.stderr
    assert not states(bus, fleet_name)["r1"].armed, go.stdout + go.stderr  # not armed by it
    status = _fleet("status", *pointed, "--wait", "1")
    assert status.returncode != 0, status.stdout + status.stderr
    assert "r1" not in status.stdout, status.stdout

    reached = _fleet("go", "--connect", router, "--fleet", fleet_name)
    assert reached.returncode == 0, reached.stdout + reached.stderr
    assert states(bus, fleet_name)["r1"].armed
    stop = _fleet("stop", *pointed, "--why", "not this fleet", "--timeout", "1")
    assert stop.returncode == 1, stop.stdout + stop.stderr
    after = states(bus, fleet_name)["r1"]
    assert (after.armed, after.why) == (True, "go"), stop.stdout + stop.stderr
