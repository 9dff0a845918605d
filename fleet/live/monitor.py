"""What actually flowed through a live run, and the report computed from it.

``FlowLog`` is fed by Zenoh callbacks (frames, commands, telemetry) in the process that runs
``fleet up``; ``live_report`` turns it into the same metrics as ``fleet eval`` plus transport
figures: latency from a frame's publication by the bridge (its ``sent`` stamp) to the moment
the last agent's command for that frame arrives here, and frames each agent missed.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import msgspec
import numpy as np

from fleet.config.schema import Scenario
from fleet.control.formation import reference_positions
from fleet.eval.metrics import FrameMeter, FrameMetrics, Report, record_run, summarize
from fleet.eval.series import FloatArray, RunSeries, velocity_norm
from fleet.wire.messages import Command, Frame, Inbox, Telemetry

_PEEK = msgspec.msgpack.Decoder(Frame)


class LiveReport(Report, frozen=True, kw_only=True):
    """``fleet up``'s report.json: the evaluator's metrics from what flowed, and transport."""

    speed: float
    frames_received: int
    latency_ms_p50: float
    latency_ms_p99: float
    latency_ms_max: float
    frames_missed: dict[str, int]
    a_rot_mismatch_frames: int
    dropped_messages: int
    agents_restarted: dict[str, int]


@dataclass
class FlowLog:
    """Fed by Zenoh callbacks, which only note the arrival time and the payload: decoding
    waits for ``settle``, after the run, so that the monitor takes as little CPU as possible
    from the agents it measures."""

    frames: dict[int, tuple[float, Frame]] = field(default_factory=dict)
    commands: dict[tuple[int, str], tuple[float, Command]] = field(default_factory=dict)
    a_rot: dict[int, dict[str, float]] = field(default_factory=dict)
    frame_inbox: Inbox[Frame] = field(default_factory=lambda: Inbox(Frame))
    cmd_inbox: Inbox[Command] = field(default_factory=lambda: Inbox(Command))
    telemetry_inbox: Inbox[Telemetry] = field(default_factory=lambda: Inbox(Telemetry))
    _raw: list[tuple[str, float, str, str, bytes]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def on_frame(self, key: str, payload: bytes) -> None:
        self._raw.append(("frame", time.time(), "", key, payload))

    def on_command(self, robot: str, key: str, payload: bytes) -> None:
        self._raw.append(("cmd", time.time(), robot, key, payload))

    def on_telemetry(self, robot: str, key: str, payload: bytes) -> None:
        self._raw.append(("telemetry", time.time(), robot, key, payload))

    def newest_frame(self) -> Frame | None:
        """The last frame that arrived, decoded apart from the run's counts (progress lines)."""
        for kind, _, _, _, payload in reversed(self._raw[-200:]):
            if kind == "frame":
                try:
                    return _PEEK.decode(payload)
                except (msgspec.DecodeError, msgspec.ValidationError):
                    return None
        return None

    def settle(self) -> None:
        """Decode what arrived (list.append is atomic, so callbacks may still be running)."""
        with self._lock:
            raw, self._raw = self._raw, []
            for kind, at, robot, key, payload in raw:
                if kind == "frame":
                    frame = self.frame_inbox.decode(key, payload)
                    if frame is not None:
                        self.frames.setdefault(frame.seq, (at, frame))
                elif kind == "cmd":
                    cmd = self.cmd_inbox.decode(key, payload)
                    if cmd is not None and cmd.frame_seq >= 0:
                        self.commands.setdefault((cmd.frame_seq, robot), (at, cmd))
                else:
                    tel = self.telemetry_inbox.decode(key, payload)
                    if tel is not None and tel.status == "ok":
                        self.a_rot.setdefault(tel.frame_seq, {})[robot] = tel.a_rot

    @property
    def dropped(self) -> int:
        return self.frame_inbox.dropped + self.cmd_inbox.dropped + self.telemetry_inbox.dropped


def _percentile_ms(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) * 1e3 if values else math.nan


