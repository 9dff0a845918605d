"""The ``csv`` source: a mocap stream recorded as CSV, played through a rig like a live system.

Rows ``t,body,x,y,z,qx,qy,qz,qw`` (s; the body's mocap name; its position in the rig's units and
axes; its rotation quaternion): the rows of one ``t`` make one frame of every rig body, in the
rig's order, in the world frame (a body with no row is ``valid = false``, one the rig does not
list is ignored). Frames go out at their recorded spacing / ``speed`` (``--mocap-option
speed=K``); then the source stops. An unreadable row is counted in ``dropped``. For tests and
demos without a mocap system: ``--source csv FILE --rig RIG``, or a rig's ``[source]`` with
``kind = "csv"`` and ``address = FILE`` (``fleet check-rig`` reads it too).
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Mapping
from pathlib import Path

import zenoh

from fleet.config.rig import Rig
from mocap_bridge.motioncapture_source import quaternion_forward
from mocap_bridge.source import (
    FrameCallback,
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

HEADER = ["t", "body", "x", "y", "z", "qx", "qy", "qz", "qw"]
Stream = list[tuple[float, dict[str, RawPose | None]]]  # (t, mocap name -> pose), in t order


def read_stream(path: Path) -> tuple[Stream, int]:
    """The frames of a CSV stream, and how many rows could not be read (SourceError, one line,
    for a missing file or a wrong header)."""
    if not path.is_file():
        raise SourceError(f"--source csv: {path}: no such file")
    rows: dict[float, dict[str, RawPose | None]] = {}
    bad = 0
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = [h.strip() for h in next(reader, [])]
        if header != HEADER:
            raise SourceError(f"--source csv: {path}: the header must be {','.join(HEADER)}")
        for row in reader:
            try:
                stamp, body, *numbers = (c.strip() for c in row)
                t = float(stamp)
                x, y, z, qx, qy, qz, qw = map(float, numbers)
            except ValueError:  # too few or too many cells, or not a number
                bad += 1
                continue
            if not math.isfinite(t) or not body:
                bad += 1
                continue
            forward = quaternion_forward(qw, qx, qy, qz)
            rows.setdefault(t, {})[body] = raw_pose((x, y, z), forward)
    return sorted(rows.items()), bad


def speed_of(options: Mapping[str, str]) -> float:
    """The ``speed`` option (default 1); SourceError for another option or a bad number."""
    other = sorted(set(options) - {"speed"})
    if other:
        raise SourceError(f"csv: unknown --mocap-option {', '.join(other)} (csv takes speed=K)")
    text = options.get("speed", "1")
    try:
        speed = float(text)
    except ValueError:
        speed = math.nan
    if not (math.isfinite(speed) and speed > 0.0):
        raise SourceError(f"csv: speed={text!r}, expected a number > 0")
    return speed


class CsvSource(ThreadSource):
    """Plays a CSV stream's frames through ``rig`` at their recorded spacing / ``speed``."""

    name = "csv"

    def __init__(
        self, path: Path, rig: Rig, *, speed: float = 1.0, raw: RawCallback | None = None
    ) -> None:
        super().__init__()
        self.stream, self._dropped = read_stream(path)
        self.rig, self.speed, self._raw = rig, speed, raw
        self.played = 0

    @property
    def dropped(self) -> int:
        return self._dropped

    def _run(self, on_frame: FrameCallback) -> None:
        if not self.stream:
            return
        start, t0 = time.monotonic(), self.stream[0][0]
        for seq, (t, seen) in enumerate(self.stream):
            due = start + (t - t0) / self.speed
            if self._stop.wait(max(due - time.monotonic(), 0.0)):
                return
            poses = [seen.get(spec.name) for spec in self.rig.bodies]
            if self._raw is not None:
                self._raw(t, poses)
            on_frame(pose_frame(self.rig, self.rig.bodies, poses, seq, t))
            self.played += 1


def _source(options: SourceOptions) -> CsvSource:
    path, rig = needs(options, "csv", "a FILE (t,body,x,y,z,qx,qy,qz,qw rows)")
    speed = speed_of(dict(options.mocap_options))
    return CsvSource(Path(path), rig, speed=speed, raw=options.raw)


def _check(options: SourceOptions) -> str:
    source = _source(options)
    assert options.rig is not None  # _source checked it
    return rig_where(f"csv {options.arg} ({len(source.stream)} frames)", options.rig)


def _open(session: zenoh.Session | None, fleet: str, options: SourceOptions) -> Source:
    source = _source(options)
    if options.info is not None:
        options.info(f"csv {options.arg}: {len(source.stream)} frames at x{source.speed:g}")
    return source


VENDOR = Vendor(
    kind="csv",
    rank=4,
    arg="FILE",
    help="a recorded mocap stream of t,body,x,y,z,qx,qy,qz,qw rows; needs --rig",
    check=_check,
    open=_open,
    rig_field="address",
    rig_needs="an address (the CSV file)",
    option_help="of csv: speed=K",
    ends=True,
)
