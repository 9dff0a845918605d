"""Formation terms (eqs. 3-10) against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from fleet.control.formation import (
    Aligner,
    active_members,
    active_reference,
    center_scale,
    configuration_error,
    hull_scale,
    reference_positions,
    rotate,
    rotation,
)


def test_reference_positions_start_at_angle_2pi_over_n() -> None:
    ref = reference_positions(4, 2.0)
    assert np.allclose(ref, [[0.0, 2.0], [-2.0, 0.0], [0.0, -2.0], [2.0, 0.0]], atol=1e-12)
    assert np.allclose(reference_positions(7, 1.0).mean(axis=0), 0.0, atol=1e-12)


def test_reference_positions_reject_bad_arguments() -> None:
    with pytest.raises(ValueError, match="d0 must be > 0"):
        reference_positions(5, 0.0)
    with pytest.raises(ValueError, match="at least one robot"):
        reference_positions(0, 1.0)


@given(
    st.integers(min_value=3, max_value=12),
    st.floats(min_value=-3.1, max_value=3.1),
    st.floats(min_value=0.1, max_value=10.0),
    st.floats(min_value=-100.0, max_value=100.0),
)
def test_kabsch_recovers_a_rotation_of_the_reference(
    n: int, angle: float, scale: float, shift: float
) -> None:
    ref = reference_positions(n, 1.0)
    r11, r12, r21, r22 = rotation(angle)
    team = scale * ref @ np.array([[r11, r12], [r21, r22]]).T + shift
    assert Aligner(ref).angle(team.tolist()) == pytest.approx(angle, abs=1e-9)


def test_kabsch_of_coincident_robots_is_zero() -> None:
    assert Aligner(reference_positions(5, 1.0)).angle(np.ones((5, 2)).tolist()) == 0.0


def test_kabsch_names_the_expected_shape() -> None:
    with pytest.raises(ValueError, match=r"expected shape \(5, 2\)"):
        Aligner(reference_positions(5, 1.0)).angle(np.zeros((4, 2)).tolist())


def test_hull_scale_adds_the_safety_distance_to_the_center_to_exit_distance() -> None:
    assert hull_scale((1.0, 1.0), (4.0, 5.0), 1.5, 2.0) == pytest.approx((5.0 + 1.5) / 2.0)
    assert center_scale(1.5, 0.5) == pytest.approx(3.0)


def test_configuration_error_points_from_robot_to_rotated_scaled_reference() -> None:
    # q*_c - q*_i = (-1, 0) (robot i at (1, 0) in the reference), R = 90 deg, s = 2:
    # the goal is q_c + 2 * (0, 1).
    center, offset = (10.0, 20.0), (-1.0, 0.0)
    rotated = rotate(math.pi / 2, offset)
    assert rotated == pytest.approx((0.0, -1.0))
    u = configuration_error(center, (9.0, 21.0), 2.0, rotated)
    assert u == pytest.approx((1.0, 1.0))
    assert (9.0 + u[0], 21.0 + u[1]) == pytest.approx((10.0, 22.0))  # the goal, as the step has it


def test_subset_alignment_matches_full_alignment_and_ignores_absent_rows() -> None:
    ref = reference_positions(6, 1.0)
    r11, r12, r21, r22 = rotation(0.7)
    team_xy = 2.0 * ref @ np.array([[r11, r12], [r21, r22]]).T + 5.0
    team = team_xy.tolist()
    aligner = Aligner(ref)
    everyone = np.ones(6, dtype=bool)
    assert aligner.angle_of_subset(team, everyone) == pytest.approx(aligner.angle(team))
    some = np.array([True, False, True, True, False, True])
    garbage_xy = team_xy.copy()
    garbage_xy[~some] = 1e6
    garbage = garbage_xy.tolist()
    assert aligner.angle_of_subset(garbage, some) == pytest.approx(0.7)
    assert aligner.angle_of_subset(team, np.eye(6, dtype=bool)[0]) == 0.0


def test_active_members_are_in_slot_order() -> None:
    active = (True, False, True, True, False)
    assert active_members(active) == (0, 2, 3)
    assert active_members(active, [4, 0, 1, 3, 2]) == (2, 3, 0)


def test_the_active_reference_gives_each_robot_its_rank_on_the_k_circle() -> None:
    active = (True, False, True, True, False)
    # Slot order 2, 3, 0: robot 2 takes the first point, robot 3 the second, robot 0 the third.
    ref = active_reference(active, 2.0, [4, 0, 1, 3, 2])
    circle = reference_positions(3, 2.0)
    assert np.array_equal(ref, circle[[2, 0, 1]])


def test_the_active_reference_of_two_is_two_opposite_points_and_of_one_a_point() -> None:
    two = active_reference((False, True, True), 1.5)
    assert np.allclose(two, [[-1.5, 0.0], [1.5, 0.0]], atol=1e-12)
    assert np.allclose(active_reference((False, True, False), 1.5), [[1.5, 0.0]], atol=1e-12)


def test_the_active_reference_needs_an_active_robot() -> None:
    with pytest.raises(ValueError, match="no robot is active"):
        active_reference((False, False, False), 1.0)
    with pytest.raises(ValueError, match="expected 3 slots, got 2"):
        active_members((True, True, True), [0, 1])


# ---------------------------------------------------------------------------------------------
# Against independent oracles (issue 24): scipy's Kabsch (Rotation.align_vectors), scipy's
# rotation matrices, and the equations written out in NumPy.

small = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False, allow_infinity=False)


def _rot2(a_rot: float) -> NDArray[np.float64]:
    """rot_2D(a_rot) from scipy: the z-rotation's upper-left 2 x 2 block."""
    return np.asarray(Rotation.from_euler("z", a_rot).as_matrix()[:2, :2], dtype=np.float64)


