"""The start-up a robot's processes share (``robot-agent``, ``robot-guard``, each a host of
N >= 1 robots): the CLI's tail (:func:`robot_cli`), the team from FILE with its ``--set``
overrides, these robots in it, the fleet file's router unless the flags give one, its name as
the fleet unless ``--fleet`` gives one, and the Zenoh config (:func:`start`); each problem one
line and exit status USAGE."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Sequence
from typing import Literal

import zenoh

from fleet.config.loader import ConfigError, load_team
from fleet.config.schema import Team
from fleet.node import dryrun, exits, realtime
from fleet.node.argtypes import RobotsAction
from fleet.node.loop import StopFlag, setup_logging
from fleet.node.zsession import config_from_args, tls_dir
from fleet.security import names
from fleet.wire import keys

Started = tuple[Team, zenoh.Config, list[argparse.Namespace]]


def add_robot_args(parser: argparse.ArgumentParser, role: Literal["agent", "guard"]) -> None:
    """FILE and ``--robot ID``, repeatable: the robots this process hosts (``args.robots``,
    ``args.robot`` the first)."""
    parser.add_argument("file", metavar="FILE", help="fleet file or scenario file (TOML)")
    parser.add_argument(
        "--robot",
        required=True,
        action=RobotsAction,
        metavar="ID",
        help=f"this robot's id in FILE; repeated, one process hosts the {role}s of several "
        f"robots (simulation: robot_{role}/host.py; not with --tls)",
    )


def add_overrides(parser: argparse.ArgumentParser, example: str) -> None:
    """``--set KEY=VALUE``, repeatable: fields of FILE overridden (``args.overrides``)."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override a field of FILE, e.g. {example} (repeatable)",
    )


def no_tls(role: Literal["agent", "guard"]) -> str:
    """Why a host of several robots refuses ``--tls`` (docs/runtime.md)."""
    return (
        f"--tls with several --robot: each {role} is a member with its own certificate and a "
        f"session shows one; run one robot-{role} per robot"
    )


def robot_cli(
    name: str,
    parser: argparse.ArgumentParser,
    argv: Sequence[str] | None,
    log: logging.Logger,
    run: Callable[[argparse.Namespace], int],
) -> int:
    """The tail of a robot process's ``cli``: parse ``argv``, name the log lines
    ``[name r1,r2]``, refuse a ``--realtime`` that may not be had (USAGE), then ``run(args)``'s
    exit status; a Zenoh error is FAILURE, Ctrl-C before the stop flag is installed OK."""
    try:
        args = parser.parse_args(argv)
        setup_logging(f"{name} {','.join(args.robots)}")
        if (refused := realtime.refused(args.realtime)) is not None:
            log.error(refused)
            return exits.USAGE
        return run(args)
    except zenoh.ZError as err:
        log.error(f"zenoh: {err}")
        return exits.FAILURE
    except KeyboardInterrupt:  # Ctrl-C before the StopFlag was installed
        return exits.OK


def say_or_run(
    name: str, args: argparse.Namespace, line: str, run: Callable[[StopFlag], object]
) -> int:
    """With ``--dry-run``, say ``line`` (what would run) and exit OK; else ``run(stop)`` until
    ``stop`` is set, its StopFlag installed (from here on SIGINT and SIGTERM stop the process
    cleanly), and exit OK."""
    if args.dry_run:
        dryrun.say(name, line)
        return exits.OK
    run(StopFlag())
    return exits.OK


def start(
    args: argparse.Namespace,
    log: logging.Logger,
    role: Literal["agent", "guard"],
) -> Started | int:
    """The start-up of a host of ``args.robots``: one robot is :func:`robot_start` (``--tls``
    allowed), several :func:`host_start` (not with ``--tls``). The team, the
    Zenoh config and each robot's own ``args``; or exits.USAGE after logging why."""
    if len(args.robots) > 1:
        return host_start(args, args.robots, log, role)
    started = robot_start(args, log, role)
    if isinstance(started, int):
        return started
    team, config = started
    return team, config, [args]


def robot_start(
    args: argparse.Namespace, log: logging.Logger, role: Literal["agent", "guard"]
) -> tuple[Team, zenoh.Config] | int:
    """The team and Zenoh config for ``args`` (``file``, ``overrides``, ``robot`` and the zenoh
    flags) of the robot's ``role`` (its member name with ``--tls``), or exits.USAGE after
    logging why."""
    try:
        team = load_team(args.file, args.overrides)
    except ConfigError as err:
        log.error(str(err))
        return exits.USAGE
    if args.robot not in team.ids:
        log.error(f"{args.file}: no robot {args.robot!r} (robots: {', '.join(team.ids)})")
        return exits.USAGE
    if not args.connect and args.config is None and team.router is not None:
        args.connect = [team.router]  # the fleet file's router, unless told otherwise
    try:
        keys.check_name("robot id", args.robot)
        member = names.agent(args.robot) if role == "agent" else names.guard(args.robot)
        config = config_from_args(args, member, team)
    except (ValueError, zenoh.ZError) as err:
        log.error(f"{args.file}: {err}")
        return exits.USAGE
    return team, config


def host_start(
    args: argparse.Namespace,
    robots: Sequence[str],
    log: logging.Logger,
    role: Literal["agent", "guard"],
) -> Started | int:
    """:func:`robot_start` for a host of several ``robots`` (robot_agent/host.py,
    robot_guard/host.py): the team, one Zenoh config for the host's one session, and each
    robot's own ``args`` (its ``robot`` set); or exits.USAGE after logging why. A robot named
    twice, and ``--tls`` or a fleet file's ``[security]`` (:func:`no_tls` says why not), are
    refused."""
    if len(set(robots)) != len(robots):
        log.error(f"{args.file}: a robot is given twice in --robot {' '.join(robots)}")
        return exits.USAGE
    if getattr(args, "tls", None) is not None:
        log.error(no_tls(role))
        return exits.USAGE
    config: zenoh.Config | None = None
    team: Team | None = None
    each: list[argparse.Namespace] = []
    for robot in robots:
        one = argparse.Namespace(**vars(args))
        one.robot = robot
        started = robot_start(one, log, role)
        if isinstance(started, int):
            return started
        team, robot_config = started
        if tls_dir(one, team) is not None:  # the fleet file's [security]
            log.error(f"{args.file}: {no_tls(role)}")
            return exits.USAGE
        config = robot_config if config is None else config
        args.connect = one.connect  # the fleet file's router, as robot_start chose it
        args.fleet = one.fleet  # and its name, unless --fleet
        each.append(one)
    if config is None or team is None:  # no robot (the parsers require one)
        return exits.USAGE
    return team, config, each
