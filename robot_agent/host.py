"""The agents of one process: ``robot-agent FILE --robot r1 [--robot r2 ...]``, a host of N >= 1.

One Zenoh session and one subscriber on ``mocap/frame``; each agent keeps its own controller,
keys, liveliness token, guard's state and final zero, so on the wire a hosted agent is a
separate one, bit for bit (``tests/robot_agent/test_host.py``). Several share the frame's
read (:class:`robot_agent.frames.SharedRead`) and what every step computes alike
(:class:`fleet.control.shared.StepShare`), and their commands go out back to back
(:func:`host_answer`). Hardware runs a host of one; why simulation hosts several, and why not
with ``--tls``: docs/runtime.md.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import msgspec
import zenoh

from fleet.config.schema import Team
from fleet.control.occlusion import DROP_AFTER
from fleet.control.shared import StepShare
from fleet.node import realtime
from fleet.node.loop import LatestSlot, StopFlag
from fleet.node.silence import from_now
from fleet.node.zsession import open_session
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Frame, Inbox, encode
from robot_agent.controller import Controller, Output
from robot_agent.frames import SharedRead
from robot_agent.guard_view import GuardView
from robot_agent.work import Work

log = logging.getLogger(__name__)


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


class Hosted:
    """One hosted agent: its controller, its guard's state and where its outputs go.

    ``stamp_at_put``: each command's ``sent`` is the wall clock at its put (a host of several
    puts the commands after every agent's step, :func:`host_answer`); alone, the command goes
    out right after its step, with the step's stamp (the telemetry's ``sent``)."""

    def __init__(
        self,
        controller: Controller,
        guard: GuardView | None = None,
        *,
        stamp_at_put: bool = True,
    ) -> None:
        self.controller = controller
        self.robot = controller.robot
        self.guard = guard if guard is not None else GuardView()
        self.commands = 0
        self._stamp_at_put = stamp_at_put
        self._cmd: zenoh.Publisher | None = None
        self._tel: zenoh.Publisher | None = None

    def attach(self, cmd: zenoh.Publisher, tel: zenoh.Publisher) -> None:
        self._cmd, self._tel = cmd, tel

    def publish(self, out: Output) -> None:
        """The command and then the telemetry, at once."""
        self.command(out)
        self.telemetry(out)

    def command(self, out: Output) -> None:
        if self._cmd is None:
            raise RuntimeError(f"hosted agent {self.robot}: no publishers yet")
        command = out.command
        if self._stamp_at_put:
            command = msgspec.structs.replace(command, sent=time.time())
        self._cmd.put(encode(command))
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
    """Run the agents of ``robot_ids`` in this process until ``stop`` is set (by default,
    SIGINT or SIGTERM); each one's summary, in the order of ``robot_ids``. With
    ``realtime_priority``, the threads that answer frames at that SCHED_FIFO priority
    (:mod:`fleet.node.realtime`); ``drop_after``: how long (s of frame time) an occluded
    teammate stays in each robot's safety filter (:mod:`fleet.control.occlusion`)."""
    if not robot_ids:
        raise ValueError("host_main: no robot to host")
    if len(set(robot_ids)) != len(robot_ids):
        raise ValueError(f"host_main: a robot is named twice in {list(robot_ids)}")
    stop = stop if stop is not None else StopFlag()
    decoding = threading.Lock()  # around every decode of the session's callbacks
    agents = hosted_agents(team, robot_ids, speed, drop_after, decoding)
    inbox: Inbox[Frame] = Inbox(Frame, log=log.warning)
    slot: LatestSlot[Frame] = LatestSlot()
    promote = realtime.promoter(realtime_priority, log.warning)
    work = Work([a.controller for a in agents], slot, stop, promote)
    silence = from_now(fleet, f"a frame on {keys.frame(fleet)}", config, log)

    def on_sample(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        silence.hear()
        with decoding:  # once per host
            frame = inbox.decode(str(sample.key_expr), sample.payload.to_bytes())
        if frame is not None:
            work.offer(frame)

    log.info(_started_line(team, agents, fleet, realtime_priority))
    with (
        open_session(config, stop, log=log.warning) as session,
        silence.started(),  # one warning when no frame came in 5 s: a wrong fleet or router
    ):
        undeclare = _declare(session, fleet, agents, on_sample)
        try:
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
    return _summaries(agents, inbox, slot)


def hosted_agents(
    team: Team,
    robot_ids: Sequence[str],
    speed: float,
    drop_after: float,
    decoding: threading.Lock,
) -> list[Hosted]:
    """The hosted agents; several read each frame once and share what their steps compute
    alike, one alone computes everything itself, as it always did."""
    start = time.monotonic()
    several = len(robot_ids) > 1
    share = StepShare() if several else None  # the hull, q_c and Kabsch angle of a frame
    agents = [
        Hosted(
            Controller(team, rid, speed=speed, start=start, share=share, drop_after=drop_after),
            GuardView(decoding),
            stamp_at_put=several,
        )
        for rid in robot_ids
    ]
    if several:
        shared = SharedRead()
        for agent in agents:
            agent.controller.reader.share(shared)
    return agents


def _declare(
    session: zenoh.Session,
    fleet: str,
    agents: Sequence[Hosted],
    on_frame: Callable[[zenoh.Sample], None],
) -> list[Callable[[], None]]:
    """Declare the host's subscriber on the frames, then each agent's publishers, guard's
    subscriber and liveliness token, and ask each guard's state as it is now (the guard
    publishes changes, and each second, from then on); what undeclares them, in order.

    Frames first: once a token is seen, frames reach the host (one that comes before the
    start waits in the slot)."""
    encoding = zenoh.Encoding(ENCODING)
    undeclare: list[Callable[[], None]] = []
    try:
        frames = session.declare_subscriber(keys.frame(fleet), on_frame)
        undeclare.append(frames.undeclare)
        for agent in agents:
            cmd = session.declare_publisher(keys.cmd(fleet, agent.robot), encoding=encoding)
            tel = session.declare_publisher(keys.telemetry(fleet, agent.robot), encoding=encoding)
            agent.attach(cmd, tel)
            undeclare += [cmd.undeclare, tel.undeclare]
            sub = session.declare_subscriber(keys.guard(fleet, agent.robot), agent.guard.on_sample)
            token = session.liveliness().declare_token(keys.alive(fleet, agent.robot))
            undeclare += [sub.undeclare, token.undeclare]
            session.get(keys.guard(fleet, agent.robot), agent.guard.on_reply, timeout=1.0)
    except BaseException:
        for release in reversed(undeclare):
            release()
        raise
    return undeclare


def _started_line(
    team: Team, agents: Sequence[Hosted], fleet: str, realtime_priority: int | None
) -> str:
    lead = agents[0].controller
    if len(agents) == 1:
        who = f"robot {lead.reader.index + 1} of {len(team.robots)}"
    else:
        who = f"hosting {len(agents)} agents ({', '.join(a.robot for a in agents)})"
    return (
        f"{who} of team {team.name!r}, fleet {fleet!r}, frames every {lead.period * 1e3:.1f} ms "
        f"(stale after {lead.stale_after * 1e3:.1f} ms){realtime.clause(realtime_priority)}"
    )


def _summaries(
    agents: Sequence[Hosted], inbox: Inbox[Frame], slot: LatestSlot[Frame]
) -> list[Summary]:
    """Each agent's summary, said on the log (``stopped: ...``, each line named by its robot
    in a host of several)."""
    summaries = []
    for agent in agents:
        c = agent.controller
        summary = Summary(
            c.frames, c.stale_periods, inbox.dropped, c.faults, slot.overwritten, agent.commands
        )
        who = f"{agent.robot} " if len(agents) > 1 else ""
        log.info(f"{who}stopped: {summary.line()}")
        summaries.append(summary)
    return summaries


def host_answer(
    work: Work, agents: Sequence[Hosted], inbox: Inbox[Frame]
) -> Callable[[Frame, float], bool]:
    """The host's answer to a frame, for :meth:`~robot_agent.work.Work.start`: every agent
    answers in turn, each as it would alone; every step first, then every command, then every
    telemetry; True when one of them took the frame.

    A frame that comes after the stale window passed without a stale tick (the process was
    stopped, SIGSTOP then SIGCONT, or starved of CPU): the inputs were stale, and the stream
    says so before the frame (whose PID starts over if frames were lost). While the guard
    holds the robot stopped, the frame is answered by a zero with status ``"estopped"`` and
    the PID starts over.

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
                agent.publish(controller.on_stale(now, dropped))  # stale before the frame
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
    """Answer the frames Zenoh's callback left in the slot (:meth:`Work.run`), every agent in
    turn, each as it would alone; while the inputs are stale, each agent whose are sends its
    zero at the frame rate."""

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
