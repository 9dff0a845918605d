"""The guard's rules (robot_guard.guard), on an injected clock: every zero, the disarmed start,
the latch, a go for some robots, e-stop ordering, pacing and its excess count, frame_seq."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import NamedTuple

import pytest
from hypothesis import event, example, given, settings
from hypothesis import strategies as st

from fleet.wire.messages import Command, EStop
from robot_guard.guard import HEARTBEAT_PERIODS, Guard, ToBase

RATE = 50.0  # Hz: commands every 20 ms, outputs at least 10 ms apart, a heartbeat after 40 ms
GAP = 0.5 / RATE
PERIOD = 1.0 / RATE
HEARTBEAT = HEARTBEAT_PERIODS * PERIOD  # s without an output before the guard repeats it


def cmd(frame_seq: int, v: float = 0.1, w: float = 0.2) -> Command:
    return Command(seq=frame_seq, stamp=frame_seq * 0.02, frame_seq=frame_seq, v=v, w=w)


def estop(seq: int, engaged: bool, robots: list[str] | None = None, why: str = "") -> EStop:
    return EStop(seq=seq, stamp=0.0, engaged=engaged, robots=robots or [], why=why)


def armed_guard(robot: str = "r1") -> Guard:
    """A guard with its agent up, armed at t = 0, that has sent its first outputs."""
    g = Guard(robot, rate=RATE, timeout=0.25, start=0.0)
    g.tick(0.0)
    g.on_agent(True, 0.0)
    g.on_estop(estop(1, engaged=False), 0.0)
    return g


def test_it_starts_disarmed_and_answers_commands_with_zero() -> None:
    g = Guard("r1", rate=RATE, start=0.0)
    first = g.tick(0.0)
    assert first == ToBase(0.0, 0.0, -1, 0.0, "disarmed")
    g.on_agent(True, 0.001)
    out = g.on_command(cmd(7), 0.1)
    assert out == ToBase(0.0, 0.0, 7, 7 * 0.02, "disarmed")
    assert (g.armed, g.why, g.state().zero) == (False, "guard started", "disarmed")
    assert g.forwarded == 0


def test_before_its_first_output_it_says_disarmed_at_zero() -> None:
    """What a query gets from a guard that has sent nothing yet; an agent that is not there
    going away is no change."""
    g = Guard("r1", rate=RATE, start=0.0)
    s = g.state()
    assert (s.armed, s.zero, s.v, s.w, s.agent_alive, s.sent) == (False, "disarmed", 0, 0, False, 0)
    assert s.agent_alive is False
    assert g.on_agent(False, 0.0) is None
    g.on_agent(True, 0.0)
    assert g.on_agent(True, 0.5) is None  # the same again: nothing to send


def test_a_go_arms_and_the_next_command_drives_at_once() -> None:
    g = armed_guard()
    assert g.armed
    out = g.on_command(cmd(3), 0.1)
    assert out == ToBase(0.1, 0.2, 3, 0.06, "")
    assert g.forwarded == 1


def test_a_go_for_another_robot_does_not_arm() -> None:
    g = Guard("r1", rate=RATE)
    g.on_agent(True, 0.0)
    assert g.on_estop(estop(5, engaged=False, robots=["r2"]), 0.0) is None
    assert (g.armed, g.estop_seq) == (False, -1)
    g.on_estop(estop(6, engaged=False, robots=["r2", "r1"]), 0.0)
    assert (g.armed, g.estop_seq) == (True, 6)


def test_an_estop_for_another_robot_leaves_this_one_driving() -> None:
    """A stop naming r2 only (or r2 and r3) changes nothing for r1: no output, still armed,
    the same seq, and its next command drives; a stop naming r1 among others stops it."""
    g = armed_guard()
    assert g.on_command(cmd(1), 0.1) == ToBase(0.1, 0.2, 1, 0.02, "")
    assert g.on_estop(estop(5, engaged=True, robots=["r2"]), 0.12) is None
    assert g.on_estop(estop(6, engaged=True, robots=["r2", "r3"]), 0.13) is None
    assert (g.armed, g.estopped, g.estop_seq, g.ignored_estops) == (True, False, 1, 0)
    assert g.tick(0.13) is None  # nothing to send: the command still drives, no stop
    assert g.on_command(cmd(2), 0.15) == ToBase(0.1, 0.2, 2, 0.04, "")
    out = g.on_estop(estop(7, engaged=True, robots=["r2", "r1"]), 0.16)
    assert out is not None
    assert (out.zero, g.armed, g.estop_seq, g.why) == ("estopped", False, 7, "e-stop")


def test_the_agent_going_away_zeroes_at_once_even_inside_the_slot() -> None:
    g = armed_guard()
    g.on_command(cmd(1), 0.1)
    out = g.on_agent(False, 0.1001)  # 0.1 ms later, well inside the 10 ms slot
    assert out is not None
    assert (out.v, out.w, out.zero, out.frame_seq) == (0.0, 0.0, "no_agent", -1)
    # Back again: nothing drives until a fresh command.
    g.on_agent(True, 0.2)
    assert g.tick(0.2 + HEARTBEAT) == ToBase(0.0, 0.0, -1, 0.02, "timeout")
    assert g.on_command(cmd(2), 0.3) == ToBase(0.1, 0.2, 2, 0.04, "")


def test_no_command_for_the_timeout_zeroes() -> None:
    g = armed_guard()
    g.on_command(cmd(1), 1.0)
    assert g.wake_at() == pytest.approx(1.0 + HEARTBEAT)
    assert g.tick(1.0 + PERIOD) is None  # one period without a command is no missed period
    heartbeat = g.tick(1.0 + HEARTBEAT)
    assert heartbeat == ToBase(0.1, 0.2, 1, 0.02, "")  # repeated, not counted as forwarded
    assert (g.forwarded, g.repeats) == (1, 1)
    for t in (1.06, 1.1, 1.2, 1.249):  # heartbeats still drive until the timeout
        g.tick(t)
        assert g.zero == ""
    out = g.tick(1.25)
    assert out is not None
    assert (out.v, out.w, out.zero, out.frame_seq) == (0.0, 0.0, "timeout", -1)
    assert g.wake_at() == pytest.approx(1.25 + HEARTBEAT)  # not the timeout that passed


def test_an_idle_guard_repeats_its_output_after_each_missed_period() -> None:
    """Nothing fresh: the zero goes out again every HEARTBEAT s, however often the clock ticks,
    and wake_at names each of those times."""
    g = armed_guard()  # its last output (timeout: no command yet) at t = 0
    sent: list[float] = []
    for ms in range(1, 201):
        if g.tick(ms / 1000) is not None:
            sent.append(ms / 1000)
    assert sent == pytest.approx([HEARTBEAT * k for k in range(1, 6)])
    assert g.repeats == 5
    assert g.wake_at() == pytest.approx(6 * HEARTBEAT)


def test_commands_at_the_rate_with_jitter_are_forwarded_and_never_repeated() -> None:
    """The agent's commands every 20 ms, each up to 5 ms early or late (at most 30 ms apart):
    every one is forwarded once, and no heartbeat slips in between, whether the clock ticks at
    wake_at or every ms. (A heartbeat after one period fired before every late command.)"""
    jitter = [0.005, -0.005, 0.004, 0.0, 0.005, -0.003, 0.005, 0.002, -0.005, 0.005] * 20
    sent = feed_jittered(jitter)
    repeats = [b for a, b in itertools.pairwise(sent) if a == b]
    assert repeats == []
    assert [out.frame_seq for out in sent] == list(range(1, len(jitter) + 1))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(min_value=-0.005, max_value=0.005), min_size=1, max_size=100))
def test_no_jitter_within_a_few_ms_gives_a_repeat(jitter: list[float]) -> None:
    sent = feed_jittered(jitter)
    assert [out.frame_seq for out in sent] == list(range(1, len(jitter) + 1))


def feed_jittered(jitter: list[float]) -> list[ToBase]:
    """Commands at t = 1 + 20 ms k + jitter[k - 1] (k = 1, 2, ...) to an armed guard ticked at
    each wake_at and every ms in between, as its process does: every output from the first
    command to the last one's slot."""
    g = armed_guard()
    arrivals = [1.0 + PERIOD * k + j for k, j in enumerate(jitter, start=1)]
    sent: list[ToBase] = []
    ms = 1000  # the next tick on the ms grid, in ms

    def clock(until: float) -> None:
        nonlocal ms
        while (now := min(g.wake_at(), ms / 1000)) < until:
            on_grid = now == ms / 1000
            ms += on_grid
            out = g.tick(now)
            assert out is not None or on_grid, f"tick({now}) at its wake_at did nothing"
            if out is not None:
                sent.append(out)

    clock(arrivals[0])
    sent.clear()  # the idle zeros before the first command
    repeats = g.repeats
    for k, at in enumerate(arrivals, start=1):
        clock(at)
        out = g.on_command(cmd(k), at)
        if out is not None:
            sent.append(out)
    clock(arrivals[-1] + GAP + 1e-9)
    assert (g.repeats - repeats, g.excess) == (0, 0)
    return sent


