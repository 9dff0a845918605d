"""A bare zenoh-python echo, the transport's own cost that ``fleet bench transport`` compares to.

``python -m fleet.bench.pingpong [zenoh flags]`` echoes every sample on ``bench/{fleet}/ping``
back on ``bench/{fleet}/pong`` from inside the subscriber callback, with no decoding.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

import zenoh

from fleet.wire import exits
from fleet.wire.runtime import StopFlag, setup_logging
from fleet.wire.zsession import add_zenoh_args, config_from_args

NAME = "pingpong"

log = logging.getLogger(__name__)


def ping_key(fleet: str) -> str:
    return f"bench/{fleet}/ping"


def pong_key(fleet: str) -> str:
    return f"bench/{fleet}/pong"


def main(config: zenoh.Config, fleet: str, *, stop: StopFlag | None = None) -> int:
    """Echo pings as pongs over a session opened from ``config`` until ``stop`` is set (by
    default, SIGINT or SIGTERM); the exit status."""
    stop = stop if stop is not None else StopFlag()
    with zenoh.open(config) as session:
        pub = session.declare_publisher(pong_key(fleet))

        def echo(sample: zenoh.Sample) -> None:
            pub.put(sample.payload)

        with pub, session.declare_subscriber(ping_key(fleet), echo):
            while not stop.wait(3600.0):
                pass
    return exits.OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m fleet.bench.pingpong", description=__doc__)
    add_zenoh_args(parser)
    return parser


def cli(argv: Sequence[str] | None = None) -> int:
    """``python -m fleet.bench.pingpong``: parse, run :func:`main`; the exit status."""
    args = build_parser().parse_args(argv)
    setup_logging(NAME)
    stop = StopFlag()
    try:
        config = config_from_args(args)
    except zenoh.ZError as err:
        log.error(f"bad zenoh configuration: {err}")
        return exits.USAGE
    try:
        return main(config, args.fleet, stop=stop)
    except zenoh.ZError as err:
        log.error(f"zenoh: {err}")
        return exits.FAILURE


if __name__ == "__main__":
    sys.exit(cli())
