"""``fleet router``: a Zenoh router alone, for multi-machine setups (and for ``fleet up``).

zenoh-python runs as a router with ``mode: "router"``; there is no zenohd on PyPI or Debian.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence

import zenoh

from fleet.wire import exits
from fleet.wire.runtime import StopFlag
from fleet.wire.zsession import DEFAULT_ROUTER, config_from_args

NAME = "router"

log = logging.getLogger(__name__)


def router_config(args: argparse.Namespace) -> tuple[zenoh.Config, list[str]]:
    """The shared Zenoh flags with the mode forced to router, and where it listens (by default
    :data:`~fleet.wire.zsession.DEFAULT_ROUTER`)."""
    args.mode = "router"
    if not args.listen:
        args.listen = [DEFAULT_ROUTER]
    return config_from_args(args), list(args.listen)


def main(config: zenoh.Config, listen: Sequence[str], *, stop: StopFlag | None = None) -> int:
    """Run a router opened from ``config`` (listening on ``listen``) until ``stop`` is set (by
    default, SIGINT or SIGTERM); the exit status."""
    stop = stop if stop is not None else StopFlag()
    with zenoh.open(config) as session:
        log.info(f"listening on {', '.join(listen)} (zid {session.zid()})")
        while not stop.wait(3600.0):
            pass
    log.info("stopped")
    return exits.OK
