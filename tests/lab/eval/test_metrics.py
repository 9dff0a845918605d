"""Run metrics (Sec. VI, eqs. 1-2, 28-29) against hand-computed frames and series."""

from __future__ import annotations

import math
from typing import Any

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.control.formation import hull_scale, reference_positions, rotation
from fleet.control.geometry import convex_hull, hull_center, ray_exit
from fleet.control.robots import COLLISION_DISTANCE
from fleet.control.types import FloatArray
from lab.eval.metrics import FrameMeter, FrameMetrics, Report, RunRecord, pair_angles, record_run
from lab.eval.metrics import summarize as _summarize

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])  # q_c = (1, 1)
CENTERED_SQUARE = SQUARE - 1.0  # q_c = (0, 0)
R_CHAR = 0.22  # m, the Waffle Pi's characteristic radius, summarize's default


def _vectors(*pairs: tuple[float, float]) -> FloatArray:
    return np.array(pairs, dtype=np.float64)


def _polar(angles_deg: list[float], radii: list[float]) -> FloatArray:
    a = np.radians(angles_deg)
    return np.column_stack((np.asarray(radii) * np.cos(a), np.asarray(radii) * np.sin(a)))


# --- pair_angles ----------------------------------------------------------------------------


def test_pair_angles_of_three_axis_vectors() -> None:
    angles = pair_angles(_vectors((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0)))
    assert angles == pytest.approx([math.pi / 2, math.pi, math.pi / 2], abs=1e-15)


def test_pair_angles_ignore_the_vectors_lengths() -> None:
    angles = pair_angles(_vectors((2.0, 0.0), (0.0, 5.0), (3.0, 3.0)))
    assert angles == pytest.approx([math.pi / 2, math.pi / 4, math.pi / 4], abs=1e-15)


def test_pair_angle_with_a_zero_vector_is_zero_not_nan() -> None:
    angles = pair_angles(_vectors((0.0, 0.0), (1.0, 0.0), (0.0, 0.0)))
    assert angles.tolist() == [0.0, 0.0, 0.0]


def test_pair_angles_keep_precision_near_zero_and_pi() -> None:
    # arccos of the normalised dot product would give exactly 0 and pi here.
    angles = pair_angles(_vectors((1.0, 0.0), (1.0, 1e-9), (-1.0, 1e-9)))
    assert angles[0] == pytest.approx(1e-9, rel=1e-6)
    assert angles[1] == pytest.approx(math.pi - 1e-9, rel=1e-15, abs=1e-15)
    assert math.pi - angles[1] == pytest.approx(1e-9, rel=1e-6)


def test_pair_angles_list_every_pair_i_less_than_j_once() -> None:
    vectors = _polar([0.0, 30.0, 70.0, 150.0, 260.0], [1.0] * 5)
    angles = pair_angles(vectors)
    expected = [30, 70, 150, 100, 40, 120, 130, 80, 170, 110]  # (0,1),(0,2),...,(3,4), deg
    assert np.degrees(angles) == pytest.approx(expected, abs=1e-9)


# --- FrameMeter -----------------------------------------------------------------------------


@st.composite
def desired_frames(draw: st.DrawFn) -> tuple[int, float, float, FloatArray, FloatArray]:
    """(n, d0, d, robots on q_c + s_i R q*_i, targets), the goals built from eqs. 3-10."""
    n = draw(st.integers(min_value=3, max_value=8))
    d0 = draw(st.floats(0.5, 3.0))
    d = draw(st.floats(0.3, 2.0))
    a = draw(st.floats(-math.pi, math.pi))
    n_t = draw(st.integers(min_value=3, max_value=6))
    theta = 2.0 * math.pi * (np.arange(n_t) + 0.25 * draw(st.floats(-1.0, 1.0))) / n_t
    radii = np.array([draw(st.floats(0.5, 3.0)) for _ in range(n_t)])
    offset = np.array([draw(st.floats(-5.0, 5.0)), draw(st.floats(-5.0, 5.0))])
    targets = offset + radii[:, None] * np.column_stack((np.cos(theta), np.sin(theta)))
    hull = convex_hull(targets.tolist())
    qc = hull_center(hull)
    r11, r12, r21, r22 = rotation(a)
    robots = np.empty((n, 2))
    for i, (x, y) in enumerate(reference_positions(n, d0).tolist()):
        direction = (r11 * x + r12 * y, r21 * x + r22 * y)
        s = hull_scale(qc, ray_exit(hull, qc, direction), d, math.hypot(x, y))
        robots[i] = (qc[0] + s * direction[0], qc[1] + s * direction[1])
    return n, d0, d, robots, targets


