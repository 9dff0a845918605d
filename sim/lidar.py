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
    beams: int = 360  # per sweep, evenly over a full turn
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


def _disc_hits(ox: float, oy: float, c: FloatArray, s: FloatArray, discs: FloatArray) -> FloatArray:
    """(beams,) the nearest entry into any disc along each beam (direction cos c, sin s); a
    disc the sensor is inside is not seen (its own body)."""
    if len(discs) == 0:
        return np.full(c.shape, np.inf)
    rx, ry, r = discs[:, 0] - ox, discs[:, 1] - oy, discs[:, 2]
    b = c[:, None] * rx + s[:, None] * ry  # (beams, n): along-beam distance to each centre
    outside = rx * rx + ry * ry - r * r  # (n,) > 0 when the sensor is outside the disc
    disc = b * b - outside
    with np.errstate(invalid="ignore"):
        t = b - np.sqrt(disc)
    hit = (disc >= 0.0) & (t > 0.0) & (outside > 0.0)
    return np.where(hit, t, np.inf).min(axis=1)


def _segment_hits(
    ox: float, oy: float, c: FloatArray, s: FloatArray, segments: FloatArray
) -> FloatArray:
    """(beams,) the nearest crossing of any segment along each beam."""
    if len(segments) == 0:
        return np.full(c.shape, np.inf)
    px, py = segments[:, 0] - ox, segments[:, 1] - oy
    ex, ey = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
    denom = c[:, None] * ey - s[:, None] * ex  # cross(d, e), (beams, m)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (px * ey - py * ex) / denom  # cross(p, e) / cross(d, e)
        u = (px * s[:, None] - py * c[:, None]) / denom  # cross(p, d) / cross(d, e)
    hit = (denom != 0.0) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
    return np.where(hit, t, np.inf).min(axis=1)


def cast(pose: tuple[float, float, float], angles: FloatArray, scene: Scene) -> FloatArray:
    """(beams,) m, each beam's exact distance to its first hit from the sensor at ``pose``
    (x, y, yaw; ``angles`` from the heading), ``inf`` where it hits nothing."""
    x, y, yaw = pose
    world = angles + yaw
    c, s = np.cos(world), np.sin(world)
    return np.minimum(
        _disc_hits(x, y, c, s, scene.discs), _segment_hits(x, y, c, s, scene.segments)
    )


def sense(
    pose: tuple[float, float, float], scene: Scene, spec: LidarSpec, rng: np.random.Generator
) -> FloatArray:
    """(beams,) m, one sweep as the sensor reports it: each first hit plus Gaussian noise of
    ``spec.noise``, ``inf`` where that is beyond ``range_max`` or below ``range_min``."""
    exact = cast(pose, spec.angles(), scene)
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
