"""``fleet status``'s picture of a fleet, pure: what arrived in, one screen of lines out.

:class:`Tracker` is fed by the Zenoh callbacks of :mod:`lab.live.status` (each call with the
arrival time on this process's monotonic clock) and gives a :class:`Snapshot` at any time;
:func:`robot_rows` and :func:`process_rows` judge a snapshot, :func:`lines` renders it. No Zenoh,
no clock of its own.

The details are in docs/runtime.md, "`lab/live/overview.py`".
"""

from __future__ import annotations

import re
import threading
from collections import OrderedDict, deque
from collections.abc import Sequence
from typing import NamedTuple

from fleet.wire.messages import Command, Frame, GuardState, Telemetry

WINDOW = 2.0  # s of arrivals a rate is measured over
STALE_COMMAND = 0.5  # s without a command before a robot's commands count as stale
_FRAMES_KEPT = 512  # frames' sent kept by seq, to time the commands that answer them
_STOPS = ("stale", "missing", "invalid", "no_targets", "fault", "stopped")
"""Telemetry statuses of an agent that stops its robot for a reason of its own (``estopped`` and
``inactive`` are the guard's and the bridge's, flagged from them)."""
HUNG_AFTER = 0.5  # s a guard may go without answering (or its clock loop without turning)
POLL = 0.2  # s between two queries of every guard's state (fleet status)
_HASH_SHOWN = 12  # hex digits of a fleet-file hash in the table (all that is sent)
_REASON_CHARS = 60  # of an agent's telemetry reason, in a flag


class Snapshot(NamedTuple):
    """Everything :class:`Tracker` holds at ``now`` (monotonic s); ``*_at`` are arrival times."""

    now: float
    team: tuple[str, ...] | None  # the --team file's robots, in order; None: as seen
    team_hash: str  # of the --team file; "" without one
    frame: Frame | None  # the bridge's newest frame
    frame_at: float
    frame_times: tuple[float, ...]  # arrivals of the bridge's frames in the last WINDOW s
    truth_times: tuple[float, ...]  # arrivals of the sim's truth frames in the last WINDOW s
    agents: frozenset[str]  # robots whose agent holds its liveliness token
    guards: frozenset[str]  # robots whose guard holds its token
    recorder: bool  # the recorder's token is there
    states: dict[str, tuple[float, GuardState]]
    commands: dict[str, tuple[float, Command]]
    telemetry: dict[str, tuple[float, Telemetry]]
    latency: dict[str, float]  # s, a frame's sent -> the sent of the robot's newest command for it
    queried: float | None = None  # when the guards were first asked (None: never, nothing HUNG)
    lapsed: frozenset[str] = frozenset()  # guards whose token went after they stopped answering


