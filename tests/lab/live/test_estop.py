"""fleet stop / fleet go without a network: what counts as confirmed, the lines printed, and
the fast entry that spares an e-stop the 2 s of numpy/rerun imports."""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import msgspec
import pytest
import zenoh

from fleet.node import exits
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, EStop, Frame, GuardState, Latch, ZeroReason, encode
from lab.bench.transport import free_port
from lab.live import estop as estop_module
from lab.live.estop import (
    MAX_ROUND,
    MIN_ROUNDS,
    ROUND,
    SETTLE,
    TIMEOUT,
    Outcome,
    Rounds,
    _Heard,
    add_parser,
    applied,
    make_estop,
    next_wait,
    send,
    targets_of,
    team_of,
)
from lab.live.estop import main as estop_main
from tests.conftest import ROOT

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # robots r1..r4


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


class _TokensOnly(_SlowReplies):
    """Guards r1 and r2 whose tokens answer at once and whose states never do (frozen): the
    tokens are replies, so the queries need not wait longer."""

    def __init__(self, fleet: str) -> None:
        super().__init__(fleet)
        self.tokens = _SlowFleet(fleet)
        self.tokens.round = 2  # both known

    def liveliness(self) -> _SlowFleet:
        return self.tokens

    def get(self, key: str, timeout: float) -> list[_Reply]:
        self.timeouts.append(timeout)
        return []


def test_a_round_that_heard_only_tokens_does_not_wait_longer() -> None:
    session = _TokensOnly("f")
    session.tokens.applied = {"r1": make_estop(True)}  # so its get answers the tokens
    outcome = send(session, "f", make_estop(True), timeout=0.5)  # type: ignore[arg-type]
    assert (outcome.targets, outcome.confirmed()) == (["r1", "r2"], [])
    assert len(session.timeouts) >= 2
    assert set(session.timeouts) == {ROUND}


class _Failed:
    """A reply that is an error (a guard's queryable that failed): no ``ok``."""

    ok = None


class _NoTokens(_SlowReplies):
    """Guards r1 and r2 whose states answer at once, each after an error reply and an answer
    that is no guard state, and that hold no token (an older guard)."""

    def liveliness(self) -> _NoTokens:
        return _Silent()  # type: ignore[return-value]

    def get(self, key: str, timeout: float) -> list[_Reply]:
        self.timeouts.append(timeout)
        bad = _Reply(keys.guard(self.fleet, "r9"), b"\xc1")
        return [_Failed(), bad, *_SlowFleet.get(self, key, timeout)]  # type: ignore[list-item]


class _Silent:
    def get(self, key: str, timeout: float) -> list[_Reply]:
        return []


def test_error_and_undecodable_answers_are_skipped_and_the_rest_read() -> None:
    session = _NoTokens("f")
    outcome = send(session, "f", make_estop(True), timeout=3.0)  # type: ignore[arg-type]
    assert (outcome.targets, outcome.confirmed()) == (["r1", "r2"], ["r1", "r2"])
    assert set(session.timeouts) == {ROUND}  # the states were replies: no longer waits


class _Deaf(_SlowReplies):
    """No guard ever answers; each query takes 10 ms."""

    def get(self, key: str, timeout: float) -> list[_Reply]:
        self.timeouts.append(timeout)
        time.sleep(0.01)
        return []


def test_the_queries_wait_no_longer_than_the_time_left() -> None:
    session = _Deaf("f")
    start = time.monotonic()
    outcome = send(session, "f", make_estop(True), timeout=0.3)  # type: ignore[arg-type]
    took = time.monotonic() - start
    assert (outcome.heard, outcome.targets) == (False, [])
    assert session.timeouts[:4] == [0.1, 0.1, 0.2, 0.2]  # doubled: nothing heard
    assert max(session.timeouts) <= 0.3  # then the time left, never the doubled 0.4
    assert min(session.timeouts[4:]) == ROUND  # a round at least, at the end
    assert 0.3 <= took < 3.0, took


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


# --- the pure parts of a send: the team, the targets, when the guards heard are the fleet ---


def test_the_fleet_file_names_the_team_before_the_frames() -> None:
    assert team_of(("r1", "r2"), ("r3",)) == (("r1", "r2"), "the fleet file")
    assert team_of(None, ("r3",)) == (("r3",), "the bridge's frames")
    assert team_of(None, ()) == ((), "the bridge's frames")  # frames of no robot: a team of none
    assert team_of(None, None) == (None, "")