def test_the_timeout_deadline_is_a_wake_up() -> None:
    g = Guard("r1", rate=1.0, timeout=0.25)  # heartbeat every s: only the timeout wakes earlier
    g.on_agent(True, 0.0)
    g.on_estop(estop(1, engaged=False), 0.0)
    g.on_command(cmd(1), 10.0)
    assert g.wake_at() == pytest.approx(10.25)


def test_the_agent_coming_back_inside_the_slot_goes_out_at_once() -> None:
    """A change of the agent's liveliness never waits, even from one zero to another."""
    g = armed_guard()
    assert g.on_agent(False, 1.0) is not None
    out = g.on_agent(True, 1.001)
    assert out is not None
    assert (out.zero, g.agent_alive) == ("timeout", True)


def test_a_malformed_command_zeroes_and_is_counted() -> None:
    g = armed_guard()
    g.on_command(cmd(1), 0.1)
    out = g.on_command(None, 0.1005)
    assert out is not None
    assert (out.zero, out.v, out.w) == ("malformed", 0.0, 0.0)
    assert g.dropped == 1
    assert g.tick(0.1005 + HEARTBEAT) == ToBase(0.0, 0.0, -1, 0.02, "malformed")  # held
    assert g.on_command(cmd(2), 0.2) == ToBase(0.1, 0.2, 2, 0.04, "")  # a good one drives


