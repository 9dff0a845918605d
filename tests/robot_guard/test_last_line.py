"""The guard as the last line (robot_guard.guard), on an injected clock: the deadman on the
e-stop latch, a stop learnt from the latch, the re-arm under the same go only, the speed
limits, and the commands that run ahead of the frames."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleet.wire.messages import Command, EStop, Latch
from robot_guard.guard import HEARTBEAT_PERIODS, RELINK, Guard, ToBase

RATE = 50.0
LINK = 0.5  # s, the deadman's timeout in these tests
V_MAX, W_MAX = 0.26, 1.82  # TurtleBot3 Waffle Pi


def cmd(frame_seq: int, v: float = 0.1, w: float = 0.2, stamp: float | None = None) -> Command:
    at = frame_seq * 0.02 if stamp is None else stamp
    return Command(seq=frame_seq, stamp=at, frame_seq=frame_seq, v=v, w=w)


def go(seq: int, robots: list[str] | None = None) -> EStop:
    return EStop(seq=seq, stamp=0.0, engaged=False, robots=robots or [])


def stop(seq: int, robots: list[str] | None = None) -> EStop:
    return EStop(seq=seq, stamp=0.0, engaged=True, robots=robots or [], why="test stop")


def latch(*stops: EStop) -> Latch:
    return Latch(fleet="f", stops=list(stops))


def linked_guard(robot: str = "r1") -> Guard:
    """Armed under go seq 10 at t = 0, the latch heard at t = 0 and holding that go."""
    g = Guard(robot, rate=RATE, timeout=0.25, start=0.0, link_timeout=LINK)
    g.tick(0.0)
    g.on_agent(True, 0.0)
    g.on_estop(go(10), 0.0)
    g.on_latch(latch(go(10)), 0.0)
    return g


def beats(g: Guard, held: Latch, start: float, end: float, period: float = 0.05) -> None:
    """The latch heard every ``period`` s from ``start`` to ``end``, and once more (rounding)."""
    for k in range(round((end - start) / period) + 2):
        g.on_latch(held, start + k * period)


def test_with_the_latch_heard_an_armed_guard_drives() -> None:
    g = linked_guard()
    beats(g, latch(go(10)), 0.05, 1.0)
    assert (g.why, g.link, g.links_lost) == ("go", True, 0)  # the go's, nothing lost
    out = g.on_command(cmd(50), 1.0)
    assert out is not None
    assert (out.v, out.zero) == (0.1, "")


def test_no_latch_for_the_link_timeout_zeroes_and_disarms_from_the_clock() -> None:
    g = linked_guard()
    g.on_command(cmd(1), 0.1)
    assert g.wake_at() <= LINK  # the clock loop wakes for the deadman
    g.tick(0.49)  # the command's timeout, not the deadman
    assert (g.armed, g.zero) == (True, "timeout")
    g.tick(LINK)  # exactly the link timeout: not yet
    assert (g.armed, g.link) == (True, True)
    out = g.tick(LINK + 0.01)
    assert out is not None
    assert (out.v, out.w, out.zero) == (0.0, 0.0, "link")
    assert (g.armed, g.link, g.links_lost) == (False, False, 1)
    assert "link lost" in g.why


def test_the_deadman_is_a_wake_up() -> None:
    g = Guard("r1", rate=1.0, start=0.0, link_timeout=LINK)  # heartbeat after 2 s
    g.tick(0.0)
    g.on_latch(latch(), 0.3)
    assert g.wake_at() == pytest.approx(0.3 + LINK)


def deadman_guard() -> Guard:
    """Linked, armed, frames heard; its last output a zero (malformed) at 0.495, just before
    its deadman (the latch last heard at 0)."""
    g = Guard("r1", rate=RATE, start=0.0, link_timeout=LINK, frame_allowance=50)
    g.on_agent(True, 0.0)
    g.on_estop(go(10), 0.0)
    g.on_latch(latch(go(10)), 0.0)
    g.on_frame(100, 2.0, 0.0)
    assert g.on_command(None, 0.495) is not None
    return g


@pytest.mark.parametrize(
    "event",
    [
        lambda g, t: g.on_command(cmd(987654321, stamp=2.0), t),  # refused: ahead of frames
        lambda g, t: g.on_agent(True, t),  # no change
        lambda g, t: g.on_estop(stop(20, ["r2"]), t),  # another robot's
        lambda g, t: g.on_estop(go(5), t),  # older than the last applied
        lambda g, t: g.on_frame(101, 2.02, t),
        lambda g, t: g.tick(t),  # the clock
    ],
    ids=["refused-command", "same-agent", "other-robot-estop", "old-estop", "frame", "tick"],
)
def test_every_event_checks_the_deadman_first_and_zeroes_at_once(
    event: Callable[[Guard, float], ToBase | None],
) -> None:
    """Even one that changes nothing else, inside the slot of the last output (a zero, so no
    stop that would go out anyway); the clock runs on after it."""
    g = deadman_guard()
    out = event(g, 0.501)
    assert out is not None
    assert (out.v, out.w, out.zero, g.link, g.armed) == (0.0, 0.0, "link", False, False)
    assert g.tick(0.501 + HEARTBEAT_PERIODS / RATE) is not None  # its heartbeat


def test_a_resumed_guard_zeroes_before_it_passes_a_queued_command() -> None:
    """Frozen 12 s: the first thing it does on waking is a command queued during the freeze;
    the deadman is checked first, so the command never drives."""
    g = linked_guard()
    g.on_command(cmd(1), 0.01)
    out = g.on_command(cmd(2), 12.0)
    assert out is not None
    assert out.zero == "link"
    assert g.forwarded == 1  # only the command before the freeze


def test_a_burst_of_queued_heartbeats_does_not_bring_the_link_back() -> None:
    g = linked_guard()
    g.tick(1.0)  # the link went
    for k in range(20):  # heartbeats queued during a freeze, delivered within 2 ms
        g.on_latch(latch(go(10)), 1.0 + k * 1e-4)
    assert (g.link, g.armed) == (False, False)
    before = g.forwarded
    g.on_command(cmd(60), 1.003)
    out = g.tick(1.05)
    assert out is not None
    assert (out.zero, g.forwarded) == ("link", before)


def test_the_link_back_re_arms_under_the_same_go() -> None:
    g = linked_guard()
    g.tick(1.0)
    assert g.zero == "link"
    beats(g, latch(go(10)), 2.0, 2.0 + RELINK)
    assert (g.link, g.armed) == (True, True)
    assert "armed under go seq 10" in g.why
    out = g.on_command(cmd(200), 2.3)
    assert out is not None
    assert out.zero == ""
    g.tick(3.0)  # lost again: counted again
    assert (g.link, g.links_lost) == (False, 2)


def test_a_second_gap_while_the_link_comes_back_starts_the_relink_afresh() -> None:
    """Heard for less than RELINK, then nothing for longer than the link timeout (a second
    freeze): the heartbeats before the gap do not count, the link comes back RELINK s after."""
    g = linked_guard()
    g.tick(1.0)  # the link went
    beats(g, latch(go(10)), 2.0, 2.1)
    assert not g.link
    g.on_latch(latch(go(10)), 3.0)  # 0.85 s without a heartbeat
    assert not g.link
    beats(g, latch(go(10)), 3.05, 3.0 + RELINK)
    assert (g.link, g.armed) == (True, True)


def test_a_gap_of_exactly_the_link_timeout_is_no_gap_while_the_link_comes_back() -> None:
    """As for the deadman (a loss only past ``link_timeout``), so for the relink window."""
    g = linked_guard()
    g.tick(1.0)
    g.on_latch(latch(go(10)), 2.0)
    g.on_latch(latch(go(10)), 2.0 + LINK)  # exactly LINK later: the window holds
    assert (g.link, g.armed) == (True, True)


def test_the_link_comes_back_at_relink_s_not_one_heartbeat_later() -> None:
    g = Guard("r1", rate=RATE, start=0.0, link_timeout=0.1)
    g.on_estop(go(10), 0.0)
    g.on_latch(latch(go(10)), 0.0)
    g.tick(0.15)  # the link went
    for t in (0.25, 0.3, 0.35, 0.4):
        g.on_latch(latch(go(10)), t)
    assert not g.link
    g.on_latch(latch(go(10)), 0.45)  # exactly RELINK after 0.25
    assert (0.45 - 0.25, g.link) == (RELINK, True)


def test_a_stop_from_the_latch_goes_out_at_once_after_a_zero() -> None:
    """A change of the e-stop never waits for the slot, even when the base is at zero."""
    g = linked_guard()
    assert g.tick(1.0) is not None  # the link's zero, at 1.0
    out = g.on_latch(latch(go(10), stop(20)), 1.001)
    assert out is not None
    assert (out.zero, g.estop_seq) == ("estopped", 20)


def test_a_frame_heard_after_the_link_timeout_zeroes_at_once() -> None:
    """Every event checks the deadman first, a mocap frame too; inside the slot of the last
    output (a zero: no stop that would go out anyway), and the clock runs on after it."""
    g = linked_guard()
    assert g.on_command(None, 0.495) is not None  # a malformed zero at 0.495
    out = g.on_frame(1, 0.02, 0.501)
    assert out is not None
    assert (out.zero, g.link, g.armed) == ("link", False, False)
    assert g.tick(0.501 + 0.04) is not None  # its heartbeat, a missed period later


def test_a_stop_missed_during_the_cut_is_applied_from_the_latch() -> None:
    g = linked_guard()
    g.tick(1.0)
    beats(g, latch(go(10), stop(20)), 2.0, 2.0 + RELINK)
    assert (g.estopped, g.armed, g.estop_seq, g.zero) == (True, False, 20, "estopped")
    out = g.on_command(cmd(300), 2.5)
    assert out is not None
    assert out.zero == "estopped"


def test_a_stop_in_the_latch_is_applied_even_without_a_cut() -> None:
    """The operator's put never reached this guard, but the latch's heartbeat does."""
    g = linked_guard()
    out = g.on_latch(latch(stop(11, ["r1"])), 0.05)
    assert out is not None
    assert (out.zero, g.estop_seq) == ("estopped", 11)


def test_a_go_missed_during_the_cut_does_not_arm() -> None:
    g = linked_guard()
    g.tick(1.0)
    beats(g, latch(go(30)), 2.0, 2.0 + RELINK)  # a newer go this guard never confirmed
    assert (g.link, g.armed, g.zero) == (True, False, "disarmed")
    assert g.why == "link lost; latch now at seq 30: a new fleet go arms it"


def test_an_empty_latch_after_a_router_restart_does_not_arm() -> None:
    g = linked_guard()
    g.tick(1.0)
    beats(g, latch(), 2.0, 2.0 + RELINK)
    assert (g.link, g.armed) == (True, False)
    assert g.why == "link lost; the latch holds no go for it: a new fleet go arms it"


def test_the_latch_never_arms_a_guard_that_was_not_armed() -> None:
    g = Guard("r1", rate=RATE, start=0.0, link_timeout=LINK)
    g.on_agent(True, 0.0)
    beats(g, latch(go(10)), 0.0, 1.0)
    out = g.on_command(cmd(20), 1.0)
    assert out is not None
    assert (g.armed, out.zero) == (False, "disarmed")


def test_a_go_heard_while_the_link_is_down_waits_for_the_link() -> None:
    g = linked_guard()
    g.tick(1.0)
    g.on_estop(go(40), 1.1)  # the operator's go reaches it, the latch does not yet
    out = g.on_command(cmd(100), 1.15)
    assert g.armed
    assert out is not None
    assert out.zero == "link"
    beats(g, latch(go(40)), 1.2, 1.2 + RELINK)
    out = g.on_command(cmd(101), 1.5)
    assert out is not None
    assert out.zero == ""


def test_a_guard_without_a_link_timeout_has_no_deadman() -> None:
    g = Guard("r1", rate=RATE, start=0.0)
    g.on_agent(True, 0.0)
    g.on_estop(go(1), 0.0)
    out = g.on_command(cmd(1), 100.0)
    assert out is not None
    assert out.zero == ""


def test_a_command_beyond_the_limits_is_scaled_into_them_on_its_arc() -> None:
    g = Guard("r1", rate=RATE, start=0.0, v_max=V_MAX, w_max=W_MAX)
    g.on_agent(True, 0.0)
    g.on_estop(go(1), 0.0)
    out = g.on_command(cmd(1, v=5.0, w=20.0), 0.1)
    assert out is not None
    assert abs(out.v) <= V_MAX
    assert abs(out.w) <= W_MAX
    assert out.v / out.w == pytest.approx(5.0 / 20.0)  # the same arc, slower
    assert g.clamped == 1
    assert g.state().clamped == 1


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(st.lists(st.tuples(finite, finite, st.floats(min_value=0.0, max_value=0.05)), max_size=60))
def test_nothing_above_the_limits_reaches_the_base(
    stream: list[tuple[float, float, float]],
) -> None:
    g = Guard("r1", rate=RATE, start=0.0, v_max=V_MAX, w_max=W_MAX)
    g.on_agent(True, 0.0)
    g.on_estop(go(1), 0.0)
    t, outs = 0.0, []
    for k, (v, w, dt) in enumerate(stream):
        t += dt
        outs.append(g.on_command(cmd(k, v=v, w=w), t))
        outs.append(g.tick(t))
    sent = [o for o in outs if o is not None]
    assert all(abs(o.v) <= V_MAX and abs(o.w) <= W_MAX for o in sent)
    over = sum(1 for v, w, _ in stream if abs(v) > V_MAX or abs(w) > W_MAX)
    assert g.clamped == over


def frame_guard() -> Guard:
    g = Guard("r1", rate=RATE, start=0.0, frame_allowance=50, stamp_allowance=1.0)
    g.on_agent(True, 0.0)
    g.on_estop(go(1), 0.0)
    return g


def test_a_command_ahead_of_the_frames_is_refused_and_changes_nothing() -> None:
    g = frame_guard()
    assert g.on_frame(100, 2.0, 0.0) is None  # a frame alone sends nothing
    driving = g.on_command(cmd(100, stamp=2.0), 0.01)
    assert driving is not None
    assert driving.zero == ""
    assert g.on_command(cmd(987654321, v=0.2, stamp=2.0), 0.02) is None
    assert g.on_command(cmd(101, v=0.2, stamp=1e9), 0.03) is None  # a stamp far ahead
    assert g.refused == 2
    assert g.state().refused == 2
    later = g.on_command(cmd(101, v=0.15, stamp=2.02), 0.04)  # the agent's next one
    assert later is not None
    assert (later.v, later.frame_seq) == (0.15, 101)


def test_a_command_a_little_ahead_of_the_frames_heard_passes() -> None:
    """The agent may answer a frame before the guard hears it: the allowance."""
    g = frame_guard()
    g.on_frame(100, 2.0, 0.0)
    out = g.on_command(cmd(103, stamp=2.06), 0.01)
    assert out is not None
    assert out.zero == ""
    assert g.refused == 0


def test_the_bound_is_inclusive_and_holds_from_frame_0() -> None:
    g = frame_guard()
    g.on_frame(0, 2.0, 0.0)
    passed = g.on_command(cmd(50, stamp=3.0), 0.01)  # 50 frames and 1 s ahead: the allowance
    assert passed is not None
    assert passed.frame_seq == 50
    assert g.on_command(cmd(51, stamp=2.5), 0.1) is None
    assert g.on_command(cmd(40, stamp=3.0 + 1e-9), 0.2) is None
    assert g.refused == 2


def test_a_turn_beyond_w_max_slows_the_speed_on_the_same_arc() -> None:
    g = Guard("r1", rate=RATE, start=0.0, v_max=V_MAX, w_max=W_MAX)
    g.on_agent(True, 0.0)
    g.on_estop(go(1), 0.0)
    out = g.on_command(cmd(1, v=0.2, w=-20.0), 0.1)  # w is the one over its limit
    assert out is not None
    assert out.v == pytest.approx(0.2 * W_MAX / 20.0)
    assert out.w == pytest.approx(-W_MAX)


def test_before_any_frame_there_is_no_bound() -> None:
    g = frame_guard()
    out = g.on_command(cmd(5000), 0.01)
    assert out is not None
    assert out.zero == ""


def test_bad_limits_are_refused() -> None:
    with pytest.raises(ValueError, match="v_max"):
        Guard("r1", rate=RATE, v_max=0.0)
    with pytest.raises(ValueError, match="link_timeout"):
        Guard("r1", rate=RATE, link_timeout=math.nan)