def test_the_targets_are_the_robots_named_else_the_team_else_the_guards_heard() -> None:
    assert targets_of(["r2", "r1", "r2"], None, ["r5"]) == ["r2", "r1"]  # once each, in order
    assert targets_of(["r2", "r9", "r1"], ("r1", "r2"), ["r5"]) == ["r2", "r1"]
    assert targets_of([], ("r3", "r1"), ["r5"]) == ["r3", "r1"]
    assert targets_of([], (), ["r5"]) == []  # a known team of none is not the guards heard
    assert targets_of([], None, ["r5", "r2", "r5"]) == ["r2", "r5"]


def test_with_the_team_known_a_round_with_targets_is_settled() -> None:
    rounds = Rounds(now=0.0)
    assert not rounds.settled([], team_known=True, now=0.0)
    assert rounds.settled(["r1"], team_known=True, now=0.0)


def test_the_guards_heard_settle_after_min_rounds_and_settle_seconds_unchanged() -> None:
    rounds = Rounds(now=0.0)
    ticks = [0.0, 0.1, 0.2, 0.3, SETTLE - 1e-9, SETTLE]  # the same targets, from round 1 at 0.0
    got = [rounds.settled(["r1"], team_known=False, now=t) for t in ticks]
    assert got == [False, False, False, False, False, True]
    assert rounds.rounds == len(ticks)


def test_new_targets_start_the_settling_again_and_none_never_settle() -> None:
    rounds = Rounds(now=0.0)
    for t in (0.0, 0.1, 0.2):
        rounds.settled(["r1"], team_known=False, now=t)
    assert not rounds.settled(["r1", "r2"], team_known=False, now=0.5)  # r2 heard: from 0.5
    assert (rounds.last, rounds.since) == (["r1", "r2"], 0.5)
    assert not rounds.settled(["r1", "r2"], team_known=False, now=0.5 + SETTLE - 1e-9)
    assert rounds.settled(["r1", "r2"], team_known=False, now=0.5 + SETTLE)
    idle = Rounds(now=0.0)
    assert not any(idle.settled([], team_known=False, now=float(t)) for t in range(MIN_ROUNDS + 9))


def test_min_rounds_are_needed_however_long_the_first_ones_took() -> None:
    rounds = Rounds(now=0.0)
    got = [rounds.settled(["r1"], team_known=False, now=10.0 * t) for t in range(MIN_ROUNDS)]
    assert got == [False] * (MIN_ROUNDS - 1) + [True]


def test_a_round_that_heard_nothing_doubles_the_wait_up_to_max_round_and_the_deadline() -> None:
    assert next_wait(0.2, replied=True, left=5.0) == 0.2
    assert next_wait(0.2, replied=False, left=5.0) == 0.4
    assert next_wait(0.8, replied=False, left=5.0) == MAX_ROUND
    assert next_wait(0.4, replied=False, left=0.3) == 0.3  # no longer than the time left
    assert next_wait(0.4, replied=False, left=0.01) == ROUND  # but a round at least


class _Sample:
    """What the subscriptions read of a zenoh sample: its payload."""

    def __init__(self, payload: bytes) -> None:
        self.payload = _Reply("", payload)


def test_the_team_of_the_frames_is_their_robot_bodies() -> None:
    heard = _Heard()
    heard.on_frame(_Sample(b"\xc1"))  # type: ignore[arg-type]
    assert heard.robots is None  # not a frame: nothing learnt
    bodies = [
        Body(id="r2", kind="robot", x=0.0, y=0.0),
        Body(id="t1", kind="target", x=1.0, y=0.0),
        Body(id="r1", kind="robot", x=0.0, y=1.0),
    ]
    heard.on_frame(_Sample(encode(Frame(seq=1, stamp=0.0, bodies=bodies))))  # type: ignore[arg-type]
    assert heard.robots == ("r2", "r1")
    heard.on_frame(_Sample(encode(Latch(fleet="f"))))  # type: ignore[arg-type]
    assert heard.robots == ("r2", "r1")  # a message of another type is not a frame