def test_an_engaged_estop_zeroes_at_once_and_is_latched_until_a_go() -> None:
    g = armed_guard()
    g.on_command(cmd(1), 0.1)
    out = g.on_estop(estop(10, engaged=True, why="hands off"), 0.1002)
    assert out is not None
    assert (out.zero, out.v) == ("estopped", 0.0)
    assert (g.armed, g.why, g.estop_seq) == (False, "hands off", 10)
    # Commands keep coming: each is answered by a zero that keeps its frame; time passes.
    for k in range(2, 50):
        out = g.on_command(cmd(k), 0.1 + k * PERIOD)
        assert out is not None
        assert (out.zero, out.v, out.w, out.frame_seq) == ("estopped", 0.0, 0.0, k)
    assert g.tick(100.0) == ToBase(0.0, 0.0, -1, 49 * 0.02, "estopped")
    g.on_estop(estop(11, engaged=False), 100.0)
    assert (g.armed, g.why) == (True, "go")
    assert g.on_command(cmd(50), 100.1) == ToBase(0.1, 0.2, 50, 1.0, "")


def test_an_estop_for_all_then_a_go_for_a_subset_arms_only_that_subset() -> None:
    guards = {r: armed_guard(r) for r in ("r1", "r2", "r3")}
    for g in guards.values():
        g.on_estop(estop(20, engaged=True), 1.0)
        g.on_estop(estop(21, engaged=False, robots=["r2"]), 1.0)
    assert {r: g.armed for r, g in guards.items()} == {"r1": False, "r2": True, "r3": False}
    assert {r: g.estop_seq for r, g in guards.items()} == {"r1": 20, "r2": 21, "r3": 20}


