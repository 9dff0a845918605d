"""``fleet router``: a Zenoh router alone, for multi-machine setups (and for ``fleet up``), and
the e-stop latch holder (:mod:`fleet.live.latch`): the guards' deadman heartbeat.

zenoh-python runs as a router with ``mode: "router"``; there is no zenohd on PyPI or Debian.
With ``--tls DIR`` it is the fleet's secured router: ``DIR/router.json5`` (written by ``fleet
keys init``: mutual TLS on a ``tls/`` endpoint and the access control, docs/security.md), its
files checked first, ``--listen`` (put on ``tls/``) replacing the endpoint there.
"""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Sequence
from pathlib import Path

import zenoh

from fleet.live import latch
from fleet.security.keydir import ROUTER_CONFIG
from fleet.security.names import ROUTER as ROUTER_MEMBER
from fleet.wire import exits
from fleet.wire.runtime import StopFlag
from fleet.wire.zsession import DEFAULT_ROUTER, config_from_args, secure_files, tls_endpoint

NAME = "router"

log = logging.getLogger(__name__)


def router_config(args: argparse.Namespace) -> tuple[zenoh.Config, list[str]]:
    """The shared Zenoh flags with the mode forced to router, and where it listens (by default
    :data:`~fleet.wire.zsession.DEFAULT_ROUTER`); with ``--tls DIR``, the secured router of
    ``DIR/router.json5``. ValueError (one line) for flags or files that cannot be used."""
    if args.tls:
        return _secure_config(args)
    args.mode = "router"
    if not args.listen:
        args.listen = [DEFAULT_ROUTER]
    return config_from_args(args), list(args.listen)


def _secure_config(args: argparse.Namespace) -> tuple[zenoh.Config, list[str]]:
    directory = Path(args.tls)
    if args.config is not None or args.connect or args.mode not in (None, "router"):
        raise ValueError(
            "--tls: the router's config is DIR/router.json5 (no --config, --connect "
            "or --mode beside it)"
        )
    secure_files(directory, ROUTER_MEMBER)
    path = directory / ROUTER_CONFIG
    if not path.is_file():
        raise ValueError(f"{path} is missing (fleet keys init writes it)")
    try:
        config = zenoh.Config.from_file(str(path))
        if args.listen:
            listen = [tls_endpoint(e) for e in args.listen]
            config.insert_json5("listen/endpoints", json.dumps(listen))
        else:
            listen = list(json.loads(path.read_text())["listen"]["endpoints"])
    except (zenoh.ZError, OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: {err}") from None
    if args.no_multicast_scouting:
        config.insert_json5("scouting/multicast/enabled", "false")
    if args.lease is not None:
        config.insert_json5("transport/link/tx/lease", json.dumps(round(args.lease * 1000)))
    return config, listen


def main(config: zenoh.Config, listen: Sequence[str], *, stop: StopFlag | None = None) -> int:
    """Run a router opened from ``config`` (listening on ``listen``) until ``stop`` is set (by
    default, SIGINT or SIGTERM); the exit status."""
    stop = stop if stop is not None else StopFlag()
    with zenoh.open(config) as session, latch.hold(session):
        log.info(
            f"listening on {', '.join(listen)} (zid {session.zid()}), holding the e-stop latch"
        )
        while not stop.wait(3600.0):
            pass
    log.info("stopped")
    return exits.OK
