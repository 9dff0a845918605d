"""The stand-off rule's pieces: the progress state, the stall test, the right turn, and when a
pair constraint binds."""

from __future__ import annotations

import math

import pytest

from fleet.control.geometry import distance_to_hull, grown_exit
from fleet.control.params import LOOKAHEAD, SafetyParams
from fleet.control.safety import SafetyFilter
from fleet.control.standoff import (
    BIAS,
    FAR_M,
    LANE_M,
    LOOK_M,
    NEAR_M,
    PROGRESS_M,
    STALL_S,
    YIELD_S,
    Progress,
    around_distance,
    around_sense,
    around_waypoint,
    away,
    giving_way,
    goes_around,
    group_between,
    in_notch,
    keep_distance,
    on_the_right,
    progress,
    ring_point,
    stalled,
    toward,
    turn_right,
    yields_to,
)

V_MAX, W_MAX = 0.26, 1.82


def test_progress_starts_at_the_first_step_and_keeps_its_stamp_until_the_robot_gets_nearer() -> (
    None
):
    state = progress(None, 3.0, 1.0)
    assert state == Progress(1.0, 3.0)
    # Nearer by less than PROGRESS_M, or farther: no progress, the stamp stays.
    assert progress(state, 3.5, 1.0 - 0.9 * PROGRESS_M) == state
    assert progress(state, 4.0, 1.4) == state
    # Nearer by PROGRESS_M: progress, from here and now.
    assert progress(state, 4.5, 1.0 - PROGRESS_M) == Progress(1.0 - PROGRESS_M, 4.5)
    # A stamp that goes back (a restarted source) starts over.
    assert progress(state, 1.0, 1.2) == Progress(1.2, 1.0)


def test_a_robot_is_stalled_only_far_from_its_goal_and_after_stall_s() -> None:
    state = Progress(1.0, 10.0)
    assert not stalled(state, 10.0 + STALL_S - 0.02, 1.0)
    assert stalled(state, 10.0 + STALL_S, 1.0)
    assert not stalled(state, 10.0 + 5 * STALL_S, FAR_M)  # at its goal: waiting is fine


def test_turn_right_turns_the_look_ahead_velocity_clockwise_by_bias() -> None:
    for theta, v, w in [(0.0, 0.2, 0.0), (1.3, -0.1, 0.7), (-2.5, 0.05, -1.2)]:
        c, s = math.cos(theta), math.sin(theta)
        u = (c * v - LOOKAHEAD * s * w, s * v + LOOKAHEAD * c * w)
        tv, tw = turn_right(v, w, LOOKAHEAD)
        t = (c * tv - LOOKAHEAD * s * tw, s * tv + LOOKAHEAD * c * tw)
        assert math.hypot(*t) == pytest.approx(math.hypot(*u))
        turned = math.atan2(u[0] * t[1] - u[1] * t[0], u[0] * t[0] + u[1] * t[1])
        assert turned == pytest.approx(-BIAS)  # clockwise: to the robot's right


def test_a_contact_binds_when_the_filtered_command_is_on_its_line_and_not_when_it_is_free() -> None:
    params = SafetyParams()
    filt = SafetyFilter(params, [0.22, 0.22, 0.22], 0, V_MAX, W_MAX)
    # Robot 0 faces robot 1 head-on, 0.70 m apart (look-ahead points 0.60 m, the contact
    # 0.59 m): the law drives it straight on.
    robots = [[0.0, 0.0, 0.0], [0.70, 0.0, math.pi], [0.0, 3.0, 0.0]]
    targets = [[0.0, -3.0]]
    out = filt(0.2, 0.0, robots, targets)
    assert out.active
    assert filt.binds(out.v, out.w, robots, targets)
    assert not filt.binds(-0.1, 0.0, robots, targets)  # backing away: the pair is slack
    # The same robot alone (its neighbour absent) is free, even at full speed and turn: the
    # actuator limits are not contacts.
    assert not filt.binds(V_MAX, W_MAX, robots, targets, [True, False, True])
    # A target where the robot was: it binds as the robot did.
    target = [[0.70, 0.0, 0.22]]
    out = filt(0.2, 0.0, robots, target, [True, False, True])
    assert out.active
    assert filt.binds(out.v, out.w, robots, target, [True, False, True])


# ---- the around rule ----------------------------------------------------------------------

GRID: list[tuple[float, float]] = [(-0.7, -0.35), (0.7, -0.35), (0.7, 0.35), (-0.7, 0.35)]


def test_the_group_is_between_when_the_way_passes_within_keep_of_its_hull() -> None:
    keep = 0.6
    assert group_between(GRID, (-3.0, 0.0), (3.0, 0.0), keep)  # straight through it
    assert group_between(GRID, (-3.0, 0.9), (3.0, 0.9), keep)  # 0.55 m above its edge
    assert not group_between(GRID, (-3.0, 1.0), (3.0, 1.0), keep)  # 0.65 m above it


