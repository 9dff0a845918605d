"""The analysis behind ``fleet check-rig``: motions found in a body's mocap stream, and what they
say about a rig's axes. Pure: samples in, verdicts out; the command's I/O is
:mod:`lab.live.check_rig`.

The details are in docs/rig-file.md, "`fleet/config/rig_check.py`".
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from fleet.config.rig import AXES, Rig, Vec3, axis_name, cross, dot, handedness

Step = Literal["+x", "+y", "ccw"]
STEPS: tuple[Step, ...] = ("+x", "+y", "ccw")
PROMPTS: dict[Step, str] = {
    "+x": "push the body along the lab's +x, about 0.3 m or more, then let it rest",
    "+y": "push the body along the lab's +y, about 0.3 m or more, then let it rest",
    "ccw": "turn the body counter-clockwise (seen from above), 45 deg or more, then let it rest",
}
MIN_DISTANCE = 0.15  # m a push must move the body (in the floor) to be judged
MIN_TURN = math.radians(25.0)  # rad a turn must turn the body to be judged
TOLERANCE = math.radians(25.0)  # rad a push may leave its axis and still agree


@dataclass(frozen=True)
class Sample:
    """One pose of the body as the mocap streams it: ``t`` s, ``position`` (x, y, z) in the
    rig's units, ``forward`` the body's own x axis in mocap axes."""

    t: float
    position: Vec3
    forward: Vec3


@dataclass(frozen=True)
class Segment:
    """One motion: the body at rest before it, at rest after it, and every sample between."""

    before: Sample
    after: Sample
    path: tuple[Sample, ...]


def _angle(a: Sequence[float], b: Sequence[float]) -> float:
    """rad between two vectors (0 when one is zero)."""
    na, nb = math.sqrt(dot(a, a)), math.sqrt(dot(b, b))
    if na == 0.0 or nb == 0.0:
        return 0.0
    return math.acos(max(-1.0, min(1.0, dot(a, b) / (na * nb))))


def _distance(a: Sequence[float], b: Sequence[float]) -> float:
    return math.dist(a, b)


class MotionDetector:
    """Finds one motion in a stream of :class:`Sample`: the body must first be at rest for
    ``settle`` s (it moves less than ``still_distance`` m and turns less than ``still_angle``
    rad), then leave that rest pose by ``start_distance`` m or ``start_angle`` rad, then rest
    again for ``settle`` s. :meth:`feed` returns the :class:`Segment` once, at that last rest.
    ``scale`` is metres per unit of the samples' positions."""

    def __init__(
        self,
        *,
        scale: float = 1.0,
        settle: float = 0.5,
        still_distance: float = 0.01,
        still_angle: float = math.radians(2.0),
        start_distance: float = 0.05,
        start_angle: float = math.radians(10.0),
    ) -> None:
        if not (settle > 0.0 and scale > 0.0):
            raise ValueError(f"MotionDetector: settle and scale must be > 0, got {settle}, {scale}")
        self.scale = scale
        self.settle = settle
        self.still_distance = still_distance
        self.still_angle = still_angle
        self.start_distance = start_distance
        self.start_angle = start_angle
        self._window: deque[Sample] = deque()
        self._rest: Sample | None = None
        self._path: list[Sample] = []
        self.segment: Segment | None = None

    @property
    def state(self) -> Literal["settling", "at rest", "moving", "done"]:
        if self.segment is not None:
            return "done"
        if self._rest is None:
            return "settling"
        return "moving" if self._path else "at rest"

    def _still(self) -> bool:
        """Whether the window spans ``settle`` s and the body stayed put over it."""
        w = self._window
        if w[-1].t - w[0].t < self.settle:
            return False
        last = w[-1]
        return all(
            self.scale * _distance(s.position, last.position) <= self.still_distance
            and _angle(s.forward, last.forward) <= self.still_angle
            for s in w
        )

    def feed(self, sample: Sample) -> Segment | None:
        """Take the next sample (in time order); the motion once it has ended, else None."""
        if self.segment is not None:
            return None
        w = self._window
        w.append(sample)
        while len(w) > 2 and w[1].t <= sample.t - self.settle:
            w.popleft()
        if self._rest is None or not self._path:
            if self._still():
                # at rest (again): the window's oldest pose counts, from before any creep
                self._rest = w[0]
            rest = self._rest
            if rest is None:
                return None
            moved = self.scale * _distance(sample.position, rest.position)
            turned = _angle(sample.forward, rest.forward)
            if moved < self.start_distance and turned < self.start_angle:
                return None
            self._path = [rest, *(s for s in w if s.t > rest.t)]
            return None
        self._path.append(sample)
        if self._still():
            self.segment = Segment(self._path[0], sample, tuple(self._path))
            return self.segment
        return None


