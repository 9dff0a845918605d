"""Where an occluded teammate may be: its last valid pose, its body grown by how far it could
have driven since (pure: numbers in, numbers out).

The details are in docs/safety.md, "`fleet/control/occlusion.py`".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from fleet.control.formation import Mask, Rows

DROP_AFTER = 2.0  # s of frame time: the bridge's default --drop-after, and the agent's


class Ghost(NamedTuple):
    """An occluded robot as the filters see it (m, m/s, world frame)."""

    robot: int  # its index, in team order
    x: float  # m, its last valid centre
    y: float
    radius: float  # m: its body radius + v_max * age
    growth: float  # m/s: how fast ``radius`` grows (its v_max)


def occluded_body(
    last: Sequence[float], age: float, v_max: float, body_radius: float, index: int = 0
) -> Ghost:
    """Robot ``index`` last seen at ``last`` (x m, y m, yaw rad) ``age`` s ago: the disc it
    can be anywhere in now, driving at most ``v_max`` (m/s) with a body of ``body_radius``."""
    if not (math.isfinite(age) and age >= 0.0):
        raise ValueError(f"occluded_body: age must be finite and >= 0 s, got {age!r}")
    if not (math.isfinite(v_max) and v_max >= 0.0):
        raise ValueError(f"occluded_body: v_max must be finite and >= 0 m/s, got {v_max!r}")
    return Ghost(index, float(last[0]), float(last[1]), body_radius + v_max * age, v_max)


class LastSeen:
    """Each robot's last valid pose and when (frame stamps), and the ghosts of a frame.

    ``v_max`` and ``body_radii`` are the team's, in team order. A frame with every robot
    (``present`` None) costs one reference; only a frame with some robot absent costs a pass
    over the team. Stamps that go back (a restarted source) forget what was seen: an age
    from another run's clock means nothing."""

    def __init__(
        self,
        v_max: Sequence[float],
        body_radii: Sequence[float],
        drop_after: float = DROP_AFTER,
    ) -> None:
        if len(v_max) != len(body_radii):
            raise ValueError(
                f"LastSeen: {len(v_max)} speeds for {len(body_radii)} body radii: one each"
            )
        if not (math.isfinite(drop_after) and drop_after >= 0.0):
            raise ValueError(f"LastSeen: drop_after must be finite and >= 0 s, got {drop_after!r}")
        self.v_max = tuple(v_max)
        self.radii = tuple(body_radii)
        self.drop_after = drop_after
        self._all: tuple[Rows, float] | None = None  # the last frame with every robot
        self._one: dict[int, tuple[Sequence[float], float]] = {}  # seen since, one by one
        self._stamp = -math.inf

    def update(self, stamp: float, robots: Rows, present: Mask | None) -> tuple[Ghost, ...]:
        """Take one frame (``stamp`` s, the team's rows, which of them are valid); the ghosts of
        the robots it lacks that were seen within ``drop_after`` s. ``robots`` is kept, not
        copied: the caller does not change it afterwards."""
        if stamp < self._stamp:
            self._all, self._one = None, {}
        self._stamp = stamp
        if present is None:
            self._all, self._one = (robots, stamp), {}
            return ()
        ghosts = []
        for j, seen in enumerate(present):
            if seen:
                self._one[j] = (robots[j], stamp)
                continue
            last = self._one.get(j)
            if last is None and self._all is not None:
                last = (self._all[0][j], self._all[1])
            if last is None:
                continue  # never seen: nowhere to put it
            age = stamp - last[1]
            if age <= self.drop_after:
                ghosts.append(occluded_body(last[0], age, self.v_max[j], self.radii[j], j))
        return tuple(ghosts)
