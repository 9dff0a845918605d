"""One robot's controller between frames and commands: pure apart from reading the clocks.

:class:`Controller` owns this robot's control step (fleet.control.agent, the code the lockstep
evaluator runs) and its PID state. The process hands it every new frame and asks it for a zero
command whenever the inputs are stale; every call returns the :class:`Command` to publish and the
:class:`Telemetry` that explains it. Nothing non-finite ever comes out: a step that yields a
non-finite number gives a zero command with status ``"fault"``.

The details are in docs/runtime.md, "`robot_agent/controller.py`".
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

from fleet.config.bind import body_radii, robot_params
from fleet.config.digest import team_hash
from fleet.config.schema import Team
from fleet.control.agent import (
    AgentStep,
    StepNumbers,
    first_frame_slots,
    robot_step,
    step_numbers,
)
from fleet.control.occlusion import DROP_AFTER, LastSeen
from fleet.control.pid import PidState
from fleet.control.shared import StepShare
from fleet.control.standoff import Progress
from fleet.control.target_speed import TargetSpeeds
from fleet.wire.messages import Command, Frame, Status, Telemetry
from robot_agent.frames import FrameReader, Rejected

STALE_PERIODS = 3  # a frame older than this many frame periods is stale
STAMP_JUMP = 1.0  # s of frame time: a live stream's stamps moving on by more is a clock jump


class Output(NamedTuple):
    command: Command
    telemetry: Telemetry


class Controller:
    """Frames in, commands out, for robot ``robot_id`` of ``team``.

    ``speed`` is the simulation's time factor: frames come ``team.rate * speed`` times per
    wall-clock second, so the frame period (and the staleness window) is measured in wall
    time. ``start`` is the monotonic time the agent started, from which it waits for the
    first frame. ``step`` replaces the agent step (tests); ``wall`` and ``timer`` are the clocks
    for ``sent`` and for the step's compute time. ``share``: what a host's agents compute alike
    from a frame (fleet.control.shared), shared by every Controller of the host.
    ``drop_after`` (s of frame time): how long a teammate that the frames lack stays in this
    robot's safety filter, at its last valid pose, its body grown by its v_max times the time
    since (fleet.control.occlusion).
    """

    def __init__(
        self,
        team: Team,
        robot_id: str,
        *,
        speed: float = 1.0,
        start: float = 0.0,
        step: AgentStep | None = None,
        wall: Callable[[], float] = time.time,
        timer: Callable[[], float] = time.perf_counter,
        share: StepShare | None = None,
        drop_after: float = DROP_AFTER,
    ) -> None:
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"Controller: speed must be finite and > 0, got {speed}")
        self.reader = FrameReader(
            team.ids,
            robot_id,
            target_radii=dict(team.target_radii),
            target_radius=team.safety.target_radius,
        )
        self.robot = robot_id
        self.period = 1.0 / (team.rate * speed)  # s of wall time between frames
        self.stale_after = STALE_PERIODS * self.period
        # The same window in frame time (s of mocap/sim time): a resumed stream whose stamps
        # jumped further than this lost frames, and the PID restarts.
        self.stale_frame_time = STALE_PERIODS / team.rate
        per_robot = robot_params(team)  # the team's file bound once: the step takes these
        self.params = per_robot[self.reader.index]
        self._radii = body_radii(team)
        self.last_seen = LastSeen([p.v_max for p in per_robot], self._radii, drop_after)
        # Each target's speed bound for the filter, from its last frames (the law never uses it).
        self.target_speeds = TargetSpeeds(team.safety.target_speed_max)
        self._share = share
        self.team_hash = team_hash(team)  # in every telemetry: which fleet file this agent runs
        self.slots: tuple[int, ...] | None = None  # formation slots in use (None: list order)
        # With order = "angular" the step is built at the first frame that has every robot:
        # the slots come from where the robots stand then, as in every other agent.
        self._step: AgentStep | None = step
        if step is None and self.params.order == "listed":
            self._step = self._build(None)
        self._wall = wall
        self._timer = timer
        self._pid = PidState()
        # The stand-off rule's state (fleet.control.standoff): carried with the PID state, and
        # started over with it.
        self._progress: Progress | None = None
        self._last_seq: int | None = None
        self._last_stamp = 0.0
        self._last_arrival = start
        self._restart_pid = False
        self._stale = False
        self._seq = -1
        self.frames = 0  # frames handled, usable or not
        self.stale_periods = 0  # times the inputs went stale
        self.faults = 0  # steps that failed or gave a non-finite number

    @property
    def pid(self) -> PidState:
        return self._pid

    @property
    def last_arrival(self) -> float:
        """Monotonic time the last frame was handled (the start, before any)."""
        return self._last_arrival

    def accepts(self, frame: Frame) -> bool:
        """Whether ``frame`` is newer than the last one handled.

        While stale, any frame is taken: a sequence number that went back after a gap means the
        frame source restarted, and refusing it would stop this robot for good.
        """
        return self._last_seq is None or frame.seq > self._last_seq or self._stale

    def is_stale(self, now: float) -> bool:
        """Whether the newest frame (or the start, before any) is older than the window."""
        return now - self._last_arrival > self.stale_after

    def on_frame(self, frame: Frame, now: float, dropped: int = 0) -> Output:
        """Run the step on ``frame`` (received at monotonic time ``now``). Long because it is
        the agent's per-frame path, read top to bottom: the staleness and PID restarts, the
        frame's inputs, each reason to answer zero, the step, and the command with its
        telemetry."""
        gap = frame.stamp - self._last_stamp
        # Stale also when no stale tick came (the process was stopped, SIGSTOP, and resumed):
        # the window is the wall clock's, whether or not ``on_stale`` ran in it.
        stale = self._stale or self.is_stale(now)
        if stale and not 0.0 < gap <= self.stale_frame_time:
            # Frames were really lost (a gap in frame time, not only late by the wall clock),
            # or the source restarted (time went back): the PID starts over.
            self._restart_pid = True
        elif gap < 0.0 or gap > STAMP_JUMP:  # live, but the source's clock jumped
            self._restart_pid = True
        self._last_seq = frame.seq
        self._last_stamp = frame.stamp
        self._last_arrival = now
        self._stale = False
        self.frames += 1
        inputs = self.reader.read(frame)
        if not isinstance(inputs, Rejected):
            ghosts = self.last_seen.update(frame.stamp, inputs.robots, inputs.present)
            speeds = self.target_speeds.update(frame.stamp, inputs.targets, inputs.target_ids)
        if isinstance(inputs, Rejected):
            self._restart_pid = True
            return self._zero(frame.seq, frame.stamp, inputs.status, inputs.reason, dropped)
        if inputs.active is not None and not inputs.active[self.reader.index]:
            # Out of the formation (dead guard, e-stop, lost in mocap, as the bridge sees it):
            # the others re-form without it, and it stands still as an obstacle.
            self._restart_pid = True
            reason = f"frame {frame.seq}: robot {self.robot!r} is not in the active set"
            return self._zero(frame.seq, frame.stamp, "inactive", reason, dropped)
        if self._step is None:
            if inputs.present is not None:
                self._restart_pid = True
                return self._zero(
                    frame.seq,
                    frame.stamp,
                    "missing",
                    f"frame {frame.seq} lacks a robot: the formation slots (order = angular) "
                    "come from the first frame with every robot",
                    dropped,
                )
            self._step = self._build(
                first_frame_slots(self.params.order, inputs.robots, inputs.targets)
            )
        if self._restart_pid:
            self._pid, self._progress = PidState(), None
            self._restart_pid = False
        started = self._timer()
        try:
            result, state = self._step(
                self._pid,
                frame.stamp,
                inputs.robots,
                inputs.targets,
                inputs.present,
                inputs.active,
                ghosts=ghosts,
                target_speeds=speeds,
                progress=self._progress,
            )
        except (ValueError, ArithmeticError) as err:
            return self._fault(frame, f"step failed: {err}", dropped)
        compute_us = (self._timer() - started) * 1e6
        numbers = step_numbers(result)
        bad = _non_finite(numbers, state, compute_us)
        if bad:
            return self._fault(frame, f"non-finite {', '.join(bad)}", dropped)
        self._pid, self._progress = state, result.progress
        seq, sent = self._next_seq(), self._wall()
        v, w = numbers["v"], numbers["w"]
        return Output(
            Command(seq=seq, stamp=frame.stamp, frame_seq=frame.seq, v=v, w=w, sent=sent),
            Telemetry(
                robot=self.robot,
                seq=seq,
                frame_seq=frame.seq,
                stamp=frame.stamp,
                status="ok",
                **numbers,
                compute_us=compute_us,
                dropped=dropped,
                sent=sent,
                team_hash=self.team_hash,
            ),
        )

    def _build(self, slots: tuple[int, ...] | None) -> AgentStep:
        self.slots = slots
        return robot_step(self.params, self._radii, self.reader.index, slots, self._share)

    def on_stale(self, now: float, dropped: int = 0) -> Output:
        """A zero command because no new frame came within the window (``now`` monotonic)."""
        if not self._stale:
            self._stale = True
            self.stale_periods += 1
        age = now - self._last_arrival
        if self._last_seq is None:
            reason = f"no frame yet after {age:.3f} s"
        else:
            reason = (
                f"no new frame for {age:.3f} s since frame {self._last_seq}"
                f" (stale after {self.stale_after:.3f} s)"
            )
        return self._zero(-1, self._last_stamp, "stale", reason, dropped)

    def on_estopped(self, frame: Frame, now: float, reason: str, dropped: int = 0) -> Output:
        """A zero for ``frame`` (received at ``now``) while the robot's guard holds it stopped
        (e-stopped or not armed): status ``"estopped"``, and the PID starts over."""
        self._last_seq = frame.seq
        self._last_stamp = frame.stamp
        self._last_arrival = now
        self._stale = False
        self.frames += 1
        self._pid, self._progress = PidState(), None
        self._restart_pid = True
        return self._zero(frame.seq, frame.stamp, "estopped", reason, dropped)

    def on_stop(self, dropped: int = 0) -> Output:
        """The last command of a stopping agent: zero."""
        return self._zero(-1, self._last_stamp, "stopped", "agent stopping", dropped)

    def _fault(self, frame: Frame, reason: str, dropped: int) -> Output:
        self.faults += 1
        self._restart_pid = True
        return self._zero(frame.seq, frame.stamp, "fault", f"frame {frame.seq}: {reason}", dropped)

    def _zero(
        self, frame_seq: int, stamp: float, status: Status, reason: str, dropped: int
    ) -> Output:
        seq, sent = self._next_seq(), self._wall()
        return Output(
            Command(seq=seq, stamp=stamp, frame_seq=frame_seq, v=0.0, w=0.0, sent=sent),
            Telemetry(
                robot=self.robot,
                seq=seq,
                frame_seq=frame_seq,
                stamp=stamp,
                status=status,
                reason=reason,
                dropped=dropped,
                sent=sent,
                team_hash=self.team_hash,
            ),
        )

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq


def _non_finite(numbers: StepNumbers, state: PidState, compute_us: float) -> list[str]:
    """Names of the numbers of one step that are not finite (the PID state's included).

    First one sum of them all: finite, every number is (a NaN or an infinity makes any sum
    non-finite). Only when it is not (or a value is not a number) are they named one by one;
    a sum that overflowed from finite numbers names none. This runs at every step of every
    agent: the sum costs an eighth of the naming (1.9 against 14.7 µs measured here)."""
    try:
        total = compute_us + sum(state.error) + sum(state.integral) + sum(state.derivative)
        for value in numbers.values():
            total += sum(value) if isinstance(value, tuple) else value  # type: ignore[operator]
        if math.isfinite(total):
            return []
    except TypeError:  # a value that is not a number: named below
        pass
    values: list[tuple[str, object]] = [
        *numbers.items(),
        ("pid state", (*state.error, *state.integral, *state.derivative)),
        ("compute_us", compute_us),
    ]
    return [name for name, value in values if not _finite(value)]


def _finite(value: object) -> bool:
    """Whether ``value``, a number or a tuple of them, holds finite numbers only."""
    xs = value if isinstance(value, tuple) else (value,)
    return all(isinstance(x, float | int) and math.isfinite(x) for x in xs)
