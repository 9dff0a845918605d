"""The ``motioncapture`` source: Vicon, OptiTrack, VRPN, Qualisys, ... through libmotioncapture.

``motioncapture.connect(TYPE, options)`` (the ``motioncapture`` package, with its ``mock`` type
for tests) is polled on the source's own thread: each ``waitForNextFrame`` becomes one frame
with every body of the rig file, in the rig's order, moved into the world frame by the rig's
transform. A body the system does not report, or reports with a non-finite position, is sent
``valid = false`` (NaN coordinates), never dropped. libmotioncapture gives no timestamps in
Python, so ``stamp`` is the bridge's monotonic clock since the first frame; the measured rate
is checked against the rig's band every ``_RATE_WINDOW`` s, with a warning when it leaves it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import motioncapture

from fleet.config.rig import Rig
from fleet.wire.messages import Frame, LogFn
from mocap_bridge.source import FrameCallback, RateMonitor, ThreadSource, rig_body

_RATE_WINDOW = 2.0  # s over which the frame rate is measured


def quaternion_yaw(w: float, x: float, y: float, z: float) -> float:
    """Heading about the vertical axis of a rotation quaternion, rad."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rig_frame(rig: Rig, seq: int, stamp: float, bodies: Mapping[str, Any]) -> Frame:
    """One frame of the rig's bodies from libmotioncapture's ``rigidBodies`` (name -> body with
    ``position`` (x, y, z) and ``rotation`` (w, x, y, z))."""
    out = []
    for spec in rig.bodies:
        body = bodies.get(spec.name)
        position = [float(c) for c in body.position] if body is not None else []
        if body is None or len(position) < 2:
            out.append(rig_body(rig, spec, math.nan, math.nan, math.nan))
            continue
        q = body.rotation
        yaw = quaternion_yaw(float(q.w), float(q.x), float(q.y), float(q.z))
        yaw = yaw if math.isfinite(yaw) else 0.0  # a position without a usable rotation
        out.append(rig_body(rig, spec, position[0], position[1], yaw))
    return Frame(seq=seq, stamp=stamp, bodies=out)


class MotionCaptureSource(ThreadSource):
    """Polls a libmotioncapture connection on its own thread; frames of the rig's bodies."""

    name = "motioncapture"

    def __init__(
        self, kind: str, options: Mapping[str, str], rig: Rig, log: LogFn | None = None
    ) -> None:
        super().__init__()
        self.kind = kind
        self.rig = rig
        self._log = log
        self._mocap = motioncapture.connect(kind, dict(options))
        self.frames = 0
        self._rate = RateMonitor(rig, kind, log, _RATE_WINDOW)

    @property
    def rate_warnings(self) -> int:
        return self._rate.warnings

    def _run(self, on_frame: FrameCallback) -> None:
        start = time.monotonic()
        while not self._stop.is_set():
            self._mocap.waitForNextFrame()
            if self._stop.is_set():
                return
            now = time.monotonic()
            on_frame(rig_frame(self.rig, self.frames, now - start, self._mocap.rigidBodies))
            self.frames += 1
            self._rate.tick(now)
