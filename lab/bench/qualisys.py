"""``fleet bench qualisys``: how fast the qualisys source reconnects, backs off and stops.

The details are in docs/runtime.md, "`lab/bench/qualisys.py`".
"""

from __future__ import annotations

import itertools
import re
import statistics
import tempfile
import threading
import time
from pathlib import Path
from signal import SIGTERM

from fleet.config.rig import Rig, load_rig
from fleet.node.zsession import child_args
from fleet.wire.messages import Frame
from lab.bench.children import Children, local_router, wait_for_value, wait_until
from lab.bench.qtm_emulator import Pose, QtmEmulator
from lab.bench.transport import free_port
from mocap_bridge.qualisys_source import BACKOFF, QualisysSource

_BOUND = 60.0  # s: how long any one thing may take before the benchmark gives up
RIG = """
name = "qtm-bench"
rate = 50.0
[transform]
units = "mm"
[[bodies]]
name = "tb3_1"
id = "r1"
[[bodies]]
name = "helmet_a"
id = "t1"
kind = "target"
"""
BODIES = ["tb3_1", "helmet_a"]


def _still(k: int, t: float) -> list[Pose | None]:
    return [Pose(1000.0, 2000.0, 0.0, 0.5), Pose(0.0, 0.0)]


class _Sink:
    """Each frame's arrival (monotonic) and each log line with its time."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.frames: list[tuple[float, Frame]] = []
        self.lines: list[tuple[float, str]] = []

    def frame(self, frame: Frame) -> None:
        with self._lock:
            self.frames.append((time.monotonic(), frame))

    def log(self, line: str) -> None:
        with self._lock:
            self.lines.append((time.monotonic(), line))

    def frames_after(self, since: float) -> list[tuple[float, Frame]]:
        with self._lock:
            return [(t, f) for t, f in self.frames if t > since]

    def said(self, pattern: str) -> list[tuple[float, str]]:
        with self._lock:
            return [(t, line) for t, line in self.lines if re.search(pattern, line)]


def _ended_by_close(source: QualisysSource) -> float:
    """Close ``source``; s until its thread had ended."""
    t0 = time.monotonic()
    source.close()
    wait_until(lambda: source.finished, _BOUND, "the source's thread to end")
    return time.monotonic() - t0


def _connected_run(rig: Rig) -> dict[str, float]:
    sink = _Sink()
    with QtmEmulator(BODIES, _still, rate=50.0) as emu:
        source = QualisysSource("127.0.0.1", emu.port, rig, log=sink.log)
        source.start(sink.frame)
        wait_until(lambda: len(sink.frames) >= 50, _BOUND, "50 frames")
        dropped = time.monotonic()
        emu.drop()
        wait_until(lambda: emu.connections >= 2, _BOUND, "the reconnect")
        # the first frame of the new connection: its number jumped by the frames missed

        def first_after() -> float | None:
            frames = sink.frames_after(0.0)
            jumps = [
                tb
                for (_, a), (tb, b) in itertools.pairwise(frames)
                if tb > dropped and b.mocap_frame > a.mocap_frame + 1
            ]
            return min(jumps, default=None)

        back = wait_for_value(first_after, _BOUND, "a frame after the reconnect")
        wait_until(lambda: len(sink.frames_after(back)) >= 25, _BOUND, "frames flowing again")
        closed = _ended_by_close(source)
    return {"reconnect_s": round(back - dropped, 3), "close_streaming_ms": round(closed * 1e3, 2)}


def _unreachable_run(rig: Rig) -> dict[str, float]:
    sink = _Sink()
    source = QualisysSource("127.0.0.1", free_port(), rig, log=sink.log, backoff=(0.1, 0.4))
    source.start(sink.frame)
    pattern = r"cannot connect to QTM .*; next attempt in ([\d.]+) s$"
    wait_until(lambda: len(sink.said(pattern)) >= 5, _BOUND, "5 failed attempts")
    _ended_by_close(source)
    failed = sink.said(pattern)[:5]
    waits = [float(re.findall(pattern, line)[0]) for _, line in failed]
    gaps = [b - a for (a, _), (b, _) in itertools.pairwise(failed)]
    over = [gap - wait for gap, wait in zip(gaps, waits[:-1], strict=True)]
    idle_sink = _Sink()
    idle = QualisysSource("127.0.0.1", free_port(), rig, log=idle_sink.log, backoff=(5.0, 5.0))
    idle.start(idle_sink.frame)
    wait_until(lambda: bool(idle_sink.said("next attempt in 5 s")), _BOUND, "the first wait")
    return {
        "backoff_overshoot_ms": round(max(over) * 1e3, 3),
        "close_waiting_ms": round(_ended_by_close(idle) * 1e3, 2),
    }


def _bridge_run(router: str, rig_path: Path, n: int) -> dict[str, float]:
    with Children() as kids:
        bridge = kids.start(
            "-m",
            "mocap_bridge",
            "--source",
            "qualisys",
            f"127.0.0.1:{free_port()}",
            "--rig",
            str(rig_path),
            *child_args(router, f"benchqtm{n}"),
        )
        wait_until(
            lambda: bridge.output().count("cannot connect to QTM") >= 2, _BOUND, "2 attempts"
        )
        t0 = time.monotonic()
        bridge.signal(SIGTERM)
        bridge.proc.wait(_BOUND)
        return {"bridge_sigterm_s": round(time.monotonic() - t0, 3)}


def bench_qualisys(repeats: int = 3) -> dict[str, object]:
    """The figures of the module doc, each the median over ``repeats`` runs."""
    with tempfile.TemporaryDirectory() as tmp, local_router() as (router, _session):
        rig_path = Path(tmp) / "rig.toml"
        rig_path.write_text(RIG)
        rig = load_rig(rig_path)
        runs = [
            _connected_run(rig) | _unreachable_run(rig) | _bridge_run(router, rig_path, n)
            for n in range(repeats)
        ]
    return {
        "repeats": repeats,
        "rate_hz": 50.0,
        "first_backoff_s": BACKOFF[0],
        "median": {name: round(statistics.median(r[name] for r in runs), 3) for name in runs[0]},
        "runs": runs,
    }
