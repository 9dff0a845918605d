"""The safety filter: it leaves a safe command alone, and in closed loop nothing touches."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest
import quadprog
import scipy.optimize
from hypothesis import event, given, settings
from hypothesis import strategies as st

from fleet.control import safety
from fleet.control.occlusion import Ghost
from fleet.control.params import SafetyParams
from fleet.control.qp import HalfPlane
from fleet.control.robots import BURGER, WAFFLE_PI
from fleet.control.safety import SafetyFilter
from fleet.control.unicycle import Pose, integrate

R = WAFFLE_PI.body_radius
V, W = WAFFLE_PI.v_max, WAFFLE_PI.w_max
DT = 0.02  # s, 50 Hz frames


def _filter(n: int, index: int = 0, **params: object) -> SafetyFilter:
    return SafetyFilter(SafetyParams(**params), [R] * n, index, V, W)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["margin", "target_speed_max"])
@pytest.mark.parametrize("value", [-0.01, math.nan, math.inf])
def test_a_negative_or_non_finite_margin_or_target_speed_is_refused(
    name: str, value: float
) -> None:
    with pytest.raises(
        ValueError, match=rf"^SafetyParams\.{name} must be finite and >= 0, got {value}$"
    ):
        SafetyParams(**{name: value})  # type: ignore[arg-type]
    assert getattr(SafetyParams(**{name: 0.0}), name) == 0.0  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["target_radius", "gamma", "lookahead"])
@pytest.mark.parametrize("value", [0.0, -0.01, math.nan, math.inf])
def test_a_radius_gain_or_lookahead_must_be_positive_and_finite(name: str, value: float) -> None:
    with pytest.raises(
        ValueError, match=rf"^SafetyParams\.{name} must be finite and > 0, got {value}$"
    ):
        SafetyParams(**{name: value})  # type: ignore[arg-type]
    assert getattr(SafetyParams(**{name: 1e-3}), name) == 1e-3  # type: ignore[arg-type]


@pytest.mark.parametrize("index", [-1, 3])
def test_a_filter_for_a_robot_outside_the_team_is_refused(index: int) -> None:
    with pytest.raises(
        ValueError, match=rf"^SafetyFilter: index must be in \[0, 3\), got {index}$"
    ):
        _filter(3, index)
    assert _filter(3, 2).index == 2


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


def test_constraints_leave_out_an_absent_robot_and_use_a_targets_own_speed() -> None:
    f = _filter(2)
    robots = [(0.0, 0.0, 0.0), (0.7, 0.0, 0.0)]
    assert len(f.constraints(robots, [(9.0, 9.0)], present=[True, False])) == 4
    # A target 0.7 m ahead: its bound is gamma h - 2 rho v_t, with rho = 0.65 m from the
    # look-ahead point and v_t its own speed (0.1 m/s) rather than the assumed 0.3.
    contact = R + f.params.margin + f.params.lookahead + f.params.target_radius
    h = 0.65**2 - contact**2
    for speeds, vt in ((None, 0.3), ([0.1], 0.1)):
        planes = f.constraints([(0.0, 0.0, 0.0)], [(0.7, 0.0)], target_speeds=speeds)
        assert planes[-1] == pytest.approx((1.3, 0.0, f.params.gamma * h - 2 * 0.65 * vt))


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


def _walk_at_a_robot(speed: float, start: float, filtered: bool) -> tuple[float, float]:
    """A target walking along +x from ``(start, 0)`` at a robot standing at (1, 0) across its
    way, whose controller says: stay. The nearest the two centres come, and how far the
    robot ends up from where it stood."""
    f = _filter(1)
    robot = Pose(1.0, 0.0, math.pi / 2)
    nearest = math.inf
    for k in range(800):
        target = (start + speed * DT * k, 0.0)
        nearest = min(nearest, math.dist(robot[:2], target))
        out = f(0.0, 0.0, [tuple(robot)], [target]) if filtered else None
        v, w = (out.v, out.w) if out is not None else (0.0, 0.0)
        robot = integrate(robot, *WAFFLE_PI.executed(v, w), DT)
    return nearest, math.dist(robot[:2], (1.0, 0.0))


# A target standing 0.55 m away (the filter assumes it may walk at 0.3 m/s, so it backs off
# to about 0.57 m between centres), or walkers from 2 m away.
@pytest.mark.parametrize(("speed", "start"), [(0.0, 0.45), (0.1, -1.0), (0.2, -1.0)])
def test_a_target_walking_into_a_robot_pushes_it_away_without_contact(
    speed: float, start: float
) -> None:
    contact = R + 0.22
    unfiltered, stayed = _walk_at_a_robot(speed, start, filtered=False)
    assert stayed == 0.0  # without the filter the robot stays, ...
    if speed > 0.0:
        assert unfiltered < contact  # ... and a walker runs into it
    nearest, moved = _walk_at_a_robot(speed, start, filtered=True)
    assert nearest >= contact
    assert moved >= 0.05  # the robot was pushed away (0.067, 0.15 and 1.24 m)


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


def test_two_robots_at_one_point_keep_the_command_and_report_the_conflict() -> None:
    # Their pair constraint has no normal (0 <= gamma h / 2 < 0): no command helps, so the
    # controller's goes out, flagged infeasible, and the slack (over constraints with a
    # normal) is 0 rather than a division by zero.
    f = _filter(2)
    out = f(0.2, 0.5, [(0.0, 0.0, 0.3), (0.0, 0.0, 0.3)], [(9.0, 9.0)])
    assert out == (0.2, 0.5, True, True, 0.0)


def test_with_no_least_violation_found_the_robot_brakes_and_keeps_its_turn(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The last resort, were the least-violation solver ever to find nothing (it always finds a
    # point of the actuator box): stand, keep the controller's turn, say it was infeasible.
    monkeypatch.setattr(safety, "least_violation", lambda *_: None)
    f = _filter(3)
    robots = [(0.0, 0.0, 0.0), (0.3, 0.0, 0.0), (-0.3, 0.0, 0.0)]  # boxed in: infeasible
    assert f(0.2, 0.7, robots, [(9.0, 9.0)]) == (0.0, 0.7, True, True, 0.0)


@pytest.mark.parametrize(("share", "binds"), [(0.9, True), (1.1, False)])
def test_binds_is_within_a_thousandth_of_the_walls_bound(share: float, binds: bool) -> None:
    # Facing a wall along +x, its look-ahead point ``room`` short of its contact distance: the
    # wall's bound is u_x <= gamma room (b = 0.25 m/s here). A command that reaches it to
    # within ``share`` thousandths of (1 + |b|) lies on its line; one farther short does not.
    p = SafetyParams()
    b = 0.25
    x_max = p.lookahead + b / p.gamma + R + p.margin + p.lookahead  # centre at 0, heading 0
    f = _filter(1, arena=(-9.0, x_max, -9.0, 9.0))
    v = b - share * 1e-3 * (1.0 + b)
    assert f.binds(v, 0.0, [(0.0, 0.0, 0.0)], [(50.0, 50.0)]) is binds
    assert not f.binds(0.0, 0.0, [(0.0, 0.0, 0.0)], [(50.0, 50.0)])  # standing: far from it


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


# Pruning: a body is left out only where no command within the limits reaches its bound. Each
# body below sits 3 mm inside the distance at which the fastest look-ahead velocity (the corner
# of the actuator box, |u| = reach, pointed at it) meets its barrier's bound, that distance
# solved here from the barrier itself (brentq); so the corner command violates it, and the
# filter must keep the constraint and meet it.
HEADING = 0.4


class Band(NamedTuple):
    robots: list[tuple[float, float, float]]
    radii: list[float]
    targets: list[tuple[float, ...]]
    target_speeds: list[float] | None
    ghosts: list[Ghost]
    params: SafetyParams


def _band(
    kind: str, offset: float = -0.003
) -> tuple[Band, tuple[float, float], Callable[[tuple[float, float]], float]]:
    """A scene of ``kind`` with one body ``offset`` (m) beyond the binding reach of the fastest
    command (< 0: within it), that command, and the oracle: how far a look-ahead velocity lies
    beyond the body's bound."""
    p0 = SafetyParams()
    g, lk, m = p0.gamma, p0.lookahead, p0.margin
    c, s = math.cos(HEADING), math.sin(HEADING)
    corner = (c * V - lk * s * W, s * V + lk * c * W)
    reach = math.hypot(*corner)
    ux, uy = corner[0] / reach, corner[1] / reach  # the unit direction of the fastest velocity
    px, py = lk * c, lk * s  # the filtered robot's centre at the origin: its look-ahead point
    me = (0.0, 0.0, HEADING)

    def inside(bound: Callable[[float], float]) -> float:
        # The distance rho > D at which the corner's closing rate 2 rho reach meets the bound.
        rho = scipy.optimize.brentq(lambda r: 2.0 * r * reach - bound(r), 0.3, 3.0)
        return float(rho) + offset

    robots, radii = [me], [R]
    targets: list[tuple[float, ...]] = [(50.0, 50.0)]
    speeds: list[float] | None = None
    ghosts: list[Ghost] = []
    params = p0
    if kind.startswith("wall"):
        # A wall with outward normal n: the largest n-component of a look-ahead velocity
        # u = v e + lk w e' within the box (e the heading, e' its left) is V |n.e| + lk W |n.e'|,
        # at v = V sign(n.e), w = W sign(n.e'); the wall's bound is n . u <= gamma room, with
        # room the look-ahead point's distance to it less R + m + lk.
        nx, ny = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}[
            kind[5:]
        ]
        along, left = nx * c + ny * s, -nx * s + ny * c
        room = (V * abs(along) + lk * W * abs(left)) / g + offset
        if offset > 0.0:  # beyond: farther than the fastest look-ahead speed can reach
            room = reach / g + offset
        reach_n = room + R + m + lk  # from the look-ahead point to the wall
        x_min, x_max, y_min, y_max = -9.0, 9.0, -9.0, 9.0
        if nx:
            x_min, x_max = (x_min, px + reach_n) if nx > 0 else (px - reach_n, x_max)
        else:
            y_min, y_max = (y_min, py + reach_n) if ny > 0 else (py - reach_n, y_max)
        params = SafetyParams(arena=(x_min, x_max, y_min, y_max))

        def wall(u: tuple[float, float]) -> float:
            return nx * u[0] + ny * u[1] - g * room

        command = (math.copysign(V, along), math.copysign(W, left))
        return Band(robots, radii, targets, speeds, ghosts, params), command, wall
    if kind.startswith("robot"):
        other = BURGER.body_radius if kind == "robot burger" else R
        contact = R + other + m + 2 * lk
        rho = inside(lambda r: 0.5 * g * (r * r - contact * contact))
        qx, qy = px + rho * ux, py + rho * uy  # its look-ahead point, its centre lk beyond
        heading = math.atan2(-uy, -ux)  # facing this robot: its centre is the farther point
        robots.append((qx - lk * math.cos(heading), qy - lk * math.sin(heading), heading))
        radii.append(other)
        share, closing = 0.5, 0.0
    elif kind.startswith("target"):
        radius = 0.1 if kind == "target of its own radius" else p0.target_radius
        vt = 0.1 if kind == "target of its own speed" else p0.target_speed_max
        contact = R + radius + m + lk
        rho = inside(lambda r: g * (r * r - contact * contact) - 2.0 * r * vt)
        qx, qy = px + rho * ux, py + rho * uy
        targets = [(qx, qy, radius) if kind == "target of its own radius" else (qx, qy)]
        speeds = [vt] if kind == "target of its own speed" else None
        share, closing = 1.0, 2.0 * rho * vt
    elif kind == "ghost":
        growth, radius = 0.26, 0.3
        contact = R + radius + m + lk
        rho = inside(lambda r: g * (r * r - contact * contact) - 2.0 * contact * growth)
        qx, qy = px + rho * ux, py + rho * uy
        robots.append((40.0, 40.0, 0.0))
        radii.append(R)
        ghosts = [Ghost(1, qx, qy, radius, growth)]
        share, closing = 1.0, 2.0 * contact * growth
    else:
        assert kind == "obstacle"
        contact = R + 0.15 + m + lk
        rho = inside(lambda r: g * (r * r - contact * contact))
        qx, qy = px + rho * ux, py + rho * uy
        params = SafetyParams(obstacles=((qx, qy, 0.15),))
        share, closing = 1.0, 0.0
    bound = share * g * (rho * rho - contact * contact) - closing

    def excess(u: tuple[float, float]) -> float:
        return 2.0 * (qx - px) * u[0] + 2.0 * (qy - py) * u[1] - bound

    return Band(robots, radii, targets, speeds, ghosts, params), (V, W), excess