def test_an_estop_not_newer_than_the_last_applied_is_ignored() -> None:
    g = armed_guard()  # applied seq 1
    g.on_estop(estop(100, engaged=True), 1.0)
    assert g.on_estop(estop(100, engaged=False), 1.1) is None  # the same seq again
    assert g.on_estop(estop(99, engaged=False), 1.2) is None  # older
    assert (g.armed, g.estop_seq, g.ignored_estops) == (False, 100, 2)
    g.on_estop(estop(101, engaged=False), 1.3)
    assert (g.armed, g.estop_seq) == (True, 101)


def test_a_command_inside_the_slot_waits_and_the_newest_wins() -> None:
    g = armed_guard()
    assert g.on_command(cmd(1), 1.0) is not None  # at once
    assert g.on_command(cmd(2), 1.001) is None  # waits for the slot
    assert g.excess == 0  # waiting is no excess
    assert g.on_command(cmd(3), 1.002) is None  # replaces 2
    assert g.excess == 1
    assert g.wake_at() == pytest.approx(1.0 + GAP)
    assert g.tick(1.0 + GAP - 1e-6) is None
    assert g.tick(1.0 + GAP) == ToBase(0.1, 0.2, 3, 0.06, "")
    assert g.forwarded == 2
    g.on_command(cmd(4), 1.0 + GAP + 0.001)
    g.on_command(cmd(5), 1.0 + GAP + 0.002)
    g.on_command(cmd(6), 1.0 + GAP + 0.003)
    assert g.excess == 3  # 4 and 5 replaced


def test_a_command_for_frame_0_keeps_its_frame_after_a_waiting_zero() -> None:
    g = armed_guard()  # its last output at 0
    assert g.on_command(None, 0.001) is None  # a malformed zero waits for the slot
    assert g.on_command(cmd(0), 0.02) == ToBase(0.1, 0.2, 0, 0.0, "")


def test_a_stop_inside_the_slot_answers_the_waiting_command() -> None:
    g = armed_guard()
    g.on_command(cmd(1), 1.0)
    g.on_command(cmd(2), 1.001)  # waits
    out = g.on_estop(estop(5, engaged=True), 1.002)
    assert out == ToBase(0.0, 0.0, 2, 0.04, "estopped")
    assert g.tick(1.0 + GAP) is None  # nothing was left waiting


def test_the_final_zero_says_stopping() -> None:
    g = armed_guard()
    g.on_command(cmd(1), 1.0)
    assert g.on_command(cmd(2), 1.001) is None  # waits for the slot
    assert g.on_stop(1.002) == ToBase(0.0, 0.0, -1, 0.04, "stopping")
    assert g.tick(1.0 + GAP) is None  # the waiting command never goes out after it
    assert g.wake_at() == pytest.approx(1.002 + HEARTBEAT)


def test_the_state_reports_what_the_guard_holds() -> None:
    g = armed_guard()
    g.on_command(cmd(1, v=0.05, w=-0.3), 1.0)
    g.on_command(None, 1.5)
    g.on_command(cmd(2, v=0.07), 2.0)
    s = g.state(sent=123.0)
    assert (s.robot, s.armed, s.estop_seq, s.zero, s.agent_alive) == ("r1", True, 1, "", True)
    assert (s.v, s.w, s.forwarded, s.dropped, s.excess, s.sent) == (0.07, 0.2, 2, 1, 0, 123.0)
    # zeros: the start's, the agent's coming, the go's (no command yet), the malformed one's
    assert (s.why, s.zeros, s.link, s.clamped, s.refused) == ("go", 4, True, 0, 0)
    g.on_command(cmd(3), 2.001)
    g.on_command(cmd(4), 2.002)  # replaces 3 in the slot
    assert g.state().excess == 1


