"""What a robot agent must have sent, recomputed in the test with the pure step alone.

:class:`AgentModel` follows :class:`robot_agent.controller.Controller` through the frames an
agent answered, with nothing but the pure functions the controller calls:
:func:`fleet.config.bind.team_step` (the ``[control]`` table with the robot's own model
limits, the safety filter of the team's ``[safety]``/``[arena]``/``[[obstacles]]``, the team's
body radii, the slots) and :func:`fleet.control.agent.first_frame_slots`. With ``order =
"listed"`` the step is the list order's from the start; with ``order = "angular"`` it is built
at the first usable frame that has every robot, with the slots of that frame, and every usable
frame before it gets a zero (the agent's ``"missing"``, then a fresh PID). Each target row
carries its body's radius, as the agent's frame reader gives it (the target's own ``radius``,
else ``[safety] target_radius``). The PID state (and with it the stand-off rule's
:class:`fleet.control.standoff.Progress`) carries from frame to frame; it starts over
after a frame the agent could not use, and after a stale period whose next frame is not within
the stale window of frame time (frames were lost, or the source restarted), and after stamps
that jump (back, or on by more than ``STAMP_JUMP``) even without a stale period. A frame without
this robot (absent or ``valid = false``), without a valid target, or with a body id twice gives
a zero command, and so does a frame whose ``active`` ids leave this robot out; the others'
step takes the active set's formation. A teammate the frame lacks is a ghost of the step
(:class:`fleet.control.occlusion.LastSeen`, fed every frame that has this robot and a target),
and each valid target's speed bound comes from the same frames
(:class:`fleet.control.target_speed.TargetSpeeds`, by target id).

:func:`check_stream` replays an agent's commands in the order they arrived (its stale zeros,
``frame_seq`` -1, included, which say when it went stale) and lists every command that is not
the step's, bit for bit: the agent and the model run the same code on the same floats.
:func:`check_answers` does the same from the commands by frame alone (a recording, the
monitor's series), where when the agent went stale is not known. tests/robot_agent/
test_agent_model.py holds the model to the controller itself.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Mapping
from typing import NamedTuple

from fleet.config.bind import robot_params, team_step
from fleet.config.schema import Team
from fleet.control.agent import AgentStep, first_frame_slots
from fleet.control.occlusion import LastSeen
from fleet.control.pid import PidState
from fleet.control.standoff import Progress
from fleet.control.target_speed import TargetSpeeds
from fleet.wire.messages import Command, Frame
from robot_agent.controller import STALE_PERIODS, STAMP_JUMP

_NAN3 = (math.nan, math.nan, math.nan)


class Expected(NamedTuple):
    v: float
    w: float
    ok: bool  # False: the frame cannot drive this robot, so the command is zero
    a_rot: float  # NaN when not ok
    pid: PidState  # the state after this frame
    step: AgentStep | None = None  # the step that ran (built at this frame, or before)
    slots: tuple[int, ...] | None = None  # its formation slots (None: the list order)
    seen: LastSeen | None = None  # where each robot was last seen, after this frame
    speeds: TargetSpeeds | None = None  # the targets' histories, after this frame
    progress: Progress | None = None  # the stand-off rule's state after this frame


class AgentModel:
    """Robot ``robot`` of ``team``, frame by frame."""

    def __init__(self, team: Team, robot: str) -> None:
        self.team = team
        self.ids = list(team.ids)
        self.index = self.ids.index(robot)
        self.robot = robot
        self.order = team.control.order
        self.radii = dict(team.target_radii)
        self.radius = team.safety.target_radius
        self.slots: tuple[int, ...] | None = None
        # order = "angular": built at the first frame with every robot (see compute)
        self.step: AgentStep | None = (
            team_step(team, self.index, None) if self.order == "listed" else None
        )
        self.window = STALE_PERIODS / team.rate  # s of frame time
        self.pid = PidState()
        self.progress: Progress | None = None  # the stand-off rule's, carried with the PID's
        self.restart = False
        self.stale = False
        self.last_stamp = 0.0
        # Where each robot was last seen: the occluded ones are the step's ghosts.
        self.seen = LastSeen(
            [p.v_max for p in robot_params(team)],
            [r.spec.body_radius for r in team.robots],
        )
        self.speeds = TargetSpeeds(team.safety.target_speed_max)

    def restarts_after(self, frame: Frame) -> bool:
        """Whether the PID starts over at ``frame`` if the agent was stale before it."""
        return not 0.0 < frame.stamp - self.last_stamp <= self.window

    def compute(self, frame: Frame, *, stale: bool) -> Expected:
        """The command for ``frame`` (``stale``: the agent went stale before it); no state
        changes, see :meth:`take`."""
        gap = frame.stamp - self.last_stamp
        jumped = gap < 0.0 or gap > STAMP_JUMP  # the source's clock jumped: a restart, live too
        restart = self.restart or jumped or (stale and self.restarts_after(frame))
        robots: list[tuple[float, float, float]] = [_NAN3] * len(self.ids)
        present = [False] * len(self.ids)
        own_seen = False
        targets: list[tuple[float, float, float]] = []
        target_ids: list[str] = []
        ids_seen: set[str] = set()
        for b in frame.bodies:
            if b.id in ids_seen:  # a repeated id: the frame cannot be used
                return Expected(0.0, 0.0, False, math.nan, PidState())
            ids_seen.add(b.id)
            if b.kind == "target":
                if b.valid:
                    targets.append((b.x, b.y, self.radii.get(b.id, self.radius)))
                    target_ids.append(b.id)
                continue
            if b.id not in self.ids:
                continue
            own_seen = own_seen or b.id == self.robot
            if b.valid:
                k = self.ids.index(b.id)
                robots[k], present[k] = (b.x, b.y, b.yaw), True
        zero = Expected(0.0, 0.0, False, math.nan, PidState())
        if not (own_seen and present[self.index] and targets):
            return zero
        mask = None if all(present) else tuple(present)
        seen = copy.deepcopy(self.seen)  # compute changes nothing: take() keeps it
        ghosts = seen.update(frame.stamp, robots, mask)
        speeds = copy.deepcopy(self.speeds)
        bounds = speeds.update(frame.stamp, targets, target_ids)
        zero = zero._replace(seen=seen, speeds=speeds)
        active = None
        if frame.active is not None:  # ids of the formation; unknown ones ignored
            named = set(frame.active)
            active = tuple(ident in named for ident in self.ids)
            if not active[self.index]:
                return zero  # "inactive": zero, and the PID starts over
            if all(active):
                active = None
        step, slots = self.step, self.slots
        if step is None:  # order = "angular", no frame with every robot yet
            if not all(present):
                return zero
            slots = first_frame_slots(self.order, robots, targets)
            step = team_step(self.team, self.index, slots)
        pid, progress = (PidState(), None) if restart else (self.pid, self.progress)
        result, state = step(
            pid,
            frame.stamp,
            robots,
            targets,
            mask,
            active,
            ghosts=ghosts,
            target_speeds=bounds,
            progress=progress,
        )
        return Expected(
            float(result.v),
            float(result.w),
            True,
            float(result.a_rot),
            state,
            step,
            slots,
            seen,
            speeds,
            result.progress,
        )

    def take(self, frame: Frame, expected: Expected) -> None:
        """Move on past ``frame``, whose command was ``expected``."""
        self.last_stamp = frame.stamp
        self.stale = False
        if expected.seen is not None:
            self.seen = expected.seen
        if expected.speeds is not None:
            self.speeds = expected.speeds
        if expected.ok:
            self.pid, self.restart = expected.pid, False
            self.progress = expected.progress
            self.step, self.slots = expected.step, expected.slots
        else:
            self.restart = True

    def answer(self, frame: Frame) -> Expected:
        expected = self.compute(frame, stale=self.stale)
        self.take(frame, expected)
        return expected


def check_stream(
    team: Team, robot: str, frames: Mapping[int, Frame], commands: Iterable[Command]
) -> tuple[int, list[str]]:
    """(frame commands checked, what differs) for ``robot``'s ``commands`` in arrival order."""
    model = AgentModel(team, robot)
    checked, wrong = 0, []
    for c in commands:
        if c.frame_seq < 0:  # a stale zero (or the last, stopping, one)
            model.stale = True
            continue
        frame = frames[c.frame_seq]
        candidates = [model.compute(frame, stale=model.stale)]
        if not model.stale and model.restarts_after(frame):
            # Frames skipped beyond the stale window: an agent the machine held off the CPU for
            # longer than the window went stale by the wall clock without a stale tick (so with
            # no stale zero sent), and restarted its PID. Commands cannot tell; both are right.
            candidates.append(model.compute(frame, stale=True))
        expected = next((e for e in candidates if (c.v, c.w) == (e.v, e.w)), candidates[0])
        model.take(frame, expected)
        checked += 1
        if (c.v, c.w) != (expected.v, expected.w):
            options = " or ".join(f"({e.v!r}, {e.w!r})" for e in candidates)
            wrong.append(
                f"{robot} frame {c.frame_seq}: sent ({c.v!r}, {c.w!r}), the step gives {options}"
            )
    return checked, wrong