@pytest.mark.parametrize(
    "kind",
    [
        "robot",
        "robot burger",
        "target",
        "target of its own radius",
        "target of its own speed",
        "ghost",
        "obstacle",
        "wall +x",
        "wall -x",
        "wall +y",
        "wall -y",
    ],
)
def test_a_body_just_within_reach_of_the_fastest_command_is_kept_and_met(kind: str) -> None:
    band, (v, w), excess = _band(kind)
    f = SafetyFilter(band.params, band.radii, 0, V, W)
    lk = band.params.lookahead
    c, s = math.cos(HEADING), math.sin(HEADING)
    u0 = (c * v - lk * s * w, s * v + lk * c * w)
    assert excess(u0) > 1e-3  # the positive control: the corner command crosses the bound
    out = f(v, w, band.robots, band.targets, None, band.ghosts, target_speeds=band.target_speeds)
    assert out.active
    assert not out.infeasible
    u = (c * out.v - lk * s * out.w, s * out.v + lk * c * out.w)
    # On its bound: the one constraint the command crosses is met, and no more than met (the
    # nearest point of a convex set to a point outside one of its half-planes is on its line).
    assert excess(u) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    "kind",
    [
        "robot",
        "target",
        "target of its own radius",
        "obstacle",
        "wall +x",
        "wall -x",
        "wall +y",
        "wall -y",
    ],
)
def test_a_body_just_beyond_reach_of_every_command_is_left_out(kind: str) -> None:
    # 3 mm farther out no command within the limits reaches the bound: the constraint is left
    # out (only the four actuator limits remain), and the command is untouched. (The cuts of a
    # ghost, of a target with a speed of its own and of a robot narrower than the widest of the
    # team are kept conservative, so they are not here.)
    band, (v, w), excess = _band(kind, offset=0.003)
    f = SafetyFilter(band.params, band.radii, 0, V, W)
    lk = band.params.lookahead
    c, s = math.cos(HEADING), math.sin(HEADING)
    assert excess((c * v - lk * s * w, s * v + lk * c * w)) < 0.0  # the fastest falls short
    args = (band.robots, band.targets, None, band.ghosts)
    assert len(f.constraints(*args, band.target_speeds)) == 4
    assert f(v, w, *args, target_speeds=band.target_speeds) == (v, w, False, False, 0.0)