def _latch(heard: _Heard) -> Latch | None:
    return heard.latch  # read through a call: mypy keeps no narrowing of it across calls


def test_the_newest_latch_heard_is_kept() -> None:
    heard = _Heard()
    heard.on_latch(_Sample(b"\xc1"))  # type: ignore[arg-type]
    assert _latch(heard) is None
    for seq in (3, 2, 3, 5, 4):
        heard.on_latch(_Sample(encode(Latch(fleet="f", seq=seq, holder=str(seq)))))  # type: ignore[arg-type]
    assert heard.latch is not None
    assert (heard.latch.seq, heard.latch.holder) == (5, "5")
    again = _Heard()
    for holder in ("a", "b"):  # the same seq again: the later one (a restarted holder)
        again.on_latch(_Sample(encode(Latch(fleet="f", seq=1, holder=holder))))  # type: ignore[arg-type]
    assert again.latch is not None
    assert again.latch.holder == "b"
    heard.on_latch(_Sample(encode(Frame(seq=9, stamp=0.0, bodies=[]))))  # type: ignore[arg-type]
    assert heard.latch.seq == 5  # a message of another type is not a latch


def test_a_named_robot_outside_the_team_is_named_once_after_the_targets() -> None:
    stop = EStop(seq=5, stamp=0.0, engaged=True, robots=["r9", "r1", "r9", "r8"])
    outcome = Outcome(stop, {}, ["r1"], team=TEAM, team_from="the fleet file")
    assert outcome.outside() == ["r9", "r8"]
    assert outcome.unconfirmed() == ["r1", "r9", "r8"]
    assert Outcome(stop, {}, ["r1"]).outside() == []  # the team unknown: nobody is outside it


def test_a_confirmed_robot_outside_the_targets_does_not_make_it_ok() -> None:
    stop = EStop(seq=5, stamp=0.0, engaged=True)
    states = {"r1": _state("r1", False, 5), "r2": _state("r2", False, 5)}
    assert Outcome(stop, states, ["r1"]).confirmed() == ["r1"]
    assert Outcome(stop, states, ["r1", "r3"]).unconfirmed() == ["r3"]
    assert not Outcome(stop, states, []).ok()  # nothing to confirm is not a confirmation


def test_the_latch_holds_a_robot_only_for_this_stop_or_a_newer_one_of_the_same_effect() -> None:
    stop = EStop(seq=5, stamp=0.0, engaged=True)

    def held(*stops: EStop) -> bool:
        return Outcome(stop, {}, ["r1"], latch=Latch(fleet="f", stops=list(stops))).latched("r1")

    assert held(EStop(seq=5, stamp=0.0, engaged=True))
    assert held(EStop(seq=6, stamp=0.0, engaged=True, robots=["r1"]))
    assert not held(EStop(seq=4, stamp=0.0, engaged=True))  # an older stop: not this one
    assert not held(EStop(seq=6, stamp=0.0, engaged=False))  # a newer go released it
    assert not held(EStop(seq=6, stamp=0.0, engaged=True, robots=["r2"]))
    assert not Outcome(stop, {}, ["r1"]).latched("r1")  # no latch heard


def test_a_silent_guard_after_a_go_says_nothing_of_the_latch() -> None:
    go = EStop(seq=5, stamp=0.0, engaged=False)
    latch = Latch(fleet="f", stops=[go])
    outcome = Outcome(go, {}, ["r1"], team=("r1",), latch=latch)
    assert outcome.lines() == [
        "r1: NOT armed: its guard did not answer (frozen, cut off or not running)",
        "not confirmed: r1",
    ]


def test_the_default_seq_is_now_in_ns() -> None:
    before = time.time_ns()
    e = make_estop(False)
    assert before <= e.seq <= time.time_ns()
    assert (e.engaged, e.robots, e.why, e.stamp, e.sent) == (
        False,
        [],
        "",
        e.seq / 1e9,
        e.seq / 1e9,
    )


# --- send on a real zenoh session: in-process guards, no process, no network ---


