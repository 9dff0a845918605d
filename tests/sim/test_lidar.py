"""The simulated LiDAR (sim/lidar.py): first hits on discs and walls, occlusion, the limits,
the noise, the vectorised cast against a slow per-beam reference, and the legs' gait."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.control.types import FloatArray
from sim.lidar import Gait, LidarSpec, Scene, arena_walls, cast, person_legs, sense

NO_SEGMENTS = np.empty((0, 4))
NO_DISCS = np.empty((0, 3))


def _reference(pose: tuple[float, float, float], angles: FloatArray, scene: Scene) -> FloatArray:
    """One beam and one shape at a time, in plain Python floats."""
    x, y, yaw = pose
    out = []
    for a in angles.tolist():
        dx, dy = math.cos(a + yaw), math.sin(a + yaw)
        best = math.inf
        for cx, cy, r in scene.discs.tolist():
            rx, ry = cx - x, cy - y
            if rx * rx + ry * ry <= r * r:
                continue
            b = dx * rx + dy * ry
            disc = b * b - (rx * rx + ry * ry - r * r)
            if disc >= 0 and b - math.sqrt(disc) > 0:
                best = min(best, b - math.sqrt(disc))
        for x0, y0, x1, y1 in scene.segments.tolist():
            ex, ey = x1 - x0, y1 - y0
            den = dx * ey - dy * ex
            if den == 0:
                continue
            t = ((x0 - x) * ey - (y0 - y) * ex) / den
            u = ((x0 - x) * dy - (y0 - y) * dx) / den
            if t > 0 and 0 <= u <= 1:
                best = min(best, t)
        out.append(best)
    return np.array(out)


def test_a_disc_straight_ahead_returns_its_near_surface() -> None:
    scene = Scene(discs=np.array([[2.0, 0.0, 0.25]]), segments=NO_SEGMENTS)
    ranges = cast((0.0, 0.0, 0.0), LidarSpec(beams=4), scene)
    assert ranges[0] == pytest.approx(1.75)
    assert np.isinf(ranges[1:]).all()
    # turned to face it, from elsewhere
    turned = cast((2.0, -1.0, math.pi / 2), LidarSpec(beams=4), scene)
    assert turned[0] == pytest.approx(0.75)


def test_a_nearer_body_hides_the_one_behind() -> None:
    scene = Scene(discs=np.array([[3.0, 0.0, 0.5], [1.0, 0.0, 0.1]]), segments=NO_SEGMENTS)
    ranges = cast((0.0, 0.0, 0.0), LidarSpec(beams=4), scene)
    ranges[1] = cast((0.0, 0.0, 0.0), LidarSpec(beams=1, angle_min=0.13), scene)[0]
    assert ranges[0] == pytest.approx(0.9)  # the far disc is behind the near one
    assert 2.5 < ranges[1] < 3.0  # past the near disc's edge, the far one is seen


def test_a_wall_is_hit_where_the_beam_crosses_it() -> None:
    walls = arena_walls((-2.0, 3.0, -1.0, 1.0))
    scene = Scene(discs=NO_DISCS, segments=walls)
    ranges = cast((0.0, 0.0, 0.0), LidarSpec(beams=8), scene)  # every 45 degrees from +x
    root2 = math.sqrt(2.0)
    assert ranges == pytest.approx([3.0, root2, 1.0, root2, 2.0, root2, 1.0, root2])


def test_the_sensors_own_body_is_not_seen() -> None:
    scene = Scene(discs=np.array([[0.0, 0.0, 0.1], [1.0, 0.0, 0.1]]), segments=NO_SEGMENTS)
    ranges = cast((0.0, 0.0, 0.0), LidarSpec(beams=2), scene)
    assert ranges[0] == pytest.approx(0.9)
    assert np.isinf(ranges[1])


def test_returns_beyond_the_limits_are_no_returns() -> None:
    spec = LidarSpec(beams=4, noise=0.0)  # beams at 0, 90, 180, 270 degrees
    discs = np.array([[0.2, 0.0, 0.1], [0.0, 3.3, 0.1], [-4.0, 0.0, 0.1], [0.0, -3.62, 0.1]])
    ranges = sense((0.0, 0.0, 0.0), Scene(discs, NO_SEGMENTS), spec, np.random.default_rng(0))
    assert np.isinf(ranges[0])  # 0.1 m: under range_min
    assert ranges[1] == pytest.approx(3.2)
    assert np.isinf(ranges[2:]).all()  # 3.9 m and 3.52 m: over range_max


def test_the_range_noise_has_the_spec_std_dev_and_no_bias() -> None:
    scene = Scene(discs=NO_DISCS, segments=np.array([[2.0, -50.0, 2.0, 50.0]]))
    spec = LidarSpec(beams=3600, noise=0.01)
    rng = np.random.default_rng(7)
    exact = cast((0.0, 0.0, 0.0), spec, scene)
    ranges = sense((0.0, 0.0, 0.0), scene, spec, rng)
    seen = np.isfinite(exact) & (exact < 3.4)
    error = ranges[seen] - exact[seen]
    assert seen.sum() > 1000
    assert abs(error.mean()) < 4 * 0.01 / math.sqrt(seen.sum())
    assert error.std() == pytest.approx(0.01, rel=0.1)
    again = sense((0.0, 0.0, 0.0), scene, spec, np.random.default_rng(7))
    assert np.array_equal(ranges, again)  # the same seed, the same sweep


@pytest.mark.parametrize("seed", range(8))
def test_the_vectorised_cast_equals_a_per_beam_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 25))
    discs = np.column_stack((rng.uniform(-3, 3, (n, 2)), rng.uniform(0.03, 0.4, n)))
    if seed == 0:  # discs across beam 0 and about the sensor, and one it is inside
        discs = np.array([[1.0, 0.0, 0.2], [1.5, -0.01, 0.3], [-0.5, 0.0, 0.1], [0.0, 0.0, 0.1]])
    segments = np.vstack((arena_walls((-4.0, 4.0, -3.5, 3.5)), rng.uniform(-3, 3, (3, 4))))
    scene = Scene(discs=discs, segments=segments)
    pose = (float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), float(rng.uniform(-4, 4)))
    spec = LidarSpec(beams=360, angle_min=float(rng.uniform(-1, 1)))
    assert np.allclose(cast(pose, spec, scene), _reference(pose, spec.angles(), scene))


def test_legs_are_square_to_the_walk_and_swing_about_the_body() -> None:
    gait = Gait()
    xy = np.array([[1.0, 2.0], [0.0, 0.0]])
    heading = np.array([0.0, math.pi / 2])
    standing = person_legs(xy, heading, np.array([0.0, 0.0]), gait)
    assert standing.shape == (4, 3)
    assert np.allclose(standing[:, 2], 0.06)
    assert np.allclose(standing[0, :2], [1.0, 2.1])  # left of a walker heading +x
    assert np.allclose(standing[1, :2], [1.0, 1.9])
    assert np.allclose(standing[2, :2], [-0.1, 0.0])  # left of a walker heading +y
    quarter = person_legs(xy, heading, np.array([0.25, 0.25]), gait)  # a quarter cycle on
    assert np.allclose(quarter[0, :2], [1.15, 2.1])  # the left leg forward by the swing
    assert np.allclose(quarter[1, :2], [0.85, 1.9])  # the right one back
    for legs in (standing, quarter):
        assert np.allclose((legs[0::2, :2] + legs[1::2, :2]) / 2, xy)
    spread = np.hypot(*(quarter[0, :2] - quarter[1, :2]))
    assert spread == pytest.approx(math.hypot(0.2, 0.3))
