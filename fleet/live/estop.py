"""``fleet stop`` and ``fleet go``: send an :class:`EStop`, then ask the guards until each
targeted one confirms it.

The stop is held by the robots' guards (``robot-guard``), not here: this sends one message on
``fleet/{fleet}/estop`` with ``seq`` = the wall clock in ns, and queries
``robots/*/guard`` until every targeted guard says it applied it (its ``estop_seq`` is at least
``seq`` and its ``armed`` matches) or ``timeout`` s pass. Until then it puts the same message
again every round: a guard ignores a ``seq`` it has applied, so a repeat only reaches guards
that missed the first (a session just opened may put before the guards' subscriptions reached
it). With no ``--robot``, the targets are every guard that holds its liveliness token or
answers.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import msgspec
import zenoh

from fleet.security import names
from fleet.wire import exits, keys
from fleet.wire.argtypes import positive_float
from fleet.wire.messages import ENCODING, EStop, GuardState, encode
from fleet.wire.zsession import DEFAULT_ROUTER, add_zenoh_args, operator_config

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
    targets: list[str]  # the robots it had to confirm

    def confirmed(self) -> list[str]:
        return [r for r in self.targets if r in self.states and applied(self.states[r], self.estop)]

    def unconfirmed(self) -> list[str]:
        done = set(self.confirmed())
        return [r for r in self.targets if r not in done]

    def lines(self) -> list[str]:
        """One line per targeted robot, then a summary."""
        word = "stopped" if self.estop.engaged else "armed"
        out = []
        for robot in self.targets:
            state = self.states.get(robot)
            if state is None:
                out.append(f"{robot}: no answer from its guard")
            elif applied(state, self.estop):
                out.append(f"{robot}: {word} (guard: {state.zero or 'driving'}, {state.why!r})")
            else:
                out.append(
                    f"{robot}: NOT {word}: guard says armed={state.armed}, "
                    f"e-stop seq {state.estop_seq} < {self.estop.seq}"
                )
        if not self.states:
            out.append("no guard answered at all: nothing confirmed (is any robot-guard running?)")
        elif self.unconfirmed():
            out.append(f"not confirmed: {', '.join(self.unconfirmed())}")
        return out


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


def send(
    session: zenoh.Session,
    fleet: str,
    estop: EStop,
    *,
    timeout: float = TIMEOUT,
) -> Outcome:
    """Put ``estop`` and query the guards until the targets confirm or ``timeout`` s pass: with
    no robots named, the targets are every guard heard of, once the same guards were heard for
    :data:`SETTLE` s, :data:`MIN_ROUNDS` rounds at least (with none heard, until ``timeout``).
    A round that hears nothing doubles the next one's query timeouts, up to :data:`MAX_ROUND`."""
    decoder = msgspec.msgpack.Decoder(GuardState)
    states: dict[str, GuardState] = {}
    alive: set[str] = set()
    deadline = time.monotonic() + timeout
    encoding = zenoh.Encoding(ENCODING)

    def targets() -> list[str]:
        if estop.robots:
            return list(dict.fromkeys(estop.robots))
        return sorted(alive | set(states))

    rounds = 0
    heard: list[str] = []
    heard_since = time.monotonic()
    wait = ROUND
    with session.declare_publisher(keys.estop(fleet), encoding=encoding) as pub:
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
                try:
                    state = decoder.decode(reply.ok.payload.to_bytes())
                except (msgspec.DecodeError, msgspec.ValidationError):
                    continue
                states[state.robot] = state
            outcome = Outcome(estop, dict(states), targets())
            rounds += 1
            # No guard heard yet is not a fleet of none: wait for one until the deadline.
            now = time.monotonic()
            if outcome.targets != heard:
                heard, heard_since = outcome.targets, now
            settled = rounds >= MIN_ROUNDS and bool(heard) and now - heard_since >= SETTLE
            if (settled and not outcome.unconfirmed()) or time.monotonic() >= deadline:
                return outcome
            if not replied:  # the replies may come later than the queries waited
                wait = min(2.0 * wait, MAX_ROUND, max(deadline - time.monotonic(), ROUND))


def run(args: argparse.Namespace) -> int:
    """``fleet stop`` / ``fleet go``: one EStop, then each targeted guard's confirmation."""
    engaged = args.command == "stop"
    try:
        for robot in args.robots:
            keys.check_name("robot id", robot)
        config = operator_config(args, names.OPERATOR)  # a client of the router it is told
    except (ValueError, zenoh.ZError) as err:
        print(f"fleet {args.command}: {err}", file=sys.stderr)
        return exits.USAGE
    message = make_estop(engaged, args.robots, getattr(args, "why", "") or "")
    with zenoh.open(config) as session:
        outcome = send(session, args.fleet, message, timeout=args.timeout)
    for line in outcome.lines():
        print(line)
    return exits.OK if outcome.targets and not outcome.unconfirmed() else exits.FAILURE


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str) -> None:
    """``fleet stop`` (``name`` "stop") or ``fleet go``, as a subcommand of ``sub``."""
    engaged = name == "stop"
    p = sub.add_parser(
        name,
        help="e-stop robots (latched until fleet go)" if engaged else "arm robots (release)",
        description="Send an EStop on fleet/NAME/estop and wait for each targeted guard to "
        "confirm it; exit 0 when all did, 1 naming those that did not. Without --connect, "
        f"joins the router of a fleet up on this machine ({DEFAULT_ROUTER}).",
    )
    p.add_argument(
        "--robot",
        dest="robots",
        action="append",
        default=[],
        metavar="ID",
        help="only this robot (repeatable; default: every robot)",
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
