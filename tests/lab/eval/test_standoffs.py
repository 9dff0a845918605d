"""Stand-offs: the stuck detector of report.json, the right-hand rule on a head-on pair and on a
ring of robots that must swap sides, and the around rule on robots whose slots are across a
group (lockstep, the filter on, slots in list order)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.config.loader import decode_scenario
from fleet.config.schema import Scenario
from fleet.control import agent
from lab.eval.evaluate import evaluate
from lab.eval.metrics import STUCK_S, Report, stuck_spans

RATE = 50.0


def ring_scenario(
    name: str, angles: list[float], headings: list[float], d: float, duration: float = 30.0
) -> Scenario:
    """Robots at ``angles`` (rad) on the circle of radius ``d`` around one standing target, each
    facing ``headings``; ``clearance``, listed slots (robot k's slot at 2 pi k / n), the filter."""
    robots = "".join(
        f'[[robots]]\nid = "r{k + 1}"\npose = [{d * math.cos(a)!r}, {d * math.sin(a)!r}, {h!r}]\n'
        for k, (a, h) in enumerate(zip(angles, headings, strict=True))
    )
    text = (
        f'name = "{name}"\nduration = {duration}\nrate = {RATE}\n'
        f'[control]\nmethod = "clearance"\norder = "listed"\nd = {d}\n'
        "[safety]\nenabled = true\n"
        f'{robots}[[targets]]\nid = "t1"\npath = [[0, 0.0, 0.0]]\n'
    )
    return decode_scenario(text, f"{name}.toml")


def head_on() -> Scenario:
    """Eight robots in their slots but r1 and r2, which stand in each other's and face each
    other: they meet head-on on the chord between the two slots."""
    n, d = 8, 2.0
    angles = [2.0 * math.pi * (k + 1) / n for k in range(n)]
    angles[0], angles[1] = angles[1], angles[0]
    headings = [a + math.pi / 2 for a in angles]
    headings[0] = angles[0] - math.pi / 2 - math.pi / n  # along the chord, towards r2
    headings[1] = angles[1] + math.pi / 2 + math.pi / n  # along the chord, towards r1
    return ring_scenario("head-on", angles, headings, d)


def ring_swap() -> Scenario:
    """Six robots on a ring in clockwise order while their slots go counter-clockwise: a mirror
    image that no rotation undoes, so they must cross to the other side, each facing the
    middle."""
    n = 6
    angles = [-2.0 * math.pi * (k + 1) / n for k in range(n)]
    # 60 s: going around the target on the lanes takes them about 25 s.
    return ring_scenario("ring-swap", angles, [a + math.pi for a in angles], 1.5, 60.0)


def group_swap() -> Scenario:
    """Six robots 3 m out, in clockwise order while their slots go counter-clockwise, around
    six people standing in a 3 x 2 grid 0.7 m apart (d = 1.2 m): each robot's slot is across
    the group, and no gap between two people lets a robot through."""
    n, radius = 6, 3.0
    angles = [-2.0 * math.pi * (k + 1) / n for k in range(n)]
    robots = "".join(
        f'[[robots]]\nid = "r{k + 1}"\n'
        f"pose = [{radius * math.cos(a)!r}, {radius * math.sin(a)!r}, {a + math.pi!r}]\n"
        for k, a in enumerate(angles)
    )
    targets = "".join(
        f'[[targets]]\nid = "t{3 * i + j + 1}"\n'
        f"path = [[0, {0.7 * (j - 1)!r}, {0.7 * (i - 0.5)!r}]]\n"
        for i in range(2)
        for j in range(3)
    )
    text = (
        f'name = "group-swap"\nduration = 60.0\nrate = {RATE}\n'
        '[control]\nmethod = "clearance"\norder = "listed"\nd = 1.2\n'
        f"[safety]\nenabled = true\n{robots}{targets}"
    )
    return decode_scenario(text, "group-swap.toml")


def contacts(r: Report) -> int:
    return r.target_contacts + r.robot_contacts + r.arena_violations + r.obstacle_contacts


@pytest.mark.parametrize("make", [head_on, ring_swap], ids=["head-on", "ring-swap"])
def test_the_right_hand_rule_resolves_the_stand_off_with_no_contact(make: object) -> None:
    assert callable(make)
    r = evaluate(make()).report
    assert r.e_A_settled < 0.02  # the formation is reached: every robot got past
    assert max(p.e_c_settled for p in r.per_robot.values()) < 0.02
    assert (r.stuck_robots, contacts(r), r.collisions, r.robot_collisions) == (0, 0, 0, 0)
    assert r.stuck_s_max < STUCK_S


@pytest.mark.parametrize(
    ("make", "stuck"), [(head_on, 2), (ring_swap, 4)], ids=["head-on", "ring-swap"]
)
def test_without_the_rule_the_robots_stand_off_for_good_and_are_counted_stuck(
    make: object, stuck: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert callable(make)
    monkeypatch.setattr(agent, "stalled", lambda *_: False)  # the filter as it was
    monkeypatch.setattr(agent, "group_between", lambda *_: False)
    r = evaluate(make()).report
    assert r.stuck_robots >= stuck
    assert r.stuck_s_max > 0.8 * r.duration  # still at the end of the run
    assert r.e_A_settled > 0.2
    assert contacts(r) == 0


def test_robots_whose_slots_are_across_the_group_go_around_it_with_no_contact() -> None:
    r = evaluate(group_swap()).report
    assert r.e_A_settled < 0.02
    assert max(p.e_c_settled for p in r.per_robot.values()) < 0.02
    assert (r.stuck_robots, contacts(r), r.collisions, r.robot_collisions) == (0, 0, 0, 0)


def test_without_the_around_rule_robots_across_the_group_stay_stuck_at_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The right-hand rule alone slides them into the notches between the people.
    monkeypatch.setattr(agent, "group_between", lambda *_: False)
    monkeypatch.setattr(agent, "yields_to", lambda *_: False)
    monkeypatch.setattr(agent, "in_notch", lambda *_: False)
    r = evaluate(group_swap()).report
    assert r.stuck_robots >= 1
    assert r.e_A_settled > 0.05
    assert contacts(r) == 0


# ---- the detector -------------------------------------------------------------------------


def test_stuck_spans_are_the_runs_of_still_frames_far_from_the_goal_after_one_window() -> None:
    steps, rate = 1000, 50.0  # 20 s
    positions = np.zeros((steps, 3, 2))
    positions[:, 1, 0] = 0.02 * np.arange(steps) / rate  # robot 1 creeps at 0.02 m/s
    positions[600:, 2, 0] = 1.0  # robot 2 jumps at 12 s, still before and after
    goal = np.full((steps, 3), 1.0)
    goal[:, 2] = 0.5
    spans = stuck_spans(positions, goal, rate)
    # Robot 0 is still from the start: its window is full after 1 s (50 frames).
    assert spans[0] == pytest.approx((steps - 50) / rate)
    assert spans[1] == 0.0  # 0.02 m/s is moving
    # Robot 2: frames 50..599, then 650..999 (the jump is in the windows of 600..649).
    assert spans[2] == pytest.approx(550 / rate)


def test_a_robot_at_its_goal_or_without_one_is_never_stuck() -> None:
    steps, rate = 800, 50.0
    positions = np.zeros((steps, 2, 2))
    goal = np.array([[0.3, np.nan]] * steps)  # at 0.3 m it is at its goal; NaN: out of the set
    assert stuck_spans(positions, goal, rate).tolist() == [0.0, 0.0]
    goal[400:, 0] = 0.31
    assert stuck_spans(positions, goal, rate)[0] == pytest.approx(400 / rate)


def test_stuck_spans_refuse_positions_of_another_shape() -> None:
    with pytest.raises(ValueError, match=r"positions must have shape \(10, 2, 2\)"):
        stuck_spans(np.zeros((10, 3, 2)), np.zeros((10, 2)), 50.0)


# ---- giving way: two robots that meet offset to their right ---------------------------------

# Random group 18 of seed 23 (`fleet scenarios random --seed 23`) as its file gives it, with the
# paper's hull and listed slots: 8 people drifting at 0.01 m/s, 10 robots 3.7 m out, d = 0.8 m.
# r4 and r5 must swap places on the ring's west side, r5 inside r4 and ahead of it: each has
# the other ahead and to its right, so turning right presses them together (both stood 35 s).
OFFSET_SWAP_ROBOTS = [
    (3.215, -3.680, -2.282),
    (3.827, -1.226, -2.086),
    (-0.760, 1.932, -2.286),
    (-2.388, -4.246, -2.353),
    (-3.478, -1.263, 0.053),
    (-2.426, 0.972, -1.305),
    (-1.909, -4.641, -2.996),
    (-0.718, -5.180, -1.226),
    (3.813, -2.129, 2.527),
    (1.882, 1.633, 0.645),
]
OFFSET_SWAP_TARGETS = [
    ((0.257, -1.026), (-0.139, -0.785)),
    ((0.997, -0.592), (0.601, -0.351)),
    ((1.298, -1.439), (0.902, -1.199)),
    ((0.366, -1.995), (-0.030, -1.755)),
    ((0.311, -3.216), (-0.085, -2.976)),
    ((-0.852, -2.776), (-1.248, -2.535)),
    ((-0.729, -1.555), (-1.126, -1.315)),
    ((-0.237, -0.350), (-0.634, -0.109)),
]


def offset_swap() -> Scenario:
    robots = "".join(
        f'[[robots]]\nid = "r{k + 1}"\npose = [{x!r}, {y!r}, {h!r}]\n'
        for k, (x, y, h) in enumerate(OFFSET_SWAP_ROBOTS)
    )
    targets = "".join(
        f'[[targets]]\nid = "t{k + 1}"\n'
        f"path = [[0, {a[0]!r}, {a[1]!r}], [60, {b[0]!r}, {b[1]!r}]]\n"
        for k, (a, b) in enumerate(OFFSET_SWAP_TARGETS)
    )
    text = (
        f'name = "offset-swap"\nduration = 60.0\nrate = {RATE}\n'
        '[control]\nmethod = "hull"\norder = "listed"\nd = 0.8\n'
        f"[safety]\nenabled = true\n{robots}{targets}"
    )
    return decode_scenario(text, "offset-swap.toml")


def test_of_two_robots_offset_to_their_right_the_later_gives_way_and_both_reach_their_slots() -> (
    None
):
    r = evaluate(offset_swap()).report
    assert r.e_A_settled < 0.02
    assert (r.stuck_robots, contacts(r), r.collisions, r.robot_collisions) == (0, 0, 0, 0)
    assert r.stuck_s_max < STUCK_S


def test_without_giving_way_two_robots_offset_to_their_right_stay_stuck(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The rules as they were: the right-hand rule turns each into the other.
    monkeypatch.setattr(agent, "yields_to", lambda *_: False)
    monkeypatch.setattr(agent, "in_notch", lambda *_: False)
    r = evaluate(offset_swap()).report
    assert r.stuck_robots >= 2
    assert r.stuck_s_max > 30.0
    assert r.e_A_settled > 0.1
    assert contacts(r) == 0
