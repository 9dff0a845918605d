"""The schema of scenario and fleet files: frozen msgspec structs, validated as they are built.

A fleet file (:class:`FleetFile`, ``docs/fleet-file.md``) is the same schema without the targets
and the duration: the robots and controller settings of a live team; :class:`Team` is what a
live process needs of either. Every table derives from :class:`Table`, which sets ``frozen``,
``forbid_unknown_fields`` and ``kw_only`` once and requires every plain number to be finite;
a bound that is all a check needs is a ``msgspec.Meta`` constraint on the field, anything more
a ``__post_init__`` that raises :class:`FieldError`. :mod:`fleet.config.loader` reads files into
these structs and turns every problem into one line. See ``docs/scenarios.md`` for the format.
"""

from __future__ import annotations

import itertools
import math
import re
import sys
from collections.abc import Sequence
from typing import Annotated, Any, Literal, NamedTuple

import msgspec

from fleet.control.params import ControlParams, Method, Order, SafetyParams
from fleet.control.robots import DEFAULT_MODEL, MODELS, ModelName, RobotModel

if sys.version_info >= (3, 11):
    from typing import dataclass_transform
else:  # Python 3.10
    from typing_extensions import dataclass_transform

# The Literals and defaults of [control] and [safety] are the control's own
# (fleet.control.params, numpy-free): a field's default is read off its parameter type, e.g.
# ``ControlParams.d0``, so a file that leaves a field out gets what the step defaults to.

__all__ = [
    "Control",
    "Dropout",
    "FieldError",
    "File",
    "FleetFile",
    "Method",
    "Order",
    "Robot",
    "Ros2",
    "Scenario",
    "Table",
    "Target",
    "Team",
]

Positive = Annotated[float, msgspec.Meta(gt=0)]
"""A number > 0 (and finite, as every number in a file: :class:`Table`)."""
NonNegative = Annotated[float, msgspec.Meta(ge=0)]
"""A number >= 0 (and finite)."""


class FieldError(ValueError):
    """Raised by ``__post_init__``: ``field`` is relative to the struct being validated."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


# ---------------------------------------------------------------------------------------------
# Validation helpers used by the structs' __post_init__.


_ROS_NAMESPACE = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")
_ENDPOINT = re.compile(r"[a-z0-9]+/\S+")


def _finite(field: str, value: float) -> None:
    if not math.isfinite(value):
        raise FieldError(field, f"must be finite, got {value!r}")


def _non_empty(field: str, value: str) -> None:
    if not value.strip():
        raise FieldError(field, f"must not be empty, got {value!r}")


_ID = re.compile(r"[A-Za-z0-9_.\-]+")  # an id names keys (robots/{id}/...) and entity paths


def _unique_ids(kind: str, ids: Sequence[str], taken: dict[str, str]) -> None:
    """Raise on an id that is not a name (:data:`_ID`) or already in ``taken`` (id -> field path
    of its first use); updates it."""
    for i, ident in enumerate(ids):
        field = f"{kind}[{i}].id"
        if not _ID.fullmatch(ident):
            raise FieldError(
                field, f"{ident!r} must be letters, digits, '_', '-' or '.' (it names keys)"
            )
        if ident in taken:
            raise FieldError(field, f"duplicate id {ident!r}, already used by {taken[ident]}")
        taken[ident] = field


# ---------------------------------------------------------------------------------------------
# The schema.


class _TableMeta(msgspec.StructMeta):
    """Makes ``kw_only`` the default of every subclass too: msgspec applies ``kw_only`` only to
    the fields of the class that sets it, while ``frozen`` and ``forbid_unknown_fields``
    are inherited."""

    def __new__(
        mcls, name: str, bases: tuple[type, ...], namespace: dict[str, Any], **kwargs: Any
    ) -> _TableMeta:
        kwargs.setdefault("kw_only", True)
        return super().__new__(mcls, name, bases, namespace, **kwargs)


@dataclass_transform(frozen_default=True, kw_only_default=True)  # tells type checkers the same
class Table(msgspec.Struct, metaclass=_TableMeta, frozen=True, forbid_unknown_fields=True):
    """Base of every table of every file: frozen, no unknown fields, fields by name only, and
    every number finite (TOML can spell ``nan`` and ``inf``; no setting of ours means them).

    A subclass's ``__post_init__`` calls this one first."""

    def __post_init__(self) -> None:
        for name in self.__struct_fields__:
            value = getattr(self, name)
            if isinstance(value, float):
                _finite(name, value)


