"""What actually flowed through a live run, and the report computed from it.

``FlowLog`` is fed by Zenoh callbacks (frames, commands, telemetry) in the process that runs
``fleet up``, measures each frame as the run streams (its row spooled to disk, so that memory
does not grow with the run: docs/runtime.md, Memory), and ``live_report`` turns the rows into
the same metrics as ``fleet eval`` plus transport figures: latency from a frame's publication
by the bridge (its ``sent`` stamp) to the moment the last agent's command for that frame
arrives here, and frames each agent missed.

The details are in docs/runtime.md, "`lab/live/monitor.py`".
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from fleet.config.schema import Scenario
from fleet.control.agent import first_frame_slots
from fleet.control.formation import reference_positions
from fleet.control.types import FloatArray
from fleet.wire.messages import Command, Frame, Inbox, Telemetry
from lab.eval.metrics import (
    Change,
    FrameMeter,
    Reformation,
    Report,
    RunRecord,
    reformations,
    summarize,
)
from lab.eval.series import RunSeries, scene_fields, velocity_norm
from lab.live.spool import Spool

_PEEK = msgspec.msgpack.Decoder(Frame)
# Frames a command or telemetry may run ahead of the newest frame that reached the monitor:
# an agent's answer can overtake its frame on the way here (they come over different links),
# by a frame or two. Messages further ahead are refused. 50 frames is 1 s at 50 Hz, far less
# than HOLD: a message up to AHEAD ahead is measured with the frames around it.
AHEAD = 50

log = logging.getLogger(__name__)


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
    # Each agent's telemetry by status ("ok", "stale", "estopped", "inactive", ...): how much
    # of the run each robot drove, and why it did not.
    statuses: dict[str, dict[str, int]] = msgspec.field(default_factory=dict)
    frames_unformed: int = 0  # frames not measured: fewer than two robots in the active set
    secure: bool = False  # the run went over mutual TLS and the router's access control
    # How the run ended (fleet up): "completed", "interrupted", or "failed: <what died>", and
    # fleet up's exit status; ``duration`` is the sim time of the frames that flowed.
    ended: str = "completed"
    exit_code: int = 0
    frames_lost: int = 0  # frames of the run never measured (never came, or came late)
    refused_messages: int = 0  # commands and telemetry for a frame far ahead (AHEAD): dropped
    late_messages: int = 0  # messages for a frame already measured (more than HOLD late)


HOLD = (
    5.0  # s of wall time a frame's seq waits for its commands and telemetry before it is measured
)


@dataclass
class _Slot:
    """What arrived for one frame seq: the frame, each agent's first command for it and the
    newest ok telemetry of each agent (a_rot, safety_active, safety_infeasible, desired)."""

    opened: float  # wall time of the first arrival
    frame: tuple[float, Frame] | None = None
    commands: dict[str, tuple[float, Command]] = field(default_factory=dict)
    telemetry: dict[str, tuple[float, bool, bool, tuple[float, float], float]] = field(
        default_factory=dict
    )


def _columns(n_r: int, n_t: int) -> dict[str, tuple[type, tuple[int, ...]]]:
    """The spool's row of one measured frame: the series and the per-frame metrics."""
    f8, b1 = np.float64, np.bool_
    return {
        "times": (f8, ()),
        "robots": (f8, (n_r, 3)),
        "targets": (f8, (n_t, 2)),
        "commands": (f8, (n_r, 2)),
        "a_rot": (f8, ()),
        "latency": (f8, ()),  # s from the frame's sent to its last command; NaN: not timed
        "e_A": (f8, ()),
        "e_Amax": (f8, ()),
        "g_error": (f8, (n_r,)),
        "clearance": (f8, (n_r,)),
        "c_error": (f8, (n_r,)),
        "min_robot_distance": (f8, ()),
        "min_target_distance": (f8, ()),
        "contacts": (b1, (4,)),
        "filter_active": (b1, (n_r,)),
        "filter_infeasible": (b1, (n_r,)),
        "filter_slack": (f8, (n_r,)),  # m/s, the violation the filter chose (0: none)
        "told": (b1, (n_r,)),  # an ok telemetry says what the filter did
        "goal_distance": (f8, (n_r,)),  # m, robot to its agent's goal (telemetry); NaN: none
    }