def check_answers(
    team: Team,
    robot: str,
    frames: Mapping[int, Frame],
    answers: Mapping[int, tuple[float, float]],
) -> tuple[int, int, list[str]]:
    """(checked, ambiguous, what differs) for ``robot``'s commands by frame seq, when only
    the answers are known, not when the agent went stale (a recording, the monitor's series).

    Where the agent skipped frames so that the next one is beyond the stale window, whether
    it went stale meanwhile (and so restarted its PID) cannot be told: both are computed and
    the command must be one of them (counted in ``ambiguous``)."""
    model = AgentModel(team, robot)
    checked, ambiguous, wrong = 0, 0, []
    for seq in sorted(answers):
        frame = frames[seq]
        got = answers[seq]
        candidates = [model.compute(frame, stale=False)]
        if model.restarts_after(frame):
            restarted = model.compute(frame, stale=True)
            if restarted[:2] != candidates[0][:2]:
                candidates.append(restarted)
                ambiguous += 1
        match = next((e for e in candidates if (e.v, e.w) == got), None)
        checked += 1
        if match is None:
            match = candidates[0]
            options = " or ".join(f"({e.v!r}, {e.w!r})" for e in candidates)
            wrong.append(f"{robot} frame {seq}: sent {got!r}, the step gives {options}")
        model.take(frame, match)
    return checked, ambiguous, wrong