class Control(Table):
    """``[control]``: controller settings. Gains left out are ``None`` (tuned defaults apply)."""

    method: Method = ControlParams.method
    """The goal law: ``"clearance"`` (the default), d from the targets' hull polygon along the
    paper's ray; ``"hull"``, the paper's law (the paper's eight files name it); ``"center"``,
    the fixed-radius baseline."""
    d: Positive
    """Social safety distance between each robot and the targets' convex hull, m (> 0)."""
    d0: Positive = ControlParams.d0
    """Radius of the reference circle of the formation, m (> 0)."""
    center_radius: Positive = ControlParams.center_radius
    """Fixed encirclement radius around the group centre for ``method = "center"``, m (> 0)."""
    kp: NonNegative | None = None
    ki: NonNegative | None = None
    kd: NonNegative | None = None
    kv: NonNegative | None = None
    kw: NonNegative | None = None
    i_max: Positive | None = None
    """Anti-windup bound on the norm of the PID integral, m*s (> 0)."""
    d_tau: NonNegative | None = None
    """Time constant of the derivative's low-pass filter, s (>= 0; 0 means unfiltered)."""
    v_max: Positive = ControlParams.v_max
    """Linear speed limit, m/s (> 0); TurtleBot3 Waffle Pi."""
    w_max: Positive = ControlParams.w_max
    """Angular speed limit, rad/s (> 0); TurtleBot3 Waffle Pi."""
    order: Order = ControlParams.order
    """Which formation slot each robot takes: ``"angular"``, in the cyclic order the robots
    stand around q_c at the first frame; ``"listed"``, in file order (the paper's)."""


class Robot(Table):
    """``[[robots]]``: a robot, its initial pose ``(x m, y m, heading rad)`` and its model."""

    id: str
    pose: tuple[float, float, float]
    model: ModelName = DEFAULT_MODEL
    """The robot's base (:data:`~fleet.control.robots.MODELS`): its limits and 0.01 resolution."""
    body: str | None = None
    """Its mocap body's name (in the rig file); ``mocap-bridge --team`` checks the two agree."""
    namespace: str | None = None
    """ROS 2 namespace of its base: ``robot-agent`` then also sends ``/NAMESPACE/cmd_vel``."""

    @property
    def spec(self) -> RobotModel:
        """The physical model of this robot's base."""
        return MODELS[self.model]

    def __post_init__(self) -> None:
        super().__post_init__()
        _non_empty("id", self.id)
        for j, value in enumerate(self.pose):
            _finite(f"pose[{j}]", value)
        if self.body is not None:
            _non_empty("body", self.body)
        if self.namespace is not None and not _ROS_NAMESPACE.fullmatch(self.namespace):
            raise FieldError(
                "namespace",
                f"expected a ROS 2 namespace (letters, digits, _ and /, not starting with a "
                f"digit), got {self.namespace!r}",
            )


class Target(Table):
    """``[[targets]]``: a target and its path, knots ``(t s, x m, y m)`` with increasing ``t``."""

    id: str
    path: tuple[tuple[float, float, float], ...]
    radius: Positive | None = None
    """Radius of its body, m (> 0); ``[safety] target_radius`` when left out."""
    physics: Literal["kinematic", "dynamic"] = "kinematic"
    """Its body in the physics world (``--engine pybullet``): ``kinematic``, moved along its
    path and never pushed; ``dynamic``, driven along it by a tracking controller, pushable.
    The kinematic engine ignores it."""
    body: Literal["cylinder", "waffle_pi", "waffle", "burger"] = "cylinder"
    """Its shape in the physics world: an upright cylinder of ``radius`` (a person), or a
    TurtleBot3 model's body (the paper's real tests), heading along its path; a TurtleBot3
    target is kinematic. The kinematic engine and the metrics take it as a disc of its radius."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _non_empty("id", self.id)
        if not self.path:
            raise FieldError("path", "need at least one knot [t, x, y]")
        for k, knot in enumerate(self.path):
            for j, value in enumerate(knot):
                _finite(f"path[{k}][{j}]", value)
            if k > 0 and not knot[0] > self.path[k - 1][0]:
                raise FieldError(
                    f"path[{k}]",
                    f"knot times must be strictly increasing, got t = {knot[0]!r} "
                    f"after t = {self.path[k - 1][0]!r}",
                )
        if self.body != "cylinder" and self.physics == "dynamic":
            raise FieldError(
                "physics", f"a {self.body} target is kinematic; only a cylinder can be dynamic"
            )


class Safety(Table):
    """``[safety]``: the safety filter of every agent (docs/safety.md)."""

    enabled: bool = True
    margin: NonNegative = SafetyParams.margin
    """Added to every contact distance, m (>= 0)."""
    target_radius: Positive = SafetyParams.target_radius
    """Radius of a target body without its own ``radius``, m: a TurtleBot3 (the paper's
    targets); about 0.25 for a person."""
    target_speed_max: NonNegative = SafetyParams.target_speed_max
    """The bound the filter assumes on every target's speed, m/s."""
    gamma: Positive = SafetyParams.gamma
    """Barrier gain, 1/s: how fast a robot may close in on a contact distance."""


