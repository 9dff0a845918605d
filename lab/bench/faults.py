"""``fleet bench faults [--trials N] [--reform-trials R]``: what a dead or frozen agent costs.

The details are in docs/runtime.md, "What `fleet bench faults` measures".
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import random
import signal
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import msgspec
import numpy as np
import zenoh

from fleet.config.loader import load_scenario
from fleet.config.schema import Scenario
from fleet.control.agent import first_frame_slots
from fleet.control.formation import reference_positions
from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, Frame, GuardState, decoded, encode
from lab.bench.children import Child, Children, local_router, wait_for_value, wait_until
from lab.bench.guard import Bases, nice_prefix
from lab.bench.transport import team_scenario
from lab.eval.metrics import REFORMED_E_A, FrameMeter
from lab.live.estop import make_estop, send
from lab.live.up import WATCHDOG_PERIOD
from lab.live.watchdog import Watchdog
from robot_guard.guard import DEFAULT_TIMEOUT

START = 90.0  # s, bound on the fleet's start-up and on an agent's restart (2 busy cores)
REFORM = 60.0  # s, bound on one re-formation
_CLIENT = ("--mode", "client", "--no-multicast-scouting")

Figures = dict[str, float | None]


def figures(values: Sequence[float], digits: int = 1) -> Figures:
    """``{"p50", "max"}`` of ``values`` rounded to ``digits``; None for both with no value."""
    if not values:
        return {"p50": None, "max": None}
    return {"p50": round(statistics.median(values), digits), "max": round(max(values), digits)}


def percentile(values: Sequence[float], q: float, digits: int = 1) -> float | None:
    """The ``q``-th percentile of ``values`` (linear), rounded; None with no value."""
    return round(float(np.percentile(values, q)), digits) if len(values) else None


def summary(
    trials: int,
    kill_zero: Sequence[float],
    freeze_zero: Sequence[float],
    kill_still: Sequence[float],
    reform: Sequence[float],
    **extra: object,
) -> dict[str, object]:
    """The printed result: the issue's keys in its order (ms, ms, ms, s), then ``extra``."""
    return {
        "trials": trials,
        "kill_to_zero_ms": figures(kill_zero),
        "freeze_to_zero_ms": figures(freeze_zero),
        "kill_to_still_ms": figures(kill_still),
        "reform_s": figures(reform, 2),
        **extra,
    }


