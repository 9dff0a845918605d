"""The active set, pure: tokens, guard states and frames in, the active robots out."""

from __future__ import annotations

import math

import pytest

from fleet.wire.messages import Body
from mocap_bridge.active import ActiveSet

TEAM = ("r1", "r2", "r3")
RATE = 50.0  # Hz, the frames' stamps step 1 / RATE


def _bodies(valid: dict[str, bool] | None = None, absent: tuple[str, ...] = ()) -> list[Body]:
    """r3, r1, r2 (not the team's order) and a target; ``valid`` marks some invalid."""
    valid = valid or {}
    out = []
    for robot in ("r3", "r1", "r2"):
        if robot in absent:
            continue
        ok = valid.get(robot, True)
        x = 1.0 if ok else math.nan
        out.append(Body(id=robot, kind="robot", x=x, y=0.0, valid=ok))
    return [*out, Body(id="t1", kind="target", x=0.0, y=0.0)]


def _ready(team: tuple[str, ...] | None = TEAM, **kwargs: float | bool) -> ActiveSet:
    """Every robot of ``TEAM`` with its agent and guard alive, armed."""
    active = ActiveSet(team, **kwargs)  # type: ignore[arg-type]
    for robot in TEAM:
        active.agent_token(robot, True)
        active.guard_token(robot, True)
        active.guard_state(robot, armed=True, sent=1.0)
    return active


def test_every_robot_alive_armed_and_seen_is_active_in_team_order() -> None:
    assert _ready().frame(_bodies(), 0.0) == ["r1", "r2", "r3"]


def test_without_a_team_the_robots_are_those_of_the_frames_in_first_seen_order() -> None:
    active = _ready(None)
    assert active.frame(_bodies(absent=("r2",)), 0.0) == ["r3", "r1"]
    assert active.frame(_bodies(), 0.02) == ["r3", "r1", "r2"]
    assert active.team == ["r3", "r1", "r2"]


def test_robots_outside_the_team_are_never_active() -> None:
    active = _ready(("r1", "r2"))
    active.agent_token("r3", True)
    assert active.frame(_bodies(), 0.0) == ["r1", "r2"]


@pytest.mark.parametrize(
    "lose",
    [
        lambda a: a.agent_token("r2", False),
        lambda a: a.guard_token("r2", False),
        lambda a: a.guard_state("r2", armed=False, sent=2.0),
    ],
    ids=["agent-token-gone", "guard-token-gone", "disarmed"],
)
def test_a_robot_without_its_agent_its_guard_or_arming_leaves_at_once(lose: object) -> None:
    active = _ready()
    assert active.frame(_bodies(), 0.0) == ["r1", "r2", "r3"]
    lose(active)  # type: ignore[operator]
    assert active.frame(_bodies(), 0.02) == ["r1", "r3"]


def test_nothing_is_active_before_the_tokens_and_states() -> None:
    active = ActiveSet(TEAM)
    assert active.frame(_bodies(), 0.0) == []
    active.agent_token("r1", True)
    assert active.frame(_bodies(), 0.02) == []  # no guard yet
    active.guard_token("r1", True)
    assert active.frame(_bodies(), 0.04) == []  # its guard has not said it is armed
    active.guard_state("r1", armed=True, sent=1.0)
    assert active.frame(_bodies(), 0.06) == ["r1"]


def test_without_guards_only_the_agents_and_the_bodies_count() -> None:
    active = ActiveSet(TEAM, guards=False)
    active.agent_token("r1", True)
    active.agent_token("r3", True)
    active.guard_state("r3", armed=False, sent=1.0)  # ignored
    assert active.frame(_bodies(), 0.0) == ["r1", "r3"]


def test_a_restarted_guard_is_not_armed_until_it_says_so() -> None:
    active = _ready()
    active.guard_token("r2", False)
    active.guard_token("r2", True)  # a new guard: its old state was forgotten
    assert active.frame(_bodies(), 0.0) == ["r1", "r3"]
    active.guard_state("r2", armed=True, sent=0.5)  # any state of the new guard counts
    assert active.frame(_bodies(), 0.02) == ["r1", "r2", "r3"]


def test_an_older_guard_state_does_not_undo_a_newer_one() -> None:
    active = _ready()
    active.guard_state("r2", armed=False, sent=5.0)
    active.guard_state("r2", armed=True, sent=4.0)  # a query's late answer
    assert active.frame(_bodies(), 0.0) == ["r1", "r3"]
    active.guard_state("r2", armed=True, sent=6.0)
    assert active.frame(_bodies(), 0.02) == ["r1", "r2", "r3"]


