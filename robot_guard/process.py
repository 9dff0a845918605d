"""The robot-guard process: the only writer to a robot's base.

``robot-guard FILE --robot ID [--timeout S] [--rate HZ] [--speed K] [ROS 2 flags] [zenoh
flags]``. It runs beside the agent, on the robot's computer. It subscribes to the agent's
``robots/{id}/cmd``, watches the agent's liveliness token ``robots/{id}/alive`` and the
operator's ``estop``, and sends what :class:`robot_guard.guard.Guard` decides to the base: a
msgpack ``Command`` on ``robots/{id}/base`` and, for a ROS 2 robot, ``cmd_vel`` (see
:mod:`fleet.wire.ros2`; a TurtleBot3 keeps its last cmd_vel, so the guard's steady rate and
its zeros are what stop it). It holds the liveliness token ``robots/{id}/guard`` and publishes
its ``GuardState`` there on every change and at 1 Hz, and answers a query on that key with it.

E-stops, commands and the agent's token are handled in the Zenoh callbacks, so a stop reaches
the base without waiting for the main loop, which only runs the clock (timeouts, slots,
heartbeats). SIGINT and SIGTERM stop it after one last zero.

Under a watchdog (systemd's ``Type=notify`` with ``WatchdogSec=``, or ``fleet up``): ``READY=1``
once its session and declarations are up, ``WATCHDOG=1`` from the clock loop itself
(:class:`LoopClock`, :mod:`fleet.node.sdnotify`), ``STOPPING=1`` on the way out; a loop that
stops turning (a deadlock, a ``kill -STOP``) stops the keep-alives, and the watchdog kills and
restarts the guard. Each ``GuardState`` carries the wall time of the loop's last turn
(``clock``), so ``fleet status`` sees a stuck loop even while Zenoh's threads still answer.

It imports zenoh and msgspec only; rosbags only when ROS 2 output is on.

``--dry-run`` checks everything a start would and says in one line what would run, without
opening a session (:mod:`fleet.node.dryrun`); every argument error is found before the session
opens, so it is exit 2 even with the router down.

Exit status (:mod:`fleet.node.exits`): OK (0) after a clean stop, FAILURE (1) when Zenoh fails,
USAGE (2) for a bad file, robot or flag.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import msgspec
import zenoh

from fleet.config.digest import team_hash
from fleet.config.schema import Team
from fleet.node import dryrun, exits, realtime, sdnotify
from fleet.node.argtypes import RobotsAction, positive_float
from fleet.node.loop import StopFlag, setup_logging
from fleet.node.robot_start import robot_start
from fleet.node.silence import Silence
from fleet.node.zsession import add_zenoh_args, open_session, zenoh_config
from fleet.wire import keys
from fleet.wire.messages import (
    ENCODING,
    Command,
    EStop,
    FrameHead,
    GuardState,
    Inbox,
    Latch,
    encode,
)
from robot_guard.guard import (
    DEFAULT_LINK_TIMEOUT,
    DEFAULT_TIMEOUT,
    FRAME_ALLOWANCE,
    HEARTBEAT_PERIODS,
    Guard,
    ToBase,
)

if TYPE_CHECKING:
    from fleet.wire.ros2 import KeyFormat

NAME = "robot-guard"
MAX_WAIT = 0.05  # s, longest the loop sleeps before it looks at the stop flag again
STATE_PERIOD = 1.0  # s between two GuardState publications when nothing changes
SAY_PERIOD = 1.0  # s, the least time between two lines about clamped or refused commands

log = logging.getLogger(__name__)


class Ros2Out(NamedTuple):
    """Where and how the guard also sends the base command as ROS 2 cmd_vel."""

    namespace: str
    stamped: bool = False
    key_format: KeyFormat = "bridge"
    domain: int = 0
    frame_id: str = ""
    connect: str | None = None  # the robot's own Zenoh router for cmd_vel (None: the fleet's)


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


BaseSink = Callable[[float, float, int, float], None]
"""Sends (v, w, frame_seq, stamp) to the base."""


class LoopClock:
    """The clock loop's pulse, set by the loop at each turn (:meth:`turn`): ``wall``, the wall
    time of its last turn (every GuardState's ``clock``), and the watchdog's keep-alive
    (``notifier``, rate-limited to its interval). A loop that stops turning stops both."""

    def __init__(self, notifier: sdnotify.Notifier | None = None) -> None:
        self.wall = time.time()
        self._notifier = notifier

    def turn(self) -> None:
        self.wall = time.time()
        if self._notifier is not None:
            self._notifier.keepalive(time.monotonic())


class _Node:
    """The guard between Zenoh's threads and the clock loop: one lock, outputs sent at once."""

    def __init__(
        self,
        guard: Guard,
        to_base: BaseSink,
        to_state: Callable[[GuardState], None],
        wake: threading.Event | None = None,
        promote: Callable[[], None] | None = None,
    ) -> None:
        self.guard = guard
        # Called first in each thread that runs the guard (fleet.node.realtime.Promoter:
        # --realtime): Zenoh's callback threads and the clock loop.
        self._promote = promote
        self._to_base = to_base
        self._to_state = to_state
        self.lock = threading.Lock()
        self.wake = wake if wake is not None else threading.Event()
        self._status = guard.status()
        self._state_at = -math.inf
        self.planned = -math.inf  # when the clock loop means to wake next (monotonic s)
        self._said = (0, 0, 0)  # clamped, refused, links lost, as last said
        self._said_at = -math.inf
        self.clock = LoopClock()  # its clock loop's (a host's is shared by its guards)

    def handle(self, event: Callable[[float], ToBase | None]) -> None:
        """Run one event of the guard now; send its output and, if it changed, the state."""
        if self._promote is not None:
            self._promote()
        with self.lock:
            now = time.monotonic()
            self._send(event(now), now)
            sooner = self.guard.wake_at() < self.planned
        if sooner:  # the event brought a deadline forward (a waiting slot): wake the loop
            self.wake.set()

    def state(self) -> GuardState:
        with self.lock:
            return self._stamped()

    def _stamped(self) -> GuardState:
        """The guard's state now, with its clock loop's last turn (the lock held)."""
        return msgspec.structs.replace(self.guard.state(time.time()), clock=self.clock.wall)

    def plan(self, longest: float) -> float:
        """How long the clock loop may sleep (at most ``longest`` s); from now until it wakes,
        an event that brings the guard's deadline forward wakes it (:meth:`handle`)."""
        with self.lock:
            now = time.monotonic()
            due = min(self.guard.wake_at(), self._state_at + STATE_PERIOD)
            wait = min(due - now, longest)
            self.planned = now + wait if wait > 0.0 else -math.inf
            return wait

    def tick(self) -> None:
        if self._promote is not None:
            self._promote()
        with self.lock:
            self.planned = -math.inf  # awake: the loop plans again after this
            now = time.monotonic()
            self._send(self.guard.tick(now), now)
            if now >= self._state_at + STATE_PERIOD:
                self._publish_state(now)

    def _send(self, out: ToBase | None, now: float) -> None:
        if out is not None:
            self._to_base(out.v, out.w, out.frame_seq, out.stamp)
        if self.guard.status() != self._status:
            self._publish_state(now)
        counts = (self.guard.clamped, self.guard.refused, self.guard.links_lost)
        if counts != self._said and now >= self._said_at + SAY_PERIOD:
            self._say(counts, now)

    def _say(self, counts: tuple[int, int, int], now: float) -> None:
        """One line about what changed in the last-line counts (at most once a second)."""
        g = self.guard
        clamped, refused, lost = (new - old for new, old in zip(counts, self._said, strict=True))
        if clamped:
            log.warning(
                f"{g.robot}: {clamped} commands clamped to v_max {g.v_max:g} m/s, "
                f"w_max {g.w_max:g} rad/s ({g.clamped} so far)"
            )
        if refused:
            log.warning(
                f"{g.robot}: {refused} commands refused: frame ahead of the newest heard "
                f"(seq {g.newest_frame}) ({g.refused} so far)"
            )
        if lost:
            log.warning(f"{g.robot}: {g.why}; base zeroed ({g.links_lost} links lost so far)")
        self._said, self._said_at = counts, now

    def _publish_state(self, now: float) -> None:
        self._status = self.guard.status()
        self._state_at = now
        self._to_state(self._stamped())


def main(
    team: Team,
    robot_id: str,
    config: zenoh.Config,
    *,
    fleet: str,
    rate: float,
    timeout: float = DEFAULT_TIMEOUT,
    ros2: Ros2Out | None = None,
    stop: StopFlag | None = None,
    realtime_priority: int | None = None,
    link_timeout: float = DEFAULT_LINK_TIMEOUT,
    speed: float = 1.0,
    notifier: sdnotify.Notifier | None = None,
) -> Summary:
    """Guard ``robot_id``'s base until ``stop`` is set (by default, SIGINT or SIGTERM); with
    ``realtime_priority``, the threads that run the guard at that SCHED_FIFO priority
    (:mod:`fleet.node.realtime`); ``notifier``: its watchdog's (READY=1 once served,
    WATCHDOG=1 from the clock loop, STOPPING=1)."""
    stop = stop if stop is not None else StopFlag()
    notifier = notifier if notifier is not None else sdnotify.Notifier(None)
    with (
        open_session(config, stop, log=log.warning) as session,
        contextlib.ExitStack() as extra,
    ):
        served = serve(
            session,
            extra,
            team,
            robot_id,
            fleet=fleet,
            rate=rate,
            timeout=timeout,
            ros2=ros2,
            promote=realtime.promoter(realtime_priority, log.warning),
            link_timeout=link_timeout,
            speed=speed,
        )
        guard = served.node.guard
        silence = Silence(
            fleet,
            f"its agent ({keys.alive(fleet, robot_id)}) or an e-stop on {keys.estop(fleet)}",
            dryrun.session(config),
            log=log,
            start=time.monotonic(),
            heard=lambda: (
                guard.agent_alive
                or guard.link  # the router's e-stop latch
                or guard.forwarded + guard.dropped > 0
                or guard.estop_seq >= 0
                or guard.ignored_estops > 0
            ),
        )
        extra.enter_context(silence.started())  # one warning when nothing came in 5 s
        served.node.clock = LoopClock(notifier)
        notifier.ready()
        try:
            _loop(served.node, stop)
        except KeyboardInterrupt:  # SIGINT before the StopFlag was installed
            pass
        finally:
            notifier.stopping()
            served.finish()
    summary = served.summary()
    log.info(f"stopped: {summary.line()}")
    return summary


class Feeds(NamedTuple):
    """A host's handlers of the frames and the latch, one per hosted guard: one subscriber
    each for the whole host calls them all (:func:`fan_out`)."""

    frames: list[Callable[[zenoh.Sample], None]]
    latches: list[Callable[[zenoh.Sample], None]]


def fan_out(handlers: list[Callable[[zenoh.Sample], None]]) -> Callable[[zenoh.Sample], None]:
    def on_sample(sample: zenoh.Sample) -> None:
        for handler in handlers:
            handler(sample)

    return on_sample


class Served(NamedTuple):
    """One guarded robot on a session: its node, its last words, its counts."""

    node: _Node
    finish: Callable[[], None]  # the one final zero, and the last state
    summary: Callable[[], Summary]


def serve(
    session: zenoh.Session,
    extra: contextlib.ExitStack,
    team: Team,
    robot_id: str,
    *,
    fleet: str,
    rate: float,
    timeout: float = DEFAULT_TIMEOUT,
    ros2: Ros2Out | None = None,
    wake: threading.Event | None = None,
    commands_from: dict[str, Callable[[zenoh.Sample], None]] | None = None,
    promote: Callable[[], None] | None = None,
    link_timeout: float = DEFAULT_LINK_TIMEOUT,
    speed: float = 1.0,
    feeds: Feeds | None = None,
) -> Served:
    """Declare ``robot_id``'s guard on ``session`` (its publishers, subscribers, queryable and
    token, undeclared by ``extra``) and send its first zero and state. ``wake``: the event its
    node sets when an event brings its deadline forward (a host's, shared by its guards).
    ``commands_from``: a host's table of command handlers by robot id, fed by the host's one
    subscriber on every robot's ``cmd``; this guard's handler goes there instead of a
    subscriber of its own on ``robots/{id}/cmd``. ``promote``: called first in each thread that
    runs the guard (``--realtime``). ``link_timeout``: the deadman's (s without the e-stop
    latch before an armed guard disarms); ``speed``: the simulation time factor (frame stamps
    run that much faster than the wall clock)."""
    guard = Guard(
        robot_id,
        rate=rate,
        timeout=timeout,
        start=time.monotonic(),
        team_hash=team_hash(team),
        v_max=team.control.v_max,
        w_max=team.control.w_max,
        link_timeout=link_timeout,
        frame_allowance=max(1, math.ceil(FRAME_ALLOWANCE * team.rate)),
        stamp_allowance=FRAME_ALLOWANCE * speed,
    )
    commands: Inbox[Command] = Inbox(Command, log=log.warning)
    estops: Inbox[EStop] = Inbox(EStop, log=log.warning)
    latches: Inbox[Latch] = Inbox(Latch, log=log.warning)
    frames: Inbox[FrameHead] = Inbox(FrameHead, log=log.warning)
    encoding = zenoh.Encoding(ENCODING)
    state_key = keys.guard(fleet, robot_id)
    sent = 0

    log.info(
        f"guarding {robot_id!r} of team {team.name!r}, fleet {fleet!r}: commands at {rate:g} Hz, "
        f"heartbeat after {HEARTBEAT_PERIODS / rate * 1e3:.0f} ms without an output, "
        f"timeout {timeout * 1e3:.0f} ms, link timeout {link_timeout * 1e3:.0f} ms, "
        f"limits {team.control.v_max:g} m/s and {team.control.w_max:g} rad/s, disarmed until a go"
    )
    base_pub = extra.enter_context(
        session.declare_publisher(keys.base(fleet, robot_id), encoding=encoding)
    )
    state_pub = extra.enter_context(session.declare_publisher(state_key, encoding=encoding))
    ros_put = _ros2_sender(session, ros2, extra)

    def to_base(v: float, w: float, frame_seq: int, stamp: float) -> None:
        nonlocal sent
        sent += 1
        wall = time.time()
        base_pub.put(
            encode(Command(seq=sent, stamp=stamp, frame_seq=frame_seq, v=v, w=w, sent=wall))
        )
        if ros_put is not None:
            ros_put(v, w, wall)

    node = _Node(guard, to_base, lambda s: state_pub.put(encode(s)), wake, promote)

    def on_cmd(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        node.handle(lambda now: guard.on_command(commands.decode(key, payload), now))

    def on_alive(sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        log.info(f"{robot_id}: agent {'up' if alive else 'gone'}")
        node.handle(lambda now: guard.on_agent(alive, now))

    def on_estop(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        estop = estops.decode(str(sample.key_expr), sample.payload.to_bytes())
        if estop is None:
            return
        before = guard.estop_seq
        node.handle(lambda now: guard.on_estop(estop, now))
        if guard.estop_seq != before:
            word = "e-stop engaged" if estop.engaged else "armed"
            log.info(f"{robot_id}: {word} (seq {estop.seq}): {guard.why}")

    def on_latch(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        latch = latches.decode(str(sample.key_expr), sample.payload.to_bytes())
        if latch is None:
            return
        before = guard.estop_seq
        node.handle(lambda now: guard.on_latch(latch, now))
        if guard.estop_seq != before:
            log.info(
                f"{robot_id}: e-stop engaged from the latch (seq {guard.estop_seq}): {guard.why}"
            )

    def on_frame(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        head = frames.decode(str(sample.key_expr), sample.payload.to_bytes())
        if head is not None:
            node.handle(lambda now: guard.on_frame(head.seq, head.stamp, now))

    def on_query(query: zenoh.Query) -> None:
        query.reply(state_key, encode(node.state()), encoding=encoding)

    if commands_from is None:
        extra.enter_context(session.declare_subscriber(keys.cmd(fleet, robot_id), on_cmd))
    else:
        commands_from[robot_id] = on_cmd
    extra.enter_context(session.declare_subscriber(keys.estop(fleet), on_estop))
    if feeds is None:
        extra.enter_context(session.declare_subscriber(keys.latch(fleet), on_latch))
        extra.enter_context(session.declare_subscriber(keys.frame(fleet), on_frame))
    else:
        feeds.latches.append(on_latch)
        feeds.frames.append(on_frame)
    extra.enter_context(session.declare_queryable(state_key, on_query))
    extra.enter_context(session.liveliness().declare_token(state_key))
    extra.enter_context(
        session.liveliness().declare_subscriber(keys.alive(fleet, robot_id), on_alive, history=True)
    )
    node.handle(lambda now: guard.tick(now))  # the first zero, and the first state

    def finish() -> None:
        node.handle(lambda now: guard.on_stop(now))  # the one final zero
        state_pub.put(encode(node.state()))

    def summary() -> Summary:
        return Summary(
            guard.forwarded,
            guard.zeros,
            commands.dropped + estops.dropped + latches.dropped + frames.dropped,
            guard.excess,
            guard.repeats,
            guard.clamped,
            guard.refused,
            guard.links_lost,
        )

    return Served(node, finish, summary)


def _loop(node: _Node, stop: StopFlag) -> None:
    """Run the guard's clock: sleep to its next deadline (or an event), then tick; each turn
    is the node's clock's (its GuardState's ``clock``, the watchdog's keep-alive)."""
    while not stop.is_set():
        node.clock.turn()
        wait = node.plan(MAX_WAIT)
        if wait > 0.0:
            node.wake.wait(wait)
            node.wake.clear()
        node.tick()


def _ros2_sender(
    session: zenoh.Session, ros2: Ros2Out | None, extra: contextlib.ExitStack
) -> Callable[[float, float, float], None] | None:
    """A function that puts (v, w, wall time) as cmd_vel, or None without ROS 2 output; on
    the fleet's ``session``, or with ``ros2.connect`` on a session of its own, a client of the
    robot's own router (plain: a loopback link on the robot, out of the fleet's network).

    rosbags is imported here, only when a robot needs it."""
    if ros2 is None:
        return None
    from fleet.wire.ros2 import CDR_ENCODING, encode_cmd_vel

    key = ros2_key(ros2)
    local = ros2_config(ros2)
    if local is not None:
        session = extra.enter_context(zenoh.open(local))
    pub = extra.enter_context(session.declare_publisher(key, encoding=zenoh.Encoding(CDR_ENCODING)))
    where = f" through {ros2.connect}" if ros2.connect is not None else ""
    log.info(f"ROS 2 cmd_vel on {key}{where}")

    def put(v: float, w: float, wall: float) -> None:
        pub.put(encode_cmd_vel(v, w, stamped=ros2.stamped, stamp=wall, frame_id=ros2.frame_id))

    return put


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=NAME,
        description="A robot's guard: the agent's commands in, the base's commands out; zero "
        "when the agent is gone, late or wrong, or the robot is e-stopped or not armed.",
    )
    parser.add_argument("file", metavar="FILE", help="fleet file or scenario file (TOML)")
    parser.add_argument(
        "--robot",
        required=True,
        action=RobotsAction,
        metavar="ID",
        help="this robot's id in FILE; repeated, one process hosts the guards of several "
        "robots (simulation: robot_guard/host.py; not with --tls)",
    )
    parser.add_argument(
        "--timeout",
        type=positive_float,
        default=DEFAULT_TIMEOUT,
        metavar="S",
        help=f"s without an agent command before the base gets zero (default: {DEFAULT_TIMEOUT})",
    )
    parser.add_argument(
        "--link-timeout",
        type=positive_float,
        default=DEFAULT_LINK_TIMEOUT,
        metavar="S",
        help="the deadman: s without the e-stop latch (fleet router's heartbeat, 20 Hz) before "
        "an armed guard zeroes its base and disarms; it arms again only under the same go "
        f"(default: {DEFAULT_LINK_TIMEOUT})",
    )
    parser.add_argument(
        "--rate",
        type=positive_float,
        metavar="HZ",
        help="the agent's command rate: half the highest output rate, and the heartbeat's "
        f"times {HEARTBEAT_PERIODS} (default: the team's frame rate * K)",
    )
    parser.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        metavar="K",
        help="simulation time factor, as the agents' (default: 1)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field of FILE, e.g. rate=20 (repeatable)",
    )
    ros = parser.add_argument_group(
        "ROS 2 robots", "each defaults to FILE: the robot's namespace and the [ros2] table"
    )
    ros.add_argument(
        "--ros2-namespace",
        metavar="NS",
        help="also send each base command as geometry_msgs Twist on the Zenoh key of /NS/cmd_vel",
    )
    ros.add_argument(
        "--no-ros2",
        action="store_true",
        help="no ROS 2 cmd_vel, even if FILE gives the robot a namespace",
    )
    ros.add_argument(
        "--ros2-stamped",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="TwistStamped instead of Twist (TurtleBot3 on recent ROS 2 distributions)",
    )
    ros.add_argument(
        "--ros2-keys",
        choices=("bridge", "rmw_zenoh"),
        default=None,
        help="key format: zenoh-bridge-ros2dds (NS/cmd_vel, the default) or rmw_zenoh's",
    )
    ros.add_argument(
        "--ros2-domain",
        type=int,
        default=None,
        metavar="N",
        help="ROS_DOMAIN_ID for rmw_zenoh keys (default: 0)",
    )
    ros.add_argument(
        "--ros2-connect",
        metavar="ENDPOINT",
        help="send cmd_vel on a session of its own, a client of this router (the robot's "
        "zenoh-bridge-ros2dds or rmw_zenohd, e.g. tcp/127.0.0.1:7448), instead of the fleet's "
        "session: what a --tls guard, whose fleet session reaches the lab router only, needs",
    )
    realtime.add_realtime_arg(
        parser, "the threads that run the guard (commands, e-stops, its clock)"
    )
    dryrun.add_dry_run(parser)
    add_zenoh_args(parser)
    return parser


def ros2_out(args: argparse.Namespace, team: Team) -> Ros2Out | None:
    """The ROS 2 output: the flags, else the fleet file's namespace and [ros2] table."""
    namespace = args.ros2_namespace or team.robot(args.robot).namespace
    if args.no_ros2 or namespace is None:
        return None
    return Ros2Out(
        namespace,
        stamped=team.ros2.stamped if args.ros2_stamped is None else args.ros2_stamped,
        key_format=team.ros2.keys if args.ros2_keys is None else args.ros2_keys,
        domain=team.ros2.domain if args.ros2_domain is None else args.ros2_domain,
        connect=args.ros2_connect,
    )


def ros2_key(ros2: Ros2Out) -> str:
    """The Zenoh key the guard puts cmd_vel on (rosbags, for the CDR encoding, imported here)."""
    from fleet.wire.ros2 import cmd_vel_key

    return cmd_vel_key(
        ros2.namespace, stamped=ros2.stamped, key_format=ros2.key_format, domain=ros2.domain
    )


def ros2_config(ros2: Ros2Out) -> zenoh.Config | None:
    """The config of the guard's own cmd_vel session (``--ros2-connect``), or None: cmd_vel on
    the fleet's session. ValueError (or zenoh.ZError) for an endpoint it cannot use."""
    if ros2.connect is None:
        return None
    protocol, _, address = ros2.connect.partition("/")
    if not protocol or not address:
        raise ValueError(
            f"expected PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7448, got {ros2.connect!r}"
        )
    return zenoh_config(mode="client", connect=[ros2.connect], multicast_scouting=False)


def _ros2_line(ros2: Ros2Out | None) -> str:
    """What the guard writes to the base, for ``--dry-run``."""
    if ros2 is None:
        return "no ROS 2 cmd_vel"
    kind = "TwistStamped" if ros2.stamped else "Twist"
    where = f" through {ros2.connect}" if ros2.connect is not None else " on the fleet's session"
    return f"cmd_vel {ros2_key(ros2)} ({kind}){where}"


def cli(argv: Sequence[str] | None = None) -> int:
    """``robot-guard``: parse, load the team, run :func:`main`; the exit status."""
    try:
        args = build_parser().parse_args(argv)
        setup_logging(f"{NAME} {','.join(args.robots)}")
        if (refused := realtime.refused(args.realtime)) is not None:
            log.error(refused)
            return exits.USAGE
        try:  # a watchdog's variables (systemd's, fleet up's); none: no notifications
            notifier = sdnotify.from_env()
        except ValueError as err:
            log.error(str(err))
            return exits.USAGE
        if len(args.robots) > 1:  # several robots' guards hosted in this process
            from robot_guard.host import host_cli

            return host_cli(args, args.robots, StopFlag, notifier)
        started = robot_start(args, log, "guard")
        if isinstance(started, int):
            return started
        team, config = started
        rate = args.rate if args.rate is not None else team.rate * args.speed
        try:  # every argument is checked before the session opens (exit 2, not 1)
            ros2 = ros2_out(args, team)
            if ros2 is not None:
                ros2_config(ros2)
            base = _ros2_line(ros2)
        except (ValueError, zenoh.ZError) as err:
            log.error(f"--ros2-connect: {err}")
            return exits.USAGE
        except ImportError as err:  # rosbags: in the core package, but a broken install
            log.error(f"ROS 2 output needs rosbags: {err}")
            return exits.USAGE
        if args.dry_run:
            dryrun.say(
                NAME,
                f"{args.robot} of team {team.name}, fleet {args.fleet}, commands at {rate:g} Hz"
                f"{realtime.clause(args.realtime)}, {dryrun.session(config)}, {base}",
            )
            return exits.OK
        stop = StopFlag()  # from here on SIGINT and SIGTERM stop the guard cleanly
        main(
            team,
            args.robot,
            config,
            fleet=args.fleet,
            rate=rate,
            timeout=args.timeout,
            ros2=ros2,
            stop=stop,
            realtime_priority=args.realtime,
            link_timeout=args.link_timeout,
            speed=args.speed,
            notifier=notifier,
        )
    except zenoh.ZError as err:
        log.error(f"zenoh: {err}")
        return exits.FAILURE
    except KeyboardInterrupt:  # Ctrl-C before the StopFlag was installed
        return exits.OK
    return exits.OK
