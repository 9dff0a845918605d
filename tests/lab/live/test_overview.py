"""``fleet status``'s table from what arrived (lab.live.overview): each reason a robot is
flagged, the processes, the latency and rates, and the lines on screen. No Zenoh, no clock."""

from __future__ import annotations

from collections.abc import Callable

import msgspec
import pytest

from fleet.wire.messages import Body, Command, Frame, GuardState, Status, Telemetry
from lab.live.overview import (
    STALE_COMMAND,
    RobotRow,
    Snapshot,
    Tracker,
    flagged,
    lines,
    process_rows,
    rate,
    robot_rows,
)

ROBOTS = ("r1", "r2", "r3")
H = "0123456789ab"  # the bridge's fleet-file hash
OTHER = "ba9876543210"
NOW = 10.0
WALL = 1_700_000_000.0  # the wall clock of frame 0's sent


def frame(seq: int, robots: tuple[str, ...] = ROBOTS, **changes: object) -> Frame:
    bodies = [Body(id=r, kind="robot", x=float(k), y=0.0) for k, r in enumerate(robots)]
    fields: dict[str, object] = {
        "seq": seq,
        "stamp": seq * 0.02,
        "bodies": [*bodies, Body(id="t1", kind="target", x=0.0, y=0.0)],
        "sent": WALL + seq * 0.02,
        "active": list(robots),
        "team_hash": H,
    }
    fields.update(changes)
    return Frame(**fields)  # type: ignore[arg-type]


def fleet(
    robots: tuple[str, ...] = ROBOTS,
    team: tuple[str, ...] | None = None,
    team_hash: str = "",
    frame_of: Callable[[int], Frame] | None = None,
    status: Status = "ok",
) -> Tracker:
    """A healthy fleet heard for 2 s at 50 Hz up to NOW: tokens, armed guards, a frame and a
    command (3 ms after it, by the senders' clocks) from every agent at each tick."""
    t = Tracker(team, team_hash)
    for r in robots:
        t.on_agent_token(r, True)
        t.on_guard_token(r, True)
        t.on_guard_state(NOW - 1.0, GuardState(robot=r, armed=True, zero="", why="go", sent=1.0))
    for seq in range(100):
        at = NOW - 2.0 + (seq + 1) * 0.02
        f = frame_of(seq) if frame_of is not None else frame(seq, robots=robots)
        t.on_frame(at, f)
        t.on_truth(at)
        for r in robots:
            sent = f.sent + 0.003
            t.on_command(
                at, r, Command(seq=seq, stamp=f.stamp, frame_seq=seq, v=0.1, w=-0.2, sent=sent)
            )
            t.on_telemetry(
                at,
                Telemetry(
                    robot=r, seq=seq, frame_seq=seq, stamp=f.stamp, status=status, team_hash=H
                ),
            )
    return t


def rows(t: Tracker, now: float = NOW) -> dict[str, RobotRow]:
    return {row.robot: row for row in robot_rows(t.snapshot(now))}


def test_a_healthy_fleet_flags_nothing() -> None:
    t = fleet()
    snap = t.snapshot(NOW)
    got = rows(t)
    assert list(got) == list(ROBOTS)
    assert all(r.flags == () for r in got.values())
    r1 = got["r1"]
    assert (r1.agent, r1.guard, r1.arm, r1.mocap, r1.active) == ("up", "up", "armed", "ok", "yes")
    assert (r1.command, r1.latency, r1.fleet_file) == ("+0.10 -0.20 0.0s", "3.0 ms", H)
    assert not flagged(snap)
    assert [p.flags for p in process_rows(snap)] == [(), (), ()]
    assert process_rows(snap)[0].state == f"50.0 Hz, 4 bodies, fleet file {H}"
    assert process_rows(snap)[1].state == "truth at 50.0 Hz"
    assert process_rows(snap)[2].state == "not running"


def _estop(t: Tracker) -> None:
    t.on_guard_state(
        NOW, GuardState(robot="r2", armed=False, zero="estopped", why="hands off", sent=2.0)
    )


def _disarmed(t: Tracker) -> None:
    t.on_guard_state(
        NOW, GuardState(robot="r2", armed=False, zero="disarmed", why="guard started", sent=2.0)
    )


