"""The robot-agent process: mocap frames in over Zenoh, this robot's commands out.

``robot-agent FILE --robot ID [--speed K] [zenoh flags]``. FILE is a fleet file or a scenario
(only its team is used). The agent subscribes to ``fleet/{fleet}/mocap/frame``, keeps only the
newest frame, runs this robot's control step on it and publishes the command on
``robots/{id}/cmd`` and its internals on ``robots/{id}/telemetry``, while holding the
liveliness token ``robots/{id}/alive``. Without usable frames it publishes zero commands at
the frame rate, saying why. SIGINT and SIGTERM stop it after one last zero command.

The agent never writes to the base: its robot's guard (``robot-guard``) does, and writes ROS 2
``cmd_vel``. The agent listens to its guard's state (``robots/{id}/guard``, and asks for it
once at start): while the guard says the robot is not armed, each frame is answered by a zero
with status ``"estopped"`` and the PID starts over. An agent that never hears a guard (alone,
as in tests) drives as if armed.

``--dry-run`` checks everything a start would and says in one line what would run, without
opening a session (:mod:`fleet.node.dryrun`); every argument error is found before the session
opens, so it is exit 2 even with the router down.

Exit status (:mod:`fleet.node.exits`): OK (0) after a clean stop, FAILURE (1) when Zenoh fails,
USAGE (2) for a bad file, robot or flag.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import zenoh

from fleet.config.schema import Team
from fleet.control.occlusion import DROP_AFTER
from fleet.node import dryrun, exits, realtime
from fleet.node.argtypes import RobotsAction, non_negative_float, positive_float
from fleet.node.loop import LatestSlot, StopFlag, Ticker, setup_logging
from fleet.node.robot_start import robot_start
from fleet.node.silence import Silence
from fleet.node.zsession import add_zenoh_args, open_session
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Frame, GuardState, Inbox, encode
from robot_agent.controller import Controller, Output

NAME = "robot-agent"
MAX_WAIT = 0.05  # s, longest the loop blocks before it looks at the stop flag again

log = logging.getLogger(__name__)


class GuardView:
    """The newest state heard from this robot's guard (thread-safe; None before any)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state: GuardState | None = None

    def put(self, state: GuardState) -> None:
        with self._lock:
            if self._state is None or state.sent >= self._state.sent:
                self._state = state

    def held(self) -> str | None:
        """Why the guard holds the robot stopped (not armed), or None when it may drive."""
        with self._lock:
            state = self._state
        if state is None or state.armed:
            return None
        return f"guard: {state.zero or 'disarmed'} ({state.why})"


class Summary(NamedTuple):
    frames: int  # frames handled
    stale_periods: int  # times the inputs went stale
    dropped: int  # malformed frames dropped
    faults: int  # steps that gave a non-finite number or failed
    skipped: int  # frames overwritten by a newer one before the loop took them
    commands: int  # commands published, the final zero included

    def line(self) -> str:
        return (
            f"{self.frames} frames handled, {self.stale_periods} stale periods, "
            f"{self.dropped} malformed dropped, {self.faults} faults, "
            f"{self.skipped} skipped for a newer frame, {self.commands} commands sent"
        )


