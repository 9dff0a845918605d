"""fleet stop / fleet go without a network: what counts as confirmed, the lines printed, and
the fast entry that spares an e-stop the 2 s of numpy/rerun imports."""

from __future__ import annotations

import json
import subprocess
import sys

from fleet.live.estop import Outcome, applied, make_estop
from fleet.wire.messages import EStop, GuardState, ZeroReason
from tests.conftest import ROOT


def _state(robot: str, armed: bool, seq: int, zero: ZeroReason = "") -> GuardState:
    return GuardState(robot=robot, armed=armed, estop_seq=seq, why="w", zero=zero)


def test_the_seq_is_the_wall_clock_in_ns() -> None:
    e = make_estop(True, ["r1"], "why", wall_ns=lambda: 1_700_000_000_123_456_789)
    assert (e.seq, e.engaged, e.robots, e.why) == (1_700_000_000_123_456_789, True, ["r1"], "why")
    assert e.stamp == e.sent == 1_700_000_000.1234567


def test_a_guard_confirms_with_a_seq_at_least_this_and_the_matching_armed() -> None:
    stop = EStop(seq=100, stamp=0.0, engaged=True)
    assert applied(_state("r1", armed=False, seq=100), stop)
    assert applied(_state("r1", armed=False, seq=101), stop)  # a newer stop holds it too
    assert not applied(_state("r1", armed=False, seq=99), stop)
    assert not applied(_state("r1", armed=True, seq=101), stop)  # a newer go overrode it


def test_the_lines_name_each_robot_and_what_is_missing() -> None:
    go = EStop(seq=5, stamp=0.0, engaged=False, robots=["r1", "r2", "r3"])
    states = {"r1": _state("r1", True, 5, "timeout"), "r2": _state("r2", False, 4, "estopped")}
    outcome = Outcome(go, states, ["r1", "r2", "r3"])
    assert outcome.confirmed() == ["r1"]
    assert outcome.unconfirmed() == ["r2", "r3"]
    assert outcome.lines() == [
        "r1: armed (guard: timeout, 'w')",
        "r2: NOT armed: guard says armed=False, e-stop seq 4 < 5",
        "r3: no answer from its guard",
        "not confirmed: r2, r3",
    ]


def test_fleet_stop_does_not_import_the_rest_of_fleet() -> None:
    code = (
        "import sys\nfrom fleet.entry import cli\n"
        "code = cli(['stop', '--connect', 'tcp/127.0.0.1:1', '--timeout', '0.2'])\n"
        "import json\n"
        "print(json.dumps([code, [m for m in ('numpy', 'rerun', 'matplotlib', 'fleet.cli') "
        "if m in sys.modules]]))"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert json.loads(run.stdout.splitlines()[-1]) == [1, []]
    assert "no guard answered at all" in run.stdout
