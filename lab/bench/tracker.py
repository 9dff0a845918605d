"""``fleet bench tracker``: what a robot's scan and its tracker cost (issue 26).

A group of walking persons (two legs each) is encircled by a ring of robots inside an arena;
every robot scans it at 5 Hz with the LDS defaults (``scan_us``: sim/lidar.py's ``sense``, one
robot's sweep) and tracks it with its own tracker (``track_us``: detect and one tracker step,
from the decoded :class:`Scan` to the tracks). p50 and p99 over every robot's scans, after a
warm-up, by the wall clock and (``*_cpu_us_*``) by the thread's CPU clock, which the shared
VM's other work does not reach. Targets (docs/sensing.md): the tracker <= 2 ms p99 at 20
targets and 360 beams, the scan <= 1 ms per robot.
"""

from __future__ import annotations

import math
import time

import numpy as np

from fleet.control.types import FloatArray
from fleet.perception.detect import Known, detect
from fleet.perception.tracker import Tracker
from fleet.wire.messages import Scan
from lab.bench.control import measure_noise
from sim.lidar import LidarSpec, Scene, arena_walls, person_legs, sense

TRACKER_CASES: tuple[tuple[int, int, int], ...] = ((5, 360, 6), (20, 360, 8))
"""(targets, beams, robots) of each case."""
_WARMUP = 10  # scans per robot before the timed ones (the tracks are born)
_ROBOT_RADIUS = 0.105  # m, a TurtleBot3 burger
_GAP = 0.5  # m, the least distance between two persons' centres
_SPEED = 0.2  # m/s, the group's walk


def _group(n: int, rng: np.random.Generator) -> FloatArray:
    """(n, 2) persons' positions about the origin, at least :data:`_GAP` apart."""
    radius = 0.35 * math.sqrt(n) + 0.2
    placed: list[FloatArray] = []
    while len(placed) < n:
        p = rng.uniform(-radius, radius, 2)
        if np.hypot(*p) <= radius and all(np.hypot(*(p - q)) >= _GAP for q in placed):
            placed.append(p)
    return np.array(placed)


def _ring(n: int, radius: float) -> FloatArray:
    """(n, 3) robot poses on a ring of ``radius`` m, each facing the centre."""
    angle = 2.0 * math.pi * np.arange(n) / n
    return np.column_stack((radius * np.cos(angle), radius * np.sin(angle), angle + math.pi))


def _walk(t: float) -> tuple[FloatArray, float]:
    """The group's offset (2,) and heading at ``t`` s: round a circle of 1.5 m at 0.2 m/s."""
    w = _SPEED / 1.5
    offset = 1.5 * np.array([math.sin(w * t), 1.0 - math.cos(w * t)])
    return offset, w * t


def _scan(robot: int, k: int, pose: FloatArray, spec: LidarSpec, ranges: FloatArray) -> Scan:
    return Scan(
        robot=f"r{robot}",
        seq=k,
        stamp=k / spec.rate,
        x=float(pose[0]),
        y=float(pose[1]),
        yaw=float(pose[2]),
        angle_min=spec.angle_min,
        angle_increment=spec.angle_increment,
        range_min=spec.range_min,
        range_max=spec.range_max,
        ranges=ranges.tolist(),
    )


def _pct(samples: list[int], q: float) -> float:
    return round(float(np.percentile(np.asarray(samples, dtype=np.float64), q)) / 1e3, 1)


def bench_case(
    targets: int, beams: int, robots: int, scans: int, rng: np.random.Generator
) -> dict[str, object]:
    """One case: every robot's sweeps and tracker steps timed, ``scans`` per robot."""
    spec = LidarSpec(beams=beams)
    start = _group(targets, rng)
    phase = rng.uniform(0.0, 2.0 * math.pi, targets)
    ring = 0.35 * math.sqrt(targets) + 1.3
    walls = arena_walls((-ring - 3.0, ring + 3.0, -ring - 3.0, ring + 3.0))
    trackers = [Tracker() for _ in range(robots)]
    times: dict[str, list[int]] = {"scan": [], "track": [], "scan_cpu": [], "track_cpu": []}
    confirmed: list[int] = []
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    for k in range(scans + _WARMUP):
        t = k / spec.rate
        centre, heading = _walk(t)
        # each person sways about its place in the group, 0.05 m either way
        sway = 0.05 * np.column_stack((np.sin(0.5 * t + phase), np.cos(0.7 * t + phase)))
        xy = start + centre + sway
        poses = _ring(robots, ring)
        poses[:, :2] += centre  # the ring follows the group
        robot_discs = np.column_stack((poses[:, :2], np.full(robots, _ROBOT_RADIUS)))
        legs = person_legs(xy, np.full(targets, heading), np.full(targets, _SPEED * t))
        scene = Scene(np.concatenate((robot_discs, legs)), walls)
        known = Known(robots=robot_discs, walls=walls, obstacles=np.empty((0, 3)))
        for i in range(robots):
            pose = (float(poses[i, 0]), float(poses[i, 1]), float(poses[i, 2]))
            c0, t0 = cpu(), clock()
            ranges = sense(pose, scene, spec, rng)
            t1, c1 = clock(), cpu()
            scan = _scan(i, k, poses[i], spec, ranges)
            c2, t2 = cpu(), clock()
            found = detect(scan, known)
            tracks = trackers[i].step(t, found.xy, found.sigma)
            t3, c3 = clock(), cpu()
            if k >= _WARMUP:
                for name, ns in (("scan", t1 - t0), ("track", t3 - t2)):
                    times[name].append(ns)
                times["scan_cpu"].append(c1 - c0)
                times["track_cpu"].append(c3 - c2)
                confirmed.append(sum(e.confirmed for e in tracks))
    return {
        "targets": targets,
        "beams": beams,
        "robots": robots,
        "scans": len(confirmed),
        **{f"{name}_us_p{q}": _pct(times[name], q) for name in times for q in (50, 99)},
        "confirmed_mean": round(float(np.mean(confirmed)), 2),
    }


def bench_tracker(
    scans: int = 200,
    seed: int = 0,
    cases: tuple[tuple[int, int, int], ...] = TRACKER_CASES,
) -> dict[str, object]:
    """Every case of ``cases`` (targets, beams, robots), ``scans`` timed scans per robot."""
    rng = np.random.default_rng(seed)
    return {
        "cases": [bench_case(n_t, beams, n_r, scans, rng) for n_t, beams, n_r in cases],
        "noise": measure_noise(),
        "method": f"{_WARMUP} warm-up scans per robot, then each robot's sweep (scan_us) and "
        "detect + tracker step from the Scan (track_us), every robot's scans pooled, wall "
        "clock and thread CPU clock (*_cpu_us_*); confirmed_mean: a robot's confirmed tracks",
    }
