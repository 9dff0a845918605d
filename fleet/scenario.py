"""Scenario files: robots' initial poses, targets' paths and controller settings, as TOML.

A fleet file (:class:`FleetFile`, ``docs/fleet-file.md``) is the same schema without the targets
and the duration: the robots and controller settings of a live team. :func:`load_team` reads the
:class:`Team` from either kind of file.

A scenario is decoded with :mod:`msgspec` into frozen structs and validated as it is built, so a
:class:`Scenario` value that exists is always usable. Every problem with a file, whether a TOML
syntax error, an unknown or missing field, a wrong type or an out-of-range value, is raised as
:class:`ScenarioError`, whose message is one line naming the file and the field, e.g.
``paper-test5.toml: control.d: must be > 0, got -1.0``. See ``docs/scenarios.md`` for the format.
"""

from __future__ import annotations

import bisect
import copy
import functools
import math
import os
import re
import tomllib
from collections.abc import Sequence
from typing import Any, Final, Literal, NamedTuple, TypeVar, get_args, get_type_hints

import msgspec
import numpy as np
import numpy.typing as npt

from fleet.robots import DEFAULT_MODEL, MODELS, ModelName, RobotModel

__all__ = [
    "Control",
    "FleetFile",
    "Method",
    "Robot",
    "Ros2",
    "Scenario",
    "ScenarioError",
    "Target",
    "TargetPaths",
    "Team",
    "apply_overrides",
    "decode_scenario",
    "decode_team",
    "frame_count",
    "frame_times",
    "load_scenario",
    "load_team",
    "robot_poses",
    "target_positions",
]

Method = Literal["hull", "center"]
"""Controller variant: ``"hull"`` scales to the targets' convex hull (the paper), ``"center"``
keeps a fixed radius around the group's centre (the baseline the paper compares against)."""

FloatArray = npt.NDArray[np.float64]


