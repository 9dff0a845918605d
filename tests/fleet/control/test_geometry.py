"""Target-surface geometry against hand-computed cases, Qhull, and hypothesis properties."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from fleet.control.geometry import (
    Point,
    convex_hull,
    distance_to_hull,
    grown_exit,
    hull_center,
    offset_curve,
    polygon_area,
    ray_exit,
    segment_near_hull,
    segment_to_hull,
)

SQUARE = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]

coord = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False, allow_infinity=False)
clouds = st.lists(st.tuples(coord, coord), min_size=1, max_size=30)
angles = st.floats(min_value=-math.pi, max_value=math.pi)


def _on_boundary(hull: list[Point], p: Point, tol: float) -> bool:
    if len(hull) == 1:
        return math.dist(hull[0], p) <= tol
    edges = zip(hull, hull[1:] + hull[:1], strict=True)
    best = min(_segment_distance(p, a, b) for a, b in edges)
    return best <= tol


def _segment_distance(p: Point, a: Point, b: Point) -> float:
    ab = np.subtract(b, a)
    t = np.clip(np.dot(np.subtract(p, a), ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(np.subtract(p, a) - t * ab))


def test_hull_drops_interior_points_and_duplicates() -> None:
    points = [*SQUARE, (0.0, 0.0), (0.5, -0.2), (1.0, 1.0), (0.0, 1.0)]
    hull = convex_hull(points)
    assert sorted(hull) == sorted(SQUARE)
    assert polygon_area(hull) == pytest.approx(4.0)  # counter-clockwise: positive area


def test_hull_of_coincident_points_is_one_vertex() -> None:
    assert convex_hull([(2.0, 3.0)] * 4) == [(2.0, 3.0)]


def test_hull_of_collinear_points_is_the_segment_ends() -> None:
    assert convex_hull([(0.0, 0.0), (2.0, 2.0), (1.0, 1.0), (3.0, 3.0)]) == [
        (0.0, 0.0),
        (3.0, 3.0),
    ]


def test_hull_rejects_no_points_and_non_finite() -> None:
    with pytest.raises(ValueError, match="at least one point"):
        convex_hull([])
    with pytest.raises(ValueError, match="finite"):
        convex_hull([(0.0, 0.0), (math.nan, 1.0), (1.0, 0.0)])


def test_center_is_the_mean_of_hull_vertices_not_of_all_targets() -> None:
    hull = convex_hull([*SQUARE, (0.9, 0.9), (0.8, 0.9)])
    assert hull_center(hull) == pytest.approx((0.0, 0.0))


@pytest.mark.parametrize(
    ("direction", "expected"),
    [
        ((1.0, 0.0), (1.0, 0.0)),
        ((1.0, 1.0), (1.0, 1.0)),
        ((2.0, 1.0), (1.0, 0.5)),
        ((-0.1, 0.3), (-1.0 / 3.0, 1.0)),
    ],
)
def test_ray_exit_on_a_square(direction: Point, expected: Point) -> None:
    assert ray_exit(SQUARE, (0.0, 0.0), direction) == pytest.approx(expected)


def test_ray_exit_of_a_point_hull_is_the_point() -> None:
    assert ray_exit([(1.0, 2.0)], (1.0, 2.0), (0.3, -4.0)) == (1.0, 2.0)


def test_ray_exit_along_a_segment_is_its_end_and_across_it_the_origin() -> None:
    segment = [(-1.0, 0.0), (1.0, 0.0)]
    assert ray_exit(segment, (0.0, 0.0), (5.0, 0.0)) == pytest.approx((1.0, 0.0))
    assert ray_exit(segment, (0.0, 0.0), (-0.1, 0.0)) == pytest.approx((-1.0, 0.0))
    assert ray_exit(segment, (0.0, 0.0), (0.0, 1.0)) == pytest.approx((0.0, 0.0))


def test_ray_exit_rejects_the_zero_direction() -> None:
    with pytest.raises(ValueError, match="zero vector"):
        ray_exit(SQUARE, (0.0, 0.0), (0.0, 0.0))


def test_distance_to_hull_is_zero_inside_and_euclidean_outside() -> None:
    assert distance_to_hull(SQUARE, (0.2, -0.3)) == 0.0
    assert distance_to_hull(SQUARE, (3.0, 0.0)) == pytest.approx(2.0)
    assert distance_to_hull(SQUARE, (4.0, 5.0)) == pytest.approx(5.0)  # nearest is a vertex
    assert distance_to_hull([(0.0, 0.0)], (3.0, 4.0)) == pytest.approx(5.0)
    assert distance_to_hull([(0.0, 0.0), (2.0, 0.0)], (1.0, -2.0)) == pytest.approx(2.0)


@settings(max_examples=200, deadline=None)
@given(clouds)
def test_hull_contains_every_point_and_matches_qhull(points: list[Point]) -> None:
    hull = convex_hull(points)
    scale = 1.0 + max(abs(c) for p in points for c in p)
    for p in points:
        assert distance_to_hull(hull, p) <= 1e-9 * scale
    if len(hull) >= 3 and polygon_area(hull) > 1e-6 * scale**2:
        qhull = ConvexHull(np.array(points))
        assert polygon_area(hull) == pytest.approx(qhull.volume, rel=1e-9)


@settings(max_examples=300, deadline=None)
@given(clouds, angles, st.floats(min_value=1e-3, max_value=20.0))
def test_exit_point_lies_on_the_hull_boundary_along_the_ray(
    points: list[Point], angle: float, length: float
) -> None:
    hull = convex_hull(points)
    center = hull_center(hull)
    direction = (length * math.cos(angle), length * math.sin(angle))
    g = ray_exit(hull, center, direction)
    scale = 1.0 + max(abs(c) for p in points for c in p)
    assert all(math.isfinite(c) for c in g)
    assert _on_boundary(hull, g, 1e-7 * scale)
    # g is on the ray: (g - q_c) is a non-negative multiple of the direction.
    offset = (g[0] - center[0], g[1] - center[1])
    assert abs(offset[0] * direction[1] - offset[1] * direction[0]) <= 1e-7 * scale * length
    assert offset[0] * direction[0] + offset[1] * direction[1] >= -1e-9 * scale * length


@given(clouds, st.floats(min_value=0.05, max_value=5.0))
def test_offset_curve_is_at_distance_d_from_the_hull_and_closed(
    cloud: list[Point], d: float
) -> None:
    hull = convex_hull(cloud)
    curve = offset_curve(hull, d)
    assert curve[0] == curve[-1]
    for p in curve:
        assert distance_to_hull(hull, p) == pytest.approx(d, rel=1e-9, abs=1e-9)


def test_offset_curve_of_a_square_has_the_rounded_perimeter() -> None:
    curve = offset_curve(SQUARE, 0.5, max_step=math.pi / 720)
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(curve))
    assert length == pytest.approx(8.0 + 2 * math.pi * 0.5, rel=1e-5)


def test_offset_curve_of_a_point_is_a_circle_and_of_a_segment_a_stadium() -> None:
    circle = offset_curve([(1.0, 2.0)], 0.3)
    assert all(math.dist(p, (1.0, 2.0)) == pytest.approx(0.3) for p in circle)
    stadium = offset_curve([(0.0, 0.0), (2.0, 0.0)], 1.0, max_step=math.pi / 720)
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(stadium))
    assert length == pytest.approx(4.0 + 2 * math.pi, rel=1e-5)


def test_offset_curve_rejects_a_non_positive_distance() -> None:
    with pytest.raises(ValueError, match="d must be > 0"):
        offset_curve(SQUARE, 0.0)


# ---------------------------------------------------------------------------------------------
# The hull grown by d: the goal of method = "clearance".


@settings(max_examples=300, deadline=None)
@given(
    clouds,
    angles,
    st.floats(min_value=0.01, max_value=20.0, allow_nan=False, allow_infinity=False),
)
def test_grown_exit_is_at_distance_d_from_the_hull_on_the_ray(
    cloud: list[Point], angle: float, d: float
) -> None:
    hull = convex_hull(cloud)
    center = hull_center(hull)
    direction = (math.cos(angle), math.sin(angle))
    q = grown_exit(hull, center, direction, d)
    # On the ray from the center, at distance d from the hull polygon (brute force) ...
    t = (q[0] - center[0]) * direction[0] + (q[1] - center[1]) * direction[1]
    assert t >= 0.0
    assert math.dist(q, (center[0] + t * direction[0], center[1] + t * direction[1])) <= 1e-9 * (
        1.0 + t
    )
    scale = 1.0 + max(abs(c) for p in hull for c in p) + d
    assert distance_to_hull(hull, q) == pytest.approx(d, abs=1e-9 * scale)
    # ... and the ray is farther than d just beyond it (it is the exit, not an earlier crossing).
    beyond = (q[0] + 1e-6 * scale * direction[0], q[1] + 1e-6 * scale * direction[1])
    assert distance_to_hull(hull, beyond) > d


def test_grown_exit_of_one_target_is_the_circle_of_radius_d() -> None:
    q = grown_exit([(1.0, 2.0)], (1.0, 2.0), (3.0, 4.0), 1.5)
    assert q == pytest.approx((1.0 + 0.9, 2.0 + 1.2))


def test_distance_to_a_sliver_beyond_its_tip_is_not_zero() -> None:
    # Both long edges of this sliver have (1.7, 1.7) on their lines: it is 0.99 m from the tip.
    hull = convex_hull([(0.0, 0.0), (1.0, 1.0), (2.7e-25, 0.0)])
    assert distance_to_hull(hull, (1.7, 1.7)) == pytest.approx(0.7 * math.sqrt(2.0))


def test_grown_exit_takes_a_direction_too_short_to_square() -> None:
    # A robot 1e-286 m from q_c: dx * dx underflows to 0, the direction is still (0, -1).
    q = grown_exit([(0.0, 0.0)], (0.0, 0.0), (0.0, -1e-286), 0.5)
    assert q == pytest.approx((0.0, -0.5))
    with pytest.raises(ValueError, match="zero vector"):
        grown_exit([(0.0, 0.0)], (0.0, 0.0), (0.0, 0.0), 0.5)


def test_grown_exit_of_a_segment_is_its_stadium() -> None:
    segment = [(-1.0, 0.0), (1.0, 0.0)]
    assert grown_exit(segment, (0.0, 0.0), (0.0, 1.0), 0.5) == pytest.approx((0.0, 0.5))
    assert grown_exit(segment, (0.0, 0.0), (-1.0, 0.0), 0.5) == pytest.approx((-1.5, 0.0))
    # Toward the cap: on the circle of radius d around the end (1, 0).
    q = grown_exit(segment, (0.0, 0.0), (6.0, 1.0), 0.5)
    assert q[0] > 1.0
    assert math.dist(q, (1.0, 0.0)) == pytest.approx(0.5)
    assert q[0] == pytest.approx(6.0 * q[1])


def test_grown_exit_is_farther_than_the_papers_goal_where_the_ray_crosses_an_edge_obliquely() -> (
    None
):
    # The paper's goal, d beyond g_i along the ray, is d from the hull only where the ray meets
    # the edge square on; obliquely it is nearer the hull than d, and the grown hull's exit is
    # farther out.
    hull = [(-2.0, -0.5), (2.0, -0.5), (2.0, 0.5), (-2.0, 0.5)]
    direction = (math.cos(0.3), math.sin(0.3))
    g = ray_exit(hull, (0.0, 0.0), direction)
    t = math.hypot(*g) + 1.0
    papers = (t * direction[0], t * direction[1])
    assert distance_to_hull(hull, papers) < 0.7
    q = grown_exit(hull, (0.0, 0.0), direction, 1.0)
    assert math.hypot(*q) > t + 0.3
    assert distance_to_hull(hull, q) == pytest.approx(1.0)


@pytest.mark.parametrize("d", [0.0, -1.0, math.nan])
def test_grown_exit_rejects_a_non_positive_d(d: float) -> None:
    with pytest.raises(ValueError, match="d must be > 0"):
        grown_exit(SQUARE, (0.0, 0.0), (1.0, 0.0), d)


def test_grown_exit_rejects_a_zero_direction() -> None:
    with pytest.raises(ValueError, match="zero vector"):
        grown_exit(SQUARE, (0.0, 0.0), (0.0, 0.0), 1.0)


def test_segment_to_hull_is_zero_when_they_meet_and_the_nearest_gap_otherwise() -> None:
    from fleet.control.geometry import segment_to_hull

    square: list[Point] = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    assert segment_to_hull(square, (-1.0, 0.5), (2.0, 0.5)) == 0.0  # crosses two edges
    assert segment_to_hull(square, (0.5, 0.5), (3.0, 3.0)) == 0.0  # one end inside
    assert segment_to_hull(square, (-1.0, 2.0), (2.0, 2.0)) == pytest.approx(1.0)  # above
    # Past a corner: the gap is the corner's distance to the segment.
    assert segment_to_hull(square, (3.0, 0.0), (0.0, 3.0)) == pytest.approx(math.sqrt(0.5))
    # A point hull and a segment hull.
    assert segment_to_hull([(0.0, 0.0)], (-1.0, 1.0), (1.0, 1.0)) == pytest.approx(1.0)
    assert segment_to_hull([(0.0, -1.0), (0.0, 1.0)], (-1.0, 0.0), (1.0, 0.0)) == 0.0
    assert segment_to_hull([(0.0, -1.0), (0.0, 1.0)], (1.0, 0.0), (2.0, 0.0)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="no vertices"):
        segment_to_hull([], (0.0, 0.0), (1.0, 0.0))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=8),
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
)
def test_segment_to_hull_is_the_least_distance_of_points_along_the_segment(
    points: list[Point], a: Point, b: Point
) -> None:
    from fleet.control.geometry import distance_to_hull, segment_to_hull

    hull = convex_hull(points)
    sampled = min(
        distance_to_hull(hull, (a[0] + (b[0] - a[0]) * k / 400, a[1] + (b[1] - a[1]) * k / 400))
        for k in range(401)
    )
    exact = segment_to_hull(hull, a, b)
    assert exact <= sampled + 1e-9
    # 400 samples of a segment at most ~14 m long: within half a step (~0.018 m) of the least.
    assert exact >= sampled - 0.5 * math.hypot(b[0] - a[0], b[1] - a[1]) / 400 - 1e-9


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=8),
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    st.floats(0.01, 2.0),
)
def test_segment_near_hull_says_what_segment_to_hull_measures(
    points: list[Point], a: Point, b: Point, keep: float
) -> None:
    from fleet.control.geometry import segment_near_hull, segment_to_hull

    hull = convex_hull(points)
    gap = segment_to_hull(hull, a, b)
    if abs(gap - keep) > 1e-9:  # a tie is rounding's to decide
        assert segment_near_hull(hull, a, b, keep) == (gap < keep)


def test_segment_near_hull_refuses_an_empty_hull() -> None:
    from fleet.control.geometry import segment_near_hull

    with pytest.raises(ValueError, match="no vertices"):
        segment_near_hull([], (0.0, 0.0), (1.0, 0.0), 0.5)


# ---------------------------------------------------------------------------------------------
# Against independent oracles (issue 24): Qhull's vertices and facet equations, distances and
# side tests written out in NumPy, exact ties.

spread = st.lists(st.tuples(coord, coord), min_size=3, max_size=30)


def _qhull_inside(qhull: ConvexHull, p: Point, tol: float) -> bool:
    """Whether ``p`` is in the hull by Qhull's facet equations (n . x + offset <= 0 inside)."""
    return bool(np.all(qhull.equations[:, :2] @ p + qhull.equations[:, 2] <= tol))


