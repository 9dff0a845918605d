"""A bare zenoh-python echo, the transport's own cost that ``fleet bench transport`` compares to.

``python -m lab.bench.pingpong [zenoh flags]`` echoes every sample on ``bench/{fleet}/ping``
back on ``bench/{fleet}/pong`` from inside the subscriber callback, with no decoding.

With ``--robot ID`` it echoes on the fleet's own keys instead, as robot ID's agent would:
``fleet/{fleet}/mocap/frame`` back on ``fleet/{fleet}/robots/{ID}/cmd``, so that under
``--tls DIR`` it joins as member ``agent-ID`` and the router's access control allows it
(``fleet bench transport --secure``).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

import zenoh

from fleet.node import exits
from fleet.node.loop import StopFlag, setup_logging
from fleet.node.zsession import add_zenoh_args, config_from_args
from fleet.security import names
from fleet.wire import keys

NAME = "pingpong"

log = logging.getLogger(__name__)


def ping_key(fleet: str) -> str:
    return f"bench/{fleet}/ping"


def pong_key(fleet: str) -> str:
    return f"bench/{fleet}/pong"


def echo_keys(fleet: str, robot: str | None = None) -> tuple[str, str]:
    """The keys the echo listens on and answers on: the bench's own, or with ``robot`` the
    fleet's frame and that robot's command (what its agent may use under access control)."""
    if robot is None:
        return ping_key(fleet), pong_key(fleet)
    return keys.frame(fleet), keys.cmd(fleet, robot)


def main(
    config: zenoh.Config, fleet: str, *, robot: str | None = None, stop: StopFlag | None = None
) -> int:
    """Echo pings as pongs (:func:`echo_keys`) over a session opened from ``config`` until
    ``stop`` is set (by default, SIGINT or SIGTERM); the exit status."""
    stop = stop if stop is not None else StopFlag()
    ping, pong = echo_keys(fleet, robot)
    with zenoh.open(config) as session:
        pub = session.declare_publisher(pong)

        def echo(sample: zenoh.Sample) -> None:
            pub.put(sample.payload)

        with pub, session.declare_subscriber(ping, echo):
            while not stop.wait(3600.0):
                pass
    return exits.OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.pingpong", description=__doc__)
    add_zenoh_args(parser)
    parser.add_argument(
        "--robot",
        type=_robot_id,
        metavar="ID",
        help="echo frames as robot ID's commands, as member agent-ID under --tls",
    )
    return parser


def _robot_id(text: str) -> str:
    try:
        return keys.check_name("robot id", text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def cli(argv: Sequence[str] | None = None) -> int:
    """``python -m lab.bench.pingpong``: parse, run :func:`main`; the exit status."""
    args = build_parser().parse_args(argv)
    setup_logging(NAME)
    stop = StopFlag()
    try:
        member = names.agent(args.robot) if args.robot is not None else None
        config = config_from_args(args, member)
    except (zenoh.ZError, ValueError) as err:
        log.error(f"bad zenoh configuration: {err}")
        return exits.USAGE
    try:
        return main(config, args.fleet, robot=args.robot, stop=stop)
    except zenoh.ZError as err:
        log.error(f"zenoh: {err}")
        return exits.FAILURE


if __name__ == "__main__":
    sys.exit(cli())
