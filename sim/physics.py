"""The physics world (PyBullet) and its engine: TurtleBot3 bodies, wheels and contacts.

The details are in docs/physics.md, "`sim/physics.py`".
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fleet.config.paths import TargetPaths
from fleet.config.schema import Scenario
from fleet.control.types import FloatArray
from fleet.control.unicycle import Pose
from sim.engine import Contact, Drive, FrameContacts, Truth, check_dt
from sim.urdf import GEOMETRIES, MOTORS, WHEEL_JOINTS, wheel_speeds, write_urdf


@contextlib.contextmanager
def _stdout_silenced() -> Iterator[None]:
    """PyBullet's C code prints its build time on import and ``argv[0]=`` on connect to file
    descriptors 1 and 2: keep them out of ``fleet eval``'s table and progress line."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(null)


with _stdout_silenced():
    import pybullet
    from pybullet_utils import bullet_client

PHYSICS_HZ = 240.0  # the default physics rate: the step is at most 1/240 s
WHEEL_FRICTION = 0.8  # rubber tyre on a hard floor (dry rubber on concrete 0.6-0.85)
CHASSIS_FRICTION = 0.3  # plastic and aluminium plates against other bodies
FLOOR_FRICTION = 1.0  # Bullet multiplies the two bodies' coefficients: the floor passes them on
TARGET_KP = 4.0  # 1/s^2, a dynamic target's tracking controller: critically damped at 2 rad/s
TARGET_KD = 4.0  # 1/s
TARGET_ACCEL = 2.5  # m/s^2, the most it accelerates (a walking person's order of magnitude)
TURTLEBOT_TARGET_MAX_RADIUS = 0.22  # m: a dynamic target up to this radius weighs a TurtleBot3
TURTLEBOT_MASS = 1.8  # kg
PERSON_MASS = 70.0  # kg
TARGET_HEIGHT = 0.5  # m, the cylinders' height (a 2-D world: tall enough to meet every body)
WALL_THICKNESS = 0.1  # m
WALL_HEIGHT = 0.3  # m
SOLVER_ITERATIONS = 10  # Bullet's default is 50: half the cost, figures in docs/physics.md
HOLD_GAIN = 10.0  # 1/s: a standing wheel's speed target per rad it is off its held angle
# Collision groups: the floor meets only the wheels and casters, which meet nothing else; every
# other body (chassis, targets, walls, obstacles) meets the others but not the floor, except a
# dynamic target, which stands on it (group RESTING).
FLOOR, WHEELS, BODIES, RESTING = 1, 2, 4, 8


def substeps_for(rate: float, physics_hz: float = PHYSICS_HZ) -> int:
    """Physics steps per frame: the fewest for a step no longer than ``1 / physics_hz``."""
    if not (math.isfinite(rate) and rate > 0 and math.isfinite(physics_hz) and physics_hz > 0):
        raise ValueError(f"rate and physics_hz must be finite and > 0, got {rate}, {physics_hz}")
    return max(1, math.ceil(physics_hz / rate - 1e-9))


def _yaw(q: Sequence[float]) -> float:
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


_UPRIGHT = _quat(0.0)


def _heading(path: Sequence[tuple[float, float, float]]) -> float:
    """The direction of a path's first move, rad (0 for a path that never moves)."""
    x0, y0 = path[0][1], path[0][2]
    for _, x, y in path[1:]:
        if (x, y) != (x0, y0):
            return math.atan2(y - y0, x - x0)
    return 0.0