def _fit_error(
    positions: NDArray[np.float64], reference: NDArray[np.float64], a_rot: float
) -> float:
    """sum ||(q_i - mean q) - R(a_rot) (q*_i - mean q*)||^2, the quantity Kabsch minimises."""
    q = positions - positions.mean(axis=0)
    c = reference - reference.mean(axis=0)
    return float(np.sum((q - c @ _rot2(a_rot).T) ** 2))


def _scipy_kabsch(positions: NDArray[np.float64], reference: NDArray[np.float64]) -> float:
    """The best rotation about z taking the centered reference onto the centered positions.

    The plane is embedded in 3-D with the z axis aligned exactly (an infinite weight), so scipy
    cannot answer with a half-turn about an in-plane axis (a reflection of the plane)."""
    q = positions - positions.mean(axis=0)
    c = reference - reference.mean(axis=0)
    z = np.array([[0.0, 0.0, 1.0]])
    a = np.vstack((np.column_stack((q, np.zeros(len(q)))), z))
    b = np.vstack((np.column_stack((c, np.zeros(len(c)))), z))
    weights = np.append(np.ones(len(q)), np.inf)
    rot, _ = Rotation.align_vectors(a, b, weights=weights)
    return float(rot.as_rotvec()[2])


teams = st.integers(min_value=2, max_value=9).flatmap(
    lambda n: st.tuples(
        st.lists(st.tuples(small, small), min_size=n, max_size=n),
        st.lists(st.tuples(small, small), min_size=n, max_size=n),
    )
)