def _qhull_distance(qhull: ConvexHull, p: Point) -> float:
    """Distance from ``p`` to Qhull's hull: 0 inside, else to the nearest facet (edge)."""
    if _qhull_inside(qhull, p, 0.0):
        return 0.0
    pts = qhull.points
    return min(_segment_distance(p, tuple(pts[i]), tuple(pts[j])) for i, j in qhull.simplices)


@settings(max_examples=150, deadline=None)
@given(spread)
@example([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (4.389926325623462e-145, -1.5464241016538469e-112)])
def test_hull_vertices_are_qhulls_in_counter_clockwise_order(points: list[Point]) -> None:
    hull = convex_hull(points)
    scale = 1.0 + max(abs(c) for p in points for c in p)
    if len(hull) < 3 or polygon_area(hull) < 1e-3 * scale**2:
        return  # nearly flat: Qhull and the monotone chain may differ on near-collinear points
    qhull = ConvexHull(np.array(points))
    # A strict left turn at every vertex: counter-clockwise, no repeated or collinear vertex.
    # The turn is taken about a (as the chain takes it) or about b: the same in exact arithmetic,
    # but at the chains' junction a vertex 1e-112 from its neighbour survives only about b
    # (hypothesis: [(0, 0), (1, 0), (1, 1), (4.4e-145, -1.5e-112)]).
    for a, b, c in zip(hull, hull[1:] + hull[:1], hull[2:] + hull[:2], strict=True):
        about_a = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        about_b = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        assert max(about_a, about_b) > 0.0
    assert polygon_area(hull) == pytest.approx(qhull.volume, rel=1e-9)
    assert polygon_area(hull[::-1]) == pytest.approx(-qhull.volume, rel=1e-9)
    # Qhull merges vertices a rounding error apart (or off the line), which the chain keeps as
    # strict turns; where it keeps as many, they are the same vertices, with the same mean.
    if len(hull) == len(qhull.vertices):
        for v in qhull.points[qhull.vertices]:  # each of Qhull's vertices is one of ours
            assert min(math.dist(v, w) for w in hull) <= 1e-9 * scale
        mean = qhull.points[qhull.vertices].mean(axis=0)
        assert np.allclose(hull_center(hull), mean, rtol=0.0, atol=1e-9 * scale)


