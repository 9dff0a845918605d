"""The world a simulation drives: the held-command rules over an engine chosen by name.

Each robot holds its newest command (zero-order hold); :func:`applied_command` is the one place
a received command becomes motion: the command timeout, then the robot model's base
(:meth:`~fleet.control.robots.RobotModel.executed`: TurtleBot3's truncation to 0.01 m/s and
0.01 rad/s and its per-model limits). ``fleet-sim`` (sim/process.py) and ``fleet eval``
(lab/eval/evaluate.py) both drive a :class:`SimWorld`; time here is simulation time only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

from fleet.config.schema import Scenario
from fleet.control.robots import RobotModel
from fleet.control.unicycle import Pose
from fleet.wire.messages import Body
from sim.engine import ENGINES, Drive, Engine, NoneEngine, Truth, check_dt
from sim.kinematics import KinematicEngine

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


def open_engine(
    name: str, scenario: Scenario, *, lockstep: bool = False, gui: bool = False
) -> Engine:
    """The engine ``name`` (one of :data:`~sim.engine.ENGINES`) with ``scenario``'s bodies at
    t = 0. ``lockstep``: every step will be one frame period (``fleet eval``; the pybullet
    engine then runs each frame as its own physics steps); ``gui``: PyBullet's window."""
    if name == "kinematic":
        return KinematicEngine.from_scenario(scenario)
    if name == "pybullet":
        from sim.physics import PybulletEngine  # pybullet only when asked for

        return PybulletEngine(scenario, lockstep=lockstep, gui=gui)
    if name == "none":
        return NoneEngine.from_scenario(scenario)
    raise ValueError(f"engine must be one of {ENGINES}, got {name!r}")


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")


class SimWorld:
    """The robots' held commands over an :class:`~sim.engine.Engine`, at one simulation time.

    Not thread-safe: a process that feeds commands from another thread holds a lock around
    :meth:`command`, :meth:`refresh`, :meth:`step` and :meth:`bodies`.
    """

    def __init__(
        self,
        engine: Engine,
        models: Mapping[str, RobotModel],
        cmd_timeout: float = DEFAULT_CMD_TIMEOUT,
    ) -> None:
        _check_positive("cmd_timeout", cmd_timeout)
        if set(models) != set(engine.robot_ids):
            raise ValueError(f"models for {sorted(models)}, the engine has {engine.robot_ids}")
        self.engine = engine
        self.robot_ids = engine.robot_ids
        self.models = dict(models)
        self.cmd_timeout = cmd_timeout
        self.timeouts = 0  # how many times a robot was stopped because its command went stale
        self.physical_steps = 0  # steps with a robot-robot or robot-target engine contact
        self.scene_steps = 0  # steps with a robot-wall or robot-obstacle engine contact
        self._held: dict[str, Held] = {}
        self._since: dict[str, float] = {}  # robot -> when it began to run the held command
        self._drives: dict[str, tuple[Held, Drive]] = {}  # robot -> its held command's drive
        self._truth = engine.truth()

    @classmethod
    def from_scenario(
        cls,
        s: Scenario,
        cmd_timeout: float = DEFAULT_CMD_TIMEOUT,
        *,
        engine: str = "kinematic",
        lockstep: bool = False,
        gui: bool = False,
    ) -> SimWorld:
        """The world at t = 0 in the engine named ``engine`` (:func:`open_engine`): robots at
        their initial poses, nothing commanded yet."""
        ids = [r.id for r in s.robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be unique, got {ids}")
        _check_positive("cmd_timeout", cmd_timeout)
        opened = open_engine(engine, s, lockstep=lockstep, gui=gui)
        return cls(opened, {r.id: r.spec for r in s.robots}, cmd_timeout)

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return self.engine.time

    def pose(self, robot: str) -> Pose:
        """``robot``'s pose after the last step."""
        return self._truth.robots[robot]

    def held(self, robot: str) -> Held | None:
        """The command ``robot`` holds, or None (never commanded, or stopped by the timeout)."""
        return self._held.get(robot)

    def command(self, robot: str, v: float, w: float) -> bool:
        """Hold ``(v, w)`` for ``robot`` from now on; False (and ignored) for an unknown id."""
        if robot not in self.models:
            return False
        now = self.engine.time
        self._held[robot] = Held(v, w, now)
        self._since[robot] = now  # the next step starts a run from the pose it has then
        return True

    def refresh(self, robot: str) -> bool:
        """``robot`` got the command it holds once more (a guard's heartbeat): hold it from now
        on, in the same run, so the integration goes on in one piece; False when it holds
        none (never commanded, or stopped by the timeout: :meth:`command` it then)."""
        held = self._held.get(robot)
        if held is None:
            return False
        self._held[robot] = held._replace(received=self.engine.time)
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

    def step(self, dt: float) -> Truth:
        """Advance ``dt`` s: every robot runs the command it holds at the start (its base's
        executed command); one that holds none stands still. The truth after the step."""
        check_dt(dt)
        now = self.engine.time
        drives: dict[str, Drive] = {}
        for robot, model in self.models.items():
            held = self._live(robot, now)
            if held is None:
                continue
            known = self._drives.get(robot)
            if known is None or known[0] is not held:  # what the base runs changes only
                # with the held command (applied_command's timeout is _live's, above)
                known = (
                    held,
                    Drive(*applied_command(held, now, model, self.cmd_timeout), self._since[robot]),
                )
                self._drives[robot] = known
            drives[robot] = known[1]
        truth = self._truth = self.engine.step(drives, dt)
        if truth.contacts is not None:
            self.physical_steps += truth.contacts.physical
            self.scene_steps += truth.contacts.scene
        return truth

    def truth(self, t: float | None = None) -> Truth:
        """The engine's truth now, its targets at ``t`` (default: now)."""
        return self.engine.truth(t)

    def bodies(self, t: float | None = None) -> list[Body]:
        """Robots (in scenario order) at their current poses, then targets at ``t``."""
        return self.engine.truth(t).bodies()

    def close(self) -> None:
        """Close the engine."""
        self.engine.close()
