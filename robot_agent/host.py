"""Several robot agents in one process, for simulation: ``robot-agent FILE --robot r1 --robot r2``.

On hardware each robot's computer runs one agent. In simulation 20 to 50 agents share a laptop,
and one process per agent costs each of them a process's wake-up and cold caches on every frame
(docs/runtime.md). A host runs them in one process: one Zenoh session, ONE subscriber on
``mocap/frame`` whose frame is decoded once and read once (:class:`robot_agent.frames.SharedRead`),
then every hosted agent computes its step on it in turn (in the order of ``--robot``), and then
the commands go out back to back, then the telemetry (:func:`host_answer` says why: one wake of
Zenoh's sending thread for the lot, not one per command).

Each hosted agent keeps everything a separate agent has: its own :class:`Controller` (PID state,
slots, sequence numbers, staleness), its publishers on ``robots/{id}/cmd`` and
``robots/{id}/telemetry``, its liveliness token ``robots/{id}/alive``, its guard's state
(``robots/{id}/guard``, subscribed and queried at start) and its final zero. On the wire nothing
tells a hosted agent from a separate one: the same keys, the same messages, bit for bit
(``tests/robot_agent/test_host.py``). Killing the host takes every token it holds at once.

All hosted agents see the same frames at the same times, so their staleness is the same: the
loop waits on the first agent's window, and while the inputs are stale every agent sends its
zero at each tick, as it would alone.

Not with ``--tls``: under access control each agent is a member with its own certificate
(``agent-<id>``), and one session shows one certificate; such a host would need a session per
robot. The host refuses ``--tls`` with several ``--robot`` (one line, exit status USAGE).
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections.abc import Callable, Sequence

import msgspec
import zenoh

from fleet.config.schema import Team
from fleet.control.occlusion import DROP_AFTER
from fleet.control.shared import StepShare
from fleet.node import dryrun, exits, realtime
from fleet.node.loop import LatestSlot, StopFlag
from fleet.node.robot_start import host_start
from fleet.node.zsession import open_session
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Frame, GuardState, Inbox, encode
from robot_agent.controller import Controller, Output
from robot_agent.frames import SharedRead
from robot_agent.process import GuardView, Summary, Work, _on_reply

log = logging.getLogger(__name__)
_NO_TLS = (
    "--tls with several --robot: each agent is a member with its own certificate and a "
    "session shows one; run one robot-agent per robot"
)


class Hosted:
    """One hosted agent: its controller, its guard's state and where its outputs go."""

    def __init__(self, controller: Controller) -> None:
        self.controller = controller
        self.robot = controller.robot
        self.guard = GuardView()
        self.commands = 0
        self._cmd: zenoh.Publisher | None = None
        self._tel: zenoh.Publisher | None = None

    def attach(self, cmd: zenoh.Publisher, tel: zenoh.Publisher) -> None:
        self._cmd, self._tel = cmd, tel

    def publish(self, out: Output) -> None:
        """The command and then the telemetry, at once."""
        self.command(out)
        self.telemetry(out)

    def command(self, out: Output) -> None:
        """The command, its ``sent`` the wall clock now (the host puts it after every hosted
        agent's step, not right after its own: :func:`host_answer`)."""
        if self._cmd is None:
            raise RuntimeError(f"hosted agent {self.robot}: no publishers yet")
        self._cmd.put(encode(msgspec.structs.replace(out.command, sent=time.time())))
        self.commands += 1

    def telemetry(self, out: Output) -> None:
        if self._tel is None:
            raise RuntimeError(f"hosted agent {self.robot}: no publishers yet")
        self._tel.put(encode(out.telemetry))


