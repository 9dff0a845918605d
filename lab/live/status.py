"""``fleet status [--watch]``: one screen of a live fleet, the operator's view.

Listens to the fleet (frames, sim truth, every robot's command, telemetry and guard state, and
the liveliness tokens of agents, guards and the recorder), asks the guards for their state once
at start, and prints :func:`lab.live.overview.lines` of what it heard: after ``--wait`` s and
exits (0 when nothing is flagged, 1 when something is, 2 for bad flags or files), or with
``--watch`` redrawn every ``--interval`` s (ANSI clear and home; no curses) until Ctrl-C (exit 0),
the first screen after the guards had :data:`QUERY_WAIT` s (or ``--wait``, if shorter) to answer.

The details are in docs/runtime.md, "`lab/live/status.py`".
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable
from typing import TextIO

import zenoh

from fleet.config.digest import team_hash
from fleet.config.loader import load_team
from fleet.config.schema import Team
from fleet.node import exits
from fleet.node.argtypes import positive_float
from fleet.node.zsession import DEFAULT_ROUTER, add_zenoh_args, operator_config
from fleet.security import names
from fleet.wire import keys
from fleet.wire.messages import Command, Frame, GuardState, Inbox, Telemetry
from lab.live.overview import POLL, Tracker, flagged, lines

WAIT = 2.0  # s a one-shot status listens (a guard states itself at 1 Hz; rates over 2 s)
INTERVAL = 1.0  # s between two redraws with --watch
QUERY_WAIT = 1.0  # s the guards have to answer the query at start
ANSWER_WAIT = 0.5  # s each POLL's query waits for answers (the guards are asked every POLL s)
CLEAR = "\x1b[H\x1b[2J"  # cursor home, clear the screen


def listen(
    session: zenoh.Session,
    fleet: str,
    tracker: Tracker,
    until: Callable[[], bool],
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Feed ``tracker`` from ``session`` until ``until()`` says stop (it is called every 50 ms
    and may draw). Malformed messages are counted by their inboxes and dropped."""
    frames: Inbox[Frame] = Inbox(Frame)
    commands: Inbox[Command] = Inbox(Command)
    told: Inbox[Telemetry] = Inbox(Telemetry)
    states: Inbox[GuardState] = Inbox(GuardState)

    def on_frame(sample: zenoh.Sample) -> None:
        frame = frames.decode(str(sample.key_expr), sample.payload.to_bytes())
        if frame is not None:
            tracker.on_frame(clock(), frame)

    def on_truth(sample: zenoh.Sample) -> None:
        tracker.on_truth(clock())

    def on_cmd(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        robot = keys.robot_of(key)
        cmd = commands.decode(key, sample.payload.to_bytes())
        if robot is not None and cmd is not None:
            tracker.on_command(clock(), robot, cmd)

    def on_telemetry(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        tel = told.decode(key, sample.payload.to_bytes())
        if tel is not None and tel.robot == keys.robot_of(key):
            tracker.on_telemetry(clock(), tel)

    def on_state(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        state = states.decode(key, sample.payload.to_bytes())
        if state is not None and state.robot == keys.robot_of(key):
            tracker.on_guard_state(clock(), state)

    def on_reply(reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            on_state(reply.ok)

    def token(feed: Callable[[str, bool], None]) -> Callable[[zenoh.Sample], None]:
        def on_token(sample: zenoh.Sample) -> None:
            robot = keys.robot_of(str(sample.key_expr))
            if robot is not None:
                feed(robot, sample.kind == zenoh.SampleKind.PUT)

        return on_token

    def on_recorder(sample: zenoh.Sample) -> None:
        tracker.on_recorder_token(sample.kind == zenoh.SampleKind.PUT)

    live = session.liveliness()

    def on_guard_token(robot: str, alive: bool) -> None:
        tracker.on_guard_token(robot, alive, clock())

    agent_token, guard_token = token(tracker.on_agent_token), token(on_guard_token)
    with (
        session.declare_subscriber(keys.frame(fleet), on_frame),
        session.declare_subscriber(keys.truth(fleet), on_truth),
        session.declare_subscriber(keys.all_cmds(fleet), on_cmd),
        session.declare_subscriber(keys.all_telemetry(fleet), on_telemetry),
        session.declare_subscriber(keys.all_guards(fleet), on_state),
        live.declare_subscriber(keys.all_alive(fleet), agent_token, history=True),
        live.declare_subscriber(keys.all_guards(fleet), guard_token, history=True),
        live.declare_subscriber(keys.recorder_alive(fleet), on_recorder, history=True),
    ):
        _poll(session, fleet, tracker, until, clock, on_reply)


def _poll(
    session: zenoh.Session,
    fleet: str,
    tracker: Tracker,
    until: Callable[[], bool],
    clock: Callable[[], float],
    on_reply: Callable[[zenoh.Reply], None],
) -> None:
    """:func:`listen`'s loop, until ``until()`` says stop: the guards' states asked for."""
    # Every guard is asked every POLL s, each answer passed on as it comes (no
    # consolidation, which would hold them all back for a guard that does not answer): a
    # guard whose token is there but that stops answering is HUNG within a second.
    due = clock()
    while not until():
        now = clock()
        if now >= due:
            tracker.on_query(now)
            session.get(
                keys.all_guards(fleet),
                on_reply,
                timeout=ANSWER_WAIT,
                consolidation=zenoh.ConsolidationMode.NONE,
            )
            due = now + POLL
        time.sleep(0.05)


def _team(args: argparse.Namespace) -> Team | None:
    return load_team(args.team) if args.team is not None else None


def run(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    """``fleet status``: listen, print, exit 0 / 1 (see the module doc); ``--watch``: redraw."""
    team = _team(args)  # a ConfigError is fleet's exit 2
    try:
        config = operator_config(args, names.OPERATOR, team)
    except (ValueError, zenoh.ZError) as err:
        print(f"fleet status: {err}", file=sys.stderr)
        return exits.USAGE
    tracker = Tracker(
        team.ids if team is not None else None, team_hash(team) if team is not None else ""
    )
    start = time.monotonic()
    with zenoh.open(config) as session:
        if not args.watch:
            listen(session, args.fleet, tracker, lambda: time.monotonic() - start >= args.wait)
            snap = tracker.snapshot(time.monotonic())
            out.write("\n".join(lines(snap, args.fleet)) + "\n")
            return exits.FAILURE if flagged(snap) else exits.OK
        # The first screen once the guards had the query's time to answer: before it, every
        # guard that has not answered yet would be flagged "no state from its guard".
        drawn = [start + min(QUERY_WAIT, args.wait) - args.interval]

        def draw() -> bool:
            now = time.monotonic()
            if now - drawn[0] >= args.interval:
                drawn[0] = now
                screen = lines(tracker.snapshot(now), args.fleet)
                out.write(CLEAR + "\n".join(screen) + "\n")
                out.flush()
            return False

        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C is how --watch ends
            listen(session, args.fleet, tracker, draw)
    return exits.OK


HELP = (
    "one screen of a live fleet: each robot's agent, guard, e-stop, mocap, formation, "
    "command, latency and fleet file; the bridge, sim and recorder"
)
"""Its line in ``fleet --help`` (lab.cli spells it too; tests/test_core_cli.py)."""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fleet status``, as a subcommand of ``sub``."""
    add_args(sub.add_parser("status", help=HELP))


def add_args(p: argparse.ArgumentParser) -> None:
    """``fleet status``'s description and flags, on ``p``."""
    p.description = (
        "Listen to the fleet for --wait s and print one line per robot (! marks one "
        "flagged, the reasons last) and one per process; exit 0 when nothing is flagged, 1 when "
        "something is. With --watch, redraw every --interval s until Ctrl-C. Joins as the "
        "operator (its --tls files). Without --connect, a client (no multicast scouting) of the "
        "--team file's router, else of the router of a fleet up on this machine "
        f"({DEFAULT_ROUTER}). The fleet is --fleet, else the --team fleet file's name."
    )
    p.add_argument("--watch", action="store_true", help="redraw until Ctrl-C")
    p.add_argument(
        "--team",
        metavar="FILE",
        help="fleet (or scenario) file: its robots are listed in its order even when silent, and "
        "its hash is shown (and compared when the bridge gives none)",
    )
    p.add_argument(
        "--wait",
        type=positive_float,
        default=WAIT,
        metavar="S",
        help=f"s to listen before printing, without --watch (default: {WAIT:g})",
    )
    p.add_argument(
        "--interval",
        type=positive_float,
        default=INTERVAL,
        metavar="S",
        help=f"s between redraws with --watch (default: {INTERVAL:g})",
    )
    add_zenoh_args(p)
    p.set_defaults(func=run)