class _Guard:
    """An in-process stand-in of robot-guard's e-stop side, on ``session``: its liveliness
    token and state queryable on ``fleet/F/robots/ID/guard``, and the e-stops it applies
    (those naming it or every robot, newer than the last). ``deaf``: it answers but never
    applies one (a guard that missed the put)."""

    def __init__(
        self, session: zenoh.Session, fleet: str, robot: str, *, deaf: bool = False
    ) -> None:
        self.robot = robot
        self.deaf = deaf
        self.state = GuardState(robot=robot, armed=False, why="guard started")
        self.heard: list[EStop] = []
        self.encodings: list[str] = []
        self._lock = threading.Lock()
        self._stack = contextlib.ExitStack()
        key = keys.guard(fleet, robot)
        self._stack.enter_context(session.liveliness().declare_token(key))
        self._stack.enter_context(session.declare_queryable(key, self._on_query))
        self._stack.enter_context(session.declare_subscriber(keys.estop(fleet), self._on_estop))

    def _on_estop(self, sample: zenoh.Sample) -> None:
        estop = msgspec.msgpack.decode(sample.payload.to_bytes(), type=EStop)
        with self._lock:
            self.heard.append(estop)
            self.encodings.append(str(sample.encoding))
            mine = not estop.robots or self.robot in estop.robots
            if mine and not self.deaf and estop.seq > self.state.estop_seq:
                zero: ZeroReason = "estopped" if estop.engaged else "no_agent"
                self.state = GuardState(
                    robot=self.robot,
                    armed=not estop.engaged,
                    why=estop.why,
                    estop_seq=estop.seq,
                    zero=zero,
                )

    def _on_query(self, query: zenoh.Query) -> None:
        with self._lock:
            state = self.state
        query.reply(str(query.key_expr).replace("*", self.robot), encode(state))

    def close(self) -> None:
        self._stack.close()


@contextlib.contextmanager
def _guards(
    session: zenoh.Session, fleet: str, robots: Sequence[str], deaf: Sequence[str] = ()
) -> Iterator[dict[str, _Guard]]:
    guards = {r: _Guard(session, fleet, r, deaf=r in deaf) for r in robots}
    try:
        yield guards
    finally:
        for guard in guards.values():
            guard.close()


@pytest.fixture
def local() -> Iterator[zenoh.Session]:
    """A Zenoh session of its own: a peer that listens nowhere, connects nowhere and scouts
    nothing, so what it puts, queries and answers stays in this process."""
    config: zenoh.Config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    with zenoh.open(config) as session:
        yield session


def test_a_stop_for_the_team_is_confirmed_by_each_guard_of_it(
    local: zenoh.Session, fleet_name: str
) -> None:
    with _guards(local, fleet_name, ["r1", "r2"]) as guards:
        stop = make_estop(True, (), "hands off")
        start = time.monotonic()
        outcome = send(local, fleet_name, stop, timeout=5.0, team=["r1", "r2"], where="here")
        took = time.monotonic() - start
    assert (outcome.targets, outcome.confirmed(), outcome.ok()) == (
        ["r1", "r2"],
        ["r1", "r2"],
        True,
    )
    assert (outcome.team, outcome.team_from, outcome.heard) == (
        ("r1", "r2"),
        "the fleet file",
        True,
    )
    assert (outcome.fleet, outcome.where, outcome.estop) == (fleet_name, "here", stop)
    assert {r: g.state.why for r, g in guards.items()} == {"r1": "hands off", "r2": "hands off"}
    # done as soon as the team confirmed: the SETTLE s of a team unknown are not waited
    assert took < SETTLE, took
    assert all(g.heard[0] == stop for g in guards.values())  # the message put, as it was made
    assert guards["r1"].encodings[0] == str(zenoh.Encoding(ENCODING))
    assert outcome.lines() == [
        "r1: stopped (guard: estopped, 'hands off')",
        "r2: stopped (guard: estopped, 'hands off')",
    ]


def test_a_guard_that_does_not_apply_the_stop_is_named_when_the_timeout_ends(
    local: zenoh.Session, fleet_name: str
) -> None:
    with _guards(local, fleet_name, ["r1", "r2"], deaf=["r2"]) as guards:
        start = time.monotonic()
        outcome = send(local, fleet_name, make_estop(True), timeout=0.5, team=["r1", "r2"])
        took = time.monotonic() - start
    assert 0.5 <= took < 3.0, took
    assert (outcome.confirmed(), outcome.unconfirmed(), outcome.ok()) == (["r1"], ["r2"], False)
    assert outcome.states["r2"].estop_seq == -1  # it answered, with the state it holds
    assert len(guards["r2"].heard) >= 2  # the stop was put again each round for the guard