class Arena(Table):
    """``[arena]``: the rectangle the robots' bodies must stay in, m."""

    x: tuple[float, float]
    y: tuple[float, float]

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("x", "y"):
            low, high = getattr(self, name)
            for j, value in enumerate((low, high)):
                _finite(f"{name}[{j}]", value)
            if not low < high:
                raise FieldError(name, f"expected [low, high] with low < high, got [{low}, {high}]")

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)``, m."""
        return (self.x[0], self.x[1], self.y[0], self.y[1])


class Obstacle(Table):
    """``[[obstacles]]``: a static disc no robot may touch."""

    id: str
    center: tuple[float, float]
    """Its centre (x, y), m."""
    radius: Positive
    """m (> 0)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _non_empty("id", self.id)
        for j, value in enumerate(self.center):
            _finite(f"center[{j}]", value)


def _check_room(
    robots: Sequence[Robot], arena: Arena | None, obstacles: Sequence[Obstacle]
) -> None:
    """Every robot starts with its body inside the arena and clear of every obstacle."""
    for k, robot in enumerate(robots):
        x, y, _ = robot.pose
        r = robot.spec.body_radius
        if arena is not None:
            x_min, x_max, y_min, y_max = arena.bounds
            if not (x_min + r <= x <= x_max - r and y_min + r <= y <= y_max - r):
                raise FieldError(
                    f"robots[{k}].pose",
                    f"{robot.id!r} starts at ({x}, {y}) with its body (radius {r} m) outside "
                    f"the arena x = [{x_min}, {x_max}], y = [{y_min}, {y_max}]",
                )
        for j, ob in enumerate(obstacles):
            gap = math.hypot(x - ob.center[0], y - ob.center[1]) - r - ob.radius
            if gap < 0.0:
                raise FieldError(
                    f"obstacles[{j}]",
                    f"{ob.id!r} overlaps the start pose of {robot.id!r} (robots[{k}]) by "
                    f"{-gap:.3f} m",
                )


_TOUCH = 1e-9  # m: bodies that only touch (to rounding) at the start are not refused


def _start_xy(target: Target) -> tuple[float, float]:
    """Where ``target`` is at t = 0: linear between knots, its first knot held before it and
    its last after it (as :class:`fleet.config.paths.TargetPaths`, without numpy)."""
    path = target.path
    if path[0][0] >= 0.0:
        return path[0][1], path[0][2]
    for (t0, x0, y0), (t1, x1, y1) in itertools.pairwise(path):
        if t1 >= 0.0:
            u = (0.0 - t0) / (t1 - t0)
            return x0 + u * (x1 - x0), y0 + u * (y1 - y0)
    return path[-1][1], path[-1][2]


def _check_starts(
    robots: Sequence[Robot], targets: Sequence[Target] = (), target_radius: float = 0.0
) -> None:
    """Every robot starts with its body clear of every other robot's and of every target's at
    t = 0 (a target's own ``radius``, else ``target_radius``): bodies that start overlapping
    are in contact from the first frame (the metrics count distance < r_i + r_j)."""
    for k, robot in enumerate(robots):
        x, y, _ = robot.pose
        r = robot.spec.body_radius
        for j, other in enumerate(robots[:k]):
            ox, oy, _ = other.pose
            r_other = other.spec.body_radius
            gap = math.hypot(x - ox, y - oy) - r - r_other
            if gap < -_TOUCH:
                same = " (the same position)" if (x, y) == (ox, oy) else ""
                raise FieldError(
                    f"robots[{k}].pose",
                    f"{robot.id!r} starts at ({x}, {y}) with its body (radius {r} m) "
                    f"overlapping that of {other.id!r} (robots[{j}], radius {r_other} m) by "
                    f"{-gap:.3f} m{same}",
                )
        for j, target in enumerate(targets):
            tx, ty = _start_xy(target)
            r_target = target.radius if target.radius is not None else target_radius
            gap = math.hypot(x - tx, y - ty) - r - r_target
            if gap < -_TOUCH:
                raise FieldError(
                    f"robots[{k}].pose",
                    f"{robot.id!r} starts at ({x}, {y}) with its body (radius {r} m) "
                    f"overlapping target {target.id!r} (targets[{j}], radius {r_target} m, at "
                    f"({tx:.3f}, {ty:.3f}) at t = 0) by {-gap:.3f} m",
                )