def frame_arrays(frame: Frame, ids: Sequence[str]) -> tuple[FloatArray, FloatArray]:
    """(robots (n_r, 3) in ``ids`` order, NaN rows for robots not seen; seen targets (n, 2))."""
    index = {rid: k for k, rid in enumerate(ids)}
    robots = np.full((len(ids), 3), np.nan)
    targets = []
    for body in frame.bodies:
        if not body.valid:
            continue
        if body.kind == "robot" and body.id in index:
            robots[index[body.id]] = (body.x, body.y, body.yaw)
        elif body.kind == "target":
            targets.append((body.x, body.y))
    return robots, np.asarray(targets, dtype=np.float64).reshape(-1, 2)


def live_report(
    scenario: Scenario,
    params_gains: dict[str, float],
    flow: FlowLog,
    *,
    speed: float,
    restarts: dict[str, int],
) -> tuple[LiveReport, RunSeries]:
    """Metrics of the frames that flowed, with the commands each agent sent for them, and the
    per-frame series of the measured frames (every robot and a target seen)."""
    ids = [r.id for r in scenario.robots]
    index = {rid: k for k, rid in enumerate(ids)}
    flow.settle()
    with flow._lock:
        frames = sorted(flow.frames.items())
        commands = dict(flow.commands)
        a_rot = {k: dict(v) for k, v in flow.a_rot.items()}
    if not frames:
        raise RuntimeError("no frame reached the monitor: nothing to report")
    meter = FrameMeter(reference_positions(len(ids), scenario.control.d0), scenario.control.d)
    metrics: list[FrameMetrics] = []
    applied = np.zeros((len(frames), len(ids), 2))
    kept_robots: list[FloatArray] = []
    kept_targets: list[FloatArray] = []
    times: list[float] = []
    rotations: list[float] = []
    latencies: list[float] = []
    missed = dict.fromkeys(ids, 0)
    n_t = len(scenario.targets)
    for seq, (_, frame) in frames:
        robots, targets = frame_arrays(frame, ids)
        if np.isnan(robots).any() or len(targets) == 0:
            continue  # a frame without every robot or any target is not measured
        kept = len(metrics)
        metrics.append(meter(robots, targets))
        arrivals = []
        for rid in ids:
            got = commands.get((seq, rid))
            if got is None:
                missed[rid] += 1
                continue
            arrivals.append(got[0])
            applied[kept, index[rid]] = (got[1].v, got[1].w)
        if len(arrivals) == len(ids) and frame.sent > 0.0:
            latencies.append(max(arrivals) - frame.sent)
        times.append(frame.stamp)
        kept_robots.append(robots)
        padded = np.full((n_t, 2), np.nan)
        padded[: min(len(targets), n_t)] = targets[:n_t]
        kept_targets.append(padded)
        rotations.append(next(iter(a_rot[seq].values())) if a_rot.get(seq) else math.nan)
    if not metrics:
        raise RuntimeError("no complete frame (every robot and a target) reached the monitor")
    mismatched = sum(
        1 for values in a_rot.values() if len(values) > 1 and _spread(list(values.values())) > 1e-9
    )
    record = record_run(metrics, applied[: len(metrics)], scenario.rate)
    base = summarize(
        record,
        scenario=scenario.name,
        method=scenario.control.method,
        robot_ids=ids,
        n_t=n_t,
        d=scenario.control.d,
        duration=scenario.duration,
        gains=params_gains,
    )
    report = LiveReport(
        **msgspec.structs.asdict(base),
        speed=speed,
        frames_received=len(frames),
        latency_ms_p50=_percentile_ms(latencies, 50),
        latency_ms_p99=_percentile_ms(latencies, 99),
        latency_ms_max=max(latencies) * 1e3 if latencies else math.nan,
        frames_missed=missed,
        a_rot_mismatch_frames=mismatched,
        dropped_messages=flow.dropped,
        agents_restarted=restarts,
    )
    series = RunSeries(
        scenario=scenario.name,
        method=scenario.control.method,
        d=scenario.control.d,
        robot_ids=ids,
        times=np.asarray(times),
        robots=np.asarray(kept_robots),
        targets=np.asarray(kept_targets),
        commands=record.commands,
        e_A=record.e_A,
        e_Amax=record.e_Amax,
        a_rot=np.asarray(rotations),
        clearance=record.clearance,
        V=velocity_norm(record.commands),
    )
    return report, series


def _spread(angles: list[float]) -> float:
    ref = angles[0]
    return max(abs(math.remainder(a - ref, 2 * math.pi)) for a in angles)
