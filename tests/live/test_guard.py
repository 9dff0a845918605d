"""robot-guard over Zenoh on loopback: a router (the test's), one guard, a fake agent (a
session holding the agent's token and putting commands, in the test or in a child to kill).

Times printed here are single samples on a shared machine. The tests time nothing: each waits
for its zero with a generous bound and checks why the guard zeroed (the reason in the first
GuardState it published after the event, so a zero that came from the timeout instead is told
apart). The figures are the bench's (``fleet bench estop``, docs/reliability.md)."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator, Sequence
from functools import partial

import msgspec
import pytest
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, Frame, GuardState, encode
from lab.live.estop import make_estop
from robot_guard.guard import HEARTBEAT_PERIODS
from tests.conftest import (
    ROOT,
    Recorder,
    Spawn,
    Spawned,
    need_fifo,
    thread_policies,
    wait_until,
)

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # 50 Hz
ROBOT = "r1"
RATE = 50.0  # Hz, the guard's rate with pair.toml at speed 1 (its heartbeat: RATE / 2)
START = 60.0  # s, bound on a process's start-up
REACT = 5.0  # s, bound on waiting for a zero the bench times in ms: only a hang fails it
TIMEOUT = 0.25  # s, robot-guard's default --timeout
SLACK = 1.0  # s a timeout's zero may come late on a loaded machine (a 4x longer timeout fails)
ENC = zenoh.Encoding(ENCODING)


class Rig:
    """A guard for r1 and what it sends; the test's bus publishes agent commands and e-stops."""

    def __init__(
        self, spawn: Spawn, router: str, bus: zenoh.Session, fleet: str, extra: Sequence[str] = ()
    ) -> None:
        self.spawn, self.router, self.bus, self.fleet = spawn, router, bus, fleet
        self.base = Recorder(bus, keys.base(fleet, ROBOT))
        self.states = Recorder(bus, keys.guard(fleet, ROBOT))
        self.guard = self.start_guard(extra)

    def start_guard(self, extra: Sequence[str] = ()) -> Spawned:
        args = ["-m", "robot_guard", str(PAIR), "--robot", ROBOT, *extra]
        guard = self.spawn([*args, *child_args(self.router, self.fleet)])
        wait_until(lambda: self.query() is not None, START, "the guard's answer to a query")
        return guard

    def query(self) -> GuardState | None:
        for reply in self.bus.get(keys.guard(self.fleet, ROBOT), timeout=0.5):  # r1 only
            if reply.ok is not None:
                return msgspec.msgpack.decode(reply.ok.payload.to_bytes(), type=GuardState)
        return None

    def state(self) -> GuardState:
        state = self.query()
        assert state is not None, "the guard did not answer"
        return state

    def estop(self, engaged: bool, robots: tuple[str, ...] = ()) -> float:
        """Put an e-stop (or a go); the wall time it went."""
        at = time.time()
        self.bus.put(keys.estop(self.fleet), encode(make_estop(engaged, robots)), encoding=ENC)
        return at

    def cmd(self, k: int, v: float = 0.1, w: float = 0.2) -> None:
        command = Command(seq=k, stamp=k * 0.02, frame_seq=k, v=v, w=w)
        self.bus.put(keys.cmd(self.fleet, ROBOT), encode(command), encoding=ENC)

    def commands(self) -> list[tuple[float, Command]]:
        decoder = msgspec.msgpack.Decoder(Command)
        return [(s.at, decoder.decode(s.payload)) for s in self.base.samples()]

    def first_zero_after(self, at: float) -> float | None:
        zeros = [t for t, c in self.commands() if t >= at and c.v == 0.0 and c.w == 0.0]
        return min(zeros, default=None)

    def wait_zero_after(self, at: float, what: str, timeout: float = REACT) -> float:
        """Seconds from ``at`` (wall) to the first zero at the base after it."""
        wait_until(lambda: self.first_zero_after(at) is not None, timeout, what)
        zero = self.first_zero_after(at)
        assert zero is not None
        return zero - at

    def first_zero_reason(self, at: float) -> str:
        """Why the guard first zeroed after ``at``: the reason of the first GuardState it
        published after it with a zero reason (it publishes on every change)."""
        decoder = msgspec.msgpack.Decoder(GuardState)

        def reason() -> str | None:
            published = (decoder.decode(s.payload) for s in self.states.samples() if s.at >= at)
            return next((str(st.zero) for st in published if st.zero), None)

        wait_until(lambda: reason() is not None, REACT, "a GuardState with a zero reason")
        found = reason()
        assert found is not None
        return found

    def drives(self, since: float) -> bool:
        return any(t >= since and c.v == 0.1 for t, c in self.commands())

    def close(self) -> None:
        self.base.__exit__(None, None, None)
        self.states.__exit__(None, None, None)


