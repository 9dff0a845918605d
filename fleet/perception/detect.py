"""Targets in one scan: the returns in the world frame, the known bodies' returns dropped
(robots from the frame, walls, obstacles), the rest cut into clusters, pairs of leg-sized
clusters turned into persons and larger round ones into discs, each with a std dev.

Pure NumPy; docs/sensing.md ("The detector") gives the rules and the assumptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.control.types import FloatArray
from fleet.wire.messages import Scan

IntArray = NDArray[np.intp]


@dataclass(frozen=True)
class DetectParams:
    """The detector's settings; lengths in m."""

    break_distance: float = 0.05  # adjacent returns farther apart than this + ...
    break_beams: float = 2.5  # ... this many beam spacings at their range start a new cluster
    margin: float = 0.1  # a return this near a known robot, wall or obstacle is dropped
    legs: bool = True  # the targets are persons: pair leg-sized clusters
    leg_width: float = 0.25  # a cluster at most this wide (end to end) is a leg
    leg_radius: float = 0.06
    pair_distance: float = 0.5  # two legs at most this far apart are one person
    target_radius: float = 0.1  # a disc target's body (legs False, or a wide cluster)
    sigma_person: float = 0.04  # a person from two legs (or two merged into one cluster)
    sigma_leg: float = 0.1  # a person from one leg (the other hidden): half a stance off
    hidden_leg: float = 0.1  # a lone leg's person is this much farther, the other leg behind
    sigma_disc: float = 0.03  # a disc target


@dataclass(frozen=True)
class Known:
    """What the detector drops: the robots' discs (n, 3) from the frame (x, y, radius; the
    scanning robot's own included), the walls (m, 4: x0, y0, x1, y1) and the obstacles'
    discs (k, 3), m, world frame."""

    robots: FloatArray
    walls: FloatArray
    obstacles: FloatArray


class Detections(NamedTuple):
    """Target positions ``xy`` (n, 2), m, world frame, each with its std dev ``sigma`` (n,)."""

    xy: FloatArray
    sigma: FloatArray


def scan_points(scan: Scan) -> tuple[FloatArray, IntArray]:
    """The returns of ``scan`` in the world frame (k, 2) and each one's beam index (k,)."""
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    beam = np.flatnonzero(np.isfinite(ranges))
    r = ranges[beam]
    angle = scan.yaw + scan.angle_min + scan.angle_increment * beam
    xy = np.column_stack((scan.x + r * np.cos(angle), scan.y + r * np.sin(angle)))
    return xy, beam


def _segment_distance(xy: FloatArray, walls: FloatArray) -> FloatArray:
    """(k,) each point's distance to the nearest of ``walls`` (m, 4)."""
    a, e = walls[None, :, :2], walls[None, :, 2:] - walls[None, :, :2]
    rel = xy[:, None, :] - a
    t = np.clip(np.sum(rel * e, axis=2) / np.maximum(np.sum(e * e, axis=2), 1e-12), 0.0, 1.0)
    gap = rel - t[..., None] * e
    nearest: FloatArray = np.hypot(gap[..., 0], gap[..., 1]).min(axis=1)
    return nearest


def unknown(xy: FloatArray, known: Known, margin: float) -> NDArray[np.bool_]:
    """(k,) whether each point is farther than ``margin`` from every known body."""
    keep = np.ones(len(xy), dtype=bool)
    discs = np.concatenate((known.robots, known.obstacles))
    if len(discs) and len(xy):
        gap = np.hypot(xy[:, None, 0] - discs[None, :, 0], xy[:, None, 1] - discs[None, :, 1])
        keep &= (gap - discs[None, :, 2]).min(axis=1) > margin
    if len(known.walls) and len(xy):
        keep &= _segment_distance(xy, known.walls) > margin
    return keep


def clusters(scan: Scan, xy: FloatArray, beam: IntArray, params: DetectParams) -> list[IntArray]:
    """The points' indices cut into clusters: runs of returns in beam order whose neighbours
    are within ``break_distance + break_beams * r * angle_increment``; on a full turn the
    last cluster joins the first when they meet across beam 0."""
    if len(xy) == 0:
        return []
    r = np.hypot(xy[:, 0] - scan.x, xy[:, 1] - scan.y)
    step = np.hypot(*np.diff(xy, axis=0).T)
    limit = params.break_distance + params.break_beams * scan.angle_increment * np.minimum(
        r[1:], r[:-1]
    )
    runs = np.split(np.arange(len(xy)), np.flatnonzero(step > limit) + 1)
    beams = len(scan.ranges)
    full = beams * scan.angle_increment >= 2.0 * math.pi - 1e-9
    if full and len(runs) > 1:
        first, last = runs[0][0], runs[-1][-1]
        gap = float(np.hypot(*(xy[first] - xy[last])))
        if gap <= params.break_distance + params.break_beams * scan.angle_increment * min(
            r[first], r[last]
        ):
            runs = [np.concatenate((runs[-1], runs[0])), *runs[1:-1]]
    return runs


