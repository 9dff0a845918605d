"""What actually flowed through a live run, and the report computed from it.

``FlowLog`` is fed by Zenoh callbacks (frames, commands, telemetry) in the process that runs
``fleet up``; ``live_report`` turns it into the same metrics as ``fleet eval`` plus transport
figures: latency from a frame's publication by the bridge (its ``sent`` stamp) to the moment
the last agent's command for that frame arrives here, and frames each agent missed.

The metrics are those of the measured frames (every robot and a target seen), as the lockstep
evaluator takes them: contacts with each body's own radius, the arena and the obstacles of the
scenario, e_c, and e_A against the reference in the slots the agents use, which for ``order =
"angular"`` come from the first measured frame (:func:`fleet.control.agent.first_frame_slots`:
the first frame with every robot, the one each agent builds its step at). The safety filter's
figures come from the agents' telemetry of those frames.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import msgspec
import numpy as np

from fleet.config.schema import Scenario
from fleet.control.agent import first_frame_slots
from fleet.control.formation import reference_positions
from fleet.eval.metrics import FrameMeter, FrameMetrics, Report, record_run, summarize
from fleet.eval.series import FloatArray, RunSeries, scene_fields, velocity_norm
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
    slots: list[int] | None  # the formation slot of each robot (None: the list order)
    slot_mismatch: list[str]  # agents whose first answered frame gives other slots


@dataclass
class FlowLog:
    """Fed by Zenoh callbacks, which only note the arrival time and the payload: decoding
    waits for ``settle``, after the run, so that the monitor takes as little CPU as possible
    from the agents it measures."""

    frames: dict[int, tuple[float, Frame]] = field(default_factory=dict)
    commands: dict[tuple[int, str], tuple[float, Command]] = field(default_factory=dict)
    a_rot: dict[int, dict[str, float]] = field(default_factory=dict)
    # frame seq -> robot -> (safety_active, safety_infeasible) of its ok telemetry
    safety: dict[int, dict[str, tuple[bool, bool]]] = field(default_factory=dict)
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
                        self.safety.setdefault(tel.frame_seq, {})[robot] = (
                            tel.safety_active,
                            tel.safety_infeasible,
                        )

    @property
    def dropped(self) -> int:
        return self.frame_inbox.dropped + self.cmd_inbox.dropped + self.telemetry_inbox.dropped


def _percentile_ms(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) * 1e3 if values else math.nan


def frame_arrays(frame: Frame, ids: Sequence[str]) -> tuple[FloatArray, FloatArray]:
    """(robots (n_r, 3) in ``ids`` order, NaN rows for robots not seen; seen targets (n, 2)).

    Read as an agent reads a frame (robot_agent.frames): the first body with a robot's id
    counts, and only valid bodies are seen; targets in frame order."""
    robots, targets, _ = _frame_rows(frame, ids)
    return robots, targets


def _frame_rows(frame: Frame, ids: Sequence[str]) -> tuple[FloatArray, FloatArray, list[str]]:
    """:func:`frame_arrays` and the ids of the seen targets, in the same order."""
    index = {rid: k for k, rid in enumerate(ids)}
    robots = np.full((len(ids), 3), np.nan)
    targets = []
    target_ids = []
    seen: set[str] = set()
    for body in frame.bodies:
        if body.kind == "target":
            if body.valid:
                targets.append((body.x, body.y))
                target_ids.append(body.id)
            continue
        if body.id not in index or body.id in seen:
            continue
        seen.add(body.id)
        if body.valid:
            robots[index[body.id]] = (body.x, body.y, body.yaw)
    return robots, np.asarray(targets, dtype=np.float64).reshape(-1, 2), target_ids


def run_meter(scenario: Scenario, slots: Sequence[int] | None) -> FrameMeter:
    """The lockstep evaluator's meter for ``scenario`` with the formation ``slots`` in use:
    each robot's body radius, the default target radius, the arena and the obstacles."""
    reference = reference_positions(len(scenario.robots), scenario.control.d0)
    return FrameMeter(
        reference if slots is None else reference[list(slots)],
        scenario.control.d,
        body_radii=scene_fields(scenario)["body_radii"],
        target_radius=scenario.safety.target_radius,
        arena=None if scenario.arena is None else scenario.arena.bounds,
        obstacles=tuple((o.center[0], o.center[1], o.radius) for o in scenario.obstacles),
    )


def target_radii(scenario: Scenario) -> dict[str, float]:
    """Each target's body radius by id (``[safety] target_radius`` where it gives none)."""
    default = scenario.safety.target_radius
    return {t.id: t.radius if t.radius is not None else default for t in scenario.targets}


