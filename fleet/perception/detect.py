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


class Clusters(NamedTuple):
    """Each point's cluster ``label`` (k,), and each cluster's ``first`` and ``last`` point
    in beam order (c,): a cluster across beam 0 runs from the last beams to the first."""

    label: IntArray
    first: IntArray
    last: IntArray


def clusters(scan: Scan, xy: FloatArray, params: DetectParams) -> Clusters:
    """The points (in beam order) cut into clusters: runs whose neighbours are within
    ``break_distance + break_beams * r * angle_increment``; on a full turn the last run joins
    the first when they meet across beam 0."""
    k = len(xy)
    r = np.hypot(xy[:, 0] - scan.x, xy[:, 1] - scan.y)
    step = np.hypot(*np.diff(xy, axis=0).T)
    spacing = params.break_beams * scan.angle_increment
    cut = step > params.break_distance + spacing * np.minimum(r[1:], r[:-1])
    label = np.concatenate(([0], np.cumsum(cut))).astype(np.intp)
    starts = np.concatenate(([0], np.flatnonzero(cut) + 1)).astype(np.intp)
    ends = np.concatenate((starts[1:] - 1, [k - 1])).astype(np.intp)
    full = len(scan.ranges) * scan.angle_increment >= 2.0 * math.pi - 1e-9
    if full and len(starts) > 1:
        gap = float(np.hypot(*(xy[0] - xy[-1])))
        if gap <= params.break_distance + spacing * min(r[0], r[-1]):
            label[label == len(starts) - 1] = 0
            starts, ends = np.concatenate(([starts[-1]], starts[1:-1])), ends[:-1]
    return Clusters(label, starts, ends)


def _behind(origin: FloatArray, rel: FloatArray, label: IntArray, radius: FloatArray) -> FloatArray:
    """(c, 2) the centre of each cluster's disc of ``radius`` (c,) whose near side its
    returns are (``rel`` (k, 2) from the sensor at ``origin``): on the returns' mean bearing u,
    at the mean over them of the distance that puts each one on the circle,
    p.u + sqrt(radius^2 - (p x u)^2)."""
    n = len(radius)
    count = np.bincount(label, minlength=n)
    mean = (
        np.column_stack((np.bincount(label, rel[:, 0], n), np.bincount(label, rel[:, 1], n)))
        / count[:, None]
    )
    u = mean / np.maximum(np.hypot(mean[:, 0], mean[:, 1]), 1e-9)[:, None]
    up = u[label]
    along = np.sum(rel * up, axis=1)
    across = rel[:, 0] * up[:, 1] - rel[:, 1] * up[:, 0]
    R = radius[label]
    d = np.bincount(label, along + np.sqrt(np.maximum(R * R - across * across, 0.0)), n) / count
    centre: FloatArray = origin + d[:, None] * u
    return centre


def _circle_fits(rel: FloatArray, label: IntArray, n: int) -> tuple[FloatArray, FloatArray]:
    """Kasa's algebraic circle fit of every cluster at once, about each one's centroid:
    centres (n, 2) relative to the sensor and radii (n,); NaN where the points are too few or
    in a line."""
    count = np.bincount(label, minlength=n).astype(np.float64)
    centroid = (
        np.column_stack((np.bincount(label, rel[:, 0], n), np.bincount(label, rel[:, 1], n)))
        / np.maximum(count, 1.0)[:, None]
    )
    q = rel - centroid[label]
    x, y = q[:, 0], q[:, 1]
    s = x * x + y * y

    def total(v: FloatArray) -> FloatArray:
        summed: FloatArray = np.bincount(label, v, n).astype(np.float64)
        return summed

    sxx, sxy, syy = total(x * x), total(x * y), total(y * y)
    # about the centroid, sum x = sum y = 0: the normal equations split into a 2x2 for the
    # centre (a, b) and c = mean(s) for the rest
    bx, by = 0.5 * total(x * s), 0.5 * total(y * s)
    det = sxx * syy - sxy * sxy
    ok = (count >= 5) & (det > 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(ok, (syy * bx - sxy * by) / det, np.nan)
        b = np.where(ok, (sxx * by - sxy * bx) / det, np.nan)
        c = total(s) / np.maximum(count, 1.0)
        radius = np.sqrt(np.maximum(c + a * a + b * b, 0.0))
    return centroid + np.column_stack((a, b)), radius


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


def _persons(origin: FloatArray, legs: FloatArray, params: DetectParams) -> Detections:
    """Persons from leg centres (n, 2): each pair's midpoint; a lone leg's person
    ``hidden_leg`` farther along its bearing (the other leg behind it)."""
    pairs, single = _pair(legs, params.pair_distance)
    i, j = np.array(pairs, dtype=np.intp).reshape(-1, 2).T
    lone = legs[single] - origin
    lone_at = origin + lone * (1.0 + params.hidden_leg / np.hypot(*lone.T).reshape(-1, 1))
    xy = np.concatenate((0.5 * (legs[i] + legs[j]), lone_at))
    sigma = np.concatenate(
        (np.full(len(i), params.sigma_person), np.full(len(single), params.sigma_leg))
    )
    return Detections(xy.reshape(-1, 2), sigma)


def detect(scan: Scan, known: Known, params: DetectParams = DetectParams()) -> Detections:
    """The targets in ``scan`` (docs/sensing.md, "The detector"), every cluster at once."""
    xy, _ = scan_points(scan)
    xy = xy[unknown(xy, known, params.margin)]
    if len(xy) == 0:
        return Detections(np.empty((0, 2)), np.empty(0))
    origin = np.array([scan.x, scan.y])
    rel = xy - origin
    label, first, last = clusters(scan, xy, params)
    n = len(first)
    width = np.hypot(*(xy[last] - xy[first]).T)
    leg = params.legs & (width <= params.leg_width)
    merged = params.legs & ~leg & (width <= params.pair_distance)  # two legs in one cluster
    disc = ~(leg | merged)
    centre = _behind(origin, rel, label, np.where(leg, params.leg_radius, params.target_radius))
    if disc.any():
        fitted, radius = _circle_fits(rel, label, n)
        good_fit = disc & (np.abs(radius - params.target_radius) <= 0.3 * params.target_radius)
        centre[good_fit] = origin + fitted[good_fit]
    if merged.any():  # the points' centroid (mean bearing, mean range), a leg's radius on
        centroid = _behind(origin, rel, label, np.zeros(n))
        push = centroid - origin
        away = push / np.maximum(np.hypot(*push.T), 1e-9)[:, None]
        centre[merged] = (centroid + params.leg_radius * away)[merged]
    persons = _persons(origin, centre[leg], params)
    return Detections(
        np.concatenate((centre[merged], centre[disc], persons.xy)),
        np.concatenate(
            (
                np.full(int(merged.sum()), params.sigma_person),
                np.full(int(disc.sum()), params.sigma_disc),
                persons.sigma,
            )
        ),
    )
