"""``fleet stop`` and ``fleet go``: send an :class:`EStop`, then ask the guards until each
targeted one confirms it.

The details are in docs/protocol.md, "`lab/live/estop.py`".
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import msgspec
import zenoh

from fleet.node import exits
from fleet.node.argtypes import positive_float
from fleet.node.zsession import DEFAULT_ROUTER, add_zenoh_args, operator_config
from fleet.security import names
from fleet.wire import keys
from fleet.wire.messages import ENCODING, EStop, Frame, GuardState, Latch, decoded, encode

if TYPE_CHECKING:
    from fleet.config.schema import Team

TIMEOUT = 1.0  # s to wait for the guards' confirmations
ROUND = 0.1  # s, each query's first timeout (and so the period of the repeats)
# A round that hears nothing doubles the next round's timeouts, up to this: on a loaded machine
# or a slow link the replies can take longer than ROUND, and a query that times out first
# drops them (a fleet go that heard no guard for 10 s, in one CI run of the status test).
MAX_ROUND = 1.0
# Rounds before the guards heard of count as all of them: a session just opened may not yet know
# every guard's subscriber and token (a put or a reply missed on a loaded machine), so the e-stop
# is put again each round and the set of guards must be the same two rounds running.
MIN_ROUNDS = 3
# ... and the same for this long: a just-opened session learns the guards over its first tens of
# ms, so two quick rounds could hear 4 of 5 (a fleet go that armed 4, in one fresh-clone run).
SETTLE = 0.4


class Outcome(NamedTuple):
    """What one ``fleet stop`` / ``go`` got back."""

    estop: EStop
    states: dict[str, GuardState]  # the newest state each answering guard gave
    targets: list[str]  # the robots it had to confirm (those of the team, when it is known)
    team: tuple[str, ...] | None = None  # the team's robots (fleet file or frames); None: unknown
    team_from: str = ""  # where the team came from: "the fleet file", "the bridge's frames"
    heard: bool = True  # whether anything of the fleet was heard (a guard, a frame)
    latch: Latch | None = None  # the newest latch the holder put, if any was heard
    fleet: str = ""
    where: str = ""  # the endpoint(s) the session joined, for the hint

    def confirmed(self) -> list[str]:
        return [r for r in self.targets if r in self.states and applied(self.states[r], self.estop)]

    def unconfirmed(self) -> list[str]:
        """Every robot that did not confirm, the ids outside the team included."""
        done = set(self.confirmed())
        return [r for r in [*self.targets, *self.outside()] if r not in done]

    def outside(self) -> list[str]:
        """The robots named that the team does not have."""
        if self.team is None:
            return []
        return [r for r in dict.fromkeys(self.estop.robots) if r not in self.team]

    def ok(self) -> bool:
        return bool(self.targets) and not self.unconfirmed()

    def latched(self, robot: str) -> bool:
        """Whether the latch holder holds this message (or a newer one) for ``robot``."""
        held = self.latch.for_robot(robot) if self.latch is not None else None
        return (
            held is not None and held.seq >= self.estop.seq and held.engaged == self.estop.engaged
        )

    def lines(self) -> list[str]:
        """One line per targeted robot (and per id outside the team), then a summary."""
        word = "stopped" if self.estop.engaged else "armed"
        if not self.heard:
            return [
                f"no fleet {self.fleet!r} heard at {self.where or 'the router'}: no guard, no "
                "mocap frame; nothing confirmed (check --fleet and --connect)"
            ]
        out = []
        for robot in self.targets:
            state = self.states.get(robot)
            if state is None:
                out.append(f"{robot}: NOT {word}: {self._silent(robot)}")
            elif applied(state, self.estop):
                out.append(f"{robot}: {word} (guard: {state.zero or 'driving'}, {state.why!r})")
            else:
                out.append(
                    f"{robot}: NOT {word}: guard says armed={state.armed}, "
                    f"e-stop seq {state.estop_seq} < {self.estop.seq}"
                )
        for robot in self.outside():
            team = ", ".join(self.team or ())
            out.append(f"{robot}: NOT {word}: not in the team ({team}, from {self.team_from})")
        if not self.targets and not self.outside():
            out.append("no guard answered at all: nothing confirmed (is any robot-guard running?)")
        elif self.unconfirmed():
            out.append(f"not confirmed: {', '.join(self.unconfirmed())}")
        return out

    def notes(self) -> list[str]:
        """What the operator should know beside the lines (printed on stderr)."""
        if self.team is None and self.targets:
            return [
                "the team is unknown (no --team, no mocap frame heard): only the guards heard "
                "were asked; a robot whose guard was not heard at all is not named"
            ]
        return []

    def _silent(self, robot: str) -> str:
        """Why ``robot``'s guard did not confirm, and what holds it now."""
        text = "its guard did not answer (frozen, cut off or not running)"
        if not self.estop.engaged:
            return text
        if self.latched(robot):
            return f"{text}; the latch holds the stop: it stays stopped when its guard is back"
        if self.latch is None:
            return f"{text}; no latch holder heard (fleet router): nothing holds the stop for it"
        return f"{text}; the latch holder does not hold this stop yet"