def host_main(
    team: Team,
    robot_ids: Sequence[str],
    config: zenoh.Config,
    *,
    fleet: str,
    speed: float = 1.0,
    stop: StopFlag | None = None,
    realtime_priority: int | None = None,
    drop_after: float = DROP_AFTER,
) -> list[Summary]:
    """Run the agents of ``robot_ids`` in this process until ``stop`` is set; each one's
    summary, in the order of ``robot_ids``. ``realtime_priority``: as for one agent
    (:func:`robot_agent.process.main`)."""
    if not robot_ids:
        raise ValueError("host_main: no robot to host")
    if len(set(robot_ids)) != len(robot_ids):
        raise ValueError(f"host_main: a robot is named twice in {list(robot_ids)}")
    stop = stop if stop is not None else StopFlag()
    start = time.monotonic()
    shared = SharedRead()
    share = StepShare()  # the hull, q_c and Kabsch angle of a frame, computed once for all
    agents = [
        Hosted(Controller(team, rid, speed=speed, start=start, share=share, drop_after=drop_after))
        for rid in robot_ids
    ]
    for agent in agents:
        agent.controller.reader.share(shared)
    inbox: Inbox[Frame] = Inbox(Frame, log=log.warning)
    slot: LatestSlot[Frame] = LatestSlot()
    encoding = zenoh.Encoding(ENCODING)
    guard_lock = threading.Lock()

    promote = realtime.promoter(realtime_priority, log.warning)
    work = Work([a.controller for a in agents], slot, stop, promote)

    def on_sample(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        frame = inbox.decode(str(sample.key_expr), sample.payload.to_bytes())  # once per host
        if frame is not None:
            work.offer(frame)

    def guard_handler(agent: Hosted) -> Callable[[zenoh.Sample], None]:
        states: Inbox[GuardState] = Inbox(GuardState, log=log.warning)

        def on_guard(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            with guard_lock:
                state = states.decode(str(sample.key_expr), sample.payload.to_bytes())
            if state is not None:
                agent.guard.put(state)

        return on_guard

    lead = agents[0].controller
    log.info(
        f"hosting {len(agents)} agents ({', '.join(robot_ids)}) of team {team.name!r}, "
        f"fleet {fleet!r}, frames every {lead.period * 1e3:.1f} ms "
        f"(stale after {lead.stale_after * 1e3:.1f} ms){realtime.clause(realtime_priority)}",
    )
    with open_session(config, stop, log=log.warning) as session:
        undeclare: list[Callable[[], None]] = []
        try:
            # Frames first, as one agent does: once a token is seen, frames reach the host (one
            # that comes before the start waits in the slot).
            frames = session.declare_subscriber(keys.frame(fleet), on_sample)
            undeclare.append(frames.undeclare)
            for agent in agents:
                cmd = session.declare_publisher(keys.cmd(fleet, agent.robot), encoding=encoding)
                tel = session.declare_publisher(
                    keys.telemetry(fleet, agent.robot), encoding=encoding
                )
                agent.attach(cmd, tel)
                undeclare += [cmd.undeclare, tel.undeclare]
                on_guard = guard_handler(agent)
                sub = session.declare_subscriber(keys.guard(fleet, agent.robot), on_guard)
                token = session.liveliness().declare_token(keys.alive(fleet, agent.robot))
                undeclare += [sub.undeclare, token.undeclare]
                session.get(keys.guard(fleet, agent.robot), _on_reply(on_guard), timeout=1.0)
            work.start(host_answer(work, agents, inbox))
            try:
                host_loop(agents, work, inbox)
            except KeyboardInterrupt:  # SIGINT before the StopFlag was installed
                pass
            finally:
                with work.lock:
                    work.closed = True  # no frame is answered after the final zeros
                    for agent in agents:  # each one's final zero
                        agent.publish(agent.controller.on_stop(inbox.dropped))
        finally:
            for release in reversed(undeclare):
                release()
    work.raise_failure()
    summaries = [
        Summary(
            a.controller.frames,
            a.controller.stale_periods,
            inbox.dropped,
            a.controller.faults,
            slot.overwritten,
            a.commands,
        )
        for a in agents
    ]
    for agent, summary in zip(agents, summaries, strict=True):
        log.info(f"{agent.robot} stopped: {summary.line()}")
    return summaries


def host_answer(
    work: Work, agents: Sequence[Hosted], inbox: Inbox[Frame]
) -> Callable[[Frame, float], bool]:
    """The host's answer to a frame, for :meth:`~robot_agent.process.Work.start`: every agent
    answers in turn, each as it would alone (:func:`robot_agent.process.one_answer`); every
    step first, then every command, then every telemetry; True when one of them took the frame.

    The commands go out together, after the last step, not each after its own step: each put
    wakes Zenoh's sending thread, and a put between two steps woke it (and the kernel switched
    to it) about once a command, 50 times a frame with 50 agents. Put back to back, the puts
    find that thread still busy and are batched. 50 agents at 100 Hz on the 2-core VM, one host,
    the sim not waiting: missed frames 2.5 % -> 0.04-0.44 %, frame -> last command p50 5.9 ->
    4.2 ms (docs/runtime.md). The first agent's command leaves later by the other agents' steps
    (about 2.5 ms for 50); the last one's, sooner. Each command's ``sent`` is stamped at its put.
    """

    def answer(frame: Frame, now: float) -> bool:
        handled = False
        dropped = inbox.dropped
        told: list[tuple[Hosted, Output]] = []  # put after every step: see above
        for agent in agents:
            controller = agent.controller
            if not work.stale_ticking and controller.is_stale(now):
                agent.publish(controller.on_stale(now, dropped))  # as one_answer: see there
            if controller.accepts(frame):
                reason = agent.guard.held()
                if reason is None:
                    out = controller.on_frame(frame, now, dropped)
                else:
                    out = controller.on_estopped(frame, now, reason, dropped)
                told.append((agent, out))
                handled = True
            elif controller.is_stale(now):
                agent.publish(controller.on_stale(now, dropped))
        for agent, out in told:
            agent.command(out)
        for agent, out in told:
            agent.telemetry(out)
        if handled:
            work.stale_ticking = False
        return handled

    return answer


def host_loop(agents: Sequence[Hosted], work: Work, inbox: Inbox[Frame]) -> None:
    """:func:`robot_agent.process._loop` for several agents on one stream of frames: each
    frame the callback left in the slot (or each stale tick) is handled by every agent in turn,
    each as it would alone."""

    def turn(frame: Frame | None, handled: bool, now: float) -> bool:
        if frame is not None:  # those that did not take it and are stale said so in host_answer
            return any(a.controller.is_stale(now) for a in agents)
        stale = False
        for agent in agents:
            if agent.controller.is_stale(now):
                stale = True
                agent.publish(agent.controller.on_stale(now, inbox.dropped))
        return stale

    work.run(turn)


def host_cli(args: argparse.Namespace, robots: Sequence[str], stop_factory: type[StopFlag]) -> int:
    """The CLI of a host of several ``robots`` (``args`` parsed by robot-agent's parser)."""
    started = host_start(args, robots, log, "agent", _NO_TLS)
    if isinstance(started, int):
        return started
    team, config, _ = started
    if getattr(args, "dry_run", False):
        dryrun.say(
            "robot-agent",
            f"{','.join(robots)} of team {team.name} ({len(team.robots)} robots) in one process, "
            f"fleet {args.fleet}, frames at {team.rate * args.speed:g} Hz"
            f"{realtime.clause(args.realtime)}, {dryrun.session(config)}",
        )
        return exits.OK
    stop = stop_factory()  # from here on SIGINT and SIGTERM stop the host cleanly
    host_main(
        team,
        robots,
        config,
        fleet=args.fleet,
        speed=args.speed,
        drop_after=args.drop_after,
        stop=stop,
        realtime_priority=args.realtime,
    )
    return exits.OK
