"""The robot-agent process: ``robot-agent FILE --robot ID [--robot ID ...] [--speed K] [zenoh
flags]``, mocap frames in over Zenoh, each robot's commands out (:mod:`robot_agent.host`, a
host of the robots given, one on hardware). FILE is a fleet file or a scenario (only its team
is used). Without usable frames each agent sends zeros at the frame rate, saying why; while its
guard (``robot-guard``, which alone writes to the base) says not armed, zeros with status
``"estopped"``. SIGINT and SIGTERM stop it after each robot's last zero. ``--dry-run`` says in
one line what would run, without a session. Exit status (:mod:`fleet.node.exits`): OK after a
clean stop, FAILURE when Zenoh fails, USAGE for a bad file, robot or flag (even with the router
down); ``--tls`` with several ``--robot`` is refused (docs/runtime.md).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence

from fleet.control.occlusion import DROP_AFTER
from fleet.node import dryrun, realtime
from fleet.node.argtypes import non_negative_float, positive_float
from fleet.node.loop import StopFlag
from fleet.node.robot_start import add_overrides, add_robot_args, robot_cli, say_or_run, start
from fleet.node.zsession import add_zenoh_args
from robot_agent.host import host_main

NAME = "robot-agent"

log = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=NAME,
        description="One robot's encirclement controller: mocap frames in, commands out.",
    )
    add_robot_args(parser, "agent")
    parser.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        metavar="K",
        help="simulation time factor: frames come at rate * K per wall second (default: 1)",
    )
    add_overrides(parser, "control.d=1.2")
    parser.add_argument(
        "--drop-after",
        type=non_negative_float,
        default=DROP_AFTER,
        metavar="S",
        help="a teammate whose body is invalid stays in this robot's safety filter for S s of "
        "frame time, at its last valid pose, grown by its v_max times the time since; give "
        f"the bridge's --drop-after (default: {DROP_AFTER:g})",
    )
    realtime.add_realtime_arg(parser, "the threads that answer frames")
    dryrun.add_dry_run(parser)
    add_zenoh_args(parser)
    return parser


def cli(argv: Sequence[str] | None = None) -> int:
    """``robot-agent``: parse, load the team, run the host of the robots given; the exit status."""
    return robot_cli(NAME, build_parser(), argv, log, _run)


def _run(args: argparse.Namespace) -> int:
    """Start the agents of ``args.robots`` (or say what would run); the exit status."""
    started = start(args, log, "agent")
    if isinstance(started, int):
        return started
    team, config, _ = started
    several = " in one process" if len(args.robots) > 1 else ""
    line = (
        f"{','.join(args.robots)} of team {team.name} ({len(team.robots)} robots){several}, "
        f"fleet {args.fleet}, frames at {team.rate * args.speed:g} Hz"
        f"{realtime.clause(args.realtime)}, {dryrun.session(config)}"
    )

    def run(stop: StopFlag) -> None:
        host_main(
            team,
            args.robots,
            config,
            fleet=args.fleet,
            speed=args.speed,
            stop=stop,
            realtime_priority=args.realtime,
            drop_after=args.drop_after,
        )

    return say_or_run(NAME, args, line, run)