@settings(max_examples=60, deadline=None)
@given(frame=desired_frames())
def test_frame_meter_at_the_desired_configuration_has_no_angular_error(
    frame: tuple[int, float, float, FloatArray, FloatArray],
) -> None:
    n, d0, d, robots, targets = frame
    metrics = FrameMeter(reference_positions(n, d0), d)(robots, targets)
    assert metrics.e_A == pytest.approx(0.0, abs=1e-9)
    assert metrics.e_Amax == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(frame=desired_frames())
def test_frame_meter_at_the_desired_configuration_has_no_distance_error(
    frame: tuple[int, float, float, FloatArray, FloatArray],
) -> None:
    n, d0, d, robots, targets = frame
    metrics = FrameMeter(reference_positions(n, d0), d)(robots, targets)
    assert metrics.g_error.shape == (n,)
    assert np.all(metrics.g_error <= 1e-9 * (1.0 + np.abs(robots).max()))


def test_frame_meter_angular_error_of_one_robot_turned_by_ten_degrees() -> None:
    # reference_positions(4) sits at 90, 180, 270, 360 degrees; robot 0 is at 100 instead.
    robots = _polar([100.0, 180.0, 270.0, 0.0], [1.0, 2.5, 0.7, 4.0])
    metrics = FrameMeter(reference_positions(4, 1.0), 1.0)(robots, CENTERED_SQUARE)
    # Pairs (0, 1), (0, 2), (0, 3) are each 10 degrees off, the other three are exact.
    assert metrics.e_A == pytest.approx(math.radians(30.0) / 6.0, abs=1e-12)
    assert metrics.e_Amax == pytest.approx(math.radians(10.0), abs=1e-12)


def test_frame_meter_measures_angles_about_the_target_hull_center() -> None:
    # The same team as above, shifted with the targets: the errors don't change.
    robots = _polar([100.0, 180.0, 270.0, 0.0], [1.0, 2.5, 0.7, 4.0]) + 1.0
    metrics = FrameMeter(reference_positions(4, 1.0), 1.0)(robots, SQUARE)
    assert metrics.e_Amax == pytest.approx(math.radians(10.0), abs=1e-12)


def test_clearance_straight_out_from_an_edge_midpoint_is_the_distance() -> None:
    robots = np.array([[1.0, -0.7], [2.9, 1.0], [1.0, 3.25]])
    metrics = FrameMeter(reference_positions(3, 1.0), 0.7)(robots, SQUARE)
    assert metrics.clearance == pytest.approx([0.7, 0.9, 1.25], abs=1e-12)
    # Straight out from q_c through an edge midpoint, g_i is that midpoint.
    assert metrics.g_error == pytest.approx([0.0, 0.2, 0.55], abs=1e-12)


def test_clearance_inside_the_hull_is_zero() -> None:
    robots = np.array([[1.0, 0.5], [1.9, 1.9], [0.0, 1.0]])  # inside, inside, on an edge
    metrics = FrameMeter(reference_positions(3, 1.0), 0.7)(robots, SQUARE)
    assert metrics.clearance.tolist() == [0.0, 0.0, 0.0]


def test_clearance_off_the_edge_normal_is_the_euclidean_distance_not_the_ray_distance() -> None:
    # From q_c = (1, 1) toward (3, 1.5), the ray exits at g = (2, 1.25); the nearest hull
    # point is (2, 1.5) straight across the edge. Diagonally out, the nearest is a vertex.
    robots = np.array([[3.0, 1.5], [3.0, 3.0], [1.0, -1.0]])
    metrics = FrameMeter(reference_positions(3, 1.0), 1.0)(robots, SQUARE)
    assert metrics.clearance == pytest.approx([1.0, math.sqrt(2.0), 1.0], abs=1e-12)
    assert metrics.g_error[0] == pytest.approx(math.hypot(1.0, 0.25) - 1.0, abs=1e-12)
    assert metrics.g_error[1] == pytest.approx(math.sqrt(2.0) - 1.0, abs=1e-12)


