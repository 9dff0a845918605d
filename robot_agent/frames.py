"""From a decoded mocap frame to the control step's inputs, or the reason it can't be used.

Pure: no I/O and no clock. Robots are matched to the team by id and put in the team's order
(the formation order of the fleet file); targets are every valid target body, in frame order.
A robot body that is not in the team is ignored. A frame in which a body id appears twice is
rejected as ``"invalid"``: which of the two poses is the real one cannot be told, and taking
either would steer this robot, or place a teammate or a person, from a pose that may be false.
The frame's ``active`` ids (the robots in the formation, as the bridge sees them) become a mask
in team order; ids that are not team robots are ignored.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal, NamedTuple

from fleet.wire.messages import Frame

_ABSENT = (float("nan"), float("nan"), float("nan"))
Unusable = Literal["missing", "invalid", "no_targets"]


class Inputs(NamedTuple):
    """The step's arguments taken from one frame, as plain Python rows.

    Rows rather than arrays: the step runs in plain Python, and NumPy's per-call cost is
    what dominates a 20 ms-idle agent whose caches went cold (docs/control.md).
    """

    robots: list[tuple[float, float, float]]  # x m, y m, yaw rad in team order; NaN if absent
    present: tuple[bool, ...] | None  # which robots the frame has; None when it has all
    targets: list[tuple[float, ...]]  # x, y (and radius, m) of the valid targets, at least one
    # Which robots are in the formation (Frame.active), in team order; None when every one is.
    active: tuple[bool, ...] | None = None
    # The ids of ``targets``' rows, in their order (the filter's target speed bounds).
    target_ids: tuple[str, ...] = ()


class Rejected(NamedTuple):
    """Why a frame can't drive this robot."""

    status: Unusable
    reason: str


class Scan(NamedTuple):
    """One frame read for the whole team: the step's inputs (should this robot's own checks
    pass) and, in team order, which robots the frame lists and which of those are valid."""

    inputs: Inputs
    listed: list[bool]
    present: list[bool]


class SharedRead:
    """The newest frame's :class:`Scan`, made once for every reader of a host: the frame is the
    same object for each of them, so the first reader scans it and the others reuse that."""

    def __init__(self) -> None:
        self._frame: Frame | None = None
        self._scan: Scan | Rejected | None = None
        self._ids: tuple[str, ...] | None = None

    def scan(self, reader: FrameReader, frame: Frame) -> Scan | Rejected:
        if self._ids is None:
            self._ids = reader.ids
        elif reader.ids != self._ids:
            raise ValueError("SharedRead: readers of different teams")
        if frame is not self._frame or self._scan is None:
            self._scan = reader.scan(frame)
            self._frame = frame
        return self._scan