class Tracker:
    """What arrived from a fleet, newest first; thread-safe (the callbacks run on Zenoh's
    threads). ``team``: the robots of a ``--team`` file, and its hash."""

    def __init__(self, team: Sequence[str] | None = None, team_hash: str = "") -> None:
        self._team = tuple(team) if team is not None else None
        self._team_hash = team_hash
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self._frame_at = 0.0
        self._frame_times: deque[float] = deque()
        self._truth_times: deque[float] = deque()
        self._frame_seqs: OrderedDict[int, float] = OrderedDict()
        self._agents: set[str] = set()
        self._guards: set[str] = set()
        self._recorder = False
        self._states: dict[str, tuple[float, GuardState]] = {}
        self._commands: dict[str, tuple[float, Command]] = {}
        self._telemetry: dict[str, tuple[float, Telemetry]] = {}
        self._latency: dict[str, float] = {}
        self._queried: float | None = None
        self._lapsed: set[str] = set()

    def on_frame(self, at: float, frame: Frame) -> None:
        with self._lock:
            if self._frame is None or frame.seq > self._frame.seq or at - self._frame_at > 1.0:
                self._frame, self._frame_at = frame, at  # a restarted bridge counts after 1 s
            _arrive(self._frame_times, at)
            if frame.sent > 0.0:
                self._frame_seqs[frame.seq] = frame.sent
            while len(self._frame_seqs) > _FRAMES_KEPT:
                self._frame_seqs.popitem(last=False)

    def on_truth(self, at: float) -> None:
        with self._lock:
            _arrive(self._truth_times, at)

    def on_command(self, at: float, robot: str, command: Command) -> None:
        with self._lock:
            self._commands[robot] = (at, command)
            frame_sent = self._frame_seqs.get(command.frame_seq)
            if frame_sent is not None and command.sent > 0.0:
                self._latency[robot] = command.sent - frame_sent

    def on_telemetry(self, at: float, telemetry: Telemetry) -> None:
        with self._lock:
            self._telemetry[telemetry.robot] = (at, telemetry)

    def on_guard_state(self, at: float, state: GuardState) -> None:
        """A guard's state (a put or a query's reply); an older one by its ``sent`` is kept
        out, as the bridge does."""
        with self._lock:
            held = self._states.get(state.robot)
            if held is None or state.sent >= held[1].sent:
                self._states[state.robot] = (at, state)

    def on_agent_token(self, robot: str, alive: bool) -> None:
        with self._lock:
            (self._agents.add if alive else self._agents.discard)(robot)

    def on_guard_token(self, robot: str, alive: bool, at: float | None = None) -> None:
        """A guard's token came or went (``at``: when; without it, a gone guard is never
        ``LOST``)."""
        with self._lock:
            (self._guards.add if alive else self._guards.discard)(robot)
            self._lapsed.discard(robot)
            if not alive and at is not None and self._queried is not None:
                held = self._states.get(robot)
                answered = held[0] if held is not None else self._queried
                if at - answered > HUNG_AFTER:
                    self._lapsed.add(robot)

    def on_query(self, at: float) -> None:
        """The guards were asked for their state (from then on, one that does not answer
        within :data:`HUNG_AFTER` s is ``HUNG``)."""
        with self._lock:
            if self._queried is None:
                self._queried = at

    def on_recorder_token(self, alive: bool) -> None:
        with self._lock:
            self._recorder = alive

    def snapshot(self, now: float) -> Snapshot:
        with self._lock:
            return Snapshot(
                now=now,
                team=self._team,
                team_hash=self._team_hash,
                frame=self._frame,
                frame_at=self._frame_at,
                frame_times=_recent(self._frame_times, now),
                truth_times=_recent(self._truth_times, now),
                agents=frozenset(self._agents),
                guards=frozenset(self._guards),
                recorder=self._recorder,
                states=dict(self._states),
                commands=dict(self._commands),
                telemetry=dict(self._telemetry),
                latency=dict(self._latency),
                queried=self._queried,
                lapsed=frozenset(self._lapsed),
            )


def _arrive(times: deque[float], at: float) -> None:
    times.append(at)
    while times and times[0] < at - WINDOW:
        times.popleft()


def _recent(times: deque[float], now: float) -> tuple[float, ...]:
    return tuple(t for t in times if t >= now - WINDOW)


def rate(times: Sequence[float]) -> float | None:
    """Hz of arrivals at ``times`` (s, increasing): intervals over their span; None below two."""
    if len(times) < 2 or times[-1] <= times[0]:
        return None
    return (len(times) - 1) / (times[-1] - times[0])


class RobotRow(NamedTuple):
    """One robot's line: each column's text, and what flags it (empty: fine)."""

    robot: str
    agent: str  # "up" / "DEAD"
    guard: str  # "up", "HUNG", "DEAD", "LOST" (its token went after it stopped answering)
    arm: str  # "armed", "ESTOP", "disarmed", "?" (no state, or hung), "-" (guard dead)
    mocap: str  # "ok", "occluded", "absent", "-" (no frame)
    active: str  # "yes", "no", "-" (no frame, or a frame without an active list)
    command: str  # "v w age", or "-"
    latency: str  # "2.1 ms", or "-"
    fleet_file: str  # the agent's hash (agent/guard when they differ); "?" unknown
    flags: tuple[str, ...]


class ProcessRow(NamedTuple):
    name: str
    state: str
    flags: tuple[str, ...]


def robot_ids(snap: Snapshot) -> list[str]:
    """The team's robots in order, then any other robot seen, in natural order (r2 < r10)."""
    seen: set[str] = set(snap.agents) | snap.guards
    seen |= set(snap.states) | set(snap.commands) | set(snap.telemetry)
    if snap.frame is not None:
        seen |= {b.id for b in snap.frame.bodies if b.kind == "robot"}
        seen |= set(snap.frame.active or ())
    team = list(snap.team or ())
    return team + sorted(seen - set(team), key=_natural)


