"""An occluded teammate stays in the safety filter: at its last valid pose, its body grown by
how far it could have driven since, for up to drop_after (fleet.control.occlusion)."""

from __future__ import annotations

import math

import pytest

from fleet.control.occlusion import DROP_AFTER, LastSeen, occluded_body
from fleet.control.params import SafetyParams
from fleet.control.robots import WAFFLE_PI
from fleet.control.safety import SafetyFilter
from fleet.control.unicycle import Pose, integrate

R = WAFFLE_PI.body_radius
V, W = WAFFLE_PI.v_max, WAFFLE_PI.w_max
DT = 0.02  # s, 50 Hz frames


def test_the_body_grows_by_v_max_times_the_age() -> None:
    ghost = occluded_body((1.0, -2.0, 0.3), 1.5, 0.26, 0.22, index=2)
    assert ghost[:3] == (2, 1.0, -2.0)
    assert ghost.radius == pytest.approx(0.22 + 0.26 * 1.5)
    assert ghost.growth == 0.26


@pytest.mark.parametrize(("age", "v_max"), [(-0.1, 0.26), (math.nan, 0.26), (1.0, -1.0)])
def test_a_bad_age_or_speed_is_refused(age: float, v_max: float) -> None:
    with pytest.raises(ValueError, match="occluded_body"):
        occluded_body((0.0, 0.0, 0.0), age, v_max, R)


def test_last_seen_gives_the_last_valid_pose_until_drop_after() -> None:
    seen = LastSeen([V, V, 0.1], [R, R, 0.3], drop_after=1.0)
    rows = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 3.0, 0.0)]
    assert seen.update(0.0, rows, None) == ()
    moved = [(0.5, 0.0, 0.0), (9.0, 9.0, 0.0), (2.5, 3.0, 0.0)]
    assert seen.update(0.5, moved, (True, False, True)) == (occluded_body(rows[1], 0.5, V, R, 1),)
    # r3 goes next, seen last at 0.5 s (the frame in which r2 was absent)
    ghosts = seen.update(1.0, moved, (True, False, False))
    assert ghosts == (
        occluded_body(rows[1], 1.0, V, R, 1),
        occluded_body(moved[2], 0.5, 0.1, 0.3, 2),
    )
    # beyond drop_after, r2 is left out; r3 not yet
    assert [g.robot for g in seen.update(1.25, moved, (True, False, False))] == [2]


def test_a_robot_never_seen_and_stamps_that_go_back_give_no_ghost() -> None:
    seen = LastSeen([V] * 3, [R] * 3)
    rows = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)]
    assert seen.update(0.0, rows, (True, False, True)) == ()  # r2 never seen
    seen.update(5.0, rows, None)
    assert seen.update(1.0, rows, (True, False, True)) == ()  # the source restarted


def test_the_default_drop_after_is_the_bridges() -> None:
    from mocap_bridge.active import DEFAULT_DROP_AFTER

    assert DROP_AFTER == DEFAULT_DROP_AFTER


def _gap_to_ghost(seconds: float) -> tuple[float, float]:
    """Robot 0 driven at full speed at where robot 1 was last seen (1.5 m ahead), robot 1
    occluded from the start; the smallest margin between robot 0's body and the grown disc,
    and the distance robot 0 kept from the last pose."""
    f = SafetyFilter(SafetyParams(), [R, R], 0, V, W)
    seen = LastSeen([V, V], [R, R], drop_after=seconds)
    a, last = Pose(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)
    far = [(20.0, 20.0)]
    seen.update(0.0, [tuple(a), last], None)
    margin = closest = math.inf
    for k in range(1, round(seconds / DT)):
        rows = [tuple(a), (math.nan, math.nan, math.nan)]
        ghosts = seen.update(k * DT, rows, (True, False))
        (ghost,) = ghosts
        out = f(V, 0.0, rows, far, (True, False), ghosts)
        a = integrate(a, *WAFFLE_PI.executed(out.v, out.w), DT)
        gap = math.dist(a[:2], (ghost.x, ghost.y))
        margin, closest = min(margin, gap - R - ghost.radius), min(closest, gap)
    return margin, closest


def test_a_robot_driving_at_an_occluded_one_keeps_clear_of_where_it_may_be() -> None:
    margin, closest = _gap_to_ghost(3.0)
    assert margin >= 0.0  # never inside the disc the occluded robot may have reached
    # it backs off as the disc grows: at 3 s the disc is 0.22 + 0.78 m, robot 0 beyond it
    assert closest >= 2 * R


def test_without_the_ghost_the_robot_drives_into_the_last_pose() -> None:
    f = SafetyFilter(SafetyParams(), [R, R], 0, V, W)
    a = Pose(0.0, 0.0, 0.0)
    for _ in range(300):
        rows = [tuple(a), (math.nan, math.nan, math.nan)]
        out = f(V, 0.0, rows, [(20.0, 20.0)], (True, False))
        a = integrate(a, *WAFFLE_PI.executed(out.v, out.w), DT)
    assert math.dist(a[:2], (1.5, 0.0)) < 2 * R  # what the ghost is there for