class _Measure:
    """The run's measurement, frame by frame in seq order: each measured frame's row goes to
    the spool, and only counts stay here."""

    def __init__(self, scenario: Scenario, parent: Path | None) -> None:
        self.scenario = scenario
        self.ids = [r.id for r in scenario.robots]
        self.index = {rid: k for k, rid in enumerate(self.ids)}
        self.radii, self.default_radius = target_radii(scenario), scenario.safety.target_radius
        self.n_t = len(scenario.targets)
        self.spool = Spool(_columns(len(self.ids), self.n_t), parent)
        self.meter: FrameMeter | None = None  # at the first measured frame, with its slots
        self.slots: tuple[int, ...] | None = None
        self.missed = dict.fromkeys(self.ids, 0)
        self.first_told: set[str] = set()  # agents whose first ok telemetry was seen
        self.slot_mismatch: set[str] = set()
        self.unformed = 0  # frames not measured: fewer than two robots active
        # Re-formation: the measured rows where the active set changed, and the goals (the
        # agents' telemetry ``desired``) of the last measured frame, to measure the jump.
        self.changes: list[Change] = []
        self._formed: tuple[bool, ...] = (True,) * len(self.ids)
        self._goals: dict[str, tuple[float, float]] = {}

    def add(self, slot: _Slot) -> None:
        """One frame seq, complete or not (a frame without every robot or any target, or no
        frame at all, is not measured)."""
        robots: FloatArray | None = None
        targets: FloatArray | None = None
        seen_targets: list[str] = []
        if slot.frame is not None:
            robots, targets, seen_targets = _frame_rows(slot.frame[1], self.ids)
            if np.isnan(robots).any() or len(targets) == 0:
                robots = targets = None
        if robots is not None and targets is not None and self.meter is None:
            order = self.scenario.control.order
            self.slots = first_frame_slots(order, robots.tolist(), targets.tolist())
            self.meter = run_meter(self.scenario, self.slots)
        self._first_steps(slot, robots, targets)
        if robots is None or targets is None or slot.frame is None or self.meter is None:
            return
        frame = slot.frame[1]
        formed = active_mask(frame, self.ids)
        if formed is not None and sum(formed) < 2:
            self.unformed += 1  # no formation to measure: robots stopped (e-stop, --no-arm)
            return
        m = self.meter(
            robots, targets, _radii_of(seen_targets, self.radii, self.default_radius), formed
        )
        self._note_change(formed, slot)
        n_r = len(self.ids)
        applied = np.zeros((n_r, 2))
        arrivals = []
        for k, rid in enumerate(self.ids):
            got = slot.commands.get(rid)
            if got is None:
                self.missed[rid] += 1
                continue
            arrivals.append(got[0])
            applied[k] = (got[1].v, got[1].w)
        told, active, infeasible = (np.zeros(n_r, dtype=bool) for _ in range(3))
        slack = np.zeros(n_r)
        goal_distance = np.full(n_r, np.nan)
        for rid, (_, on, stuck, goal, relaxed) in slot.telemetry.items():
            if rid in self.index:
                k = self.index[rid]
                told[k], active[k], infeasible[k], slack[k] = True, on, stuck, relaxed
                goal_distance[k] = math.hypot(goal[0] - robots[k, 0], goal[1] - robots[k, 1])
        timed = len(arrivals) == n_r and frame.sent > 0.0
        padded = np.full((self.n_t, 2), np.nan)
        padded[: min(len(targets), self.n_t)] = targets[: self.n_t]
        c_error = m.c_error if m.c_error is not None else np.full(n_r, np.nan)
        self.spool.append(
            times=frame.stamp,
            robots=robots,
            targets=padded,
            commands=applied,
            a_rot=next(iter(slot.telemetry.values()))[0] if slot.telemetry else math.nan,
            latency=max(arrivals) - frame.sent if timed else math.nan,
            e_A=m.e_A,
            e_Amax=m.e_Amax,
            g_error=m.g_error,
            clearance=m.clearance,
            c_error=c_error,
            min_robot_distance=m.min_robot_distance,
            min_target_distance=m.min_target_distance,
            contacts=(m.target_contact, m.robot_contact, m.arena_violation, m.obstacle_contact),
            filter_active=active,
            filter_infeasible=infeasible,
            filter_slack=slack,
            told=told,
            goal_distance=goal_distance,
        )

    def _note_change(self, formed: tuple[bool, ...] | None, slot: _Slot) -> None:
        """Record a change of the active set at the row about to be spooled: the largest move
        of a goal, among the robots active before and after, from the last measured frame's
        goal to this one's (one frame apart: the targets' motion in a frame is in it too)."""
        now = formed if formed is not None else (True,) * len(self.ids)
        goals = {rid: t[3] for rid, t in slot.telemetry.items()}
        if now != self._formed:
            both = [r for k, r in enumerate(self.ids) if now[k] and self._formed[k]]
            jumps = [
                math.dist(goals[r], self._goals[r]) for r in both if r in goals and r in self._goals
            ]
            self.changes.append(Change(self.spool.rows, now, max(jumps, default=math.nan)))
            self._formed = now
        self._goals.update(goals)

    def _first_steps(
        self, slot: _Slot, robots: FloatArray | None, targets: FloatArray | None
    ) -> None:
        """The agents whose first ok telemetry is for this seq built their step (``order =
        "angular"``) from this frame: named when it reached the monitor with every robot and
        gives other slots than the monitor's (before it, an agent answers "missing")."""
        new = [rid for rid in slot.telemetry if rid not in self.first_told]
        self.first_told.update(new)
        if not new or self.scenario.control.order == "listed":
            return
        if robots is None or targets is None:
            return
        if first_frame_slots("angular", robots.tolist(), targets.tolist()) != self.slots:
            self.slot_mismatch.update(new)