def test_the_ring_point_is_the_goals_direction_at_d_from_the_hull_or_beyond_its_exit() -> None:
    d = 1.2
    point = ring_point(GRID, (0.0, 0.0), (0.1, 0.3), d, True)  # a goal moved into the group
    assert distance_to_hull(GRID, point) == pytest.approx(d)
    assert math.atan2(point[1], point[0]) == pytest.approx(math.atan2(0.3, 0.1))
    # The paper's hull: d beyond where the ray leaves the hull (here its top edge, y = 0.35).
    point = ring_point(GRID, (0.0, 0.0), (0.0, 5.0), d, False)
    assert point == pytest.approx((0.0, 0.35 + d))
    # A goal at the centre: a direction is chosen, the point is still on the ring.
    assert distance_to_hull(GRID, ring_point(GRID, (0.0, 0.0), (0.0, 0.0), d, True)) == (
        pytest.approx(d)
    )


def test_a_goal_within_keep_of_the_group_is_not_gone_round() -> None:
    # method = "hull" on a line may put a goal that near the group: the law takes it there.
    assert not group_between(GRID, (-3.0, 0.0), (1.0, 0.0), 0.6)


def test_keep_is_half_of_d_or_a_targets_contact_but_leaves_the_ring_clear() -> None:
    assert keep_distance(1.5, 0.54) == pytest.approx(0.75)
    assert keep_distance(0.8, 0.54) == pytest.approx(0.54)
    assert keep_distance(0.5, 0.54) == pytest.approx(0.375)  # 3/4 of d at most


def test_the_sense_is_the_shorter_way_and_clockwise_straight_across() -> None:
    center = (0.0, 0.0)
    assert around_sense(center, (2.0, 0.0), (0.0, 2.0)) == 1  # a quarter turn anticlockwise
    assert around_sense(center, (2.0, 0.0), (0.0, -2.0)) == -1
    assert around_sense(center, (2.0, 0.0), (-2.0, 0.0)) == -1  # straight across: the same


def test_the_distance_around_is_the_angle_times_the_robots_radius() -> None:
    assert around_distance((0.0, 0.0), (2.0, 0.0), (0.0, 5.0)) == pytest.approx(math.pi)
    assert around_distance((1.0, 1.0), (1.0, 4.0), (1.0, -1.0)) == pytest.approx(3.0 * math.pi)


@pytest.mark.parametrize(("sense", "lane"), [(1, LANE_M), (-1, 2.0 * LANE_M)])
def test_the_waypoint_is_on_the_senses_lane_look_m_ahead(sense: int, lane: float) -> None:
    d = 1.2
    center = (0.0, 0.0)
    robot = (0.0, -3.0)  # below the group, on neither lane
    point = around_waypoint(GRID, center, robot, sense, d)
    assert distance_to_hull(GRID, point) == pytest.approx(d + lane)
    # Ahead in its sense: anticlockwise from below is to the right (+x).
    assert math.copysign(1.0, point[0]) == sense
    radius = max(3.0, math.hypot(*grown_exit(GRID, center, robot, d + lane)))
    assert math.atan2(abs(point[0]), -point[1]) == pytest.approx(LOOK_M / radius)


def test_going_around_goes_on_while_the_goal_is_far_along_the_ring_and_ends_past_a_half_turn() -> (
    None
):
    center, keep = (0.0, 0.0), 0.6
    robot = (0.0, -3.0)
    goal_ahead = (3.0, 0.5)  # a quarter turn anticlockwise, the group not in the way
    assert not group_between(GRID, robot, goal_ahead, keep)
    assert goes_around(GRID, center, robot, goal_ahead, keep, 1)  # 4.7 m along the ring
    near = (math.sin(0.2) * 3.0, -math.cos(0.2) * 3.0)  # 0.6 m along the ring
    assert not goes_around(GRID, center, robot, near, keep, 1)
    # The formation turned: going anticlockwise, the goal is now 200 + 10 degrees ahead.
    behind = (3.0 * math.sin(math.radians(-30.0)), -3.0 * math.cos(math.radians(-30.0)))
    assert around_distance(center, robot, behind) > NEAR_M
    assert not goes_around(GRID, center, robot, behind, keep, 1)
    assert goes_around(GRID, center, robot, behind, keep, -1)  # the short way, clockwise


