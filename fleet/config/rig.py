"""Rig files: how a motion-capture system's bodies and axes map onto the fleet's world.

The details are in docs/rig-file.md, "Rig files in the code".
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Literal

import msgspec

from fleet.config.loader import ConfigError, load_toml
from fleet.wire.keys import check_name
from fleet.wire.messages import Kind

Axis = Literal["x", "-x", "y", "-y", "z", "-z"]
Vec3 = tuple[float, float, float]
_UNIT = {"m": 1.0, "mm": 1e-3}
AXES: dict[str, Vec3] = {
    "x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}
"""Axis name -> the mocap unit vector it names."""


def cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a: Sequence[float], b: Sequence[float]) -> float:
    return float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def handedness(x_axis: str, y_axis: str, up_axis: str) -> int:
    """+1 when world (x, y, up) along these mocap axes is a proper rotation of the mocap's axes
    (right-handed, like the mocap's own), -1 for a mirror, 0 when two name the same axis."""
    return round(dot(cross(AXES[x_axis], AXES[y_axis]), AXES[up_axis]))


def axis_name(v: Sequence[float]) -> str:
    """The signed axis name ("x", "-z", ...) of a unit axis vector."""
    k = max(range(3), key=lambda i: abs(v[i]))
    return ("-" if v[k] < 0 else "") + "xyz"[k]


class _RigError(ValueError):
    pass


class Transform(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    units: Literal["m", "mm"] = "m"
    x_axis: Axis = "x"
    y_axis: Axis = "y"
    up_axis: Axis = "z"
    offset: tuple[float, float] = (0.0, 0.0)
    yaw_offset: float = 0.0
    allow_mirror: bool = False

    def __post_init__(self) -> None:
        names = {"x_axis": self.x_axis, "y_axis": self.y_axis, "up_axis": self.up_axis}
        for (a, va), (b, vb) in (
            (("x_axis", self.x_axis), ("y_axis", self.y_axis)),
            (("x_axis", self.x_axis), ("up_axis", self.up_axis)),
            (("y_axis", self.y_axis), ("up_axis", self.up_axis)),
        ):
            if va.strip("-") == vb.strip("-"):
                raise _RigError(f"{a} {va!r} and {b} {vb!r} are the same axis")
        if handedness(self.x_axis, self.y_axis, self.up_axis) < 0 and not self.allow_mirror:
            fixed = axis_name(cross(AXES[self.up_axis], AXES[self.x_axis]))
            raise _RigError(
                ", ".join(f"{k} {v!r}" for k, v in names.items())
                + f" are left-handed (a mirror: robots would turn against their headings); "
                f"with these x_axis and up_axis, y_axis is {fixed!r} "
                "(allow_mirror = true accepts a mirror, for special cases only)"
            )
        if not all(math.isfinite(v) for v in (*self.offset, self.yaw_offset)):
            raise _RigError("offset and yaw_offset must be finite")

    @property
    def mirrored(self) -> bool:
        """Whether the axis map is left-handed (accepted only with ``allow_mirror``)."""
        return handedness(self.x_axis, self.y_axis, self.up_axis) < 0


class RigSource(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """``[source]``: ``kind`` names a mocap source of the apps' registry, which checks it and
    which of ``address`` and ``type`` it needs (:func:`mocap_bridge.registry.load_rig`): the
    core imports no app, so it reads the table's shape only."""

    kind: str
    address: str | None = None
    type: str | None = None
    options: dict[str, str] = msgspec.field(default_factory=dict)


class RigBody(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    name: str
    id: str
    kind: Kind = "robot"

    def __post_init__(self) -> None:
        check_name("body id", self.id)


class Rig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    name: str
    rate: float
    rate_tolerance: float = 0.2
    transform: Transform = Transform()
    source: RigSource | None = None
    bodies: list[RigBody] = msgspec.field(default_factory=list)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0.0):
            raise _RigError(f"rate must be > 0, got {self.rate!r}")
        if not 0.0 <= self.rate_tolerance < 1.0:
            raise _RigError(f"rate_tolerance must be in [0, 1), got {self.rate_tolerance!r}")
        for what, values in (
            ("name", [b.name for b in self.bodies]),
            ("id", [b.id for b in self.bodies]),
        ):
            twice = sorted({v for v in values if values.count(v) > 1})
            if twice:
                raise _RigError(f"bodies: {what} {', '.join(map(repr, twice))} appears twice")

    def body(self, name: str) -> RigBody | None:
        """The fleet body of mocap body ``name``; None for bodies the rig does not list."""
        for b in self.bodies:
            if b.name == name:
                return b
        return None

    def rate_ok(self, measured: float) -> bool:
        """Whether a measured frame rate (Hz) is inside the configured band."""
        return abs(measured - self.rate) <= self.rate_tolerance * self.rate

    @property
    def scale(self) -> float:
        """Metres per mocap length unit."""
        return _UNIT[self.transform.units]

    def to_world_pose(
        self, position: Sequence[float], forward: Sequence[float]
    ) -> tuple[float, float, float]:
        """A mocap pose in the world frame: ``position`` (x, y, z in the rig's units) and
        ``forward``, the body's own x axis in mocap axes (the first column of its rotation
        matrix), give the world (x, y) in metres and the heading (rad from world +x, about the
        up axis): the rig's axes, rotated by yaw_offset, then shifted by offset. The heading is
        the angle of ``forward`` projected on the floor (the plane normal to ``up_axis``), so it
        is right for Z-up and Y-up systems alike and survives a tilted body."""
        t = self.transform
        ax, ay = AXES[t.x_axis], AXES[t.y_axis]
        wx = self.scale * dot(ax, position)
        wy = self.scale * dot(ay, position)
        wyaw = math.atan2(dot(ay, forward), dot(ax, forward))
        c, s = math.cos(t.yaw_offset), math.sin(t.yaw_offset)
        return (
            c * wx - s * wy + t.offset[0],
            s * wx + c * wy + t.offset[1],
            math.remainder(wyaw + t.yaw_offset, 2 * math.pi),
        )

    def to_world(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        """A Z-up mocap position (x, y in the rig's units, z = 0) and yaw (rad, about mocap z)
        in the world frame, as :meth:`to_world_pose`."""
        return self.to_world_pose((x, y, 0.0), (math.cos(yaw), math.sin(yaw), 0.0))


def team_problem(rig: Rig, robots: Sequence[tuple[str, str | None]]) -> str | None:
    """Why a rig does not serve a team's ``(id, body)`` robots, or None when it does: every
    robot needs a rig body of kind robot with its id, and a robot that names its ``body``
    needs that body to be the one."""
    for robot_id, body_name in robots:
        mine = [b for b in rig.bodies if b.id == robot_id]
        if not mine or mine[0].kind != "robot":
            return f"rig {rig.name!r} has no robot body for robot {robot_id!r}"
        if body_name is not None and mine[0].name != body_name:
            return (
                f"robot {robot_id!r} is body {body_name!r} in the fleet file but "
                f"{mine[0].name!r} in rig {rig.name!r}"
            )
    return None


def load_rig(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> Rig:
    """Read and validate a rig file; :class:`ConfigError` (one line) when it is not usable."""
    try:
        return load_toml(path, Rig, overrides)
    except ConfigError:
        raise
    except ValueError as err:  # check_name in a nested struct
        raise ConfigError(os.fspath(path), None, str(err)) from err
