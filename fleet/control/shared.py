"""What the agents of one host compute alike from a frame, made once and reused by the others.

The details are in docs/runtime.md, "`fleet/control/shared.py`".
"""

from __future__ import annotations

from fleet.control.formation import Aligner, Mask, Rows
from fleet.control.geometry import Point, convex_hull, hull_center


class StepShare:
    """The hull and q_c of the last target rows, and the angles of the last robot rows."""

    def __init__(self) -> None:
        self._targets: Rows | None = None
        self._hull: tuple[list[Point], Point] = ([], (0.0, 0.0))
        self._robots: Rows | None = None
        self._present: Mask | None = None
        self._angles: dict[bytes, float] = {}
        self.computed = 0  # hulls and angles computed (the others were reused)

    def hull(self, targets: Rows) -> tuple[list[Point], Point]:
        """convex_hull(targets) and its hull_center."""
        if targets is not self._targets:
            hull = convex_hull(targets)
            self._hull = (hull, hull_center(hull))
            self._targets = targets
            self.computed += 1
        return self._hull

    def angle(self, aligner: Aligner, robots: Rows, present: Mask | None) -> float:
        """``aligner``'s angle of ``robots`` (of the ``present`` ones when not None)."""
        if robots is not self._robots or present is not self._present:
            self._robots, self._present, self._angles = robots, present, {}
        key = aligner.key
        angle = self._angles.get(key)
        if angle is None:
            if present is None:
                angle = aligner.angle(robots)
            else:
                angle = aligner.angle_of_subset(robots, present)
            self._angles[key] = angle
            self.computed += 1
        return angle
