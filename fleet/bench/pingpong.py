"""A bare zenoh-python echo, the transport's own cost that ``fleet bench transport`` compares to.

``python -m fleet.bench.pingpong [zenoh flags]`` echoes every sample on ``bench/{fleet}/ping``
back on ``bench/{fleet}/pong`` from inside the subscriber callback, with no decoding.
"""

from __future__ import annotations

import argparse
import sys

import zenoh

from fleet.wire.runtime import StopFlag
from fleet.wire.zsession import add_zenoh_args, config_from_args


def ping_key(fleet: str) -> str:
    return f"bench/{fleet}/ping"


def pong_key(fleet: str) -> str:
    return f"bench/{fleet}/pong"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fleet.bench.pingpong", description=__doc__)
    add_zenoh_args(parser)
    args = parser.parse_args(argv)
    stop = StopFlag()
    with zenoh.open(config_from_args(args)) as session:
        pub = session.declare_publisher(pong_key(args.fleet))

        def echo(sample: zenoh.Sample) -> None:
            pub.put(sample.payload)

        with pub, session.declare_subscriber(ping_key(args.fleet), echo):
            while not stop.wait(3600.0):
                pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