@dataclass
class FlowLog:
    """Fed by Zenoh callbacks, which only note the arrival time and the payload (a deque append,
    safe across threads); :meth:`pump` decodes what arrived, gathers it per frame seq and,
    :data:`HOLD` s after a seq's first arrival, measures that frame (in seq order) into the
    spool of :meth:`measure`. What is held is bounded by ``HOLD``, not by the run's length:
    a message for a seq already measured is late, counted and dropped."""

    hold: float = HOLD
    frame_inbox: Inbox[Frame] = field(default_factory=lambda: Inbox(Frame))
    cmd_inbox: Inbox[Command] = field(default_factory=lambda: Inbox(Command))
    telemetry_inbox: Inbox[Telemetry] = field(default_factory=lambda: Inbox(Telemetry))
    frames_received: int = 0  # distinct frame seqs measured (complete or not)
    a_rot_mismatch_frames: int = 0  # seqs whose agents' a_rot disagree
    late: int = 0  # messages for a seq already measured
    refused: int = 0  # commands and telemetry more than AHEAD frames ahead of the newest frame
    first_seq: int | None = None  # the lowest frame seq that arrived (late ones too)
    newest_seq: int = -1  # the highest frame seq that arrived (late ones too)
    statuses: dict[str, dict[str, int]] = field(default_factory=dict)  # robot -> status -> n
    _raw: deque[tuple[str, float, str, str, bytes]] = field(default_factory=deque)
    _newest: bytes | None = None
    _slots: dict[int, _Slot] = field(default_factory=dict)
    _done: int | None = None  # the newest seq measured
    _measure: _Measure | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def measure(self, scenario: Scenario, spool_parent: Path | None = None) -> None:
        """Measure the frames of ``scenario``'s run, spooling their rows to a directory under
        ``spool_parent`` (default: the system's temporary directory). Until it is called,
        frames wait; past ``hold`` they are counted and dropped."""
        if self._measure is None:
            self._measure = _Measure(scenario, spool_parent)

    def on_frame(self, key: str, payload: bytes) -> None:
        self._newest = payload
        self._raw.append(("frame", time.time(), "", key, payload))

    def on_command(self, robot: str, key: str, payload: bytes) -> None:
        self._raw.append(("cmd", time.time(), robot, key, payload))

    def on_telemetry(self, robot: str, key: str, payload: bytes) -> None:
        self._raw.append(("telemetry", time.time(), robot, key, payload))

    def newest_frame(self) -> Frame | None:
        """The last frame that arrived, decoded apart from the run's counts (progress lines)."""
        payload = self._newest
        if payload is None or len(payload) > Inbox.MAX_FRAME_BYTES:  # as the run's counts
            return None
        try:
            return _PEEK.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return None

    def pump(self) -> None:
        """Decode what arrived and measure the seqs older than ``hold`` (and any before them)."""
        with self._lock:
            self._decode()
            cutoff = time.time() - self.hold
            old = [seq for seq, slot in self._slots.items() if slot.opened <= cutoff]
            if old:
                self._finish(max(old))

    def settle(self) -> None:
        """Decode what arrived and measure every seq: the end of the run."""
        with self._lock:
            self._decode()
            if self._slots:
                self._finish(max(self._slots))

    def _decode(self) -> None:
        while self._raw:
            kind, at, robot, key, payload = self._raw.popleft()
            if kind == "frame":
                frame = self.frame_inbox.decode(key, payload)
                if frame is not None:
                    self._note_frame(frame.seq)
                slot = None if frame is None else self._slot(frame.seq, at)
                if frame is not None and slot is not None and slot.frame is None:
                    slot.frame = (at, frame)
            elif kind == "cmd":
                cmd = self.cmd_inbox.decode(key, payload)
                if cmd is not None and self._ahead(cmd.frame_seq):
                    continue
                if cmd is not None and cmd.frame_seq >= 0:
                    slot = self._slot(cmd.frame_seq, at)
                    if slot is not None:
                        slot.commands.setdefault(robot, (at, cmd))
            else:
                tel = self.telemetry_inbox.decode(key, payload)
                if tel is not None and self._ahead(tel.frame_seq):
                    continue
                if tel is not None:
                    counts = self.statuses.setdefault(robot, {})
                    counts[tel.status] = counts.get(tel.status, 0) + 1
                if tel is not None and tel.status == "ok":
                    slot = self._slot(tel.frame_seq, at)
                    if slot is not None:
                        slot.telemetry[robot] = (
                            tel.a_rot,
                            tel.safety_active,
                            tel.safety_infeasible,
                            tel.desired,
                            tel.safety_slack,
                        )

    def _note_frame(self, seq: int) -> None:
        self.newest_seq = max(self.newest_seq, seq)
        self.first_seq = seq if self.first_seq is None else min(self.first_seq, seq)

    def _ahead(self, frame_seq: int) -> bool:
        """Whether a message for ``frame_seq`` runs more than :data:`AHEAD` frames ahead of the
        newest frame that arrived: then it is counted in ``refused`` (and dropped)."""
        if frame_seq > self.newest_seq + AHEAD:
            self.refused += 1
            return True
        return False

    @property
    def frames_span(self) -> int:
        """Frame seqs from the first to the newest that arrived: the frames the run produced
        while the monitor listened (0 before any)."""
        return 0 if self.first_seq is None else self.newest_seq - self.first_seq + 1

    @property
    def frames_lost(self) -> int:
        """Frames of :attr:`frames_span` never measured: they did not come, or came late."""
        return max(self.frames_span - self.frames_received, 0)

    def _slot(self, seq: int, at: float) -> _Slot | None:
        if self._done is not None and seq <= self._done:
            self.late += 1
            return None
        slot = self._slots.get(seq)
        if slot is None:
            slot = self._slots[seq] = _Slot(at)
        return slot

    def _finish(self, upto: int) -> None:
        """Measure every seq up to ``upto``, in order."""
        for seq in sorted(s for s in self._slots if s <= upto):
            slot = self._slots.pop(seq)
            if slot.frame is not None:
                self.frames_received += 1
            angles = [a for a, _, _, _, _ in slot.telemetry.values()]
            if len(angles) > 1 and _spread(angles) > 1e-9:
                self.a_rot_mismatch_frames += 1
            if self._measure is not None:
                self._measure.add(slot)
        self._done = upto if self._done is None else max(self._done, upto)

    @property
    def held(self) -> int:
        """Messages and seqs held in memory now (bounded by ``hold``, not by the run)."""
        slots = sum(1 + len(s.commands) + len(s.telemetry) for s in self._slots.values())
        return len(self._raw) + slots

    @property
    def dropped(self) -> int:
        return self.frame_inbox.dropped + self.cmd_inbox.dropped + self.telemetry_inbox.dropped