@pytest.mark.parametrize(
    ("change", "arm", "reason"),
    [
        (lambda t: t.on_agent_token("r2", False), "armed", "agent not alive"),
        (lambda t: t.on_guard_token("r2", False), "-", "guard not alive"),
        (_estop, "ESTOP", "e-stopped: hands off"),
        (_disarmed, "disarmed", "not armed: guard started"),
    ],
    ids=["agent dead", "guard dead", "e-stopped", "not armed"],
)
def test_a_robot_is_flagged_for_its_agent_and_guard(
    change: Callable[[Tracker], None], arm: str, reason: str
) -> None:
    t = fleet()
    change(t)
    got = rows(t)
    assert got["r2"].flags == (reason,)
    assert got["r2"].arm == arm
    assert got["r1"].flags == got["r3"].flags == ()
    assert flagged(t.snapshot(NOW))


def test_a_guard_that_gave_no_state_is_flagged() -> None:
    t = fleet(robots=("r1", "r2"))
    t.on_guard_token("r3", True)
    t.on_agent_token("r3", True)
    assert rows(t)["r3"].flags[0] == "no state from its guard"
    assert rows(t)["r3"].arm == "?"


def test_an_older_guard_state_does_not_replace_a_newer_one() -> None:
    t = fleet()
    _estop(t)
    t.on_guard_state(NOW, GuardState(robot="r2", armed=True, zero="", sent=1.5))  # late reply
    assert rows(t)["r2"].arm == "ESTOP"


@pytest.mark.parametrize(
    ("frame_of", "mocap", "active", "reasons"),
    [
        (
            lambda seq: frame(seq, robots=("r1", "r3"), active=["r1", "r3"]),
            "absent",
            "no",
            ("not in the latest frame", "not active in the formation"),
        ),
        (
            lambda seq: msgspec.structs.replace(
                frame(seq),
                bodies=[
                    b if b.id != "r2" else Body(id="r2", kind="robot", x=0, y=0, valid=False)
                    for b in frame(seq).bodies
                ],
            ),
            "occluded",
            "yes",
            ("occluded in mocap",),
        ),
        (
            lambda seq: frame(seq, active=["r1", "r3"]),
            "ok",
            "no",
            ("not active in the formation",),
        ),
        (lambda seq: frame(seq, active=None), "ok", "-", ()),
    ],
    ids=["absent", "occluded", "not active", "no active list"],
)
def test_a_robot_is_flagged_for_what_the_latest_frame_says(
    frame_of: Callable[[int], Frame], mocap: str, active: str, reasons: tuple[str, ...]
) -> None:
    got = rows(fleet(frame_of=frame_of))["r2"]
    assert (got.mocap, got.active, got.flags) == (mocap, active, reasons)


def test_commands_older_than_the_limit_are_stale() -> None:
    t = fleet()
    later = NOW + STALE_COMMAND + 0.3  # nothing more came: every robot's command is old
    got = rows(t, later)
    assert got["r1"].flags == ("no command for 0.8 s",)
    assert got["r1"].latency == "-"
    assert rows(t, NOW + STALE_COMMAND - 0.01)["r1"].flags == ()
    assert process_rows(t.snapshot(NOW + 2.5))[0].flags == ("no frames from the bridge",)


def test_a_robot_without_any_command_is_flagged() -> None:
    t = fleet(robots=("r1", "r2"), frame_of=frame)  # r3 is in the frames, and active
    t.on_agent_token("r3", True)
    t.on_guard_token("r3", True)
    t.on_guard_state(NOW, GuardState(robot="r3", armed=True, zero="", sent=1.0))
    assert rows(t)["r3"].flags == ("no command from its agent",)


def test_an_agent_that_says_it_stops_is_flagged() -> None:
    got = rows(fleet(status="fault"))["r1"]
    assert got.flags == ("agent says fault",)
    assert rows(fleet(status="estopped"))["r1"].flags == ()  # the guard's, flagged from it


