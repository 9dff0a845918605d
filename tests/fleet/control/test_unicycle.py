"""Eq. 13 mapping and exact unicycle kinematics."""

from __future__ import annotations

import math

import pytest

from fleet.control.unicycle import Pose, integrate, unicycle_command


def test_mapping_projects_velocity_on_heading_and_its_normal() -> None:
    v, w = unicycle_command((0.1, 0.2), math.pi / 2, kv=2.0, kw=3.0, v_max=9.0, w_max=9.0)
    assert v == pytest.approx(0.4)  # 2 * (0, 1) . (0.1, 0.2)
    assert w == pytest.approx(-0.3)  # 3 * (-1, 0) . (0.1, 0.2)


def test_mapping_saturates_each_command() -> None:
    v, w = unicycle_command((-5.0, 5.0), 0.0, kv=1.0, kw=1.0, v_max=0.26, w_max=1.82)
    assert (v, w) == (-0.26, 1.82)


def test_straight_line() -> None:
    end = integrate(Pose(1.0, 2.0, math.pi / 4), 0.2, 0.0, 5.0)
    assert end == pytest.approx((1.0 + math.sqrt(0.5), 2.0 + math.sqrt(0.5), math.pi / 4))


def test_quarter_arc_is_exact() -> None:
    # Radius v / w = 1 m, turning left from the origin heading +x: ends at (1, 1) heading +y.
    end = integrate(Pose(0.0, 0.0, 0.0), 0.5, 0.5, math.pi)
    assert end == pytest.approx((1.0, 1.0, math.pi / 2))


def test_turn_in_place_keeps_position_and_wraps_heading() -> None:
    end = integrate(Pose(3.0, 4.0, 3.0), 0.0, 1.0, 1.0)
    assert end[:2] == (3.0, 4.0)
    assert end.theta == pytest.approx(4.0 - 2 * math.pi)


def test_exact_step_matches_fine_euler_integration() -> None:
    pose = Pose(0.3, -0.2, 1.0)
    n = 100_000
    x, y, th = pose
    for _ in range(n):
        x += 0.26 * math.cos(th) * 2.0 / n
        y += 0.26 * math.sin(th) * 2.0 / n
        th += -1.3 * 2.0 / n
    end = integrate(pose, 0.26, -1.3, 2.0)
    assert end[:2] == pytest.approx((x, y), abs=1e-5)


def test_tiny_turn_rate_is_continuous_with_straight_line() -> None:
    a = integrate(Pose(0.0, 0.0, 0.5), 0.2, 1e-12, 0.02)
    b = integrate(Pose(0.0, 0.0, 0.5), 0.2, 0.0, 0.02)
    assert a == pytest.approx(b, abs=1e-12)
