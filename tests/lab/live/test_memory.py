"""What ``fleet up``'s monitor and ``fleet record`` hold does not grow with the run (issue 12).

Synthetic flows of N and 10 N frames (with every agent's command and telemetry) go through a
``FlowLog`` pumped as ``fleet up`` pumps it, and through the recorder's feed. A monitor that
kept a per-frame list (frames, commands, telemetry, metrics) again, or a recorder that kept its
rows or rerun's per-chunk manifest, fails here; the frames themselves must still all be
measured (spooled to disk) and recorded.
"""

from __future__ import annotations

import gc
import math
import tracemalloc
from collections.abc import Iterator
from pathlib import Path

import pytest
import rerun_bindings

from fleet.config.loader import decode_scenario
from fleet.config.schema import Scenario, Team
from fleet.wire import keys
from fleet.wire.messages import Body, Command, Frame, Telemetry, encode
from lab.live import monitor
from lab.live.monitor import FlowLog, live_report
from lab.live.recorder import _Feed
from tests import rrd

SCENARIO = """
name = "memory"
duration = 1000.0
rate = 50.0
[control]
d = 1.0
[[robots]]
id = "a"
pose = [2.0, 0.0, 0.0]
[[robots]]
id = "b"
pose = [-1.0, 1.8, 1.0]
[[robots]]
id = "c"
pose = [-1.0, -1.8, -2.0]
[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [1000.0, 4.0, 0.0]]
"""
IDS = ("a", "b", "c")
FLEET = "mem"
PERIOD = 0.02  # s, 50 Hz
N = 300  # frames: 6 s, more than the monitor's hold
N_RECORDER = 1100  # frames: more than the recorder keeps stamps of (its latencies' window)


class Clock:
    """The monitor's ``time`` module: ``time()`` is the test's wall clock."""

    def __init__(self) -> None:
        self.now = 1000.0

    def time(self) -> float:
        return self.now


@pytest.fixture
def scenario() -> Scenario:
    return decode_scenario(SCENARIO, "memory.toml")


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Clock:
    fake = Clock()
    monkeypatch.setattr(monitor, "time", fake)
    return fake


def frame(k: int) -> Frame:
    bodies = []
    for i, rid in enumerate(IDS):
        a = 2.0 * math.pi * i / 3 + 0.01 * k
        bodies.append(Body(id=rid, kind="robot", x=2.0 * math.cos(a), y=2.0 * math.sin(a), yaw=a))
    bodies.append(Body(id="t1", kind="target", x=0.004 * k, y=0.0))
    return Frame(seq=k, stamp=k * PERIOD, bodies=bodies, sent=1000.0 + k * PERIOD)


def telemetry(rid: str, k: int) -> Telemetry:
    return Telemetry(
        robot=rid, seq=k, frame_seq=k, stamp=k * PERIOD, status="ok", a_rot=0.1, v=0.1, w=0.2
    )


def feed_monitor(flow: FlowLog, clock: Clock, frames: range) -> Iterator[int]:
    """Publish ``frames`` at 50 Hz of the fake clock, pumping every 5 frames as ``fleet up``
    does every 50 ms; yields the messages held after each pump."""
    for k in frames:
        clock.now = 1000.0 + k * PERIOD
        flow.on_frame(keys.frame(FLEET), encode(frame(k)))
        for rid in IDS:
            cmd = Command(seq=k, stamp=k * PERIOD, frame_seq=k, v=0.1, w=0.2)
            flow.on_command(rid, keys.cmd(FLEET, rid), encode(cmd))
            flow.on_telemetry(rid, keys.telemetry(FLEET, rid), encode(telemetry(rid, k)))
        if k % 5 == 4:
            flow.pump()
            yield flow.held


def traced_after(flow: FlowLog, clock: Clock, frames: range) -> tuple[int, int]:
    """(the largest number of messages held, Python memory traced at the end, bytes)."""
    most = max(feed_monitor(flow, clock, frames))
    gc.collect()
    return most, tracemalloc.get_traced_memory()[0]