def test_toward_drives_at_full_speed_to_a_point_ahead_and_turns_to_one_beside() -> None:
    v, w = toward((0.0, 0.0), 0.0, (1.0, 0.0), kv=1.0, kw=2.0, v_max=V_MAX, w_max=W_MAX)
    assert (v, w) == pytest.approx((V_MAX, 0.0))
    v, w = toward((0.0, 0.0), 0.0, (0.0, 1.0), kv=1.0, kw=2.0, v_max=V_MAX, w_max=W_MAX)
    assert v == pytest.approx(0.0, abs=1e-12)
    assert w == pytest.approx(2.0 * V_MAX)
    assert toward((1.0, 1.0), 0.3, (1.0, 1.0), kv=1.0, kw=2.0, v_max=V_MAX, w_max=W_MAX) == (
        0.0,
        0.0,
    )


def test_progress_keeps_the_sense_it_goes_around_in() -> None:
    state = Progress(2.0, 1.0, -1)
    assert progress(state, 2.0, 2.0 - PROGRESS_M) == Progress(2.0 - PROGRESS_M, 2.0, -1)
    assert progress(None, 2.0, 1.0).around == 0


# ---- giving way and backing out of a notch -------------------------------------------------


def test_progress_keeps_the_point_given_way_from_until_its_end() -> None:
    state = Progress(1.0, 3.0, 0, (2.0, 0.0), 3.0 + YIELD_S)
    assert giving_way(state, 3.0)
    assert giving_way(state, 3.0 + 0.99 * YIELD_S)
    assert not giving_way(state, 3.0 + YIELD_S)
    assert not giving_way(Progress(1.0, 3.0), 3.0)
    # Progress while giving way keeps it; a stamp that goes back ends it.
    nearer = progress(state, 3.5, 1.0 - PROGRESS_M)
    assert nearer == Progress(1.0 - PROGRESS_M, 3.5, 0, (2.0, 0.0), 3.0 + YIELD_S)
    assert progress(state, 1.0, 1.0).away_from is None


def test_of_two_stalled_robots_bound_to_each_other_only_the_later_gives_way() -> None:
    assert yields_to(4, [3])
    assert not yields_to(3, [4])
    assert yields_to(5, [7, 2])
    assert not yields_to(0, [1, 2])
    assert not yields_to(2, [])


def test_a_robot_bound_to_two_targets_or_more_is_in_a_notch() -> None:
    assert in_notch([0, 3])
    assert in_notch([1, 2, 5])
    assert not in_notch([])
    assert not in_notch([2])


def test_the_way_away_is_straight_from_the_point() -> None:
    assert away((1.0, 1.0), (1.0, 0.0)) == pytest.approx((1.0, 1.5))
    assert away((0.0, 0.0), (3.0, 4.0), 1.0) == pytest.approx((-0.6, -0.8))
    assert away((1.0, 1.0), (1.0, 1.0)) == pytest.approx((1.5, 1.0))


def test_the_filter_names_the_robots_and_targets_a_command_is_bound_to() -> None:
    params = SafetyParams()
    filt = SafetyFilter(params, [0.22, 0.22, 0.22, 0.22], 0, V_MAX, W_MAX)
    # Robot 0 faces robot 2 head-on; robot 1 and the targets are far, then target 1 is where
    # robot 2 was (robot 2 absent).
    robots = [[0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.70, 0.0, math.pi], [0.0, -3.0, 0.0]]
    targets = [[5.0, 5.0], [0.70, 0.0]]
    out = filt(0.2, 0.0, robots, targets[:1])
    assert filt.bound(out.v, out.w, robots, targets[:1]) == ([2], [])
    assert filt.bound(-0.1, 0.0, robots, targets[:1]) == ([], [])
    present = [True, True, False, True]
    out = filt(0.2, 0.0, robots, targets, present)
    assert filt.bound(out.v, out.w, robots, targets, present) == ([], [1])
    # Between two targets, 0.55 m either side: driving on binds both.
    pair = [[0.3, 0.55], [0.3, -0.55]]
    out = filt(0.2, 0.0, robots, pair, present)
    assert out.active
    assert filt.bound(out.v, out.w, robots, pair, present) == ([], [0, 1])


def test_a_robot_to_the_right_of_the_way_is_on_the_right_and_one_dead_ahead_is_not() -> None:
    way = (0.0, 0.2)  # north
    assert on_the_right(way, (0.3, 0.5))  # ahead and to the right (north-east)
    assert not on_the_right(way, (-0.3, 0.5))  # to the left
    assert not on_the_right(way, (0.05, 0.6))  # within 15 degrees of dead ahead
    assert not on_the_right((0.0, 0.0), (0.3, 0.5))  # no way
    # Two robots that meet offset to their right see each other so: both are to the right.
    assert on_the_right((0.05, 0.27), (0.35, 0.5))
    assert on_the_right((0.01, -0.09), (-0.35, -0.5))