def test_with_no_team_the_guards_heard_are_the_targets(
    local: zenoh.Session, fleet_name: str
) -> None:
    with _guards(local, fleet_name, ["r2", "r1"]):
        outcome = send(local, fleet_name, make_estop(False), timeout=5.0)
    assert (outcome.targets, outcome.confirmed(), outcome.team) == (
        ["r1", "r2"],
        ["r1", "r2"],
        None,
    )
    assert outcome.team_from == ""


def test_with_a_frame_heard_its_robots_are_the_team(local: zenoh.Session, fleet_name: str) -> None:
    """The bridge's frame names r1 and r3: r3's guard is silent, so the go is not done."""
    frame = Frame(
        seq=1,
        stamp=0.0,
        bodies=[Body(id="r1", kind="robot", x=0.0, y=0.0), Body(id="r3", kind="robot", x=1, y=0)],
    )
    latch = Latch(fleet=fleet_name, stops=[], seq=7)

    def bridge(sample: zenoh.Sample) -> None:  # the frame and the latch, as a stop goes out
        local.put(keys.frame(fleet_name), encode(frame))
        local.put(keys.latch(fleet_name), encode(latch))

    with (
        _guards(local, fleet_name, ["r1", "r2"]),
        local.declare_subscriber(keys.estop(fleet_name), bridge),
    ):
        outcome = send(local, fleet_name, make_estop(True), timeout=0.6)
    assert (outcome.team, outcome.team_from) == (("r1", "r3"), "the bridge's frames")
    assert (outcome.targets, outcome.confirmed(), outcome.unconfirmed()) == (
        ["r1", "r3"],
        ["r1"],
        ["r3"],
    )
    assert outcome.latch == latch
    assert outcome.lines()[1] == (
        "r3: NOT stopped: its guard did not answer (frozen, cut off or not running); the latch "
        "holder does not hold this stop yet"
    )


def test_nothing_of_the_fleet_heard_ends_at_the_timeout_unheard(
    local: zenoh.Session, fleet_name: str
) -> None:
    with _guards(local, "another", ["r1"]):
        outcome = send(local, fleet_name, make_estop(True), timeout=0.3)
    assert (outcome.heard, outcome.targets, outcome.states) == (False, [], {})
    assert outcome.lines()[0].startswith(f"no fleet {fleet_name!r} heard at the router: ")


def test_a_team_known_is_a_fleet_heard_even_when_no_guard_answers(
    local: zenoh.Session, fleet_name: str
) -> None:
    outcome = send(local, fleet_name, make_estop(True), timeout=0.3, team=["r1"])
    assert (outcome.heard, outcome.targets, outcome.unconfirmed()) == (True, ["r1"], ["r1"])


def test_a_guard_heard_by_its_token_alone_is_a_fleet_heard(
    local: zenoh.Session, fleet_name: str
) -> None:
    """r2 holds its token but answers nothing (frozen): the fleet is there, r2 is named."""
    with local.liveliness().declare_token(keys.guard(fleet_name, "r2")):
        outcome = send(local, fleet_name, make_estop(True), timeout=0.3)
    assert (outcome.heard, outcome.targets, outcome.states) == (True, ["r2"], {})


def test_a_guard_heard_only_by_its_token_is_a_target(local: zenoh.Session, fleet_name: str) -> None:
    """r2 holds its token but does not answer queries (frozen): it is named, not forgotten."""
    with (
        _guards(local, fleet_name, ["r1"]),
        local.liveliness().declare_token(keys.guard(fleet_name, "r2")),
    ):
        outcome = send(local, fleet_name, make_estop(True), timeout=0.6)
    assert (outcome.targets, outcome.confirmed(), outcome.heard) == (["r1", "r2"], ["r1"], True)


def test_an_answer_that_is_not_a_guard_state_is_skipped(
    local: zenoh.Session, fleet_name: str
) -> None:
    key = keys.guard(fleet_name, "r2")
    with (
        _guards(local, fleet_name, ["r1"]),
        local.declare_queryable(key, lambda q: q.reply(key, b"\xc1")),
    ):
        outcome = send(local, fleet_name, make_estop(True), timeout=5.0, team=["r1"])
    assert (list(outcome.states), outcome.ok()) == (["r1"], True)