def _check_one_each(robots: Sequence[Robot]) -> None:
    """No two robots share a mocap ``body`` or a ROS 2 ``namespace`` (``/a`` and ``a`` are one):
    two robots on one body would steer by one robot's pose, and on one namespace both guards
    would put the same cmd_vel key."""
    for what, label in (("body", "mocap body"), ("namespace", "ROS 2 namespace")):
        first: dict[str, int] = {}
        for k, robot in enumerate(robots):
            value: str | None = getattr(robot, what)
            if value is None:
                continue
            key = value.strip("/") if what == "namespace" else value
            if key in first:
                j = first[key]
                raise FieldError(
                    "robots",
                    f"{label} {value!r} is given to two robots: {robots[j].id!r} (robots[{j}]) "
                    f"and {robot.id!r} (robots[{k}])",
                )
            first[key] = k


class Dropout(Table):
    """``[[dropouts]]``: robot ``robot`` is out of the active set from ``start`` until ``end``
    (for good without one): its command is zero, as its guard would make it, its body stays
    where it stopped, and the others re-form without it. ``fleet eval`` plays it in lockstep;
    ``fleet up`` kills the robot's agent at ``start`` and starts it again at ``end``."""

    robot: str
    start: NonNegative
    """s of simulated time."""
    end: Positive | None = None
    """s, after ``start``; left out: the robot does not come back."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _non_empty("robot", self.robot)
        if self.end is not None and not self.end > self.start:
            raise FieldError("end", f"must be after start = {self.start!r}, got {self.end!r}")

    def covers(self, t: float) -> bool:
        """Whether the robot is out at time ``t`` (s): ``start <= t < end``."""
        return self.start <= t and (self.end is None or t < self.end)


class File(Table):
    """The base of a scenario and a fleet file: the ``name`` and ``description`` they both
    open with, and the checks of the team they share (:meth:`_check_team`). The other fields
    each declares in its own order: a file's fields are listed in that order when one is
    unknown (``known: ...``), and a base's fields always come first."""

    name: str
    description: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        _non_empty("name", self.name)

    @staticmethod
    def _check_team(
        robots: Sequence[Robot],
        arena: Arena | None,
        obstacles: Sequence[Obstacle],
        targets: Sequence[Target] | None = None,
        target_radius: float = 0.0,
    ) -> None:
        """At least 3 robots (and, for a scenario's ``targets``, 1 target), unique ids, every
        body starting inside the arena and clear of the others, one robot per body and
        namespace."""
        if len(robots) < 3:
            raise FieldError("robots", f"need at least 3 robots, got {len(robots)}")
        if targets is not None and not targets:
            raise FieldError("targets", "need at least 1 target, got 0")
        taken: dict[str, str] = {}
        _unique_ids("robots", [r.id for r in robots], taken)
        _unique_ids("targets", [t.id for t in targets or ()], taken)
        _unique_ids("obstacles", [o.id for o in obstacles], taken)
        _check_room(robots, arena, obstacles)
        _check_starts(robots, targets or (), target_radius)
        _check_one_each(robots)