@settings(max_examples=150, deadline=None)
@given(spread, st.tuples(st.floats(-80.0, 80.0), st.floats(-80.0, 80.0)))
def test_distance_to_hull_is_qhulls_distance(points: list[Point], p: Point) -> None:
    hull = convex_hull(points)
    scale = 1.0 + max(abs(c) for q in points for c in q)
    if len(hull) < 3 or polygon_area(hull) < 1e-3 * scale**2:
        return
    qhull = ConvexHull(np.array(points))
    expected = _qhull_distance(qhull, p)
    assert distance_to_hull(hull, p) == pytest.approx(expected, rel=1e-9, abs=1e-9 * scale)


@settings(max_examples=150, deadline=None)
@given(spread, angles)
def test_ray_exit_is_where_qhulls_inside_test_turns_false(
    points: list[Point], angle: float
) -> None:
    hull = convex_hull(points)
    scale = 1.0 + max(abs(c) for p in points for c in p)
    if len(hull) < 3 or polygon_area(hull) < 1e-3 * scale**2:
        return
    qhull = ConvexHull(np.array(points))
    origin = hull_center(hull)
    direction = (math.cos(angle), math.sin(angle))
    # Bisection on Qhull's inside test along the ray: the last t inside.
    lo, hi = 0.0, 4.0 * scale
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        at = (origin[0] + mid * direction[0], origin[1] + mid * direction[1])
        lo, hi = (mid, hi) if _qhull_inside(qhull, at, 0.0) else (lo, mid)
    g = ray_exit(hull, origin, direction)
    assert math.dist(g, origin) == pytest.approx(lo, abs=1e-9 * scale)


