"""The robot-agent process: mocap frames in over Zenoh, this robot's commands out.

``robot-agent FILE --robot ID [--speed K] [zenoh flags]``. FILE is a fleet file or a scenario
(only its team is used). The agent subscribes to ``fleet/{fleet}/mocap/frame``, keeps only the
newest frame, runs this robot's control step on it and publishes the command on
``robots/{id}/cmd`` and its internals on ``robots/{id}/telemetry``, while holding the
liveliness token ``robots/{id}/alive``. Without usable frames it publishes zero commands at
the frame rate, saying why. SIGINT and SIGTERM stop it after one last zero command.

Exit status (:mod:`fleet.wire.exits`): OK (0) after a clean stop, FAILURE (1) when Zenoh fails,
USAGE (2) for a bad file, robot or flag.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import zenoh

from fleet.config.loader import ConfigError, load_team
from fleet.config.schema import Team
from fleet.wire import exits, keys
from fleet.wire.argtypes import positive_float
from fleet.wire.messages import ENCODING, Frame, Inbox, encode
from fleet.wire.ros2 import CDR_ENCODING, CmdVelStopper, KeyFormat, cmd_vel_key, encode_cmd_vel
from fleet.wire.runtime import LatestSlot, StopFlag, Ticker, setup_logging
from fleet.wire.zsession import add_zenoh_args, config_from_args
from robot_agent.controller import Controller, Output

NAME = "robot-agent"
MAX_WAIT = 0.05  # s, longest the loop blocks before it looks at the stop flag again

log = logging.getLogger(__name__)


class Ros2Out(NamedTuple):
    """Where and how an agent also publishes its commands as ROS 2 cmd_vel."""

    namespace: str
    stamped: bool = False
    key_format: KeyFormat = "bridge"
    domain: int = 0
    frame_id: str = ""


class Summary(NamedTuple):
    frames: int  # frames handled
    stale_periods: int  # times the inputs went stale
    dropped: int  # malformed frames dropped
    faults: int  # steps that gave a non-finite number or failed
    skipped: int  # frames overwritten by a newer one before the loop took them
    commands: int  # commands published, the final zero included

    def line(self) -> str:
        return (
            f"{self.frames} frames handled, {self.stale_periods} stale periods, "
            f"{self.dropped} malformed dropped, {self.faults} faults, "
            f"{self.skipped} skipped for a newer frame, {self.commands} commands sent"
        )


def main(
    team: Team,
    robot_id: str,
    config: zenoh.Config,
    *,
    fleet: str,
    speed: float = 1.0,
    ros2: Ros2Out | None = None,
    stop: StopFlag | None = None,
) -> Summary:
    """Run the agent of ``robot_id`` until ``stop`` is set (by default, SIGINT or SIGTERM).

    With ``ros2``, each command also goes out as a ROS 2 cmd_vel (see :mod:`fleet.wire.ros2`): every
    command while the inputs are good, one zero when they go stale or the agent stops, then
    nothing, since a TurtleBot3 base keeps its last cmd_vel."""
    stop = stop if stop is not None else StopFlag()
    controller = Controller(team, robot_id, speed=speed, start=time.monotonic())
    inbox: Inbox[Frame] = Inbox(Frame, log=log.warning)
    inbox_lock = threading.Lock()
    slot: LatestSlot[Frame] = LatestSlot()
    encoding = zenoh.Encoding(ENCODING)
    commands = 0

    def on_sample(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        with inbox_lock:
            frame = inbox.decode(str(sample.key_expr), sample.payload.to_bytes())
        if frame is not None:
            slot.put(frame)

    log.info(
        f"robot {controller.reader.index + 1} of {len(team.robots)} of team {team.name!r}, "
        f"fleet {fleet!r}, frames every {controller.period * 1e3:.1f} ms "
        f"(stale after {controller.stale_after * 1e3:.1f} ms)",
    )
    with (
        zenoh.open(config) as session,
        session.declare_publisher(keys.cmd(fleet, robot_id), encoding=encoding) as cmd_pub,
        session.declare_publisher(keys.telemetry(fleet, robot_id), encoding=encoding) as tel_pub,
        session.declare_subscriber(keys.frame(fleet), on_sample),
        session.liveliness().declare_token(keys.alive(fleet, robot_id)),
        contextlib.ExitStack() as extra,
    ):
        ros_pub = None
        stopper = CmdVelStopper()
        if ros2 is not None:
            key = cmd_vel_key(
                ros2.namespace, stamped=ros2.stamped, key_format=ros2.key_format, domain=ros2.domain
            )
            ros_pub = extra.enter_context(
                session.declare_publisher(key, encoding=zenoh.Encoding(CDR_ENCODING))
            )
            log.info(f"ROS 2 cmd_vel on {key}")

        def publish(out: Output) -> None:
            nonlocal commands
            cmd_pub.put(encode(out.command))
            tel_pub.put(encode(out.telemetry))
            commands += 1
            if ros_pub is not None and ros2 is not None:
                good = out.telemetry.status == "ok"
                sent = stopper.next(out.command.v, out.command.w, good)
                if sent is not None:
                    ros_pub.put(
                        encode_cmd_vel(
                            *sent, stamped=ros2.stamped, stamp=time.time(), frame_id=ros2.frame_id
                        )
                    )

        try:
            _loop(controller, slot, inbox, stop, publish)
        except KeyboardInterrupt:  # SIGINT before the StopFlag was installed
            pass
        finally:
            publish(controller.on_stop(inbox.dropped))  # the one final zero command
    summary = Summary(
        controller.frames,
        controller.stale_periods,
        inbox.dropped,
        controller.faults,
        slot.overwritten,
        commands,
    )
    log.info(f"stopped: {summary.line()}")
    return summary


def _loop(
    controller: Controller,
    slot: LatestSlot[Frame],
    inbox: Inbox[Frame],
    stop: StopFlag,
    publish: Callable[[Output], None],
) -> None:
    """Handle new frames as they come; while stale, send zero commands at the frame rate.

    While stale the loop sleeps on the ticker and looks for a frame at each tick, so the first
    frame after a gap is handled at most one frame period late.
    """
    ticker: Ticker | None = None  # runs while the inputs are stale
    while not stop.is_set():
        if ticker is None:
            deadline = controller.stale_after - (time.monotonic() - controller.last_arrival)
            frame = slot.take(min(max(deadline, 0.0), MAX_WAIT))
        else:
            if ticker.wait(stop):
                break
            frame = slot.take(0.0)
        now = time.monotonic()
        if frame is not None and controller.accepts(frame):
            publish(controller.on_frame(frame, now, inbox.dropped))
            ticker = None
        elif controller.is_stale(now):
            if ticker is None:
                ticker = Ticker(controller.period)
            publish(controller.on_stale(now, inbox.dropped))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=NAME,
        description="One robot's encirclement controller: mocap frames in, commands out.",
    )
    parser.add_argument("file", metavar="FILE", help="fleet file or scenario file (TOML)")
    parser.add_argument("--robot", required=True, metavar="ID", help="this robot's id in FILE")
    parser.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        metavar="K",
        help="simulation time factor: frames come at rate * K per wall second (default: 1)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field of FILE, e.g. control.d=1.2 (repeatable)",
    )
    ros = parser.add_argument_group(
        "ROS 2 robots", "each defaults to FILE: the robot's namespace and the [ros2] table"
    )
    ros.add_argument(
        "--ros2-namespace",
        metavar="NS",
        help="also publish each command as geometry_msgs Twist on the Zenoh key of /NS/cmd_vel",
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
    add_zenoh_args(parser)
    return parser


def _ros2_out(args: argparse.Namespace, team: Team) -> Ros2Out | None:
    """The ROS 2 output: the flags, else the fleet file's namespace and [ros2] table."""
    namespace = args.ros2_namespace or team.robot(args.robot).namespace
    if args.no_ros2 or namespace is None:
        return None
    return Ros2Out(
        namespace,
        stamped=team.ros2.stamped if args.ros2_stamped is None else args.ros2_stamped,
        key_format=team.ros2.keys if args.ros2_keys is None else args.ros2_keys,
        domain=team.ros2.domain if args.ros2_domain is None else args.ros2_domain,
    )


def cli(argv: Sequence[str] | None = None) -> int:
    """``robot-agent``: parse, load the team, run :func:`main`; the exit status."""
    try:
        args = build_parser().parse_args(argv)
        setup_logging(f"{NAME} {args.robot}")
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
            config = config_from_args(args)
        except (ValueError, zenoh.ZError) as err:
            log.error(f"{args.file}: {err}")
            return exits.USAGE
        stop = StopFlag()  # from here on SIGINT and SIGTERM stop the agent cleanly
        ros2 = _ros2_out(args, team)
        main(team, args.robot, config, fleet=args.fleet, speed=args.speed, ros2=ros2, stop=stop)
    except zenoh.ZError as err:
        log.error(f"zenoh: {err}")
        return exits.FAILURE
    except KeyboardInterrupt:  # Ctrl-C before the StopFlag was installed
        return exits.OK
    return exits.OK
