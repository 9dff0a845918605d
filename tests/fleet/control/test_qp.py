"""The exact 2-variable QP of the safety filter against quadprog, a maintained solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
import quadprog
import scipy.optimize
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fleet.control.qp import TOLERANCE, HalfPlane, least_violation, nearest_feasible

num = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False, allow_infinity=False)
HIGHS_TIGHT = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
half_planes = st.lists(st.tuples(num, num, num), min_size=1, max_size=12)


def _quadprog(u0: tuple[float, float], cons: list[HalfPlane]) -> np.ndarray | None:
    """min 1/2 |u|^2 - u0 . u subject to -A u >= -b, as quadprog states it. Each constraint once:
    quadprog can cycle for ever on a repeated row (a CI run hung on two copies of one line), and
    the repeat leaves the set the same."""
    cons = list(dict.fromkeys(cons))
    a = np.array([[ax, ay] for ax, ay, _ in cons])
    b = np.array([c for _, _, c in cons])
    try:
        return quadprog.solve_qp(np.eye(2), np.asarray(u0), -a.T, -b, 0)[0]  # type: ignore[no-any-return]
    except ValueError:  # "constraints are inconsistent, no solution"
        return None


@settings(max_examples=500, deadline=None)
@given(st.tuples(num, num), half_planes)
@example(  # a 7e-5 rad wedge: the point is ill-conditioned, the distance is not
    (0.0, -2.25), [(0.0, 4.5, -5.960464477539063e-08), (0.00015324819211726132, -2.0625, 0.0)]
)
@example((2.0, 0.0), [(1.0, 0.0, 1.0), (1.0, -1.0, 0.0), (-1.0, -5.96e-08, -2.0)])  # far corner
@example(  # a 3e-8 rad wedge: quadprog's point, 4e-9 outside it, is 4e-9 nearer than the optimum
    (1.0, 0.0), [(0.0, -2.0, 0.0), (7.185249468110096e-08, 2.25, 0.0)]
)
@example(  # a 2e-8 rad wedge whose corner lies at x = -4.9e7: quadprog calls it infeasible
    (0.0, 0.0), [(0.0, -1.0, 0.0), (2.054797738960407e-08, 1.0, -1.0)]
)
def test_nearest_feasible_agrees_with_quadprog(
    u0: tuple[float, float], cons: list[HalfPlane]
) -> None:
    cons = [(ax, ay, b) for ax, ay, b in cons if math.hypot(ax, ay) > 1e-3]
    if not cons:
        return
    ours = nearest_feasible(u0, cons)
    theirs = _quadprog(u0, cons)
    if ours is None:
        # quadprog must call it infeasible too, except on the knife's edge of a feasible set
        # with no interior, where the two solvers' tolerances may disagree: the largest disc
        # inside the set (HiGHS: max t s.t. a . u + |a| t <= b) has no radius to speak of.
        if theirs is not None:
            rows = [[ax, ay, math.hypot(ax, ay)] for ax, ay, _ in cons]
            disc = scipy.optimize.linprog(
                [0.0, 0.0, -1.0],
                A_ub=rows,
                b_ub=[b for _, _, b in cons],
                bounds=[(None, None), (None, None), (None, 1.0)],
                options=HIGHS_TIGHT,
            )
            assert disc.status == 0
            assert -disc.fun < 1e-6, f"quadprog's {theirs}: ours calls it infeasible"
        return
    # Feasible (to the solver's tolerance) and no farther from u0 than quadprog's optimum: the
    # optimum of a strictly convex QP, however ill-conditioned. (Comparing the points instead
    # fails on near-parallel lines, where a slack of 4e-9 on one constraint moves the corner
    # of a 7e-5 rad wedge by 1e-5; and a far corner once lay at 1.7e7.)
    x, y = ours
    for ax, ay, b in cons:
        assert ax * x + ay * y <= b + 1e-8 * (1.0 + abs(b) + abs(ax) + abs(ay))
    # Optimal (KKT): u0 - ours is a non-negative combination of the constraints it touches.
    gap = np.array([u0[0] - x, u0[1] - y])
    touching = [(ax, ay) for ax, ay, b in cons if ax * x + ay * y >= b - 1e-8 * (1.0 + abs(b))]
    if touching:
        _, residual = scipy.optimize.nnls(np.array(touching).T, gap)
    else:
        residual = float(np.linalg.norm(gap))
    assert residual <= 1e-6 * (1.0 + float(np.linalg.norm(gap)))
    if theirs is None:
        # quadprog gave up on a feasible set (the far corner of a thin wedge, 4.9e7 away): our
        # point, feasible and optimal by the checks above, is the evidence that it is not empty.
        return
    # And no farther than quadprog's optimum, up to how far quadprog's own point may lie
    # outside a thin wedge (its tolerance; seen at 4e-9).
    best = math.dist(u0, (float(theirs[0]), float(theirs[1])))
    assert math.dist(u0, ours) <= best + 1e-6 * (1.0 + best)


def test_a_feasible_point_comes_back_unchanged() -> None:
    u0 = (0.1, 0.2)
    assert nearest_feasible(u0, [(1.0, 0.0, 1.0), (0.0, 1.0, 1.0)]) is u0


def test_one_violated_constraint_projects_onto_its_line() -> None:
    assert nearest_feasible((2.0, 1.0), [(1.0, 0.0, 1.0)]) == pytest.approx((1.0, 1.0))


def test_two_violated_constraints_meet_at_their_corner() -> None:
    got = nearest_feasible((2.0, 2.0), [(1.0, 0.0, 1.0), (0.0, 1.0, 0.5)])
    assert got == pytest.approx((1.0, 0.5))


def test_a_violated_line_meets_a_met_one_at_the_optimum() -> None:
    # x >= 1 (violated at u0) and x + y <= 0.5 (met there): the projection (1, 0) breaks the
    # second, so the optimum is the corner of the two lines, found from the violated one.
    assert nearest_feasible((0.0, 0.0), [(-1.0, 0.0, -1.0), (1.0, 1.0, 0.5)]) == pytest.approx(
        (1.0, -0.5)
    )


def test_a_feasible_projection_is_not_replaced_by_a_farther_corner() -> None:
    # x >= 0 projects u0 = (-0.5, 0) on (0, 0), which meets -x + y <= 0.2; the second line's
    # corner with the first, (0, 0.2), is feasible too but farther.
    got = nearest_feasible((-0.5, 0.0), [(-1.0, 0.0, 0.0), (-1.0, 1.0, 0.2)])
    assert got == pytest.approx((0.0, 0.0))


def test_conflicting_constraints_are_infeasible() -> None:
    assert nearest_feasible((0.0, 0.0), [(1.0, 0.0, -1.0), (-1.0, 0.0, -1.0)]) is None
    assert nearest_feasible((0.0, 0.0), [(0.0, 0.0, -1.0)]) is None


def test_a_met_constraint_with_a_zero_normal_is_ignored() -> None:
    got = nearest_feasible((2.0, 0.0), [(0.0, 0.0, 1.0), (1.0, 0.0, 1.0)])
    assert got == pytest.approx((1.0, 0.0))
    # 0 <= 0: just met (two bodies at one point, exactly on their contact distance's edge).
    assert nearest_feasible((2.0, 0.0), [(0.0, 0.0, 0.0), (1.0, 0.0, 1.0)]) == (1.0, 0.0)


def test_a_normal_too_small_to_square_counts_as_zero() -> None:
    assert nearest_feasible((2.0, 0.0), [(1e-160, 0.0, 1.0), (1.0, 0.0, 1.0)]) == (1.0, 0.0)
    assert nearest_feasible((2.0, 0.0), [(1e-160, 0.0, -1.0), (1.0, 0.0, 1.0)]) is None


def _box(theta: float, v_max: float, lateral: float) -> list[HalfPlane]:
    """The filter's actuator limits: a rectangle in u, turned by the heading ``theta``."""
    c, s = math.cos(theta), math.sin(theta)
    return [(c, s, v_max), (-c, -s, v_max), (-s, c, lateral), (s, -c, lateral)]


