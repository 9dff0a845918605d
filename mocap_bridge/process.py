"""``mocap-bridge``: the one place poses enter the fleet.

Every frame a :class:`~mocap_bridge.source.Source` produces is published on
``fleet/{fleet}/mocap/frame`` with the same ``seq``, ``stamp`` and bodies, a fresh ``sent``
(wall clock at publication) and ``active``, straight from the source's callback: no queue, no
extra thread.

The details are in docs/protocol.md, "The mocap bridge".
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import msgspec
import zenoh

from fleet.config.digest import team_hash
from fleet.config.loader import ConfigError, load_team
from fleet.config.rig import Rig, team_problem
from fleet.config.schema import Team
from fleet.node import dryrun, exits
from fleet.node.argtypes import non_negative_float, positive_float
from fleet.node.loop import StopFlag, setup_logging
from fleet.node.silence import from_now
from fleet.node.zsession import (
    add_zenoh_args,
    config_from_args,
    open_session,
    wait_for_subscriber,
)
from fleet.security import names
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Frame, GuardState, Inbox, encode
from mocap_bridge import registry
from mocap_bridge.active import DEFAULT_DROP_AFTER, ActiveSet
from mocap_bridge.source import Source, SourceError, SourceOptions, ThreadSource

NAME = "mocap-bridge"

log = logging.getLogger(__name__)


_SUBSCRIBER_WAIT = 5.0  # s a replay waits for its first subscriber before frame 0
_HISTORY_WAIT = 2.0  # s the bridge waits at most before frame 0 for the tokens and states
_QUIET = 0.1  # s without a new token event after which the tokens that exist are taken as in


class Membership:
    """The Zenoh side of the active set: the token, guard-state and query callbacks feed one
    :class:`~mocap_bridge.active.ActiveSet` under a lock, and each frame reads it."""

    def __init__(self, active: ActiveSet) -> None:
        self._active = active
        self._lock = threading.Lock()
        self._states = Inbox(GuardState, log=log.warning)
        self._mismatched = 0  # well-formed states whose robot is not their key's
        self._mismatch_said = -math.inf  # monotonic s when that was last said
        self._said: list[str] | None = None
        self._last_token = time.monotonic()  # of the newest token event (from the start)

    @property
    def last_token(self) -> float:
        """Monotonic s of the newest token event the subscribers delivered (at first, when
        this membership was made)."""
        with self._lock:
            return self._last_token

    @property
    def dropped(self) -> int:
        """Malformed guard states dropped (and those naming another robot than their key)."""
        return self._states.dropped + self._mismatched

    def on_agent(self, sample: zenoh.Sample) -> None:
        self._token(sample, self._active.agent_token)

    def on_guard_token(self, sample: zenoh.Sample) -> None:
        self._token(sample, self._active.guard_token)

    def _token(self, sample: zenoh.Sample, mark: Callable[[str, bool], None]) -> None:
        """A liveliness token of a robot's agent or guard came (PUT) or went: ``mark`` it."""
        robot = keys.robot_of(str(sample.key_expr))
        if robot is not None:
            with self._lock:
                self._last_token = time.monotonic()
                mark(robot, sample.kind == zenoh.SampleKind.PUT)

    def on_guard_state(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        robot = keys.robot_of(key)
        state = self._states.decode(key, sample.payload.to_bytes())
        if state is None or robot is None:
            return
        if state.robot != robot:
            now = time.monotonic()
            with self._lock:
                self._mismatched += 1
                say = now - self._mismatch_said >= 1.0
                if say:
                    self._mismatch_said = now
            if say:  # at most once a second, as the Inbox does
                log.warning(f"dropped a guard state of {state.robot!r} on {key}")
            return
        with self._lock:
            self._active.guard_state(robot, armed=state.armed, sent=state.sent)

    def on_reply(self, reply: zenoh.Reply) -> None:
        """A guard's answer to the start-up query (an error reply is ignored)."""
        if reply.ok is not None:
            self.on_guard_state(reply.ok)

    def __call__(self, frame: Frame) -> list[str]:
        """The active robots of ``frame``; says so when the set changes."""
        with self._lock:
            active = self._active.frame(frame.bodies, frame.stamp)
            changed = active != self._said
            self._said = active
        if changed:
            log.info(f"active at frame {frame.seq}: {', '.join(active) or 'none'}")
        return active


def settle(
    session: zenoh.Session,
    fleet: str,
    membership: Membership,
    *,
    guards: bool,
    timeout: float,
    stop: StopFlag,
) -> bool:
    """Before frame 0: take the guards' states (a query, answered in full or timed out), then
    wait until the token subscribers have delivered nothing new for ``_QUIET`` s, up to
    ``timeout`` s in all. A session just opened learns the tokens that exist as its links and
    declarations come up, not at once (a liveliness query from a peer that has just joined
    answered with none of 4 agents' tokens, or some, in 3 of 6 runs here), and without this
    wait frame 0 left those robots out. Tokens count only as the subscribers deliver them, so a
    token gone meanwhile is never taken for alive. True when it settled in time."""
    deadline = time.monotonic() + timeout
    if guards:
        for reply in session.get(keys.all_guards(fleet), timeout=timeout):
            membership.on_reply(reply)
    while time.monotonic() - membership.last_token < _QUIET:
        if time.monotonic() >= deadline or stop.wait(0.01):
            return False
    return True


class Forwarder:
    """The frame callback: republish each frame with ``sent`` set to now and, with an
    ``active`` function, the frame's active robots."""

    def __init__(
        self,
        publisher: zenoh.Publisher,
        active: Callable[[Frame], list[str]] | None = None,
        team_hash: str = "",
    ) -> None:
        self._publisher = publisher
        self._active = active
        self._team_hash = team_hash
        self._lock = threading.Lock()
        self.forwarded = 0

    def __call__(self, frame: Frame) -> None:
        if self._active is None:
            out = msgspec.structs.replace(frame, team_hash=self._team_hash, sent=time.time())
        else:
            out = msgspec.structs.replace(
                frame, active=self._active(frame), team_hash=self._team_hash, sent=time.time()
            )
        self._publisher.put(encode(out))
        with self._lock:
            self.forwarded += 1


def _open_session(
    config: zenoh.Config, stop: StopFlag, built: Source | None
) -> zenoh.Session | int:
    """The bridge's session; the exit status (``built`` closed) when it is stopped while it
    waits for its router (OK) or cannot open (FAILURE)."""
    error = None
    try:
        return open_session(config, stop, log=log.warning)
    except KeyboardInterrupt:  # stopped while it waited for its router
        pass
    except zenoh.ZError as err:
        error = err
    if built is not None:
        built.close()
    if error is None:
        return exits.OK
    log.error(f"cannot open the zenoh session: {error}")
    return exits.FAILURE


def main(
    config: zenoh.Config,
    fleet: str,
    *,
    source: str = "sim",
    options: SourceOptions | None = None,
    team: Sequence[str] | None = None,
    guards: bool = True,
    drop_after: float = DEFAULT_DROP_AFTER,
    team_hash: str = "",
    stop: StopFlag | None = None,
) -> int:
    """Bridge frames from the named source until stopped (or, for a replay, until its last
    frame is out), each with the active robots of ``team`` (None: the frames' robots; with
    ``guards``, those whose guard is alive and armed), and ``team_hash`` (the hash of the fleet
    file of ``team``, :mod:`fleet.config.digest`); the process's exit status."""
    vendor = registry.require(source)
    options = options if options is not None else SourceOptions()
    options = replace(options, log=options.log or log.warning, info=options.info or log.info)
    membership = Membership(ActiveSet(team, drop_after=drop_after, guards=guards))
    if stop is None:
        stop = StopFlag()
    # Every source but sim before the session: a bad file, type or address is said first.
    built = None if vendor.session else registry.open_source(source, None, fleet, options)
    session = _open_session(config, stop, built)
    if isinstance(session, int):
        return session
    liveliness = session.liveliness()
    silence = from_now(fleet, f"an agent's token on {keys.all_alive(fleet)}", config, log)

    def on_agent(sample: zenoh.Sample) -> None:
        silence.hear()
        membership.on_agent(sample)

    with (
        session,
        liveliness.declare_subscriber(keys.all_alive(fleet), on_agent, history=True),
        liveliness.declare_subscriber(
            keys.all_guards(fleet), membership.on_guard_token, history=True
        ),
        session.declare_subscriber(keys.all_guards(fleet), membership.on_guard_state),
        session.declare_publisher(keys.frame(fleet), encoding=zenoh.Encoding(ENCODING)) as pub,
        # closed first: no forwarding after
        built
        if built is not None
        else registry.open_source(source, session, fleet, options) as frames,
        silence.started(),  # one warning when no agent came in 5 s: a wrong fleet or router
    ):
        # the tokens and the guards' states so far; the subscribers have the changes from here on
        if (
            not settle(session, fleet, membership, guards=guards, timeout=_HISTORY_WAIT, stop=stop)
            and not stop.is_set()
        ):
            log.warning(
                f"the fleet's tokens and guard states did not all come in {_HISTORY_WAIT:g} s: "
                "the first frames may leave robots out"
            )
        forwarder = Forwarder(pub, membership, team_hash)
        if (
            vendor.ends
            and not wait_for_subscriber(pub, _SUBSCRIBER_WAIT, stop)
            and not stop.is_set()
        ):
            log.warning(f"nobody subscribes after {_SUBSCRIBER_WAIT:g} s: replaying anyway")
        frames.start(forwarder)
        log.info(f"forwarding frames from source {frames.name!r} to {keys.frame(fleet)}")
        while not stop.wait(0.1):
            if vendor.ends and isinstance(frames, ThreadSource) and frames.finished:
                break
    log.info(
        f"forwarded {forwarder.forwarded} frames, dropped {frames.dropped} malformed, "
        f"dropped {membership.dropped} malformed guard states"
    )
    return exits.OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=NAME,
        description="Motion-capture bridge: publishes every frame of a source on "
        "fleet/NAME/mocap/frame.",
    )
    p.add_argument(
        "--source",
        nargs="+",
        metavar=("NAME", "FILE"),
        help=registry.source_help(),
    )
    p.add_argument(
        "--rig", metavar="FILE", help="rig file: mocap bodies, transform, rate, and the source"
    )
    p.add_argument(
        "--team",
        metavar="FILE",
        help="fleet (or scenario) file: its robots, in order, are those the frames' active "
        "lists are chosen from (default: the robot bodies of the frames); with --rig, exit 2 "
        "unless every robot has its body",
    )
    p.add_argument(
        "--no-guards",
        action="store_true",
        help="a robot is active without a guard (its agent alive and its body seen suffice): "
        "for setups that run agents without guards",
    )
    p.add_argument(
        "--drop-after",
        type=non_negative_float,
        default=DEFAULT_DROP_AFTER,
        metavar="S",
        help="a robot whose body is invalid or missing for S s of frame time leaves the active "
        f"set (default: {DEFAULT_DROP_AFTER:g})",
    )
    p.add_argument(
        "--mocap-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=registry.option_help(),
    )
    p.add_argument(
        "--replay-speed",
        type=positive_float,
        default=1.0,
        metavar="K",
        help="replay K times faster than recorded (default: 1)",
    )
    dryrun.add_dry_run(p)
    add_zenoh_args(p)
    return p