def test_frame_meter_min_robot_distance_is_the_closest_pair() -> None:
    robots = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [10.0, 10.0]])
    metrics = FrameMeter(reference_positions(4, 1.0), 1.0)(robots, SQUARE + 20.0)
    assert metrics.min_robot_distance == pytest.approx(3.0, abs=1e-12)


def test_frame_meter_min_target_distance_counts_targets_inside_the_hull() -> None:
    corners = 5.0 * CENTERED_SQUARE  # hull from (-5, -5) to (5, 5)
    targets = np.vstack((corners, [[0.3, 0.4]]))  # an interior target, not a hull vertex
    robots = np.array([[0.0, 0.0], [8.0, 0.0], [0.0, -8.0]])
    metrics = FrameMeter(reference_positions(3, 1.0), 1.0)(robots, targets)
    assert metrics.min_target_distance == pytest.approx(0.5, abs=1e-12)


def test_frame_meter_min_target_distance_with_robots_outside() -> None:
    robots = np.array([[3.0, 0.5], [-1.0, -1.0], [1.0, 4.0]])
    metrics = FrameMeter(reference_positions(3, 1.0), 1.0)(robots, SQUARE)
    assert metrics.min_target_distance == pytest.approx(math.hypot(1.0, 0.5), abs=1e-12)


def test_frame_meter_ignores_robot_headings() -> None:
    robots = np.array([[3.0, 0.5], [-1.0, -1.0], [1.0, 4.0]])
    poses = np.column_stack((robots, [0.3, -2.0, 1.0]))
    meter = FrameMeter(reference_positions(3, 1.0), 1.0)
    with_xy, with_poses = meter(robots, SQUARE), meter(poses, SQUARE)
    assert with_poses.e_A == with_xy.e_A
    assert with_poses.g_error.tolist() == with_xy.g_error.tolist()
    assert with_poses.clearance.tolist() == with_xy.clearance.tolist()
    assert with_poses.min_target_distance == with_xy.min_target_distance


# --- record_run and summarize ---------------------------------------------------------------

STEPS = 5  # odd: settled frames are k >= 2.5, i.e. frames 3 and 4
RATE = 10.0  # Hz
W0 = 0.4 / R_CHAR  # robot 0 turns so that R w = 0.4 with v = 0.3: V = 0.5
W1 = 0.8 / R_CHAR  # robot 1 turns so that R w = 0.8 with v = -0.6: V = 1.0


def _commands(steps: int) -> FloatArray:
    commands = np.zeros((steps, 2, 2))
    commands[:, 0] = (0.3, W0)
    commands[:, 1] = (-0.6, -W1)
    return commands


def _run(**series: Any) -> RunRecord:
    """A 5-frame, 2-robot record; every series can be replaced."""
    base = RunRecord(
        e_A=np.array([0.1, 0.2, 0.3, 0.4, 0.5]),
        e_Amax=np.array([0.5, 0.9, 0.2, 0.3, 0.1]),
        g_error=np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [2.0, 3.0], [4.0, 5.0]]),
        clearance=np.array([[0.5, 0.6], [0.1, 0.7], [0.8, 0.9], [0.4, 0.3], [0.6, 0.35]]),
        min_robot_distance=np.array([1.0, 0.2, COLLISION_DISTANCE, 0.5, 0.43]),
        min_target_distance=np.array([1.0, 0.43, COLLISION_DISTANCE, 0.2, 0.5]),
        commands=_commands(STEPS),
        rate=RATE,
        c_error=np.array([[0.4, 0.3], [0.8, 0.2], [0.1, 0.0], [0.5, 0.6], [0.3, 0.55]]),
        contacts=np.array(
            [[0, 0, 0, 0], [1, 1, 0, 0], [0, 0, 0, 1], [1, 0, 1, 0], [0, 0, 0, 0]], dtype=bool
        ),
        filter_active=np.array([[0, 0], [1, 0], [1, 1], [0, 0], [0, 1]], dtype=bool),
        filter_infeasible=np.array([[0, 0], [0, 0], [1, 0], [0, 0], [0, 0]], dtype=bool),
    )
    return base._replace(**series)


def _summary(run: RunRecord) -> Report:
    return _summarize(
        run,
        scenario="synthetic",
        method="hull",
        robot_ids=["r0", "r1"],
        n_t=3,
        d=0.9,
        duration=len(run.e_A) / run.rate,
        gains={"kp": 1.2},
    )