def _run(active: ActiveSet, frames: int, start: int, **gap: bool) -> list[list[str]]:
    """``frames`` frames from frame ``start`` with r2 invalid (``invalid``) or absent."""
    out = []
    for k in range(start, start + frames):
        if gap.get("invalid"):
            bodies = _bodies({"r2": False})
        elif gap.get("absent"):
            bodies = _bodies(absent=("r2",))
        else:
            bodies = _bodies()
        out.append(active.frame(bodies, k / RATE))
    return out


@pytest.mark.parametrize("how", ["invalid", "absent"])
def test_an_occlusion_shorter_than_drop_after_keeps_the_robot(how: str) -> None:
    active = _ready(drop_after=2.0)
    _run(active, 10, 0)
    during = _run(active, int(1.0 * RATE), 10, **{how: True})  # 1 s occluded
    assert all(a == ["r1", "r2", "r3"] for a in during)
    assert _run(active, 1, 60) == [["r1", "r2", "r3"]]


@pytest.mark.parametrize("how", ["invalid", "absent"])
def test_an_occlusion_longer_than_drop_after_drops_the_robot_then_takes_it_back(how: str) -> None:
    active = _ready(drop_after=2.01)  # not a multiple of the frame period: no rounding tie
    _run(active, 10, 0)  # last valid at frame 9, t = 0.18 s
    during = _run(active, int(5.0 * RATE), 10, **{how: True})  # frames 10 .. 259 occluded
    # in while unseen < 2.01 s: up to frame 109 (t = 2.18 s, 2.0 s unseen); out from 110 on
    left = [k for k, a in enumerate(during, start=10) if a == ["r1", "r3"]]
    kept = [k for k, a in enumerate(during, start=10) if a == ["r1", "r2", "r3"]]
    assert kept == list(range(10, 110))
    assert left == list(range(110, 260))
    assert _run(active, 1, 260) == [["r1", "r2", "r3"]]  # valid again: back at once


def test_a_robot_never_seen_valid_is_not_active() -> None:
    active = _ready()
    assert active.frame(_bodies({"r2": False}), 0.0) == ["r1", "r3"]
    assert active.frame(_bodies(absent=("r2",)), 0.02) == ["r1", "r3"]


def test_stamps_that_go_back_count_no_time_and_a_jump_ahead_counts_all_of_it() -> None:
    active = _ready(drop_after=2.0)
    active.frame(_bodies(), 10.0)
    assert active.frame(_bodies({"r2": False}), 11.0) == ["r1", "r2", "r3"]  # 1 s unseen
    # the source restarted: back to 0 s, no time passes; then 0.9 s more: still in
    assert active.frame(_bodies({"r2": False}), 0.0) == ["r1", "r2", "r3"]
    assert active.frame(_bodies({"r2": False}), 0.9) == ["r1", "r2", "r3"]
    assert active.frame(_bodies({"r2": False}), 1.1) == ["r1", "r3"]  # 2.1 s: out
    active.frame(_bodies(), 1.02)
    assert active.frame(_bodies({"r2": False}), 11.02) == ["r1", "r3"]  # a 10 s jump: out


def test_drop_after_zero_drops_an_invalid_robot_at_its_first_invalid_frame() -> None:
    active = _ready(drop_after=0.0)
    assert active.frame(_bodies(), 0.0) == ["r1", "r2", "r3"]
    assert active.frame(_bodies({"r2": False}), 0.0) == ["r1", "r3"]


def test_the_first_body_with_an_id_counts() -> None:
    active = _ready()
    twice = [
        Body(id="r2", kind="robot", x=math.nan, y=0.0, valid=False),
        Body(id="r2", kind="robot", x=1.0, y=0.0),
        *_bodies(absent=("r2",)),
    ]
    assert active.frame(twice, 0.0) == ["r1", "r3"]  # r2 was never seen valid


def test_a_target_with_a_robots_id_is_not_that_robot() -> None:
    active = _ready()
    bodies = [*_bodies(absent=("r2",)), Body(id="r2", kind="target", x=0.0, y=0.0)]
    assert active.frame(bodies, 0.0) == ["r1", "r3"]


@pytest.mark.parametrize("bad", [-1.0, math.nan])
def test_a_negative_or_nan_drop_after_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="drop_after"):
        ActiveSet(TEAM, drop_after=bad)


def test_a_team_with_a_robot_twice_is_refused() -> None:
    with pytest.raises(ValueError, match="unique"):
        ActiveSet(("r1", "r1"))