def main(
    team: Team,
    robot_id: str,
    config: zenoh.Config,
    *,
    fleet: str,
    speed: float = 1.0,
    stop: StopFlag | None = None,
    realtime_priority: int | None = None,
    drop_after: float = DROP_AFTER,
) -> Summary:
    """Run the agent of ``robot_id`` until ``stop`` is set (by default, SIGINT or SIGTERM);
    with ``realtime_priority``, the threads that answer frames at that SCHED_FIFO priority
    (:mod:`fleet.node.realtime`); ``drop_after``: how long (s of frame time) an occluded
    teammate stays in this robot's safety filter (:mod:`fleet.control.occlusion`)."""
    stop = stop if stop is not None else StopFlag()
    controller = Controller(
        team, robot_id, speed=speed, start=time.monotonic(), drop_after=drop_after
    )
    inbox: Inbox[Frame] = Inbox(Frame, log=log.warning)
    inbox_lock = threading.Lock()
    slot: LatestSlot[Frame] = LatestSlot()
    encoding = zenoh.Encoding(ENCODING)
    guard = GuardView()
    guard_inbox: Inbox[GuardState] = Inbox(GuardState, log=log.warning)
    promote = realtime.promoter(realtime_priority, log.warning)
    work = Work([controller], slot, stop, promote)
    commands = 0
    silence = Silence(
        fleet,
        f"a frame on {keys.frame(fleet)}",
        dryrun.session(config),
        log=log,
        start=time.monotonic(),
    )

    def on_sample(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        silence.hear()
        with inbox_lock:
            frame = inbox.decode(str(sample.key_expr), sample.payload.to_bytes())
        if frame is not None:
            work.offer(frame)

    def on_guard(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        with inbox_lock:
            state = guard_inbox.decode(str(sample.key_expr), sample.payload.to_bytes())
        if state is not None:
            guard.put(state)

    log.info(
        f"robot {controller.reader.index + 1} of {len(team.robots)} of team {team.name!r}, "
        f"fleet {fleet!r}, frames every {controller.period * 1e3:.1f} ms "
        f"(stale after {controller.stale_after * 1e3:.1f} ms)"
        f"{realtime.clause(realtime_priority)}",
    )
    with (
        open_session(config, stop, log=log.warning) as session,
        session.declare_publisher(keys.cmd(fleet, robot_id), encoding=encoding) as cmd_pub,
        session.declare_publisher(keys.telemetry(fleet, robot_id), encoding=encoding) as tel_pub,
        session.declare_subscriber(keys.frame(fleet), on_sample),
        session.declare_subscriber(keys.guard(fleet, robot_id), on_guard),
        session.liveliness().declare_token(keys.alive(fleet, robot_id)),
        silence.started(),  # one warning when no frame came in 5 s: a wrong fleet or router
    ):
        # The guard's state as it is now (it publishes changes, and each second, from then on).
        session.get(keys.guard(fleet, robot_id), _on_reply(on_guard), timeout=1.0)

        def publish(out: Output) -> None:
            nonlocal commands
            cmd_pub.put(encode(out.command))
            tel_pub.put(encode(out.telemetry))
            commands += 1

        work.start(one_answer(work, controller, inbox, guard.held, publish))
        try:
            _loop(controller, work, inbox, publish)
        except KeyboardInterrupt:  # SIGINT before the StopFlag was installed
            pass
        finally:
            with work.lock:
                work.closed = True  # no frame is handled after the final zero
                publish(controller.on_stop(inbox.dropped))  # the one final zero command
    work.raise_failure()
    summary = Summary(
        controller.frames,
        controller.stale_periods,
        inbox.dropped,
        controller.faults,
        slot.overwritten,
        commands,
    )
    log.info(f"stopped: {summary.line()}")
    return summary


def _on_reply(on_sample: Callable[[zenoh.Sample], None]) -> Callable[[zenoh.Reply], None]:
    """A query's reply handler that gives each good reply's sample to ``on_sample``."""

    def on_reply(reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            on_sample(reply.ok)

    return on_reply


class Work:
    """Who answers a frame, and the lock around the controllers and the publishers.

    The thread zenoh-python runs the frame subscriber's callback in answers the frame it has
    just decoded when no one else is working (:meth:`offer`): one thread wake less on the way
    from frame to command than handing it to the main loop (0.15-0.2 ms on the 2-core
    development VM, docs/runtime.md). When the main loop is working (a stale zero, or a frame
    it took), the frame waits in the slot for it, and a newer one replaces it. The main loop
    sends the stale zeros; ``stale_ticking`` says it is sending them at the frame rate (a frame
    answered ends that). One agent's answer is :func:`one_answer`; a host's, every agent's in
    turn (robot_agent/host.py)."""

    def __init__(
        self,
        controllers: Sequence[Controller],
        slot: LatestSlot[Frame],
        stop: StopFlag,
        promote: Callable[[], None] | None = None,
    ) -> None:
        self.lock = threading.Lock()
        self.closed = False  # the final zero is out: no frame is answered after it
        self.stale_ticking = False
        self._controllers = list(controllers)
        self._slot = slot
        self._answer: Callable[[Frame, float], bool] | None = None
        self._min_gap = 0.5 * controllers[0].period  # s between two frames that come in step
        self._last_offer = -math.inf
        self._ticker: Ticker | None = None  # the main loop's, while the inputs are stale
        self._stop = stop
        self._failed: list[BaseException] = []  # an error in the callback's thread
        # Called first in each thread that answers (fleet.node.realtime.Promoter: --realtime)
        self._promote = promote

    def start(self, answer: Callable[[Frame, float], bool]) -> None:
        """Frames are answered from here on by ``answer(frame, now)``, with :attr:`lock` held
        (False: the frame was not newer than the last one)."""
        with self.lock:
            self._answer = answer

    def offer(self, frame: Frame) -> None:
        """From Zenoh's callback: answer ``frame`` now if it comes in step (see below) and no
        one else is working, else leave it in the slot for the main loop.

        In step: at least half a frame period after the one before, and within the stale
        window. Frames that come bunched are a backlog being delivered (the process was held
        off the CPU, or stopped and resumed): answered here one by one, each would get a
        command from old poses. Through the slot a newer one replaces each, and the main loop
        answers the newest, as it does after a stale window. An error here stops the process:
        it is kept for :meth:`raise_failure` and the stop flag set."""
        try:
            if self._promote is not None:
                self._promote()
            self._offer(frame)
        except Exception as err:  # handed to the main thread: the process ends with it
            self._failed.append(err)
            self._stop.set()

    def raise_failure(self) -> None:
        """Raise the error that stopped the callback's thread, if one did."""
        if self._failed:
            raise self._failed[0]

    def _offer(self, frame: Frame) -> None:
        now = time.monotonic()
        bunched = now - self._last_offer < self._min_gap
        self._last_offer = now
        stale = any(c.is_stale(now) for c in self._controllers)
        if bunched or stale or not self.lock.acquire(blocking=False):
            self._slot.put(frame)
            return
        try:
            if self.closed:
                return
            if self._answer is None:  # not started: the main loop takes it once it is
                self._slot.put(frame)
                return
            if self._slot.take(0.0) is not None:  # an older one waited: skipped for this one
                self._slot.overwritten += 1
            self._answer(frame, now)
        finally:
            self.lock.release()

    def run(self, turn: Callable[[Frame | None, bool, float], bool]) -> None:
        """The main loop, until stopped or closed: wait for a frame in the slot (live, until
        the first controller's stale window ends, ``MAX_WAIT`` at most; stale, one tick of the
        frame rate, so the first frame after a gap is answered at most one period late),
        answer it, then ``turn(frame or None, answered, now)``, with :attr:`lock` held, sends
        the stale zeros and says whether the inputs are stale, which starts the ticks (a frame
        answered, here or in the callback, ends them)."""
        if self._promote is not None:
            self._promote()
        lead = self._controllers[0]
        while not self._stop.is_set():
            if self._ticker is None:
                deadline = lead.stale_after - (time.monotonic() - lead.last_arrival)
                frame = self._slot.take(min(max(deadline, 0.0), MAX_WAIT))
            elif self._ticker.wait(self._stop):
                break
            else:
                frame = self._slot.take(0.0)
            with self.lock:
                if self.closed:
                    break
                now = time.monotonic()
                assert self._answer is not None, "Work.start first"
                handled = frame is not None and self._answer(frame, now)
                stale = turn(frame, handled, now)
                if handled:
                    self._ticker = None
                elif stale and self._ticker is None:
                    self._ticker = Ticker(lead.period)
                    self.stale_ticking = True
                if not self.stale_ticking:  # a frame answered in Zenoh's callback ended them
                    self._ticker = None


def one_answer(
    work: Work,
    controller: Controller,
    inbox: Inbox[Frame],
    held: Callable[[], str | None],
    publish: Callable[[Output], None],
) -> Callable[[Frame, float], bool]:
    """One agent's answer to a frame, for :meth:`Work.start`."""

    def answer(frame: Frame, now: float) -> bool:
        dropped = inbox.dropped
        if not work.stale_ticking and controller.is_stale(now):
            # A frame comes, but the window passed without a stale tick (the process was
            # stopped, SIGSTOP then SIGCONT, or starved of CPU): the inputs were stale, and the
            # stream says so before the frame (whose PID starts over if frames were lost).
            publish(controller.on_stale(now, dropped))
        if not controller.accepts(frame):
            return False
        reason = held()
        if reason is None:
            publish(controller.on_frame(frame, now, dropped))
        else:
            publish(controller.on_estopped(frame, now, reason, dropped))
        work.stale_ticking = False
        return True

    return answer


def _loop(
    controller: Controller,
    work: Work,
    inbox: Inbox[Frame],
    publish: Callable[[Output], None],
) -> None:
    """Answer the frames Zenoh's callback left in the slot (:meth:`Work.run`); while stale,
    send zero commands at the frame rate. While the guard holds the robot stopped, each frame
    is answered by a zero with status ``"estopped"`` and the PID starts over
    (:func:`one_answer`)."""

    def turn(frame: Frame | None, handled: bool, now: float) -> bool:
        stale = not handled and controller.is_stale(now)
        if stale:
            publish(controller.on_stale(now, inbox.dropped))
        return stale

    work.run(turn)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=NAME,
        description="One robot's encirclement controller: mocap frames in, commands out.",
    )
    parser.add_argument("file", metavar="FILE", help="fleet file or scenario file (TOML)")
    parser.add_argument(
        "--robot",
        required=True,
        action=RobotsAction,
        metavar="ID",
        help="this robot's id in FILE; repeated, one process hosts the agents of several "
        "robots (simulation: robot_agent/host.py; not with --tls)",
    )
    parser.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        metavar="K",
        help="simulation time factor: frames come at rate * K per wall second (default: 1)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field of FILE, e.g. control.d=1.2 (repeatable)",
    )
    parser.add_argument(
        "--drop-after",
        type=non_negative_float,
        default=DROP_AFTER,
        metavar="S",
        help="a teammate whose body is invalid stays in this robot's safety filter for S s of "
        "frame time, at its last valid pose, grown by its v_max times the time since; give "
        f"the bridge's --drop-after (default: {DROP_AFTER:g})",
    )
    realtime.add_realtime_arg(parser, "the threads that answer frames")
    dryrun.add_dry_run(parser)
    add_zenoh_args(parser)
    return parser


def cli(argv: Sequence[str] | None = None) -> int:
    """``robot-agent``: parse, load the team, run :func:`main`; the exit status."""
    try:
        args = build_parser().parse_args(argv)
        setup_logging(f"{NAME} {','.join(args.robots)}")
        if (refused := realtime.refused(args.realtime)) is not None:
            log.error(refused)
            return exits.USAGE
        if len(args.robots) > 1:  # several robots hosted in this process
            from robot_agent.host import host_cli

            return host_cli(args, args.robots, StopFlag)
        started = robot_start(args, log, "agent")
        if isinstance(started, int):
            return started
        team, config = started
        if args.dry_run:
            dryrun.say(
                NAME,
                f"{args.robot} of team {team.name} ({len(team.robots)} robots), fleet "
                f"{args.fleet}, frames at {team.rate * args.speed:g} Hz"
                f"{realtime.clause(args.realtime)}, {dryrun.session(config)}",
            )
            return exits.OK
        stop = StopFlag()  # from here on SIGINT and SIGTERM stop the agent cleanly
        main(
            team,
            args.robot,
            config,
            fleet=args.fleet,
            speed=args.speed,
            stop=stop,
            realtime_priority=args.realtime,
            drop_after=args.drop_after,
        )
    except zenoh.ZError as err:
        log.error(f"zenoh: {err}")
        return exits.FAILURE
    except KeyboardInterrupt:  # Ctrl-C before the StopFlag was installed
        return exits.OK
    return exits.OK
