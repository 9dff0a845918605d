"""Unicycle robots: the velocity mapping of eq. 13 and exact kinematics under a held command."""

from __future__ import annotations

import math
from typing import NamedTuple

from fleet.control.geometry import Point


class Pose(NamedTuple):
    x: float  # m
    y: float  # m
    theta: float  # rad, heading from the +x axis


def unicycle_command(
    velocity: Point, theta: float, kv: float, kw: float, v_max: float, w_max: float
) -> tuple[float, float]:
    """(v, w) from the planar velocity v_i (eq. 13), each saturated to the robot's limits.

    v = kv [cos t, sin t] . v_i and w = kw [-sin t, cos t] . v_i: the component of v_i along
    the heading drives, the one across it turns.
    """
    c, s = math.cos(theta), math.sin(theta)
    v = kv * (c * velocity[0] + s * velocity[1])
    w = kw * (-s * velocity[0] + c * velocity[1])
    return (min(max(v, -v_max), v_max), min(max(w, -w_max), w_max))


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def integrate(pose: Pose, v: float, w: float, dt: float) -> Pose:
    """Pose after holding (v, w) for dt seconds, exactly: a circular arc, or a straight line.

    The chord of an arc turning by a = w dt has length v dt sinc(a/2) and points along the
    mid-arc heading, which is exact for every a and has no 0/0 at w = 0.
    """
    x, y, theta = pose
    half = 0.5 * w * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0)
    mid = theta + half
    return Pose(x + chord * math.cos(mid), y + chord * math.sin(mid), _wrap(theta + 2.0 * half))
