"""The robot-guard process, the only writer to a robot's base: ``robot-guard FILE --robot ID
[--robot ID ...] [--timeout S] [--rate HZ] [--speed K] [ROS 2 flags] [zenoh flags]``; a host of
every ``--robot`` (:func:`robot_guard.host.host_main`), one on a robot's computer. SIGINT and
SIGTERM stop it after one last zero. ``--dry-run`` checks everything a start would and says in
one line what would run, without a session (:mod:`fleet.node.dryrun`). Exit status
(:mod:`fleet.node.exits`): OK after a clean stop, FAILURE when Zenoh fails, USAGE for a bad
file, robot or flag, found before the session opens (docs/runtime.md).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence

import zenoh

from fleet.config.schema import Team
from fleet.node import dryrun, exits, realtime, sdnotify
from fleet.node.argtypes import positive_float
from fleet.node.loop import StopFlag
from fleet.node.robot_start import add_overrides, add_robot_args, robot_cli, say_or_run, start
from fleet.node.zsession import add_zenoh_args
from robot_guard.base import Ros2Out, ros2_config, ros2_line
from robot_guard.guard import DEFAULT_LINK_TIMEOUT, DEFAULT_TIMEOUT, HEARTBEAT_PERIODS
from robot_guard.host import host_main

NAME = "robot-guard"

log = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=NAME,
        description="A robot's guard: the agent's commands in, the base's commands out; zero "
        "when the agent is gone, late or wrong, or the robot is e-stopped or not armed.",
    )
    add_robot_args(parser, "guard")
    _add_guard_args(parser)
    add_overrides(parser, "rate=20")
    _add_ros2_args(parser)
    realtime.add_realtime_arg(
        parser, "the threads that run the guard (commands, e-stops, its clock)"
    )
    dryrun.add_dry_run(parser)
    add_zenoh_args(parser)
    return parser


def _add_guard_args(parser: argparse.ArgumentParser) -> None:
    """The guard's clock: --timeout, --link-timeout (the deadman), --rate, --speed."""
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


def _add_ros2_args(parser: argparse.ArgumentParser) -> None:
    """The ROS 2 cmd_vel output's flags, each defaulting to FILE."""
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


def cli(argv: Sequence[str] | None = None) -> int:
    """``robot-guard``: parse, load the team, run :func:`robot_guard.host.host_main`; the exit
    status."""
    return robot_cli(NAME, build_parser(), argv, log, _guard)


def _guard(args: argparse.Namespace) -> int:
    """Start the host of ``args.robots``, every argument checked first (exit 2, not 1)."""
    try:  # a watchdog's variables (systemd's, fleet up's); none: no notifications
        notifier = sdnotify.from_env()
    except ValueError as err:
        log.error(str(err))
        return exits.USAGE
    started = start(args, log, "guard")
    if isinstance(started, int):
        return started
    team, config, each = started
    rate = args.rate if args.rate is not None else team.rate * args.speed
    outputs = _outputs(each, team)
    if isinstance(outputs, int):
        return outputs

    def run(stop: StopFlag) -> None:
        host_main(
            team,
            [(robot, ros2) for robot, ros2, _ in outputs],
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

    return say_or_run(NAME, args, _dry_run_line(args, team, rate, config, outputs), run)


def _outputs(
    each: Sequence[argparse.Namespace], team: Team
) -> list[tuple[str, Ros2Out | None, str]] | int:
    """Each robot's id, ROS 2 output and its line for ``--dry-run``; or exits.USAGE after
    logging why (a ``--ros2-connect`` it cannot use, a broken rosbags)."""
    outputs = []
    try:
        for one in each:
            ros2 = ros2_out(one, team)
            if ros2 is not None:
                ros2_config(ros2)
            outputs.append((one.robot, ros2, ros2_line(ros2)))
    except (ValueError, zenoh.ZError) as err:
        log.error(f"--ros2-connect: {err}")
        return exits.USAGE
    except ImportError as err:  # rosbags: in the core package, but a broken install
        log.error(f"ROS 2 output needs rosbags: {err}")
        return exits.USAGE
    return outputs


def _dry_run_line(
    args: argparse.Namespace,
    team: Team,
    rate: float,
    config: zenoh.Config,
    outputs: Sequence[tuple[str, Ros2Out | None, str]],
) -> str:
    """What would run: one guard with its base's output, or a host of several."""
    clock = f"commands at {rate:g} Hz{realtime.clause(args.realtime)}, {dryrun.session(config)}"
    if len(outputs) == 1:
        return f"{args.robot} of team {team.name}, fleet {args.fleet}, {clock}, {outputs[0][2]}"
    robots = ",".join(robot for robot, _, _ in outputs)
    return f"{robots} of team {team.name} in one process, fleet {args.fleet}, {clock}"
