"""How fast each target may move, from how it moved in the last frames (pure: numbers in,
numbers out).

The safety filter (:class:`fleet.control.safety.SafetyFilter`) keeps every robot clear of every
target against any target velocity up to a speed bound. One worst case for every target
(``target_speed_max``, 0.3 m/s) is faster than a TurtleBot3 flees (0.26 m/s): near a target, no
command meets it. People in a group mostly stand or walk slowly (0.02-0.3 m/s in the paper), so
each target gets its own bound, from its motion:

- ``v = |q_now - q_old| / (t_now - t_old) + allowance``, with ``q_old`` its position in the
  newest frame at least ``window`` s older than this one (the chord of its path over about one
  window: its mean speed there, which the frames' noise barely moves), capped at ``speed_max``;
- a target without ``window`` s of unbroken history (just appeared, or back after it was
  invalid or missing from a frame) gets ``speed_max``;
- stamps that go back (a restarted source) forget every history.

The bound holds while the target's speed stays within ``allowance`` of its mean over the last
window: it may speed up by ``allowance`` at once, or at ``allowance / window`` m/s^2 for good
(0.2 m/s^2 with the defaults). A faster change takes the robot by surprise for up to one window
(docs/safety.md says what that costs). The paper's law never uses target velocities: this is
the filter's only.

:class:`TargetSpeeds` keeps the histories; the robot-agent's
:class:`robot_agent.controller.Controller`, the lockstep evaluator (:mod:`lab.eval.evaluate`)
and ``tests/agent_model.py`` run it on every frame, like
:class:`fleet.control.occlusion.LastSeen`, and give its bounds to the step.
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
