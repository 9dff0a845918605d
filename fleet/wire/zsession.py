"""The one way every process configures its Zenoh session: shared flags, one builder.

Flags (as zenoh-python's examples/common.py): ``--mode``, ``--connect``, ``--listen``,
``--config FILE`` (JSON5), ``--no-multicast-scouting``, ``--lease S`` (how soon a lost link is
noticed), and the fleet's ``--fleet NAME``.
With no flags a process is a Zenoh peer with Zenoh's defaults, which finds the others on the
same machine by multicast scouting; ``fleet up`` instead starts a router and has every child
join through it (``child_args``) with multicast scouting off.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence

import zenoh

from fleet.wire.keys import check_name
from fleet.wire.runtime import StopFlag

DEFAULT_FLEET = "default"
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--mode", choices=("peer", "client", "router"), help="zenoh session mode (default: peer)"
    )
    group.add_argument(
        "--connect",
        "-e",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--listen",
        "-l",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable)",
    )
    group.add_argument("--config", metavar="FILE", help="zenoh JSON5 configuration file")
    group.add_argument(
        "--no-multicast-scouting", action="store_true", help="disable multicast scouting"
    )
    group.add_argument(
        "--lease",
        type=_lease,
        metavar="S",
        help="seconds without a message before a link counts as lost: the router then drops "
        "this process and its liveliness token (default: zenoh's 10 s; keep-alives go 4 times "
        "per lease)",
    )
    group.add_argument(
        "--fleet",
        default=DEFAULT_FLEET,
        type=_fleet_name,
        help=f"fleet name, the key prefix fleet/NAME/ (default: {DEFAULT_FLEET})",
    )


def _fleet_name(text: str) -> str:
    try:
        return check_name("fleet name", text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _lease(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not MIN_LEASE <= value <= MAX_LEASE:
        raise argparse.ArgumentTypeError(f"must be in [{MIN_LEASE:g}, {MAX_LEASE:g}] s, got {text}")
    return value


MIN_LEASE = 0.1  # s: keep-alives every 25 ms, already a load at 50 Hz links
MAX_LEASE = 3600.0  # s


def zenoh_config(
    *,
    mode: str | None = None,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | None = None,
    multicast_scouting: bool = True,
    lease: float | None = None,
) -> zenoh.Config:
    """A zenoh.Config from the shared flags (the file first, then the flags on top).

    ``lease`` (s) is the link lease this process announces: a peer or router that hears
    nothing from it for that long closes the link, and its liveliness tokens go with it.
    Zenoh sends a keep-alive every lease / 4 on an idle link.
    """
    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if mode is not None:
        config.insert_json5("mode", json.dumps(mode))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if not multicast_scouting:
        config.insert_json5("scouting/multicast/enabled", "false")
    if lease is not None:
        config.insert_json5("transport/link/tx/lease", json.dumps(round(lease * 1000)))
    return config


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return zenoh_config(
        mode=args.mode,
        connect=args.connect,
        listen=args.listen,
        config_file=args.config,
        multicast_scouting=not args.no_multicast_scouting,
        lease=args.lease,
    )


def child_args(endpoint: str, fleet: str) -> list[str]:
    """Flags ``fleet up`` gives each child: a peer that joins through the router, no scouting.

    Each peer also listens on an ephemeral loopback port, and the router's gossip tells the
    peers of each other, so frames and commands go peer to peer (one link) instead of through
    the router (two links): measured 1.19 ms against 2.14 ms median round trip at 50 Hz on
    the 2-core development VM. The router still carries everything to outside clients.
    """
    return [
        "--mode",
        "peer",
        "--connect",
        endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--no-multicast-scouting",
        "--fleet",
        fleet,
    ]


def matching(publisher: zenoh.Publisher) -> bool:
    """Whether some subscriber matches the publisher (the stubs type this as bool)."""
    return bool(publisher.matching_status.matching)  # type: ignore[attr-defined]


def wait_for_subscriber(publisher: zenoh.Publisher, timeout: float, stop: StopFlag) -> bool:
    """Wait up to ``timeout`` s (or until ``stop``) for a subscriber to match ``publisher``:
    a sample published before its subscribers' declarations arrived would be lost to them.
    True once one matches."""
    deadline = time.monotonic() + timeout
    while not matching(publisher):
        remaining = deadline - time.monotonic()
        if remaining <= 0.0 or stop.wait(min(0.02, remaining)):
            return False
    return True
