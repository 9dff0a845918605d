"""The one interface every world's engine has: ``step(commands, dt) -> Truth``, bodies by id.

An engine moves bodies and nothing else: which command a robot runs (the hold, the command
timeout, its base's resolution and limits) is decided once, by :class:`sim.world.SimWorld`,
which drives an engine for ``fleet-sim`` and ``fleet eval`` alike. The engines, by name
(:data:`ENGINES`): ``kinematic`` (:mod:`sim.kinematics`), ``pybullet`` (:mod:`sim.physics`)
and ``none`` (:class:`NoneEngine`, for tests). docs/physics.md describes them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, Protocol, TypeVar

import numpy as np

from fleet.config.paths import TargetPaths
from fleet.config.schema import Scenario
from fleet.control.types import FloatArray
from fleet.control.unicycle import Pose
from fleet.wire.messages import Body

EngineName = Literal["kinematic", "pybullet", "none"]
ENGINES: tuple[EngineName, ...] = ("kinematic", "pybullet", "none")
"""Every engine :func:`sim.world.open_engine` opens by name (the CLIs offer the first two)."""


class Drive(NamedTuple):
    """What a robot's base runs over a step: the command its base executes, and the
    simulation time it began to run that command (a renewed hold keeps it)."""

    v: float  # m/s, executed (the base's resolution and limits applied)
    w: float  # rad/s, executed
    since: float  # s, simulation time the robot began to run this command


class Contact(NamedTuple):
    """One engine contact point between two bodies of interest, at one physics step."""

    kind: str  # "robot-robot", "robot-target", "robot-wall", "robot-obstacle"
    a: str  # id of the first body (a robot)
    b: str  # id of the other (a robot, target, obstacle, or "arena")
    x: float  # m, the point on the first body
    y: float


@dataclass
class FrameContacts:
    """The contacts of one step's physics steps: which kinds happened, and the points."""

    points: list[Contact] = field(default_factory=list)

    def has(self, kind: str) -> bool:
        return any(c.kind == kind for c in self.points)

    @property
    def physical(self) -> bool:
        """A contact between two robots or between a robot and a target."""
        return any(c.kind in ("robot-robot", "robot-target") for c in self.points)

    @property
    def scene(self) -> bool:
        """A contact between a robot and a wall or an obstacle."""
        return any(c.kind in ("robot-wall", "robot-obstacle") for c in self.points)

    def xy(self) -> FloatArray:
        """The points' positions, (n, 2), m."""
        return np.array([(c.x, c.y) for c in self.points], dtype=np.float64).reshape(-1, 2)


@dataclass(frozen=True)
class Truth:
    """The world at one time, as the engine has it: what ``sim/truth`` publishes."""

    time: float  # s, simulation time of the targets' positions
    robots: Mapping[str, Pose]  # by id, in scenario order: x, y in m, theta in rad
    target_ids: tuple[str, ...]  # scenario order
    target_xy: FloatArray  # (n_t, 2), m, the targets' positions in that order
    contacts: FrameContacts | None = None  # the last step's, for an engine that collides

    @property
    def targets(self) -> dict[str, tuple[float, float]]:
        """Each target's position by id, m."""
        xy: list[list[float]] = self.target_xy.tolist()
        return {tid: (x, y) for tid, (x, y) in zip(self.target_ids, xy, strict=True)}

    def poses(self) -> FloatArray:
        """The robots' poses, (n_r, 3), in scenario order."""
        return np.array(list(self.robots.values()), dtype=np.float64).reshape(-1, 3)

    def bodies(self) -> list[Body]:
        """Robots (in scenario order), then targets, as a frame carries them."""
        robots = [
            Body(id=robot, kind="robot", x=p.x, y=p.y, yaw=p.theta, valid=True)
            for robot, p in self.robots.items()
        ]
        xy: list[list[float]] = self.target_xy.tolist()
        targets = [
            Body(id=tid, kind="target", x=x, y=y, yaw=0.0, valid=True)
            for tid, (x, y) in zip(self.target_ids, xy, strict=True)
        ]
        return robots + targets


class Engine(Protocol):
    """A world's engine: it moves the scenario's bodies under the commands it is given.

    ``commands`` maps a robot id to the :class:`Drive` it runs over the step; a robot not in it
    stands still (nothing to run: never commanded, or stopped by the timeout). An id the
    engine does not have is ignored. The engine's :attr:`time` is the sum of the ``dt`` it was
    stepped by, from 0.
    """

    name: str  # one of ENGINES
    collides: bool  # whether its truths carry contacts (Truth.contacts is not None)
    robot_ids: tuple[str, ...]  # scenario order

    @property
    def time(self) -> float:
        """Simulation time, s."""
        ...

    def step(self, commands: Mapping[str, Drive], dt: float) -> Truth:
        """Advance ``dt`` s (> 0) under ``commands``; the truth at the new :attr:`time`."""
        ...

    def truth(self, t: float | None = None) -> Truth:
        """The robots where they are now; kinematic targets on their paths at ``t`` (default:
        :attr:`time`; a frame's stamp), the others where the engine has them; the contacts
        of the last step."""
        ...

    def close(self) -> None:
        """Release what the engine holds (a physics client, files); idempotent."""
        ...

    # The sensing issue ("People without markers") adds a sensor here, in this protocol:
    #     def sense(self, robot: str) -> Scan: ...
    # the robot's scan (a 2-D LiDAR's ranges) of the world as the engine has it at `time`.
    # No engine has a sensor yet, so the protocol does not declare it: nothing pretends to
    # scan. Each engine then implements it (the kinematic one by ray casting against circles,
    # the pybullet one with rayTestBatch, the none one with nothing in range).


def check_dt(dt: float) -> None:
    """A step's ``dt`` must be finite and > 0."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")


_E = TypeVar("_E", bound="PathEngine")


class PathEngine:
    """What the kinematic and the none engines share: robot poses by id that the engine keeps
    itself, targets on their paths, nothing that collides."""

    name: str  # each engine's, in ENGINES
    collides = False

    def __init__(self, robots: Sequence[tuple[str, Pose]], paths: TargetPaths) -> None:
        self.robot_ids: tuple[str, ...] = tuple(robot for robot, _ in robots)
        self._poses: dict[str, Pose] = {robot: Pose(*pose) for robot, pose in robots}
        self._paths = paths
        self._time = 0.0

    @classmethod
    def from_scenario(cls: type[_E], s: Scenario) -> _E:
        """The robots at their initial poses, at t = 0."""
        return cls([(r.id, Pose(*r.pose)) for r in s.robots], TargetPaths.of(s))

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return self._time

    def truth(self, t: float | None = None) -> Truth:
        """The robots' poses now; the targets on their paths at ``t`` (default: now)."""
        at = self._time if t is None else t
        return Truth(at, dict(self._poses), self._paths.ids, self._paths.at(at))

    def close(self) -> None:
        pass


class NoneEngine(PathEngine):
    """The trivial engine, for tests (Crazyswarm2's ``none`` backend): robots stay at their
    start poses whatever they are commanded, targets follow their paths, nothing collides.
    :attr:`last` holds the commands of the last step, as the engine was given them."""

    name = "none"

    def __init__(self, robots: Sequence[tuple[str, Pose]], paths: TargetPaths) -> None:
        super().__init__(robots, paths)
        self.last: dict[str, Drive] = {}

    def step(self, commands: Mapping[str, Drive], dt: float) -> Truth:
        check_dt(dt)
        self.last = {robot: d for robot, d in commands.items() if robot in self._poses}
        self._time = self._time + dt
        return self.truth()
