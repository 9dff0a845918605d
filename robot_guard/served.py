"""One guarded robot on a host's session (:func:`serve`): its :class:`robot_guard.guard.Guard`,
its publishers on ``robots/{id}/base`` and ``robots/{id}/guard``, its subscribers (its agent's
``cmd`` and token, the fleet's ``estop``; the frames and the latch through the host's
:class:`Feeds`), its queryable and its liveliness token; then its last zero and its counts.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import zenoh

from fleet.config.digest import team_hash
from fleet.config.schema import Team
from fleet.wire import keys
from fleet.wire.messages import ENCODING, encode
from robot_guard.base import Ros2Out, base_writer
from robot_guard.guard import (
    DEFAULT_LINK_TIMEOUT,
    DEFAULT_TIMEOUT,
    FRAME_ALLOWANCE,
    HEARTBEAT_PERIODS,
    Guard,
)
from robot_guard.inputs import Inputs
from robot_guard.node import Node

log = logging.getLogger(__name__)

Handler = Callable[[zenoh.Sample], None]


class Summary(NamedTuple):
    forwarded: int  # agent commands passed on
    zeros: int  # zeros sent
    dropped: int  # malformed commands (and e-stops, latches, frames) dropped
    excess: int  # agent commands replaced before their slot
    repeats: int = 0  # heartbeats: the current output sent again after a missed period
    clamped: int = 0  # agent commands scaled into v_max / w_max
    refused: int = 0  # agent commands whose frame ran ahead of the frames heard
    links_lost: int = 0  # times the deadman fired (no e-stop latch for --link-timeout)

    def line(self) -> str:
        return (
            f"{self.forwarded} commands forwarded, {self.zeros} zeros, "
            f"{self.repeats} heartbeat repeats, "
            f"{self.dropped} malformed dropped, {self.excess} above the output rate, "
            f"{self.clamped} clamped, {self.refused} refused ahead of the frames, "
            f"{self.links_lost} links lost"
        )


@dataclass(frozen=True)
class GuardOptions:
    """What every guard of a host is run with (robot-guard's flags)."""

    fleet: str
    rate: float  # Hz, the agent's command rate
    timeout: float = DEFAULT_TIMEOUT  # s without an agent command before zero
    link_timeout: float = DEFAULT_LINK_TIMEOUT  # s without the e-stop latch (the deadman)
    speed: float = 1.0  # the simulation time factor (frame stamps run that much faster)


class Feeds(NamedTuple):
    """A host's handlers of the frames and the latch, one per hosted guard: one subscriber
    each for the whole host calls them all (:func:`fan_out`)."""

    frames: list[Handler]
    latches: list[Handler]


def fan_out(handlers: list[Handler]) -> Handler:
    def on_sample(sample: zenoh.Sample) -> None:
        for handler in handlers:
            handler(sample)

    return on_sample


@dataclass(frozen=True)
class Hosting:
    """What a host's guards share: ``wake``, the event a node sets when an event brings its
    deadline forward; ``commands``, the table of command handlers by robot id that the host's
    one subscriber on every robot's ``cmd`` feeds (None: each guard subscribes to its own);
    ``promote``, called first in each thread that runs a guard (``--realtime``); ``feeds``."""

    wake: threading.Event = field(default_factory=threading.Event)
    commands: dict[str, Handler] | None = None
    promote: Callable[[], None] | None = None
    feeds: Feeds = field(default_factory=lambda: Feeds([], []))


class Served:
    """One guarded robot on a session: its node, its last words (:meth:`finish`), its counts."""

    def __init__(self, inputs: Inputs, put_state: Callable[[bytes], None]) -> None:
        self.inputs = inputs
        self.node = inputs.node
        self._put_state = put_state

    def finish(self) -> None:
        """The one final zero, and the last state."""
        guard = self.node.guard
        self.node.handle(lambda now: guard.on_stop(now))
        self._put_state(encode(self.node.state()))

    def summary(self) -> Summary:
        g = self.node.guard
        return Summary(
            g.forwarded,
            g.zeros,
            self.inputs.dropped,
            g.excess,
            g.repeats,
            g.clamped,
            g.refused,
            g.links_lost,
        )


def make_guard(team: Team, robot_id: str, options: GuardOptions) -> Guard:
    """``robot_id``'s guard, disarmed, with the team's limits and allowances."""
    return Guard(
        robot_id,
        rate=options.rate,
        timeout=options.timeout,
        start=time.monotonic(),
        team_hash=team_hash(team),
        v_max=team.control.v_max,
        w_max=team.control.w_max,
        link_timeout=options.link_timeout,
        frame_allowance=max(1, math.ceil(FRAME_ALLOWANCE * team.rate)),
        stamp_allowance=FRAME_ALLOWANCE * options.speed,
    )


def serve(
    session: zenoh.Session,
    extra: contextlib.ExitStack,
    team: Team,
    robot_id: str,
    *,
    options: GuardOptions,
    hosting: Hosting,
    ros2: Ros2Out | None = None,
) -> Served:
    """Declare ``robot_id``'s guard on ``session`` (undeclared by ``extra``), its inputs going
    where ``hosting`` says, and send its first zero and state."""
    guard = make_guard(team, robot_id, options)
    fleet, rate = options.fleet, options.rate
    log.info(
        f"guarding {robot_id!r} of team {team.name!r}, fleet {fleet!r}: commands at {rate:g} Hz, "
        f"heartbeat after {HEARTBEAT_PERIODS / rate * 1e3:.0f} ms without an output, "
        f"timeout {options.timeout * 1e3:.0f} ms, "
        f"link timeout {options.link_timeout * 1e3:.0f} ms, "
        f"limits {team.control.v_max:g} m/s and {team.control.w_max:g} rad/s, disarmed until a go"
    )
    to_base = base_writer(session, extra, keys.base(fleet, robot_id), ros2)
    state_key = keys.guard(fleet, robot_id)
    state_pub = extra.enter_context(
        session.declare_publisher(state_key, encoding=zenoh.Encoding(ENCODING))
    )
    node = Node(guard, to_base, lambda s: state_pub.put(encode(s)), hosting.wake, hosting.promote)
    inputs = Inputs(node, state_key)
    _subscribe(session, extra, inputs, fleet, hosting)
    node.handle(lambda now: guard.tick(now))  # the first zero, and the first state
    return Served(inputs, state_pub.put)


def _subscribe(
    session: zenoh.Session,
    extra: contextlib.ExitStack,
    inputs: Inputs,
    fleet: str,
    hosting: Hosting,
) -> None:
    """The guard's subscribers, queryable and token; its commands through the host's table
    when it has one, its frames and latches through the host's feeds."""
    robot_id = inputs.robot
    if hosting.commands is None:
        extra.enter_context(session.declare_subscriber(keys.cmd(fleet, robot_id), inputs.on_cmd))
    else:
        hosting.commands[robot_id] = inputs.on_cmd
    extra.enter_context(session.declare_subscriber(keys.estop(fleet), inputs.on_estop))
    hosting.feeds.latches.append(inputs.on_latch)
    hosting.feeds.frames.append(inputs.on_frame)
    extra.enter_context(session.declare_queryable(inputs.state_key, inputs.on_query))
    extra.enter_context(session.liveliness().declare_token(inputs.state_key))
    alive = keys.alive(fleet, robot_id)
    extra.enter_context(
        session.liveliness().declare_subscriber(alive, inputs.on_alive, history=True)
    )