def _behind(scan: Scan, xy: FloatArray, radius: float) -> FloatArray:
    """The centre of a disc of ``radius`` whose near side the returns ``xy`` (k, 2) are: on
    the returns' mean bearing u from the sensor, at the mean over the returns of the
    distance that puts each one on the circle (p.u + sqrt(radius^2 - (p x u)^2))."""
    rel = xy - np.array([scan.x, scan.y])
    mean = rel.mean(axis=0)
    u = mean / max(float(np.hypot(*mean)), 1e-9)
    along = rel @ u
    across = rel[:, 0] * u[1] - rel[:, 1] * u[0]
    d = float(np.mean(along + np.sqrt(np.maximum(radius * radius - across * across, 0.0))))
    centre: FloatArray = np.array([scan.x, scan.y]) + d * u
    return centre


def _disc_centre(scan: Scan, xy: FloatArray, radius: float) -> FloatArray:
    """A round cluster's centre: the fitted circle's (Kasa's algebraic fit) when the arc is
    long enough to fit (at least 5 returns) and the fit's radius is within 30 % of
    ``radius``; else the returns pushed back by ``radius`` (:func:`_behind`)."""
    if len(xy) >= 5:
        A = np.column_stack((2.0 * xy, np.ones(len(xy))))
        sol = np.linalg.lstsq(A, np.sum(xy * xy, axis=1), rcond=None)[0]
        fitted = math.sqrt(max(float(sol[2] + sol[0] ** 2 + sol[1] ** 2), 0.0))
        if abs(fitted - radius) <= 0.3 * radius:
            centre: FloatArray = sol[:2]
            return centre
    return _behind(scan, xy, radius)


def _pair(legs: FloatArray, reach: float) -> tuple[list[tuple[int, int]], list[int]]:
    """Legs paired nearest first, each pair at most ``reach`` apart; and the legs left."""
    n = len(legs)
    if n < 2:
        return [], list(range(n))
    gap = np.hypot(legs[:, None, 0] - legs[None, :, 0], legs[:, None, 1] - legs[None, :, 1])
    a, b = np.triu_indices(n, 1)
    near = gap[a, b] <= reach
    a, b = a[near], b[near]
    order = np.argsort(gap[a, b], kind="stable")
    used = np.zeros(n, dtype=bool)
    pairs = []
    for i, j in zip(a[order].tolist(), b[order].tolist(), strict=True):
        if not (used[i] or used[j]):
            used[i] = used[j] = True
            pairs.append((i, j))
    return pairs, np.flatnonzero(~used).tolist()


def detect(scan: Scan, known: Known, params: DetectParams = DetectParams()) -> Detections:
    """The targets in ``scan`` (docs/sensing.md, "The detector")."""
    xy, beam = scan_points(scan)
    keep = unknown(xy, known, params.margin)
    xy, beam = xy[keep], beam[keep]
    found: list[FloatArray] = []
    sigma: list[float] = []
    legs: list[FloatArray] = []
    for run in clusters(scan, xy, beam, params):
        points = xy[run]
        width = float(np.hypot(*(points[-1] - points[0])))
        if params.legs and width <= params.leg_width:
            legs.append(_behind(scan, points, params.leg_radius))
        elif params.legs and width <= params.pair_distance:  # two legs in one cluster
            found.append(_behind(scan, points.mean(axis=0, keepdims=True), params.leg_radius))
            sigma.append(params.sigma_person)
        else:
            found.append(_disc_centre(scan, points, params.target_radius))
            sigma.append(params.sigma_disc)
    leg_xy = np.array(legs).reshape(-1, 2)
    pairs, single = _pair(leg_xy, params.pair_distance)
    for i, j in pairs:
        found.append(0.5 * (leg_xy[i] + leg_xy[j]))
        sigma.append(params.sigma_person)
    for i in single:
        found.append(_behind(scan, leg_xy[i : i + 1], params.hidden_leg))
        sigma.append(params.sigma_leg)
    return Detections(np.array(found).reshape(-1, 2), np.array(sigma, dtype=np.float64))