def applied(state: GuardState, estop: EStop) -> bool:
    """Whether ``state`` shows ``estop`` (or a newer one with the same effect) applied."""
    return state.estop_seq >= estop.seq and state.armed == (not estop.engaged)


def make_estop(
    engaged: bool,
    robots: Sequence[str] = (),
    why: str = "",
    wall_ns: Callable[[], int] = time.time_ns,
) -> EStop:
    """The message, with ``seq`` the wall clock in ns (newer than any before it)."""
    now_ns = wall_ns()
    return EStop(
        seq=now_ns,
        stamp=now_ns / 1e9,
        engaged=engaged,
        robots=list(robots),
        why=why,
        sent=now_ns / 1e9,
    )


class _Heard:
    """What the subscriptions of one ``send`` heard: the robots of a frame, the newest latch."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.robots: tuple[str, ...] | None = None
        self.latch: Latch | None = None
        self._frames = msgspec.msgpack.Decoder(Frame)
        self._latches = msgspec.msgpack.Decoder(Latch)

    def on_frame(self, sample: zenoh.Sample) -> None:
        frame = decoded(self._frames, sample.payload.to_bytes())
        if frame is None:
            return
        with self.lock:
            self.robots = tuple(b.id for b in frame.bodies if b.kind == "robot")

    def on_latch(self, sample: zenoh.Sample) -> None:
        latch = decoded(self._latches, sample.payload.to_bytes())
        if latch is None:
            return
        with self.lock:
            if self.latch is None or latch.seq >= self.latch.seq:
                self.latch = latch


def team_of(
    file_team: tuple[str, ...] | None, frame_robots: tuple[str, ...] | None
) -> tuple[tuple[str, ...] | None, str]:
    """The team and where it came from: the fleet file's, else the robots of the bridge's
    frames, else (None, "") when neither is known."""
    if file_team is not None:
        return file_team, "the fleet file"
    return frame_robots, "the bridge's frames" if frame_robots is not None else ""


def targets_of(
    named: Sequence[str], team: tuple[str, ...] | None, guards: Iterable[str]
) -> list[str]:
    """The robots a stop or go must confirm: those ``named`` (once each, those of the team when
    it is known), else every robot of ``team``, else every guard heard of, sorted."""
    if named:
        robots = list(dict.fromkeys(named))
        return robots if team is None else [r for r in robots if r in team]
    if team is not None:
        return list(team)
    return sorted(set(guards))


class Rounds:
    """When the guards heard are the fleet (pure: each round's targets and clock in).

    With the team known, as soon as it has a target. Otherwise once the same targets were heard
    for :data:`SETTLE` s and :data:`MIN_ROUNDS` rounds at least: a session just opened learns
    the guards over its first rounds."""

    def __init__(self, now: float) -> None:
        self.rounds = 0
        self.last: list[str] = []
        self.since = now

    def settled(self, targets: list[str], team_known: bool, now: float) -> bool:
        """Count one round whose targets are ``targets`` at ``now``; whether they settled."""
        self.rounds += 1
        if targets != self.last:
            self.last, self.since = targets, now
        if team_known:  # the team is known: every target must answer
            return bool(self.last)
        return self.rounds >= MIN_ROUNDS and bool(self.last) and now - self.since >= SETTLE


def next_wait(wait: float, replied: bool, left: float) -> float:
    """The next round's query timeout: ``wait`` again after a round that heard a reply, else
    twice it (the replies may come later than the queries waited), up to :data:`MAX_ROUND`
    and the ``left`` s before the deadline (:data:`ROUND` at least)."""
    if replied:
        return wait
    return min(2.0 * wait, MAX_ROUND, max(left, ROUND))


def send(
    session: zenoh.Session,
    fleet: str,
    estop: EStop,
    *,
    timeout: float = TIMEOUT,
    team: Sequence[str] | None = None,
    where: str = "",
) -> Outcome:
    """Put ``estop`` and query the guards until the targets confirm or ``timeout`` s pass.

    The targets: the robots named (those of the team), else every robot of ``team`` (the fleet
    file's), else of the bridge's frames (their robot bodies), once one is heard. With neither,
    every guard heard of, once the same guards were heard for :data:`SETTLE` s,
    :data:`MIN_ROUNDS` rounds at least (with none heard, until ``timeout``). A round that hears
    nothing doubles the next one's query timeouts, up to :data:`MAX_ROUND`. The latch holder's
    heartbeat is listened to, to say which unconfirmed robots it holds stopped."""
    decoder = msgspec.msgpack.Decoder(GuardState)
    states: dict[str, GuardState] = {}
    alive: set[str] = set()
    deadline = time.monotonic() + timeout
    encoding = zenoh.Encoding(ENCODING)
    heard = _Heard()
    file_team = tuple(team) if team is not None else None

    def outcome() -> Outcome:
        with heard.lock:
            robots, latch = heard.robots, heard.latch
        members, source = team_of(file_team, robots)
        return Outcome(
            estop,
            dict(states),
            targets_of(estop.robots, members, alive | set(states)),
            team=members,
            team_from=source,
            heard=bool(alive or states or members),
            latch=latch,
            fleet=fleet,
            where=where,
        )

    rounds = Rounds(time.monotonic())
    wait = ROUND
    with (
        session.declare_publisher(keys.estop(fleet), encoding=encoding) as pub,
        session.declare_subscriber(keys.frame(fleet), heard.on_frame),
        session.declare_subscriber(keys.latch(fleet), heard.on_latch),
    ):
        while True:
            pub.put(encode(estop))
            replied = False
            for reply in session.liveliness().get(keys.all_guards(fleet), timeout=wait):
                if reply.ok is not None:
                    replied = True
                    robot = keys.robot_of(str(reply.ok.key_expr))
                    if robot is not None:
                        alive.add(robot)
            for reply in session.get(keys.all_guards(fleet), timeout=wait):
                if reply.ok is None:
                    continue
                replied = True
                state = decoded(decoder, reply.ok.payload.to_bytes())
                if state is None:
                    continue
                states[state.robot] = state
            now_outcome = outcome()
            # No guard heard yet is not a fleet of none: wait for one until the deadline.
            settled = rounds.settled(
                now_outcome.targets, now_outcome.team is not None, time.monotonic()
            )
            if (settled and not now_outcome.unconfirmed()) or time.monotonic() >= deadline:
                return now_outcome
            wait = next_wait(wait, replied, deadline - time.monotonic())


def _team(path: str | None) -> Team | None:
    """The ``--team`` file's team (its loader imported only then: a stop goes out at once)."""
    if path is None:
        return None
    from fleet.config.loader import load_team

    return load_team(path)


def run(args: argparse.Namespace) -> int:
    """``fleet stop`` / ``fleet go``: one EStop, then each targeted robot's confirmation."""
    engaged = args.command == "stop"
    try:
        for robot in args.robots:
            keys.check_name("robot id", robot)
        team = _team(args.team)
        config = operator_config(args, names.OPERATOR, team)  # a client of the router it is told
    except (ValueError, zenoh.ZError) as err:
        print(f"fleet {args.command}: {err}", file=sys.stderr)
        return exits.USAGE
    message = make_estop(engaged, args.robots, getattr(args, "why", "") or "")
    where = ", ".join(args.connect) or "the configured router"
    try:
        session = zenoh.open(config)
    except zenoh.ZError:  # a client whose router is not there: nothing was sent
        print(
            f"fleet {args.command}: cannot reach the router at {where}: nothing sent, nothing "
            "confirmed (check --connect, and that the fleet's router runs)",
            file=sys.stderr,
        )
        return exits.FAILURE
    with session:
        outcome = send(
            session,
            args.fleet,
            message,
            timeout=args.timeout,
            team=team.ids if team is not None else None,
            where=where,
        )
    for line in outcome.lines():
        print(line)
    for note in outcome.notes():
        print(f"fleet {args.command}: {note}", file=sys.stderr)
    return exits.OK if outcome.ok() else exits.FAILURE


HELP = {"stop": "e-stop robots (latched until fleet go)", "go": "arm robots (release)"}
"""Each command's line in ``fleet --help`` (lab.cli spells them too: tests/test_core_cli.py)."""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str) -> None:
    """``fleet stop`` (``name`` "stop") or ``fleet go``, as a subcommand of ``sub``."""
    add_args(sub.add_parser(name, help=HELP[name]), name)


def add_args(p: argparse.ArgumentParser, name: str) -> None:
    """``fleet stop``'s (``name`` "stop") or ``fleet go``'s description and flags, on ``p``."""
    engaged = name == "stop"
    p.description = (
        "Send an EStop on fleet/NAME/estop and wait for each robot of the team "
        "(or each --robot) to confirm it; exit 0 when all did, 1 naming each that did not and "
        "why: not in the team, its guard silent (a stop stays latched at the router for it), "
        "or no such fleet heard. A client of the router it is pointed at, with no multicast "
        "scouting: without --connect, the --team file's router, else the router of a fleet up "
        f"on this machine ({DEFAULT_ROUTER})."
    )
    p.add_argument(
        "--robot",
        dest="robots",
        action="append",
        default=[],
        metavar="ID",
        help="only this robot (repeatable; default: every robot of the team)",
    )
    p.add_argument(
        "--team",
        metavar="FILE",
        help="fleet (or scenario) file: the team whose every robot must confirm (default: the "
        "robots of the bridge's frames, else the guards heard), its router and key files",
    )
    if engaged:
        p.add_argument("--why", default="", metavar="TEXT", help="the reason, kept by the guards")
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=TIMEOUT,
        metavar="S",
        help=f"s to wait for the guards' confirmations (default: {TIMEOUT:g})",
    )
    add_zenoh_args(p)
    p.set_defaults(func=run)


def main(argv: Sequence[str]) -> int:
    """``fleet stop ...`` / ``fleet go ...`` without the rest of ``fleet`` (its imports take
    seconds: numpy, rerun, matplotlib), so that a stop goes out at once."""
    parser = argparse.ArgumentParser(prog="fleet")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub, "stop")
    add_parser(sub, "go")
    args = parser.parse_args(argv)
    try:
        return run(args)
    except zenoh.ZError as err:
        print(f"fleet {args.command}: zenoh: {err}", file=sys.stderr)
        return exits.FAILURE
    except KeyboardInterrupt:
        return exits.INTERRUPTED