def test_ray_exit_from_an_origin_off_centre_leaves_by_the_nearest_face() -> None:
    # From (0.5, 0.25) in the square: right face at t = 0.5, top at t = 0.75.
    assert ray_exit(SQUARE, (0.5, 0.25), (1.0, 1.0)) == pytest.approx((1.0, 0.75))
    assert ray_exit(SQUARE, (0.5, 0.25), (-1.0, 1.0)) == pytest.approx((-0.25, 1.0))
    assert ray_exit(SQUARE, (0.5, 0.25), (0.0, -2.0)) == pytest.approx((0.5, -1.0))
    # A segment off its centre: the ray along it leaves at the end it points to.
    segment = [(-1.0, 2.0), (3.0, 2.0)]
    assert ray_exit(segment, (0.0, 2.0), (1.0, 0.0)) == pytest.approx((3.0, 2.0))
    assert ray_exit(segment, (0.0, 2.0), (-3.0, 0.0)) == pytest.approx((-1.0, 2.0))


def test_ray_exit_of_an_origin_just_outside_a_face_is_the_origin() -> None:
    # A rounding error outside the right face, heading out: it exits at once, not behind.
    assert ray_exit(SQUARE, (1.0 + 1e-12, 0.0), (1.0, 0.0)) == (1.0 + 1e-12, 0.0)
    segment = [(-1.0, 0.0), (1.0, 0.0)]
    assert ray_exit(segment, (1.0 + 1e-12, 0.0), (1.0, 0.0)) == (1.0 + 1e-12, 0.0)


