"""fleet stop / fleet go without a network: what counts as confirmed, the lines printed, and
the fast entry that spares an e-stop the 2 s of numpy/rerun imports."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
from collections.abc import Iterator

import msgspec

from fleet.wire import keys
from fleet.wire.messages import EStop, GuardState, Latch, ZeroReason
from lab.live.estop import MAX_ROUND, Outcome, applied, make_estop, send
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
        "r3: NOT armed: its guard did not answer (frozen, cut off or not running)",
        "not confirmed: r2, r3",
    ]
    assert outcome.notes() == [
        "the team is unknown (no --team, no mocap frame heard): only the guards heard were "
        "asked; a robot whose guard was not heard at all is not named"
    ]


TEAM = ("r1", "r2", "r3")


def test_a_robot_outside_the_team_is_named_as_such_and_fails() -> None:
    stop = EStop(seq=5, stamp=0.0, engaged=True, robots=["r1", "r9"])
    states = {"r1": _state("r1", False, 5, "estopped")}
    outcome = Outcome(stop, states, ["r1"], team=TEAM, team_from="the fleet file")
    assert not outcome.ok()
    assert outcome.unconfirmed() == ["r9"]
    assert outcome.lines() == [
        "r1: stopped (guard: estopped, 'w')",
        "r9: NOT stopped: not in the team (r1, r2, r3, from the fleet file)",
        "not confirmed: r9",
    ]


def test_a_silent_guard_is_named_with_what_the_latch_holds() -> None:
    stop = EStop(seq=5, stamp=0.0, engaged=True)
    states = {"r1": _state("r1", False, 5, "estopped")}
    held = Latch(fleet="f", stops=[stop])
    for latch, tail in (
        (held, "the latch holds the stop: it stays stopped when its guard is back"),
        (None, "no latch holder heard (fleet router): nothing holds the stop for it"),
        (Latch(fleet="f"), "the latch holder does not hold this stop yet"),
    ):
        outcome = Outcome(stop, states, ["r1", "r2"], team=("r1", "r2"), latch=latch)
        assert outcome.lines()[1:] == [
            f"r2: NOT stopped: its guard did not answer (frozen, cut off or not running); {tail}",
            "not confirmed: r2",
        ]


def test_a_stop_for_some_robots_confirmed_by_all_is_ok_and_says_how_each_guard_is() -> None:
    go = EStop(seq=5, stamp=0.0, engaged=False, robots=["r1", "r2"])
    states = {"r1": _state("r1", True, 5), "r2": _state("r2", True, 6, "timeout")}
    outcome = Outcome(go, states, ["r1", "r2"], team=TEAM, team_from="the fleet file")
    assert outcome.ok()
    assert outcome.lines() == ["r1: armed (guard: driving, 'w')", "r2: armed (guard: timeout, 'w')"]
    assert outcome.notes() == []  # the team is known


def test_a_silent_guard_is_held_only_by_a_latched_stop_that_names_it() -> None:
    """The latch holds a stop naming r2 (and one older for every robot): r2 is held, r3 not."""
    stop = EStop(seq=5, stamp=0.0, engaged=True, robots=["r2", "r3"])
    held = Latch(
        fleet="f",
        stops=[
            EStop(seq=1, stamp=0.0, engaged=True),
            EStop(seq=5, stamp=0.0, engaged=True, robots=["r2"]),
        ],
    )
    outcome = Outcome(stop, {}, ["r2", "r3"], team=TEAM, latch=held)
    assert outcome.latched("r2")
    assert not outcome.latched("r3")
    assert outcome.lines()[:2] == [
        "r2: NOT stopped: its guard did not answer (frozen, cut off or not running); the latch "
        "holds the stop: it stays stopped when its guard is back",
        "r3: NOT stopped: its guard did not answer (frozen, cut off or not running); the latch "
        "holder does not hold this stop yet",
    ]


def test_no_guard_answering_a_fleet_heard_is_its_own_line() -> None:
    outcome = Outcome(EStop(seq=5, stamp=0.0, engaged=True), {}, [], heard=True)
    assert not outcome.ok()
    assert outcome.lines() == [
        "no guard answered at all: nothing confirmed (is any robot-guard running?)"
    ]


def test_nothing_heard_without_an_endpoint_names_the_router() -> None:
    outcome = Outcome(EStop(seq=5, stamp=0.0, engaged=True), {}, [], heard=False, fleet="lab")
    assert outcome.lines()[0].startswith("no fleet 'lab' heard at the router: ")


def test_nothing_of_the_fleet_heard_is_its_own_line() -> None:
    outcome = Outcome(
        EStop(seq=5, stamp=0.0, engaged=True), {}, [], heard=False, fleet="lab", where="tcp/x:1"
    )
    assert not outcome.ok()
    assert outcome.lines() == [
        "no fleet 'lab' heard at tcp/x:1: no guard, no mocap frame; nothing confirmed "
        "(check --fleet and --connect)"
    ]


def test_fleet_stop_does_not_import_the_rest_of_fleet() -> None:
    code = (
        "import sys\nfrom lab.entry import cli\n"
        "code = cli(['stop', '--connect', 'tcp/127.0.0.1:1', '--timeout', '0.2'])\n"
        "import json\n"
        "print(json.dumps([code, [m for m in ('numpy', 'rerun', 'matplotlib', 'lab.cli') "
        "if m in sys.modules]]))"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert json.loads(run.stdout.splitlines()[-1]) == [1, []]
    # a client of the router it was pointed at: nothing listens there, so nothing is reached
    assert "cannot reach the router at tcp/127.0.0.1:1" in run.stderr, run.stdout + run.stderr


class _Reply:
    def __init__(self, key: str, payload: bytes = b"") -> None:
        self.ok = self
        self.key_expr = key
        self.payload = self
        self._bytes = payload

    def to_bytes(self) -> bytes:
        return self._bytes


class _SlowFleet:
    """A session to a fleet of guards r1 and r2, where r2's token and subscriber reach a
    just-opened session one round late (a loaded machine): each guard applies an e-stop put
    only once the session knows of it."""

    def __init__(self, fleet: str) -> None:
        self.fleet = fleet
        self.round = 0
        self.applied: dict[str, EStop] = {}

    def known(self) -> list[str]:
        return ["r1"] if self.round <= 1 else ["r1", "r2"]

    @contextlib.contextmanager
    def declare_publisher(self, key: str, encoding: object) -> Iterator[_SlowFleet]:
        yield self

    @contextlib.contextmanager
    def declare_subscriber(self, key: str, handler: object) -> Iterator[None]:
        yield None  # no frames, no latch

    def put(self, payload: bytes) -> None:
        self.round += 1
        estop = msgspec.msgpack.decode(payload, type=EStop)
        for robot in self.known():
            self.applied[robot] = estop

    def liveliness(self) -> _SlowFleet:
        return self

    def get(self, key: str, timeout: float) -> list[_Reply]:
        if key == keys.all_guards(self.fleet) and not any(self.applied.values()):
            return []
        out = []
        for robot in self.known():
            guard_key = keys.guard(self.fleet, robot)
            e = self.applied.get(robot)
            state = GuardState(
                robot=robot, armed=e is not None and not e.engaged, estop_seq=e.seq if e else -1
            )
            out.append(_Reply(guard_key, msgspec.msgpack.encode(state)))
        return out


def test_a_go_to_every_robot_waits_for_the_guards_a_fresh_session_hears_late() -> None:
    """Every guard heard of in the first round confirmed is not yet the fleet: r2's guard,
    heard from one round later, must be armed too before fleet go says it is done."""
    session = _SlowFleet("f")
    outcome = send(session, "f", make_estop(False, ()), timeout=5.0)  # type: ignore[arg-type]
    assert outcome.targets == ["r1", "r2"]
    assert outcome.confirmed() == ["r1", "r2"]
    assert sorted(session.applied) == ["r1", "r2"]


class _SlowReplies(_SlowFleet):
    """Both guards known at once, but their replies take 0.35 s: a query that waits less drops
    them (a loaded machine, a slow link). Records each query's timeout."""

    def __init__(self, fleet: str) -> None:
        super().__init__(fleet)
        self.round = 2  # r1 and r2 known from the start
        self.timeouts: list[float] = []

    def put(self, payload: bytes) -> None:
        estop = msgspec.msgpack.decode(payload, type=EStop)
        for robot in self.known():
            self.applied[robot] = estop

    def get(self, key: str, timeout: float) -> list[_Reply]:
        self.timeouts.append(timeout)
        return super().get(key, timeout) if timeout >= 0.35 else []