def test_summary_e_at_is_the_mean_of_e_a_over_frames() -> None:
    assert _summary(_run()).e_At == pytest.approx(0.3)


def test_summary_e_amax_is_the_max_over_frames() -> None:
    assert _summary(_run()).e_Amax == 0.9


def test_summary_settled_values_use_frames_from_half_the_run_with_odd_steps() -> None:
    # k >= 5 / 2 keeps frames 3 and 4; taking frame 2 too would give (1 + 3 + 3) / 3.
    report = _summary(_run(e_A=np.array([1.0, 1.0, 1.0, 3.0, 3.0])))
    assert report.e_A_settled == pytest.approx(3.0)


def test_summary_settled_values_use_frames_from_half_the_run_with_even_steps() -> None:
    run = _run(
        e_A=np.array([1.0, 1.0, 3.0, 3.0]),
        e_Amax=np.ones(4),
        g_error=np.array([[1.0, 1.0], [1.0, 1.0], [5.0, 7.0], [5.0, 7.0]]),
        clearance=np.array([[0.1, 0.2], [0.1, 0.2], [0.5, 0.6], [0.7, 0.8]]),
        min_robot_distance=np.ones(4),
        min_target_distance=np.ones(4),
        commands=_commands(4),
    )
    report = _summary(run)
    assert report.e_A_settled == pytest.approx(3.0)
    assert report.e_g_settled == pytest.approx(6.0)
    assert report.min_clearance_settled == pytest.approx(0.5)


def test_summary_e_g_is_the_mean_over_frames_and_robots() -> None:
    report = _summary(_run())
    assert report.e_g == pytest.approx(1.7)
    assert report.e_g_settled == pytest.approx(3.5)


def test_summary_min_clearance_is_the_min_over_frames_and_robots() -> None:
    report = _summary(_run())
    assert report.min_clearance == pytest.approx(0.1)
    assert report.min_clearance_settled == pytest.approx(0.3)


def test_summary_collisions_count_frames_closer_than_two_body_radii() -> None:
    report = _summary(_run())
    assert report.collisions == 2  # 0.43 and 0.2; exactly 0.44 is not a collision
    assert report.robot_collisions == 2  # 0.2 and 0.43


def test_summary_min_distances_are_the_min_over_frames() -> None:
    report = _summary(_run())
    assert report.min_robot_distance == pytest.approx(0.2)
    assert report.min_target_distance == pytest.approx(0.2)


def test_summary_mean_v_combines_v_and_turning_at_the_characteristic_radius() -> None:
    report = _summary(_run())
    assert report.characteristic_radius == R_CHAR
    assert report.mean_V == pytest.approx((0.5 + 1.0) / 2.0)  # not sqrt(v^2 + w^2)


def test_summary_turns_settled_count_full_turns_of_the_busiest_robot() -> None:
    report = _summary(_run())
    # Robot 1 turns at W1 for the two settled frames of 1 / RATE s each.
    assert report.turns_settled == pytest.approx(2 * W1 / RATE / (2.0 * math.pi))


def test_summary_per_robot_values() -> None:
    per_robot = _summary(_run()).per_robot
    assert list(per_robot) == ["r0", "r1"]
    r0, r1 = per_robot["r0"], per_robot["r1"]
    assert (r0.e_g, r1.e_g) == pytest.approx((1.2, 2.2))
    assert (r0.e_g_settled, r1.e_g_settled) == pytest.approx((3.0, 4.0))
    assert (r0.mean_V, r1.mean_V) == pytest.approx((0.5, 1.0))
    assert (r0.min_clearance, r1.min_clearance) == pytest.approx((0.1, 0.3))
    turn = 2.0 / RATE / (2.0 * math.pi)
    assert (r0.turns_settled, r1.turns_settled) == pytest.approx((W0 * turn, W1 * turn))


def test_summary_of_a_one_frame_run_settles_on_that_frame() -> None:
    run = _run(
        e_A=np.array([0.25]),
        e_Amax=np.array([0.5]),
        g_error=np.array([[0.1, 0.3]]),
        clearance=np.array([[0.4, 0.2]]),
        min_robot_distance=np.array([1.0]),
        min_target_distance=np.array([1.0]),
        commands=_commands(1),
    )
    report = _summary(run)
    assert report.e_A_settled == pytest.approx(0.25)
    assert report.e_g_settled == pytest.approx(0.2)
    assert report.min_clearance_settled == pytest.approx(0.2)