def test_segment_near_hull_of_a_segment_inside_a_triangle_is_true() -> None:
    # Far from every edge and vertex: only "an end inside the hull" says it.
    triangle: list[Point] = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
    assert segment_to_hull(triangle, (0.2, 0.2), (0.3, 0.2)) == 0.0
    assert segment_near_hull(triangle, (0.2, 0.2), (0.3, 0.2), 0.05)
    big: list[Point] = [(0.0, 0.0), (40.0, 0.0), (0.0, 40.0)]
    assert segment_near_hull(big, (5.0, 5.0), (6.0, 5.0), 0.5)
    assert not segment_near_hull(triangle, (2.0, 2.0), (3.0, 2.0), 0.05)


def test_segment_near_hull_is_strict_at_exactly_keep() -> None:
    # segment_to_hull < keep: a gap of exactly keep is not near.
    square: list[Point] = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    # The corner (1, 1) is exactly 1 below the segment y = 2 ...
    assert segment_to_hull(square, (-1.0, 2.0), (3.0, 2.0)) == 1.0
    assert not segment_near_hull(square, (-1.0, 2.0), (3.0, 2.0), 1.0)
    assert segment_near_hull(square, (-1.0, 2.0), (3.0, 2.0), 1.0 + 2**-20)
    # ... and the end (0.5, 2) exactly 1 above the top edge, every corner farther.
    assert segment_to_hull(square, (0.5, 2.0), (0.5, 3.0)) == 1.0
    assert not segment_near_hull(square, (0.5, 2.0), (0.5, 3.0), 1.0)
    assert segment_near_hull(square, (0.5, 2.0), (0.5, 3.0), 1.0 + 2**-20)