@pytest.mark.parametrize(
    ("make", "named"),
    [
        (lambda: Guard("r1", rate=0.0), "rate"),
        (lambda: Guard("r1", rate=RATE, timeout=math.nan), "timeout"),
        (lambda: Guard("r1", rate=RATE, timeout=math.inf), "timeout"),
        (lambda: Guard("r1", rate=RATE, timeout=0.0), "timeout"),
        (lambda: Guard("r1", rate=RATE, v_max=0.0), "v_max"),
        (lambda: Guard("r1", rate=RATE, w_max=0.0), "w_max"),
        (lambda: Guard("r1", rate=RATE, link_timeout=math.inf), "link_timeout"),
        (lambda: Guard("r1", rate=RATE, link_timeout=0.0), "link_timeout"),
    ],
)
def test_a_bad_rate_timeout_or_limit_is_refused_naming_it(
    make: Callable[[], Guard], named: str
) -> None:
    with pytest.raises(ValueError, match=named):
        make()


def test_small_limits_and_timeouts_are_good() -> None:
    g = Guard("r1", rate=RATE, timeout=0.01, v_max=0.05, w_max=0.5, link_timeout=0.01)
    assert (g.timeout, g.v_max, g.w_max, g.link_timeout) == (0.01, 0.05, 0.5, 0.01)


# -- properties over random event streams ----------------------------------------------------

Event = tuple[str, float, int]  # kind, time step (s), a number

TARGETS: list[list[str]] = [["r1"], [], ["r3", "r1"], ["r2"], ["r3"], ["r2", "r3"], ["r2"], ["r4"]]
"""The robots an e-stop event names, by its number: r1 alone, every robot, r1 among others, or
(five in eight) only others (the guard is r1's)."""
ARMED_START: list[Event] = [("alive", 0.0, 0), ("go", 0.0, 1), ("cmd", GAP, 0)]
"""The agent up, a go for every robot, and a command a slot later: it drives at once."""


def names_r1(k: int) -> bool:
    return not TARGETS[k] or "r1" in TARGETS[k]


body = st.lists(
    st.tuples(
        st.sampled_from(
            ["cmd"] * 4 + ["bad", "tick", "tick", "alive", "gone", "stop", "stop", "go"]
        ),
        st.floats(min_value=0.0, max_value=0.05),
        st.integers(min_value=0, max_value=len(TARGETS) - 1),
    ),
    min_size=8,  # hypothesis draws lists of min_size + 5 on average at least: 13 at 0
    max_size=200,
)
# Three streams in four start armed and driving.
events = st.builds(
    lambda start, rest: [*start, *rest], st.sampled_from([ARMED_START] * 3 + [[]]), body
)


class Sent(NamedTuple):
    at: float
    out: ToBase
    kind: str  # the event that gave it
    armed: bool  # the guard's state right after it
    agent: bool
    repeat: bool  # a heartbeat


class Run(NamedTuple):
    guard: Guard
    outs: list[Sent]  # every output
    fed: dict[int, float]  # each command's v by frame
    armed: list[tuple[bool, bool]]  # after each event: (the guard's armed, the model's)
    others_driving: int  # e-stops and goes naming only others that came while it drove


def run(stream: list[Event]) -> Run:
    """Feed ``stream`` to a guard of r1. The model beside it: r1 is armed when the last e-stop
    event naming it (or every robot) was a go; one naming only others changes nothing."""
    g = Guard("r1", rate=RATE, timeout=0.25, start=0.0)
    outs: list[Sent] = []
    fed: dict[int, float] = {}
    armed: list[tuple[bool, bool]] = []
    model = False
    others_driving = 0
    now, seq, frame, repeats = 0.0, 0, 0, 0
    for kind, dt, k in stream:
        now += dt
        out: ToBase | None = None
        if kind == "cmd":
            frame += 1
            fed[frame] = 0.01 * (k + 1)
            out = g.on_command(cmd(frame, v=fed[frame]), now)
        elif kind == "bad":
            out = g.on_command(None, now)
        elif kind == "tick":
            out = g.tick(now)
        elif kind in ("alive", "gone"):
            out = g.on_agent(kind == "alive", now)
        elif kind in ("stop", "go"):
            seq += 1
            others_driving += not names_r1(k) and g.zero == "" and g.forwarded > 0
            out = g.on_estop(estop(seq, engaged=kind == "stop", robots=TARGETS[k]), now)
            model = kind == "go" if names_r1(k) else model
        # "wait": time passes, nothing happens
        if out is not None:
            outs.append(Sent(now, out, kind, g.armed, g.agent_alive, g.repeats > repeats))
        repeats = g.repeats
        armed.append((g.armed, model))
    return Run(g, outs, fed, armed, others_driving)


