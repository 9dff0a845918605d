"""Scan, detect, track: four persons walking past a robot with the LDS defaults (5 Hz, 360
beams, 0.12-3.5 m, 0.01 m noise), in an arena with a second robot, each tracked to within
0.1 m once settled, by one track each from start to end; and two robots that each see one of
two persons, whose fused tracks give both."""

from __future__ import annotations

import numpy as np

from fleet.perception.convert import tracks_message, views_of
from fleet.perception.detect import Known, detect
from fleet.perception.fuse import fuse
from fleet.perception.tracker import Tracker
from fleet.wire.messages import Scan, Tracks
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


def test_two_robots_each_see_one_person_and_the_fused_picture_has_both() -> None:
    # a pillar between two persons: robot a sees only p1, robot b only p2; each robot's
    # tracks, sent as Tracks and fused by CI, give both persons to either robot
    spec = LidarSpec()
    rng = np.random.default_rng(7)
    pillar = np.array([[0.0, 0.0, 0.4]])
    poses = {"a": (-2.2, 0.3, 0.0), "b": (2.2, -0.3, np.pi)}
    robots = np.array([[x, y, 0.105] for x, y, _ in poses.values()])
    walls = arena_walls((-3.5, 3.5, -2.6, 2.6))
    known = Known(robots=robots, walls=walls, obstacles=pillar)
    trackers = {name: Tracker() for name in poses}
    start, velocity = np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([0.0, 0.1])
    seen: dict[str, Tracks] = {}
    for k in range(16):
        t = k / spec.rate
        xy = start + velocity * t
        legs = person_legs(xy, np.full(2, np.pi / 2), np.full(2, 0.1 * t))
        scene = Scene(np.concatenate((robots, pillar, legs)), walls)
        for name, pose in poses.items():
            ranges = sense(pose, scene, spec, rng)
            scan = Scan(
                robot=name,
                seq=k,
                stamp=t,
                x=pose[0],
                y=pose[1],
                yaw=pose[2],
                angle_min=0.0,
                angle_increment=spec.angle_increment,
                range_min=spec.range_min,
                range_max=spec.range_max,
                ranges=ranges.tolist(),
            )
            found = detect(scan, known)
            estimates = trackers[name].step(t, found.xy, found.sigma)
            seen[name] = tracks_message(name, k, t, estimates)
    assert [len(seen[name].tracks) for name in poses] == [1, 1]
    for me, other in (("a", "b"), ("b", "a")):
        picture = fuse([views_of(seen[me]), views_of(seen[other])])
        assert len(picture) == 2
        for p in xy:
            assert min(np.hypot(*(v.xy - p)) for v in picture) < 0.1