@settings(max_examples=400, deadline=None)
@given(
    st.tuples(num, num),
    st.floats(min_value=-math.pi, max_value=math.pi),
    st.lists(st.tuples(num, num, num), min_size=1, max_size=7),
    st.lists(st.sampled_from([1.0, 0.1]), min_size=7, max_size=7),
)
@example(  # a 6.1e-5 rad wedge: 1e-9 of relaxation moves its corner 3.3e-5 nearer u0
    (0.0, 1.0), 0.0, [(1.0, 0.0, 0.0), (-1.0, 6.1e-05, 0.0)], [1.0] * 7
)
@example(  # infeasible by 2e-7 only: HiGHS's default tolerance calls it feasible
    (0.0, 0.0), 0.0, [(3.0, 0.0, -1.192092896e-07), (-2.0, 0.0, 0.0)], [0.1] * 7
)
def test_least_violation_agrees_with_linprog_and_quadprog(
    u0: tuple[float, float], theta: float, soft: list[HalfPlane], weights: list[float]
) -> None:
    soft = [(ax, ay, b) for ax, ay, b in soft if math.hypot(ax, ay) > 1e-3]
    if not soft:
        return
    weights = weights[: len(soft)]
    hard = _box(theta, 0.26, 0.09)
    out = least_violation(u0, hard, soft, weights)
    assert out is not None  # the box is never empty
    (x, y), sigma = out
    # 1. The least slack: min sigma over (u, sigma) s.t. a.u - w|a| sigma <= b, hard, by HiGHS.
    rows = [[ax, ay, 0.0] for ax, ay, _ in hard]
    rows += [
        [ax, ay, -w * math.hypot(ax, ay)] for (ax, ay, _), w in zip(soft, weights, strict=True)
    ]
    rhs = [b for _, _, b in hard] + [b for _, _, b in soft]
    # HiGHS's default feasibility tolerance (1e-7) reads a sigma of 2e-7 as 0: tightened.
    lp = scipy.optimize.linprog(
        [0.0, 0.0, 1.0],
        A_ub=rows,
        b_ub=rhs,
        bounds=[(None, None), (None, None), (0.0, None)],
        options=HIGHS_TIGHT,
    )
    assert lp.status == 0
    assert sigma == pytest.approx(lp.fun, abs=1e-7)
    # The command is within the limits and violates each constraint by no more than sigma.
    for ax, ay, b in hard:
        assert ax * x + ay * y <= b + 1e-8
    for (ax, ay, b), w in zip(soft, weights, strict=True):
        assert ax * x + ay * y <= b + w * math.hypot(ax, ay) * sigma + 1e-7 * (1.0 + abs(b))
    # 2. Nearest u0 among those: quadprog on the problem relaxed by exactly what ours violates,
    # and KKT. Where two lines are nearly parallel, a hair of relaxation (or of quadprog's own
    # tolerance) opens their wedge a long way (6.1e-5 rad: 1e-9 moves the corner by 3e-5), so
    # a point of quadprog's notably nearer u0 must be one that violates more, checked exactly.
    ours = max(
        0.0,
        *(
            (ax * x + ay * y - b) / (w * math.hypot(ax, ay))
            for (ax, ay, b), w in zip(soft, weights, strict=True)
        ),
    )
    relaxed = hard + [
        (ax, ay, b + w * math.hypot(ax, ay) * ours)
        for (ax, ay, b), w in zip(soft, weights, strict=True)
    ]
    theirs = _quadprog(u0, relaxed)
    if theirs is not None:  # None only at a single point, to quadprog's tolerance
        best = math.dist(u0, (float(theirs[0]), float(theirs[1])))
        if math.dist(u0, (x, y)) > best + 1e-6 * (1.0 + best):
            tx, ty = float(theirs[0]), float(theirs[1])
            outside = max((ax * tx + ay * ty - b) / math.hypot(ax, ay) for ax, ay, b in relaxed)
            assert outside > 1e-12, "a point nearer u0 violates no more than ours"
    gap = np.array([u0[0] - x, u0[1] - y])
    touching = [(ax, ay) for ax, ay, b in relaxed if ax * x + ay * y >= b - 1e-7 * (1.0 + abs(b))]
    if touching:
        _, residual = scipy.optimize.nnls(np.array(touching).T, gap)
    else:
        residual = float(np.linalg.norm(gap))
    assert residual <= 1e-6 * (1.0 + float(np.linalg.norm(gap)))


