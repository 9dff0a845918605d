"""Stand-offs of the safety filter, and the rule that ends them (pure: numbers in, numbers out).

The details are in docs/safety.md, "Stand-offs and the rule that ends them".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from fleet.control.geometry import (
    Point,
    distance_to_hull,
    grown_exit,
    ray_exit,
    segment_near_hull,
)
from fleet.control.unicycle import unicycle_command

STALL_S = 2.0  # s without progress before the rule acts
YIELD_S = 1.0  # s a stalled robot gives way for: it drives away from the robot it yields to
# A robot whose bearing from the way ahead has a sine this far negative or more is to the right.
RIGHT_SIN = math.sin(math.radians(15.0))
PROGRESS_M = 0.05  # m nearer the goal that counts as progress
FAR_M = 0.3  # m: a robot nearer its goal than this is at it, not stalled (report's stuck too)
BIAS = math.pi / 4  # rad: the clockwise turn of the law's look-ahead velocity while stalled
LANE_M = 0.7  # m from the ring at d: the lanes of robots going around the group
NEAR_M = 1.0  # m along the ring: a robot nearer its goal than this goes straight to it
CLEAR_M = 0.1  # m beyond keep the way must clear before a robot going around stops
TURN_BACK = math.radians(20.0)  # rad past the half turn: a goal this far the other way ends it
LOOK_M = 0.5  # m ahead along the ring: the waypoint of a robot going around the group


class Progress(NamedTuple):
    """An agent's progress towards its goal: the distance (m) when it last came
    :data:`PROGRESS_M` nearer, and the frame stamp (s) of then."""

    distance: float
    since: float
    around: int = 0  # going around the group: +1 counter-clockwise, -1 clockwise; 0 not
    # giving way (:func:`yields_to`, :func:`in_notch`): the point it drives straight away
    # from, until the frame stamp ``until`` (s); None: not
    away_from: tuple[float, float] | None = None
    until: float = 0.0


def progress(state: Progress | None, stamp: float, distance: float) -> Progress:
    """The state after a step ``distance`` m from the goal at ``stamp`` s: it starts over on
    the first step (``state`` None), on a stamp that goes back, and when the robot came
    :data:`PROGRESS_M` nearer than it was then. The sense it goes around in is kept."""
    if state is None:
        return Progress(distance, stamp)
    if stamp < state.since:
        return Progress(distance, stamp, state.around)
    if distance <= state.distance - PROGRESS_M:
        return state._replace(distance=distance, since=stamp)
    return state


def stalled(state: Progress, stamp: float, distance: float) -> bool:
    """Whether a robot ``distance`` m from its goal at ``stamp`` has made no progress for
    :data:`STALL_S` s or more while farther than :data:`FAR_M` from it."""
    return distance > FAR_M and stamp - state.since >= STALL_S


def turn_right(v: float, w: float, lookahead: float) -> tuple[float, float]:
    """The unicycle command whose look-ahead velocity (``lookahead`` m ahead) is that of
    ``(v, w)`` turned clockwise by :data:`BIAS`. In the robot's own frame the look-ahead
    velocity is ``(v, l w)``, and a turn is the same in any frame, so no heading is needed."""
    cb, sb = math.cos(BIAS), math.sin(BIAS)
    lw = lookahead * w
    return cb * v + sb * lw, (-sb * v + cb * lw) / lookahead


def giving_way(state: Progress, stamp: float) -> bool:
    """Whether the robot still gives way at ``stamp`` (:func:`yields_to`): from the stamp it
    began, for :data:`YIELD_S` s."""
    return state.away_from is not None and stamp < state.until


def in_notch(bound_targets: Sequence[int]) -> bool:
    """Whether a stalled robot whose filtered command lies on the half-planes of the targets
    ``bound_targets`` is in a notch: between two of them (or more). Turning right only slides
    it deeper; it backs out, straight away from their mean, for :data:`YIELD_S` s."""
    return len(bound_targets) >= 2


def yields_to(index: int, bound: Sequence[int]) -> bool:
    """Whether robot ``index``, stalled with its filtered command on the pair half-planes of the
    robots ``bound`` (and on no target's: the agent asks only then, so that giving way never
    drives a robot into the group), gives way: when one of them comes first in the robot list.
    Two stalled robots that press each other both see the same pair, so exactly one of them
    gives way (the later one), for :data:`YIELD_S` s straight away from where the other stood,
    and the first keeps the right-hand rule. Turning right alone fails when the two meet offset
    to their right (each has the other ahead and to its right): both turn into each other."""
    return any(j < index for j in bound)


def on_the_right(way: Point, other: Point) -> bool:
    """Whether ``other`` (a robot's position less this one's) lies to the right of ``way`` (the
    look-ahead velocity this robot is driven along) by :data:`RIGHT_SIN` (the sine of its
    bearing) or more: the offset in which turning right presses two robots together. A robot
    dead ahead, or no way, is not."""
    speed, norm = math.hypot(way[0], way[1]), math.hypot(other[0], other[1])
    if speed == 0.0 or norm == 0.0:
        return False
    return (way[0] * other[1] - way[1] * other[0]) / (speed * norm) <= -RIGHT_SIN


def away(robot: Point, other: Point, step: float = 0.5) -> Point:
    """The point ``step`` m from ``robot`` straight away from ``other`` (a robot it gives way
    to); +x when they coincide."""
    dx, dy = robot[0] - other[0], robot[1] - other[1]
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return robot[0] + step, robot[1]
    return robot[0] + step * dx / norm, robot[1] + step * dy / norm


def group_between(hull: Sequence[Point], robot: Point, goal: Point, keep: float) -> bool:
    """Whether the straight way from ``robot`` to ``goal`` passes within ``keep`` m of the
    group's hull while the goal itself does not (a goal within ``keep`` of the group is not
    reached by going around)."""
    return segment_near_hull(hull, robot, goal, keep) and distance_to_hull(hull, goal) >= keep


def ring_point(
    hull: Sequence[Point], center: Point, goal: Point, d: float, clearance: bool
) -> Point:
    """The goal as it will be once the robot is in its slot: on the ray from ``center``
    toward ``goal``, ``d`` from the hull (``clearance``, ``method = "clearance"``'s goal) or
    ``d`` beyond where the ray leaves it (the paper's ``hull``). The law's goal itself moves
    with the robot, since s_i is taken on the robot's own ray, and is there only in the slot."""
    dx, dy = goal[0] - center[0], goal[1] - center[1]
    if (dx, dy) == (0.0, 0.0):
        dx, dy = 1.0, 0.0
    if clearance:
        return grown_exit(hull, center, (dx, dy), d)
    ex, ey = ray_exit(hull, center, (dx, dy))
    norm = math.hypot(dx, dy)
    return ex + d * dx / norm, ey + d * dy / norm


def keep_distance(d: float, contact: float) -> float:
    """How near the hull (m) a robot's way may pass before the group is in it: d / 2, or the
    contact distance of a target when that is more, but never more than 3/4 of d (the ring
    itself must stay clear of it)."""
    return min(max(0.5 * d, contact), 0.75 * d)


def around_sense(center: Point, robot: Point, goal: Point) -> int:
    """The shorter way around ``center`` from ``robot`` to ``goal``: +1 counter-clockwise,
    -1 clockwise (also when the goal is straight across: the same for every robot)."""
    rx, ry = robot[0] - center[0], robot[1] - center[1]
    gx, gy = goal[0] - center[0], goal[1] - center[1]
    return 1 if rx * gy - ry * gx > 0.0 else -1


def around_distance(center: Point, robot: Point, goal: Point) -> float:
    """How far ``robot`` is from ``goal`` along the circle around ``center`` through it (m):
    the angle between them seen from ``center`` times the robot's distance from it."""
    rx, ry = robot[0] - center[0], robot[1] - center[1]
    gx, gy = goal[0] - center[0], goal[1] - center[1]
    angle = abs(math.atan2(rx * gy - ry * gx, rx * gx + ry * gy))
    return angle * math.hypot(rx, ry)


def around_waypoint(
    hull: Sequence[Point], center: Point, robot: Point, sense: int, d: float
) -> Point:
    """The next point of a robot going around the group in ``sense``: on its lane, the hull
    grown by ``d`` + :data:`LANE_M` counter-clockwise and by ``d`` + 2 :data:`LANE_M`
    clockwise (two lanes, so that robots going opposite ways never meet head-on, both outside
    the ring, so that they pass the robots in their slots), :data:`LOOK_M` ahead of the robot
    along the circle through it around ``center`` (or around the lane, when the robot is
    inside it)."""
    rx, ry = robot[0] - center[0], robot[1] - center[1]
    r = math.hypot(rx, ry)
    if r == 0.0:
        rx, ry, r = 1.0, 0.0, 1.0
    offset = d + (LANE_M if sense > 0 else 2.0 * LANE_M)
    lane = grown_exit(hull, center, (rx, ry), offset)
    step = sense * LOOK_M / max(r, math.hypot(lane[0] - center[0], lane[1] - center[1]))
    c, s = math.cos(step), math.sin(step)
    return grown_exit(hull, center, (c * rx - s * ry, s * rx + c * ry), offset)


def goes_around(
    hull: Sequence[Point],
    center: Point,
    robot: Point,
    goal: Point,
    keep: float,
    sense: int = 0,
) -> bool:
    """Whether a stalled robot should go around on a lane, or one going around in ``sense``
    go on: the group lies on its way (:func:`group_between`), or its goal is more than
    :data:`NEAR_M` away along the ring; and, going around, the goal is not now more than
    :data:`TURN_BACK` past the half turn ahead (the formation turned: the other way is
    shorter)."""
    if sense:
        rx, ry = robot[0] - center[0], robot[1] - center[1]
        gx, gy = goal[0] - center[0], goal[1] - center[1]
        ahead = math.atan2(rx * gy - ry * gx, rx * gx + ry * gy) * sense % (2.0 * math.pi)
        if ahead > math.pi + TURN_BACK:
            return False
    return around_distance(center, robot, goal) > NEAR_M or group_between(
        hull, robot, goal, keep + CLEAR_M
    )


def toward(
    robot: Point, theta: float, point: Point, *, kv: float, kw: float, v_max: float, w_max: float
) -> tuple[float, float]:
    """The unicycle command that drives a robot at ``robot`` heading ``theta`` toward
    ``point`` at its full speed: the planar velocity of speed ``v_max / kv`` toward it, mapped
    as the law's is (eq. 13, :func:`fleet.control.unicycle.unicycle_command`)."""
    dx, dy = point[0] - robot[0], point[1] - robot[1]
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return 0.0, 0.0
    speed = v_max / kv
    velocity = (speed * dx / norm, speed * dy / norm)
    return unicycle_command(velocity, theta, kv, kw, v_max, w_max)
