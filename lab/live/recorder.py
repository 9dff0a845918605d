"""``fleet record``: every signal of a live fleet into rerun (a .rrd file, a viewer, or both).

The details are in docs/recording.md, "`lab/live/recorder.py`".
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import zenoh

from fleet.config.schema import Team
from fleet.node.loop import StopFlag
from fleet.wire import keys
from fleet.wire.messages import Frame, Inbox, Telemetry
from lab.live.monitor import frame_arrays
from lab.viz.recording import RunLogger, open_recording

NAME = "fleet record"
DEFAULT_D = 1.5  # m, the social distance assumed when no --team file says it
DEFAULT_NICENESS = 10  # added to the recorder's niceness: the agents come first
ONE_THREAD_RUNTIME = (
    "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app), "
    "app: (worker_threads: 1))"
)
_DRAIN = 0.2  # s between two drains: batches run warm (a cold wake-up costs 6-10x here)
_CAPACITY = 100_000  # samples each channel holds: minutes of a large fleet at 50 Hz
_KEEP = 1000  # frames whose ``sent`` is kept to compute latencies

log = logging.getLogger(__name__)


class RecordStats(NamedTuple):
    frames: int
    first_seq: int
    last_seq: int
    telemetry: int
    dropped: int
    cpu_s: float = 0.0  # CPU time of this process (every thread, rerun's included)
    wall_s: float = 0.0  # wall time from subscribing to the last flush

    @property
    def cpu_percent(self) -> float:
        """Share of one core the recorder used while it ran."""
        return 100.0 * self.cpu_s / self.wall_s if self.wall_s > 0.0 else 0.0

    @property
    def gaps(self) -> int:
        """Frames missing between the first and the last one recorded."""
        return 0 if self.frames == 0 else self.last_seq - self.first_seq + 1 - self.frames

    def line(self) -> str:
        seqs = ""
        if self.frames:
            seqs = f" (seq {self.first_seq}..{self.last_seq}, {self.gaps} missing)"
        return (
            f"recorded {self.frames} frames{seqs}, {self.telemetry} telemetry, "
            f"dropped {self.dropped} malformed; "
            f"{self.cpu_percent:.1f} % of one core over {self.wall_s:.1f} s"
        )

    def to_json(self) -> dict[str, float | int]:
        return {**self._asdict(), "gaps": self.gaps, "cpu_percent": self.cpu_percent}


class _Feed:
    """Decodes what the channels held and hands it to the logger, in arrival order per key."""

    def __init__(
        self, team: Team | None, d: float, out: Path | None, spawn: bool, connect: str | None
    ) -> None:
        self.team = team
        self.d = team.control.d if team is not None else d
        self.sink = (out, spawn, connect)
        self.logger: RunLogger | None = None
        self.frames = self.telemetry = 0
        self.first_seq = self.last_seq = -1
        self._sent: dict[int, float] = {}
        self._held: list[tuple[str, Telemetry]] = []
        self._frames: Inbox[Frame] = Inbox(Frame, log=log.warning)
        self._tels: Inbox[Telemetry] = Inbox(Telemetry, log=log.warning)

    def _open(self, frame: Frame) -> RunLogger:
        if self.team is not None:
            ids, name, d0 = list(self.team.ids), self.team.name, self.team.control.d0
        else:  # learn the team from the first frame, in the order the bridge lists the robots
            ids = [b.id for b in frame.bodies if b.kind == "robot"]
            name, d0 = "live", 1.0
            log.info(
                f"no --team file: robots {', '.join(ids)} from the first frame, d = {self.d:g} m"
            )
        out, spawn, connect = self.sink
        # No footer: rerun's file sink would hold every chunk's manifest until the end.
        rec = open_recording(name, ids, out=out, spawn=spawn, connect=connect, footer=False)
        if self.team is not None:  # its arena, obstacles and bodies' radii too
            return RunLogger.of(rec, self.team)
        return RunLogger(rec, ids, d=self.d, d0=d0)

    def frame(self, key: str, payload: bytes) -> None:
        frame = self._frames.decode(key, payload)
        if frame is None:
            return
        if self.logger is None:
            self.logger = self._open(frame)
            self.first_seq = frame.seq
        robots, targets = frame_arrays(frame, self.logger.ids)
        # The targets' ids, in frame_arrays' order, for their radii.
        target_ids = [b.id for b in frame.bodies if b.valid and b.kind == "target"]
        self.logger.frame(frame.seq, frame.stamp, robots, targets, target_ids)
        self.frames += 1
        self.last_seq = max(self.last_seq, frame.seq)
        self._sent[frame.seq] = frame.sent
        if len(self._sent) > _KEEP:
            del self._sent[min(self._sent)]

    def telemetry_sample(self, key: str, payload: bytes) -> None:
        t = self._tels.decode(key, payload)
        robot = keys.robot_of(key)
        if t is None or robot is None:
            return
        # Its frame came after this round's frame drain (perhaps the very first frame, before
        # the logger exists): hold it until the frame is logged.
        if self.last_seq < t.frame_seq <= self.last_seq + _KEEP:
            self._held.append((robot, t))
            return
        self._log_telemetry(robot, t)

    def release(self, everything: bool = False) -> None:
        """Log the held telemetry whose frame has been logged since (all of it at the end)."""
        held, self._held = self._held, []
        for robot, t in held:
            if everything or t.frame_seq <= self.last_seq:
                self._log_telemetry(robot, t)
            else:
                self._held.append((robot, t))

    def _log_telemetry(self, robot: str, t: Telemetry) -> None:
        if self.logger is None:
            return
        sent = self._sent.get(t.frame_seq, 0.0)
        latency = (t.sent - sent) * 1e3 if sent > 0.0 and t.sent > 0.0 else math.nan
        self.logger.command(robot, t.frame_seq, t.v, t.w, latency)
        self.logger.telemetry(robot, t)
        self.telemetry += 1

    def alive(self, robot: str, present: bool) -> None:
        if self.logger is not None:
            self.logger.status(robot, "alive" if present else "lost (liveliness token gone)")

    def stats(self, cpu_s: float, wall_s: float) -> RecordStats:
        dropped = self._frames.dropped + self._tels.dropped
        return RecordStats(
            self.frames, self.first_seq, self.last_seq, self.telemetry, dropped, cpu_s, wall_s
        )


def _drain(handler: zenoh.Handler[zenoh.Sample], take: object) -> int:
    n = 0
    while True:
        sample = handler.try_recv()
        if sample is None:
            return n
        if sample.kind == zenoh.SampleKind.PUT:
            take(str(sample.key_expr), sample.payload.to_bytes())  # type: ignore[operator]
        n += 1


def main(
    config: zenoh.Config,
    fleet: str,
    *,
    out: Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
    team: Team | None = None,
    d: float = DEFAULT_D,
    niceness: int = DEFAULT_NICENESS,
    stats_path: Path | None = None,
    stop: StopFlag | None = None,
) -> RecordStats:
    """Record until ``stop`` is set (by default, SIGINT or SIGTERM)."""
    stop = stop if stop is not None else StopFlag()
    # Before the first session: every Zenoh task on one worker thread. The recorder needs no
    # low latency, and on the 2-core test VM the hand-offs between Zenoh's threads were most
    # of its receive cost (``fleet bench record``: 14.6 -> 11.9 % of a core).
    os.environ.setdefault("ZENOH_RUNTIME", ONE_THREAD_RUNTIME)
    if niceness:
        os.nice(niceness)  # the control loop comes first; the channels wait for us meanwhile
    feed = _Feed(team, d, out, spawn, connect)
    liveliness: list[tuple[str, bool]] = []

    def on_alive(sample: zenoh.Sample) -> None:  # rare: a list append under the GIL
        robot = keys.robot_of(str(sample.key_expr))
        if robot is not None:
            liveliness.append((robot, sample.kind == zenoh.SampleKind.PUT))

    def fifo() -> zenoh.handlers.FifoChannel[zenoh.Sample]:
        channel: zenoh.handlers.FifoChannel[zenoh.Sample] = zenoh.handlers.FifoChannel(_CAPACITY)
        return channel  # annotated: the stubs' Self is Any before Python 3.11

    with (
        zenoh.open(config) as session,
        session.declare_subscriber(keys.frame(fleet), fifo()) as frames,
        session.declare_subscriber(keys.all_telemetry(fleet), fifo()) as tels,
        session.liveliness().declare_subscriber(keys.all_alive(fleet), on_alive, history=True),
        session.liveliness().declare_token(keys.recorder_alive(fleet)),
    ):
        where = f"to {out}" if out is not None else "to a viewer"
        log.info(f"recording fleet {fleet!r} {where}")
        cpu0, wall0 = time.process_time(), time.monotonic()
        while True:
            stopped = stop.wait(_DRAIN)
            # Frames first, so that telemetry finds the frame it names; telemetry for a frame
            # that arrived meanwhile waits for the next round.
            _drain(frames.handler, feed.frame)
            feed.release()
            _drain(tels.handler, feed.telemetry_sample)
            while liveliness:
                feed.alive(*liveliness.pop(0))
            if stopped:
                break
        feed.release(everything=True)
        if feed.logger is not None:
            feed.logger.flush(final=True)
        stats = feed.stats(time.process_time() - cpu0, time.monotonic() - wall0)
    log.info(stats.line())
    if stats_path is not None:
        stats_path.parent.mkdir(parents=True, exist_ok=True)
        stats_path.write_text(json.dumps(stats.to_json(), indent=2) + "\n")
    return stats


VIEWER_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


def split_connect(values: Sequence[str]) -> tuple[list[str], str | None]:
    """``--connect`` takes both a viewer URL (``rerun+http://...``) and Zenoh endpoints
    (``tcp/...``): (the Zenoh endpoints, the viewer URL or None). Two viewer URLs are an error."""
    viewers = [v for v in values if v.startswith(VIEWER_SCHEMES)]
    if len(viewers) > 1:
        raise ValueError(f"--connect: one viewer URL at most, got {', '.join(viewers)}")
    return [v for v in values if v not in viewers], (viewers[0] if viewers else None)


def add_args(parser: argparse.ArgumentParser) -> None:
    """``fleet record``'s own flags; ``--connect URL`` is the Zenoh flag, see split_connect."""
    parser.add_argument("--out", metavar="FILE.rrd", help="write the recording to this file")
    parser.add_argument("--spawn", action="store_true", help="open a live viewer")
    parser.add_argument(
        "--stats",
        metavar="FILE.json",
        help="write what was recorded, and the recorder's CPU share, to this file at the end",
    )
    parser.add_argument(
        "--team",
        metavar="FILE",
        help="scenario or fleet file: the robots' order and d (default: robots from the first "
        f"frame, d = {DEFAULT_D:g} m)",
    )