def test_segment_near_hull_within_zero_is_never_true() -> None:
    # keep = 0: nothing is nearer than 0, not even a segment through two corners. (A segment
    # crossing an edge away from the corners still answers True at keep = 0; see issue 24.)
    square: list[Point] = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    assert segment_to_hull(square, (-1.0, -1.0), (2.0, 2.0)) == 0.0
    assert not segment_near_hull(square, (-1.0, -1.0), (2.0, 2.0), 0.0)


@settings(max_examples=150, deadline=None)
@given(spread, st.floats(min_value=0.05, max_value=5.0), angles)
def test_grown_exit_is_qhulls_distance_d_on_the_ray(
    points: list[Point], d: float, angle: float
) -> None:
    hull = convex_hull(points)
    scale = 1.0 + max(abs(c) for p in points for c in p) + d
    if len(hull) < 3 or polygon_area(hull) < 1e-3 * scale**2:
        return
    qhull = ConvexHull(np.array(points))
    origin = hull_center(hull)
    direction = (math.cos(angle), math.sin(angle))
    q = grown_exit(hull, origin, direction, d)
    assert _qhull_distance(qhull, q) == pytest.approx(d, abs=1e-7 * scale)


def test_offset_curve_samples_its_arcs_at_most_max_step_apart() -> None:
    # A circle of radius 2 in steps of at most 0.1 rad: ceil(2 pi / 0.1) = 63 chords.
    circle = offset_curve([(0.0, 0.0)], 2.0, max_step=0.1)
    assert len(circle) == 63 + 1
    chords = [math.dist(a, b) for a, b in itertools.pairwise(circle)]
    assert max(chords) <= 2 * 2.0 * math.sin(0.1 / 2) + 1e-12
    # A coarse step still gives at least 8 points round.
    assert len(offset_curve([(0.0, 0.0)], 2.0, max_step=3.0)) == 8 + 1
    # The square's corners turn by pi / 2: ceil((pi / 2) / 0.1) = 16 steps, 17 points each.
    assert len(offset_curve(SQUARE, 0.5, max_step=0.1)) == 4 * 17 + 1


