"""The detector (fleet/perception/detect.py) on simulated scans (sim/lidar.py): persons from
their legs, discs from their arcs, known bodies and walls dropped, a cluster across beam 0."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.control.types import FloatArray
from fleet.perception.detect import Detections, DetectParams, Known, clusters, detect, scan_points
from fleet.wire.messages import Scan
from sim.lidar import LidarSpec, Scene, arena_walls, person_legs, sense

NONE3 = np.empty((0, 3))
NONE4 = np.empty((0, 4))
NOTHING = Known(robots=NONE3, walls=NONE4, obstacles=NONE3)


def _scan(discs: FloatArray, walls: FloatArray = NONE4, seed: int = 0, **spec: float) -> Scan:
    lidar = LidarSpec(**spec)  # type: ignore[arg-type]
    ranges = sense((0.0, 0.0, 0.0), Scene(discs, walls), lidar, np.random.default_rng(seed))
    return Scan(
        robot="r1",
        seq=0,
        stamp=0.0,
        x=0.0,
        y=0.0,
        yaw=0.0,
        angle_min=lidar.angle_min,
        angle_increment=lidar.angle_increment,
        range_min=lidar.range_min,
        range_max=lidar.range_max,
        ranges=ranges.tolist(),
    )


def _person(x: float, y: float, heading: float, walked: float = 0.25) -> FloatArray:
    return person_legs(np.array([[x, y]]), np.array([heading]), np.array([walked]))


def _sorted(d: Detections) -> list[tuple[float, float, float]]:
    return sorted((float(x), float(y), float(s)) for (x, y), s in zip(d.xy, d.sigma, strict=True))


@pytest.mark.parametrize(
    ("x", "y", "heading"), [(1.5, 0.0, 1.0), (-0.5, 2.0, 0.0), (2.5, -2.0, 2.5)]
)
def test_a_walking_person_is_one_detection_at_the_legs_midpoint(
    x: float, y: float, heading: float
) -> None:
    found = detect(_scan(_person(x, y, heading)), NOTHING)
    assert len(found.xy) == 1
    assert np.hypot(*(found.xy[0] - [x, y])) < 0.05
    assert found.sigma[0] == DetectParams().sigma_person


def test_a_person_with_one_leg_hidden_is_a_less_certain_detection() -> None:
    # walking straight away from the sensor mid-stride: one leg right behind the other
    legs = person_legs(np.array([[2.0, 0.0]]), np.array([0.0]), np.array([0.25]))
    legs[:, 1] = 0.0
    found = detect(_scan(legs), NOTHING)
    assert len(found.xy) == 1
    assert found.sigma[0] == DetectParams().sigma_leg
    assert np.hypot(*(found.xy[0] - [2.0, 0.0])) < 0.2


def test_known_robots_walls_and_obstacles_are_dropped() -> None:
    robot = np.array([[1.0, 1.0, 0.105]])
    obstacle = np.array([[-1.0, -1.0, 0.3]])
    walls = arena_walls((-3.0, 3.0, -2.5, 2.5))
    person = _person(-1.0, 1.5, 0.3)
    scan = _scan(np.concatenate((robot, obstacle, person)), walls)
    blind = detect(scan, NOTHING)
    assert len(blind.xy) > 3  # without the map, the robot, obstacle and walls are targets
    found = detect(scan, Known(robots=robot, walls=walls, obstacles=obstacle))
    assert len(found.xy) == 1
    assert np.hypot(*(found.xy[0] - [-1.0, 1.5])) < 0.05


@pytest.mark.parametrize(("radius", "distance"), [(0.105, 1.0), (0.105, 3.0), (0.3, 1.5)])
def test_a_disc_target_is_found_at_its_centre(radius: float, distance: float) -> None:
    centre = np.array([distance * math.cos(0.7), distance * math.sin(0.7)])
    params = DetectParams(legs=False, target_radius=radius)
    found = detect(_scan(np.array([[*centre, radius]]), seed=2), NOTHING, params)
    assert len(found.xy) == 1
    assert np.hypot(*(found.xy[0] - centre)) < 0.03
    assert found.sigma[0] == params.sigma_disc


def test_a_cluster_across_beam_zero_is_one_cluster() -> None:
    scan = _scan(np.array([[1.0, 0.0, 0.2]]), noise=0.0)
    xy, beam = scan_points(scan)
    assert beam[0] == 0  # it spans the first and the last beams
    assert beam[-1] == 359
    cut = clusters(scan, xy, DetectParams())
    assert cut.label.tolist() == [0] * len(xy)
    assert (cut.first.tolist(), cut.last.tolist()) == (
        [int(np.argmax(beam > 180))],
        [int(np.argmax(beam > 180)) - 1],
    )
    found = detect(scan, NOTHING, DetectParams(legs=False, target_radius=0.2))
    assert np.allclose(found.xy, [[1.0, 0.0]], atol=0.01)


def test_four_persons_in_view_are_four_detections() -> None:
    where = [(1.5, 0.5, 0.0), (-1.0, 1.0, 1.0), (-1.5, -1.5, 2.0), (1.0, -2.0, -1.0)]
    legs = np.concatenate([_person(*w) for w in where])
    found = detect(_scan(legs, seed=4), NOTHING)
    assert len(found.xy) == 4
    for x, y, _ in where:
        assert np.hypot(*(found.xy - [x, y]).T).min() < 0.05
    assert _sorted(found) == _sorted(detect(_scan(legs, seed=4), NOTHING))