def test_least_violation_of_a_feasible_problem_is_the_nearest_point() -> None:
    u0 = (0.5, 0.0)
    out = least_violation(u0, _box(0.0, 0.26, 0.09), [(1.0, 0.0, 0.1)], [1.0])
    assert out is not None
    assert out[0] == pytest.approx((0.1, 0.0))
    assert out[1] == 0.0


def test_the_lighter_weight_gives_way_less() -> None:
    # Two opposite constraints that cannot both hold: u_x <= -0.1 and u_x >= 0.1. With
    # weights 1 and 0.1 the violation splits 10:1: u_x + 0.1 = sigma, 0.1 - u_x = 0.1 sigma,
    # so sigma = 0.2 / 1.1.
    soft = [(1.0, 0.0, -0.1), (-1.0, 0.0, -0.1)]
    out = least_violation((0.0, 0.0), _box(0.0, 0.26, 0.09), soft, [1.0, 0.1])
    assert out is not None
    (x, _), sigma = out
    assert sigma == pytest.approx(0.2 / 1.1)
    assert x == pytest.approx(0.1 - 0.1 * 0.2 / 1.1)


def test_least_violation_names_a_bad_weight() -> None:
    with pytest.raises(ValueError, match="weights"):
        least_violation((0.0, 0.0), _box(0.0, 0.26, 0.09), [(1.0, 0.0, -1.0)], [0.0])


