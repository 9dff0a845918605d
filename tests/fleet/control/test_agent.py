"""One agent's control step (Fig. 2): Theorem 1, equivariance, fixed points, robustness."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fleet.control.agent import AgentStep, StepResult, make_agent_step
from fleet.control.formation import hull_scale, reference_positions, rotation
from fleet.control.geometry import Point, convex_hull, hull_center, ray_exit
from fleet.control.params import ControlParams, Gains, Method
from fleet.control.pid import PidState
from fleet.control.types import FloatArray

DT = 0.02  # s, frame period of the single-integrator simulation
TWO_PI = 2.0 * math.pi
P_ONLY = Gains(kp=1.0, ki=0.0, kd=0.0)

angles = st.floats(min_value=-math.pi, max_value=math.pi)
team_sizes = st.integers(min_value=3, max_value=8)
distances = st.floats(min_value=0.3, max_value=2.0)
methods: list[Method] = ["hull", "center"]


def _coords(n: int, bound: float) -> st.SearchStrategy[FloatArray]:
    return hnp.arrays(np.float64, (n, 2), elements=st.floats(min_value=-bound, max_value=bound))


def _angle_gap(a: float, b: float) -> float:
    """|a - b| modulo 2 pi, in [0, pi]."""
    return abs(math.remainder(a - b, TWO_PI))


def _alignment_norm(xy: FloatArray) -> float:
    """rho = sqrt(p^2 + p_perp^2) of eq. 15 for a team, with d0 = 1.

    With c_b and q_b as complex numbers, p + i p_perp = sum conj(c_b) q_b.
    """
    ref = reference_positions(len(xy), 1.0)
    c = ref - ref.mean(axis=0)
    q = xy - xy.mean(axis=0)
    z = np.sum((c[:, 0] - 1j * c[:, 1]) * (q[:, 0] + 1j * q[:, 1]))
    return float(abs(z))


def _min_triangle_area(points: FloatArray) -> float:
    """Smallest |cross| over all triples, inf for fewer than three points."""
    n = len(points)
    best = math.inf
    for i in range(n):
        for j in range(i + 1, n):
            for k in range(j + 1, n):
                a, b, c = points[i], points[j], points[k]
                cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
                best = min(best, abs(float(cross)))
    return best


def _center_of(targets: FloatArray) -> Point:
    return hull_center(convex_hull(targets.tolist()))


def _team_steps(params: ControlParams, n: int) -> list[AgentStep]:
    return [make_agent_step(params, n, i) for i in range(n)]


def _team_results(
    steps: list[AgentStep], robots: FloatArray, targets: FloatArray, stamp: float = 0.0
) -> list[StepResult]:
    robot_rows, target_rows = robots.tolist(), targets.tolist()
    return [step(PidState(), stamp, robot_rows, target_rows)[0] for step in steps]


def _rotate(points: FloatArray, phi: float, pivot: FloatArray) -> FloatArray:
    r11, r12, r21, r22 = rotation(phi)
    m = np.array([[r11, r12], [r21, r22]])
    return np.asarray(pivot + (points - pivot) @ m.T, dtype=np.float64)


@st.composite
def polygon_groups(draw: st.DrawFn, sizes: tuple[int, ...] = (3, 4, 5, 6)) -> FloatArray:
    """Targets around a random point in general position (no three nearly collinear).

    Keeps the hull's vertex set stable under rigid motions: with a point a rounding error
    from an edge, q_c (the mean of the vertices) jumps when the point enters or leaves.
    """
    n = draw(st.sampled_from(sizes))
    center = draw(_coords(1, 5.0))
    jitter = draw(hnp.arrays(np.float64, n, elements=st.floats(-0.3, 0.3)))
    radii = draw(hnp.arrays(np.float64, n, elements=st.floats(0.5, 3.0)))
    theta = TWO_PI * (np.arange(n) + jitter) / n
    points = center + radii[:, None] * np.column_stack((np.cos(theta), np.sin(theta)))
    assume(_min_triangle_area(points) > 1e-3)
    return np.asarray(points, dtype=np.float64)


@st.composite
def teams_around(draw: st.DrawFn, n: int, center: Point) -> FloatArray:
    """Robot poses (n, 3) around ``center``, none near it, with a well-defined a_rot."""
    radii = draw(hnp.arrays(np.float64, n, elements=st.floats(0.5, 8.0)))
    bearings = draw(hnp.arrays(np.float64, n, elements=angles))
    headings = draw(hnp.arrays(np.float64, n, elements=angles))
    xy = np.asarray(center) + radii[:, None] * np.column_stack((np.cos(bearings), np.sin(bearings)))
    assume(_alignment_norm(xy) > 0.1)
    return np.column_stack((xy, headings))


@dataclass(frozen=True)
class MovingScene:
    robots: FloatArray  # (n_r, 2)
    base: FloatArray  # (n_t, 2) target positions at t = 0
    velocity: FloatArray  # (n_t, 2) m/s drift
    amplitude: FloatArray  # (n_t, 2) m, deformation
    omega: FloatArray  # (n_t, 1) rad/s
    phase: FloatArray  # (n_t, 1) rad
    d: float

    def targets(self, t: float) -> FloatArray:
        wave = np.sin(self.omega * t + self.phase)
        return np.asarray(self.base + self.velocity * t + self.amplitude * wave)


@st.composite
def moving_scenes(draw: st.DrawFn) -> MovingScene:
    n_r = draw(team_sizes)
    n_t = draw(st.integers(min_value=3, max_value=6))
    robots = draw(_coords(n_r, 6.0))
    assume(_alignment_norm(robots) > 0.1)
    col = hnp.arrays(np.float64, (n_t, 1), elements=st.floats(0.2, 3.0))
    return MovingScene(
        robots=robots,
        base=draw(_coords(n_t, 3.0)),
        velocity=draw(_coords(n_t, 0.5)),
        amplitude=draw(hnp.arrays(np.float64, (n_t, 2), elements=st.floats(0.0, 1.0))),
        omega=draw(col),
        phase=draw(hnp.arrays(np.float64, (n_t, 1), elements=angles)),
        d=draw(distances),
    )


# --- Theorem 1 ------------------------------------------------------------------------------


@pytest.mark.parametrize("method", methods)
@settings(max_examples=30, deadline=None)
@given(scene=moving_scenes())
def test_proportional_single_integrators_keep_a_rot_constant(
    method: Method, scene: MovingScene
) -> None:
    params = ControlParams(d=scene.d, method=method, gains=P_ONLY)
    n = len(scene.robots)
    steps = _team_steps(params, n)
    states = [PidState() for _ in range(n)]
    xy = scene.robots.copy()
    a0: float | None = None
    for k in range(200):
        t = k * DT
        poses = np.column_stack((xy, np.zeros(n))).tolist()
        targets = scene.targets(t).tolist()
        results: list[StepResult] = []
        for i, step in enumerate(steps):
            result, states[i] = step(states[i], t, poses, targets)
            results.append(result)
        assert len({r.a_rot for r in results}) == 1, "agents disagree on a_rot"
        a_rot = results[0].a_rot
        if a0 is None:
            a0 = a_rot
        assert _angle_gap(a_rot, a0) <= 1e-9, f"step {k}: a_rot {a_rot} drifted from {a0}"
        u = np.array([r.u for r in results])
        xy = xy + P_ONLY.kp * u * DT


@settings(max_examples=20, deadline=None)
@given(scene=moving_scenes())
def test_pid_single_integrators_without_anti_windup_keep_a_rot_constant(
    scene: MovingScene,
) -> None:
    """The PID part of Theorem 1: the I and D terms are linear in u, so they keep it too.

    Only without the integral's norm bound: clamping each robot's integral by its own factor
    is not linear in u: with ki = 0.5 and i_max = 0.25, a_rot drifts by ~0.1 rad in 6 s.
    """
    gains = Gains(kp=1.0, ki=0.5, kd=0.2, i_max=math.inf)
    n = len(scene.robots)
    steps = _team_steps(ControlParams(d=scene.d, method="hull", gains=gains), n)
    states = [PidState() for _ in range(n)]
    xy = scene.robots.copy()
    rho0 = rho_min = _alignment_norm(xy)
    a0: float | None = None
    for k in range(150):
        t = k * DT
        poses = np.column_stack((xy, np.zeros(n))).tolist()
        targets = scene.targets(t).tolist()
        results: list[StepResult] = []
        for i, step in enumerate(steps):
            result, states[i] = step(states[i], t, poses, targets)
            results.append(result)
        a0 = results[0].a_rot if a0 is None else a0
        # Exact in exact arithmetic; 150 steps of I and D terms accumulate rounding (~1e-9).
        # Compared modulo pi: an overshooting PID can drive the team's spread (p, p_perp)
        # through zero, which flips its direction by pi without turning it (the theorem
        # assumes rho > 0 throughout). The angle's rounding error grows as 1/rho, and what
        # it picks up while the spread is small stays, so the bound scales with rho0/min rho.
        rho_min = min(rho_min, _alignment_norm(xy))
        # 1e-7: hypothesis found a team whose spread passed near zero and picked up 7.7e-5
        # against a bound of 6.1e-5 at 2e-8 (rounding, not a drift: a drift is of order 0.1).
        tol = 1e-7 * max(1.0, rho0 / max(rho_min, 1e-300))
        assert _angle_gap(2 * results[0].a_rot, 2 * a0) <= tol, f"step {k}"
        xy = xy + np.array([r.velocity for r in results]) * DT


# --- Equivariance ---------------------------------------------------------------------------


@st.composite
def static_scenes(draw: st.DrawFn) -> tuple[ControlParams, FloatArray, FloatArray]:
    targets = draw(polygon_groups())
    robots = draw(teams_around(draw(team_sizes), _center_of(targets)))
    params = ControlParams(d=draw(distances), method=draw(st.sampled_from(methods)))
    return params, robots, targets


def _assert_close(a: Point, b: Point | FloatArray, tol: float) -> None:
    assert np.allclose(a, b, rtol=0.0, atol=tol), f"{a} != {b}"


@settings(max_examples=60, deadline=None)
@given(scene=static_scenes(), shift=_coords(1, 1e3))
def test_translating_the_scene_translates_goals_and_keeps_the_error(
    scene: tuple[ControlParams, FloatArray, FloatArray], shift: FloatArray
) -> None:
    params, robots, targets = scene
    moved = robots.copy()
    moved[:, :2] += shift
    tol = 1e-9 * (1.0 + float(np.abs(moved).max()))
    steps = _team_steps(params, len(robots))
    before = _team_results(steps, robots, targets)
    after = _team_results(steps, moved, targets + shift)
    for b, a in zip(before, after, strict=True):
        _assert_close(a.u, b.u, tol)
        assert a.s == pytest.approx(b.s, rel=1e-9)
        assert _angle_gap(a.a_rot, b.a_rot) <= 1e-9
        _assert_close(a.g, np.add(b.g, shift[0]), tol)
        _assert_close(a.desired, np.add(b.desired, shift[0]), tol)
        _assert_close(a.center, np.add(b.center, shift[0]), tol)


@settings(max_examples=60, deadline=None)
@given(scene=static_scenes(), phi=angles, pivot=_coords(1, 50.0))
def test_rotating_the_scene_rotates_the_error_and_a_rot(
    scene: tuple[ControlParams, FloatArray, FloatArray], phi: float, pivot: FloatArray
) -> None:
    params, robots, targets = scene
    turned = np.column_stack((_rotate(robots[:, :2], phi, pivot), robots[:, 2] + phi))
    turned_targets = _rotate(targets, phi, pivot)
    tol = 1e-9 * (1.0 + float(np.abs(turned).max()) + float(np.abs(pivot).max()))
    steps = _team_steps(params, len(robots))
    before = _team_results(steps, robots, targets)
    after = _team_results(steps, turned, turned_targets)
    origin = np.zeros((1, 2))
    for b, a in zip(before, after, strict=True):
        _assert_close(a.u, _rotate(np.array([b.u]), phi, origin)[0], tol)
        assert _angle_gap(a.a_rot, b.a_rot + phi) <= 1e-9
        assert a.s == pytest.approx(b.s, rel=1e-9)
        _assert_close(a.g, _rotate(np.array([b.g]), phi, pivot)[0], tol)
        _assert_close(a.center, _rotate(np.array([b.center]), phi, pivot)[0], tol)


@settings(max_examples=60, deadline=None)
@given(scene=static_scenes(), phi=angles, pivot=_coords(1, 50.0))
def test_rotating_the_scene_with_the_headings_keeps_the_unicycle_command(
    scene: tuple[ControlParams, FloatArray, FloatArray], phi: float, pivot: FloatArray
) -> None:
    params, robots, targets = scene
    turned = np.column_stack((_rotate(robots[:, :2], phi, pivot), robots[:, 2] + phi))
    steps = _team_steps(params, len(robots))
    before = _team_results(steps, robots, targets)
    after = _team_results(steps, turned, _rotate(targets, phi, pivot))
    for b, a in zip(before, after, strict=True):
        assert a.v == pytest.approx(b.v, abs=1e-9)
        assert a.w == pytest.approx(b.w, abs=1e-9)


def test_translating_a_small_group_far_away_translates_its_center() -> None:
    triangle = 1e-5 * np.array([[0.0, 0.0], [3.0, 0.5], [1.0, 2.0]])
    shift = np.array([1e4, 1e4])
    robots = np.array([[2.0, 0.0, 0.0], [-1.0, 1.7, 0.0], [-1.0, -1.7, 0.0]])
    moved = robots + np.array([*shift, 0.0])
    step = make_agent_step(ControlParams(d=1.0, method="hull"), 3, 0)
    near, _ = step(PidState(), 0.0, robots.tolist(), triangle.tolist())
    far, _ = step(PidState(), 0.0, moved.tolist(), (triangle + shift).tolist())
    assert near.center == pytest.approx((1.333333e-5, 0.833333e-5), rel=1e-5)
    _assert_close(far.center, np.asarray(near.center) + shift, 1e-9)


# --- The desired configuration is a fixed point ---------------------------------------------


def _desired_team(
    params: ControlParams, a: float, targets: FloatArray, headings: FloatArray
) -> tuple[FloatArray, list[Point]]:
    """Robot poses on their goals q_c + s_i R q*_i, and their g_i, from eqs. 3-10 by hand."""
    hull = convex_hull(targets.tolist())
    qc = hull_center(hull)
    r11, r12, r21, r22 = rotation(a)
    robots = np.empty((len(headings), 3))
    exits: list[Point] = []
    for i, (x, y) in enumerate(reference_positions(len(headings), params.d0).tolist()):
        direction = (r11 * x + r12 * y, r21 * x + r22 * y)  # R q*_i
        g = ray_exit(hull, qc, direction)
        s = hull_scale(qc, g, params.d, math.hypot(x, y))
        robots[i] = (qc[0] + s * direction[0], qc[1] + s * direction[1], headings[i])
        exits.append(g)
    return robots, exits


@st.composite
def desired_configurations(
    draw: st.DrawFn,
) -> tuple[ControlParams, float, FloatArray, FloatArray, list[Point]]:
    """(params, a, robot poses on their goals, targets, g_i)."""
    n = draw(team_sizes)
    a = draw(angles)
    # Not two targets: a segment's g_i jumps from its midpoint to an end when the ray is on
    # its axis, and R q*_i a rounding error off the axis puts the robot exactly on it.
    targets = draw(polygon_groups(sizes=(1, 3, 4, 5, 6)))
    params = ControlParams(d=draw(distances), method="hull", d0=draw(st.floats(0.5, 3.0)))
    headings = draw(hnp.arrays(np.float64, n, elements=angles))
    robots, exits = _desired_team(params, a, targets, headings)
    return params, a, robots, targets, exits


@settings(max_examples=80, deadline=None)
@given(config=desired_configurations())
def test_at_the_desired_configuration_a_rot_is_the_formation_angle(
    config: tuple[ControlParams, float, FloatArray, FloatArray, list[Point]],
) -> None:
    params, a, robots, targets, _ = config
    for result in _team_results(_team_steps(params, len(robots)), robots, targets):
        assert _angle_gap(result.a_rot, a) <= 1e-9


@settings(max_examples=80, deadline=None)
@given(config=desired_configurations())
def test_at_the_desired_configuration_the_error_vanishes(
    config: tuple[ControlParams, float, FloatArray, FloatArray, list[Point]],
) -> None:
    params, _, robots, targets, _ = config
    tol = 1e-9 * (1.0 + float(np.abs(robots[:, :2]).max()))
    for result in _team_results(_team_steps(params, len(robots)), robots, targets):
        assert math.hypot(*result.u) <= tol
        assert math.hypot(*result.velocity) <= tol


@settings(max_examples=80, deadline=None)
@given(config=desired_configurations())
def test_at_the_desired_configuration_robots_keep_distance_d_from_their_exit_point(
    config: tuple[ControlParams, float, FloatArray, FloatArray, list[Point]],
) -> None:
    params, _, robots, targets, exits = config
    results = _team_results(_team_steps(params, len(robots)), robots, targets)
    for (x, y, _), result, g in zip(robots.tolist(), results, exits, strict=True):
        _assert_close(result.g, g, 1e-9 * (1.0 + float(np.abs(robots).max())))
        assert math.hypot(x - result.g[0], y - result.g[1]) == pytest.approx(params.d, rel=1e-9)


# --- Degenerate frames ----------------------------------------------------------------------

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])  # q_c = (1, 1)
_RING_ANGLES = TWO_PI * np.arange(5) / 5 + 0.3
RING: FloatArray = np.column_stack(
    (1.0 + 3.0 * np.cos(_RING_ANGLES), 1.0 + 3.0 * np.sin(_RING_ANGLES), _RING_ANGLES + 1.0)
)


def _with_robot(index: int, x: float, y: float) -> FloatArray:
    robots: FloatArray = RING.copy()  # annotated: numpy's Self is Any before Python 3.11
    robots[index, :2] = (x, y)
    return robots


def _all_at(x: float, y: float) -> FloatArray:
    return np.column_stack((np.full(5, x), np.full(5, y), _RING_ANGLES))


DEGENERATE_FRAMES: dict[str, tuple[FloatArray, FloatArray]] = {
    "one target": (RING, np.array([[1.0, 1.0]])),
    "coincident targets": (RING, np.array([[1.0, 1.0]] * 4)),
    "two targets": (RING, np.array([[0.0, 0.0], [2.0, 2.0]])),
    "collinear targets": (RING, np.array([[0.0, 0.0], [0.5, 0.5], [1.5, 1.5], [2.0, 2.0]])),
    "duplicate targets": (RING, np.vstack((SQUARE, SQUARE[:2], SQUARE[:1]))),
    "robot at q_c": (_with_robot(0, 1.0, 1.0), SQUARE),
    "robot at a single target": (_with_robot(2, 1.0, 1.0), np.array([[1.0, 1.0]])),
    "robot at the middle of a segment": (_with_robot(1, 1.0, 1.0), SQUARE[[0, 2]]),
    "robot inside the hull": (_with_robot(3, 1.5, 0.4), SQUARE),
    "robot on a target": (_with_robot(4, 2.0, 2.0), SQUARE),
    "all robots at one point": (_all_at(5.0, -3.0), SQUARE),
    "all robots at q_c": (_all_at(1.0, 1.0), SQUARE),
    "targets far away": (RING, SQUARE + 1e4),
    "tiny group": (RING, 1.0 + 1e-6 * SQUARE),
    "tiny group far away": (RING, 1e4 + 1e-6 * SQUARE),
}


def _assert_finite_and_bounded(result: StepResult, params: ControlParams) -> None:
    values = [result.v, result.w, *result.velocity, *result.u, result.s, *result.g]
    values += [*result.desired, *result.center, result.a_rot]
    assert all(math.isfinite(v) for v in values), result
    assert abs(result.v) <= params.v_max
    assert abs(result.w) <= params.w_max


@pytest.mark.parametrize("method", methods)
@pytest.mark.parametrize("name", list(DEGENERATE_FRAMES))
def test_degenerate_frames_give_finite_bounded_commands(name: str, method: Method) -> None:
    robots, targets = (a.tolist() for a in DEGENERATE_FRAMES[name])
    params = ControlParams(d=0.8, method=method)
    for step in _team_steps(params, len(robots)):
        state = PidState()
        for stamp in (0.0, 0.1, 0.2):  # later frames exercise the integral and derivative
            result, state = step(state, stamp, robots, targets)
            _assert_finite_and_bounded(result, params)


grid = st.integers(min_value=-2, max_value=2).map(float)
grid_points = st.tuples(grid, grid)


@settings(max_examples=100, deadline=None)
@given(
    targets=st.lists(grid_points, min_size=1, max_size=6),
    robots=st.lists(st.tuples(grid, grid, grid), min_size=3, max_size=6),
    method=st.sampled_from(methods),
)
def test_frames_on_a_coarse_grid_give_finite_bounded_commands(
    targets: list[Point], robots: list[tuple[float, float, float]], method: Method
) -> None:
    """Grid points make coincident robots, collinear targets and robots on q_c likely."""
    params = ControlParams(d=0.5, method=method)
    for step in _team_steps(params, len(robots)):
        _, state = step(PidState(), 0.0, robots, targets)
        result, _ = step(state, 0.1, robots, targets)
        _assert_finite_and_bounded(result, params)


def test_a_robot_on_q_c_takes_its_exit_point_along_its_own_goal_direction() -> None:
    params = ControlParams(d=0.8, method="hull")
    robots = _all_at(1.0, 1.0)  # a_rot = 0 for a team at one point
    ref = reference_positions(5, params.d0)
    hull = convex_hull(SQUARE.tolist())
    for i, result in enumerate(_team_results(_team_steps(params, 5), robots, SQUARE)):
        assert result.a_rot == 0.0
        expected = ray_exit(hull, (1.0, 1.0), (float(ref[i, 0]), float(ref[i, 1])))
        _assert_close(result.g, expected, 1e-12)


# --- Saturation, shapes and arguments -------------------------------------------------------

FAR_TARGETS = np.array([[50.0, 0.0], [52.0, 0.0], [51.0, 2.0]])  # far along +x from RING


def test_linear_speed_is_saturated_to_v_max() -> None:
    params = ControlParams(d=1.0, method="hull")
    robots = RING.copy()
    robots[:, 2] = 0.0  # every robot faces the far targets
    for result in _team_results(_team_steps(params, 5), robots, FAR_TARGETS):
        assert result.velocity[0] * params.gains.kv > params.v_max  # the raw command exceeds it
        assert result.v == params.v_max


def test_reversing_speed_is_saturated_to_minus_v_max() -> None:
    params = ControlParams(d=1.0, method="hull")
    robots = RING.copy()
    robots[:, 2] = math.pi  # every robot faces away from the far targets
    for result in _team_results(_team_steps(params, 5), robots, FAR_TARGETS):
        assert result.v == -params.v_max


def test_turn_rate_is_saturated_to_w_max() -> None:
    params = ControlParams(d=1.0, method="hull")
    robots = RING.copy()
    robots[:, 2] = -math.pi / 2  # the far targets are on every robot's left
    for result in _team_results(_team_steps(params, 5), robots, FAR_TARGETS):
        assert result.w == params.w_max


def test_small_errors_map_through_eq_13_unsaturated() -> None:
    params = ControlParams(d=1.0, method="hull", gains=Gains(kp=1.2, kv=1.0, kw=4.0))
    robots, _ = _desired_team(params, 0.4, SQUARE, _RING_ANGLES)
    robots[0, :2] += (0.01, 0.02)
    result, _ = make_agent_step(params, 5, 0)(PidState(), 0.0, robots.tolist(), SQUARE.tolist())
    assert 0.005 < math.hypot(*result.u) < 0.05
    vx, vy = result.velocity
    theta = robots[0, 2]
    g = params.gains
    assert result.velocity == pytest.approx((g.kp * result.u[0], g.kp * result.u[1]))
    assert result.v == pytest.approx(g.kv * (math.cos(theta) * vx + math.sin(theta) * vy))
    assert result.w == pytest.approx(g.kw * (-math.sin(theta) * vx + math.cos(theta) * vy))
    assert abs(result.v) < params.v_max
    assert abs(result.w) < params.w_max


@pytest.mark.parametrize("shape", [(5, 2), (4, 3), (6, 3), (5,), (5, 3, 1)])
def test_robots_of_the_wrong_shape_are_rejected_naming_the_shape(
    shape: tuple[int, ...],
) -> None:
    step = make_agent_step(ControlParams(d=1.0, method="hull"), 5, 0)
    with pytest.raises(ValueError, match=r"robots must have shape \(5, 3\)"):
        step(PidState(), 0.0, np.zeros(shape).tolist(), SQUARE.tolist())


@pytest.mark.parametrize("shape", [(0, 2), (4, 4), (4,), (4, 1), (2, 2, 2)])
def test_targets_of_the_wrong_shape_are_rejected_naming_the_shape(
    shape: tuple[int, ...],
) -> None:
    step = make_agent_step(ControlParams(d=1.0, method="hull"), 5, 0)
    with pytest.raises(ValueError, match=r"targets must have shape \(n_t >= 1, 2\.\.3\)"):
        step(PidState(), 0.0, RING.tolist(), np.zeros(shape).tolist())


@pytest.mark.parametrize("n", [-1, 0, 1, 2])
def test_teams_of_fewer_than_three_robots_are_rejected(n: int) -> None:
    with pytest.raises(ValueError, match="at least 3 robots"):
        make_agent_step(ControlParams(d=1.0, method="hull"), n, 0)


@pytest.mark.parametrize("index", [-1, 5, 6])
def test_an_index_outside_the_team_is_rejected(index: int) -> None:
    with pytest.raises(ValueError, match=r"index must be in \[0, 5\)"):
        make_agent_step(ControlParams(d=1.0, method="hull"), 5, index)


@pytest.mark.parametrize("frame", ["one target", "duplicate targets", "targets far away"])
def test_center_method_uses_the_fixed_scale_center_radius_over_d0(frame: str) -> None:
    robots, targets = DEGENERATE_FRAMES[frame]
    params = ControlParams(d=0.8, method="center", d0=2.0, center_radius=1.5)
    for result in _team_results(_team_steps(params, 5), robots, targets):
        assert result.s == pytest.approx(1.5 / 2.0, rel=1e-12)


def test_hull_method_scale_is_exit_distance_plus_d_over_d0() -> None:
    params = ControlParams(d=0.8, method="hull", d0=2.0)
    robots = _with_robot(0, 1.0, -3.0)  # straight below q_c = (1, 1): exits at (1, 0)
    result, _ = make_agent_step(params, 5, 0)(PidState(), 0.0, robots.tolist(), SQUARE.tolist())
    assert result.g == pytest.approx((1.0, 0.0))
    assert result.s == pytest.approx((1.0 + 0.8) / 2.0)


# --- Purity ---------------------------------------------------------------------------------


def _busy_state() -> PidState:
    return PidState(stamp=1.0, error=(0.3, -0.2), integral=(0.05, 0.01), derivative=(0.1, 0.4))


def test_the_step_returns_identical_outputs_for_identical_inputs() -> None:
    step = make_agent_step(ControlParams(d=0.8, method="hull"), 5, 2)
    first = step(_busy_state(), 1.1, RING.tolist(), SQUARE.tolist())
    step(PidState(), 7.0, _all_at(3.0, 3.0).tolist(), (SQUARE + 5.0).tolist())  # unrelated
    again = step(_busy_state(), 1.1, RING.tolist(), SQUARE.tolist())
    assert again == first


def test_the_step_does_not_modify_its_input_rows() -> None:
    robots, targets = RING.tolist(), SQUARE.tolist()
    step = make_agent_step(ControlParams(d=0.8, method="hull"), 5, 2)
    state = _busy_state()
    step(state, 1.1, robots, targets)
    assert np.array_equal(robots, RING)
    assert np.array_equal(targets, SQUARE)
    assert state == _busy_state()


def test_the_step_accepts_read_only_rows() -> None:
    robots = tuple(tuple(row) for row in RING.tolist())
    targets = tuple(tuple(row) for row in SQUARE.tolist())
    step = make_agent_step(ControlParams(d=0.8, method="hull"), 5, 2)
    result, _ = step(_busy_state(), 1.1, robots, targets)
    assert result == step(_busy_state(), 1.1, RING.tolist(), SQUARE.tolist())[0]
