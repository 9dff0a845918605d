"""How fast each target may move, from how it moved in the last frames (pure: numbers in,
numbers out).

The details are in docs/safety.md, "`fleet/control/target_speed.py`".
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Hashable, Sequence

from fleet.control.formation import Rows

WINDOW = 0.25  # s of frame time over which a target's speed is measured
ALLOWANCE = 0.05  # m/s added to the measured speed


class TargetSpeeds:
    """Each target's speed bound (m/s) from its positions over the last ``window`` s."""

    def __init__(
        self, speed_max: float, window: float = WINDOW, allowance: float = ALLOWANCE
    ) -> None:
        for name, value in (("speed_max", speed_max), ("allowance", allowance)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"TargetSpeeds: {name} must be finite and >= 0 m/s, got {value!r}")
        if not (math.isfinite(window) and window > 0.0):
            raise ValueError(f"TargetSpeeds: window must be finite and > 0 s, got {window!r}")
        self.speed_max = speed_max
        self.window = window
        self.allowance = allowance
        self._tracks: dict[Hashable, deque[tuple[float, float, float]]] = {}
        self._stamp = -math.inf

    def update(
        self, stamp: float, rows: Rows, ids: Sequence[Hashable] | None = None
    ) -> list[float]:
        """Take one frame (``stamp`` s, the valid targets' rows ``x, y[, radius]`` and their ids,
        or None: a target is its row's index, as in a lockstep run) and give each row's bound.
        A target that is not in this frame loses its history."""
        if ids is not None and len(ids) != len(rows):
            raise ValueError(f"TargetSpeeds: {len(ids)} ids for {len(rows)} targets")
        keys: Sequence[Hashable] = range(len(rows)) if ids is None else ids
        old = self._tracks
        if stamp < self._stamp:
            old = {}
        self._stamp = stamp
        tracks: dict[Hashable, deque[tuple[float, float, float]]] = {}
        out: list[float] = []
        window, cap = self.window, self.speed_max
        for key, row in zip(keys, rows, strict=True):
            x, y = float(row[0]), float(row[1])
            track = old.get(key)
            if track is None or (track and track[-1][0] >= stamp):
                track = deque()  # new, or a repeated stamp: start over
            track.append((stamp, x, y))
            # Keep the newest entry at least a window old, and everything after it.
            while len(track) > 2 and stamp - track[1][0] >= window:
                track.popleft()
            tracks[key] = track
            t0, x0, y0 = track[0]
            span = stamp - t0
            if span < window:
                out.append(cap)
                continue
            speed = math.hypot(x - x0, y - y0) / span + self.allowance
            out.append(speed if speed < cap else cap)
        self._tracks = tracks
        return out