class TeamAngle:
    """e_A of a frame against the reference of its active set, as the evaluator takes it.

    The slots are those every agent takes (:func:`first_frame_slots` of the first frame with
    every robot), and the meter is the evaluator's :class:`FrameMeter` with the active set's
    reference (``active_reference``), so the figure is the one ``fleet eval`` and the report give.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.robots = [r.id for r in scenario.robots]
        self.control = scenario.control
        self.meter: FrameMeter | None = None

    def __call__(self, frame: Frame) -> tuple[tuple[str, ...], float] | None:
        """(the frame's active robots in robot order, e_A), or None for a frame without every
        robot valid, a target, or an active list."""
        if frame.active is None:
            return None
        where = {b.id: b for b in frame.bodies if b.valid}
        if any(r not in where for r in self.robots):
            return None
        robots = np.array([[where[r].x, where[r].y, where[r].yaw] for r in self.robots])
        targets = np.array([[b.x, b.y] for b in frame.bodies if b.valid and b.kind == "target"])
        if len(targets) == 0:
            return None
        if self.meter is None:
            slots = first_frame_slots(self.control.order, robots.tolist(), targets.tolist())
            reference = reference_positions(len(self.robots), self.control.d0)
            self.meter = FrameMeter(
                reference if slots is None else reference[list(slots)],
                self.control.d,
                d0=self.control.d0,
                slots=slots,
            )
        mask = tuple(r in frame.active for r in self.robots)
        if sum(mask) < 2:
            return tuple(r for r in self.robots if r in frame.active), 0.0
        e_A = self.meter(robots, targets, active=mask).e_A
        return tuple(r for r, a in zip(self.robots, mask, strict=True) if a), e_A


class _Watch:
    """What this process hears of the fleet, from ``mark()`` on: each robot's base output,
    the truth frames in which it stood still, the active set, and (while ``measuring``) e_A."""

    def __init__(self, session: zenoh.Session, fleet: str, angle: TeamAngle) -> None:
        self._lock = threading.Lock()
        self.robots = list(angle.robots)
        self.angle = angle
        self.measuring = False
        self.malformed = 0
        self.zeros: dict[str, list[tuple[float, float]]] = {}  # (sent, heard), wall s
        self.drives: dict[str, list[float]] = {}  # heard, wall s
        self.still: dict[str, list[float]] = {}  # truth frames' sent, wall s
        self.active: tuple[str, ...] = ()
        self.e_A: list[tuple[float, tuple[str, ...], float]] = []  # (heard, active, e_A)
        self.gone: dict[str, list[float]] = {}  # agent tokens gone, heard (wall s)
        self._last: dict[str, tuple[float, float]] = {}
        self.mark()
        commands = msgspec.msgpack.Decoder(Command)
        frames = msgspec.msgpack.Decoder(Frame)

        def on_base(s: zenoh.Sample) -> None:
            heard = time.time()
            robot = keys.robot_of(str(s.key_expr))
            cmd = decoded(commands, s.payload.to_bytes())
            if cmd is None:
                self.malformed += 1
                return
            with self._lock:
                if robot in self.zeros:
                    if cmd.v == cmd.w == 0.0:
                        self.zeros[robot].append((cmd.sent, heard))
                    else:
                        self.drives[robot].append(heard)

        def on_truth(s: zenoh.Sample) -> None:
            f = decoded(frames, s.payload.to_bytes())
            if f is None:
                self.malformed += 1
                return
            with self._lock:
                for b in f.bodies:
                    if b.id in self.still:
                        if self._last.get(b.id) == (b.x, b.y):
                            self.still[b.id].append(f.sent)
                        self._last[b.id] = (b.x, b.y)

        def on_frame(s: zenoh.Sample) -> None:
            heard = time.time()
            f = decoded(frames, s.payload.to_bytes())
            if f is None:
                self.malformed += 1
                return
            if f.active is None:
                return
            measured = self.angle(f) if self.measuring else None
            with self._lock:
                self.active = tuple(f.active)
                if measured is not None:
                    self.e_A.append((heard, *measured))

        def on_alive(s: zenoh.Sample) -> None:
            heard = time.time()
            robot = keys.robot_of(str(s.key_expr))
            with self._lock:
                if s.kind == zenoh.SampleKind.DELETE and robot in self.gone:
                    self.gone[robot].append(heard)

        self._subs = [
            session.liveliness().declare_subscriber(keys.all_alive(fleet), on_alive),
            session.declare_subscriber(keys.all_bases(fleet), on_base),
            session.declare_subscriber(keys.truth(fleet), on_truth),
            session.declare_subscriber(keys.frame(fleet), on_frame),
        ]

    def mark(self) -> None:
        """Forget what was heard so far (the lists stay as short as one trial)."""
        with self._lock:
            self.zeros = {r: [] for r in self.robots}
            self.drives = {r: [] for r in self.robots}
            self.still = {r: [] for r in self.robots}
            self.gone = {r: [] for r in self.robots}
            self.e_A = []

    def first_zero(self, robot: str, since: float) -> tuple[float, float] | None:
        """(sent, heard) of the first zero the guard sent at or after wall time ``since``."""
        with self._lock:
            return next(((s, h) for s, h in self.zeros[robot] if s >= since), None)

    def first_gone(self, robot: str, since: float) -> float | None:
        """When this process (the router) heard ``robot``'s agent token go, after ``since``."""
        with self._lock:
            return next((t for t in self.gone[robot] if t >= since), None)

    def first_still(self, robot: str, since: float) -> float | None:
        with self._lock:
            return next((t for t in self.still[robot] if t >= since), None)

    def driving(self, robot: str, since: float) -> bool:
        with self._lock:
            return any(t >= since for t in self.drives[robot])

    def reformed(self, since: float, active: tuple[str, ...]) -> float | None:
        """Arrival of the first frame after ``since`` with exactly ``active`` and e_A ≤ 0.02."""
        with self._lock:
            return next(
                (t for t, a, e in self.e_A if t >= since and a == active and e <= REFORMED_E_A),
                None,
            )

    def is_active(self, robot: str) -> bool:
        with self._lock:
            return robot in self.active


def _arm(session: zenoh.Session, fleet: str, robots: Sequence[str]) -> None:
    """The release ``fleet up`` sends, repeated until every guard confirmed it."""
    deadline = time.monotonic() + START
    while send(session, fleet, make_estop(False, robots, "bench faults")).unconfirmed():
        if time.monotonic() > deadline:
            raise TimeoutError("the guards did not confirm the go")


MISSED_FREEZE = 1.5  # s a guard stays frozen in a missed-stop trial: beyond its link timeout
MISSED_WATCH = 1.0  # s its base is watched once it knows of the stop


class MissedStop:
    """One missed-stop trial's outcome: the stop's confirmations, what the guard did after."""

    def __init__(self, unconfirmed: bool, latched: bool, to_estopped: float, drove: bool) -> None:
        self.unconfirmed = unconfirmed  # fleet stop named the frozen robot's guard as silent
        self.latched = latched  # ... and said the latch holds the stop for it
        self.to_estopped = to_estopped  # s from the resume to its guard's state "estopped"
        self.drove = drove  # its base was sent a non-zero command after the resume


def _guard_zero(session: zenoh.Session, fleet: str, robot: str) -> str | None:
    """The zero reason ``robot``'s guard answers a query with, or None for no answer."""
    decoder = msgspec.msgpack.Decoder(GuardState)
    for reply in session.get(keys.guard(fleet, robot), timeout=0.5):
        if reply.ok is not None:
            with contextlib.suppress(msgspec.DecodeError, msgspec.ValidationError):
                return decoder.decode(reply.ok.payload.to_bytes()).zero
    return None


def missed_stop_trial(
    session: zenoh.Session,
    fleet: str,
    robots: Sequence[str],
    victim: str,
    guard: Child,
    watch: _Watch,
) -> MissedStop:
    """Freeze ``victim``'s guard (SIGSTOP), stop every robot while it is frozen, resume it:
    fleet stop must name it (latched), and its base must never drive again until a go."""
    guard.signal(signal.SIGSTOP)
    frozen = time.monotonic()
    try:
        outcome = send(
            session, fleet, make_estop(True, (), "bench: missed stop"), timeout=1.0, team=robots
        )
        time.sleep(max(0.0, MISSED_FREEZE - (time.monotonic() - frozen)))  # the fault itself
    finally:
        resumed, resumed_at = time.time(), time.monotonic()
        guard.signal(signal.SIGCONT)
    wait_until(
        lambda: _guard_zero(session, fleet, victim) == "estopped",
        START,
        f"{victim}'s guard e-stopped after the resume",
    )
    to_estopped = time.monotonic() - resumed_at
    time.sleep(MISSED_WATCH)  # its agent goes on commanding all along: nothing may drive
    return MissedStop(
        victim in outcome.unconfirmed(),
        outcome.latched(victim),
        to_estopped,
        watch.driving(victim, resumed),
    )


def bench_faults(
    trials: int = 100,
    reform_trials: int = 5,
    n_robots: int = 7,
    seed: int = 1,
    progress: Callable[[str], None] | None = None,
    *,
    guard_nice: int | None = None,
    stop_trials: int = 30,
) -> dict[str, object]:
    """Kill and freeze random agents of a live fleet ``trials`` times each (see the module
    doc); ``progress`` gets a line per trial; ``guard_nice``: the guards' niceness;
    ``stop_trials``: missed-stop trials (a guard frozen during fleet stop), after the rest."""
    robots = [f"r{k}" for k in range(1, n_robots + 1)]
    rng = random.Random(seed)
    t = _Times()
    fleet = f"faults{os.getpid()}"
    began = time.monotonic()
    # The targets walk for as long as the run may last (sim time = wall time at speed 1).
    timeout = DEFAULT_TIMEOUT
    duration = 120.0 + trials * 20.0 + reform_trials * 2 * REFORM
    with (
        tempfile.TemporaryDirectory() as tmp,
        local_router() as (endpoint, session),
        Children() as kids,
    ):
        path = Path(tmp) / "faults.toml"
        path.write_text(team_scenario(n_robots, duration))
        watch = _Watch(session, fleet, TeamAngle(load_scenario(path)))
        common = ["--connect", endpoint, "--fleet", fleet, *_CLIENT]
        agents, guards, start_agent = _start_fleet(kids, path, common, robots, guard_nice)
        _arm(session, fleet, robots)
        live = _Faulted(session, fleet, watch, robots, agents, guards, start_agent)
        watch.measuring = True
        start = time.time()
        wait_for_value(lambda: watch.reformed(start, tuple(robots)), START, "the first formation")
        for trial in range(trials):
            measure = trial < reform_trials
            _kill_trial(live, t, rng.choice(robots), measure)
            _freeze_trial(live, t, rng.choice(robots))
            if progress is not None:
                progress(
                    f"trial {trial + 1}/{trials}: kill {t.kill_zero[-1]:.1f} ms, still "
                    f"{t.kill_still[-1]:.1f} ms, freeze {t.freeze_zero[-1]:.1f} ms"
                    + (
                        f", reform {t.reform[-1]:.2f} s, rejoin {t.rejoin[-1]:.2f} s"
                        if measure
                        else ""
                    )
                )
        missed = _missed_stops(live, rng, stop_trials, progress)
    return summary(
        trials,
        t.kill_zero,
        t.freeze_zero,
        t.kill_still,
        t.reform,
        kill_to_zero_heard_ms=figures(t.kill_heard),
        freeze_to_zero_heard_ms=figures(t.freeze_heard),
        kill_to_token_gone_ms=figures(t.kill_gone),
        rejoin_s=figures(t.rejoin, 2),
        kill_to_zero_ms_p90=percentile(t.kill_zero, 90),
        freeze_to_zero_ms_p90=percentile(t.freeze_zero, 90),
        kill_over_50_ms=sum(v > 50.0 for v in t.kill_zero),
        freeze_over_timeout_50_ms=sum(v > timeout * 1e3 + 50.0 for v in t.freeze_zero),
        reform_trials=len(t.reform),
        robots=n_robots,
        guard_nice=guard_nice,
        missed_stop_trials=len(missed),
        missed_stop_drove=sum(m.drove for m in missed),
        missed_stop_named=sum(m.unconfirmed for m in missed),
        missed_stop_latched=sum(m.latched for m in missed),
        missed_stop_to_estopped_s=figures([m.to_estopped for m in missed], 2),
        malformed=watch.malformed,
        wall_s=round(time.monotonic() - began, 1),
    )


@dataclass
class _Times:
    """What :func:`bench_faults` measured, trial by trial (ms, but ``reform`` and ``rejoin``:
    s); the lists grow as the trials run."""

    kill_zero: list[float] = field(default_factory=list)
    kill_heard: list[float] = field(default_factory=list)
    kill_gone: list[float] = field(default_factory=list)
    kill_still: list[float] = field(default_factory=list)
    freeze_zero: list[float] = field(default_factory=list)
    freeze_heard: list[float] = field(default_factory=list)
    reform: list[float] = field(default_factory=list)
    rejoin: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class _Faulted:
    """The live fleet :func:`bench_faults` runs its trials on: its session and name, the
    watch, the robots, each one's agent and guard (an agent restarted takes its place in
    ``agents``) and how to start an agent."""

    session: zenoh.Session
    fleet: str
    watch: _Watch
    robots: list[str]
    agents: dict[str, Child]
    guards: dict[str, Child]
    start_agent: Callable[[str], Child]

    def ready(self, robot: str, what: str) -> None:
        """Wait until ``robot`` is active and its base drives (so a zero is news)."""
        watch = self.watch
        wait_until(lambda: watch.is_active(robot), START, f"{robot} active ({what})")
        since = time.time()
        wait_until(lambda: watch.driving(robot, since), START, f"{robot} driving ({what})")


def _start_fleet(
    kids: Children,
    path: Path,
    common: Sequence[str],
    robots: list[str],
    guard_nice: int | None,
) -> tuple[dict[str, Child], dict[str, Child], Callable[[str], Child]]:
    """Start :func:`bench_faults`'s fleet of the scenario at ``path``: the bridge, each robot's
    guard and agent, the sim; the agents and the guards by robot, and how to start an agent."""

    def start_agent(robot: str) -> Child:
        return kids.start("-m", "robot_agent", str(path), "--robot", robot, *common)

    kids.start("-m", "mocap_bridge", "--source", "sim", "--team", str(path), *common)
    agents: dict[str, Child] = {}
    guards: dict[str, Child] = {}
    for r in robots:
        guards[r] = kids.start(
            "-m", "robot_guard", str(path), "--robot", r, *common,
            prefix=nice_prefix(guard_nice),
        )  # fmt: skip
        agents[r] = start_agent(r)
    kids.start("-m", "sim", str(path), "--start-when-alive", *common)
    return agents, guards, start_agent


def _kill_trial(live: _Faulted, t: _Times, victim: str, measure: bool) -> None:
    """``kill -9`` of ``victim``'s agent, to its zero, its robot still and its token gone;
    with ``measure``, the others' re-formation without it and the team's with it again once
    it is restarted."""
    watch, robots, agents = live.watch, live.robots, live.agents
    watch.mark()
    watch.measuring = measure
    live.ready(victim, "before the kill")
    at = time.time()
    agents[victim].signal(signal.SIGKILL)
    sent, heard = wait_for_value(
        partial(watch.first_zero, victim, at), 10.0, f"{victim}'s zero after the kill"
    )
    still = wait_for_value(
        partial(watch.first_still, victim, at), 10.0, f"{victim} still after the kill"
    )
    gone = wait_for_value(partial(watch.first_gone, victim, at), 10.0, f"{victim}'s token gone")
    t.kill_zero.append((sent - at) * 1e3)
    t.kill_heard.append((heard - at) * 1e3)
    t.kill_gone.append((gone - at) * 1e3)
    t.kill_still.append((still - at) * 1e3)
    rest = tuple(r for r in robots if r != victim)
    if measure:
        back = wait_for_value(
            partial(watch.reformed, at, rest), REFORM, f"re-formation without {victim}"
        )
        t.reform.append(back - at)
    agents[victim].proc.wait(5.0)
    agents[victim] = live.start_agent(victim)
    again = time.time()
    live.ready(victim, "after the restart")
    if measure:
        joined = wait_for_value(
            partial(watch.reformed, again, tuple(robots)), REFORM, f"re-formation with {victim}"
        )
        t.rejoin.append(joined - again)
    watch.measuring = False


def _freeze_trial(live: _Faulted, t: _Times, victim: str) -> None:
    """``SIGSTOP`` of ``victim``'s agent, to its zero; then ``SIGCONT`` and the wait until it
    drives again."""
    watch, agents = live.watch, live.agents
    watch.mark()
    live.ready(victim, "before the freeze")
    at = time.time()
    agents[victim].signal(signal.SIGSTOP)
    try:
        sent, heard = wait_for_value(
            partial(watch.first_zero, victim, at), 10.0, f"{victim}'s zero after SIGSTOP"
        )
    finally:
        agents[victim].signal(signal.SIGCONT)
    t.freeze_zero.append((sent - at) * 1e3)
    t.freeze_heard.append((heard - at) * 1e3)
    resumed = time.time()
    wait_until(partial(watch.driving, victim, resumed), START, f"{victim} driving again")


def _missed_stops(
    live: _Faulted,
    rng: random.Random,
    stop_trials: int,
    progress: Callable[[str], None] | None,
) -> list[MissedStop]:
    """``stop_trials`` missed-stop trials (:func:`missed_stop_trial`) on random robots, each
    followed by a go for all."""
    session, fleet, robots = live.session, live.fleet, live.robots
    missed: list[MissedStop] = []
    for trial in range(stop_trials):
        victim = rng.choice(robots)
        live.watch.mark()
        live.ready(victim, "before the missed stop")
        missed.append(
            missed_stop_trial(session, fleet, robots, victim, live.guards[victim], live.watch)
        )
        _arm(session, fleet, robots)
        live.ready(victim, "after the go")
        if progress is not None:
            m = missed[-1]
            progress(
                f"missed stop {trial + 1}/{stop_trials} ({victim}): named "
                f"{m.unconfirmed}, latched {m.latched}, e-stopped {m.to_estopped:.2f} s "
                f"after the resume, drove {m.drove}"
            )
    return missed


FORGED = "forged-frame-seq"  # ``fleet bench faults --case``
FORGED_SEQ = 987654321  # the forged frame_seq (plus the trial's number)
FORGED_WINDOW = 1.5  # s after the forged command: over the sim's 0.5 s command timeout
_FORGED_V = 0.05  # m/s, the forged command's speed (slow: a robot held by it still moves)
_JUDGED = 1e-3  # m: a frame is judged when its commands say the robot covers this at least

Track = list[tuple[float, float, int, tuple[float, float]]]  # (sent, stamp, seq, (x, y))


def frames_lost(track: Track, speeds: dict[int, float], since: float, until: float) -> int:
    """Frames of ``track`` sent in (``since``, ``until``] over which the robot moved less than
    half what its base commands say (the kinematic sim integrates them exactly): between frames
    j and j + 1 it holds the answer to frame j - 1, then the answer to j (``speeds``: the base's
    v by frame_seq), so it covers at least the smaller of the two |v| times the frame period.
    Frames whose commands were not heard, change sign, or say less than :data:`_JUDGED` (the
    truth's poses come rounded to 0.05 mm) are not judged."""
    lost = 0
    for (_, t_a, seq, a), (sent, t_b, _, b) in itertools.pairwise(track):
        if not since < sent <= until:
            continue
        v = [speeds.get(seq - 1), speeds.get(seq)]
        if v[0] is None or v[1] is None or v[0] * v[1] <= 0.0:
            continue  # not heard, or a reversal (forward, then back: little net motion)
        least = min(abs(v[0]), abs(v[1])) * (t_b - t_a)
        if least >= _JUDGED and math.dist(a, b) < 0.5 * least:
            lost += 1
    return lost


class _Tracks:
    """Every robot's pose in each ``sim/truth`` frame, and the v its guard put on its base for
    each frame_seq (not the forged ones)."""

    def __init__(self, session: zenoh.Session, fleet: str, robots: Sequence[str]) -> None:
        self._lock = threading.Lock()
        self._tracks: dict[str, Track] = {r: [] for r in robots}
        self._speeds: dict[str, dict[int, float]] = {r: {} for r in robots}
        frames = msgspec.msgpack.Decoder(Frame)
        commands = msgspec.msgpack.Decoder(Command)

        def on_truth(s: zenoh.Sample) -> None:
            f = decoded(frames, s.payload.to_bytes())
            if f is None:
                return
            with self._lock:
                for b in f.bodies:
                    if b.id in self._tracks:
                        self._tracks[b.id].append((f.sent, f.stamp, f.seq, (b.x, b.y)))

        def on_base(s: zenoh.Sample) -> None:
            robot = keys.robot_of(str(s.key_expr))
            c = decoded(commands, s.payload.to_bytes())
            if c is None:
                return
            if robot in self._speeds and 0 <= c.frame_seq < FORGED_SEQ:
                with self._lock:
                    self._speeds[robot][c.frame_seq] = c.v

        self._subs = [
            session.declare_subscriber(keys.truth(fleet), on_truth),
            session.declare_subscriber(keys.all_bases(fleet), on_base),
        ]

    def track(self, robot: str) -> tuple[Track, dict[int, float]]:
        with self._lock:
            return list(self._tracks[robot]), dict(self._speeds[robot])

    def keep(self, since: float) -> None:
        """Forget the frames sent before ``since``, and their commands (a trial's worth stays)."""
        with self._lock:
            for robot, track in self._tracks.items():
                self._tracks[robot] = kept = [t for t in track if t[0] >= since]
                first = kept[0][2] - 1 if kept else -1
                self._speeds[robot] = {k: v for k, v in self._speeds[robot].items() if k >= first}

    def moving(self, robot: str, since: float) -> bool:
        """Whether ``robot`` moved between two frames sent after ``since``."""
        track = [t for t in self.track(robot)[0] if t[0] > since]
        return any(a[3] != b[3] for a, b in itertools.pairwise(track))

    def newest(self, robot: str) -> tuple[float, float] | None:
        """(sent, stamp) of the newest frame, if any."""
        track = self.track(robot)[0]
        return (track[-1][0], track[-1][1]) if track else None


def bench_forged(
    trials: int = 30,
    n_robots: int = 3,
    seed: int = 1,
    progress: Callable[[str], None] | None = None,
) -> dict[str, object]:
    """One forged command with a huge ``frame_seq`` per trial (module doc), and the frames
    the robot then lost to it."""
    robots = [f"r{k}" for k in range(1, n_robots + 1)]
    rng = random.Random(seed)
    fleet = f"forged{os.getpid()}"
    began = time.monotonic()
    lost: list[int] = []
    before: list[int] = []
    duration = 120.0 + trials * (2 * FORGED_WINDOW + 10.0)
    with (
        tempfile.TemporaryDirectory() as tmp,
        local_router() as (endpoint, session),
        Children() as kids,
    ):
        path = Path(tmp) / "forged.toml"
        path.write_text(team_scenario(n_robots, duration))
        tracks = _Tracks(session, fleet, robots)
        common = ["--connect", endpoint, "--fleet", fleet, *_CLIENT]
        kids.start("-m", "mocap_bridge", "--source", "sim", "--team", str(path), *common)
        for r in robots:
            kids.start("-m", "robot_guard", str(path), "--robot", r, *common)
            kids.start("-m", "robot_agent", str(path), "--robot", r, *common)
        kids.start("-m", "sim", str(path), "--start-when-alive", *common)
        _arm(session, fleet, robots)
        encoding = zenoh.Encoding(ENCODING)
        for trial in range(trials):
            victim = rng.choice(robots)
            key = (keys.cmd if trial % 2 == 0 else keys.base)(fleet, victim)
            start = time.time()
            wait_until(partial(tracks.moving, victim, start), START, f"{victim} driving")
            at = time.time()
            newest = wait_for_value(partial(tracks.newest, victim), START, "a truth frame")
            forged = Command(
                seq=0, stamp=newest[1], frame_seq=FORGED_SEQ + trial, v=_FORGED_V, w=0.0, sent=at
            )
            session.put(key, encode(forged), encoding=encoding)
            end = at + FORGED_WINDOW

            def through(victim: str = victim, end: float = end) -> bool:
                newest = tracks.newest(victim)
                return newest is not None and newest[0] > end

            wait_until(through, START, f"the frames of {FORGED_WINDOW:g} s after the forgery")
            track, speeds = tracks.track(victim)
            lost.append(frames_lost(track, speeds, at, end))
            before.append(frames_lost(track, speeds, at - FORGED_WINDOW, at))
            tracks.keep(end - FORGED_WINDOW)
            if progress is not None:
                progress(
                    f"trial {trial + 1}/{trials}: {victim} via {key}: {lost[-1]} frames lost "
                    f"({before[-1]} in the window before it)"
                )
    return {
        "trials": trials,
        "case": FORGED,
        "frames_lost": {"p50": statistics.median(lost), "max": max(lost)},
        "trials_with_loss": sum(n > 0 for n in lost),
        "lost_per_trial": lost,
        "lost_before": {"p50": statistics.median(before), "max": max(before)},
        "window_s": FORGED_WINDOW,
        "robots": n_robots,
        "wall_s": round(time.monotonic() - began, 1),
    }


HUNG_SLACK = 0.5  # s past the watchdog's period the base's zero may come (issue 22)


def bench_hung(
    trials: int = 30,
    n_robots: int = 3,
    period: float = WATCHDOG_PERIOD,
    seed: int = 1,
    progress: Callable[[str], None] | None = None,
    guard_nice: int | None = None,
) -> dict[str, object]:
    """``SIGSTOP`` a random guard of ``n_robots``, run under a :class:`Watchdog` of ``period``
    s, ``trials`` times (see the module doc)."""
    robots = [f"r{k}" for k in range(1, n_robots + 1)]
    rng = random.Random(seed)
    fleet = f"hung{os.getpid()}"
    t = _HungTimes()
    false_kills = 0
    began = time.monotonic()
    with (
        tempfile.TemporaryDirectory() as tmp,
        local_router() as (endpoint, session),
        Children() as kids,
        Watchdog(period) as dog,
    ):
        path = Path(tmp) / "team.toml"
        path.write_text(team_scenario(n_robots, 60.0))
        bases = Bases(session, fleet)
        flags = child_args(endpoint, fleet)
        guards: dict[str, Child] = {}

        def start_guard(robot: str) -> None:
            dog.started(robot)
            guards[robot] = kids.start(
                "-m", "robot_guard", str(path), "--robot", robot, *flags,
                prefix=nice_prefix(guard_nice), env=dog.env(robot),
            )  # fmt: skip

        def ready(robot: str) -> bool:
            """Whether ``robot``'s guard said READY=1 (what arrived is read first)."""
            nonlocal false_kills
            false_kills += len(dog.poll(time.monotonic()))  # none is hung here
            return dog.is_ready(robot)

        for robot in robots:
            start_guard(robot)
            kids.start("-m", "lab.bench.fake_agent", endpoint, fleet, robot, "50")
        wait_until(lambda: all(ready(r) for r in robots), START, "every guard ready")
        for trial in range(trials):
            victim = rng.choice(robots)
            _go(session, fleet, robots, bases, victim)
            at = time.time()
            guards[victim].signal(signal.SIGSTOP)
            false_kills += _until_hung(dog, victim, at, period)
            killed = time.time()
            guards[victim].signal(signal.SIGKILL)  # by its pid (its group's): it is stopped
            guards[victim].proc.wait(5.0)
            start_guard(victim)
            sent, heard = wait_for_value(
                partial(bases.first_zero, victim, at), START, f"{victim}'s zero after the hang"
            )
            t.to_kill.append((killed - at) * 1e3)
            t.to_zero.append((sent - at) * 1e3)
            t.to_zero_heard.append((heard - at) * 1e3)
            t.restart.append((sent - killed) * 1e3)
            wait_until(partial(ready, victim), START, f"{victim} ready again")
            if progress is not None:
                progress(
                    f"trial {trial + 1}/{trials}: {victim} hung, killed after "
                    f"{t.to_kill[-1]:.0f} ms, zero after {t.to_zero[-1]:.0f} ms"
                )
    return t.result(trials, period, false_kills, n_robots, guard_nice, began)


@dataclass
class _HungTimes:
    """What :func:`bench_hung` measured, trial by trial (ms): the hang to the zero (by its
    ``sent`` stamp and by its arrival), to the kill, and the kill to the new guard's zero (its
    start-up); the lists grow as the trials run."""

    to_zero: list[float] = field(default_factory=list)
    to_zero_heard: list[float] = field(default_factory=list)
    to_kill: list[float] = field(default_factory=list)
    restart: list[float] = field(default_factory=list)

    def result(
        self,
        trials: int,
        period: float,
        false_kills: int,
        n_robots: int,
        guard_nice: int | None,
        began: float,
    ) -> dict[str, object]:
        """:func:`bench_hung`'s printed result (``began``: its start, monotonic s)."""
        target = (period + HUNG_SLACK) * 1e3
        return {
            "trials": trials,
            "watchdog_s": period,
            "hung_to_zero_ms": figures(self.to_zero),
            "hung_to_zero_heard_ms": figures(self.to_zero_heard),
            "hung_to_kill_ms": figures(self.to_kill),
            "kill_to_zero_ms": figures(self.restart),
            "target_ms": round(target),
            "over_target": sum(v > target for v in self.to_zero),
            "false_kills": false_kills,
            "robots": n_robots,
            "guard_nice": guard_nice,
            "wall_s": round(time.monotonic() - began, 1),
        }


def _go(session: zenoh.Session, fleet: str, robots: list[str], bases: Bases, robot: str) -> None:
    """The go, until every guard confirmed it; then ``robot``'s base drives."""
    deadline = time.monotonic() + START
    while send(session, fleet, make_estop(False, robots, "bench hung")).unconfirmed():
        if time.monotonic() > deadline:
            raise TimeoutError("the guards did not confirm the go")
    since = time.time()
    wait_until(lambda: bases.driving(robot, since), START, f"{robot} driving")


def _until_hung(dog: Watchdog, victim: str, at: float, period: float) -> int:
    """Poll ``dog`` until it finds ``victim`` (stopped at ``at``) hung; how many other guards it
    found silent meanwhile (none was hung: each a false kill)."""
    false_kills = 0
    while True:
        overdue = dog.poll(time.monotonic())
        false_kills += sum(r != victim for r in overdue)  # a guard that was not hung
        if victim in overdue:
            return false_kills
        if time.time() - at > period + START:
            raise TimeoutError(f"the watchdog did not find {victim} hung")
        time.sleep(0.005)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--trials`` and ``--reform-trials``, as ``fleet bench`` has them."""
    parser.add_argument(
        "--trials", type=int, default=100, help="faults: kills and freezes, each (default 100)"
    )
    parser.add_argument(
        "--stop-trials",
        type=int,
        default=30,
        metavar="S",
        help="faults: missed stops, a guard frozen during fleet stop (default 30)",
    )
    parser.add_argument(
        "--reform-trials",
        type=int,
        default=5,
        metavar="R",
        help="faults: kills that also time the re-formation, 5-15 s each (default 5)",
    )


def say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.faults", description=__doc__)
    add_arguments(parser)
    parser.add_argument("--robots", type=int, default=7, help="robots of the team (default 7)")
    parser.add_argument("--seed", type=int, default=1, help="of the choice of robots")
    parser.add_argument("--verbose", action="store_true", help="a line per trial on stderr")
    parser.add_argument(
        "--guard-nice", type=int, metavar="N", help="the guards' niceness (negative needs root)"
    )
    parser.add_argument(
        "--case",
        choices=("kill-freeze", "hung", FORGED),
        default="kill-freeze",
        help="kill-freeze: kill -9 and SIGSTOP of agents, and the missed stops (default); hung: "
        f"SIGSTOP of a guard under the watchdog; {FORGED}: one forged command a trial "
        "(--trials default 30, --robots default 3 for both)",
    )
    args = parser.parse_args(argv)
    given = set(sys.argv[1:] if argv is None else argv)
    if args.case != "kill-freeze":  # their own defaults unless given: 30 trials, 3 robots
        trials = args.trials if "--trials" in given else 30
        robots = args.robots if "--robots" in given else 3
        verbose = say if args.verbose else None
        if args.case == "hung":
            result = bench_hung(trials, robots, progress=verbose, guard_nice=args.guard_nice)
        else:
            result = bench_forged(trials, robots, progress=verbose)
        print(json.dumps(result, indent=2))
        return 0
    if args.trials < 0 or args.reform_trials < 0 or args.stop_trials < 0 or args.robots < 3:
        parser.error("--trials, --reform-trials and --stop-trials must be ≥ 0, --robots ≥ 3")

    result = bench_faults(
        args.trials,
        args.reform_trials,
        args.robots,
        args.seed,
        say if args.verbose else None,
        guard_nice=args.guard_nice,
        stop_trials=args.stop_trials,
    )
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