def _radii_of(ids: Sequence[str], radii: Mapping[str, float], default: float) -> FloatArray:
    return np.array([radii.get(t, default) for t in ids], dtype=np.float64)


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
        safety = {k: dict(v) for k, v in flow.safety.items()}
    if not frames:
        raise RuntimeError("no frame reached the monitor: nothing to report")
    measured = []
    for seq, (_, frame) in frames:
        robots, targets, seen_targets = _frame_rows(frame, ids)
        if not (np.isnan(robots).any() or len(targets) == 0):
            measured.append((seq, frame, robots, targets, seen_targets))
    # a frame without every robot or any target is not measured
    if not measured:
        raise RuntimeError("no complete frame (every robot and a target) reached the monitor")
    order = scenario.control.order
    _, _, first_robots, first_targets, _ = measured[0]
    slots = first_frame_slots(order, first_robots.tolist(), first_targets.tolist())
    meter = run_meter(scenario, slots)
    radii, default_radius = target_radii(scenario), scenario.safety.target_radius
    n_r, n_t = len(ids), len(scenario.targets)
    metrics: list[FrameMetrics] = []
    applied = np.zeros((len(measured), n_r, 2))
    active = np.zeros((len(measured), n_r), dtype=bool)
    infeasible = np.zeros((len(measured), n_r), dtype=bool)
    told = np.zeros((len(measured), n_r), dtype=bool)  # an ok telemetry says what the filter did
    kept_robots: list[FloatArray] = []
    kept_targets: list[FloatArray] = []
    times: list[float] = []
    rotations: list[float] = []
    latencies: list[float] = []
    missed = dict.fromkeys(ids, 0)
    for kept, (seq, frame, robots, targets, seen_targets) in enumerate(measured):
        metrics.append(meter(robots, targets, _radii_of(seen_targets, radii, default_radius)))
        arrivals = []
        for rid in ids:
            got = commands.get((seq, rid))
            if got is None:
                missed[rid] += 1
                continue
            arrivals.append(got[0])
            applied[kept, index[rid]] = (got[1].v, got[1].w)
        for rid, (on, stuck) in safety.get(seq, {}).items():
            if rid in index:
                k = index[rid]
                told[kept, k], active[kept, k], infeasible[kept, k] = True, on, stuck
        if len(arrivals) == len(ids) and frame.sent > 0.0:
            latencies.append(max(arrivals) - frame.sent)
        times.append(frame.stamp)
        kept_robots.append(robots)
        padded = np.full((n_t, 2), np.nan)
        padded[: min(len(targets), n_t)] = targets[:n_t]
        kept_targets.append(padded)
        rotations.append(next(iter(a_rot[seq].values())) if a_rot.get(seq) else math.nan)
    mismatched = sum(
        1 for values in a_rot.values() if len(values) > 1 and _spread(list(values.values())) > 1e-9
    )
    record = record_run(metrics, applied, scenario.rate, active, infeasible)
    base = summarize(
        record,
        scenario=scenario.name,
        method=scenario.control.method,
        robot_ids=ids,
        n_t=n_t,
        d=scenario.control.d,
        duration=scenario.duration,
        gains=params_gains,
        order=order,
        safety=scenario.safety.enabled,
    )
    fields = msgspec.structs.asdict(base)
    # Of the agent steps whose telemetry came: a lost telemetry message is no step without
    # the filter (the lockstep evaluator knows every step; here they are the same when all came).
    fields["filter_active"] = float(active[told].mean()) if told.any() else 0.0
    report = LiveReport(
        **fields,
        speed=speed,
        frames_received=len(frames),
        latency_ms_p50=_percentile_ms(latencies, 50),
        latency_ms_p99=_percentile_ms(latencies, 99),
        latency_ms_max=max(latencies) * 1e3 if latencies else math.nan,
        frames_missed=missed,
        a_rot_mismatch_frames=mismatched,
        dropped_messages=flow.dropped,
        agents_restarted=restarts,
        slots=None if slots is None else list(slots),
        slot_mismatch=_slot_mismatch(order, slots, ids, dict(frames), a_rot),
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
        **scene_fields(scenario),
    )
    return report, series


def _slot_mismatch(
    order: str,
    slots: tuple[int, ...] | None,
    ids: Sequence[str],
    frames: Mapping[int, tuple[float, Frame]],
    a_rot: Mapping[int, Mapping[str, float]],
) -> list[str]:
    """The robots whose agent built its step (``order = "angular"``) at a frame that gives
    other slots than the monitor's: its first frame with an ok telemetry (before it, the agent
    answers "missing"), when that frame reached the monitor with every robot."""
    if order == "listed":
        return []
    first: dict[str, int] = {}
    for seq in sorted(a_rot):
        for rid in a_rot[seq]:
            first.setdefault(rid, seq)
    out = []
    for rid in ids:
        at = first.get(rid)
        if at is None or at not in frames:
            continue
        robots, targets, _ = _frame_rows(frames[at][1], ids)
        if np.isnan(robots).any() or len(targets) == 0:
            continue
        if first_frame_slots("angular", robots.tolist(), targets.tolist()) != slots:
            out.append(rid)
    return out


def _spread(angles: list[float]) -> float:
    ref = angles[0]
    return max(abs(math.remainder(a - ref, 2 * math.pi)) for a in angles)
