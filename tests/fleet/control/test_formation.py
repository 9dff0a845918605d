"""Formation terms (eqs. 3-10) against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleet.control.formation import (
    Aligner,
    active_members,
    active_reference,
    center_scale,
    configuration_error,
    desired_position,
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
    goal = desired_position(center, 2.0, rotated)
    assert goal == pytest.approx((10.0, 22.0))
    u = configuration_error(center, (9.0, 21.0), 2.0, rotated)
    assert u == pytest.approx((1.0, 1.0))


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
