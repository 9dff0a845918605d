"""robot-guard's one path: a host of N >= 1 robots' guards on one Zenoh session and one clock
loop (:func:`host_main`); ``--robot r1`` is a host of one, what runs beside the agent on a
robot's computer, and in simulation one process guards several. Each hosted guard is what
:func:`robot_guard.served.serve` makes, as alone; a host of a quarter of the team or more takes
the commands on one subscriber (:data:`WILDCARD_SHARE`). Nothing on the wire differs from
separate guards (docs/runtime.md, "Several agents in one process").
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Sequence

import zenoh

from fleet.config.schema import Team
from fleet.node import realtime, sdnotify
from fleet.node.loop import StopFlag
from fleet.node.silence import Silence, from_now
from fleet.node.zsession import open_session
from fleet.wire import keys
from robot_guard.base import Ros2Out
from robot_guard.guard import DEFAULT_LINK_TIMEOUT, DEFAULT_TIMEOUT, Guard
from robot_guard.loop import clock_loop
from robot_guard.node import LoopClock
from robot_guard.served import Feeds, GuardOptions, Hosting, Served, Summary, fan_out, serve

log = logging.getLogger(__name__)
# A host that guards at least 1/WILDCARD_SHARE of the team takes every robot's commands on one
# subscriber (and drops the others'): each subscriber of a session is a Python thread woken
# per sample, and 25 of them cost 20-44 µs a command where one costs 6.5-11 (quiet and loaded,
# 4,800 commands/s: python -m lab.bench.subscribers), so one is cheaper whenever a third to a
# quarter of what it gets is for this host.
WILDCARD_SHARE = 4


def host_main(
    team: Team,
    robots: Sequence[tuple[str, Ros2Out | None]],
    config: zenoh.Config,
    *,
    fleet: str,
    rate: float,
    timeout: float = DEFAULT_TIMEOUT,
    stop: StopFlag | None = None,
    realtime_priority: int | None = None,
    link_timeout: float = DEFAULT_LINK_TIMEOUT,
    speed: float = 1.0,
    notifier: sdnotify.Notifier | None = None,
) -> list[Summary]:
    """Guard each of ``robots`` (id, its ROS 2 output) until ``stop`` is set (by default,
    SIGINT or SIGTERM); the summaries. With ``realtime_priority``, the threads that run the
    guards at that SCHED_FIFO priority (:mod:`fleet.node.realtime`); ``notifier``: its
    watchdog's (READY=1 once served, WATCHDOG=1 from the one clock loop, STOPPING=1)."""
    if not robots:
        raise ValueError("host_main: no robot to guard")
    stop = stop if stop is not None else StopFlag()
    notifier = notifier if notifier is not None else sdnotify.Notifier(None)
    options = GuardOptions(fleet, rate, timeout, link_timeout, speed)
    hosting = _hosting(team, len(robots), realtime.promoter(realtime_priority, log.warning))
    with (
        open_session(config, stop, log=log.warning) as session,
        contextlib.ExitStack() as extra,
    ):
        if hosting.commands is not None:
            on_cmd = _dispatch(hosting.commands)
            extra.enter_context(session.declare_subscriber(keys.all_cmds(fleet), on_cmd))
        served = [
            serve(session, extra, team, robot_id, options=options, hosting=hosting, ros2=ros2)
            for robot_id, ros2 in robots
        ]
        _feed(session, extra, fleet, hosting.feeds)
        if len(served) == 1:  # one warning when nothing came in 5 s
            extra.enter_context(_silence(fleet, served[0].node.guard, config).started())
        _run(served, hosting.wake, stop, notifier)
    summaries = [one.summary() for one in served]
    for (robot_id, _), summary in zip(robots, summaries, strict=True):
        said = "stopped" if len(robots) == 1 else f"{robot_id} stopped"
        log.info(f"{said}: {summary.line()}")
    return summaries


def _hosting(team: Team, count: int, promote: Callable[[], None] | None) -> Hosting:
    """What ``count`` guards of ``team`` share; one subscriber on every robot's commands for
    the whole host when it guards a quarter of the team or more (:data:`WILDCARD_SHARE`)."""
    several = count > 1 and count * WILDCARD_SHARE >= len(team.robots)
    return Hosting(threading.Event(), {} if several else None, promote, Feeds([], []))


def _feed(session: zenoh.Session, extra: contextlib.ExitStack, fleet: str, feeds: Feeds) -> None:
    """One subscriber on the frames and one on the latch for the whole host."""
    extra.enter_context(session.declare_subscriber(keys.frame(fleet), fan_out(feeds.frames)))
    extra.enter_context(session.declare_subscriber(keys.latch(fleet), fan_out(feeds.latches)))


def _silence(fleet: str, guard: Guard, config: zenoh.Config) -> Silence:
    """The one warning of a guard that hears nothing of its fleet (:mod:`fleet.node.silence`)."""
    return from_now(
        fleet,
        f"its agent ({keys.alive(fleet, guard.robot)}) or an e-stop on {keys.estop(fleet)}",
        config,
        log,
        heard=lambda: (
            guard.agent_alive
            or guard.link  # the router's e-stop latch
            or guard.forwarded + guard.dropped > 0
            or guard.estop_seq >= 0
            or guard.ignored_estops > 0
        ),
    )


def _run(
    served: Sequence[Served],
    wake: threading.Event,
    stop: StopFlag,
    notifier: sdnotify.Notifier,
) -> None:
    """The clock loop until ``stop``, between READY=1 and STOPPING=1; then each guard's last
    zero and state, whatever stopped it."""
    clock = LoopClock(notifier)
    for one in served:
        one.node.clock = clock
    notifier.ready()
    try:
        clock_loop([one.node for one in served], wake, stop)
    except KeyboardInterrupt:  # SIGINT before the StopFlag was installed
        pass
    finally:
        notifier.stopping()
        for one in served:
            one.finish()


def _dispatch(table: dict[str, Callable[[zenoh.Sample], None]]) -> Callable[[zenoh.Sample], None]:
    """The host's one command subscriber: each sample to its robot's guard (the commands of
    robots hosted elsewhere are dropped here, as the subscriber of another host takes them)."""

    def on_cmd(sample: zenoh.Sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        handler = table.get(robot) if robot is not None else None
        if handler is not None:
            handler(sample)

    return on_cmd