def heading_about(forward: Sequence[float], a: Sequence[float], b: Sequence[float]) -> float:
    """The heading (rad) of ``forward`` in the plane of the axes ``a`` (0) and ``b`` (+pi/2)."""
    return math.atan2(dot(forward, b), dot(forward, a))


def turn_about(path: Sequence[Sample], a: Sequence[float], b: Sequence[float]) -> float:
    """How far (rad, unwrapped) the heading in the plane (a, b) turned along the path: > 0 from
    ``a`` towards ``b``."""
    total = 0.0
    for s0, s1 in itertools.pairwise(path):
        step = heading_about(s1.forward, a, b) - heading_about(s0.forward, a, b)
        total += math.remainder(step, 2.0 * math.pi)
    return total


@dataclass(frozen=True)
class Motions:
    """The three motions of a check, in order."""

    x: Segment
    y: Segment
    ccw: Segment


@dataclass(frozen=True)
class Axes:
    """An axis map (the rig's ``x_axis``, ``y_axis``, ``up_axis``) and the yaw_offset (rad)
    that lines it up with the lab."""

    x_axis: str
    y_axis: str
    up_axis: str
    yaw_offset: float = 0.0

    def fields(self) -> str:
        return f"x_axis = {self.x_axis!r}, y_axis = {self.y_axis!r}, up_axis = {self.up_axis!r}"


def _delta(seg: Segment) -> Vec3:
    a, b = seg.before.position, seg.after.position
    return (b[0] - a[0], b[1] - a[1], b[2] - a[2])


def implied_axes(motions: Motions) -> Axes | None:
    """The right-handed axis map the pushes imply: world x along the mocap axis nearest the +x
    push, world y along the one nearest the +y push, up their cross product; with the
    yaw_offset (rad) that turns the pushes onto the axes. None when both pushes are nearest
    the same mocap axis (they were not square to each other)."""
    dx, dy = _delta(motions.x), _delta(motions.y)
    ex, ey = axis_name(dx), axis_name(dy)
    if ex.strip("-") == ey.strip("-"):
        return None
    up = axis_name(cross(AXES[ex], AXES[ey]))
    ax, ay = AXES[ex], AXES[ey]
    off_x = math.atan2(dot(dx, ay), dot(dx, ax))
    off_y = math.atan2(dot(dy, ay), dot(dy, ax)) - math.pi / 2
    off = math.atan2(math.sin(off_x) + math.sin(off_y), math.cos(off_x) + math.cos(off_y))
    return Axes(ex, ey, up, -off)


@dataclass(frozen=True)
class StepVerdict:
    step: Step
    ok: bool
    line: str  # one line: what was seen and whether it agrees


@dataclass(frozen=True)
class Verdict:
    """What :func:`judge` found: one line per step, the axes' signs, the handedness, the
    heading sign, the start, and (when not ok) the one line of what to fix."""

    steps: tuple[StepVerdict, ...]
    x_sign: int  # +1: the +x push moved along world +x; -1 along -x; 0 elsewhere/too small
    y_sign: int
    handedness: int  # +1 right-handed, -1 a mirror, 0 unknown (a push too small)
    heading_sign: int  # +1 the heading grew with the ccw turn, -1 fell, 0 too small
    start: tuple[float, float, float]  # world x, y (m) and heading (rad) before the first push
    implied: Axes | None
    fix: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.fix is None