def _natural(text: str) -> list[tuple[int, int | str]]:
    return [(0, int(p)) if p.isdigit() else (1, p) for p in re.split(r"(\d+)", text) if p]


def reference_hash(snap: Snapshot) -> tuple[str, str]:
    """The fleet-file hash robots are compared with, and whose it is: the bridge's, else the
    ``--team`` file's; ("", "") for neither."""
    if snap.frame is not None and snap.frame.team_hash:
        return snap.frame.team_hash, "the bridge's"
    if snap.team_hash:
        return snap.team_hash, "--team's"
    return "", ""


def robot_rows(snap: Snapshot) -> list[RobotRow]:
    """Each robot's row, judged as the module docstring says."""
    reference, whose = reference_hash(snap)
    rows = []
    for robot in robot_ids(snap):
        flags: list[str] = []
        agent_up, guard_up = robot in snap.agents, robot in snap.guards
        if not agent_up:
            flags.append("agent not alive")
        held = snap.states.get(robot)
        state = held[1] if held is not None else None
        guard, hung = _guard_column(snap, robot, guard_up, held)
        if hung:
            flags.append(hung)
        if not guard_up:
            arm = "-"
        elif guard == "HUNG":
            arm = "?"  # what it last said is no longer what it does
        elif state is None:
            arm = "?"
            flags.append("no state from its guard")
        elif state.armed:
            arm = "armed"
        elif state.zero == "estopped":
            arm = "ESTOP"
            flags.append(f"e-stopped: {state.why}" if state.why else "e-stopped")
        else:
            arm = "disarmed"
            flags.append(f"not armed: {state.why}" if state.why else "not armed")
        mocap, active = _in_frame(snap.frame, robot, flags)
        command, latency = "-", "-"
        got = snap.commands.get(robot)
        if got is None:
            flags.append("no command from its agent")
        else:
            at, cmd = got
            age = snap.now - at
            command = f"{cmd.v:+.2f} {cmd.w:+.2f} {age:.1f}s"
            if age > STALE_COMMAND:
                flags.append(f"no command for {age:.1f} s")
            elif robot in snap.latency:
                latency = f"{snap.latency[robot] * 1e3:.1f} ms"
        told = snap.telemetry.get(robot)
        agent_hash = ""
        if told is not None:
            at, tel = told
            agent_hash = tel.team_hash
            if tel.status in _STOPS and snap.now - at <= STALE_COMMAND:
                reason = tel.reason[:_REASON_CHARS]
                flags.append(f"agent says {tel.status}" + (f": {reason}" if reason else ""))
        guard_hash = state.team_hash if state is not None else ""
        fleet_file = _shown(agent_hash, guard_hash)
        flags.extend(_hash_flags(agent_hash, guard_hash, reference, whose))
        if snap.team is not None and robot not in snap.team:
            flags.append("not in the --team file")
        rows.append(
            RobotRow(
                robot,
                "up" if agent_up else "DEAD",
                guard,
                arm,
                mocap,
                active,
                command,
                latency,
                fleet_file,
                tuple(flags),
            )
        )
    return rows


def _guard_column(
    snap: Snapshot, robot: str, up: bool, held: tuple[float, GuardState] | None
) -> tuple[str, str]:
    """The guard column of ``robot`` and its flag ("" for none): DEAD or LOST without its
    token; HUNG when its token is there but it does not answer, or its clock loop is stuck."""
    if not up:
        if robot in snap.lapsed:
            return "LOST", "guard stopped answering before its token went (hung, or cut off)"
        return "DEAD", "guard not alive"
    if held is not None and held[1].clock > 0.0:
        stuck = held[1].sent - held[1].clock
        if stuck > HUNG_AFTER:
            return "HUNG", f"guard hung: its clock loop has not turned for {stuck:.1f} s"
    if snap.queried is not None:
        silent = snap.now - (held[0] if held is not None else snap.queried)
        if silent > HUNG_AFTER:
            return "HUNG", f"guard hung: no answer for {silent:.1f} s"
    return "up", ""