def _percentile_ms(values: FloatArray, q: float) -> float:
    return float(np.percentile(values, q)) * 1e3 if len(values) else math.nan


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


def active_mask(frame: Frame, ids: Sequence[str]) -> tuple[bool, ...] | None:
    """The frame's active set (the bridge's) as a mask over ``ids``; None when it has every
    robot or says nothing, so the metrics are the full formation's, as before re-formation."""
    if frame.active is None:
        return None
    active = set(frame.active)
    mask = tuple(rid in active for rid in ids)
    return None if all(mask) else mask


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
        d0=scenario.control.d0,
        slots=slots,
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
    secure: bool = False,
    ended: str = "completed",
    exit_code: int = 0,
) -> tuple[LiveReport, RunSeries]:
    """Metrics of the frames that flowed, with the commands each agent sent for them, and the
    per-frame series of the measured frames (every robot and a target seen), read back from
    the flow's spool (whose files are then removed: call it once, at the end). ``ended`` and
    ``exit_code``: how the run ended, as ``fleet up`` tells it; ``duration`` is the sim time
    of the frames that flowed (first to newest seq), not the scenario's."""
    flow.measure(scenario)
    flow.settle()
    measure = flow._measure
    assert measure is not None  # measure() above
    try:
        if flow.frames_received == 0:
            raise RuntimeError("no frame reached the monitor: nothing to report")
        if measure.spool.rows == 0:
            # a frame without every robot or any target is not measured
            raise RuntimeError("no complete frame (every robot and a target) reached the monitor")
        col = measure.spool.read()
    finally:
        measure.spool.remove()
    ids = measure.ids
    _warn_uncounted(flow)
    lost = flow.frames_lost
    record = _run_record(col, scenario.rate)
    reformation = _reformation(measure.changes, record, ids, col, scenario.rate)
    base = summarize(
        record,
        scenario=scenario.name,
        method=scenario.control.method,
        robot_ids=ids,
        n_t=len(scenario.targets),
        d=scenario.control.d,
        duration=flow.frames_span / scenario.rate,
        gains=params_gains,
        order=scenario.control.order,
        safety=scenario.safety.enabled,
        reformation=reformation,
    )
    fields = msgspec.structs.asdict(base)
    # Of the agent steps whose telemetry came: a lost telemetry message is no step without
    # the filter (the lockstep evaluator knows every step; here they are the same when all came).
    told, active = col["told"], col["filter_active"]
    fields["filter_active"] = float(active[told].mean()) if told.any() else 0.0
    latency = col["latency"]
    latencies = latency[np.isfinite(latency)]
    report = LiveReport(
        **fields,
        speed=speed,
        frames_received=flow.frames_received,
        latency_ms_p50=_percentile_ms(latencies, 50),
        latency_ms_p99=_percentile_ms(latencies, 99),
        latency_ms_max=float(latencies.max()) * 1e3 if len(latencies) else math.nan,
        frames_missed={rid: n + lost for rid, n in measure.missed.items()},
        a_rot_mismatch_frames=flow.a_rot_mismatch_frames,
        dropped_messages=flow.dropped,
        agents_restarted=restarts,
        slots=None if measure.slots is None else list(measure.slots),
        slot_mismatch=[rid for rid in ids if rid in measure.slot_mismatch],
        statuses={rid: dict(sorted(flow.statuses.get(rid, {}).items())) for rid in ids},
        frames_unformed=measure.unformed,
        secure=secure,
        ended=ended,
        exit_code=exit_code,
        frames_lost=lost,
        refused_messages=flow.refused,
        late_messages=flow.late,
    )
    return report, _run_series(scenario, ids, col, record)