def test_the_monitor_holds_the_same_after_10n_frames_as_after_n(
    scenario: Scenario, clock: Clock, tmp_path: Path
) -> None:
    flow = FlowLog()
    flow.measure(scenario, tmp_path)
    tracemalloc.start()
    try:
        # from 2 N on: every seq held is past the small ints Python never allocates
        held_n, memory_n = traced_after(flow, clock, range(2 * N))
        held_10n, memory_10n = traced_after(flow, clock, range(2 * N, 10 * N))
    finally:
        tracemalloc.stop()
    # What is held is one hold (5 s, 250 frames) of frames, commands and telemetry ...
    per_frame = 1 + 2 * len(IDS)
    bound = (monitor.HOLD / PERIOD + 10) * per_frame
    assert 0 < held_n <= bound
    assert held_10n <= bound
    # ... and no more Python memory: 2400 more frames kept as decoded Frames alone would be
    # about 2 MB; a list of one float per frame (latencies) would be 77 kB.
    assert memory_10n - memory_n < 30_000
    # Every frame older than the hold was measured, its row on disk.
    measure = flow._measure
    assert measure is not None
    assert measure.spool.rows == flow.frames_received
    assert flow.frames_received >= 10 * N - monitor.HOLD / PERIOD - 10
    report, series = live_report(scenario, {}, flow, speed=1.0, restarts={})
    assert report.frames_received == 10 * N
    assert report.steps == 10 * N
    assert len(series.times) == 10 * N
    assert report.frames_missed == dict.fromkeys(IDS, 0)


def test_the_spool_is_removed_after_the_report(
    scenario: Scenario, clock: Clock, tmp_path: Path
) -> None:
    flow = FlowLog()
    flow.measure(scenario, tmp_path)
    list(feed_monitor(flow, clock, range(N)))
    assert any(p.name.startswith("spool-") for p in tmp_path.iterdir())
    report, series = live_report(scenario, {}, flow, speed=1.0, restarts={})
    assert report.steps == N
    assert float(series.times[-1]) == pytest.approx((N - 1) * PERIOD)
    assert list(tmp_path.iterdir()) == []


def test_a_message_for_a_frame_already_measured_is_late_and_dropped(
    scenario: Scenario, clock: Clock, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    flow = FlowLog()
    flow.measure(scenario, tmp_path)
    list(feed_monitor(flow, clock, range(N)))
    assert flow.frames_received > 0  # frame 0 was measured 5 s after it came
    cmd = Command(seq=0, stamp=0.0, frame_seq=0, v=9.0, w=9.0)
    flow.on_command("a", keys.cmd(FLEET, "a"), encode(cmd))
    flow.pump()
    assert flow.late == 1
    _, series = live_report(scenario, {}, flow, speed=1.0, restarts={})
    assert series.commands[0, 0].tolist() == [0.1, 0.2]
    assert "1 messages came more than 5 s after" in caplog.text


# ---- the recorder -------------------------------------------------------------------------


def feed_recorder(feed: _Feed, frames: range) -> None:
    for k in frames:
        feed.frame(keys.frame(FLEET), encode(frame(k)))
        feed.release()
        for rid in IDS:
            feed.telemetry_sample(keys.telemetry(FLEET, rid), encode(telemetry(rid, k)))


def recorder_held(feed: _Feed) -> int:
    """Rows and per-frame entries the recorder's feed and logger hold."""
    logger = feed.logger
    assert logger is not None
    rows = sum(len(column) for column in logger._table.cells.values())
    kept = len(logger._stamps) + len(logger._goals) + len(logger._a_rot_seen)
    return rows + kept + len(feed._sent) + len(feed._held)


def test_the_recorder_holds_the_same_after_3n_frames_as_after_n(
    scenario: Scenario, tmp_path: Path
) -> None:
    out = tmp_path / "run.rrd"
    feed = _Feed(Team.of(scenario), 1.0, out, False, None)
    feed_recorder(feed, range(N_RECORDER))
    held_n = recorder_held(feed)
    feed_recorder(feed, range(N_RECORDER, 3 * N_RECORDER))
    held_3n = recorder_held(feed)
    assert feed.logger is not None
    feed.logger.flush(final=True)
    assert held_n > 0
    assert held_3n <= held_n + 100  # the phase of the flush window: 50 frames at most
    # rerun's file sink writes no footer, whose manifest of every chunk it would hold until
    # the end; the file still has every frame.
    assert not rerun_bindings.check_for_rrd_footer(str(out))
    seqs: set[int] = set()
    for batch in rrd._batches(out, "world/robots"):
        seqs.update(batch.column("frame").to_pylist())
    assert seqs == set(range(3 * N_RECORDER))