def check_source(name: str, options: SourceOptions) -> str:
    """What source ``name`` would stream, checked as far as it can be without connecting to a
    mocap system or opening a session (SourceError, one line, if it cannot be used): the
    bridge calls it before its session opens, so these are exit 2 even with the router down.
    Each vendor's own check (:mod:`mocap_bridge.registry`)."""
    return registry.check(name, options)


def rate_problem(rig: Rig, team: Team) -> str | None:
    """Why the rig's frame rate does not fit the fleet file's, or None when they agree.

    The bridge forwards every frame the source gives, at the rig's rate; the agents and guards
    take the fleet file's ``rate`` as the frame rate (their stale windows, the guard's pacing
    and heartbeat). The two must be the same rate, so a mismatch is refused."""
    if math.isclose(rig.rate, team.rate, rel_tol=1e-6):
        return None
    return (
        f"rig {rig.name!r} streams at {rig.rate:g} Hz but the fleet file's rate is "
        f"{team.rate:g} Hz: the bridge forwards every frame and the agents expect {team.rate:g} "
        f"Hz; make them equal (for QTM: rate = {team.rate:g} in the rig and "
        f'options = {{ frames = "frequency:{team.rate:g}" }} in its [source])'
    )


def cli(argv: Sequence[str] | None = None) -> int:
    """``mocap-bridge``: parse, load the rig (and check it against ``--team``), pick the source,
    run :func:`main`; its exit status."""
    stop = StopFlag()  # first, so that Ctrl-C while starting is a clean stop too
    args = build_parser().parse_args(argv)
    setup_logging(NAME)
    try:
        rig = registry.load_rig(args.rig) if args.rig is not None else None
        team = load_team(args.team) if args.team is not None else None
        if team is not None and rig is not None:
            problem = team_problem(rig, [(r.id, r.body) for r in team.robots])
            problem = problem if problem is not None else rate_problem(rig, team)
            if problem is not None:
                raise ConfigError(args.team, None, problem)
    except ConfigError as err:
        log.error(str(err))
        return exits.USAGE
    from_rig = rig.source if rig is not None and args.source is None else None
    name: str
    rest: list[str]
    if from_rig is not None:
        name, rest = from_rig.kind, [registry.rig_arg(from_rig)]
    else:
        name, *rest = args.source or ["sim"]
    vendor = registry.vendor(name)
    if vendor is None or len(rest) > 1 or (vendor.arg is None and rest):
        log.error(f"--source: expected {registry.usages()}, got {' '.join([name, *rest])}")
        return exits.USAGE
    pairs = [o.partition("=") for o in args.mocap_option]
    if any(not sep or not key for key, sep, _ in pairs):
        log.error(f"--mocap-option: expected KEY=VALUE, got {args.mocap_option}")
        return exits.USAGE
    try:
        config = config_from_args(args, names.BRIDGE, team)
    except ValueError as err:
        log.error(str(err))
        return exits.USAGE
    except zenoh.ZError as err:
        log.error(f"bad zenoh configuration: {err}")
        return exits.USAGE
    mocap_options = dict(from_rig.options) if from_rig is not None else {}
    mocap_options.update((k, v) for k, _, v in pairs)  # the flags over the rig file
    options = SourceOptions(
        arg=rest[0] if rest else None,
        replay_speed=args.replay_speed,
        rig=rig,
        mocap_options=tuple(mocap_options.items()),
    )
    try:
        what = check_source(name, options)
    except (SourceError, ConfigError) as err:
        log.error(str(err))
        return exits.USAGE
    if args.dry_run:
        robots = f"team {team.name} ({len(team.robots)} robots)" if team else "the frames' robots"
        dryrun.say(
            NAME,
            f"{what}, active set of {robots}, fleet {args.fleet}, {dryrun.session(config)}",
        )
        return exits.OK
    try:
        return main(
            config,
            args.fleet,
            source=name,
            options=options,
            team=[r.id for r in team.robots] if team is not None else None,
            guards=not args.no_guards,
            drop_after=args.drop_after,
            team_hash=team_hash(team) if team is not None else "",
            stop=stop,
        )
    except (SourceError, ConfigError) as err:  # a vendor's opener: its library, type, file
        log.error(str(err))
        return exits.USAGE
