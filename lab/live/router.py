"""``fleet router``: a Zenoh router alone, for multi-machine setups (and for ``fleet up``), and
the e-stop latch holder (:mod:`lab.live.latch`): the guards' deadman heartbeat.

zenoh-python runs as a router with ``mode: "router"``; there is no zenohd on PyPI or Debian.
With ``--tls DIR`` it is the fleet's secured router: ``DIR/router.json5`` (written by ``fleet
keys init``: mutual TLS on a ``tls/`` endpoint and the access control, docs/security.md), its
files checked first, ``--listen`` (put on ``tls/``) replacing the endpoint there.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import socket
from collections.abc import Sequence
from pathlib import Path

import zenoh

from fleet.node import exits
from fleet.node.loop import StopFlag
from fleet.node.zsession import DEFAULT_ROUTER, config_from_args, secure_files
from fleet.security.keydir import ROUTER_CONFIG
from fleet.security.names import ROUTER as ROUTER_MEMBER
from fleet.security.names import tls_endpoint
from lab.live import latch

NAME = "router"

log = logging.getLogger(__name__)


def router_config(args: argparse.Namespace) -> tuple[zenoh.Config, list[str]]:
    """The shared Zenoh flags with the mode forced to router, and where it listens (by default
    :data:`~fleet.node.zsession.DEFAULT_ROUTER`); with ``--tls DIR``, the secured router of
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


_STREAMS = {"tcp": socket.SOCK_STREAM, "tls": socket.SOCK_STREAM, "ws": socket.SOCK_STREAM}
_DATAGRAMS = {"udp": socket.SOCK_DGRAM, "quic": socket.SOCK_DGRAM}


def cannot_listen(endpoint: str) -> str | None:
    """Why a router could not listen on ``endpoint`` (``tcp/HOST:PORT``, ``tls/...``,
    ``udp/...``, ``quic/...``, ``ws/...``), found by binding it for a moment as Zenoh would
    (``SO_REUSEADDR``, so a port in TIME_WAIT is free): e.g. ``"Address already in use"``;
    None when it can, or for a locator this cannot try (``unixsock-stream/...``)."""
    proto, _, rest = endpoint.partition("/")
    kind = {**_STREAMS, **_DATAGRAMS}.get(proto)
    if kind is None or not rest:
        return None
    address = rest.split("?", 1)[0].split("#", 1)[0]
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or int(port) > 65535:
        return f"not HOST:PORT: {address!r}"
    host = host.removeprefix("[").removesuffix("]")
    try:
        found = socket.getaddrinfo(host or None, int(port), type=kind, flags=socket.AI_PASSIVE)
    except socket.gaierror as err:
        return f"{host}: {err.strerror}"
    family, socktype, protocol, _, where = found[0]
    try:
        with contextlib.closing(socket.socket(family, socktype, protocol)) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(where)
            if socktype == socket.SOCK_STREAM:
                probe.listen(1)
    except OSError as err:
        return err.strerror or str(err)
    return None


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