def test_least_violation_names_a_count_mismatch() -> None:
    with pytest.raises(ValueError, match="2 weights for 1 constraints"):
        least_violation((0.0, 0.0), _box(0.0, 0.26, 0.09), [(1.0, 0.0, -1.0)], [1.0, 1.0])


def test_a_feasible_problems_least_violation_is_exactly_its_nearest_point() -> None:
    # Not the nearest point of the problem relaxed by a hair (as an infeasible one's is).
    u0, hard, soft = (0.5, 0.3), _box(0.4, 0.26, 0.09), [(1.0, 0.2, 0.1), (0.3, -1.0, 0.02)]
    out = least_violation(u0, hard, soft, [1.0, 0.1])
    assert out == (nearest_feasible(u0, [*hard, *soft]), 0.0)


def test_a_soft_constraint_with_a_zero_normal_bounds_the_slack_from_below() -> None:
    # Two bodies at one point: 0 <= -0.5 holds for no u; by its weight 0.5 it needs
    # sigma >= 1, under which the other constraint (u_x <= -0.1 + sigma) lets u0 through.
    soft = [(0.0, 0.0, -0.5), (1.0, 0.0, -0.1)]
    out = least_violation((0.1, 0.05), _box(0.0, 0.26, 0.09), soft, [0.5, 1.0])
    assert out is not None
    assert out[0] == pytest.approx((0.1, 0.05))
    assert out[1] == pytest.approx(1.0)


def test_least_violation_with_only_a_zero_normal_keeps_u0_and_its_floor() -> None:
    out = least_violation((0.1, 0.05), _box(0.0, 0.26, 0.09), [(0.0, 0.0, -0.5)], [0.5])
    assert out == ((0.1, 0.05), 1.0)


def test_least_violation_of_contradictory_hard_constraints_is_none() -> None:
    hard = [(1.0, 0.0, -1.0), (-1.0, 0.0, -1.0), (0.0, 1.0, 1.0), (0.0, -1.0, 1.0)]
    assert least_violation((0.0, 0.0), hard, [(1.0, 1.0, 0.0)], [1.0]) is None


def test_a_farther_violated_lines_projection_beats_a_nearer_lines_corner() -> None:
    # u0 = 0 breaks y >= 0.1 (distance 0.1) and x + y >= 1 (distance 0.71). The nearer line's
    # projection (0, 0.1) breaks the farther one, and its corner with it, (0.9, 0.1), is
    # feasible; but the farther line's own projection (0.5, 0.5) is feasible and nearer u0:
    # the optimum, whichever line comes first. (quadprog agrees.)
    near, far = (0.0, -1.0, -0.1), (-1.0, -1.0, -1.0)
    for cons in ([near, far], [far, near]):
        got = nearest_feasible((0.0, 0.0), cons)
        assert got == pytest.approx((0.5, 0.5))
        theirs = _quadprog((0.0, 0.0), cons)
        assert theirs is not None
        assert got == pytest.approx((float(theirs[0]), float(theirs[1])))


