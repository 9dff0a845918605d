"""``fleet router``: a Zenoh router alone, for multi-machine setups (and for ``fleet up``).

zenoh-python runs as a router with ``mode: "router"``; there is no zenohd on PyPI or Debian.
"""

from __future__ import annotations

import argparse

import zenoh

from fleet.wire.runtime import StopFlag, say
from fleet.wire.zsession import DEFAULT_ROUTER, config_from_args


def main(args: argparse.Namespace) -> int:
    """Run a router with the shared Zenoh flags (mode forced to router) until SIGINT/SIGTERM."""
    args.mode = "router"
    if not args.listen:
        args.listen = [DEFAULT_ROUTER]
    stop = StopFlag()
    with zenoh.open(config_from_args(args)) as session:
        say("router", f"listening on {', '.join(args.listen)} (zid {session.zid()})")
        while not stop.wait(3600.0):
            pass
    say("router", "stopped")
    return 0