_DIRECTIONS = ((0.0, "+x"), (math.pi / 2, "+y"), (math.pi, "-x"), (-math.pi / 2, "-y"))


def _direction(angle: float) -> str:
    """The world axis nearest a direction (rad)."""
    return min(_DIRECTIONS, key=lambda d: abs(math.remainder(angle - d[0], 2 * math.pi)))[1]


def _sign(angle: float, expected: float) -> int:
    off = abs(math.remainder(angle - expected, 2 * math.pi))
    return 1 if off <= TOLERANCE else -1 if off >= math.pi - TOLERANCE else 0


def _num(value: float) -> str:
    """A yaw_offset as the rig file would take it: 3 decimals, no "-0.000"."""
    return f"{round(value, 3) + 0.0:.3f}"


def _setting(rig: Rig, implied: Axes | None) -> str:
    """``; set FIELDS in [transform]`` for the fields that differ from the implied map."""
    if implied is None:
        return ""
    t = rig.transform
    turned = abs(math.degrees(math.remainder(implied.yaw_offset - t.yaw_offset, 2 * math.pi)))
    same = (implied.x_axis, implied.y_axis, implied.up_axis) == (t.x_axis, t.y_axis, t.up_axis)
    if same and turned <= 10.0:
        return ""
    setting = implied.fields()
    if turned > 10.0:
        setting += f", yaw_offset = {_num(implied.yaw_offset)}"
    setting = f"; set {setting} in [transform]"
    if t.allow_mirror and handedness(implied.x_axis, implied.y_axis, implied.up_axis) > 0:
        setting += " and remove allow_mirror"
    return setting


def _judge_turn(rig: Rig, motions: Motions, lines: list[StepVerdict], problems: list[str]) -> int:
    """The sign of the ccw turn's heading change through the rig's axes (0: too small to
    judge); its line appended to ``lines`` and what is wrong with it to ``problems``."""
    t = rig.transform
    turn = turn_about(motions.ccw.path, AXES[t.x_axis], AXES[t.y_axis])
    heading_sign = 0 if abs(turn) < MIN_TURN else (1 if turn > 0 else -1)
    turn_text = f"turn ccw: the heading changed by {math.degrees(turn):+.0f} deg"
    if heading_sign == 1:
        lines.append(StepVerdict("ccw", True, f"{turn_text}: ok"))
    elif heading_sign == -1:
        lines.append(StepVerdict("ccw", False, f"{turn_text}: the heading turns the wrong way"))
        problems.append("the heading fell when the body turned counter-clockwise")
    else:
        lines.append(StepVerdict("ccw", False, f"{turn_text} (turn 45 deg or more)"))
        problems.append("the turn was too small to judge; run the check again")
    return heading_sign