# The filtered command against an independent oracle: every barrier recomputed here from the
# geometry (docs/safety.md, as the module states them, over every body, none pruned), the QP
# solved by quadprog and the least violation by scipy's HiGHS.


class Scene(NamedTuple):
    robots: list[tuple[float, float, float]]
    radii: list[float]
    me: int  # the filtered robot
    limits: tuple[float, float]  # v_max, w_max of robot ``index``
    present: list[bool] | None
    targets: list[tuple[float, ...]]
    target_speeds: list[float] | None
    ghosts: list[Ghost]
    params: SafetyParams
    command: tuple[float, float]


unit = st.floats(min_value=0.0, max_value=1.0)
angle = st.floats(min_value=-math.pi, max_value=math.pi)


@st.composite
def scenes(draw: st.DrawFn) -> Scene:
    """Robot ``index`` among 1-5 neighbours (one within 0.8 m), 1-3 targets, ghosts,
    obstacles and walls, all within 0.3-1.8 m of it, driven at the nearest body (or any one)
    forwards if it lies ahead, else reversing, turning either way; or driven anyhow."""
    own = draw(st.sampled_from([WAFFLE_PI, BURGER]))
    x0, y0 = draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0))

    def near(low: float, high: float) -> tuple[float, float]:
        d, b = draw(st.floats(low, high)), draw(angle)
        return x0 + d * math.cos(b), y0 + d * math.sin(b)

    n = draw(st.integers(1, 5))
    others = [(*near(0.3, 0.8 if k == 0 else 1.3), draw(angle)) for k in range(n)]
    radii = [draw(st.sampled_from([WAFFLE_PI, BURGER])).body_radius for _ in range(n)]
    index = draw(st.integers(0, n))
    robots = [*others[:index], (x0, y0, draw(angle)), *others[index:]]
    radii = [*radii[:index], own.body_radius, *radii[index:]]
    present = draw(st.none() | st.lists(st.booleans(), min_size=n + 1, max_size=n + 1))
    if present is not None:
        present[index] = True
    targets: list[tuple[float, ...]] = []
    for _ in range(draw(st.integers(1, 3))):
        x, y = near(0.6, 1.8)
        radius = draw(st.none() | st.floats(0.1, 0.3))
        targets.append((x, y) if radius is None else (x, y, radius))
    speeds = st.lists(st.floats(0.0, 0.5), min_size=len(targets), max_size=len(targets))
    target_speeds = draw(st.none() | speeds)
    ghosts = [
        Ghost(draw(st.integers(0, n)), *near(0.4, 1.5), draw(st.floats(0.1, 0.5)), draw(unit) * 0.3)
        for _ in range(draw(st.integers(0, 2)))
    ]
    obstacles = tuple(
        (*near(0.4, 1.3), draw(st.floats(0.05, 0.3))) for _ in range(draw(st.integers(0, 2)))
    )
    arena = None
    if draw(st.booleans()):
        room = [draw(st.floats(0.4, 2.0)) for _ in range(4)]
        arena = (x0 - room[0], x0 + room[1], y0 - room[2], y0 + room[3])
    params = SafetyParams(arena=arena, obstacles=obstacles)
    # The command: at the nearest body or any one (forwards if it lies ahead, else reversing),
    # or anything.
    bodies = [r[:2] for j, r in enumerate(robots) if j != index] + [t[:2] for t in targets]
    bodies += [o[:2] for o in obstacles]
    nearest = min(bodies, key=lambda q: math.dist(q, (x0, y0)))
    aim = nearest if draw(st.integers(0, 3)) else draw(st.sampled_from(bodies))
    th = robots[index][2]
    ahead = math.cos(th) * (aim[0] - x0) + math.sin(th) * (aim[1] - y0)
    v = draw(st.floats(0.2, 1.0)) * own.v_max * (1.0 if ahead >= 0.0 else -1.0)
    if draw(st.integers(0, 4)) == 0:
        v = draw(st.floats(-own.v_max, own.v_max))
    w = draw(st.floats(-own.w_max, own.w_max))
    return Scene(
        robots, radii, index, (own.v_max, own.w_max), present, targets, target_speeds,
        ghosts, params, (v, w),
    )  # fmt: skip