class ScenarioError(Exception):
    """A scenario file (or a ``--set`` override) that cannot be used.

    ``str()`` is one line: ``<source>: <field>: <problem>``, or ``<source>: <problem>`` when the
    problem is not about one field (syntax errors, unreadable files, malformed overrides).
    """

    def __init__(self, source: str, field: str | None, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = " ".join(problem.split())  # always a single line
        super().__init__(self.source, self.field, self.problem)

    def __str__(self) -> str:
        if self.field:
            return f"{self.source}: {self.field}: {self.problem}"
        return f"{self.source}: {self.problem}"


class _FieldError(ValueError):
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
        raise _FieldError(field, f"must be finite, got {value!r}")


def _positive(field: str, value: float) -> None:
    _finite(field, value)
    if not value > 0:
        raise _FieldError(field, f"must be > 0, got {value!r}")


def _non_negative(field: str, value: float) -> None:
    _finite(field, value)
    if not value >= 0:
        raise _FieldError(field, f"must be >= 0, got {value!r}")


def _non_empty(field: str, value: str) -> None:
    if not value.strip():
        raise _FieldError(field, f"must not be empty, got {value!r}")


def _unique_ids(kind: str, ids: Sequence[str], taken: dict[str, str]) -> None:
    """Raise on an id already in ``taken`` (id -> field path of its first use); updates it."""
    for i, ident in enumerate(ids):
        field = f"{kind}[{i}].id"
        if ident in taken:
            raise _FieldError(field, f"duplicate id {ident!r}, already used by {taken[ident]}")
        taken[ident] = field


# ---------------------------------------------------------------------------------------------
# The schema.


class Control(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """``[control]``: controller settings. Gains left out are ``None`` (tuned defaults apply)."""

    method: Method = "hull"
    d: float
    """Social safety distance between each robot and the targets' convex hull, m (> 0)."""
    d0: float = 1.0
    """Radius of the reference circle of the formation, m (> 0)."""
    center_radius: float = 1.5
    """Fixed encirclement radius around the group centre for ``method = "center"``, m (> 0)."""
    kp: float | None = None
    ki: float | None = None
    kd: float | None = None
    kv: float | None = None
    kw: float | None = None
    i_max: float | None = None
    """Anti-windup bound on the norm of the PID integral, m*s (> 0)."""
    d_tau: float | None = None
    """Time constant of the derivative's low-pass filter, s (>= 0; 0 means unfiltered)."""
    v_max: float = 0.26
    """Linear speed limit, m/s (> 0); TurtleBot3 Waffle Pi."""
    w_max: float = 1.82
    """Angular speed limit, rad/s (> 0); TurtleBot3 Waffle Pi."""

    def __post_init__(self) -> None:
        for name in ("d", "d0", "center_radius", "v_max", "w_max"):
            _positive(name, getattr(self, name))
        for name in ("kp", "ki", "kd", "kv", "kw", "d_tau"):
            value = getattr(self, name)
            if value is not None:
                _non_negative(name, value)
        if self.i_max is not None:
            _positive("i_max", self.i_max)


class Robot(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """``[[robots]]``: a robot, its initial pose ``(x m, y m, heading rad)`` and its model."""

    id: str
    pose: tuple[float, float, float]
    model: ModelName = DEFAULT_MODEL
    """The robot's base (:data:`fleet.robots.MODELS`): its limits and its 0.01 resolution."""
    body: str | None = None
    """Its mocap body's name (in the rig file); ``mocap-bridge --team`` checks the two agree."""
    namespace: str | None = None
    """ROS 2 namespace of its base: ``robot-agent`` then also sends ``/NAMESPACE/cmd_vel``."""

    @property
    def spec(self) -> RobotModel:
        """The physical model of this robot's base."""
        return MODELS[self.model]

    def __post_init__(self) -> None:
        _non_empty("id", self.id)
        for j, value in enumerate(self.pose):
            _finite(f"pose[{j}]", value)
        if self.body is not None:
            _non_empty("body", self.body)
        if self.namespace is not None and not _ROS_NAMESPACE.fullmatch(self.namespace):
            raise _FieldError(
                "namespace",
                f"expected a ROS 2 namespace (letters, digits, _ and /, not starting with a "
                f"digit), got {self.namespace!r}",
            )


class Target(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """``[[targets]]``: a target and its path, knots ``(t s, x m, y m)`` with increasing ``t``."""

    id: str
    path: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        _non_empty("id", self.id)
        if not self.path:
            raise _FieldError("path", "need at least one knot [t, x, y]")
        for k, knot in enumerate(self.path):
            for j, value in enumerate(knot):
                _finite(f"path[{k}][{j}]", value)
            if k > 0 and not knot[0] > self.path[k - 1][0]:
                raise _FieldError(
                    f"path[{k}]",
                    f"knot times must be strictly increasing, got t = {knot[0]!r} "
                    f"after t = {self.path[k - 1][0]!r}",
                )


class Scenario(
    msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True, cache_hash=True
):
    """A whole scenario file."""

    name: str
    description: str = ""
    duration: float
    """Simulated time, s (> 0)."""
    rate: float
    """Mocap frame and control rate, Hz (> 0)."""
    control: Control
    robots: tuple[Robot, ...]
    targets: tuple[Target, ...]

    def __post_init__(self) -> None:
        _non_empty("name", self.name)
        _positive("duration", self.duration)
        _positive("rate", self.rate)
        if round(self.duration * self.rate) < 1:
            raise _FieldError(
                "duration",
                f"too short for rate = {self.rate!r} Hz: duration * rate rounds to 0 frames",
            )
        if len(self.robots) < 3:
            raise _FieldError("robots", f"need at least 3 robots, got {len(self.robots)}")
        if not self.targets:
            raise _FieldError("targets", "need at least 1 target, got 0")
        taken: dict[str, str] = {}
        _unique_ids("robots", [r.id for r in self.robots], taken)
        _unique_ids("targets", [t.id for t in self.targets], taken)


class Ros2(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """``[ros2]``: how agents of robots with a ``namespace`` send ROS 2 cmd_vel."""

    stamped: bool = False
    """TwistStamped instead of Twist (TurtleBot3 on ROS 2 Jazzy and later)."""
    keys: Literal["bridge", "rmw_zenoh"] = "bridge"
    """Zenoh key format: zenoh-bridge-ros2dds's ``NS/cmd_vel`` or rmw_zenoh's."""
    domain: int = 0
    """ROS_DOMAIN_ID, for rmw_zenoh keys (0..232)."""

    def __post_init__(self) -> None:
        if not 0 <= self.domain <= 232:
            raise _FieldError("domain", f"must be in [0, 232], got {self.domain!r}")


class FleetFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A fleet file: a scenario without targets and duration, the team that runs live."""

    name: str
    description: str = ""
    rate: float
    """Mocap frame and control rate, Hz (> 0)."""
    router: str | None = None
    """Zenoh endpoint of the lab's router, e.g. ``tcp/192.168.1.10:7447``: where agents and the
    bridge connect when given no ``--connect`` or ``--config``."""
    control: Control
    ros2: Ros2 = Ros2()
    robots: tuple[Robot, ...]

    def __post_init__(self) -> None:
        _non_empty("name", self.name)
        _positive("rate", self.rate)
        if self.router is not None and not _ENDPOINT.fullmatch(self.router):
            raise _FieldError(
                "router", f"expected a Zenoh endpoint PROTOCOL/ADDRESS, got {self.router!r}"
            )
        if len(self.robots) < 3:
            raise _FieldError("robots", f"need at least 3 robots, got {len(self.robots)}")
        _unique_ids("robots", [r.id for r in self.robots], {})
        bodies = [r.body for r in self.robots if r.body is not None]
        twice = sorted({b for b in bodies if bodies.count(b) > 1})
        if twice:
            raise _FieldError("robots", f"mocap body {twice[0]!r} is given to two robots")


class Team(NamedTuple):
    """What a live process needs of a scenario or fleet file: the robots, in file order."""

    name: str
    rate: float  # Hz, mocap frame and control rate
    control: Control
    robots: tuple[Robot, ...]
    router: str | None = None  # the fleet file's router endpoint (scenarios have none)
    ros2: Ros2 = Ros2()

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
        if isinstance(spec, FleetFile):
            return cls(spec.name, spec.rate, spec.control, spec.robots, spec.router, spec.ros2)
        return cls(spec.name, spec.rate, spec.control, spec.robots)


# ---------------------------------------------------------------------------------------------
# Decoding.


def load_scenario(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> Scenario:
    """Read, override (``--set`` strings, see :func:`apply_overrides`) and validate a file."""
    source = os.fspath(path)
    return decode_scenario(_read_text(source), source, overrides)


def load_team(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> Team:
    """The team of a scenario file or a fleet file, overridden and validated.

    A file with ``targets`` or ``duration`` is a scenario and is validated as a whole
    :class:`Scenario`; any other file is a :class:`FleetFile`. The kind is decided by the file,
    before the overrides apply.
    """
    source = os.fspath(path)
    return decode_team(_read_text(source), source, overrides)


def _read_text(source: str) -> str:
    try:
        with open(source, "rb") as f:
            data = f.read()
    except OSError as e:
        raise ScenarioError(source, None, f"cannot read file: {e.strerror or e}") from e
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(source, None, f"not UTF-8 text: {e.reason} at byte {e.start}") from e


def load_toml(path: str | os.PathLike[str], kind: type[_S], overrides: Sequence[str] = ()) -> _S:
    """Any of the project's TOML files (rig files too) into ``kind``, with the same one-line
    :class:`ScenarioError` for every problem."""
    source = os.fspath(path)
    return _convert(_parse_toml(_read_text(source), source), kind, source, overrides)


def decode_scenario(text: str, source: str = "<string>", overrides: Sequence[str] = ()) -> Scenario:
    """Parse and validate scenario TOML ``text``; ``source`` names it in error messages."""
    return _convert(_parse_toml(text, source), Scenario, source, overrides)


def decode_team(text: str, source: str = "<string>", overrides: Sequence[str] = ()) -> Team:
    """Parse and validate a scenario or fleet file's TOML ``text`` into its :class:`Team`."""
    raw = _parse_toml(text, source)
    if "targets" in raw or "duration" in raw:
        return Team.of(_convert(raw, Scenario, source, overrides))
    return Team.of(_convert(raw, FleetFile, source, overrides))


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, None, f"TOML syntax error: {e}") from e


_S = TypeVar("_S", bound=msgspec.Struct)


def _convert(raw: dict[str, Any], kind: type[_S], source: str, overrides: Sequence[str]) -> _S:
    raw = apply_overrides(raw, overrides, source=source)
    try:
        return msgspec.convert(raw, kind)
    except msgspec.ValidationError as e:
        field, problem = _explain(e, raw, kind)
        note = _override_note(field, overrides)
        if note:
            problem = f"{problem} ({note})"
        raise ScenarioError(source, field or None, problem) from e


def apply_overrides(
    raw: dict[str, Any], overrides: Sequence[str], *, source: str = "<overrides>"
) -> dict[str, Any]:
    """Return a copy of ``raw`` with each ``KEY=VALUE`` override applied, in order.

    ``KEY`` is a dotted path of table keys (``control.kp``); missing tables are created.
    ``VALUE`` is read as a TOML value (``2``, ``1.5``, ``"x"``, ``[1, 2, 0]``, ``true``), or taken
    as a plain string when it is not valid TOML (``control.method=center``). Whether the result
    is a valid scenario is checked later, so a misspelt key is reported as an unknown field.
    """
    out = copy.deepcopy(raw)
    for text in overrides:
        key, sep, value_text = text.partition("=")
        parts = [p.strip() for p in key.split(".")]
        if not sep:
            raise ScenarioError(source, None, f"--set {text!r}: expected KEY=VALUE")
        if not key.strip():
            raise ScenarioError(source, None, f"--set {text!r}: empty key")
        if not all(parts):
            raise ScenarioError(source, None, f"--set {text!r}: empty part in key {key.strip()!r}")
        table = out
        for depth, part in enumerate(parts[:-1]):
            nxt = table.setdefault(part, {})
            if not isinstance(nxt, dict):
                where = ".".join(parts[: depth + 1])
                raise ScenarioError(source, None, f"--set {text!r}: {where!r} is not a table")
            table = nxt
        table[parts[-1]] = _parse_value(value_text)
    return out


def _parse_value(text: str) -> Any:
    try:
        parsed = tomllib.loads("v = " + text)
    except tomllib.TOMLDecodeError:
        return text.strip()
    if set(parsed) != {"v"}:  # e.g. a value with a newline that smuggles in another key
        return text.strip()
    return parsed["v"]


def _override_note(field: str, overrides: Sequence[str]) -> str | None:
    """``from --set ...`` when ``field`` lies under the key of an override (the last one wins)."""
    for text in reversed(overrides):
        key = ".".join(p.strip() for p in text.partition("=")[0].split("."))
        if field == key or field.startswith((key + ".", key + "[")):
            return f"from --set {text}"
    return None


# msgspec's error messages, as "<message> - at `$.path`" (no suffix at the root).
_AT: Final = re.compile(r"^(?P<msg>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)
_UNKNOWN: Final = re.compile(r"^Object contains unknown field `(?P<name>.*)`$", re.DOTALL)
_MISSING: Final = re.compile(r"^Object missing required field `(?P<name>.*)`$", re.DOTALL)
_ENUM: Final = re.compile(r"^Invalid enum value (?P<value>.*)$", re.DOTALL)
_LENGTH: Final = re.compile(r"^Expected `array` of length (?P<n>\d+), got (?P<got>\d+)$")
_TYPE: Final = re.compile(r"^Expected `(?P<want>[^`]*)`, got `(?P<got>[^`]*)`$")
_SEGMENT: Final = re.compile(r"\.([^.\[\]]+)|\[(\d+)\]")

_TYPE_NAMES: Final = {
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "a boolean",
    "array": "an array",
    "object": "a table",
    "datetime": "a date-time",
    "date": "a date",
    "time": "a time",
}


def _join(base: str, sub: str) -> str:
    return f"{base}.{sub}" if base else sub


def _explain(
    err: msgspec.ValidationError, raw: dict[str, Any], root: type[msgspec.Struct] = Scenario
) -> tuple[str, str]:
    """Turn msgspec's error into ``(field path, problem)``, e.g. ``("control.d", "must be...")``."""
    m = _AT.match(str(err))
    assert m is not None  # the pattern matches any string
    msg, dollar_path = m["msg"], m["path"] or ""
    path = dollar_path.removeprefix(".")
    cause = err.__cause__
    if isinstance(cause, _FieldError):  # raised by a __post_init__; path is the struct's
        return _join(path, cause.field), cause.problem
    if mm := _UNKNOWN.match(msg):
        known = [f.name for f in _struct_fields(dollar_path, root)]
        hint = f" (known: {', '.join(known)})" if known else ""
        return _join(path, mm["name"]), f"unknown field{hint}"
    if mm := _MISSING.match(msg):
        return _join(path, mm["name"]), "missing required field"
    if mm := _ENUM.match(msg):
        choices = _literal_values(dollar_path, root)
        if choices:
            return path, f"expected one of {', '.join(map(repr, choices))}, got {mm['value']}"
        return path, f"invalid value {mm['value']}"
    if mm := _LENGTH.match(msg):
        return path, f"expected an array of {mm['n']} numbers, got {mm['got']} items"
    if mm := _TYPE.match(msg):
        wants = [w.strip() for w in mm["want"].split("|") if w.strip() != "null"]
        want = " or ".join(_TYPE_NAMES.get(w, w) for w in wants)
        got = _TYPE_NAMES.get(mm["got"], mm["got"])
        value = _lookup(raw, dollar_path)
        shown = f" {value!r}" if isinstance(value, str | int | float | bool) else ""
        return path, f"expected {want}, got {got}{shown}"
    if isinstance(cause, ValueError):
        return path, str(cause)
    return path, msg[:1].lower() + msg[1:]


def _segments(dollar_path: str) -> list[str | int]:
    return [
        name if name is not None else int(index)
        for name, index in ((m[1], m[2]) for m in _SEGMENT.finditer(dollar_path))
    ]


def _type_at(
    dollar_path: str, root: type[msgspec.Struct] = Scenario
) -> msgspec.inspect.Type | None:
    """The msgspec type of the value at ``$.a[0].b`` in a ``root`` struct, if it exists."""
    t: msgspec.inspect.Type = msgspec.inspect.type_info(root)
    for seg in _segments(dollar_path):
        if isinstance(t, msgspec.inspect.UnionType):
            t = next(u for u in t.types if not isinstance(u, msgspec.inspect.NoneType))
        if isinstance(seg, str) and isinstance(t, msgspec.inspect.StructType):
            found = [f.type for f in t.fields if f.encode_name == seg]
            if not found:
                return None
            t = found[0]
        elif isinstance(seg, int) and isinstance(t, msgspec.inspect.VarTupleType):
            t = t.item_type
        elif isinstance(seg, int) and isinstance(t, msgspec.inspect.TupleType):
            if seg >= len(t.item_types):
                return None
            t = t.item_types[seg]
        else:
            return None
    if isinstance(t, msgspec.inspect.UnionType):  # an optional table: the table
        t = next(u for u in t.types if not isinstance(u, msgspec.inspect.NoneType))
    return t


def _struct_fields(
    dollar_path: str, root: type[msgspec.Struct] = Scenario
) -> tuple[msgspec.inspect.Field, ...]:
    t = _type_at(dollar_path, root)
    return t.fields if isinstance(t, msgspec.inspect.StructType) else ()


def _literal_values(dollar_path: str, root: type[msgspec.Struct] = Scenario) -> tuple[Any, ...]:
    """The choices of a ``Literal`` field, in declaration order (msgspec.inspect sorts them)."""
    parent_path, _, name = dollar_path.rpartition(".")
    parent = _type_at(parent_path, root)
    if not isinstance(parent, msgspec.inspect.StructType):
        return ()
    for f in parent.fields:
        if f.encode_name == name and isinstance(f.type, msgspec.inspect.LiteralType):
            return get_args(get_type_hints(parent.cls)[f.name])
    return ()


def _lookup(raw: Any, dollar_path: str) -> Any:
    """The raw value at ``$.a[0].b``, or ``None`` when there is none."""
    value = raw
    for seg in _segments(dollar_path):
        if not isinstance(value, dict | list):
            return None
        try:
            value = value[seg]  # type: ignore[index]
        except (KeyError, IndexError, TypeError):
            return None
    return value


# ---------------------------------------------------------------------------------------------
# Using a scenario.


def frame_count(s: Scenario) -> int:
    """Number of frames: ``round(duration * rate)``; frame ``k`` is at ``t_k = k / rate``."""
    return round(s.duration * s.rate)


def frame_times(s: Scenario) -> FloatArray:
    """Times ``t_k = k / rate`` of the :func:`frame_count` frames, s, shape ``(steps,)``."""
    return np.arange(frame_count(s), dtype=np.float64) / s.rate


def robot_poses(s: Scenario) -> FloatArray:
    """Initial robot poses ``(x, y, heading)``, shape ``(n_r, 3)``, in file order."""
    return np.array([r.pose for r in s.robots], dtype=np.float64).reshape(len(s.robots), 3)


class TargetPaths:
    """All targets' piecewise-linear paths, evaluated together in O(log knots) per call.

    Every target's position is tabulated at the union of all knot times; since each path is
    linear between its own knots, it is linear between consecutive union times too, so one
    lookup and one interpolation between two table rows give every target at once. Before the
    first knot of a target its first position holds, after its last knot its last position.
    """

    def __init__(self, targets: Sequence[Target]) -> None:
        if not targets:
            raise ValueError("TargetPaths needs at least one target")
        times = np.unique(np.concatenate([[k[0] for k in t.path] for t in targets]))
        table = np.empty((times.size, len(targets), 2), dtype=np.float64)
        for i, target in enumerate(targets):
            knots = np.asarray(target.path, dtype=np.float64).reshape(-1, 3)
            table[:, i, 0] = np.interp(times, knots[:, 0], knots[:, 1])
            table[:, i, 1] = np.interp(times, knots[:, 0], knots[:, 2])
        self.ids: tuple[str, ...] = tuple(t.id for t in targets)
        self._times: list[float] = times.tolist()
        self._table = table
        self._slope = np.diff(table, axis=0) / np.diff(times)[:, None, None]  # per second

    @classmethod
    def of(cls, s: Scenario) -> TargetPaths:
        """The (cached) paths of scenario ``s``."""
        return _paths_of(s)

    def at(self, t: float) -> FloatArray:
        """Positions of all targets at time ``t`` (s), shape ``(n_t, 2)``, a new array."""
        times = self._times
        out: FloatArray
        if t <= times[0]:
            out = self._table[0].copy()
        elif t >= times[-1]:
            out = self._table[-1].copy()
        elif math.isnan(t):
            raise ValueError("t must not be NaN")
        else:
            j = bisect.bisect_right(times, t) - 1  # times[j] <= t < times[j + 1]
            out = self._table[j] + (t - times[j]) * self._slope[j]
        return out


@functools.lru_cache(maxsize=32)
def _paths_of(s: Scenario) -> TargetPaths:
    return TargetPaths(s.targets)


def target_positions(s: Scenario, t: float) -> FloatArray:
    """Positions of all targets at time ``t`` (s), shape ``(n_t, 2)``, in file order.

    Linear between knots, held before the first knot and after the last. The knot tables are
    built once per scenario and cached, so calling this every frame is cheap.
    """
    return _paths_of(s).at(t)
