"""The safety filter: it leaves a safe command alone, and in closed loop nothing touches."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.control.robots import WAFFLE_PI
from fleet.control.safety import SafetyFilter, SafetyParams
from fleet.control.unicycle import Pose, integrate

R = WAFFLE_PI.body_radius
V, W = WAFFLE_PI.v_max, WAFFLE_PI.w_max
DT = 0.02  # s, 50 Hz frames


def _filter(n: int, index: int = 0, **params: object) -> SafetyFilter:
    return SafetyFilter(SafetyParams(**params), [R] * n, index, V, W)  # type: ignore[arg-type]


def test_far_from_everything_the_command_is_untouched() -> None:
    f = _filter(3)
    robots = [(0.0, 0.0, 0.3), (5.0, 0.0, 0.0), (0.0, 5.0, 0.0)]
    out = f(0.2, -1.0, robots, [(-5.0, -5.0)])
    assert (out.v, out.w, out.active, out.infeasible) == (0.2, -1.0, False, False)
    assert len(f.constraints(robots, [(-5.0, -5.0)])) == 4  # only the actuator limits


def test_a_neighbour_within_reach_adds_its_constraint() -> None:
    f = _filter(2)
    assert len(f.constraints([(0.0, 0.0, 0.0), (0.7, 0.0, 0.0)], [(9.0, 9.0)])) == 5
    # Just beyond the cut radius (0.74 m between look-ahead points here) it cannot bind.
    assert len(f.constraints([(0.0, 0.0, 0.0), (0.85, 0.0, 0.0)], [(9.0, 9.0)])) == 4


def _run_pair(steps: int, heading_b: float, drive_b: bool) -> float:
    """Two robots driven straight at each other (or at a parked one); smallest gap seen."""
    fa, fb = _filter(2, 0), _filter(2, 1)
    a, b = Pose(-1.0, 0.0, 0.0), Pose(1.0, 0.0, heading_b)
    far = [(20.0, 20.0)]
    gap = math.inf
    for _ in range(steps):
        rows = [tuple(a), tuple(b)]
        ca = fa(V, 0.0, rows, far)
        cb = fb(V, 0.0, rows, far) if drive_b else fb(0.0, 0.0, rows, far)
        a = integrate(a, *WAFFLE_PI.executed(ca.v, ca.w), DT)
        b = integrate(b, *WAFFLE_PI.executed(cb.v, cb.w), DT)
        gap = min(gap, math.dist(a[:2], b[:2]))
    return gap


def test_two_robots_driving_head_on_stop_short_of_contact() -> None:
    assert _run_pair(600, math.pi, drive_b=True) >= 2 * R


def test_a_robot_driving_at_a_parked_one_stops_short_of_contact() -> None:
    assert _run_pair(600, 0.5, drive_b=False) >= 2 * R


@pytest.mark.parametrize("speed", [0.0, 0.1, 0.2])
def test_a_target_walking_into_a_robot_pushes_it_away_without_contact(speed: float) -> None:
    f = _filter(1)
    robot = Pose(1.0, 0.0, math.pi / 2)
    target = (-1.0, 0.0)
    nearest = math.inf
    for k in range(800):
        target = (-1.0 + speed * DT * k, 0.0)
        out = f(0.0, 0.0, [tuple(robot)], [target])  # the controller says: stay
        robot = integrate(robot, *WAFFLE_PI.executed(out.v, out.w), DT)
        nearest = min(nearest, math.dist(robot[:2], target))
    assert nearest >= R + 0.22


def test_the_arena_wall_stops_a_robot_driving_at_it() -> None:
    f = _filter(1, arena=(-2.0, 2.0, -1.5, 1.5))
    robot = Pose(0.0, 0.0, 0.2)
    for _ in range(800):
        out = f(V, 0.0, [tuple(robot)], [(-1.5, -1.0)])
        robot = integrate(robot, *WAFFLE_PI.executed(out.v, out.w), DT)
        assert robot.x + R <= 2.0
        assert abs(robot.y) + R <= 1.5


def test_an_obstacle_is_not_touched() -> None:
    f = _filter(1, obstacles=((1.0, 0.05, 0.15),))
    robot = Pose(0.0, 0.0, 0.0)
    for _ in range(600):
        out = f(V, 0.0, [tuple(robot)], [(-5.0, 0.0)])
        robot = integrate(robot, *WAFFLE_PI.executed(out.v, out.w), DT)
        assert math.dist(robot[:2], (1.0, 0.05)) >= R + 0.15


def test_conflicting_constraints_violate_least_and_keep_the_turn() -> None:
    # Boxed in by two robots 0.3 m away on either side (already inside the contact distance):
    # no velocity moves away from both; the least violation is to stand (either way closes in
    # on one of them), with the controller's turn, which moves no part of the body along x.
    f = _filter(3)
    robots = [(0.0, 0.0, 0.0), (0.3, 0.0, 0.0), (-0.3, 0.0, 0.0)]
    out = f(0.2, 0.7, robots, [(9.0, 9.0)])
    assert (out.active, out.infeasible) == (True, True)
    assert out.v == pytest.approx(0.0, abs=1e-8)
    assert out.w == pytest.approx(0.7)
    # The violation of each pair's constraint at v = 0, in m/s: gamma h / 2 / |a|.
    rho = 0.3
    contact = 2 * R + 0.05 + 2 * f.params.lookahead
    assert out.slack == pytest.approx(-f.params.gamma * (rho**2 - contact**2) / 2 / (2 * rho))


def test_a_target_walking_at_a_stopped_robot_against_a_wall_is_fled() -> None:
    # The controller says: stand. A target walks at 0.08 m/s straight at the robot, whose back
    # is 0.2 m from a wall; the filter assumes every target may move at 0.3 m/s, faster than
    # the robot (0.26), so near the target no command meets every constraint. Braking (the
    # old filter) let the target walk over the robot (0.04 m apart); the least violation turns
    # the robot and drives it away along the wall, within its limits, and no contact happens.
    f = _filter(1, arena=(-3.0, 0.45 + R + 0.05, -3.0, 3.0))
    robot = Pose(0.0, 0.0, math.pi / 2)
    nearest, conflicts = math.inf, 0
    for k in range(1500):
        target = (-0.9 + 0.08 * DT * k, 0.0)
        out = f(0.0, 0.0, [tuple(robot)], [target])
        assert abs(out.v) <= V
        assert abs(out.w) <= W
        conflicts += out.infeasible
        robot = integrate(robot, *WAFFLE_PI.executed(out.v, out.w), DT)
        nearest = min(nearest, math.dist(robot[:2], target))
    assert conflicts > 0  # the constraints did conflict
    assert nearest >= 2 * 0.22 + f.params.margin  # the contact distance held


coord = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False, allow_infinity=False)
heading = st.floats(min_value=-math.pi, max_value=math.pi)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(coord, coord, heading), min_size=2, max_size=6),
    st.lists(st.tuples(coord, coord), min_size=1, max_size=4),
    st.floats(min_value=-V, max_value=V),
    st.floats(min_value=-W, max_value=W),
)
def test_the_filtered_command_meets_every_constraint_and_the_limits(
    robots: list[tuple[float, float, float]],
    targets: list[tuple[float, float]],
    v: float,
    w: float,
) -> None:
    f = _filter(len(robots))
    out = f(v, w, robots, targets)
    assert abs(out.v) <= V + 1e-12
    assert abs(out.w) <= W + 1e-12
    th = robots[0][2]
    lk = f.params.lookahead
    ux = math.cos(th) * out.v - lk * math.sin(th) * out.w
    uy = math.sin(th) * out.v + lk * math.cos(th) * out.w
    # Every constraint met, or (infeasible) violated by no more than the slack reported.
    assert out.slack >= 0.0
    assert (out.slack > 0.0) <= out.infeasible
    for ax, ay, b in f.constraints(robots, targets):
        if (ax, ay) == (0.0, 0.0):
            continue  # two bodies at one point: no command changes 0 <= b
        allowed = out.slack * math.hypot(ax, ay)
        assert ax * ux + ay * uy <= b + allowed + 1e-7 * (1.0 + abs(b))
    if not out.active:
        assert (out.v, out.w) == (v, w)