def _oracle(scene: Scene) -> tuple[list[HalfPlane], list[HalfPlane], list[float]]:
    """The actuator limits, and every contact's half-plane ``a . u <= b`` on the look-ahead
    velocity with its weight (a robot pair 1, any other body 0.1), from the geometry."""
    p, i = scene.params, scene.me
    g, lk, m = p.gamma, p.lookahead, p.margin
    x, y, th = scene.robots[i]
    c, s = math.cos(th), math.sin(th)
    px, py = x + lk * c, y + lk * s
    own = scene.radii[i]
    v_max, w_max = scene.limits
    hard = [(c, s, v_max), (-c, -s, v_max), (-s, c, lk * w_max), (s, -c, lk * w_max)]
    soft: list[HalfPlane] = []
    weights: list[float] = []

    def disc(q: tuple[float, float], contact: float, closing: float, share: float) -> None:
        # h = |p - q|^2 - D^2; dh/dt = 2 (p - q) . u - closing >= -share gamma h.
        dx, dy = px - q[0], py - q[1]
        h = dx * dx + dy * dy - contact * contact
        soft.append((-2.0 * dx, -2.0 * dy, share * g * h - closing))

    for j, (xj, yj, thj) in enumerate(scene.robots):
        if j == i or (scene.present is not None and not scene.present[j]):
            continue
        q = (xj + lk * math.cos(thj), yj + lk * math.sin(thj))
        disc(q, own + scene.radii[j] + m + 2 * lk, 0.0, 0.5)  # this agent's half
        weights.append(1.0)
    for t, row in enumerate(scene.targets):
        contact = own + (row[2] if len(row) > 2 else p.target_radius) + m + lk
        vt = p.target_speed_max
        if scene.target_speeds is not None:
            vt = min(vt, scene.target_speeds[t])
        disc(row[:2], contact, 2.0 * math.dist((px, py), row[:2]) * vt, 1.0)  # type: ignore[arg-type]
        weights.append(0.1)
    for ghost in scene.ghosts:
        if ghost.robot != i:
            contact = own + ghost.radius + m + lk
            disc((ghost.x, ghost.y), contact, 2.0 * contact * ghost.growth, 1.0)
            weights.append(0.1)
    for ox, oy, r in p.obstacles:
        disc((ox, oy), own + r + m + lk, 0.0, 1.0)
        weights.append(0.1)
    if p.arena is not None:
        x_min, x_max, y_min, y_max = p.arena
        wall = own + m + lk
        for ax, ay, h in (
            (1.0, 0.0, x_max - px - wall),
            (-1.0, 0.0, px - x_min - wall),
            (0.0, 1.0, y_max - py - wall),
            (0.0, -1.0, py - y_min - wall),
        ):
            soft.append((ax, ay, g * h))  # d(room)/dt = -a . u >= -gamma room
            weights.append(0.1)
    return hard, soft, weights


