"""The test helpers end a ``fleet up``'s whole tree by process id, even after it was killed.

``fleet up`` starts each child in a session of its own, so killing ``fleet up`` (or its process
group) leaves them running, orphaned; :class:`tests.live.procs.Process` remembers the
descendants it has seen and its cleanup ends them by pid.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

from tests.live.procs import ROOT, Process, Processes, ended, free_port, pids_with, unique_fleet
from tests.live.procs import wait_for as wait_until

SCENARIO = ROOT / "deploy" / "scenarios" / "paper-test1.toml"
CHILDREN = 14  # router, recorder, bridge, 5 agents, 5 guards, sim
BOUND = 60.0  # s, a bound for hanging


def _start(procs: Processes, tmp_path: Path, fleet: str) -> Process:
    scenario = tmp_path / "long.toml"
    scenario.write_text(SCENARIO.read_text().replace("duration = 60.0", "duration = 600.0"))
    up = procs.start(
        "-m",
        "fleet",
        "up",
        str(scenario),
        "--out",
        str(tmp_path / "out"),
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
        "--fleet",
        fleet,
    )
    wait_until(lambda: "agents, 600 s of sim time" in up.output(), BOUND, "the run to start")
    wait_until(lambda: len(up.tree()) == CHILDREN, BOUND, f"its {CHILDREN} children")
    return up


def test_a_sigkilled_fleet_up_leaves_orphans_that_its_cleanup_ends(
    procs: Processes, tmp_path: Path
) -> None:
    fleet = unique_fleet("orphans")
    up = _start(procs, tmp_path, fleet)
    tree = up.tree()
    assert all(os.getpgid(p.pid) == p.pid != up.pid for p in tree)  # each its own group
    os.kill(up.pid, signal.SIGKILL)  # as a crash would: fleet up cannot stop its children
    assert up.proc.wait(BOUND) == -signal.SIGKILL
    assert all(not ended(p) for p in tree)  # orphaned, still running
    assert all(p.ppid() != up.pid for p in tree)
    up.stop()  # the cleanup the procs fixture runs for each process it started
    wait_until(lambda: all(ended(p) for p in tree), BOUND, "every descendant to end")
    assert pids_with(fleet) == []


def test_killing_fleet_up_through_the_helper_ends_its_tree(
    procs: Processes, tmp_path: Path
) -> None:
    fleet = unique_fleet("killtree")
    up = _start(procs, tmp_path, fleet)
    tree = up.tree()
    assert len(tree) == CHILDREN
    assert up.kill() == -signal.SIGKILL
    assert all(ended(p) for p in tree)  # kill() waits for them
    assert pids_with(fleet) == []