Columns = dict[str, NDArray[Any]]  # the spool's columns, (rows, *shape) each


def _reformation(
    changes: list[Change], record: RunRecord, ids: list[str], col: Columns, rate: float
) -> list[Reformation]:
    """Each change of the active set's re-formation, at the times of the measured rows:
    frames not measured are not counted as time."""
    return [
        msgspec.structs.replace(
            r,
            t=float(col["times"][c.frame]),
            reform_s=None
            if r.reform_s is None
            else float(col["times"][c.frame + round(r.reform_s * rate)])
            - float(col["times"][c.frame]),
        )
        for c, r in zip(changes, reformations(changes, record, ids), strict=True)
    ]


def _warn_uncounted(flow: FlowLog) -> None:
    """Say how many messages came too late or too early to be counted."""
    if flow.late:
        log.warning(
            f"{flow.late} messages came more than {flow.hold:g} s after their frame's first "
            "and were not counted (their frames count as missed)"
        )
    if flow.refused:
        log.warning(
            f"{flow.refused} commands or telemetry ran more than {AHEAD} frames ahead of the "
            "newest frame and were refused"
        )


def _run_record(col: Columns, rate: float) -> RunRecord:
    """The per-frame series of the spool's columns ``col``, for :func:`summarize`."""
    return RunRecord(
        e_A=col["e_A"],
        e_Amax=col["e_Amax"],
        g_error=col["g_error"],
        clearance=col["clearance"],
        min_robot_distance=col["min_robot_distance"],
        min_target_distance=col["min_target_distance"],
        commands=col["commands"],
        rate=rate,
        c_error=col["c_error"],
        contacts=col["contacts"],
        filter_active=col["filter_active"],
        filter_infeasible=col["filter_infeasible"],
        filter_slack=col["filter_slack"],
        positions=col["robots"][..., :2],
        goal_distance=col["goal_distance"],
    )


def _run_series(scenario: Scenario, ids: list[str], col: Columns, record: RunRecord) -> RunSeries:
    """The figures' per-frame series of the measured frames."""
    return RunSeries(
        scenario=scenario.name,
        method=scenario.control.method,
        d=scenario.control.d,
        robot_ids=ids,
        times=col["times"],
        robots=col["robots"],
        targets=col["targets"],
        commands=record.commands,
        e_A=record.e_A,
        e_Amax=record.e_Amax,
        a_rot=col["a_rot"],
        clearance=record.clearance,
        V=velocity_norm(record.commands),
        **scene_fields(scenario),
    )


def _spread(angles: list[float]) -> float:
    ref = angles[0]
    return max(abs(math.remainder(a - ref, 2 * math.pi)) for a in angles)
