"""The stand-off rule's pieces: the progress state, the stall test, the right turn, and when a
pair constraint binds."""

from __future__ import annotations

import math

import pytest

from fleet.control.safety import LOOKAHEAD, SafetyFilter, SafetyParams
from fleet.control.standoff import (
    BIAS,
    FAR_M,
    PROGRESS_M,
    STALL_S,
    Progress,
    progress,
    stalled,
    turn_right,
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