def test_a_fleet_file_hash_other_than_the_bridge_s_is_flagged() -> None:
    t = fleet()
    t.on_telemetry(
        NOW, Telemetry(robot="r2", seq=1, frame_seq=1, stamp=0, status="ok", team_hash=OTHER)
    )
    t.on_guard_state(NOW, GuardState(robot="r3", armed=True, zero="", sent=3.0, team_hash=OTHER))
    got = rows(t)
    assert got["r2"].flags == (f"fleet file differs from the bridge's (agent {OTHER} != {H})",)
    assert got["r2"].fleet_file == OTHER
    assert got["r3"].flags == (f"fleet file differs from the bridge's (guard {OTHER} != {H})",)
    assert got["r3"].fleet_file == f"{H}/{OTHER}"
    assert got["r1"].flags == ()


def test_without_the_bridge_s_hash_the_team_file_s_or_each_other_s() -> None:
    no_hash: Callable[[int], Frame] = lambda seq: frame(seq, team_hash="")  # noqa: E731
    t = fleet(frame_of=no_hash, team=ROBOTS, team_hash=OTHER)
    assert rows(t)["r1"].flags == (f"fleet file differs from --team's (agent {H} != {OTHER})",)
    t = fleet(frame_of=no_hash)
    assert rows(t)["r1"].flags == ()  # agent H, guard unknown: nothing to compare
    t.on_guard_state(NOW, GuardState(robot="r1", armed=True, zero="", sent=3.0, team_hash=OTHER))
    assert rows(t)["r1"].flags == (f"agent and guard run different fleet files ({H} != {OTHER})",)
    assert process_rows(t.snapshot(NOW))[0].state.endswith("fleet file none (no --team)")


def test_the_team_s_robots_come_first_in_its_order_even_when_silent() -> None:
    t = fleet(robots=("r10", "r2", "r1"))
    assert list(rows(t)) == ["r1", "r2", "r10"]  # natural order when no team
    t = fleet(robots=("r1", "r2"), team=("r9", "r2", "r1"))
    got = rows(t)
    assert list(got) == ["r9", "r2", "r1"]
    assert got["r9"].flags[:2] == ("agent not alive", "guard not alive")
    t = fleet(robots=("r1", "r2", "r7"), team=("r1", "r2"))
    assert rows(t)["r7"].flags == ("not in the --team file",)


def test_latency_is_the_command_s_sent_minus_its_frame_s() -> None:
    t = Tracker()
    t.on_frame(1.0, frame(5))
    t.on_command(
        1.1, "r1", Command(seq=1, stamp=0.1, frame_seq=5, v=0, w=0, sent=WALL + 0.1 + 0.0125)
    )
    t.on_command(1.1, "r2", Command(seq=1, stamp=0.1, frame_seq=4, v=0, w=0, sent=WALL + 1.0))
    snap = t.snapshot(1.1)
    # r2 answered a frame never heard here: no latency
    assert snap.latency == {"r1": pytest.approx(0.0125, abs=1e-6)}


def test_rates_from_arrivals() -> None:
    assert rate([0.0, 0.02, 0.04, 0.06]) == pytest.approx(50.0)
    assert rate([1.0]) is None
    assert rate([]) is None


def test_the_screen_marks_each_flagged_robot_and_ends_with_its_reasons() -> None:
    t = fleet()
    _estop(t)
    t.on_recorder_token(True)
    screen = lines(t.snapshot(NOW), "lab")
    assert screen[0] == "fleet lab: 3 robots, 1 flagged"
    assert screen[1].split() == [
        *("robot", "agent", "guard", "arm", "mocap", "active", "v", "w", "age"),
        *("latency", "fleet", "file", "why"),
    ]
    r2 = next(line for line in screen if line.split()[1:2] == ["r2"])
    assert r2.startswith("!")
    assert r2.endswith("e-stopped: hands off")
    r1 = next(line for line in screen if line.split()[:1] == ["r1"])
    assert r1.startswith(" ")
    assert screen[-3:] == [
        f"  bridge    50.0 Hz, 4 bodies, fleet file {H}",
        "  sim       truth at 50.0 Hz",
        "  recorder  recording",
    ]


def test_the_snapshot_is_a_copy() -> None:
    t = fleet()
    snap: Snapshot = t.snapshot(NOW)
    t.on_agent_token("r1", False)
    assert "r1" in snap.agents
    assert "r1" not in t.snapshot(NOW).agents