@pytest.mark.parametrize("angle", [1e-5, 1e-9])
@pytest.mark.parametrize("scale", [1e-2, 1.0, 1e2])
def test_a_thin_wedge_keeps_its_apex_whatever_the_scale_of_its_normals(
    angle: float, scale: float
) -> None:
    # The wedge 0 <= y <= x tan(angle) lies in x >= 0 (y cos <= x sin with y >= 0), and its
    # apex (0, 0) is its only point at x = 0: the nearest to u0 = (-1000, 0). Scaling a
    # constraint's (a, b) by a positive factor leaves its half-plane as it is, so the answer
    # may not depend on `scale`: the lines are parallel only when the angle between them is,
    # not when their normals are short. (The projection on the slanted line, at y < 0, breaks
    # y >= 0 by more than the tolerance even at 1e-9 rad, so the apex has to be found.)
    s, c = math.sin(angle), math.cos(angle)
    cons = [(-s * scale, c * scale, 0.0), (0.0, -scale, 0.0)]
    for order in (cons, cons[::-1]):
        assert nearest_feasible((-1000.0, 0.0), order) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_a_constraint_is_met_up_to_its_documented_slack_and_no_further() -> None:
    # TOLERANCE is relative to the constraint's scale: a . u <= b + TOLERANCE (1 + |b| + |a|_1).
    ax, ay, b = 1.0, 0.0, 0.5
    edge = b + TOLERANCE * (1.0 + abs(b) + abs(ax) + abs(ay))
    at_edge = (edge, 0.3)
    assert nearest_feasible(at_edge, [(ax, ay, b)]) is at_edge
    beyond = (math.nextafter(edge, math.inf), 0.3)
    assert nearest_feasible(beyond, [(ax, ay, b)]) == pytest.approx((0.5, 0.3), abs=1e-15)


def test_a_zero_normal_gets_the_same_slack_as_any_other_constraint() -> None:
    # 0 <= b with b = -1e-9 is met within TOLERANCE (1 + |b|); b = -1.000000002e-9 is not.
    # u0 = (2, 0) breaks x <= 1, so the zero normal is judged on the way to the projection.
    inside, outside = -1e-9, -1.000000002e-9
    assert inside + TOLERANCE * (1.0 + abs(inside)) >= 0.0  # the slack, as documented
    assert outside + TOLERANCE * (1.0 + abs(outside)) < 0.0
    assert nearest_feasible((2.0, 0.0), [(0.0, 0.0, inside), (1.0, 0.0, 1.0)]) == (1.0, 0.0)
    assert nearest_feasible((2.0, 0.0), [(0.0, 0.0, outside), (1.0, 0.0, 1.0)]) is None
    # And the same verdict when u0 itself is feasible otherwise (the first check).
    u0 = (0.5, 0.0)
    assert nearest_feasible(u0, [(0.0, 0.0, inside), (1.0, 0.0, 1.0)]) is u0
    assert nearest_feasible(u0, [(0.0, 0.0, outside), (1.0, 0.0, 1.0)]) is None
    # At the slack's very edge, b = -TOLERANCE (1 + |b|) to the last bit, both checks meet it.
    edge = -1.0000000010000002e-09
    assert edge == -TOLERANCE * (1.0 + abs(edge))
    assert nearest_feasible(u0, [(0.0, 0.0, edge), (1.0, 0.0, 1.0)]) is u0
    assert nearest_feasible((2.0, 0.0), [(0.0, 0.0, edge), (1.0, 0.0, 1.0)]) == (1.0, 0.0)


