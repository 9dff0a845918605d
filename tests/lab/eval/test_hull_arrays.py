"""The metrics' array form of the target surface against the agent's scalar functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleet.control.agent import surface_point
from fleet.control.geometry import Point, convex_hull, distance_to_hull, hull_center
from lab.eval.hull_arrays import hull_distances, surface_points

coord = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False, allow_infinity=False)
clouds = st.lists(st.tuples(coord, coord), min_size=1, max_size=12)
robots = st.lists(st.tuples(coord, coord), min_size=1, max_size=20)


def _scalar(hull: list[Point], center: Point, xy: list[Point]) -> tuple[list[Point], list[float]]:
    goals = [surface_point(hull, center, p, (1.0, 0.0)) for p in xy]
    return goals, [distance_to_hull(hull, p) for p in xy]


@given(clouds, robots, st.booleans())
def test_every_robot_gets_the_scalar_functions_float(
    targets: list[Point], points: list[Point], at_center: bool
) -> None:
    hull = convex_hull(targets)
    center = hull_center(hull)
    # a robot inside the hull, one on its center, one on a vertex: the edge cases of both
    xy = [*points, hull[0]] + ([center] if at_center else [])
    goals, distances = _scalar(hull, center, xy)
    array = np.asarray(xy, dtype=np.float64)
    assert surface_points(hull, center, array).tolist() == [list(g) for g in goals]
    # the distances to 1 ulp: NumPy's hypot is the C library's, math.hypot Python's own
    np.testing.assert_array_max_ulp(hull_distances(hull, array), np.asarray(distances), 1)


def test_a_square_hand_computed() -> None:
    hull = convex_hull([(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)])
    xy = np.array([[3.0, 0.0], [0.0, 0.0], [0.5, 0.5], [3.0, 5.0]])
    goals = [[1.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.6, 1.0]]  # on the center: along +x
    assert surface_points(hull, (0.0, 0.0), xy) == pytest.approx(np.array(goals), abs=1e-15)
    assert hull_distances(hull, xy).tolist() == [2.0, 0.0, 0.0, math.hypot(2.0, 4.0)]


def test_a_point_on_a_sliver_edges_lines_beyond_its_tip_is_outside() -> None:
    hull = convex_hull([(0.0, 0.0), (1.0, 1.0), (2.7e-25, 0.0)])  # as in test_geometry
    got = hull_distances(hull, np.array([[1.7, 1.7], [0.5, 0.5]]))
    assert got.tolist() == [pytest.approx(0.7 * math.sqrt(2.0)), pytest.approx(0.0, abs=1e-12)]
    assert got[0] == distance_to_hull(hull, (1.7, 1.7))