# --- fleet stop / fleet go in-process, a client of the test router (no process started) ---


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, list[str], list[str]]:
    """Exit code, stdout lines, and the stderr lines of fleet stop/go ("fleet stop: ..."; not
    the log lines of the test router's latch holder, in this process too)."""
    code = estop_main(list(argv))
    out, err = capsys.readouterr()
    return code, out.splitlines(), [e for e in err.splitlines() if e.startswith("fleet ")]


def test_fleet_stop_and_go_print_each_robot_and_exit_0_when_all_confirmed(
    bus: zenoh.Session, router: str, fleet_name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    at = ["--connect", router, "--fleet", fleet_name, "--team", str(PAIR)]
    with _guards(bus, fleet_name, ["r1", "r2", "r3", "r4"]) as guards:
        code, out, err = _cli(capsys, "stop", *at, "--robot", "r2", "--why", "hands off")
        assert (code, out, err) == (0, ["r2: stopped (guard: estopped, 'hands off')"], [])
        assert [g.state.armed for g in guards.values()] == [False] * 4
        assert guards["r2"].state.why == "hands off"
        assert guards["r1"].state.why == "guard started"  # a stop for r2 only
        code, out, err = _cli(capsys, "go", *at)
        assert code == 0, out + err
        assert out == [f"{r}: armed (guard: no_agent, '')" for r in ("r1", "r2", "r3", "r4")]
    assert [g.state.armed for g in guards.values()] == [True] * 4


def test_fleet_go_exits_1_naming_a_robot_whose_guard_is_silent(
    bus: zenoh.Session, router: str, fleet_name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    at = ["--connect", router, "--fleet", fleet_name, "--timeout", "0.3"]
    with _guards(bus, fleet_name, ["r1"]):
        code, out, err = _cli(capsys, "go", *at, "--robot", "r1", "--robot", "r9")
    assert code == 1
    assert out == [
        "r1: armed (guard: no_agent, '')",
        "r9: NOT armed: its guard did not answer (frozen, cut off or not running)",
        "not confirmed: r9",
    ]
    assert err == [
        "fleet go: the team is unknown (no --team, no mocap frame heard): only the guards heard "
        "were asked; a robot whose guard was not heard at all is not named"
    ]


def test_a_bad_robot_id_is_one_line_and_exit_2_with_nothing_sent(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, out, err = _cli(capsys, "stop", "--robot", "r 1", "--connect", "tcp/127.0.0.1:1")
    assert (code, out) == (exits.USAGE, [])
    assert err == [
        "fleet stop: robot id 'r 1' must be letters, digits, '_', '-' or '.' (it becomes a key "
        "chunk)"
    ]


def test_a_router_that_is_not_there_is_one_line_and_exit_1(
    capsys: pytest.CaptureFixture[str],
) -> None:
    where = f"tcp/127.0.0.1:{free_port()}"
    code, out, err = _cli(capsys, "go", "--connect", where, "--timeout", "0.2")
    assert (code, out) == (exits.FAILURE, [])
    assert err == [
        f"fleet go: cannot reach the router at {where}: nothing sent, nothing confirmed (check "
        "--connect, and that the fleet's router runs)"
    ]


def test_a_zenoh_error_or_an_interrupt_is_its_exit_code(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def broken(args: argparse.Namespace) -> int:
        raise zenoh.ZError("link lost")

    def interrupted(args: argparse.Namespace) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(estop_module, "run", broken)
    assert _cli(capsys, "stop") == (exits.FAILURE, [], ["fleet stop: zenoh: link lost"])
    monkeypatch.setattr(estop_module, "run", interrupted)
    assert _cli(capsys, "go")[0] == exits.INTERRUPTED


def test_the_flags_of_stop_and_go() -> None:
    parser = argparse.ArgumentParser(prog="fleet")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub, "stop")
    add_parser(sub, "go")
    stop = parser.parse_args(["stop", "--robot", "r1", "--robot", "r2", "--why", "w"])
    assert (stop.robots, stop.why, stop.timeout, stop.team, stop.func) == (
        ["r1", "r2"],
        "w",
        TIMEOUT,
        None,
        estop_module.run,
    )
    go = parser.parse_args(["go", "--team", "f.toml", "--timeout", "2.5"])
    assert (go.robots, go.team, go.timeout, hasattr(go, "why")) == ([], "f.toml", 2.5, False)
    with pytest.raises(SystemExit):
        parser.parse_args(["go", "--why", "w"])  # a go gives no reason
    with pytest.raises(SystemExit):
        parser.parse_args(["stop", "--timeout", "0"])


def test_fleet_stop_hands_send_its_timeout_team_and_router(
    bus: zenoh.Session,
    router: str,
    fleet_name: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """What run gives send (the real one, called through): the --timeout, the --team file's
    robots, the endpoint, and the message: a stop with its --why, the robots named."""
    calls: list[dict[str, object]] = []

    def spy(session: zenoh.Session, fleet: str, message: EStop, **kw: object) -> Outcome:
        calls.append({"fleet": fleet, "message": message, **kw})
        return send(session, fleet, message, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(estop_module, "send", spy)
    at = ["--connect", router, "--fleet", fleet_name, "--team", str(PAIR), "--timeout", "4.5"]
    with _guards(bus, fleet_name, ["r1", "r2", "r3", "r4"]):
        code, out, _ = _cli(capsys, "stop", *at, "--robot", "r3", "--why", "w")
    assert (code, out) == (0, ["r3: stopped (guard: estopped, 'w')"])
    (call,) = calls
    message = call.pop("message")
    assert isinstance(message, EStop)
    assert (message.engaged, message.robots, message.why) == (True, ["r3"], "w")
    assert call == {
        "fleet": fleet_name,
        "timeout": 4.5,
        "team": ("r1", "r2", "r3", "r4"),
        "where": router,
    }
    calls.clear()
    with _guards(bus, fleet_name, ["r1"]):
        code, out, _ = _cli(capsys, "go", "--connect", router, "--fleet", fleet_name)
    assert (calls[0]["timeout"], calls[0]["team"]) == (TIMEOUT, None)
    message = calls[0]["message"]
    assert isinstance(message, EStop)
    assert (message.engaged, message.robots, message.why) == (False, [], "")


def test_fleet_with_no_command_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        estop_main([])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.startswith("usage: fleet [-h] {stop,go} ...")


def test_the_team_files_router_and_name_are_where_it_goes_without_connect_or_fleet(
    bus: zenoh.Session,
    router: str,
    fleet_name: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    team = tmp_path / "fleet.toml"
    team.write_text(
        f'name = "{fleet_name}"\nrate = 20.0\nrouter = "{router}"\n[control]\nd = 1.0\n'
        + "".join(
            f'[[robots]]\nid = "{r}"\npose = [{i}.0, 0.0, 0.0]\n' for i, r in enumerate("abc")
        )
    )
    with _guards(bus, fleet_name, ["a", "b", "c"]):
        code, out, err = _cli(capsys, "stop", "--team", str(team))
    assert (code, err) == (0, [])
    assert out == [f"{r}: stopped (guard: estopped, '')" for r in "abc"]


def test_a_key_directory_without_the_operators_keys_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """fleet stop joins a secured fleet as the operator: its key files are looked for."""
    code, out, err = _cli(capsys, "stop", "--tls", str(tmp_path), "--timeout", "0.2")
    assert (code, out) == (exits.USAGE, [])
    assert err == [
        f"fleet stop: {tmp_path}/ca.pem is missing (fleet keys init writes it; copy it from the "
        "operator's machine)"
    ]


def test_every_router_it_cannot_reach_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    one, two = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
    code, _, err = _cli(capsys, "go", "--connect", one, "--connect", two, "--timeout", "0.2")
    assert code == exits.FAILURE
    assert err[0].startswith(f"fleet go: cannot reach the router at {one}, {two}: "), err


def test_a_zenoh_config_file_it_cannot_reach_is_the_configured_router(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "zenoh.json5"
    config.write_text(
        json.dumps(
            {
                "mode": "client",
                "connect": {"endpoints": [f"tcp/127.0.0.1:{free_port()}"]},
                "scouting": {"multicast": {"enabled": False}},
            }
        )
    )
    code, _, err = _cli(capsys, "stop", "--config", str(config), "--timeout", "0.2")
    assert code == exits.FAILURE
    assert err[0].startswith("fleet stop: cannot reach the router at the configured router: ")