class FrameReader:
    """Turns frames into :class:`Inputs` for robot ``own`` of the team ``robot_ids``."""

    def __init__(
        self,
        robot_ids: Sequence[str],
        own: str,
        *,
        target_radii: Mapping[str, float] | None = None,
        target_radius: float | None = None,
    ) -> None:
        """With ``target_radius`` (m), each target row also carries its body's radius:
        ``target_radii[id]`` where the file gives one, else ``target_radius``."""
        ids = tuple(robot_ids)
        if len(set(ids)) != len(ids):
            raise ValueError(f"FrameReader: robot ids must be unique, got {ids}")
        if own not in ids:
            raise ValueError(f"FrameReader: robot {own!r} is not in the team {ids}")
        self.ids = ids
        self.own = own
        self.index = ids.index(own)
        self._slot = {ident: k for k, ident in enumerate(ids)}
        self._radii = dict(target_radii or {})
        self._radius = target_radius
        self._shared: SharedRead | None = None

    def share(self, shared: SharedRead) -> None:
        """Read frames through ``shared``: the readers of one host (robot_agent.host), every
        one of the same team, scan each frame once between them."""
        self._shared = shared

    def read(self, frame: Frame) -> Inputs | Rejected:
        """The step's inputs from ``frame``, or why it can't drive this robot.

        Alone (one agent per process, as on hardware) in one pass, as it always was; shared,
        from the host's one :meth:`scan` of the frame and this robot's own checks
        (``tests/robot_agent/test_frames.py`` checks that both give the same)."""
        if self._shared is not None:
            return self._own(self._shared.scan(self, frame), frame)
        n = len(self.ids)
        robots: list[tuple[float, float, float]] = [_ABSENT] * n
        present = [False] * n
        seen: set[str] = set()
        own_seen = False
        targets: list[tuple[float, ...]] = []
        target_ids: list[str] = []
        radius = self._radius
        for body in frame.bodies:
            if body.id in seen:
                return Rejected("invalid", f"frame {frame.seq}: body id {body.id!r} appears twice")
            seen.add(body.id)
            if body.kind == "target":
                if body.valid:
                    target_ids.append(body.id)
                    if radius is None:
                        targets.append((body.x, body.y))
                    else:
                        targets.append((body.x, body.y, self._radii.get(body.id, radius)))
                continue
            k = self._slot.get(body.id)
            if k is None:
                continue
            if k == self.index:
                own_seen = True
            if body.valid:
                robots[k] = (body.x, body.y, body.yaw)
                present[k] = True
        if not own_seen:
            return Rejected("missing", f"frame {frame.seq} has no body {self.own!r}")
        if not present[self.index]:
            return Rejected("invalid", f"frame {frame.seq}: body {self.own!r} is not valid")
        if not targets:
            return Rejected("no_targets", f"frame {frame.seq} has no valid target")
        return Inputs(
            robots,
            None if all(present) else tuple(present),
            targets,
            self.active_mask(frame.active),
            tuple(target_ids),
        )

    def _own(self, scan: Scan | Rejected, frame: Frame) -> Inputs | Rejected:
        """This robot's checks on a team-wide :meth:`scan`, in :meth:`read`'s order."""
        if isinstance(scan, Rejected):
            return scan
        k = self.index
        if not scan.listed[k]:
            return Rejected("missing", f"frame {frame.seq} has no body {self.own!r}")
        if not scan.present[k]:
            return Rejected("invalid", f"frame {frame.seq}: body {self.own!r} is not valid")
        if not scan.inputs.targets:
            return Rejected("no_targets", f"frame {frame.seq} has no valid target")
        return scan.inputs

    def scan(self, frame: Frame) -> Scan | Rejected:
        """What ``frame`` holds for the whole team, before this robot's own checks."""
        n = len(self.ids)
        robots: list[tuple[float, float, float]] = [_ABSENT] * n
        present = [False] * n
        listed = [False] * n
        seen: set[str] = set()
        targets: list[tuple[float, ...]] = []
        target_ids: list[str] = []
        radius = self._radius
        for body in frame.bodies:
            if body.id in seen:
                return Rejected("invalid", f"frame {frame.seq}: body id {body.id!r} appears twice")
            seen.add(body.id)
            if body.kind == "target":
                if body.valid:
                    target_ids.append(body.id)
                    if radius is None:
                        targets.append((body.x, body.y))
                    else:
                        targets.append((body.x, body.y, self._radii.get(body.id, radius)))
                continue
            k = self._slot.get(body.id)
            if k is None:
                continue
            listed[k] = True
            if body.valid:
                robots[k] = (body.x, body.y, body.yaw)
                present[k] = True
        inputs = Inputs(
            robots,
            None if all(present) else tuple(present),
            targets,
            self.active_mask(frame.active),
            tuple(target_ids),
        )
        return Scan(inputs, listed, present)

    def active_mask(self, active: list[str] | None) -> tuple[bool, ...] | None:
        """``Frame.active`` as a mask in team order; None when it is None or names every
        robot. Ids that are not team robots are ignored."""
        if active is None:
            return None
        mask = [False] * len(self.ids)
        for ident in active:
            k = self._slot.get(ident)
            if k is not None:
                mask[k] = True
        return None if all(mask) else tuple(mask)
