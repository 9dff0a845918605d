"""Using a scenario: its frame times, the robots' initial poses and the targets' paths."""

from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Sequence

import numpy as np

from fleet.config.schema import Scenario, Target
from fleet.control.types import FloatArray

__all__ = ["TargetPaths", "frame_count", "frame_times", "robot_poses", "target_positions"]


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
            out = np.asarray(self._table[j] + (t - times[j]) * self._slope[j], dtype=np.float64)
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