@pytest.fixture
def rig(spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str) -> Iterator[Rig]:
    started = Rig(spawn, router, bus, fleet_name)
    yield started
    started.close()


def arm_with_agent(rig: Rig) -> zenoh.LivelinessToken:
    """The agent's token (held by the test's bus), a go, and commands until the base drives."""
    token = rig.bus.liveliness().declare_token(keys.alive(rig.fleet, ROBOT))
    wait_until(lambda: rig.state().agent_alive, 10.0, "the guard to see the agent")
    rig.estop(engaged=False)
    wait_until(lambda: rig.state().armed, 10.0, "the go")
    since = time.time()
    k = 0

    def sent_and_driving() -> bool:
        nonlocal k
        k += 1
        rig.cmd(k)
        return rig.drives(since)

    wait_until(sent_and_driving, 10.0, "the base to drive")
    return token


def test_it_starts_disarmed_sends_zeros_and_answers_a_query(rig: Rig) -> None:
    state = rig.state()
    assert (state.robot, state.armed, state.zero, state.why) == (
        ROBOT,
        False,
        "disarmed",
        "guard started",
    )
    rig.cmd(1)  # an agent command, not armed: answered by a zero that keeps its frame
    wait_until(lambda: any(c.frame_seq == 1 for _, c in rig.commands()), 10.0, "an answer")
    assert all((c.v, c.w) == (0.0, 0.0) for _, c in rig.commands())
    wait_until(lambda: len(rig.states) >= 1, 5.0, "a GuardState published on the key")


def test_armed_it_forwards_and_the_agents_token_going_zeroes_at_once(
    rig: Rig, spawn: Spawn, router: str
) -> None:
    rig.estop(engaged=False)
    wait_until(lambda: rig.state().armed, 10.0, "the go")
    agent = spawn(["-m", "lab.bench.fake_agent", router, rig.fleet, ROBOT, "50"])
    wait_until(lambda: rig.drives(0.0), START, "the fake agent's commands at the base")
    forwarded = [c for _, c in rig.commands() if c.v == 0.1]
    assert all((c.w, c.frame_seq > 0) == (0.2, True) for c in forwarded)
    killed = time.time()
    agent.kill_group()  # kill -9: its link drops, and the token with it
    took = rig.wait_zero_after(killed, "a zero after the agent's kill -9")
    print(f"kill -9 of the agent -> zero at the base: {took * 1e3:.1f} ms")
    assert rig.first_zero_reason(killed) == "no_agent"  # at once, not by the timeout
    assert rig.state().zero == "no_agent"


def test_no_command_for_the_timeout_gives_zero(rig: Rig) -> None:
    with arm_with_agent(rig):
        last = time.time()
        took = rig.wait_zero_after(last, "the timeout's zero", TIMEOUT + SLACK)
        print(f"last command -> timeout zero: {took * 1e3:.1f} ms (timeout 250 ms)")
        assert took >= TIMEOUT - 0.05  # not sooner (a loaded machine can only make it later)
        assert rig.first_zero_reason(last) == "timeout"
        assert rig.state().zero == "timeout"