def test_summary_of_an_empty_run_is_rejected() -> None:
    empty = np.zeros(0)
    run = _run(
        e_A=empty,
        e_Amax=empty,
        g_error=np.zeros((0, 2)),
        clearance=np.zeros((0, 2)),
        min_robot_distance=empty,
        min_target_distance=empty,
        commands=np.zeros((0, 2, 2)),
    )
    with pytest.raises(ValueError, match="no frames"):
        _summary(run)


def test_summary_copies_the_run_description() -> None:
    report = _summary(_run())
    assert (report.scenario, report.method, report.n_r, report.n_t) == ("synthetic", "hull", 2, 3)
    assert (report.d, report.steps, report.rate, report.duration) == (0.9, STEPS, RATE, 0.5)
    assert report.gains == {"kp": 1.2}


def test_report_round_trips_through_json() -> None:
    report = _summary(_run())
    assert msgspec.json.decode(msgspec.json.encode(report), type=Report) == report


def _frame(e_A: float, g: tuple[float, float], target: float) -> FrameMetrics:
    return FrameMetrics(
        e_A=e_A,
        e_Amax=2.0 * e_A,
        g_error=np.array(g),
        clearance=np.array([g[1], g[0]]),
        min_robot_distance=1.0 + e_A,
        min_target_distance=target,
    )


def test_record_run_stacks_frames_into_series() -> None:
    frames = [_frame(0.1, (0.0, 1.0), 0.3), _frame(0.2, (2.0, 3.0), 0.5)]
    run = record_run(frames, _commands(2), RATE)
    assert run.e_A.tolist() == [0.1, 0.2]
    assert run.e_Amax.tolist() == [0.2, 0.4]
    assert run.g_error.tolist() == [[0.0, 1.0], [2.0, 3.0]]
    assert run.clearance.tolist() == [[1.0, 0.0], [3.0, 2.0]]
    assert run.min_robot_distance.tolist() == [1.1, 1.2]
    assert run.min_target_distance.tolist() == [0.3, 0.5]
    assert run.commands.shape == (2, 2, 2)
    assert run.rate == RATE


def test_summary_of_recorded_frame_meter_output() -> None:
    meter = FrameMeter(reference_positions(3, 1.0), 0.7)
    near = np.array([[2.2, -0.2], [2.9, 1.0], [1.0, 3.25]])  # robot 0 is 0.28 from (2, 0)
    far = np.array([[1.0, -0.7], [2.9, 1.0], [1.0, 3.25]])
    frames = [meter(near, SQUARE), meter(far, SQUARE), meter(far, SQUARE)]
    commands = np.zeros((3, 3, 2))
    report = _summarize(
        record_run(frames, commands, RATE),
        scenario="hand",
        method="hull",
        robot_ids=["a", "b", "c"],
        n_t=4,
        d=0.7,
        duration=0.3,
        gains={},
    )
    assert report.collisions == 1
    gap = math.hypot(0.2, 0.2)  # the corner (2, 0) is both g_0 and the nearest hull point
    assert report.min_target_distance == pytest.approx(gap)
    assert report.min_clearance == pytest.approx(gap)
    assert report.min_clearance_settled == pytest.approx(0.7)  # frame 2 only
    assert report.per_robot["a"].e_g == pytest.approx((0.7 - gap) / 3.0)
    assert report.mean_V == 0.0


def test_summary_counts_contacts_per_kind_and_the_filter_per_agent_step() -> None:
    report = _summary(_run())
    counts = (
        report.target_contacts,
        report.robot_contacts,
        report.arena_violations,
        report.obstacle_contacts,
    )
    assert counts == (2, 1, 1, 1)
    assert report.filter_active == pytest.approx(4 / 10)
    assert report.filter_infeasible == 1


def test_summary_e_c_is_the_mean_true_clearance_error_and_its_settled_half() -> None:
    report = _summary(_run())
    assert report.e_c == pytest.approx(3.75 / 10)
    assert report.e_c_settled == pytest.approx((0.5 + 0.6 + 0.3 + 0.55) / 4)  # frames 3, 4
    assert report.per_robot["r1"].e_c == pytest.approx((0.3 + 0.2 + 0.0 + 0.6 + 0.55) / 5)
    assert report.min_robot_target_distance == pytest.approx(0.2)
