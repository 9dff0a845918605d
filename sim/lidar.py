"""A planar LiDAR in a scene of discs and segments, and a person's two walking legs.

:func:`cast` ray-casts every beam against every shape at once (NumPy, beams x shapes, no loop
per beam) and keeps each beam's first hit, so bodies occlude each other; :func:`sense` adds
the range noise and the sensor's limits. :func:`person_legs` places a ``person`` body's legs
along its path with a walking gait. docs/sensing.md describes the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleet.control.types import FloatArray


@dataclass(frozen=True)
class LidarSpec:
    """A scanner's beams and limits; the defaults are a TurtleBot3's LDS-01."""

    rate: float = 5.0  # Hz, sweeps per second
    beams: int = 360  # per sweep, evenly over a full turn (a beam every angle_increment)
    range_min: float = 0.12  # m, nearer returns are none (inf)
    range_max: float = 3.5  # m, farther returns are none (inf)
    noise: float = 0.01  # m, std dev of each range (Gaussian)
    angle_min: float = 0.0  # rad, the first beam from the sensor's heading

    @property
    def angle_increment(self) -> float:
        """rad between beams."""
        return 2.0 * math.pi / self.beams

    def angles(self) -> FloatArray:
        """(beams,) rad, each beam's angle from the sensor's heading."""
        return self.angle_min + self.angle_increment * np.arange(self.beams, dtype=np.float64)


@dataclass(frozen=True)
class Scene:
    """What the beams can hit: ``discs`` (n, 3) as centre x, y and radius (robots, targets,
    legs, obstacles) and ``segments`` (m, 4) as x0, y0, x1, y1 (walls), m, world frame."""

    discs: FloatArray
    segments: FloatArray


def arena_walls(bounds: tuple[float, float, float, float]) -> FloatArray:
    """The four walls (4, 4) of the rectangle ``(x_min, x_max, y_min, y_max)``, m."""
    x0, x1, y0, y1 = bounds
    return np.array(
        [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]], dtype=np.float64
    )


def _disc_hits(
    pose: tuple[float, float, float], spec: LidarSpec, dirs: FloatArray, discs: FloatArray
) -> FloatArray:
    """(beams,) the nearest entry into any disc along each beam (``dirs``: (beams, 2) unit
    vectors). Each disc is tried only on the beams within its angular half-width
    asin(r / d) of its bearing (every such beam, disc pair at once), so the cost is the beams
    that can hit, not beams x discs; a disc the sensor is inside is not seen (its own body)."""
    ranges = np.full(spec.beams, np.inf)
    x, y, yaw = pose
    rx, ry, r = discs[:, 0] - x, discs[:, 1] - y, discs[:, 2]
    d = np.hypot(rx, ry)
    seen = d > r
    rx, ry, r, d = rx[seen], ry[seen], r[seen], d[seen]
    inc = spec.angle_increment
    bearing = np.mod(np.arctan2(ry, rx) - yaw - spec.angle_min, 2.0 * math.pi)
    half = np.arcsin(r / d)
    # the window about the bearing, and a turn either side of it (a disc across beam 0)
    centre = np.concatenate((bearing - 2.0 * math.pi, bearing, bearing + 2.0 * math.pi))
    wide = np.tile(half, 3)
    lo = np.maximum(np.ceil((centre - wide) / inc), 0).astype(np.int64)
    hi = np.minimum(np.floor((centre + wide) / inc), spec.beams - 1).astype(np.int64)
    counts = np.maximum(hi - lo + 1, 0)
    total = int(counts.sum())
    if total == 0:
        return ranges
    which = np.repeat(np.tile(np.arange(len(r)), 3), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    beam = np.repeat(lo, counts) + (np.arange(total) - first)
    cx, cy, cr = rx[which], ry[which], r[which]
    along = dirs[beam, 0] * cx + dirs[beam, 1] * cy
    across = dirs[beam, 0] * cy - dirs[beam, 1] * cx
    inside = cr * cr - across * across
    t = along - np.sqrt(np.maximum(inside, 0.0))
    hit = (inside >= 0.0) & (t > 0.0)
    np.minimum.at(ranges, beam[hit], t[hit])
    return ranges


def _segment_hits(
    pose: tuple[float, float, float], dirs: FloatArray, segments: FloatArray
) -> FloatArray:
    """(beams,) the nearest crossing of any segment along each beam (beams x segments)."""
    c, s = dirs[:, 0:1], dirs[:, 1:2]
    if len(segments) == 0:
        return np.full(len(dirs), np.inf)
    px, py = segments[:, 0] - pose[0], segments[:, 1] - pose[1]
    ex, ey = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    denom = c * ey - s * ex  # cross(d, e), (beams, m)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (px * ey - py * ex) / denom  # cross(p, e) / cross(d, e)
        u = (px * s - py * c) / denom  # cross(p, d) / cross(d, e)
    hit = (denom != 0.0) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
    nearest: FloatArray = np.where(hit, t, np.inf).min(axis=1)
    return nearest


def cast(pose: tuple[float, float, float], spec: LidarSpec, scene: Scene) -> FloatArray:
    """(beams,) m, each of ``spec``'s beams' exact distance to its first hit from the sensor
    at ``pose`` (x, y, yaw), ``inf`` where it hits nothing (the limits are :func:`sense`'s)."""
    world = spec.angles() + pose[2]
    dirs = np.column_stack((np.cos(world), np.sin(world)))
    return np.minimum(
        _disc_hits(pose, spec, dirs, scene.discs), _segment_hits(pose, dirs, scene.segments)
    )


def sense(
    pose: tuple[float, float, float], scene: Scene, spec: LidarSpec, rng: np.random.Generator
) -> FloatArray:
    """(beams,) m, one sweep as the sensor reports it: each first hit plus Gaussian noise of
    ``spec.noise``, ``inf`` where that is beyond ``range_max`` or below ``range_min``."""
    exact = cast(pose, spec, scene)
    noisy = exact + rng.normal(0.0, spec.noise, size=exact.shape) if spec.noise > 0 else exact
    return np.where((noisy >= spec.range_min) & (noisy <= spec.range_max), noisy, np.inf)


@dataclass(frozen=True)
class Gait:
    """A ``person`` body's legs: two discs ``spacing`` apart, square to the walking direction,
    each swinging fore and aft by ``swing`` (m, amplitude) in opposite phase, one full cycle
    (two steps) every ``stride`` m walked."""

    radius: float = 0.06  # m, each leg's disc
    spacing: float = 0.2  # m, between the legs' centres, across the walking direction
    swing: float = 0.15  # m, each leg's fore-aft amplitude about the body's centre
    stride: float = 1.0  # m walked per gait cycle (a left and a right step)


def person_legs(
    xy: FloatArray, heading: FloatArray, walked: FloatArray, gait: Gait = Gait()
) -> FloatArray:
    """(2n, 3) the legs of ``n`` persons at ``xy`` (n, 2), walking along ``heading`` (n,) rad,
    having walked ``walked`` (n,) m: rows 2k and 2k + 1 are person k's left and right leg
    (centre x, y and radius). The legs' midpoint is always the body's centre; a person who
    stands still keeps the stance it stopped in."""
    fwd = np.stack((np.cos(heading), np.sin(heading)), axis=1)  # (n, 2)
    left = np.stack((-fwd[:, 1], fwd[:, 0]), axis=1)
    along = gait.swing * np.sin(2.0 * math.pi * walked / gait.stride)  # (n,)
    offset = 0.5 * gait.spacing * left + along[:, None] * fwd
    legs = np.stack((xy + offset, xy - offset), axis=1).reshape(-1, 2)
    return np.column_stack((legs, np.full(len(legs), gait.radius)))