def test_queries_that_hear_nothing_wait_longer_the_next_round() -> None:
    session = _SlowReplies("f")
    outcome = send(session, "f", make_estop(True, ()), timeout=30.0)  # type: ignore[arg-type]
    assert outcome.confirmed() == ["r1", "r2"]
    assert session.timeouts[:6] == [0.1, 0.1, 0.2, 0.2, 0.4, 0.4]  # token and state queries
    assert max(session.timeouts) <= MAX_ROUND


class _LateFleet(_SlowFleet):
    """Guards r1 and r2 that a just-opened session hears of only from the 6th round on."""

    def known(self) -> list[str]:
        return [] if self.round <= 5 else ["r1", "r2"]


def test_rounds_that_hear_no_guard_do_not_end_the_wait() -> None:
    """Hearing nothing for three rounds is a session that does not know the guards yet, not a
    fleet without guards: fleet go waits for them until its timeout."""
    session = _LateFleet("f")
    outcome = send(session, "f", make_estop(False, ()), timeout=30.0)  # type: ignore[arg-type]
    assert outcome.confirmed() == ["r1", "r2"]


def test_with_the_team_known_every_robot_of_it_must_answer() -> None:
    """r3 is in the fleet file but its guard is never heard: the go is not done, and says so."""
    session = _SlowReplies("f")
    estop = make_estop(False, ())
    team = ("r1", "r2", "r3")
    outcome = send(session, "f", estop, timeout=1.0, team=team)  # type: ignore[arg-type]
    assert outcome.targets == ["r1", "r2", "r3"]
    assert (outcome.confirmed(), outcome.unconfirmed()) == (["r1", "r2"], ["r3"])
    assert not outcome.ok()
