"""``fleet-sim``: the kinematic simulator as a Zenoh process.

The details are in docs/runtime.md, "The simulator process (`fleet-sim`)".
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import msgspec
import zenoh

from fleet.config.loader import ConfigError, load_scenario
from fleet.config.paths import frame_count
from fleet.config.schema import Scenario, Team
from fleet.node import dryrun, exits
from fleet.node.argtypes import non_negative_float, positive_float, positive_int
from fleet.node.extras import missing_extra
from fleet.node.loop import StopFlag, Ticker, setup_logging
from fleet.node.zsession import add_zenoh_args, config_from_args, wait_for_subscriber
from fleet.security import names
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, Frame, Inbox, encode
from sim.world import DEFAULT_CMD_TIMEOUT, SimWorld

NAME = "fleet-sim"
INPUTS = {"base": keys.all_bases, "cmd": keys.all_cmds}
"""``--input``: which commands move the robots, the guards' (``base``) or the agents'."""
ENGINES = ("kinematic", "pybullet")
"""``--engine``: the engines (:mod:`sim.engine`) a live sim runs."""
DEFAULT_SUBSTEPS = 4
DEFAULT_ALIVE_TIMEOUT = 30.0  # s of wall time

_POLL = 0.02  # s, how often the liveliness wait looks at what arrived
_SUBSCRIBER_WAIT = 5.0  # s of wall time the clock waits for a first subscriber of the truth
STAMP_SLACK = 1e-6  # s a command's stamp may exceed the newest frame's (float rounding only)

log = logging.getLogger(__name__)


@dataclass
class SimStats:
    frames: int = 0  # frames published
    commands: int = 0  # commands applied to a scenario robot
    repeats: int = 0  # repeats of the command a robot holds (heartbeats): the hold renewed
    overtaken: int = 0  # commands for an older frame than one already applied: ignored
    refused: int = 0  # commands for a frame not produced yet (frame_seq or stamp ahead)
    unknown: int = 0  # well-formed commands for a robot the scenario does not have
    malformed: int = 0  # dropped by the Inbox
    timeouts: int = 0  # robots stopped because their newest command went stale
    late_frames: int = 0  # frames integrated before every active agent's command came
    pause_stops: int = 0  # stops not applied: sent only because the sim held a frame
    wall: float = 0.0  # s of wall time from frame 0 to the last frame
    sim_time: float = 0.0  # s of simulation time over the same frames

    def summary(self) -> str:
        return (
            f"published {self.frames} frames, received {self.commands} commands "
            f"({self.repeats} repeats, {self.overtaken} overtaken ignored, "
            f"{self.refused} refused ahead of the frames), "
            f"dropped {self.malformed} malformed, ignored {self.unknown} for unknown robots, "
            f"stopped {self.timeouts} robots by timeout, {self.late_frames} frames without "
            f"every command, {self.pause_stops} stops caused by its own pauses ignored; "
            f"ran at x{self.sim_time / max(self.wall, 1e-9):.2f} real time"
        )


class CommandSink:
    """The ``robots/*/base`` (or ``cmd``) callback: decode, then hold the command at the
    current sim time; a repeat of the held command renews the hold. It also keeps the
    answers each frame waits for (:meth:`wait_for`)."""

    def __init__(self, world: SimWorld, lock: threading.Lock, stats: SimStats) -> None:
        self._world = world
        self._lock = lock
        self._stats = stats
        self._answered = threading.Condition()
        self._answers: dict[str, tuple[int, float]] = {}  # robot -> (newest frame_seq, wall)
        self._waiting: int | None = None  # the frame wait_for is holding
        self._published: int | None = None  # the newest frame, when the sim holds frames
        self._inbox = Inbox(Command, log=log.warning)
        self._unknown_said: set[str] = set()
        self._taken: dict[str, tuple[int, float, float]] = {}  # robot -> its newest command
        self._newest: dict[str, int] = {}  # robot -> the newest frame_seq it was commanded
        self._produced: tuple[int, float] = (-1, 0.0)  # the newest frame's (seq, stamp)
        self._ahead_said: set[str] = set()

    @property
    def malformed(self) -> int:
        return self._inbox.dropped

    def __call__(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        command = self._inbox.decode(key, sample.payload.to_bytes())
        if command is not None:
            self.take(key, command)

    def produced(self, seq: int, stamp: float) -> None:
        """Note that frame ``seq`` (at ``stamp``) exists: called before it is published, so an
        answer to it can never find it missing."""
        self._produced = (seq, stamp)

    def ahead(self, command: Command) -> bool:
        """Whether ``command`` answers a frame the sim has not produced: its ``frame_seq``
        above the newest frame's seq, or its ``stamp`` above that frame's by more than
        :data:`STAMP_SLACK` (before frame 0: any frame_seq >= 0, any stamp > 0)."""
        seq, stamp = self._produced
        return command.frame_seq > seq or command.stamp > stamp + STAMP_SLACK

    def take(self, key: str, command: Command) -> None:
        """Hold ``command``, which came on ``key``, unless it is a stop caused by the sim's own
        pause, a repeat (the hold renewed), overtaken, or ahead of the frames (refused; a zero
        among those is held as a stop without a frame)."""
        robot = keys.robot_of(key)
        if self.ahead(command):
            with self._lock:
                self._stats.refused += 1
            if key not in self._ahead_said:
                self._ahead_said.add(key)
                seq, stamp = self._produced
                log.warning(
                    f"refusing commands on {key} ahead of the frames: frame_seq "
                    f"{command.frame_seq}, stamp {command.stamp:g} s, the newest frame is "
                    f"{seq} at {stamp:g} s (counted in the summary, not logged again)"
                )
            if command.v != 0.0 or command.w != 0.0:
                return
            command = msgspec.structs.replace(command, frame_seq=-1)
        if command.frame_seq < 0 and robot is not None and self._pause_stop(robot):
            return
        with self._lock:
            if robot is not None and self._repeat(robot, command):
                return
            known = robot is not None and self._world.command(robot, command.v, command.w)
            if known and robot is not None:
                self._stats.commands += 1
                self._taken[robot] = (command.frame_seq, command.v, command.w)
                self._newest[robot] = max(command.frame_seq, self._newest.get(robot, -1))
            else:
                self._stats.unknown += 1
        if known and robot is not None:
            self.answered(robot, command.frame_seq)
        if not known and key not in self._unknown_said:
            self._unknown_said.add(key)
            log.warning(f"ignoring commands on {key}: not a robot of this scenario")

    def _repeat(self, robot: str, command: Command) -> bool:
        """Whether ``command`` needs no new hold (the caller holds the world's lock): a repeat
        of the one ``robot`` holds (its hold renewed), or one for an older frame than a
        command already taken (a heartbeat overtaken by the next command on the way)."""
        if self._taken.get(robot) == (command.frame_seq, command.v, command.w):
            if self._world.refresh(robot):
                self._stats.repeats += 1
                return True
            return False  # the sim's own timeout dropped it: hold it again
        if 0 <= command.frame_seq < self._newest.get(robot, -1):
            self._stats.overtaken += 1
            return True
        return False

    def published(self, seq: int) -> None:
        """Note that frame ``seq`` went out and the sim holds each frame for the commands."""
        with self._answered:
            self._published = seq

    def _pause_stop(self, robot: str) -> bool:
        """Whether a stop without a frame from ``robot`` only answers the sim's own pause: the
        sim is holding frame k for a late agent, or is still integrating the frame it held
        (the newest frame is k, see :meth:`published`), and ``robot`` already answered k. Its
        stale window ran out because the sim paused the frames, which a real rig never does,
        so the stop is counted and not applied. (Applied, it would stop the robot for part of
        a frame that in lockstep it drives through.) The same holds for the guard's zero on
        its own timeout, and for its repeats of the agent's stale stop. Any other stop without
        a frame is applied: the guard's zero for a gone agent is once the next frame is out
        (the guard repeats it every two frame periods); an e-stop's zeros carry the agent's
        ``frame_seq``, and are never taken for this."""
        with self._answered:
            newest = self._waiting if self._waiting is not None else self._published
            if newest is None or self._answers.get(robot, (-1, 0.0))[0] < newest:
                return False
        self._stats.pause_stops += 1
        return True

    def expect(self, robots: Sequence[str]) -> None:
        """Count every one of ``robots`` as active from now on, with no answer yet: the first
        frame waits for each (an agent's commands before it are stops without a frame, which
        are not answers), until it answers or ``wait_for``'s ``active`` s pass without."""
        now = time.monotonic()
        with self._answered:
            for robot in robots:
                self._answers.setdefault(robot, (-1, now))

    def answered(self, robot: str, frame_seq: int) -> None:
        """Note that ``robot``'s agent answered frame ``frame_seq`` (now, by the wall clock).

        Only a newer frame is an answer: a stop without a frame (-1: the agent's stale stop,
        or the guard's zero when the agent is gone or silent) or a frame already answered
        (the guard's repeat) leaves the robot's answer, and the time it came, as they were,
        so a robot whose agent is gone stops counting as active after ``wait_for``'s
        ``active`` s however long its guard keeps sending."""
        if frame_seq < 0:
            return
        with self._answered:
            newest = self._answers.get(robot)
            if newest is not None and frame_seq <= newest[0]:
                return
            self._answers[robot] = (frame_seq, time.monotonic())
            self._answered.notify_all()

    def wait_for(self, seq: int, timeout: float, active: float = 1.0) -> bool:
        """Wait up to ``timeout`` s (wall) until every active robot (one that sent a command in
        the last ``active`` s) answered frame ``seq``; True if they all did."""
        deadline = time.monotonic() + timeout
        with self._answered:
            self._waiting = seq
            try:
                while True:
                    now = time.monotonic()
                    late = [s for s, at in self._answers.values() if now - at < active and s < seq]
                    if not late:
                        return True
                    if now >= deadline:
                        return False
                    self._answered.wait(deadline - now)
            finally:
                self._waiting = None


def wait_alive(
    session: zenoh.Session, fleet: str, robots: Sequence[str], timeout: float, stop: StopFlag
) -> list[str]:
    """Wait until every robot's liveliness token exists; the robots still missing, in order.

    Returns an empty list when all are alive, the missing ones after ``timeout`` s (wall) or
    when ``stop`` is set.
    """
    wanted = set(robots)
    alive: set[str] = set()
    lock = threading.Lock()

    def on_token(sample: zenoh.Sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        if robot not in wanted:
            return
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                alive.add(robot)
            else:
                alive.discard(robot)

    deadline = time.monotonic() + timeout
    with session.liveliness().declare_subscriber(keys.all_alive(fleet), on_token, history=True):
        log.info(f"waiting up to {timeout:g} s for the agents of {', '.join(robots)}")
        said = list(robots)
        while True:
            with lock:
                missing = [r for r in robots if r not in alive]
            if not missing:
                log.info(f"all {len(robots)} agents alive")
                return []
            if missing != said:
                n = len(robots) - len(missing)
                log.info(f"{n}/{len(robots)} agents alive, missing: {', '.join(missing)}")
                said = missing
            remaining = deadline - time.monotonic()
            if remaining <= 0.0 or stop.wait(min(_POLL, remaining)):
                return missing


def run(
    world: SimWorld,
    publisher: zenoh.Publisher,
    lock: threading.Lock,
    *,
    rate: float,
    steps: int,
    substeps: int,
    speed: float,
    stop: StopFlag,
    stats: SimStats,
    sink: CommandSink | None = None,
    wait_for_commands: float = 0.0,
) -> None:
    """Publish frames 0 .. steps-1, integrating ``substeps`` steps between frames.

    With ``wait_for_commands`` > 0, each frame is integrated only once every active agent's
    command for it arrived, or after that many seconds of wall time: faster than real time
    the simulated robots then act on the same commands as in lockstep, however loaded the
    machine is, and a dead agent costs one timeout until it counts as inactive (1 s). A stop
    that an agent sends only because the wait (or the integration after it) outlasted its
    stale window, after it answered the newest frame, is not applied.
    """
    dt = 1.0 / (rate * substeps)  # s of simulation time per tick
    ticker: Ticker | None = None
    if sink is not None and wait_for_commands > 0.0:
        sink.expect(world.robot_ids)  # frame 0 waits for every robot's first answer
    start = time.monotonic()
    for k in range(steps):
        stamp = k / rate
        stats.wall, stats.sim_time = time.monotonic() - start, stamp
        with lock:
            bodies = world.bodies(stamp)
        if sink is not None:
            sink.produced(k, stamp)
        publisher.put(encode(Frame(seq=k, stamp=stamp, bodies=bodies, sent=time.time())))
        stats.frames += 1
        if sink is not None and wait_for_commands > 0.0:
            sink.published(k)
        if k == steps - 1:
            return
        if ticker is None:  # the clock starts with frame 0
            ticker = Ticker(dt / speed)
        if sink is not None and wait_for_commands > 0.0 and not sink.wait_for(k, wait_for_commands):
            stats.late_frames += 1
        for _ in range(substeps):
            if ticker.wait(stop):
                return
            with lock:
                world.step(dt)


@dataclass(frozen=True)
class _Options:
    """How :func:`main` runs the sim (the CLI's flags)."""

    speed: float = 1.0
    substeps: int = DEFAULT_SUBSTEPS
    start_when_alive: bool = False
    alive_timeout: float = DEFAULT_ALIVE_TIMEOUT
    wait_for_commands: float = 0.0


def main(
    scenario: Scenario,
    config: zenoh.Config,
    fleet: str,
    *,
    speed: float = 1.0,
    substeps: int = DEFAULT_SUBSTEPS,
    cmd_timeout: float = DEFAULT_CMD_TIMEOUT,
    start_when_alive: bool = False,
    alive_timeout: float = DEFAULT_ALIVE_TIMEOUT,
    wait_for_commands: float = 0.0,
    source: str = "base",
    stop: StopFlag | None = None,
    engine: str = "kinematic",
    gui: bool = False,
) -> int:
    """Run ``scenario`` over a session opened from ``config``, moving the robots under the
    commands of ``source`` (``base``: the guards', ``cmd``: the agents') in the engine named
    ``engine``; the process's exit status."""
    inputs = INPUTS.get(source)
    if inputs is None:
        raise ValueError(f"unknown input {source!r}, expected one of {', '.join(INPUTS)}")
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f"speed must be finite and > 0, got {speed!r}")
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps!r}")
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}, expected kinematic or pybullet")
    options = _Options(speed, substeps, start_when_alive, alive_timeout, wait_for_commands)
    # the physics world (sim/physics.py) only when asked for
    world = SimWorld.from_scenario(scenario, cmd_timeout, engine=engine, gui=gui)
    try:
        return _serve(
            scenario,
            world,
            config,
            fleet=fleet,
            commands=inputs(fleet),
            options=options,
            stop=stop or StopFlag(),
        )
    finally:
        world.close()


def _serve(
    scenario: Scenario,
    world: SimWorld,
    config: zenoh.Config,
    *,
    fleet: str,
    commands: str,
    options: _Options,
    stop: StopFlag,
) -> int:
    """Open the session and run the frames in ``world``, moved by the commands on the key
    expression ``commands``; the exit status."""
    truth = keys.truth(fleet)
    lock = threading.Lock()
    stats = SimStats()
    sink = CommandSink(world, lock, stats)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as err:
        log.error(f"cannot open the zenoh session: {err}")
        return exits.FAILURE
    status = exits.OK
    with (
        session,
        session.declare_subscriber(commands, sink),
        session.declare_publisher(truth, encoding=zenoh.Encoding(ENCODING)) as pub,
    ):
        if options.start_when_alive:
            timeout = options.alive_timeout
            missing = wait_alive(session, fleet, world.robot_ids, timeout, stop)
            if missing and not stop.is_set():
                log.error(f"gave up after {timeout:g} s: no agent alive for {', '.join(missing)}")
                status = exits.NOT_ALIVE
        if status == exits.OK and not stop.is_set():
            if not wait_for_subscriber(pub, _SUBSCRIBER_WAIT, stop) and not stop.is_set():
                log.warning(
                    f"nobody subscribes to the truth after {_SUBSCRIBER_WAIT:g} s: starting anyway"
                )
            steps = frame_count(scenario)
            log.info(
                f"running {scenario.name!r}: {steps} frames at {scenario.rate:g} Hz, "
                f"speed x{options.speed:g}, on {truth}, moved by {commands}"
            )
            run(
                world,
                pub,
                lock,
                rate=scenario.rate,
                steps=steps,
                substeps=options.substeps,
                speed=options.speed,
                stop=stop,
                stats=stats,
                sink=sink,
                wait_for_commands=options.wait_for_commands,
            )
    if status == exits.OK:
        _summary(world, sink, lock, stats)
    return status


def _summary(world: SimWorld, sink: CommandSink, lock: threading.Lock, stats: SimStats) -> None:
    """Log what the run did: the stats, and an engine's contact steps."""
    with lock:
        stats.malformed = sink.malformed
        stats.timeouts = world.timeouts
    log.info(stats.summary())
    if world.engine.collides:
        log.info(
            f"{world.engine.name}: {world.physical_steps} physics steps with a robot-robot or "
            f"robot-target contact, {world.scene_steps} with a wall or an obstacle"
        )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=NAME,
        description="Kinematic simulator: publishes a scenario's ground truth on "
        "fleet/NAME/sim/truth and moves the robots under their commands.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    p.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        metavar="K",
        help="simulation time per wall-clock time (default: 1)",
    )
    p.add_argument(
        "--substeps",
        type=positive_int,
        default=DEFAULT_SUBSTEPS,
        metavar="N",
        help=f"integration steps per frame (default: {DEFAULT_SUBSTEPS})",
    )
    p.add_argument(
        "--cmd-timeout",
        type=positive_float,
        default=DEFAULT_CMD_TIMEOUT,
        metavar="S",
        help="a robot stops when its newest command is older than S s of simulation time "
        f"(default: {DEFAULT_CMD_TIMEOUT:g})",
    )
    p.add_argument(
        "--start-when-alive",
        action="store_true",
        help="start the clock only once every robot's agent holds its liveliness token",
    )
    p.add_argument(
        "--alive-timeout",
        type=positive_float,
        default=DEFAULT_ALIVE_TIMEOUT,
        metavar="S",
        help="with --start-when-alive, give up (exit 3) after S s of wall time "
        f"(default: {DEFAULT_ALIVE_TIMEOUT:g})",
    )
    p.add_argument(
        "--wait-for-commands",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="integrate each frame only once every active agent answered it, or after S s of "
        "wall time (default: 0, never wait)",
    )
    p.add_argument(
        "--input",
        choices=sorted(INPUTS),
        default="base",
        help="what moves the robots: base, the guards' robots/ID/base (as on the hardware; "
        "the default), or cmd, the agents' robots/ID/cmd (runs without guards)",
    )
    dryrun.add_dry_run(p)
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="kinematic",
        help="kinematic: exact unicycles (the default); pybullet: TurtleBot3 bodies with "
        "wheels and contacts (sim/physics.py, docs/physics.md)",
    )
    p.add_argument(
        "--gui",
        action="store_true",
        help="with --engine pybullet: open PyBullet's window (needs a display)",
    )
    add_zenoh_args(p)
    return p


def cli(argv: Sequence[str] | None = None) -> int:
    """``fleet-sim``: parse, load the scenario, run :func:`main`; its exit status."""
    stop = StopFlag()  # first, so that Ctrl-C while loading is a clean stop too
    args = build_parser().parse_args(argv)
    setup_logging(NAME)
    if args.gui and args.engine != "pybullet":
        log.error("--gui needs --engine pybullet")
        return exits.USAGE
    if args.gui and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        log.error("--gui: no display here (DISPLAY is not set); run headless without it")
        return exits.USAGE
    if args.engine == "pybullet":
        try:
            import pybullet  # noqa: F401
        except ModuleNotFoundError as err:
            log.error(missing_extra(err, "--engine pybullet") or str(err))
            return exits.USAGE
    try:
        scenario = load_scenario(args.scenario)
        config = config_from_args(args, names.SIM, Team.of(scenario))
    except (ConfigError, ValueError) as err:
        log.error(str(err))
        return exits.USAGE
    except zenoh.ZError as err:
        log.error(f"bad zenoh configuration: {err}")
        return exits.USAGE
    if args.dry_run:
        dryrun.say(
            NAME,
            f"scenario {scenario.name}: {frame_count(scenario)} frames at {scenario.rate:g} Hz, "
            f"x{args.speed:g}, truth on {keys.truth(args.fleet)}, moved by "
            f"{INPUTS[args.input](args.fleet)}, {dryrun.session(config)}",
        )
        return exits.OK
    return main(
        scenario,
        config,
        args.fleet,
        speed=args.speed,
        substeps=args.substeps,
        cmd_timeout=args.cmd_timeout,
        start_when_alive=args.start_when_alive,
        alive_timeout=args.alive_timeout,
        wait_for_commands=args.wait_for_commands,
        source=args.input,
        stop=stop,
        engine=args.engine,
        gui=args.gui,
    )