def _in_frame(frame: Frame | None, robot: str, flags: list[str]) -> tuple[str, str]:
    """The mocap and active columns of ``robot`` in ``frame``, flagging what is wrong."""
    if frame is None:
        return "-", "-"
    body = next((b for b in frame.bodies if b.id == robot), None)
    if body is None:
        mocap = "absent"
        flags.append("not in the latest frame")
    elif not body.valid:
        mocap = "occluded"
        flags.append("occluded in mocap")
    else:
        mocap = "ok"
    if frame.active is None:
        return mocap, "-"
    if robot in frame.active:
        return mocap, "yes"
    flags.append("not active in the formation")
    return mocap, "no"


def _shown(agent_hash: str, guard_hash: str) -> str:
    a, g = agent_hash[:_HASH_SHOWN] or "?", guard_hash[:_HASH_SHOWN] or "?"
    return a if a == g or g == "?" else f"{a}/{g}"


def _hash_flags(agent_hash: str, guard_hash: str, reference: str, whose: str) -> list[str]:
    """What the robot's two hashes say against ``reference`` (hashes "" are unknown: an agent
    or guard older than the hash, or not heard)."""
    if reference:
        odd = [
            f"{who} {h[:_HASH_SHOWN]}"
            for who, h in (("agent", agent_hash), ("guard", guard_hash))
            if h and h != reference
        ]
        if odd:
            return [f"fleet file differs from {whose} ({', '.join(odd)} != {reference})"]
        return []
    if agent_hash and guard_hash and agent_hash != guard_hash:
        return [f"agent and guard run different fleet files ({agent_hash} != {guard_hash})"]
    return []


def process_rows(snap: Snapshot) -> list[ProcessRow]:
    """The bridge, the sim and the recorder."""
    hz = rate(snap.frame_times)
    if snap.frame is None or not snap.frame_times:
        since = f", last {snap.now - snap.frame_at:.1f} s ago" if snap.frame is not None else ""
        bridge = ProcessRow("bridge", "no frames" + since, ("no frames from the bridge",))
    else:
        hashed = snap.frame.team_hash or "none (no --team)"
        shown = f"{hz:.1f} Hz" if hz is not None else "1 frame"
        bodies = len(snap.frame.bodies)
        bridge = ProcessRow("bridge", f"{shown}, {bodies} bodies, fleet file {hashed}", ())
    sim_hz = rate(snap.truth_times)
    sim = ProcessRow(
        "sim",
        f"truth at {sim_hz:.1f} Hz" if sim_hz is not None else "no truth frames (not running)",
        (),
    )
    recorder = ProcessRow("recorder", "recording" if snap.recorder else "not running", ())
    return [bridge, sim, recorder]


_HEAD = (
    *("", "robot", "agent", "guard", "arm", "mocap"),
    *("active", "v w age", "latency", "fleet file"),
)


def lines(snap: Snapshot, fleet: str) -> list[str]:
    """The screen: a summary line, one line per robot (``!`` marks a flagged one, its reasons
    last), a blank, then one line per process."""
    robots, procs = robot_rows(snap), process_rows(snap)
    flagged = [r for r in robots if r.flags]
    table = [_HEAD] + [
        (
            "!" if r.flags else " ",
            r.robot,
            r.agent,
            r.guard,
            r.arm,
            r.mocap,
            r.active,
            r.command,
            r.latency,
            r.fleet_file,
        )
        for r in robots
    ]
    widths = [max(len(row[k]) for row in table) for k in range(len(_HEAD))]
    out = [
        f"fleet {fleet}: {len(robots)} robots, {len(flagged)} flagged"
        + (f"; --team fleet file {snap.team_hash}" if snap.team_hash else "")
    ]
    for k, row in enumerate(table):
        text = "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True))
        reasons = robots[k - 1].flags if k > 0 else ("why",)
        out.append(f"{text}  {'; '.join(reasons)}".rstrip())
    out.append("")
    name_width = max(len(p.name) for p in procs)
    for p in procs:
        mark = "!" if p.flags else " "
        why = f"  {'; '.join(p.flags)}" if p.flags else ""
        out.append(f"{mark} {p.name.ljust(name_width)}  {p.state}{why}")
    if not robots and snap.frame is None and not snap.truth_times and not snap.recorder:
        out.append(
            f"nothing heard from fleet {fleet}: is it up, and are --connect and --fleet right?"
        )
    return out


def flagged(snap: Snapshot) -> bool:
    """Whether anything in ``snap`` is flagged: ``fleet status`` then exits 1."""
    return any(r.flags for r in robot_rows(snap)) or any(p.flags for p in process_rows(snap))
