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
from collections.abc import Mapping, Sequence
from typing import Any

import zenoh

from fleet.config.rig import Rig
from fleet.wire.messages import Frame, LogFn
from mocap_bridge.source import (
    FrameCallback,
    RateMonitor,
    RawCallback,
    RawPose,
    Source,
    SourceError,
    SourceOptions,
    ThreadSource,
    Vendor,
    needs,
    pose_frame,
    raw_pose,
    rig_where,
)

_RATE_WINDOW = 2.0  # s over which the frame rate is measured


def quaternion_yaw(w: float, x: float, y: float, z: float) -> float:
    """Heading about the vertical axis of a rotation quaternion, rad."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_forward(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """The body's x axis in the mocap frame: the first column of the quaternion's rotation
    matrix; (1, 0, 0) for a quaternion with a non-finite number (a position without a usable
    rotation keeps its position)."""
    f = (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y))
    return f if all(math.isfinite(v) for v in f) else (1.0, 0.0, 0.0)


def rig_poses(rig: Rig, bodies: Mapping[str, Any]) -> list[RawPose | None]:
    """Each rig body's pose in the mocap frame from libmotioncapture's ``rigidBodies`` (name
    -> body with ``position`` (x, y, z) and ``rotation`` (w, x, y, z)); None when unseen."""
    out: list[RawPose | None] = []
    for spec in rig.bodies:
        body = bodies.get(spec.name)
        if body is None:
            out.append(None)
            continue
        q = body.rotation
        forward = quaternion_forward(float(q.w), float(q.x), float(q.y), float(q.z))
        out.append(raw_pose([float(c) for c in body.position], forward))
    return out


def rig_frame(
    rig: Rig,
    seq: int,
    stamp: float,
    bodies: Mapping[str, Any],
    poses: Sequence[RawPose | None] | None = None,
) -> Frame:
    """One frame of the rig's bodies from libmotioncapture's ``rigidBodies`` (or from their
    ``poses``, :func:`rig_poses`, when given)."""
    poses = rig_poses(rig, bodies) if poses is None else poses
    return pose_frame(rig, rig.bodies, poses, seq, stamp)


class MotionCaptureSource(ThreadSource):
    """Polls a libmotioncapture connection on its own thread; frames of the rig's bodies."""

    name = "motioncapture"

    def __init__(
        self,
        kind: str,
        options: Mapping[str, str],
        rig: Rig,
        log: LogFn | None = None,
        *,
        raw: RawCallback | None = None,
    ) -> None:
        """``raw``, when given, also receives every frame's poses before the transform."""
        super().__init__()
        self.kind = kind
        self.rig = rig
        self._log = log
        self._raw = raw
        import motioncapture  # libmotioncapture, from the mocap extra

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
            poses = rig_poses(self.rig, self._mocap.rigidBodies)
            if self._raw is not None:
                self._raw(now - start, poses)
            on_frame(rig_frame(self.rig, self.frames, now - start, {}, poses))
            self.frames += 1
            self._rate.tick(now)


_NEEDS = "a TYPE (vicon, optitrack, qualisys, vrpn, mock, ...)"


def _check(options: SourceOptions) -> str:
    kind, rig = needs(options, "motioncapture", _NEEDS)
    VENDOR.load("--source motioncapture")
    return rig_where(f"motioncapture {kind!r}", rig)


def _open(session: zenoh.Session | None, fleet: str, options: SourceOptions) -> Source:
    kind, rig = needs(options, "motioncapture", _NEEDS)
    try:
        source = MotionCaptureSource(
            kind, dict(options.mocap_options), rig, log=options.log, raw=options.raw
        )
    except RuntimeError as err:  # libmotioncapture: unknown type, unreachable system
        raise SourceError(f"motioncapture: {err}") from err
    if options.info is not None:
        options.info(f"motioncapture {kind!r}: {len(rig.bodies)} bodies of rig {rig.name!r}")
    return source


VENDOR = Vendor(
    kind="motioncapture",
    rank=3,
    arg="TYPE",
    help="libmotioncapture: vicon, optitrack, qualisys, vrpn, mock, ...; needs --rig",
    check=_check,
    open=_open,
    libraries=("motioncapture",),
    extra="mocap",
    rig_field="type",
    rig_needs="a type (vicon, optitrack, ...)",
    option_help="of the motioncapture connection, e.g. hostname=192.168.1.5",
)