@pytest.mark.parametrize("hosted", [[], ["--robot", "r2"]], ids=["alone", "hosted"])
def test_the_timeout_flag_sets_how_long_a_command_drives(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, hosted: list[str]
) -> None:
    """``robot-guard --timeout 0.05`` zeroes its base 0.05 s after the last command (the
    default is 0.25 s); when it does, one with ``--timeout 3`` (the positive control, given a
    last command at the same time) still drives, and it zeroes only 3 s after its own. Alone,
    and hosted with r2's guard in one process (robot_guard/host.py)."""
    short = Rig(spawn, router, bus, f"{fleet_name}-short", ["--timeout", "0.05", *hosted])
    long = Rig(spawn, router, bus, f"{fleet_name}-long", ["--timeout", "3", *hosted])
    try:
        with arm_with_agent(long), arm_with_agent(short):
            last = time.time()
            short.cmd(900)
            long.cmd(900)
            wait_until(
                lambda: None not in (answered(short, 900), answered(long, 900)),
                REACT,
                "both bases to get frame 900",
            )
            short_at, long_at = answered(short, 900), answered(long, 900)
            assert short_at is not None
            assert long_at is not None
            # The first zeros after each base got frame 900 (the short one may have timed out
            # before it, while the long one was armed), timed from when 900 was put.
            short_zero = short_at + short.wait_zero_after(short_at, "0.05 s's zero", 0.05 + SLACK)
            assert long.first_zero_after(long_at) is None  # the long one still drives then
            wait_until(lambda: long.drives(short_zero), REACT, "the long one's base driving on")
            long_zero = long_at + long.wait_zero_after(long_at, "3 s's zero", 3.0 + SLACK)
            took_short, took_long = short_zero - last, long_zero - last
            print(f"--timeout 0.05 -> zero {took_short * 1e3:.0f} ms, 3 -> {took_long:.2f} s")
            assert took_short >= 0.05 - 0.005  # not sooner (a loaded machine only delays it)
            assert took_long >= 3.0 - 0.005
            assert short.first_zero_reason(short_at) == "timeout"
            assert long.first_zero_reason(long_at) == "timeout"
    finally:
        short.close()
        long.close()


def test_a_malformed_command_gives_zero_and_is_counted(rig: Rig) -> None:
    with arm_with_agent(rig):
        at = time.time()
        rig.bus.put(keys.cmd(rig.fleet, ROBOT), b"\xc1 not msgpack", encoding=ENC)
        rig.wait_zero_after(at, "the malformed command's zero")
        assert rig.first_zero_reason(at) == "malformed"  # at once, not by the timeout
        state = rig.state()
        assert (state.zero, state.dropped) == ("malformed", 1)


def test_an_estop_zeroes_within_the_bound_is_latched_and_a_go_releases_it(rig: Rig) -> None:
    with arm_with_agent(rig):
        sent = rig.estop(engaged=True)
        took = rig.wait_zero_after(sent, "the e-stop's zero")
        print(f"e-stop -> zero at the base: {took * 1e3:.1f} ms")
        assert rig.first_zero_reason(sent) == "estopped"  # at once, not by the timeout
        for k in range(100, 110):  # commands keep coming: zeros still
            rig.cmd(k)
        wait_until(lambda: any(c.frame_seq == 109 for _, c in rig.commands()), 10.0, "answers")
        assert not rig.drives(sent + took)
        assert (rig.state().armed, rig.state().zero) == (False, "estopped")
        released = rig.estop(engaged=False)
        wait_until(lambda: rig.state().armed, 10.0, "the go")
        k = 200

        def driving() -> bool:
            nonlocal k
            k += 1
            rig.cmd(k)
            return rig.drives(released)

        wait_until(driving, 10.0, "the base to drive again")


def answered(rig: Rig, k: int) -> float | None:
    """The wall time the base first got frame ``k``'s answer, or None."""
    return min((t for t, c in rig.commands() if c.frame_seq == k), default=None)


def answers_after(rig: Rig, count: int) -> list[Command]:
    """Commands put one by one until the base has answered ``count`` of them (each answer
    waited for before the next command is put): those answers."""
    answers: list[Command] = []
    for k in range(10_001, 10_001 + count):
        rig.cmd(k)
        wait_until(partial(lambda k: answered(rig, k) is not None, k), 10.0, f"frame {k}")
        answers.extend(c for _, c in rig.commands() if c.frame_seq == k)
    return answers