@settings(max_examples=300, deadline=None)
@given(events)
def test_nothing_drives_unless_armed_with_an_agent_and_a_good_command(
    stream: list[Event],
) -> None:
    g, outs, fed, armed, others_driving = run(stream)
    drives = any(not sent.out.zero for sent in outs)
    event("drives" if drives else "never drives")
    others = any(kind in ("stop", "go") and not names_r1(k) for kind, _, k in stream)
    event("an e-stop or go names only other robots" if others else "none names only others")
    event("one of them came while it drove" if others_driving else "none came while it drove")
    for sent in outs:
        if sent.out.zero:
            assert (sent.out.v, sent.out.w) == (0.0, 0.0)
        else:  # it drives: armed, agent up, and it is a command that was fed, as it was
            assert sent.armed
            assert sent.agent
            assert sent.out.v == fed[sent.out.frame_seq]
    assert all(guard == model for guard, model in armed), armed
    assert not (g.armed and g.estopped)


@settings(max_examples=300, deadline=None)
@given(events)
def test_an_estop_or_go_naming_only_other_robots_changes_nothing(stream: list[Event]) -> None:
    """The same stream with every e-stop and go that names only other robots turned into time
    passing gives the very same outputs, at the same times."""
    _, outs, _, _, _ = run(stream)
    mine = [
        (("wait", dt, k) if kind in ("stop", "go") and not names_r1(k) else (kind, dt, k))
        for kind, dt, k in stream
    ]
    _, outs_mine, _, _, _ = run(mine)
    assert [(s.at, s.out) for s in outs] == [(s.at, s.out) for s in outs_mine]


@settings(max_examples=300, deadline=None)
@given(events)
@example([("alive", 0.0, 0), ("go", 0.0, 0), ("cmd", 0.0, 0), ("tick", 0.0, 0)])  # back to driving
@example([("alive", 0.0, 0), ("go", 0.0, 0), ("bad", 0.0, 0), ("tick", 0.0, 0)])  # zero to zero
def test_outputs_keep_the_gap_except_for_stops_and_state_changes(stream: list[Event]) -> None:
    _, outs, _, _, _ = run(stream)
    last: Sent | None = None
    for sent in outs:
        stop = sent.out.zero != "" and (last is None or last.out.zero == "")
        urgent = sent.kind in ("alive", "gone", "stop", "go") or stop
        if last is not None and not urgent:
            assert sent.at - last.at >= GAP - 1e-12
        last = sent


@settings(max_examples=300, deadline=None)
@given(events)
def test_a_heartbeat_comes_only_after_a_missed_period_and_only_from_the_clock(
    stream: list[Event],
) -> None:
    _, outs, _, _, _ = run(stream)
    for last, sent in itertools.pairwise(outs):
        if sent.repeat:
            assert sent.kind == "tick"
            assert sent.at - last.at >= HEARTBEAT - 1e-12
    assert not (outs and outs[0].repeat)  # the first output is no repeat


@settings(max_examples=300, deadline=None)
@given(events)
def test_frames_go_out_in_order_and_only_fed_ones(stream: list[Event]) -> None:
    g, outs, fed, _, _ = run(stream)
    frames = [s.out.frame_seq for s in outs if s.out.frame_seq >= 0]
    assert frames == sorted(frames)
    assert set(frames) <= set(fed)
    bad = sum(1 for kind, _, _ in stream if kind == "bad")  # they take a slot too
    assert g.forwarded + g.excess <= len(fed) + bad
    assert g.dropped == bad


def test_its_state_names_the_fleet_file_it_runs() -> None:
    g = Guard("r1", rate=RATE, team_hash="0123456789ab")
    assert g.state().team_hash == "0123456789ab"
    g.on_estop(estop(1, engaged=False), 0.0)
    assert g.state(sent=1.0).team_hash == "0123456789ab"
    assert Guard("r1", rate=RATE).state().team_hash == ""  # no fleet file given
