"""The ``replay`` source: the frames of a recorded session, re-published on their own clock.

The details are in docs/rig-file.md, "`mocap_bridge/replay_source.py`".
"""

from __future__ import annotations

import csv
import math
import time
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import zenoh

from fleet.wire.messages import Body, Frame
from mocap_bridge.source import (
    FrameCallback,
    Source,
    SourceError,
    SourceOptions,
    ThreadSource,
    Vendor,
    repeated_ids,
)

if TYPE_CHECKING:
    import pyarrow as pa  # with rerun, imported once the source is chosen (the viz extra)

CSV_HEADER = ["stamp", "id", "kind", "x", "y", "yaw"]


class ReplayError(SourceError):
    """A file that cannot be replayed; ``str()`` is one line naming the file."""


def read_csv(path: Path) -> tuple[list[Frame], int]:
    """The frames of a CSV session, and how many rows could not be read."""
    rows: dict[float, list[Body]] = defaultdict(list)
    bad = 0
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = [h.strip() for h in next(reader, [])]
        if header != CSV_HEADER:
            raise ReplayError(f"{path}: the header must be {','.join(CSV_HEADER)}, got {header}")
        for row in reader:
            try:
                stamp, ident, kind, x, y, yaw = (c.strip() for c in row)
                body = msgspec.convert(
                    {"id": ident, "kind": kind, "x": float(x), "y": float(y), "yaw": float(yaw)},
                    Body,
                )
                rows[float(stamp)].append(body)
            except (ValueError, msgspec.ValidationError):
                bad += 1
    frames = [Frame(seq=k, stamp=t, bodies=rows[t]) for k, t in enumerate(sorted(rows))]
    return frames, bad


def _column(batch: pa.RecordBatch, name: str) -> list[Any] | None:
    return batch.column(name).to_pylist() if name in batch.schema.names else None


def read_rrd(path: Path) -> list[Frame]:
    """The frames of a rerun recording made by this project (world/robots, world/targets)."""

    from rerun.chunk import RrdReader

    robots: dict[int, list[Body]] = {}
    targets: dict[int, list[Body]] = {}
    stamps: dict[int, float] = {}
    try:
        chunks = list(RrdReader(path).stream())
    except Exception as err:  # rerun raises its own error types for unreadable files
        raise ReplayError(f"{path}: not a readable rerun recording ({err})") from err
    for chunk in chunks:
        entity = chunk.entity_path
        if entity not in ("/world/robots", "/world/targets"):
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "frame" not in names or "Points2D:positions" not in names:
            continue
        seqs = batch.column("frame").to_pylist()
        times = batch.column("sim_time").cast("int64").to_pylist()
        positions = batch.column("Points2D:positions").to_pylist()
        labels = _column(batch, "Points2D:labels")
        vectors = _column(batch, "Arrows2D:vectors")
        for j, seq in enumerate(seqs):
            if positions[j] is None:
                continue
            stamps[seq] = times[j] * 1e-9
            if entity == "/world/robots":
                ids = labels[j] if labels is not None and labels[j] else []
                heads = vectors[j] if vectors is not None and vectors[j] else []
                robots[seq] = [
                    Body(
                        id=ids[k],
                        kind="robot",
                        x=p[0],
                        y=p[1],
                        yaw=math.atan2(heads[k][1], heads[k][0]) if k < len(heads) else 0.0,
                    )
                    for k, p in enumerate(positions[j])
                    if k < len(ids)
                ]
            else:
                targets[seq] = [
                    Body(id=f"t{k + 1}", kind="target", x=p[0], y=p[1])
                    for k, p in enumerate(positions[j])
                ]
    if not stamps:
        raise ReplayError(f"{path}: no world/robots or world/targets rows on the frame timeline")
    return [
        Frame(seq=seq, stamp=stamps[seq], bodies=robots.get(seq, []) + targets.get(seq, []))
        for seq in sorted(stamps)
    ]


def read_session(path: Path) -> tuple[list[Frame], int]:
    """The frames of a ``.rrd`` or ``.csv`` file, and how many rows could not be read plus
    how many frames were left out for a body id that appears twice in them."""
    if not path.is_file():
        raise ReplayError(f"{path}: no such file")
    if path.suffix == ".rrd":
        frames, bad = read_rrd(path), 0
    elif path.suffix == ".csv":
        frames, bad = read_csv(path)
    else:
        raise ReplayError(f"{path}: expected a .rrd recording or a .csv session")
    kept = [f for f in frames if not repeated_ids(f.bodies)]
    return kept, bad + len(frames) - len(kept)


class ReplaySource(ThreadSource):
    """Plays ``frames`` to the callback at their recorded spacing / ``speed``; then stops."""

    name = "replay"

    def __init__(self, frames: list[Frame], *, speed: float = 1.0, dropped: int = 0) -> None:
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"replay speed must be finite and > 0, got {speed!r}")
        super().__init__()
        self.frames = frames
        self.speed = speed
        self._dropped = dropped
        self.played = 0

    @classmethod
    def of(cls, path: Path, speed: float = 1.0) -> ReplaySource:
        frames, bad = read_session(path)
        return cls(frames, speed=speed, dropped=bad)

    @property
    def dropped(self) -> int:
        return self._dropped

    def _run(self, on_frame: FrameCallback) -> None:
        if not self.frames:
            return
        start, t0 = time.monotonic(), self.frames[0].stamp
        for frame in self.frames:
            due = start + (frame.stamp - t0) / self.speed
            if self._stop.wait(max(due - time.monotonic(), 0.0)):
                return
            on_frame(frame)
            self.played += 1


def _check(options: SourceOptions) -> str:
    if options.arg is None:
        raise SourceError("--source replay needs a FILE (.rrd or .csv)")
    path = Path(options.arg)
    if not path.is_file():
        raise SourceError(f"--source replay: {path}: no such file")
    try:
        import pyarrow  # noqa: F401
        import rerun.chunk  # noqa: F401
    except ImportError as err:
        raise SourceError(f"--source replay needs rerun-sdk ({err})") from None
    return f"replay {path} at x{options.replay_speed:g}"


def _open(session: zenoh.Session | None, fleet: str, options: SourceOptions) -> Source:
    if options.arg is None:
        raise SourceError("--source replay needs a FILE (.rrd or .csv)")
    source = ReplaySource.of(Path(options.arg), options.replay_speed)
    if options.info is not None:
        options.info(
            f"replaying {len(source.frames)} frames of {options.arg} at x{options.replay_speed:g}"
        )
    return source


VENDOR = Vendor(
    kind="replay",
    rank=1,
    arg="FILE",
    help="a .rrd recording or a stamp,id,kind,x,y,yaw CSV",
    check=_check,
    open=_open,
    libraries=("rerun", "pyarrow"),
    extra="viz",
    ends=True,
)