class PhysicsWorld:
    """A scenario's robots, targets, walls and obstacles in a PyBullet world, one frame at a
    time: :meth:`command` each robot, :meth:`step_frame`, then read :meth:`poses`,
    :meth:`target_positions` and :attr:`contacts`.

    ``gui`` opens PyBullet's window (needs a display); otherwise the engine runs headless
    (``DIRECT``). Not thread-safe.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        gui: bool = False,
        physics_hz: float = PHYSICS_HZ,
        urdf_dir: Path | None = None,
    ) -> None:
        self.scenario = scenario
        self.rate = scenario.rate
        self.substeps = substeps_for(scenario.rate, physics_hz)
        self.step_dt = 1.0 / (scenario.rate * self.substeps)
        self.robot_ids = tuple(r.id for r in scenario.robots)
        self.target_ids = tuple(t.id for t in scenario.targets)
        self.models = [r.spec for r in scenario.robots]
        self.geometries = [GEOMETRIES[r.model] for r in scenario.robots]
        self.motors = [MOTORS[r.model] for r in scenario.robots]
        self._paths = TargetPaths.of(scenario)
        self._time = 0.0
        self._step_count = 0  # frames stepped (step_frame)
        self._live_steps = 0  # physics steps made by advance
        with _stdout_silenced():
            self._client: Any = bullet_client.BulletClient(
                connection_mode=pybullet.GUI if gui else pybullet.DIRECT
            )
        c = self._client
        # The calls of every frame, bound once: BulletClient looks each name up per call.
        cid = {"physicsClientId": c._client}
        self._step_sim = functools.partial(pybullet.stepSimulation, **cid)
        self._contact_points = functools.partial(pybullet.getContactPoints, **cid)
        self._reset_pose = functools.partial(pybullet.resetBasePositionAndOrientation, **cid)
        self._base_pose = functools.partial(pybullet.getBasePositionAndOrientation, **cid)
        self._base_velocity = functools.partial(pybullet.getBaseVelocity, **cid)
        self._joint_states = functools.partial(pybullet.getJointStates, **cid)
        self._motors = functools.partial(pybullet.setJointMotorControlArray, **cid)
        self._force = functools.partial(pybullet.applyExternalForce, **cid)
        c.setGravity(0.0, 0.0, -9.81)
        c.setPhysicsEngineParameter(
            fixedTimeStep=self.step_dt, numSolverIterations=SOLVER_ITERATIONS
        )
        self._names: dict[int, tuple[str, str]] = {}  # body uid -> (kind, id)
        floor = c.createMultiBody(0.0, c.createCollisionShape(pybullet.GEOM_PLANE))
        c.changeDynamics(floor, -1, lateralFriction=FLOOR_FRICTION)
        c.setCollisionFilterGroupMask(floor, -1, FLOOR, WHEELS | RESTING)
        self._floor = floor
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if urdf_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="fleet-urdf-")
            urdf_dir = Path(self._tmp.name)
        self._robots = [self._load_robot(r.id, r.model, r.pose, urdf_dir) for r in scenario.robots]
        self._wheels = [list(self._wheel_joints(body)) for body in self._robots]
        # The base's inertial frame in its link frame, and the inverse: PyBullet gives and
        # takes a base's pose as its centre of mass's.
        self._com = [tuple(c.getDynamicsInfo(body, -1)[3:5]) for body in self._robots]
        self._inertial = [c.invertTransform(*com) for com in self._com]
        self._targets: list[int] = []
        self._dynamic: list[bool] = []
        # target index -> (its base's inertial frame in its link frame, its heading, rad)
        self._turtlebot: dict[int, tuple[Any, float]] = {}
        self._mass: list[float] = []
        radius = scenario.safety.target_radius
        start = self._paths.at(0.0).tolist()
        for t, (x, y) in zip(scenario.targets, start, strict=True):
            if t.body == "cylinder":
                self._add_target(t.id, t.radius or radius, t.physics == "dynamic", x, y)
            else:
                self._add_turtlebot_target(t.id, t.body, x, y, _heading(t.path), urdf_dir)
        if scenario.arena is not None:
            self._add_walls(scenario.arena.bounds)
        for ob in scenario.obstacles:
            self._add_cylinder(("obstacle", ob.id), ob.radius, 0.0, *ob.center)
        self._wheel_targets = [[0.0, 0.0] for _ in self._robots]
        self._hold: list[list[float] | None] = [None for _ in self._robots]  # standing angles
        self.contacts = FrameContacts()
        c.performCollisionDetection()
        self._collect(self.contacts)

    # -- building ---------------------------------------------------------------------------

    def _load_robot(
        self, rid: str, model: str, pose: tuple[float, float, float], urdf_dir: Path
    ) -> int:
        path = urdf_dir / f"turtlebot3_{model}.urdf"
        if not path.is_file():
            write_urdf(model, urdf_dir)
        c = self._client
        body = int(c.loadURDF(str(path), [pose[0], pose[1], 0.0], _quat(pose[2])))
        c.changeDynamics(body, -1, lateralFriction=CHASSIS_FRICTION)
        c.setCollisionFilterGroupMask(body, -1, BODIES, BODIES)
        for j in range(c.getNumJoints(body)):
            name = c.getJointInfo(body, j)[1].decode()
            friction = WHEEL_FRICTION if name in WHEEL_JOINTS else 0.0  # casters roll freely
            c.changeDynamics(body, j, lateralFriction=friction, rollingFriction=0.0)
            c.setCollisionFilterGroupMask(body, j, WHEELS, FLOOR)
        self._names[body] = ("robot", rid)
        return body

    def _wheel_joints(self, body: int) -> tuple[int, int]:
        c = self._client
        index = {c.getJointInfo(body, j)[1].decode(): j for j in range(c.getNumJoints(body))}
        return (index[WHEEL_JOINTS[0]], index[WHEEL_JOINTS[1]])

    def _add_cylinder(
        self, name: tuple[str, str], radius: float, mass: float, x: float, y: float
    ) -> int:
        c = self._client
        shape = c.createCollisionShape(pybullet.GEOM_CYLINDER, radius=radius, height=TARGET_HEIGHT)
        visual = c.createVisualShape(
            pybullet.GEOM_CYLINDER,
            radius=radius,
            length=TARGET_HEIGHT,
            rgbaColor=[0.5, 0.5, 0.5, 1],
        )
        body = int(c.createMultiBody(mass, shape, visual, [x, y, TARGET_HEIGHT / 2]))
        c.setCollisionFilterGroupMask(body, -1, BODIES, BODIES)
        self._names[body] = name
        return body

    def _add_turtlebot_target(
        self, tid: str, model: str, x: float, y: float, heading: float, d: Path
    ) -> None:
        """A TurtleBot3 body as a kinematic target: its base fixed (mass 0) and placed on the
        path every step, heading along it; its wheels meet nothing."""
        c = self._client
        path = d / f"turtlebot3_{model}.urdf"
        if not path.is_file():
            write_urdf(model, d)
        body = int(c.loadURDF(str(path), [x, y, 0.0], _quat(heading)))
        com = tuple(c.getDynamicsInfo(body, -1)[3:5])
        c.changeDynamics(body, -1, mass=0.0)
        c.setCollisionFilterGroupMask(body, -1, BODIES, BODIES)
        for j in range(c.getNumJoints(body)):
            c.setCollisionFilterGroupMask(body, j, 0, 0)
        self._names[body] = ("target", tid)
        self._targets.append(body)
        self._dynamic.append(False)
        self._mass.append(0.0)
        self._turtlebot[len(self._targets) - 1] = (com, heading)

    def _add_target(self, tid: str, radius: float, dynamic: bool, x: float, y: float) -> None:
        c = self._client
        mass = 0.0
        if dynamic:
            mass = TURTLEBOT_MASS if radius <= TURTLEBOT_TARGET_MAX_RADIUS else PERSON_MASS
        body = self._add_cylinder(("target", tid), radius, mass, x, y)
        if dynamic:
            # Frictionless on the floor (its controller walks it), and it does not tip over.
            izz = mass * radius * radius / 2
            c.changeDynamics(body, -1, lateralFriction=0.0, localInertiaDiagonal=[1e6, 1e6, izz])
            c.setCollisionFilterGroupMask(body, -1, BODIES | RESTING, BODIES | FLOOR)
        self._targets.append(body)
        self._dynamic.append(dynamic)
        self._mass.append(mass)

    def _add_walls(self, bounds: tuple[float, float, float, float]) -> None:
        x0, x1, y0, y1 = bounds
        t, h = WALL_THICKNESS, WALL_HEIGHT
        cx, cy, lx, ly = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0 + 2 * t, y1 - y0 + 2 * t
        walls = [
            ((cx, y0 - t / 2), (lx, t)),
            ((cx, y1 + t / 2), (lx, t)),
            ((x0 - t / 2, cy), (t, ly)),
            ((x1 + t / 2, cy), (t, ly)),
        ]
        c = self._client
        for (x, y), (sx, sy) in walls:
            half = [sx / 2, sy / 2, h / 2]
            shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            visual = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half)
            body = int(c.createMultiBody(0.0, shape, visual, [x, y, h / 2]))
            c.setCollisionFilterGroupMask(body, -1, BODIES, BODIES)
            self._names[body] = ("wall", "arena")

    # -- running ----------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulation time, s: frames stepped / rate."""
        return self._time

    @property
    def dynamic(self) -> tuple[bool, ...]:
        """Which targets (scenario order) are dynamic bodies."""
        return tuple(self._dynamic)

    def command(self, k: int, v: float, w: float) -> None:
        """Robot ``k`` (scenario order) runs ``(v, w)`` from now on: its base's executed
        command, through the differential-drive inverse, as its wheels' target speeds."""
        self.drive(k, *self.models[k].executed(v, w))

    def drive(self, k: int, v: float, w: float) -> None:
        """Robot ``k``'s wheels run ``(v, w)`` as it is: a command its base already executed
        (:meth:`command` executes it; executing twice is not the same: 0.29 * 100 truncates to
        28)."""
        self._wheel_targets[k] = list(wheel_speeds(v, w, self.geometries[k]))

    def _set_motors(self) -> None:
        """Each wheel's target speed, with the torque its motor has at its present speed."""
        for k, body in enumerate(self._robots):
            joints = self._wheels[k]
            states = self._joint_states(body, joints)
            speeds = [state[1] for state in states]
            targets = self._wheel_targets[k]
            if targets[0] == 0.0 and targets[1] == 0.0:
                # Standing: hold the wheels' angles, as the DYNAMIXEL's velocity loop (with its
                # integral term) does; a bare zero-speed motor lets a resting base roll
                # forward up to ~1.6 mm/s on Bullet's soft caster contacts. What is left is
                # the solver's slide, up to ~1 mm/s depending on the heading (docs).
                hold = self._hold[k]
                if hold is None:
                    hold = self._hold[k] = [states[0][0], states[1][0]]
                targets = [HOLD_GAIN * (hold[j] - states[j][0]) for j in range(2)]
            else:
                self._hold[k] = None
            motor = self.motors[k]
            self._motors(
                body,
                joints,
                pybullet.VELOCITY_CONTROL,
                targetVelocities=targets,
                forces=[motor.max_torque(s) for s in speeds],
            )

    def step_frame(self) -> None:
        """Advance one frame period (``substeps`` physics steps); collect its contacts."""
        self._set_motors()
        contacts = FrameContacts()
        t0, t1 = self._time, (self._step_count + 1) / self.rate
        # The paths are straight between knots: a frame's positions are a blend of its ends'
        # (exact but for a knot inside the frame, where the blend cuts its corner by < 1 mm).
        a, b = self._paths.at(t0), self._paths.at(t1)
        velocity = (b - a) * self.rate
        for n in range(1, self.substeps + 1):
            f = n / self.substeps
            self._drive_targets((1.0 - f) * a + f * b, velocity)
            self._step_sim()
            self._collect(contacts)
        self._step_count += 1
        self._time = t1
        self.contacts = contacts

    def advance_to(self, end: float) -> FrameContacts:
        """Run whole physics steps up to simulation time ``end`` (each step whose end is at
        most half a step past it), for a caller whose steps are not the engine's (the live
        sim: 4 steps of 5 ms a frame against the engine's 5 of 4 ms); the contacts of those
        steps. :attr:`time` is then the engine's own clock, within half a step of ``end``."""
        self._set_motors()
        contacts = FrameContacts()
        while self._time + self.step_dt / 2 <= end:
            t = (self._live_steps + 1) * self.step_dt
            a = self._paths.at(t)
            velocity = (self._paths.at(t + self.step_dt) - a) / self.step_dt
            self._drive_targets(a, velocity)
            self._step_sim()
            self._collect(contacts)
            self._live_steps += 1
            self._time = t
        return contacts

    def _drive_targets(self, ref: FloatArray, vel: FloatArray) -> None:
        """Kinematic targets to ``ref`` (their path positions at the end of the coming step);
        dynamic ones get their tracking force towards it and their path's ``vel``."""
        for k, body in enumerate(self._targets):
            x, y = float(ref[k, 0]), float(ref[k, 1])
            if k in self._turtlebot:
                com, heading = self._turtlebot[k]
                vx, vy = float(vel[k, 0]), float(vel[k, 1])
                if math.hypot(vx, vy) > 1e-6:  # standing: the heading it had
                    heading = math.atan2(vy, vx)
                    self._turtlebot[k] = (com, heading)
                self._reset_pose(
                    body, *pybullet.multiplyTransforms([x, y, 0.0], _quat(heading), *com)
                )
                continue
            if not self._dynamic[k]:
                self._reset_pose(body, [x, y, TARGET_HEIGHT / 2], _UPRIGHT)
                continue
            (px, py, _), _ = self._base_pose(body)
            (vx, vy, _), _ = self._base_velocity(body)
            ax = TARGET_KP * (x - px) + TARGET_KD * (float(vel[k, 0]) - vx)
            ay = TARGET_KP * (y - py) + TARGET_KD * (float(vel[k, 1]) - vy)
            norm = math.hypot(ax, ay)
            if norm > TARGET_ACCEL:
                ax, ay = ax * TARGET_ACCEL / norm, ay * TARGET_ACCEL / norm
            m = self._mass[k]
            at = [px, py, TARGET_HEIGHT / 2]
            self._force(body, -1, [m * ax, m * ay, 0.0], at, pybullet.WORLD_FRAME)

    def _collect(self, into: FrameContacts) -> None:
        names = self._names
        for point in self._contact_points():
            if point[8] > 0.0:  # contactDistance: only touching or overlapping bodies
                continue
            a, b = names.get(point[1]), names.get(point[2])
            if a is None or b is None:
                continue  # the floor
            if a[0] != "robot" and b[0] == "robot":
                a, b = b, a
                xy = point[6]
            else:
                xy = point[5]
            if a[0] != "robot" or a[1] == b[1]:
                continue
            into.points.append(Contact(f"robot-{b[0]}", a[1], b[1], float(xy[0]), float(xy[1])))

    def poses(self) -> FloatArray:
        """Every robot's pose ``(x, y, yaw)`` (scenario order), (n_r, 3): its base frame, on
        the floor below the middle of the wheel axle."""
        out = np.empty((len(self._robots), 3))
        for k, body in enumerate(self._robots):
            pos, orn = self._base_pose(body)
            frame_pos, frame_orn = pybullet.multiplyTransforms(pos, orn, *self._inertial[k])
            out[k] = (frame_pos[0], frame_pos[1], _yaw(frame_orn))
        return out

    def target_positions(self) -> FloatArray:
        """Every target's position (scenario order), (n_t, 2): kinematic ones exactly on their
        path at :attr:`time`, dynamic ones where the engine has them."""
        out = np.array(self._paths.at(self._time), dtype=np.float64)
        for k, body in enumerate(self._targets):
            if self._dynamic[k]:
                (x, y, _), _ = self._base_pose(body)
                out[k] = (x, y)
        return out

    def push(self, k: int, x: float, y: float, yaw: float) -> None:
        """Put robot ``k`` at ``(x, y, yaw)`` at rest (tests, and a live restart)."""
        c = self._client
        body = self._robots[k]
        pos, orn = c.multiplyTransforms([x, y, 0.0], _quat(yaw), *self._com[k])
        c.resetBasePositionAndOrientation(body, pos, orn)
        c.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def close(self) -> None:
        """Disconnect from the engine and remove the URDF files it wrote."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> PhysicsWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PybulletEngine:
    """A :class:`PhysicsWorld` behind the engine interface (:class:`sim.engine.Engine`):
    robots by id, each step's drives to their wheels (already executed by their bases).

    ``lockstep`` (``fleet eval``): every step is one frame period, run as the frame's
    ``substeps`` physics steps with the targets blended along the frame
    (:meth:`PhysicsWorld.step_frame`). Otherwise (``fleet-sim``, 4 steps of 5 ms a frame)
    each step runs whole physics steps to this engine's clock (:meth:`PhysicsWorld.advance_to`):
    the sim's steps are not the engine's. The robots are at their scenario poses until the
    first step."""

    name = "pybullet"
    collides = True

    def __init__(self, scenario: Scenario, *, lockstep: bool = False, gui: bool = False) -> None:
        self.physics = PhysicsWorld(scenario, gui=gui)
        self.robot_ids = self.physics.robot_ids
        self._lockstep = lockstep
        self._frame = 1.0 / scenario.rate  # s, the one dt of a lockstep engine
        self._paths = TargetPaths.of(scenario)
        self._poses = {r.id: Pose(*r.pose) for r in scenario.robots}
        self._contacts = self.physics.contacts  # the collision detection at t = 0
        self._time = 0.0

    @property
    def time(self) -> float:
        """Simulation time, s: the sum of the steps' dt (the engine's own clock is
        :attr:`PhysicsWorld.time`, within half a physics step of it)."""
        return self._time

    def step(self, commands: Mapping[str, Drive], dt: float) -> Truth:
        check_dt(dt)
        if self._lockstep and dt != self._frame:
            raise ValueError(
                f"a lockstep pybullet engine steps 1/rate = {self._frame!r} s, got {dt!r}"
            )
        for k, robot in enumerate(self.robot_ids):
            drive = commands.get(robot)
            self.physics.drive(k, *((drive.v, drive.w) if drive is not None else (0.0, 0.0)))
        if self._lockstep:
            self.physics.step_frame()
            self._contacts = self.physics.contacts
        else:  # on this engine's clock, not the physics world's
            self._contacts = self.physics.advance_to(self._time + dt)
        poses = self.physics.poses().tolist()
        self._poses = {
            robot: Pose(*pose) for robot, pose in zip(self.robot_ids, poses, strict=True)
        }
        self._time = self._time + dt
        return self.truth()

    def truth(self, t: float | None = None) -> Truth:
        """Kinematic targets on their paths at ``t`` (default: now), dynamic ones where the
        engine has them."""
        xy = self._paths.at(self._time if t is None else t)
        if any(self.physics.dynamic):
            engine = self.physics.target_positions()
            for j, dynamic in enumerate(self.physics.dynamic):
                if dynamic:
                    xy[j] = engine[j]
        at = self._time if t is None else t
        return Truth(at, dict(self._poses), self._paths.ids, xy, self._contacts)

    def close(self) -> None:
        self.physics.close()
