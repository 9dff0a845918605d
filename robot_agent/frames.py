"""From a decoded mocap frame to the control step's inputs, or the reason it can't be used.

Pure: no I/O and no clock. Robots are matched to the team by id and put in the team's order
(the formation order of the fleet file); targets are every valid target body, in frame order.
A robot body that is not in the team is ignored, and so is a second body with an id already
seen (the first one counts).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.messages import Frame

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Unusable = Literal["missing", "invalid", "no_targets"]


class Inputs(NamedTuple):
    """The step's arguments taken from one frame."""

    robots: FloatArray  # (n, 3) x m, y m, yaw rad in team order; NaN rows for absent robots
    present: BoolArray | None  # (n,) which robots the frame has; None when it has all of them
    targets: FloatArray  # (m >= 1, 2) x, y of the valid targets


class Rejected(NamedTuple):
    """Why a frame can't drive this robot."""

    status: Unusable
    reason: str


class FrameReader:
    """Turns frames into :class:`Inputs` for robot ``own`` of the team ``robot_ids``."""

    def __init__(self, robot_ids: Sequence[str], own: str) -> None:
        ids = tuple(robot_ids)
        if len(set(ids)) != len(ids):
            raise ValueError(f"FrameReader: robot ids must be unique, got {ids}")
        if own not in ids:
            raise ValueError(f"FrameReader: robot {own!r} is not in the team {ids}")
        self.ids = ids
        self.own = own
        self.index = ids.index(own)
        self._slot = {ident: k for k, ident in enumerate(ids)}

    def read(self, frame: Frame) -> Inputs | Rejected:
        n = len(self.ids)
        robots = np.full((n, 3), np.nan)
        present = np.zeros(n, dtype=np.bool_)
        seen: set[str] = set()
        own_seen = False
        targets: list[tuple[float, float]] = []
        for body in frame.bodies:
            if body.kind == "target":
                if body.valid:
                    targets.append((body.x, body.y))
                continue
            k = self._slot.get(body.id)
            if k is None or body.id in seen:
                continue
            seen.add(body.id)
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
            None if bool(present.all()) else present,
            np.array(targets, dtype=np.float64).reshape(len(targets), 2),
        )
