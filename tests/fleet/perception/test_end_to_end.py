"""Scan, detect, track: four persons walking past a robot with the LDS defaults (5 Hz, 360
beams, 0.12-3.5 m, 0.01 m noise), in an arena with a second robot, each tracked to within
0.1 m once settled, by one track each from start to end."""

from __future__ import annotations

import numpy as np

from fleet.perception.detect import Known, detect
from fleet.perception.tracker import Tracker
from fleet.wire.messages import Scan
from sim.lidar import LidarSpec, Scene, arena_walls, person_legs, sense

# four persons, one per quadrant, walking so that none hides another from the robot at (0, 0)
START = np.array([[0.5, 1.5], [-0.5, 1.4], [-0.6, -1.5], [0.4, -1.6]])
VELOCITY = np.array([[0.3, 0.0], [-0.25, 0.05], [-0.3, -0.05], [0.3, 0.02]])  # m/s
ROBOTS = np.array([[0.0, 0.0, 0.105], [2.8, 0.0, 0.105]])  # the scanner's own body first
WALLS = arena_walls((-3.5, 3.5, -2.6, 2.6))
SETTLED = 2.0  # s


def test_four_walking_persons_are_each_tracked_within_a_decimetre() -> None:
    spec = LidarSpec()
    rng = np.random.default_rng(26)
    known = Known(robots=ROBOTS, walls=WALLS, obstacles=np.empty((0, 3)))
    tracker = Tracker()
    heading = np.arctan2(VELOCITY[:, 1], VELOCITY[:, 0])
    owner: dict[int, int] = {}  # person -> the id of its track once settled
    worst = 0.0
    for k in range(int(6.0 * spec.rate) + 1):
        t = k / spec.rate
        xy = START + VELOCITY * t
        legs = person_legs(xy, heading, np.hypot(*VELOCITY.T) * t)
        ranges = sense((0.0, 0.0, 0.0), Scene(np.concatenate((ROBOTS, legs)), WALLS), spec, rng)
        scan = Scan(
            robot="r1",
            seq=k,
            stamp=t,
            x=0.0,
            y=0.0,
            yaw=0.0,
            angle_min=0.0,
            angle_increment=spec.angle_increment,
            range_min=spec.range_min,
            range_max=spec.range_max,
            ranges=ranges.tolist(),
        )
        found = detect(scan, known)
        tracks = [e for e in tracker.step(t, found.xy, found.sigma) if e.confirmed]
        if t < SETTLED:
            continue
        assert len(tracks) == 4
        at = np.array([e.x[:2] for e in tracks])
        for person, p in enumerate(xy):
            gap = np.hypot(*(at - p).T)
            nearest = int(np.argmin(gap))
            worst = max(worst, float(gap[nearest]))
            assert owner.setdefault(person, tracks[nearest].id) == tracks[nearest].id
    assert len(set(owner.values())) == 4
    assert worst < 0.1
