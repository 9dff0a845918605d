"""Several robot guards in one process, for simulation: ``robot-guard FILE --robot r1 --robot r2``.

On hardware a guard runs beside its agent on the robot's computer. In simulation, 50 guards are
50 more Python processes on the laptop, each waking on every command of its agent (the frame
rate) and at its heartbeats, and 50 × 100 Hz wake-ups take their share of two cores
(docs/runtime.md). A host runs them in one process on one Zenoh session.

Each hosted guard is a guard as :mod:`robot_guard.process` makes it (:func:`serve`): its own
:class:`robot_guard.guard.Guard` state, its publishers on ``robots/{id}/base`` and
``robots/{id}/guard``, its subscribers (its agent's ``cmd``, its agent's token, the fleet's
``estop``), its queryable and its liveliness token. Commands, tokens and e-stops are handled in
the Zenoh callbacks, guard by guard, as alone; the one clock loop sleeps until the earliest
deadline of any of them (an event that brings a guard's deadline forward wakes it) and then runs
each guard's clock. A host of a quarter of the team or more takes the commands on one
subscriber on every robot's ``cmd`` and hands each to its robot's guard (:data:`WILDCARD_SHARE`).
Nothing on the wire differs from separate guards. Not with ``--tls`` (each
guard is a member with its own certificate, ``guard-<id>``): refused with one line, exit USAGE.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import threading
import time
from collections.abc import Callable, Sequence

import zenoh

from fleet.config.schema import Team
from fleet.node import dryrun, exits, realtime, sdnotify
from fleet.node.loop import StopFlag
from fleet.node.robot_start import host_start
from fleet.wire import keys
from robot_guard.guard import DEFAULT_LINK_TIMEOUT, DEFAULT_TIMEOUT
from robot_guard.process import (
    MAX_WAIT,
    Feeds,
    LoopClock,
    Ros2Out,
    Served,
    Summary,
    fan_out,
    ros2_out,
    serve,
)

log = logging.getLogger(__name__)
HORIZON = 1.0  # s, the longest a guard's plan looks ahead (its state goes out each second)
# A host that guards at least 1/WILDCARD_SHARE of the team takes every robot's commands on one
# subscriber (and drops the others'): each subscriber of a session is a Python thread woken
# per sample, and 25 of them cost 20-44 µs a command where one costs 6.5-11 (quiet and loaded,
# 4,800 commands/s: python -m lab.bench.subscribers), so one is cheaper whenever a third to a
# quarter of what it gets is for this host.
WILDCARD_SHARE = 4
_NO_TLS = (
    "--tls with several --robot: each guard is a member with its own certificate and a "
    "session shows one; run one robot-guard per robot"
)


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
    """Guard each of ``robots`` (id, its ROS 2 output) until ``stop`` is set; the summaries.
    ``realtime_priority``, ``notifier``: as for one guard (:func:`robot_guard.process.main`;
    the one clock loop is every hosted guard's, and the keep-alive's)."""
    if not robots:
        raise ValueError("host_main: no robot to guard")
    stop = stop if stop is not None else StopFlag()
    notifier = notifier if notifier is not None else sdnotify.Notifier(None)
    clock = LoopClock(notifier)
    wake = threading.Event()
    promote = realtime.promoter(realtime_priority, log.warning)
    served: list[Served] = []
    # One subscriber on every robot's commands for the whole host, when the host guards a
    # quarter of the team or more (docstring above): handlers by robot id.
    table: dict[str, Callable[[zenoh.Sample], None]] | None = None
    if len(robots) > 1 and len(robots) * WILDCARD_SHARE >= len(team.robots):
        table = {}
    feeds = Feeds([], [])  # one subscriber on the frames and one on the latch for the host
    with zenoh.open(config) as session, contextlib.ExitStack() as extra:
        if table is not None:
            extra.enter_context(session.declare_subscriber(keys.all_cmds(fleet), _dispatch(table)))
        for robot_id, ros2 in robots:
            served.append(
                serve(
                    session,
                    extra,
                    team,
                    robot_id,
                    fleet=fleet,
                    rate=rate,
                    timeout=timeout,
                    ros2=ros2,
                    wake=wake,
                    commands_from=table,
                    promote=promote,
                    link_timeout=link_timeout,
                    speed=speed,
                    feeds=feeds,
                )
            )
        extra.enter_context(session.declare_subscriber(keys.frame(fleet), fan_out(feeds.frames)))
        extra.enter_context(session.declare_subscriber(keys.latch(fleet), fan_out(feeds.latches)))
        for one in served:
            one.node.clock = clock
        notifier.ready()
        try:
            host_loop(served, wake, stop)
        except KeyboardInterrupt:  # SIGINT before the StopFlag was installed
            pass
        finally:
            notifier.stopping()
            for one in served:
                one.finish()
    summaries = [one.summary() for one in served]
    for (robot_id, _), summary in zip(robots, summaries, strict=True):
        log.info(f"{robot_id} stopped: {summary.line()}")
    return summaries


def _dispatch(
    table: dict[str, Callable[[zenoh.Sample], None]],
) -> Callable[[zenoh.Sample], None]:
    """The host's one command subscriber: each sample to its robot's guard (the commands of
    robots hosted elsewhere are dropped here, as the subscriber of another host takes them)."""

    def on_cmd(sample: zenoh.Sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        handler = table.get(robot) if robot is not None else None
        if handler is not None:
            handler(sample)

    return on_cmd


def host_loop(served: Sequence[Served], wake: threading.Event, stop: StopFlag) -> None:
    """The guards' clocks: sleep to the earliest planned deadline of any (or an event that
    brings one forward), then tick and plan again only the guards whose deadline came.

    A guard's deadline moves later at each command it forwards (its heartbeat, its timeout),
    so a plan made earlier is a deadline that comes too soon, never too late: that guard is
    ticked (which does nothing yet) and planned again then. Planning every guard at every wake
    would cost N plans per wake, and the wakes come at about the command rate: N² work a
    period. An event that brings a deadline forward (:meth:`_Node.handle` sets ``wake``) makes
    every guard plan again, as it is not known whose it was. Each turn is the guards' clock's
    (:class:`robot_guard.process.LoopClock`, shared: the first guard's)."""
    nodes = [one.node for one in served]
    clock = nodes[0].clock
    due = [time.monotonic() + node.plan(HORIZON) for node in nodes]
    while not stop.is_set():
        clock.turn()
        wait = min(min(due) - time.monotonic(), MAX_WAIT)  # the stop flag: at least 20 Hz
        if wait > 0.0 and wake.wait(wait):
            wake.clear()
            due = [time.monotonic() + node.plan(HORIZON) for node in nodes]
            continue
        now = time.monotonic()
        for k, node in enumerate(nodes):
            if due[k] <= now:
                node.tick()
                due[k] = time.monotonic() + node.plan(HORIZON)


def host_cli(
    args: argparse.Namespace,
    robots: Sequence[str],
    stop_factory: type[StopFlag],
    notifier: sdnotify.Notifier | None = None,
) -> int:
    """The CLI of a host of several ``robots`` (``args`` parsed by robot-guard's parser);
    ``notifier``: its watchdog's."""
    started = host_start(args, robots, log, "guard", _NO_TLS)
    if isinstance(started, int):
        return started
    team, config, each = started
    outputs = [(one.robot, ros2_out(one, team)) for one in each]
    rate = args.rate if args.rate is not None else team.rate * args.speed
    if getattr(args, "dry_run", False):
        dryrun.say(
            "robot-guard",
            f"{','.join(robots)} of team {team.name} in one process, fleet {args.fleet}, "
            f"commands at {rate:g} Hz{realtime.clause(args.realtime)}, {dryrun.session(config)}",
        )
        return exits.OK
    stop = stop_factory()  # from here on SIGINT and SIGTERM stop the host cleanly
    host_main(
        team,
        outputs,
        config,
        fleet=args.fleet,
        rate=rate,
        timeout=args.timeout,
        stop=stop,
        realtime_priority=args.realtime,
        link_timeout=args.link_timeout,
        speed=args.speed,
        notifier=notifier,
    )
    return exits.OK