def test_an_estop_for_another_robot_does_nothing(rig: Rig) -> None:
    with arm_with_agent(rig):
        seq = rig.state().estop_seq
        rig.estop(engaged=True, robots=("r2",))
        # The commands after the stop for r2 still drive r1 (a guard that obeyed it would
        # answer each with an "estopped" zero that keeps its frame).
        answers = answers_after(rig, 5)
        assert [(c.v, c.w) for c in answers] == [(0.1, 0.2)] * len(answers), answers
        state = rig.state()
        assert (state.armed, state.zero, state.estop_seq) == (True, "", seq)
        rig.estop(engaged=False, robots=("r2",))
        seq = rig.state().estop_seq
        rig.estop(engaged=True, robots=("r2", ROBOT))
        wait_until(lambda: rig.state().estop_seq > seq, 10.0, "the e-stop naming r1")
        assert rig.state().zero == "estopped"


def test_a_restarted_guard_comes_back_disarmed(rig: Rig) -> None:
    with arm_with_agent(rig):
        assert rig.state().armed
        rig.guard.kill_group()
        rig.guard = rig.start_guard()
        state = rig.state()
        assert (state.armed, state.zero, state.estop_seq) == (False, "disarmed", -1)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_sends_a_last_zero_and_exits_0(rig: Rig, signum: int) -> None:
    with arm_with_agent(rig):
        at = time.time()
        assert rig.guard.stop(signum) == 0
        assert rig.first_zero_after(at) is not None
        assert rig.commands()[-1][1].v == 0.0


def test_a_10khz_flood_of_commands_leaves_the_output_rate_bounded_and_counts_the_excess(
    rig: Rig, spawn: Spawn, router: str
) -> None:
    rig.estop(engaged=False)
    wait_until(lambda: rig.state().armed, 10.0, "the go")
    flood = spawn(["-m", "lab.bench.fake_agent", router, rig.fleet, ROBOT, "10000"])
    wait_until(lambda: rig.drives(0.0), START, "the flood at the base")
    wait_until(lambda: rig.state().excess > 1000, 30.0, "the excess counted")
    start_state, start = rig.state(), time.time()
    wait_until(
        lambda: sum(1 for t, _ in rig.commands() if t >= start) >= 100,
        30.0,
        "100 outputs at the base to count in",
    )
    end_state = rig.state()
    flood.kill_group()
    # The guard's output rate by its own ``sent`` stamps (its clock, not delivery's jitter).
    sent = sorted(c.sent for t, c in rig.commands() if t >= start)[:100]
    rate = (len(sent) - 1) / (sent[-1] - sent[0])
    received = end_state.forwarded - start_state.forwarded
    excess = end_state.excess - start_state.excess
    print(
        f"flood: base {rate:.0f} Hz, {received} forwarded, {excess} excess in "
        f"{sent[-1] - sent[0]:.1f} s"
    )
    assert rate <= 2 * RATE * 1.1 + 5  # an upper bound: a loaded machine only lowers it
    assert excess > 10 * received  # the flood was well above the output rate, and counted


def test_the_command_line_fleet_up_uses_works_and_speed_scales_the_rate(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str
) -> None:
    """``robot-guard FILE --robot ID --connect ENDPOINT --fleet NAME --speed K``, as ``fleet up``
    starts it: it joins, answers, and its heartbeat (with no agent: its zeros) is the frame
    rate times K over HEARTBEAT_PERIODS: one output per missed period."""
    with Recorder(bus, keys.base(fleet_name, "r2")) as base:
        argv = ["-m", "robot_guard", str(PAIR), "--robot", "r2", "--connect", router]
        spawn([*argv, "--fleet", fleet_name, "--speed", "2"])
        wait_until(lambda: len(base) >= 50, START, "the guard's zeros")
        start = len(base)
        wait_until(lambda: len(base) >= start + 200, 30.0, "200 more")
        decoder = msgspec.msgpack.Decoder(Command)
        sent = [decoder.decode(s.payload).sent for s in base.samples()[start : start + 200]]
    # By the guard's own ``sent`` stamps: its clock's rate, not the delivery's jitter.
    rate = (len(sent) - 1) / (max(sent) - min(sent))
    heartbeat = 2 * RATE / HEARTBEAT_PERIODS
    print(f"--speed 2: heartbeat {rate:.1f} Hz (expected {heartbeat:g})")
    # Generous below (a loaded machine makes the loop late), yet above --speed 1's 0.5x.
    assert heartbeat * 0.7 <= rate <= heartbeat * 1.2


