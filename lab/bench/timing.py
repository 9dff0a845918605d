"""``fleet bench timing``: the processes' wall-clock figures, which the tests check only as
behaviour (it stops, it ticks, it waits), never as a time.

The details are in docs/runtime.md, "`lab/bench/timing.py`".
"""

from __future__ import annotations

import contextlib
import itertools
import statistics
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from signal import SIGINT, SIGKILL

import msgspec
import numpy as np
import zenoh

from fleet.config.loader import decode_scenario
from fleet.node.loop import StopFlag, Ticker
from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import Command, Frame
from lab.bench.children import Children, local_router, wait_for_value
from lab.bench.transport import team_scenario
from sim.process import CommandSink, SimStats
from sim.world import SimWorld

_BOUND = 60.0  # s: how long any one thing may take before the benchmark gives up


class _Token:
    """The changes of one liveliness token, with the monotonic time each was seen."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._lock = threading.Lock()
        self.changes: list[tuple[float, bool]] = []

        def on(sample: zenoh.Sample) -> None:
            with self._lock:
                self.changes.append((time.monotonic(), sample.kind == zenoh.SampleKind.PUT))

        self._subs = contextlib.ExitStack()
        self._subs.enter_context(session.liveliness().declare_subscriber(key, on, history=True))

    def after(self, since: float, alive: bool) -> float | None:
        with self._lock:
            return next((t for t, a in self.changes if t >= since and a is alive), None)

    def close(self) -> None:
        self._subs.close()


class _Samples:
    """Every sample on a key, decoded as ``kind``."""

    def __init__(self, session: zenoh.Session, key: str, kind: type[msgspec.Struct]) -> None:
        self._lock = threading.Lock()
        self.items: list[msgspec.Struct] = []
        decoder = msgspec.msgpack.Decoder(kind)

        def on(sample: zenoh.Sample) -> None:
            item = decoder.decode(sample.payload.to_bytes())
            with self._lock:
                self.items.append(item)

        self._subs = contextlib.ExitStack()
        self._subs.enter_context(session.declare_subscriber(key, on))

    def snapshot(self) -> list[msgspec.Struct]:
        with self._lock:
            return list(self.items)

    def close(self) -> None:
        self._subs.close()


def _median(runs: list[dict[str, float]]) -> dict[str, float]:
    return {name: round(statistics.median(r[name] for r in runs), 3) for name in runs[0]}


def _agent_run(router: str, session: zenoh.Session, scenario: Path, n: int) -> dict[str, float]:
    fleet = f"benchtime-agent{n}"
    token = _Token(session, keys.alive(fleet, "r1"))
    cmds = _Samples(session, keys.cmd(fleet, "r1"), Command)
    args = ["-m", "robot_agent", str(scenario), "--robot", "r1", *child_args(router, fleet)]
    try:
        with Children() as kids:
            spawned = time.monotonic()
            agent = kids.start(*args)
            up = wait_for_value(lambda: token.after(spawned, alive=True), _BOUND, "a token")
            wait_for_value(lambda: len(cmds.snapshot()) >= 51 or None, _BOUND, "51 commands")
            sent = [c.sent for c in cmds.snapshot() if isinstance(c, Command)][:51]
            period = statistics.median(b - a for a, b in itertools.pairwise(sent))
            stopping = time.monotonic()
            agent.signal(SIGINT)
            agent.proc.wait(_BOUND)
            stopped = time.monotonic()
            gone = wait_for_value(lambda: token.after(stopping, alive=False), _BOUND, "gone")
            killed = kids.start(*args)
            again = time.monotonic()
            wait_for_value(lambda: token.after(again, alive=True), _BOUND, "the second token")
            killing = time.monotonic()
            killed.signal(SIGKILL)
            dead = wait_for_value(lambda: token.after(killing, alive=False), _BOUND, "gone")
    finally:
        token.close()
        cmds.close()
    return {
        "start_s": round(up - spawned, 3),
        "stale_period_ms": round(period * 1e3, 3),
        "stop_s": round(stopped - stopping, 3),
        "token_gone_s": round(gone - stopping, 3),
        "killed_token_gone_s": round(dead - killing, 3),
    }


def _sim_run(router: str, session: zenoh.Session, scenario: Path, n: int) -> dict[str, float]:
    """One sim run of 40 frames; its frame period from its own stamps, and the frames seen."""
    fleet = f"benchtime-sim{n}"
    truth = _Samples(session, keys.truth(fleet), Frame)
    try:
        with Children() as kids:
            sim = kids.start("-m", "sim", str(scenario), "--speed", "4", *child_args(router, fleet))
            sim.proc.wait(_BOUND)
            time.sleep(0.2)  # the last frames in flight
        frames = [f for f in truth.snapshot() if isinstance(f, Frame)]
    finally:
        truth.close()
    period = (frames[-1].sent - frames[0].sent) / (frames[-1].seq - frames[0].seq)
    return {"frame_period_ms": round(period * 1e3, 3), "frames": len(frames)}


def _frame_wait_ms() -> float:
    text = team_scenario(3, 1.0, rate=20.0)
    sink = CommandSink(
        SimWorld.from_scenario(decode_scenario(text), 0.5), threading.Lock(), SimStats()
    )
    sink.answered("r1", 2)  # r1 is active and has not answered frame 3
    t0 = time.perf_counter()
    sink.wait_for(3, timeout=0.05)
    return round((time.perf_counter() - t0) * 1e3, 3)


def _ticker_run() -> dict[str, float]:
    stop = StopFlag(install=False)
    ticker = Ticker(0.01)
    ticks = []
    for _ in range(201):
        ticker.wait(stop)
        ticks.append(time.perf_counter())
    intervals = np.diff(ticks) * 1e3
    time.sleep(0.1)  # ten periods behind

    def timed(fn: Callable[[], object]) -> float:
        t0 = time.perf_counter()
        fn()
        return round((time.perf_counter() - t0) * 1e3, 3)

    first = timed(lambda: ticker.wait(stop))
    second = timed(lambda: ticker.wait(stop))
    return {
        "interval_ms_p50": round(float(np.percentile(intervals, 50)), 3),
        "interval_ms_p99": round(float(np.percentile(intervals, 99)), 3),
        "interval_ms_max": round(float(intervals.max()), 3),
        "behind_first_wait_ms": first,
        "behind_second_wait_ms": second,
    }


def bench_timing(repeats: int = 3) -> dict[str, object]:
    """The figures of the module doc, each the median over ``repeats`` runs."""
    with tempfile.TemporaryDirectory() as tmp, local_router() as (router, session):
        agent_scenario = Path(tmp) / "agent.toml"
        agent_scenario.write_text(team_scenario(3, 60.0))
        sim_scenario = Path(tmp) / "sim.toml"
        sim_scenario.write_text(team_scenario(3, 2.0, rate=20.0))
        agents = [_agent_run(router, session, agent_scenario, n) for n in range(repeats)]
        sims = [_sim_run(router, session, sim_scenario, n) for n in range(repeats)]
    waits = [_frame_wait_ms() for _ in range(max(repeats, 5))]
    tickers = [_ticker_run() for _ in range(repeats)]
    return {
        "repeats": repeats,
        "agent": {"rate_hz": 50.0, "median": _median(agents), "runs": agents},
        "sim": {
            "rate_hz": 20.0,
            "speed": 4.0,
            "nominal_period_ms": 12.5,
            "median": _median(sims),
            "runs": sims,
        },
        "frame_wait": {"timeout_ms": 50.0, "median_ms": statistics.median(waits), "runs": waits},
        "ticker": {"period_ms": 10.0, "median": _median(tickers), "runs": tickers},
    }