def test_geometry_errors_name_the_function_and_what_is_wrong() -> None:
    with pytest.raises(ValueError, match=r"^convex_hull: need at least one point, got none$"):
        convex_hull([])
    with pytest.raises(ValueError, match=r"^convex_hull: coordinates must be finite$"):
        convex_hull([(0.0, 0.0), (1.0, math.inf)])
    with pytest.raises(ValueError, match=r"^hull_center: the hull has no vertices$"):
        hull_center([])
    with pytest.raises(ValueError, match=r"^ray_exit: direction is the zero vector$"):
        ray_exit(SQUARE, (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(ValueError, match=r"^segment_to_hull: the hull has no vertices$"):
        segment_to_hull([], (0.0, 0.0), (1.0, 0.0))
    with pytest.raises(ValueError, match=r"^segment_near_hull: the hull has no vertices$"):
        segment_near_hull([], (0.0, 0.0), (1.0, 0.0), 0.5)
    with pytest.raises(ValueError, match=r"^offset_curve: d must be > 0, got -0\.5$"):
        offset_curve(SQUARE, -0.5)
    with pytest.raises(ValueError, match=r"^grown_exit: d must be > 0, got 0\.0$"):
        grown_exit(SQUARE, (0.0, 0.0), (1.0, 0.0), 0.0)
    with pytest.raises(ValueError, match=r"^grown_exit: direction is the zero vector$"):
        grown_exit(SQUARE, (0.0, 0.0), (0.0, 0.0), 1.0)


def test_ray_exit_along_a_slanted_segment_leaves_by_the_end_it_points_to() -> None:
    # Segment (2, 2)-(5, 6): direction (3, 4), length 5. From a point on it, the ray along it
    # leaves at that end; every other ray leaves at once (the segment has no width).
    segment = convex_hull([(5.0, 6.0), (2.0, 2.0)])
    for origin in [(3.5, 4.0), (2.6, 2.8)]:
        assert ray_exit(segment, origin, (3.0, 4.0)) == pytest.approx((5.0, 6.0))
        assert ray_exit(segment, origin, (-6.0, -8.0)) == pytest.approx((2.0, 2.0))
        assert ray_exit(segment, origin, (4.0, -3.0)) == pytest.approx(origin)
        assert ray_exit(segment, origin, (1.0, 0.0)) == pytest.approx(origin)


def test_offset_curves_turn_counter_clockwise_with_the_area_of_their_chords() -> None:
    # A circle sampled in 36 chords is a regular 36-gon: area 1/2 n d^2 sin(2 pi / n).
    circle = offset_curve([(3.0, -1.0)], 2.0, max_step=2 * math.pi / 36)
    assert len(circle) == 36 + 1
    assert polygon_area(circle[:-1]) == pytest.approx(0.5 * 36 * 4.0 * math.sin(2 * math.pi / 36))
    assert circle[0] == pytest.approx((5.0, -1.0))
    # The square's rounded outline: its area (4 + 4 * 2 * 0.5 + pi 0.5^2) from below.
    square = offset_curve(SQUARE, 0.5, max_step=math.pi / 720)
    assert polygon_area(square[:-1]) == pytest.approx(4.0 + 4.0 + math.pi * 0.25, rel=1e-5)


def test_offset_curve_turns_a_small_corner_in_one_step() -> None:
    # A regular hexagon turns by pi / 3 < max_step at each corner: one chord, two points each.
    hexagon = [(math.cos(k * math.pi / 3), math.sin(k * math.pi / 3)) for k in range(6)]
    assert len(offset_curve(hexagon, 0.2, max_step=1.2)) == 6 * 2 + 1


def test_segment_near_hull_beyond_an_edge_pointing_at_it_is_not_near() -> None:
    # x = 0.5 from y = 1.2 to 1.5: its line crosses the top edge, the segment stops 0.2 short.
    square: list[Point] = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    assert segment_to_hull(square, (0.5, 1.2), (0.5, 1.5)) == pytest.approx(0.2)
    assert not segment_near_hull(square, (0.5, 1.2), (0.5, 1.5), 0.1)
    assert segment_near_hull(square, (0.5, 1.2), (0.5, 1.5), 0.3)