@pytest.mark.parametrize("b", [0.0, -1e-9, -1.000000002e-9, -1.0])
def test_a_hard_constraint_with_a_zero_normal_is_met_or_empties_the_hard_set(b: float) -> None:
    # 0 <= b among the hard constraints: met (within the slack, as any constraint) it changes
    # nothing; broken, no command meets the hard set (HiGHS agrees) and the answer is None,
    # not a command that "violates nothing".
    hard, soft, weights = _box(0.3, 0.26, 0.09), [(1.0, 0.0, 0.5), (-1.0, 0.2, -0.4)], [1.0, 0.1]
    with_it = [*hard, (0.0, 0.0, b)]
    lp = scipy.optimize.linprog(
        [0.0, 0.0],
        A_ub=[[ax, ay] for ax, ay, _ in with_it],
        b_ub=[c for _, _, c in with_it],
        bounds=[(None, None)] * 2,
    )
    met = b + TOLERANCE * (1.0 + abs(b)) >= 0.0
    assert lp.status == (0 if met or b > -1e-7 else 2)  # HiGHS: 1e-7 feasibility tolerance
    for u0 in [(0.1, 0.0), (0.9, 0.4)]:  # one feasible problem, one that is not
        out = least_violation(u0, with_it, soft, weights)
        assert out == (least_violation(u0, hard, soft, weights) if met else None)


@pytest.mark.parametrize("at", [0, 1, 2])
def test_a_zero_normal_soft_constraint_anywhere_leaves_the_others_counted(at: int) -> None:
    # u_x <= -0.1 and u_x >= 0.1 need sigma >= 0.1 between them; a zero normal's 0 <= -0.05
    # (weight 1) asks only sigma >= 0.05. Wherever it stands in the list, the pair still sets
    # sigma: HiGHS, on the pair with sigma bounded below by the zero normal's -b / w, agrees.
    pair = [(1.0, 0.0, -0.1), (-1.0, 0.2, -0.1)]
    soft = [*pair]
    soft.insert(at, (0.0, 0.0, -0.05))
    hard = _box(0.0, 0.26, 0.09)
    out = least_violation((0.0, 0.0), hard, soft, [1.0] * 3)
    assert out is not None
    (x, y), sigma = out
    rows = [[ax, ay, 0.0] for ax, ay, _ in hard] + [
        [ax, ay, -math.hypot(ax, ay)] for ax, ay, _ in pair
    ]
    lp = scipy.optimize.linprog(
        [0.0, 0.0, 1.0],
        A_ub=rows,
        b_ub=[b for _, _, b in hard] + [b for _, _, b in pair],
        bounds=[(None, None), (None, None), (0.05, None)],
        options=HIGHS_TIGHT,
    )
    assert lp.status == 0
    assert lp.fun > 0.06  # the pair, not the zero normal, sets it
    assert sigma == pytest.approx(lp.fun, abs=1e-9)
    for ax, ay, b in pair:
        assert ax * x + ay * y <= b + math.hypot(ax, ay) * sigma + 1e-8


def test_three_soft_constraints_that_meet_inside_the_limits_give_way_equally_there() -> None:
    # Three unit normals 120 degrees apart, each asking u to lie 0.05 beyond c = (0.05, 0.02)
    # on its side: no u meets all three, and the least largest violation, 0.05, is at c
    # itself, inside the actuator box and on none of its lines (HiGHS agrees).
    c = (0.05, 0.02)
    soft: list[HalfPlane] = []
    for deg in (90.0, 210.0, 330.0):
        nx, ny = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        soft.append((nx, ny, nx * c[0] + ny * c[1] - 0.05))
    hard = _box(0.0, 0.26, 0.09)
    out = least_violation((0.2, -0.08), hard, soft, [1.0] * 3)
    assert out is not None
    (x, y), sigma = out
    rows = [[ax, ay, 0.0] for ax, ay, _ in hard] + [[ax, ay, -1.0] for ax, ay, _ in soft]
    lp = scipy.optimize.linprog(
        [0.0, 0.0, 1.0],
        A_ub=rows,
        b_ub=[b for _, _, b in hard] + [b for _, _, b in soft],
        bounds=[(None, None), (None, None), (0.0, None)],
        options=HIGHS_TIGHT,
    )
    assert lp.status == 0
    assert sigma == pytest.approx(lp.fun, abs=1e-9)
    assert sigma == pytest.approx(0.05)
    assert (x, y) == pytest.approx(c, abs=1e-6)