def _quadprog(u0: tuple[float, float], cons: list[HalfPlane]) -> tuple[float, float] | None:
    """quadprog's nearest point, each constraint once: a repeated row can make it cycle for ever
    (tests/fleet/control/test_qp.py)."""
    cons = list(dict.fromkeys(cons))
    a = np.array([[ax, ay] for ax, ay, _ in cons])
    b = np.array([c for _, _, c in cons])
    try:
        u = quadprog.solve_qp(np.eye(2), np.asarray(u0), -a.T, -b, 0)[0]
    except ValueError:  # "constraints are inconsistent, no solution"
        return None
    return float(u[0]), float(u[1])


def _excess(u: tuple[float, float], h: HalfPlane) -> float:
    """How far ``u`` lies beyond the half-plane ``h``, in units of ``u`` (< 0: inside)."""
    return (h[0] * u[0] + h[1] * u[1] - h[2]) / math.hypot(h[0], h[1])


@settings(max_examples=300, deadline=None)
@given(scenes())
def test_the_filtered_command_is_the_oracles_nearest_safe_command(scene: Scene) -> None:
    v_max, w_max = scene.limits
    f = SafetyFilter(scene.params, scene.radii, scene.me, v_max, w_max)
    v, w = scene.command
    args = (scene.robots, scene.targets, scene.present, scene.ghosts)
    speeds = scene.target_speeds
    out = f(v, w, *args, target_speeds=speeds)
    assert abs(out.v) <= v_max
    assert abs(out.w) <= w_max
    lk = scene.params.lookahead
    th = scene.robots[scene.me][2]
    c, s = math.cos(th), math.sin(th)
    u0 = (c * v - lk * s * w, s * v + lk * c * w)
    u = (c * out.v - lk * s * out.w, s * out.v + lk * c * out.w)
    hard, soft, weights = _oracle(scene)
    # The least weighted violation sigma* of the contacts within the limits, by HiGHS.
    rows = [[ax, ay, 0.0] for ax, ay, _ in hard]
    rows += [
        [ax, ay, -wk * math.hypot(ax, ay)] for (ax, ay, _), wk in zip(soft, weights, strict=True)
    ]
    lp = scipy.optimize.linprog(
        [0.0, 0.0, 1.0],
        A_ub=rows,
        b_ub=[h[2] for h in hard + soft],
        bounds=[(None, None), (None, None), (0.0, None)],
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    assert lp.status == 0
    sigma = float(lp.fun)
    for h in hard:
        assert _excess(u, h) <= 1e-9
    ours = max((_excess(u, h) / wk for h, wk in zip(soft, weights, strict=True)), default=-math.inf)
    if not out.infeasible:
        event("feasible, changed" if out.active else "feasible, untouched")
        assert sigma <= 1e-7  # the oracle finds a command that meets every constraint too
        assert ours <= 1e-7  # and the filter's meets them all
        assert out.slack == 0.0
    else:
        event("infeasible: least violation")
        assert sigma > 0.0
        assert ours == pytest.approx(sigma, abs=1e-6)  # it violates them least ...
        worst = max(_excess(u, h) for h in soft)
        assert out.slack == pytest.approx(max(worst, 0.0), abs=1e-9)  # ... as it reports
    # Nearest the controller's command among those that violate no more than that: quadprog's
    # optimum of the set relaxed by it, if notably nearer, must violate more (checked exactly
    # here: where lines are nearly parallel, its rounding moves its point a long way).
    relaxed = hard + [
        (ax, ay, b + wk * math.hypot(ax, ay) * max(ours, 0.0))
        for (ax, ay, b), wk in zip(soft, weights, strict=True)
    ]
    best = _quadprog(u0, relaxed)
    if best is not None and math.dist(u0, best) < math.dist(u0, u) - 1e-7:
        theirs = max(_excess(best, h) / wk for h, wk in zip(soft, weights, strict=True))
        assert max(_excess(best, h) for h in hard) > 1e-12 or theirs > max(ours, 0.0) + 1e-12
    if not out.active:
        assert (out.v, out.w) == (v, w)
        assert max((_excess(u0, h) for h in soft), default=-math.inf) <= 1e-9
    else:
        assert math.dist(u0, u) > 0.0 or (out.v, out.w) != (v, w)
    # binds: whether a command is on (or beyond) some contact's line, by 1e-3 relative (the
    # band around it is left out: the oracle keeps constraints the filter prunes).
    for cv, cw in ((v, w), (out.v, out.w)):
        uc = (c * cv - lk * s * cw, s * cv + lk * c * cw)
        rel = [(ax * uc[0] + ay * uc[1] - b) / (1.0 + abs(b)) for ax, ay, b in soft]
        worst = max(rel, default=-math.inf)
        if worst >= -0.5e-3:
            assert f.binds(cv, cw, *args, target_speeds=speeds)
        elif worst < -2e-3:
            assert not f.binds(cv, cw, *args, target_speeds=speeds)