class Scenario(File, cache_hash=True):
    """A whole scenario file."""

    duration: Positive
    """Simulated time, s (> 0)."""
    rate: Positive
    """Mocap frame and control rate, Hz (> 0)."""
    control: Control
    safety: Safety = Safety()
    arena: Arena | None = None
    obstacles: tuple[Obstacle, ...] = ()
    robots: tuple[Robot, ...]
    targets: tuple[Target, ...]
    dropouts: tuple[Dropout, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        if round(self.duration * self.rate) < 1:
            raise FieldError(
                "duration",
                f"too short for rate = {self.rate!r} Hz: duration * rate rounds to 0 frames",
            )
        self._check_team(
            self.robots, self.arena, self.obstacles, self.targets, self.safety.target_radius
        )
        ids = [r.id for r in self.robots]
        for k, drop in enumerate(self.dropouts):
            if drop.robot not in ids:
                raise FieldError(
                    f"dropouts[{k}].robot", f"{drop.robot!r} is not a robot of the scenario"
                )
            for j, other in enumerate(self.dropouts[:k]):
                if other.robot == drop.robot and _overlap(other, drop):
                    raise FieldError(
                        f"dropouts[{k}]",
                        f"overlaps dropouts[{j}] of the same robot {drop.robot!r}",
                    )
        for k, drop in enumerate(self.dropouts):  # the most are out at some dropout's start
            if self.active_at(drop.start) == (False,) * len(self.robots):
                raise FieldError(
                    f"dropouts[{k}]", f"leaves no robot active at t = {drop.start!r} s"
                )

    def active_at(self, t: float) -> tuple[bool, ...] | None:
        """Which robots are in the active set at time ``t`` (s), in robot order; None when
        every one is (no dropout covers ``t``)."""
        if not self.dropouts:
            return None
        out = {d.robot for d in self.dropouts if d.covers(t)}
        if not out:
            return None
        return tuple(r.id not in out for r in self.robots)


def _overlap(a: Dropout, b: Dropout) -> bool:
    """Whether two dropouts share some time."""
    a_end = math.inf if a.end is None else a.end
    b_end = math.inf if b.end is None else b.end
    return a.start < b_end and b.start < a_end


class Ros2(Table):
    """``[ros2]``: how agents of robots with a ``namespace`` send ROS 2 cmd_vel."""

    stamped: bool = False
    """TwistStamped instead of Twist (TurtleBot3 on ROS 2 Jazzy and later)."""
    keys: Literal["bridge", "rmw_zenoh"] = "bridge"
    """Zenoh key format: zenoh-bridge-ros2dds's ``NS/cmd_vel`` or rmw_zenoh's."""
    domain: Annotated[int, msgspec.Meta(ge=0, le=232)] = 0
    """ROS_DOMAIN_ID, for rmw_zenoh keys (0..232)."""


class Security(Table):
    """``[security]``: the fleet's secured router (docs/security.md)."""

    dir: str
    """Key directory made by ``fleet keys init`` (relative to this file's folder): every process
    started with this file joins the router over tls/ with its own certificate from it, as if
    given ``--tls DIR``."""

    def __post_init__(self) -> None:
        super().__post_init__()
        _non_empty("dir", self.dir)


class FleetFile(File):
    """A fleet file: a scenario without targets and duration, the team that runs live. Its
    ``name`` is the fleet's: every process given this file joins ``fleet/NAME/`` unless
    ``--fleet`` names another (:func:`fleet.node.zsession.resolve_fleet`)."""

    rate: Positive
    """Mocap frame and control rate, Hz (> 0)."""
    router: str | None = None
    """Zenoh endpoint of the lab's router, e.g. ``tcp/192.168.1.10:7447``: where agents, guards,
    the bridge and the operator's tools (``fleet status``/``record --team``) connect when given
    no ``--connect`` or ``--config``."""
    control: Control
    safety: Safety = Safety()
    arena: Arena | None = None
    obstacles: tuple[Obstacle, ...] = ()
    ros2: Ros2 = Ros2()
    security: Security | None = None
    robots: tuple[Robot, ...]

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.router is not None and not _ENDPOINT.fullmatch(self.router):
            raise FieldError(
                "router", f"expected a Zenoh endpoint PROTOCOL/ADDRESS, got {self.router!r}"
            )
        self._check_team(self.robots, self.arena, self.obstacles)


class Team(NamedTuple):
    """What a live process needs of a scenario or fleet file: the robots, in file order."""

    name: str
    rate: float  # Hz, mocap frame and control rate
    control: Control
    robots: tuple[Robot, ...]
    router: str | None = None  # the fleet file's router endpoint (scenarios have none)
    ros2: Ros2 = Ros2()
    safety: Safety = Safety()
    arena: Arena | None = None
    obstacles: tuple[Obstacle, ...] = ()
    target_radii: tuple[tuple[str, float], ...] = ()  # (id, m) of targets with their own radius
    security_dir: str | None = None  # the fleet file's [security] dir, as it wrote it
    fleet: str | None = None  # the fleet file's name, the default --fleet (scenarios have none)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.robots)

    def robot(self, robot_id: str) -> Robot:
        """The robot ``robot_id``; KeyError when the team has none."""
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise KeyError(robot_id)

    @classmethod
    def of(cls, spec: Scenario | FleetFile) -> Team:
        team = cls(
            spec.name,
            spec.rate,
            spec.control,
            spec.robots,
            safety=spec.safety,
            arena=spec.arena,
            obstacles=spec.obstacles,
        )
        if isinstance(spec, FleetFile):
            return team._replace(
                router=spec.router,
                ros2=spec.ros2,
                security_dir=spec.security.dir if spec.security is not None else None,
                fleet=spec.name,
            )
        return team._replace(
            target_radii=tuple((t.id, t.radius) for t in spec.targets if t.radius is not None)
        )