@pytest.mark.parametrize("hosted", [[], ["--robot", "r2"]], ids=["alone", "hosted"])
def test_realtime_raises_the_threads_that_run_the_guard_and_no_other(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, hosted: list[str]
) -> None:
    need_fifo(6)
    rig = Rig(spawn, router, bus, fleet_name, ["--realtime", "6", *hosted])
    try:
        with arm_with_agent(rig):  # commands, a go and the clock's zeros: every thread ran
            threads = thread_policies(rig.guard.pid)
        raised = {tid for tid, policy in threads.items() if policy == (os.SCHED_FIFO, 6)}
        assert rig.guard.pid in raised  # the clock loop
        assert len(raised) >= 2  # and the thread Zenoh runs the commands' callback in
        assert any(policy == (os.SCHED_OTHER, 0) for policy in threads.values())  # Zenoh's own
    finally:
        rig.close()


def test_a_command_beyond_the_limits_reaches_the_base_clamped_and_counted(rig: Rig) -> None:
    """The lab's finding: v = 5, w = 20 on robots/r1/cmd reached r1/base unchanged. The guard
    now scales it into pair.toml's 0.26 m/s and 1.82 rad/s (the same arc) and counts it."""
    token = arm_with_agent(rig)
    try:
        since = time.time()
        k = 1000

        def clamped_heard() -> bool:
            nonlocal k
            k += 1
            rig.cmd(k, v=5.0, w=20.0)
            return any(t >= since and c.frame_seq >= 1000 for t, c in rig.commands())

        wait_until(clamped_heard, 10.0, "the base to get the fast command")
        fast = [c for t, c in rig.commands() if t >= since and c.frame_seq >= 1000]
        assert all(abs(c.v) <= 0.26 and abs(c.w) <= 1.82 for c in fast), fast
        assert any(c.v > 0.0 for c in fast)
        wait_until(lambda: rig.state().clamped >= 1, 10.0, "the clamped count")
    finally:
        token.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stubs


def test_a_command_ahead_of_the_frames_is_refused_and_the_robot_drives_on(rig: Rig) -> None:
    """One forged frame_seq far ahead of the frames heard neither drives nor stops the robot."""
    token = arm_with_agent(rig)  # its commands (frame_seq 1, 2, ...) are behind frame 100
    frame = encode(Frame(seq=100, stamp=2.0, bodies=[]))
    try:
        # Until the guard has heard frame 100 it has nothing to refuse against, and Zenoh
        # orders samples per key, not across keys (a fresh clone's CI run forwarded the forged
        # command): so the frame and a still probe far ahead, until a probe is refused.
        probe = 987654000

        def frame_heard() -> bool:
            nonlocal probe
            probe += 1
            rig.bus.put(keys.frame(rig.fleet), frame, encoding=ENC)
            still = Command(seq=1, stamp=2.0, frame_seq=probe, v=0.0, w=0.0)
            rig.bus.put(keys.cmd(rig.fleet, ROBOT), encode(still), encoding=ENC)
            time.sleep(0.05)
            return rig.state().refused >= 1

        wait_until(frame_heard, 10.0, "the guard to hear frame 100")
        refused = rig.state().refused
        forged = Command(seq=1, stamp=2.0, frame_seq=987654321, v=0.2, w=0.0)
        rig.bus.put(keys.cmd(rig.fleet, ROBOT), encode(forged), encoding=ENC)
        wait_until(lambda: rig.state().refused > refused, 10.0, "the forged command refused")
        since = time.time()
        k = 50

        def driving_on() -> bool:
            nonlocal k
            k += 1
            rig.cmd(k)
            return rig.drives(since)

        wait_until(driving_on, 10.0, "the base to drive on after the forged command")
        # The later commands came after the forged one on its key, so it has been judged.
        assert not any(c.frame_seq == 987654321 for _, c in rig.commands())
    finally:
        token.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stubs
