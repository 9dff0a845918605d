"""The simulator's world, pure: robots' poses under held commands, targets on their paths.

Time here is simulation time only; the process decides how fast it runs against the wall clock. Each
robot holds its newest command (zero-order hold) and is integrated exactly with
:func:`fleet.control.unicycle.integrate`, in one piece from the pose where it began to run that
command: however many steps a frame takes, a command received at a frame gives the pose of
one integration over the frame period, the lockstep evaluator's, to the last bit (a pose
rounded at every step would differ by ~1e-16, and the base's truncation to 0.01 can turn that
into a different executed command later). :func:`applied_command` is the one place a received
command becomes motion: the command timeout, then the robot model's base
(:meth:`~fleet.control.robots.RobotModel.executed`: TurtleBot3's truncation to 0.01 m/s and 0.01
rad/s and its per-model limits, burger 0.22 m/s and 2.84 rad/s, waffle and waffle_pi 0.26 m/s and
1.82 rad/s), exactly as :func:`lab.eval.evaluate.evaluate` applies it in lockstep.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from fleet.config.paths import TargetPaths
from fleet.config.schema import Scenario
from fleet.control.robots import RobotModel
from fleet.control.unicycle import Pose, integrate
from fleet.wire.messages import Body

DEFAULT_CMD_TIMEOUT = 0.5  # s of simulation time a command is held before the robot stops


class Held(NamedTuple):
    """A robot's newest command and the simulation time it arrived."""

    v: float  # m/s
    w: float  # rad/s
    received: float  # s, simulation time


def applied_command(
    held: Held | None, now: float, model: RobotModel, cmd_timeout: float
) -> tuple[float, float]:
    """The ``(v, w)`` a robot executes from simulation time ``now`` on.

    Nothing received, or the newest command older than ``cmd_timeout``: stand still.
    Otherwise what the robot's base runs for the command (resolution, then limits).
    """
    if held is None or now - held.received > cmd_timeout:
        return (0.0, 0.0)
    return model.executed(held.v, held.w)


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")


class SimWorld:
    """Robot poses, their held commands, and the targets' paths, at one simulation time.

    Not thread-safe: a process that feeds commands from another thread holds a lock around
    :meth:`command`, :meth:`step` and :meth:`bodies`.
    """

    def __init__(
        self,
        robots: Sequence[tuple[str, Pose, RobotModel]],
        paths: TargetPaths,
        cmd_timeout: float = DEFAULT_CMD_TIMEOUT,
    ) -> None:
        _check_positive("cmd_timeout", cmd_timeout)
        ids = [robot for robot, _, _ in robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be unique, got {ids}")
        self.robot_ids: tuple[str, ...] = tuple(ids)
        self.models: dict[str, RobotModel] = {robot: model for robot, _, model in robots}
        self.cmd_timeout = cmd_timeout
        self.timeouts = 0  # how many times a robot was stopped because its command went stale
        self._poses: dict[str, Pose] = {robot: Pose(*pose) for robot, pose, _ in robots}
        self._held: dict[str, Held] = {}
        # robot -> (pose where its current run began, its executed v, w, step dt, steps so far)
        self._runs: dict[str, tuple[Pose, float, float, float, int]] = {}
        self._paths = paths
        self._time = 0.0

    @classmethod
    def from_scenario(cls, s: Scenario, cmd_timeout: float = DEFAULT_CMD_TIMEOUT) -> SimWorld:
        """The world at t = 0: robots at their initial poses, nothing commanded yet."""
        return cls(
            [(r.id, Pose(*r.pose), r.spec) for r in s.robots], TargetPaths.of(s), cmd_timeout
        )

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return self._time

    def pose(self, robot: str) -> Pose:
        return self._poses[robot]

    def held(self, robot: str) -> Held | None:
        """The command ``robot`` holds, or None (never commanded, or stopped by the timeout)."""
        return self._held.get(robot)

    def command(self, robot: str, v: float, w: float) -> bool:
        """Hold ``(v, w)`` for ``robot`` from now on; False (and ignored) for an unknown id."""
        if robot not in self._poses:
            return False
        self._held[robot] = Held(v, w, self._time)
        self._runs.pop(robot, None)  # the next step starts a run from the pose it has then
        return True

    def refresh(self, robot: str) -> bool:
        """``robot`` got the command it holds once more (a guard's heartbeat): hold it from now
        on, in the same run, so the integration goes on in one piece; False when it holds
        none (never commanded, or stopped by the timeout: :meth:`command` it then)."""
        held = self._held.get(robot)
        if held is None:
            return False
        self._held[robot] = held._replace(received=self._time)
        return True

    def _live(self, robot: str, now: float) -> Held | None:
        """The command ``robot`` holds at ``now``; one older than ``cmd_timeout`` is dropped
        (and counted in ``timeouts``): the robot stops."""
        held = self._held.get(robot)
        if held is not None and now - held.received > self.cmd_timeout:
            del self._held[robot]
            self.timeouts += 1
            held = None
        return held

    def step(self, dt: float) -> None:
        """Advance ``dt`` s: every robot moves under the command it holds at the start."""
        _check_positive("dt", dt)
        now = self._time
        for robot, pose in self._poses.items():
            v, w = applied_command(
                self._live(robot, now), now, self.models[robot], self.cmd_timeout
            )
            if v == 0.0 and w == 0.0:
                self._runs.pop(robot, None)
                continue
            run = self._runs.get(robot)
            if run is None or run[1:4] != (v, w, dt):
                run = (pose, v, w, dt, 0)
            start, n = run[0], run[4] + 1
            # n * dt: exact for n a power of two (the default 4 substeps per frame)
            self._poses[robot] = integrate(start, v, w, n * dt)
            self._runs[robot] = (start, v, w, dt, n)
        self._time = now + dt

    def targets(self, t: float | None = None) -> list[tuple[str, float, float]]:
        """``(id, x, y)`` of every target at ``t`` (default: now), in scenario order."""
        xy: list[list[float]] = self._paths.at(self._time if t is None else t).tolist()
        return [(tid, x, y) for tid, (x, y) in zip(self._paths.ids, xy, strict=True)]

    def bodies(self, t: float | None = None) -> list[Body]:
        """Robots (in scenario order) at their current poses, then targets at ``t``."""
        robots = [
            Body(id=robot, kind="robot", x=p.x, y=p.y, yaw=p.theta, valid=True)
            for robot, p in self._poses.items()
        ]
        targets = [
            Body(id=tid, kind="target", x=x, y=y, yaw=0.0, valid=True)
            for tid, x, y in self.targets(t)
        ]
        return robots + targets