def judge(rig: Rig, motions: Motions) -> Verdict:
    """Compare the three motions, through the rig's transform, with the lab's axes."""
    t = rig.transform
    wx0 = rig.to_world_pose(motions.x.before.position, motions.x.before.forward)
    lines: list[StepVerdict] = []
    problems: list[str] = []
    pushes: tuple[tuple[Step, Segment, float], ...] = (
        ("+x", motions.x, 0.0),
        ("+y", motions.y, math.pi / 2),
    )
    signs: dict[Step, int] = {}
    directions: dict[Step, float] = {}  # rad, world direction of each push
    for step, seg, expected in pushes:
        a = rig.to_world_pose(seg.before.position, seg.before.forward)
        b = rig.to_world_pose(seg.after.position, seg.after.forward)
        dist, angle = math.hypot(b[0] - a[0], b[1] - a[1]), math.atan2(b[1] - a[1], b[0] - a[0])
        directions[step] = angle
        raw = rig.scale * math.sqrt(dot(_delta(seg), _delta(seg)))
        axis = "x_axis" if step == "+x" else "y_axis"
        if dist < MIN_DISTANCE:
            signs[step] = 0
            if raw >= MIN_DISTANCE:
                why = (
                    f"it moved {raw:.3f} m in the mocap but {dist:.3f} m in the rig's floor: "
                    f"up_axis {t.up_axis!r} looks wrong"
                )
                problems.append(f"pushed along {step}, the body left the rig's floor plane; {why}")
            else:
                why = f"moved only {dist:.3f} m (push {MIN_DISTANCE:g} m or more)"
                problems.append(f"pushed along {step}, the body {why}; run the check again")
            lines.append(StepVerdict(step, False, f"push {step}: {why}"))
            continue
        off = math.degrees(math.remainder(angle - expected, 2 * math.pi))
        seen = _direction(angle)
        signs[step] = _sign(angle, expected)
        text = f"push {step}: moved {dist:.3f} m along world {seen} ({off:+.0f} deg off {step})"
        if signs[step] == 1:
            lines.append(StepVerdict(step, True, f"{text}: ok"))
            continue
        what = "looks mirrored" if signs[step] == -1 else "looks swapped or rotated"
        lines.append(StepVerdict(step, False, f"{text}: {axis} {what}"))
        problems.append(
            f"{axis} {what}: the body moved along world {seen} when pushed along {step}"
        )
    heading_sign = _judge_turn(rig, motions, lines, problems)
    hand = 0
    if signs["+x"] and signs["+y"]:
        dx, dy = directions["+x"], directions["+y"]
        hand = 1 if math.sin(dy - dx) > 0 else -1
    implied = implied_axes(motions)
    notes: list[str] = []
    fix: str | None = None
    if problems:
        fix = problems[0] + _setting(rig, implied)
        if heading_sign == -1 and signs["+x"] == 1 and signs["+y"] == 1:
            fix = (
                "the heading turns against the positions although the axes agree: the "
                "source's rotations are not in the positions' frame (no axis map fixes that)"
            )
    if hand == -1:
        notes.append(
            "refused: the rig maps the lab left-handed (a mirror): robots would turn against "
            "their headings"
        )
    return Verdict(
        steps=tuple(lines),
        x_sign=signs["+x"],
        y_sign=signs["+y"],
        handedness=hand,
        heading_sign=heading_sign,
        start=wx0,
        implied=implied,
        fix=fix,
        notes=notes,
    )


def report(rig: Rig, verdict: Verdict) -> list[str]:
    """The lines ``fleet check-rig`` prints for a verdict (the last one is the verdict)."""
    x, y, heading = verdict.start
    out = [
        f"start: the body stands at world ({x:+.3f}, {y:+.3f}) m, {math.hypot(x, y):.3f} m "
        f"from the world origin, heading {math.degrees(heading):+.1f} deg",
    ]
    yaw_zero = math.remainder(rig.transform.yaw_offset - heading, 2 * math.pi)
    out.append(
        f"start: if the body faces the lab's +x, yaw_offset = {_num(yaw_zero)} would read its "
        "heading 0 (yaw_offset also turns positions: rather redefine the body in the mocap "
        "software when the pushes agree)"
    )
    out += [f"step {k + 1} {s.line}" for k, s in enumerate(verdict.steps)]
    sign = {1: "+", -1: "-", 0: "?"}
    hand = {1: "right-handed", -1: "left-handed (a mirror)", 0: "unknown"}[verdict.handedness]
    out.append(
        f"axes: x {sign[verdict.x_sign]}, y {sign[verdict.y_sign]}, {hand}, "
        f"heading {sign[verdict.heading_sign]}"
    )
    if verdict.implied is not None:
        out.append(
            f"the motions imply {verdict.implied.fields()}, "
            f"yaw_offset = {_num(verdict.implied.yaw_offset)}"
        )
    out += verdict.notes
    out.append("ok: the rig agrees with the lab" if verdict.ok else f"fix: {verdict.fix}")
    return out