def test_hearing_nothing_says_where_to_look() -> None:
    snap = Tracker().snapshot(NOW)
    screen = lines(snap, "lab")
    assert screen[0] == "fleet lab: 0 robots, 0 flagged"
    assert (
        screen[-1] == "nothing heard from fleet lab: is it up, and are --connect and --fleet right?"
    )
    assert flagged(snap)  # the bridge sends no frames
    assert not lines(fleet().snapshot(NOW), "lab")[-1].startswith("nothing heard")


def _asked(t: Tracker, since: float) -> None:
    """fleet status asks the guards from ``since`` on; r1 and r3 answer just before NOW."""
    t.on_query(since)
    for r in ("r1", "r3"):
        t.on_guard_state(NOW - 0.1, GuardState(robot=r, armed=True, zero="", why="go", sent=5.0))


def test_a_guard_that_stops_answering_is_hung_not_armed() -> None:
    t = fleet()  # r2's last state came at NOW - 1.0
    _asked(t, NOW - 2.0)
    got = rows(t)
    assert (got["r2"].guard, got["r2"].arm) == ("HUNG", "?")
    assert got["r2"].flags == ("guard hung: no answer for 1.0 s",)
    assert (got["r1"].guard, got["r1"].arm, got["r1"].flags) == ("up", "armed", ())
    assert got["r3"].flags == ()
    assert flagged(t.snapshot(NOW))
    t.on_guard_state(NOW, GuardState(robot="r2", armed=True, zero="", why="go", sent=6.0))
    assert (rows(t)["r2"].guard, rows(t)["r2"].flags) == ("up", ())  # it answers again


def test_a_guard_that_never_answered_since_it_was_asked_is_hung() -> None:
    t = fleet(robots=("r1", "r2"))
    t.on_guard_token("r3", True)
    t.on_agent_token("r3", True)
    t.on_query(NOW - 0.3)  # asked, not yet HUNG_AFTER ago: no state yet
    assert (rows(t)["r3"].guard, rows(t)["r3"].arm) == ("up", "?")
    assert rows(t, NOW + 0.3)["r3"].guard == "HUNG"
    assert rows(t, NOW + 0.3)["r3"].flags[0] == "guard hung: no answer for 0.6 s"


def test_a_guard_whose_clock_loop_is_stuck_is_hung_though_it_answers() -> None:
    t = fleet()
    _asked(t, NOW - 2.0)
    stuck = GuardState(robot="r2", armed=True, zero="", why="go", sent=9.0, clock=8.2)
    t.on_guard_state(NOW, stuck)  # Zenoh's thread answered; the loop last turned 0.8 s before
    assert rows(t)["r2"].guard == "HUNG"
    assert rows(t)["r2"].flags == ("guard hung: its clock loop has not turned for 0.8 s",)
    turning = GuardState(robot="r2", armed=True, zero="", why="go", sent=9.5, clock=9.45)
    t.on_guard_state(NOW, turning)
    assert rows(t)["r2"].guard == "up"


def test_a_token_that_lapses_after_the_guard_went_silent_is_lost_not_dead() -> None:
    t = fleet()
    _asked(t, NOW - 12.0)
    t.on_guard_token("r2", False, NOW)  # 1 s after its last answer: a lease that ran out
    assert (rows(t)["r2"].guard, rows(t)["r2"].arm) == ("LOST", "-")
    assert rows(t)["r2"].flags == (
        "guard stopped answering before its token went (hung, or cut off)",
    )
    t.on_guard_token("r3", False, NOW - 0.05)  # went right after answering: it exited
    assert (rows(t)["r3"].guard, rows(t)["r3"].flags) == ("DEAD", ("guard not alive",))
    t.on_guard_token("r2", True, NOW)
    assert rows(t)["r2"].guard != "LOST"


def test_without_queries_a_guard_heard_a_while_ago_is_no_hang() -> None:
    t = fleet()  # states 1 s old, nobody asked: another user of the tracker
    assert all(r.guard == "up" for r in rows(t, NOW + 5.0).values())