@settings(max_examples=150, deadline=None)
@given(teams)
def test_kabsch_angle_is_scipys_best_rotation_for_any_reference_and_team(
    team: tuple[list[tuple[float, float]], list[tuple[float, float]]],
) -> None:
    reference, positions = (np.array(x, dtype=np.float64) for x in team)
    a_rot = Aligner(reference).angle(positions.tolist())
    oracle = _scipy_kabsch(positions, reference)
    scale = 1.0 + float(np.sum(positions**2) + np.sum(reference**2))
    # No rotation fits better than the one returned (ties and flat optima included) ...
    assert _fit_error(positions, reference, a_rot) <= (
        _fit_error(positions, reference, oracle) + 1e-9 * scale
    )
    # ... and where the optimum is sharp, it is scipy's angle.
    best, worst = (_fit_error(positions, reference, a) for a in (oracle, oracle + math.pi))
    if worst - best > 1e-3 * scale:
        assert math.remainder(a_rot - oracle, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


@settings(max_examples=150, deadline=None)
@given(teams, st.data())
def test_subset_kabsch_is_scipys_best_rotation_of_the_present_robots(
    team: tuple[list[tuple[float, float]], list[tuple[float, float]]], data: st.DataObject
) -> None:
    reference, positions = (np.array(x, dtype=np.float64) for x in team)
    n = len(reference)
    present = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    # Rows of absent robots hold garbage far away: they must not count.
    rows = np.where(present[:, None], positions, 1e6).tolist()
    a_rot = Aligner(reference).angle_of_subset(rows, present)
    if present.sum() < 2:
        assert a_rot == 0.0
        return
    q, c = positions[present], reference[present]
    oracle = _scipy_kabsch(q, c)
    scale = 1.0 + float(np.sum(q**2) + np.sum(c**2))
    assert _fit_error(q, c, a_rot) <= _fit_error(q, c, oracle) + 1e-9 * scale
    best, worst = (_fit_error(q, c, a) for a in (oracle, oracle + math.pi))
    if worst - best > 1e-3 * scale:
        assert math.remainder(a_rot - oracle, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


def test_subset_kabsch_centres_the_reference_on_the_present_robots() -> None:
    # Robots 0, 1, 2 of a square stand rotated by 30 deg about their own centroid; the
    # reference's present part is centred at (1/3, 1/3), away from the square's centre.
    reference = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    present = np.array([True, True, True, False])
    c = reference[present] - reference[present].mean(axis=0)
    q = c @ _rot2(math.radians(30.0)).T + (5.0, -2.0)
    rows = [*q.tolist(), [0.0, 0.0]]
    a_rot = Aligner(reference).angle_of_subset(rows, present)
    assert a_rot == pytest.approx(math.radians(30.0), abs=1e-12)


@given(st.floats(min_value=-10.0, max_value=10.0), small, small)
def test_rotation_and_rotate_are_scipys_z_rotation(a_rot: float, x: float, y: float) -> None:
    matrix = _rot2(a_rot)
    assert np.allclose(np.reshape(rotation(a_rot), (2, 2)), matrix, rtol=0.0, atol=1e-12)
    assert np.allclose(rotate(a_rot, (x, y)), matrix @ (x, y), rtol=0.0, atol=1e-12)


@given(
    st.tuples(small, small),
    st.tuples(small, small),
    st.floats(min_value=0.0, max_value=5.0),
    st.tuples(small, small),
)
def test_goal_and_error_are_eq_3_written_out(
    center: tuple[float, float],
    robot: tuple[float, float],
    s: float,
    offset: tuple[float, float],
) -> None:
    goal = np.subtract(center, s * np.asarray(offset))
    u = configuration_error(center, robot, s, offset)
    assert np.allclose(u, goal - np.asarray(robot), rtol=0.0, atol=1e-12)


@given(
    st.tuples(small, small),
    st.tuples(small, small),
    st.floats(min_value=0.0, max_value=5.0),
    st.floats(min_value=0.1, max_value=10.0),
)
def test_the_scales_are_eqs_9_and_10_written_out(
    center: tuple[float, float], g: tuple[float, float], d: float, norm: float
) -> None:
    expected = (float(np.linalg.norm(np.subtract(center, g))) + d) / norm
    assert hull_scale(center, g, d, norm) == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert center_scale(d, norm) == pytest.approx(d / norm, rel=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_reference_positions_are_on_the_circle_at_angles_2pi_i_over_n(n: int) -> None:
    i = np.arange(1, n + 1)
    expected = 1.7 * np.column_stack((np.cos(2 * np.pi * i / n), np.sin(2 * np.pi * i / n)))
    assert np.allclose(reference_positions(n, 1.7), expected, rtol=0.0, atol=1e-12)


def test_formation_errors_name_the_function_and_what_is_wrong() -> None:
    aligner = Aligner(reference_positions(3, 1.0))
    with pytest.raises(ValueError, match=r"^active_reference: no robot is active$"):
        active_reference((False, False), 1.0)
    with pytest.raises(ValueError, match=r"^active_members: expected 2 slots, got 1$"):
        active_members((True, False), [0])
    with pytest.raises(
        ValueError, match=r"^Aligner\.angle_of_subset: expected shape \(3, 2\), got 2 rows$"
    ):
        aligner.angle_of_subset([[0.0, 0.0], [1.0, 1.0]], [True, True, True])
    with pytest.raises(
        ValueError,
        match=r"^Aligner\.angle_of_subset: expected present of shape \(3,\), got 2$",
    ):
        aligner.angle_of_subset([[0.0, 0.0]] * 3, [True, True])
    with pytest.raises(ValueError, match=r"^Aligner\.angle: expected shape \(3, 2\), got 3 rows$"):
        aligner.angle([0.0, 1.0, 2.0])  # type: ignore[list-item]  # a flat list of numbers
    with pytest.raises(ValueError, match=r"^Aligner: expected shape \(n, 2\), got \(3,\)$"):
        Aligner(np.zeros(3))
    with pytest.raises(ValueError, match=r"^reference_positions: d0 must be > 0, got nan$"):
        reference_positions(3, math.nan)
    with pytest.raises(ValueError, match=r"^reference_positions: need at least one robot, got -1$"):
        reference_positions(-1, 1.0)


def test_the_aligner_refuses_a_short_row_and_a_reference_of_three_columns() -> None:
    with pytest.raises(ValueError, match=r"^Aligner\.angle: expected shape \(1, 2\), got 1 rows$"):
        Aligner(reference_positions(1, 1.0)).angle([[0.5]])
    with pytest.raises(ValueError, match=r"^Aligner: expected shape \(n, 2\), got \(3, 3\)$"):
        Aligner(np.zeros((3, 3)))


def test_aligners_of_the_same_reference_share_a_key_whatever_its_dtype() -> None:
    # fleet.control.shared computes one angle per key: an integer reference is the same one.
    ints = np.array([[1, 0], [0, 1], [-1, 0]])
    assert Aligner(ints).key == Aligner(ints.astype(np.float64)).key
    assert Aligner(ints).reference.dtype == np.float64
